"""Proximal Policy Optimization (Schulman et al. 2017), the paper's Eq. 3-4, for one experiment.

One iteration: a rollout of ``n_steps`` env steps that crosses episode boundaries, GAE(lambda)
advantages, then ``epochs`` passes of ``minibatches`` Adam steps on the clipped surrogate
``-E[min(rho A, clip(rho, 1 - eps, 1 + eps) A)] + c_v (V - R)^2 / 2 - c_e H[pi]``, with the
advantages normalised per minibatch and the global gradient norm clipped. Bootstrapping uses
``1 - terminated``; a time-out cuts the advantage recursion but still bootstraps from V(s'), the
value of the true next state (kept from before the auto-reset).

With ``safe`` the policy is restricted to the moves the robot's own sensing allows
(:mod:`gridnav.world.masks`): disallowed logits are set to a large negative number, so they get
probability 0 in the rollout, in the update's ratio and in the entropy (the mask is stored per
rollout step), and the greedy action is the most probable allowed move.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from gridnav.agents.configs import PPOConfig, SafePPOConfig  # noqa: F401  (re-exported)
from gridnav.agents.episodes import (
    EpisodeLog,
    active,
    add_diag,
    empty_diag,
    empty_log,
    freeze,
    record_step,
)
from gridnav.agents.exploration import empty_counts, with_count_bonus
from gridnav.agents.networks import count_macs, mlp_apply, mlp_inits
from gridnav.agents.shuffle import permutation
from gridnav.world.env import GridNavEnv, auto_reset, for_episode
from gridnav.world.masks import (
    allowed_actions,
    allowed_at,
    felt_blocked,
    mask_logits,
    no_bumps,
    not_felt,
)


class PPOState(NamedTuple):
    """Training state of one experiment."""

    params: dict  # {"actor": mlp, "critic": mlp}
    opt_state: tuple
    env_state: object
    obs: jax.Array  # f32[D]
    log: EpisodeLog
    key: jax.Array
    obstacles: jax.Array | None = None  # bool[H, W] the sensors read (only when safe)
    visits: jax.Array | None = None  # i32[H, W] entries per cell (only with a count bonus)
    diag: jax.Array | None = None  # f32[K + 2] diagnostics since the chunk began (episodes.py)
    felt: jax.Array | None = None  # bool[A], moves felt blocked since the last move (bump_escape)


class Rollout(NamedTuple):
    """One rollout, time-major: every field has leading axis T = n_steps."""

    obs: jax.Array  # f32[T, D]
    action: jax.Array  # i32[T]
    logp: jax.Array  # f32[T], log pi_old(a_t | s_t)
    value: jax.Array  # f32[T], V(s_t)
    reward: jax.Array  # f32[T]
    next_value: jax.Array  # f32[T], V(s_{t+1}) of the true next state
    terminated: jax.Array  # f32[T]
    done: jax.Array  # f32[T], terminated or truncated
    allowed: jax.Array | None = None  # bool[T, A], moves allowed in s_t (safe or bump_escape)


def gae(reward, value, next_value, terminated, done, gamma, lam):
    """GAE(lambda) advantages and returns by a reverse ``lax.scan`` (all f32[T]).

    ``delta_t = r_t + gamma (1 - terminated_t) V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}``; returns ``A_t + V(s_t)``.
    """
    delta = reward + gamma * (1.0 - terminated) * next_value - value

    def body(next_adv, xs):
        d, cut = xs
        adv = d + gamma * lam * (1.0 - cut) * next_adv
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros(()), (delta, done), reverse=True)
    return adv, adv + value


class PPO:
    """PPO on a :class:`GridNavEnv`; pure functions of the state, one experiment at a time."""

    name = "ppo"
    diagnostics = (
        "policy_loss",
        "value_loss",
        "entropy",
        "approx_kl",
        "clip_fraction",
        "explained_variance",
    )
    """Per update (means over its epochs and minibatches): the clipped surrogate loss, the value
    loss, the policy's entropy, the approximate KL from the rollout policy, the fraction of
    clipped ratios, and the explained variance of the rollout's value predictions."""
    tail_part_rows = 2
    """The runner runs this learner's compacted stragglers as parts of two rows, gathered again
    whenever one part fewer would do (``runner._Compacting.part_rows``): an iteration of PPO
    costs little more per row at two rows than at fifty, so a last straggler no longer drags a
    lockstep batch of padding rows along (``benchmarks/compaction.py``). PPO's bits depend on
    its batch size (``benchmarks/batch_invariance.py``), so this rule is part of its results."""

    def __init__(self, env: GridNavEnv, config: PPOConfig | None = None):
        self.env = env
        self.config = config or PPOConfig()
        c = self.config
        chain = [optax.clip_by_global_norm(c.max_grad_norm)] if c.max_grad_norm > 0 else []
        self.optimizer = optax.chain(*chain, optax.adam(c.lr, eps=1e-5))

    @property
    def steps_per_iteration(self) -> int:
        """Env steps in one call of :meth:`iterate`."""
        return self.config.n_steps

    def flops_per_iteration(self) -> int:
        """FLOPs of one iteration: rollout forwards (actor, critic x2) and the updates (3x)."""
        c, d, a = self.config, self.env.observation_size, self.env.num_actions
        actor = count_macs((d, *c.hidden, a))
        critic = count_macs((d, *c.hidden, 1))
        rollout = c.n_steps * (actor + 2 * critic)
        update = c.epochs * c.n_steps * 3 * (actor + critic)
        return 2 * (rollout + update)

    # ------------------------------------------------------------------ network
    def init_params(self, key):
        """Actor (small last layer: a near-uniform first policy) and critic parameters."""
        c, d, a = self.config, self.env.observation_size, self.env.num_actions
        # one sampler for both (mlp_inits): the numbers of an init per network
        actor, critic = mlp_inits(key, [((d, *c.hidden, a), 0.01), ((d, *c.hidden, 1), 1.0)])
        return {"actor": actor, "critic": critic}

    def logits(self, params, obs):
        """f32[..., D] -> f32[..., A]."""
        return mlp_apply(params["actor"], obs)

    def value(self, params, obs):
        """f32[..., D] -> f32[...]."""
        return mlp_apply(params["critic"], obs)[..., 0]

    # ------------------------------------------------------------------ state
    def init(self, key, env_params, num_episodes: int) -> PPOState:
        """A fresh experiment: random networks, first episode started."""
        k_net, k_reset, key = jax.random.split(key, 3)
        params = self.init_params(k_net)
        obs, env_state = self.env.reset(k_reset, env_params)
        return PPOState(
            params=params,
            opt_state=self.optimizer.init(params),
            env_state=env_state,
            obs=obs.reshape(-1),
            log=empty_log(num_episodes),
            key=key,
            obstacles=env_params.obstacles if self.config.safe else None,
            visits=empty_counts(self.env.height, self.env.width)
            if self.config.count_bonus > 0
            else None,
            diag=empty_diag(self.diagnostics),
            felt=no_bumps(self.env.num_actions) if self.config.escapes else None,
        )

    def greedy_action(self, state: PPOState, obs, env_state, key):
        """The most probable action (the most probable allowed one when safe)."""
        del key
        logits = self.logits(state.params, obs.reshape(-1))
        if self.config.safe:
            logits = mask_logits(logits, allowed_at(self.env, env_state.pos, state.obstacles))
        return jnp.argmax(logits)

    def policy_params(self, state: PPOState):
        """What a saved policy needs: actor and critic."""
        return state.params

    def with_policy(self, state: PPOState, policy) -> PPOState:
        """``state`` acting with a saved ``policy`` (the inverse of :meth:`policy_params`)."""
        return state._replace(params=policy)

    # ------------------------------------------------------------------ loss
    def loss(self, params, batch: Rollout, advantages, returns):
        """Clipped surrogate + value loss - entropy bonus, over one minibatch."""
        return self._loss_terms(params, batch, advantages, returns)[0]

    def _loss_terms(self, params, batch: Rollout, advantages, returns):
        """(the loss, f32[5]: policy loss, value loss, entropy, approximate KL, clip fraction)."""
        c = self.config
        logits = self.logits(params, batch.obs)
        if c.safe or c.escapes:  # the mask the rollout acted under
            logits = mask_logits(logits, batch.allowed)
        logp_all = jax.nn.log_softmax(logits)
        logp = jnp.take_along_axis(logp_all, batch.action[:, None], axis=-1)[:, 0]
        ratio = jnp.exp(logp - batch.logp)
        if c.normalize_advantages:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        surrogate = jnp.minimum(
            ratio * advantages, jnp.clip(ratio, 1 - c.clip_eps, 1 + c.clip_eps) * advantages
        )
        value_loss = 0.5 * jnp.mean((self.value(params, batch.obs) - returns) ** 2)
        entropy = -jnp.mean(jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1))
        policy_loss = -surrogate.mean()
        log_ratio = logp - batch.logp
        terms = jax.lax.stop_gradient(
            jnp.stack(
                [
                    policy_loss,
                    value_loss,
                    entropy,
                    jnp.mean(jnp.exp(log_ratio) - 1.0 - log_ratio),  # KL(old || new), k3
                    jnp.mean(jnp.abs(ratio - 1.0) > c.clip_eps),
                ]
            )
        )
        return policy_loss + c.vf_coef * value_loss - c.ent_coef * entropy, terms

    # ------------------------------------------------------------------ one iteration
    def iterate(self, state: PPOState, env_params) -> PPOState:
        """One rollout and its update (skipped if the experiment finished during the rollout)."""
        c = self.config

        # COLLECT TRAJECTORIES
        def env_step(s: PPOState, _):
            return self._env_step(s, env_params)

        new, (obs, action, logp, reward, next_obs, term, done, allowed) = jax.lax.scan(
            env_step, state, None, length=c.n_steps
        )
        # Values are not needed to act, so the critic runs once over the whole rollout (s_t and
        # the true s_{t+1}) instead of twice per step: one batched matmul beats 2T tiny ones.
        values = self.value(state.params, jnp.concatenate([obs, next_obs]))
        rollout = Rollout(
            obs=obs,
            action=action,
            logp=logp,
            value=values[: c.n_steps],
            reward=reward,
            next_value=values[c.n_steps :],
            terminated=term.astype(jnp.float32),
            done=done.astype(jnp.float32),
            allowed=allowed,
        )

        # CALCULATE ADVANTAGE
        advantages, returns = gae(
            rollout.reward,
            rollout.value,
            rollout.next_value,
            rollout.terminated,
            rollout.done,
            c.gamma,
            c.gae_lambda,
        )

        # UPDATE NETWORK
        return self._update(new, rollout, advantages, returns, active(state.log))

    def _env_step(self, s: PPOState, env_params):
        """One step of the stochastic policy: the new state and the step's rollout record."""
        c = self.config
        key, k_act, k_env, k_reset = jax.random.split(s.key, 4)
        logits = self.logits(s.params, s.obs)
        allowed = None
        if c.safe:
            allowed = allowed_actions(self.env, s.obs, s.env_state, env_params)
        elif c.escapes:
            allowed = not_felt(s.felt)
        if allowed is not None:
            logits = mask_logits(logits, allowed)
        action = jax.random.categorical(k_act, logits)
        logp = jax.nn.log_softmax(logits)[action]
        next_obs, env_state, reward, term, trunc, info = self.env.step(
            k_env, s.env_state, action, for_episode(env_params, s.log.count)
        )
        next_obs = next_obs.reshape(-1)
        done = term | trunc
        learned, visits = with_count_bonus(reward, s.visits, info["position"], c.count_bonus)
        step = (s.obs, action, logp, learned, next_obs, term, done, allowed)
        log = record_step(s.log, reward, info["collided"], info["reached_goal"], done)
        obs, env_state = auto_reset(self.env, k_reset, env_params, next_obs, env_state, done)
        new = s._replace(env_state=env_state, obs=obs.reshape(-1), log=log, key=key, visits=visits)
        if c.escapes:  # a new episode starts with no bump felt
            new = new._replace(felt=felt_blocked(s.felt, action, info["collided"]) & ~done)
        return new, step

    def _update(self, new: PPOState, rollout: Rollout, advantages, returns, ran) -> PPOState:
        """``epochs`` passes of ``minibatches`` Adam steps on the rollout (frozen once done)."""
        c = self.config
        size = c.n_steps // c.minibatches
        progress = new.log.count / new.log.num_episodes
        step_scale = 1.0 - (1.0 - c.lr_final_fraction) * progress

        def minibatch(carry, idx):
            params, opt_state = carry
            batch = jax.tree.map(lambda x: x[idx], rollout)
            grads, terms = jax.grad(self._loss_terms, has_aux=True)(
                params, batch, advantages[idx], returns[idx]
            )
            updates, opt_state = self.optimizer.update(grads, opt_state, params)
            if c.lr_final_fraction != 1.0:  # annealed step size (Adam: scales the step)
                updates = jax.tree.map(lambda u: u * step_scale, updates)
            return (optax.apply_updates(params, updates), opt_state), terms

        def epoch(carry, perm):
            return jax.lax.scan(minibatch, carry, perm)

        key, k_epochs = jax.random.split(new.key)
        # every epoch's shuffle at once, before the passes (they depend on the keys alone)
        perms = jax.vmap(lambda k: permutation(k, c.n_steps))(jax.random.split(k_epochs, c.epochs))
        (params, opt_state), terms = jax.lax.scan(
            epoch, (new.params, new.opt_state), perms.reshape(c.epochs, c.minibatches, size)
        )
        learn = active(new.log)
        diag = new.diag
        if diag is not None:
            # explained variance of the rollout's value predictions (before this update)
            residual = jnp.var(returns - rollout.value) / jnp.maximum(jnp.var(returns), 1e-8)
            values = jnp.concatenate([terms.mean(axis=(0, 1)), (1.0 - residual)[None]])
            diag = add_diag(diag, values, learn, ran)
        return new._replace(
            params=freeze(learn, params, new.params),
            opt_state=freeze(learn, opt_state, new.opt_state),
            key=key,
            diag=diag,
        )
