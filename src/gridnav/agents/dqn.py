"""Deep Q-Network (Mnih et al. 2015), the paper's Eq. 1-2, for one experiment.

The runner vmaps :meth:`DQN.init` and :meth:`DQN.iterate` over experiments. One iteration is
``train_freq`` env steps (epsilon-greedy, stored in a uniform replay buffer held in the state)
followed by one Adam step on the squared TD error
``(r + gamma * (1 - terminated) * max_a' Q(s', a'; theta') - Q(s, a; theta))^2``.
A time-out is not terminal: the target bootstraps through truncation. ``theta'`` is a hard copy of
``theta`` every ``target_update`` env steps. Double DQN, a dueling head and n-step targets are
options.

With ``n_step = n > 1`` a sampled row i is the start of up to n consecutive transitions of its
episode, ``sum_k gamma^k r_(i+k) + gamma^m (1 - terminated) max_a' Q'(s_(i+m), a')``, cut at
the episode's end (terminal or time-out, where it bootstraps) and at the newest transition
stored. The returns are those of the behaviour policy, uncorrected, as in Rainbow (Hessel et
al. 2018): a bias that shrinks with epsilon.

With ``safe`` the robot never tries a move its own sensing reports as blocked
(:mod:`gridnav.world.masks`): greedy and exploratory actions are drawn from the allowed moves only,
and
the target's ``max_a'`` runs over the moves allowed in ``s'`` (a mask stored per transition).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from gridnav.agents.configs import DQNConfig, SafeDQNConfig  # noqa: F401  (re-exported)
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
from gridnav.agents.networks import (
    count_macs,
    mlp_apply,
    mlp_init,
    mlp_inits,
    uniform_mlp_init,
)
from gridnav.world.env import GridNavEnv, auto_reset, for_episode, shaping_reward
from gridnav.world.masks import (
    allowed_actions,
    allowed_at,
    felt_blocked,
    masked_argmax,
    no_bumps,
    not_felt,
    random_allowed,
)


class Buffer(NamedTuple):
    """Uniform replay memory of one experiment (a ring buffer)."""

    obs: jax.Array  # f32[C, D]
    action: jax.Array  # i32[C]
    reward: jax.Array  # f32[C]
    next_obs: jax.Array  # f32[C, D]
    terminated: jax.Array  # bool[C]
    ptr: jax.Array  # i32[], next slot to write
    size: jax.Array  # i32[], filled slots
    # bool[C, A], the moves allowed in s' (only when safe, or with bump_escape)
    next_allowed: jax.Array | None = None
    # The move's cells and whether it reached the goal (only when relabelling the shaping).
    pos: jax.Array | None = None  # i32[C, 2]
    next_pos: jax.Array | None = None  # i32[C, 2]
    reached: jax.Array | None = None  # bool[C]
    done: jax.Array | None = None  # bool[C], the episode ended here (only with n-step targets)

    def push(
        self, obs, action, reward, next_obs, terminated, next_allowed=None, move=None, done=None
    ) -> Buffer:
        """The buffer with one transition written at ``ptr`` (the oldest one replaced once
        full); ``next_allowed`` only in a safe learner's buffer, ``move`` = ``(pos, next_pos,
        reached)`` only in a relabelling one, ``done`` (terminated or truncated) only in an
        n-step one."""
        capacity = self.action.shape[0]
        moved = {} if done is None else dict(done=self.done.at[self.ptr].set(done))
        if move is not None:
            pos, next_pos, reached = move
            moved |= dict(
                pos=self.pos.at[self.ptr].set(pos),
                next_pos=self.next_pos.at[self.ptr].set(next_pos),
                reached=self.reached.at[self.ptr].set(reached),
            )
        return Buffer(
            obs=self.obs.at[self.ptr].set(obs),
            action=self.action.at[self.ptr].set(action),
            reward=self.reward.at[self.ptr].set(reward),
            next_obs=self.next_obs.at[self.ptr].set(next_obs),
            terminated=self.terminated.at[self.ptr].set(terminated),
            ptr=(self.ptr + 1) % capacity,
            size=jnp.minimum(self.size + 1, capacity),
            next_allowed=(
                None if next_allowed is None else self.next_allowed.at[self.ptr].set(next_allowed)
            ),
            **moved,
        )

    def sample(self, bits, shaping=None) -> tuple:
        """A uniform minibatch ``(obs, action, reward, next_obs, terminated as f32[,
        next_allowed])``: ``bits`` u32[B] pick the rows by modulo (the bias is below
        size / 2**32 < 3e-6). ``shaping(pos, next_pos, reached)``, given in a relabelling
        learner, adds each row's shaping term as it stands now to its stored reward."""
        size = jnp.maximum(self.size, 1).astype(jnp.uint32)
        idx = (bits % size).astype(jnp.int32)
        reward = self.reward[idx]
        if shaping is not None:
            reward = reward + shaping(self.pos[idx], self.next_pos[idx], self.reached[idx])
        batch = (
            self.obs[idx],
            self.action[idx],
            reward,
            self.next_obs[idx],
            self.terminated[idx].astype(jnp.float32),
        )
        return batch if self.next_allowed is None else (*batch, self.next_allowed[idx])

    def sample_n_step(self, bits, n: int, gamma: float, shaping=None, limit=None) -> tuple:
        """A uniform minibatch of n-step rows ``(obs, action, return, next_obs, terminated as
        f32, next_allowed or None, discount)``: row i sums ``gamma^k r`` over the transitions
        i, i+1, ... of its episode, at most ``n`` (and at most ``limit``, i32[], if given) and
        none newer than the newest stored; the bootstrap (``next_obs``, ``terminated``,
        ``next_allowed``) is that of the last one summed, m of them, with ``discount =
        gamma^m``. ``bits`` and ``shaping`` as in :meth:`sample`."""
        capacity = self.action.shape[0]
        size = jnp.maximum(self.size, 1).astype(jnp.uint32)
        idx = (bits % size).astype(jnp.int32)  # [B]
        # Transitions stored from row i on, i included: the newest one sits at ptr - 1.
        stored = (self.ptr - idx - 1) % capacity + 1
        k = jnp.arange(n, dtype=jnp.int32)
        rows = (idx[:, None] + k) % capacity  # [B, n]
        ended = self.done[rows]
        # Step k counts while it is stored and no earlier step of the row ended the episode.
        earlier_end = jnp.cumsum(ended, axis=1) - ended > 0
        counts = (k < stored[:, None]) & ~earlier_end
        if limit is not None:
            counts &= k < limit
        reward = self.reward[rows]
        if shaping is not None:
            reward = reward + shaping(self.pos[rows], self.next_pos[rows], self.reached[rows])
        powers = jnp.asarray(gamma, jnp.float32) ** k.astype(jnp.float32)
        returns = jnp.sum(jnp.where(counts, powers * reward, 0.0), axis=1)
        m = counts.sum(axis=1)  # >= 1: row i itself always counts
        last = rows[jnp.arange(rows.shape[0]), m - 1]
        discount = jnp.asarray(gamma, jnp.float32) ** m.astype(jnp.float32)
        return (
            self.obs[idx],
            self.action[idx],
            returns,
            self.next_obs[last],
            self.terminated[last].astype(jnp.float32),
            None if self.next_allowed is None else self.next_allowed[last],
            discount,
        )


class DQNState(NamedTuple):
    """Training state of one experiment."""

    params: list  # online network
    target: list  # target network
    opt_state: tuple
    buffer: Buffer
    env_state: object
    obs: jax.Array  # f32[D]
    log: EpisodeLog
    key: jax.Array
    step: jax.Array  # i32[], env steps so far
    obstacles: jax.Array | None = None  # bool[H, W] the sensors read (only when safe)
    visits: jax.Array | None = None  # i32[H, W] entries per cell (only with a count bonus)
    diag: jax.Array | None = None  # f32[K + 2] diagnostics since the chunk began (episodes.py)
    felt: jax.Array | None = None  # bool[A], moves felt blocked since the last move (bump_escape)
    average: list | None = None  # moving average of the online network (greedy_average > 0)


class DQN:
    """DQN on a :class:`GridNavEnv`; pure functions of the state, one experiment at a time."""

    name = "dqn"
    diagnostics = ("td_loss", "mean_max_q", "epsilon", "learning_rate")
    """Per update: the TD loss, the batch's mean max_a Q(s, a), epsilon and the step size."""

    def __init__(self, env: GridNavEnv, config: DQNConfig | None = None):
        self.env = env
        self.config = config or DQNConfig()
        c = self.config
        if c.relabel and not getattr(env, "belief", False):  # a MultiMapEnv has none
            raise ValueError(
                "relabel: got true in a world without the belief potential, allowed only with "
                "world.potential belief (a fixed potential's stored terms never go stale)"
            )
        chain = [optax.clip_by_global_norm(c.max_grad_norm)] if c.max_grad_norm > 0 else []
        if c.lr_decay_fraction > 0:
            # The step size follows the run's progress in episodes, which the optimiser's
            # update count cannot give: _update scales Adam's direction by it (adam is exactly
            # scale_by_adam followed by that scaling).
            self.lr_schedule = None
            self.optimizer = optax.chain(*chain, optax.scale_by_adam())
        else:
            self.lr_schedule = optax.linear_schedule(
                c.lr, c.lr * c.lr_final_fraction, max(1, c.lr_decay_steps // c.train_freq)
            )
            self.optimizer = optax.chain(*chain, optax.adam(self.lr_schedule))

    @property
    def steps_per_iteration(self) -> int:
        """Env steps in one call of :meth:`iterate`."""
        return self.config.train_freq

    @property
    def level1_chunk(self) -> bool:
        """Whether the runner compiles the training chunk at LLVM's level 1 (``runner.LEVEL1``):
        measured faster to compile and to run, with the default level's bits (tested), except
        with the dueling head, whose bits it moves, so that one keeps XLA's default."""
        return not self.config.dueling

    # ------------------------------------------------------------------ network
    def init_params(self, key):
        """Online-network parameters for one experiment."""
        c, d, a = self.config, self.env.observation_size, self.env.num_actions
        if c.init == "torch":
            return self._torch_params(key)
        if not c.dueling:
            q = mlp_init(key, (d, *c.hidden, a))
            q[-1]["b"] = q[-1]["b"] + c.q_init
            return {"q": q}
        nets = [((d, *c.hidden), 1.0), ((c.hidden[-1], 1), 1.0), ((c.hidden[-1], a), 1.0)]
        trunk, value, advantage = mlp_inits(key, nets)  # one sampler for the three
        value[-1]["b"] = value[-1]["b"] + c.q_init
        return {"trunk": trunk, "value": value, "advantage": advantage}

    def _torch_params(self, key):
        """:meth:`init_params` with PyTorch's draw (``init = "torch"``)."""
        c, d, a = self.config, self.env.observation_size, self.env.num_actions
        if not c.dueling:
            q = uniform_mlp_init(key, (d, *c.hidden, a))
            q[-1]["b"] = q[-1]["b"] + c.q_init
            return {"q": q}
        k_trunk, k_value, k_adv = jax.random.split(key, 3)
        value = uniform_mlp_init(k_value, (c.hidden[-1], 1))
        value[-1]["b"] = value[-1]["b"] + c.q_init
        return {
            "trunk": uniform_mlp_init(k_trunk, (d, *c.hidden)),
            "value": value,
            "advantage": uniform_mlp_init(k_adv, (c.hidden[-1], a)),
        }

    def q_values(self, params, obs):
        """f32[..., D] -> f32[..., A]."""
        obs = obs.reshape(*obs.shape[: obs.ndim - len(self.env.observation_shape)], -1)
        if not self.config.dueling:
            return mlp_apply(params["q"], obs)
        h = jax.nn.relu(mlp_apply(params["trunk"], obs))
        adv = mlp_apply(params["advantage"], h)
        return mlp_apply(params["value"], h) + adv - adv.mean(axis=-1, keepdims=True)

    def flops_per_iteration(self) -> int:
        """FLOPs of one iteration: acting forwards plus one batched update (fwd + bwd ~ 3x)."""
        c = self.config
        macs = count_macs((self.env.observation_size, *c.hidden, self.env.num_actions))
        forwards_per_sample = 1 + 3 + (1 if c.double else 0)  # target, online fwd+bwd, double
        return 2 * macs * (c.train_freq + c.batch_size * forwards_per_sample)

    # ------------------------------------------------------------------ state
    def init(self, key, env_params, num_episodes: int) -> DQNState:
        """A fresh experiment: random network, empty buffer, first episode started."""
        c, d = self.config, self.env.observation_size
        k_net, k_reset, key = jax.random.split(key, 3)
        params = self.init_params(k_net)
        obs, env_state = self.env.reset(k_reset, env_params)
        buffer = Buffer(
            obs=jnp.zeros((c.buffer_size, d), jnp.float32),
            action=jnp.zeros(c.buffer_size, jnp.int32),
            reward=jnp.zeros(c.buffer_size, jnp.float32),
            next_obs=jnp.zeros((c.buffer_size, d), jnp.float32),
            terminated=jnp.zeros(c.buffer_size, bool),
            ptr=jnp.zeros((), jnp.int32),
            size=jnp.zeros((), jnp.int32),
            next_allowed=(
                jnp.zeros((c.buffer_size, self.env.num_actions), bool)
                if c.safe or c.escapes
                else None
            ),
        )
        if c.relabel:
            cells = jnp.zeros((c.buffer_size, 2), jnp.int32)
            buffer = buffer._replace(
                pos=cells, next_pos=cells, reached=jnp.zeros(c.buffer_size, bool)
            )
        if c.n_step > 1:
            buffer = buffer._replace(done=jnp.zeros(c.buffer_size, bool))
        return DQNState(
            params=params,
            target=params,
            opt_state=self.optimizer.init(params),
            buffer=buffer,
            env_state=env_state,
            obs=obs.reshape(-1),
            log=empty_log(num_episodes),
            key=key,
            step=jnp.zeros((), jnp.int32),
            obstacles=env_params.obstacles if c.safe else None,
            visits=empty_counts(self.env.height, self.env.width) if c.count_bonus > 0 else None,
            diag=empty_diag(self.diagnostics),
            felt=no_bumps(self.env.num_actions) if c.escapes else None,
            average=params if c.greedy_average > 0 else None,
        )

    def epsilon(self, step, progress=None):
        """Linear decay from eps_start to eps_end over eps_decay_steps env steps (or over
        eps_decay_fraction of the run, ``progress`` being the share of episodes finished),
        then constant."""
        c = self.config
        if c.eps_decay_fraction > 0:
            frac = jnp.clip(progress / c.eps_decay_fraction, 0.0, 1.0)
        else:
            frac = jnp.clip(step / c.eps_decay_steps, 0.0, 1.0)
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def step_size(self, state: DQNState):
        """The learning rate of the next update."""
        c = self.config
        if c.lr_decay_fraction > 0:
            frac = jnp.clip(_progress(state.log) / c.lr_decay_fraction, 0.0, 1.0)
            return c.lr + frac * (c.lr * c.lr_final_fraction - c.lr)
        return self.lr_schedule(_update_count(state.opt_state))

    def greedy_action(self, state: DQNState, obs, env_state, key):
        """argmax_a Q(obs, a) under the greedy network (over the allowed moves when safe): the
        online one, or its moving average with ``greedy_average``."""
        del key
        q = self.q_values(self.policy_params(state), obs.reshape(-1))
        if self.config.safe:
            return masked_argmax(q, allowed_at(self.env, env_state.pos, state.obstacles))
        return jnp.argmax(q)

    def policy_params(self, state: DQNState):
        """What a saved policy needs: the greedy network (online, or its moving average)."""
        return state.params if state.average is None else state.average

    def with_policy(self, state: DQNState, policy) -> DQNState:
        """``state`` acting with a saved ``policy`` (the inverse of :meth:`policy_params`)."""
        if state.average is not None:
            return state._replace(params=policy, average=policy)
        return state._replace(params=policy)

    # ------------------------------------------------------------------ loss
    def td_target(
        self,
        target_params,
        online_params,
        reward,
        next_obs,
        terminated,
        next_allowed=None,
        discount=None,
    ):
        """r + gamma * (1 - terminated) * Q'(s', a*), a* = argmax Q' (or argmax Q if double).

        With ``next_allowed`` bool[..., A] the argmax runs over the moves allowed in s' only; an
        n-step row gives its own ``discount`` (gamma^m) in place of gamma.
        """
        q_next = self.q_values(target_params, next_obs)
        q_pick = self.q_values(online_params, next_obs) if self.config.double else q_next
        if next_allowed is None:
            a_star = jnp.argmax(q_pick, axis=-1)
        else:
            a_star = masked_argmax(q_pick, next_allowed)
        best = jnp.take_along_axis(q_next, a_star[..., None], axis=-1)[..., 0]
        gamma = self.config.gamma if discount is None else discount
        return reward + gamma * (1.0 - terminated) * best

    def loss(self, params, target_params, batch):
        """Mean squared (or Huber) TD error over a batch of transitions.

        ``batch`` is ``(obs, action, reward, next_obs, terminated)``, with ``next_allowed`` as a
        sixth entry when safe (None otherwise) and an n-step row's discount as a seventh.
        """
        return self._loss_and_max_q(params, target_params, batch)[0]

    def _loss_and_max_q(self, params, target_params, batch):
        """(the loss, the batch's mean max_a Q(s, a)): one forward pass gives both."""
        obs, action, reward, next_obs, terminated = batch[:5]
        next_allowed = batch[5] if len(batch) > 5 else None
        discount = batch[6] if len(batch) > 6 else None
        y = jax.lax.stop_gradient(
            self.td_target(
                target_params, params, reward, next_obs, terminated, next_allowed, discount
            )
        )
        q = self.q_values(params, obs)
        q_sa = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
        td = q_sa - y
        max_q = jax.lax.stop_gradient(q.max(axis=-1).mean())
        if self.config.loss == "huber":
            return optax.huber_loss(td).mean(), max_q
        return jnp.mean(td**2), max_q

    # ------------------------------------------------------------------ one iteration
    def iterate(self, state: DQNState, env_params) -> DQNState:
        """``train_freq`` env steps, then one gradient step (skipped before learning_starts)."""
        c = self.config

        # One PRNG call per iteration: every call is a threefry hash of its own, and a handful
        # of separate draws per env step cost more than the env itself at N = 100.
        keys = jax.random.split(state.key, 2 + c.train_freq)
        key, k_bits, env_keys = keys[0], keys[1], keys[2:]
        bits = jax.random.bits(k_bits, (c.train_freq * 2 + c.batch_size,), jnp.uint32)
        uniforms = (bits[: c.train_freq] >> 8).astype(jnp.float32) * (2.0**-24)
        randoms = bits[c.train_freq : 2 * c.train_freq]
        if not (c.safe or c.escapes):  # with a mask the raw bits pick an allowed move
            randoms = (randoms % self.env.num_actions).astype(jnp.int32)

        # COLLECT TRANSITIONS
        def env_step(s: DQNState, xs):
            return self._env_step(s, env_params, *xs), None

        new, _ = jax.lax.scan(env_step, state, (uniforms, randoms, env_keys))

        # UPDATE NETWORK
        new = self._update(state, new, bits[2 * c.train_freq :], env_params)
        return new._replace(key=key)

    def _env_step(self, s: DQNState, env_params, u, rand, k_env) -> DQNState:
        """One epsilon-greedy step (``u`` uniform, ``rand`` random bits), stored in the buffer."""
        c = self.config
        q = self.q_values(s.params, s.obs)
        explore = u < self.epsilon(s.step, _progress(s.log))
        allowed = None
        if c.safe:
            allowed = allowed_actions(self.env, s.obs, s.env_state, env_params)
        elif c.escapes:
            allowed = not_felt(s.felt)
        if allowed is not None:
            action = jnp.where(explore, random_allowed(rand, allowed), masked_argmax(q, allowed))
        else:
            action = jnp.where(explore, rand, jnp.argmax(q))
        next_obs, env_state, reward, term, trunc, info = self.env.step(
            k_env, s.env_state, action, for_episode(env_params, s.log.count)
        )
        next_obs = next_obs.reshape(-1)
        learned, visits = with_count_bonus(reward, s.visits, info["position"], c.count_bonus)
        done = term | trunc
        next_allowed, felt = None, None
        if c.safe:  # the moves allowed in the true next state, before any reset
            next_allowed = allowed_actions(self.env, next_obs, env_state, env_params)
        elif c.escapes:  # s' after a bump is s: its target skips the moves felt blocked
            felt = felt_blocked(s.felt, action, info["collided"])
            next_allowed = not_felt(felt)
            felt = felt & ~done  # a new episode starts with no bump felt
        move = None
        if c.relabel:  # stored without the shaping term of the belief of this moment
            pos, reached = info["position"], info["reached_goal"]
            belief = s.env_state.belief  # the field the env's reward used: before the move
            learned = learned - shaping_reward(env_params, belief, s.env_state.pos, pos, reached)
            move = (s.env_state.pos, pos, reached)
        ended = done if c.n_step > 1 else None
        buffer = s.buffer.push(s.obs, action, learned, next_obs, term, next_allowed, move, ended)
        log = record_step(s.log, reward, info["collided"], info["reached_goal"], done)
        obs, env_state = auto_reset(self.env, k_env, env_params, next_obs, env_state, done)
        return s._replace(
            buffer=buffer,
            env_state=env_state,
            obs=obs.reshape(-1),
            log=log,
            step=s.step + 1,
            visits=visits,
            felt=felt,
        )

    def _update(self, before: DQNState, new: DQNState, bits, env_params) -> DQNState:
        """One Adam step on a uniform batch (``bits`` u32[batch] pick it) and the target copy."""
        c = self.config
        b = new.buffer
        shaping = None
        if c.relabel:  # each sampled move shaped by the robot's belief as it stands now

            def shaping(pos, next_pos, reached):
                return shaping_reward(env_params, new.env_state.belief, pos, next_pos, reached)

        if c.n_step > 1:
            limit = None
            if c.n_step_after_goal:  # one-step rows until the first goal of the experiment
                limit = jnp.where(new.log.success.any(), c.n_step, 1)
            batch = b.sample_n_step(bits, c.n_step, c.gamma, shaping, limit)
        else:
            batch = b.sample(bits, shaping)
        (loss, max_q), grads = jax.value_and_grad(self._loss_and_max_q, has_aux=True)(
            new.params, new.target, batch
        )
        updates, opt_state = self.optimizer.update(grads, new.opt_state, new.params)
        step_size = self.step_size(new)  # this update's rate: applied here when run-counted
        if c.lr_decay_fraction > 0:
            updates = jax.tree.map(lambda u: -step_size * u, updates)
        params = optax.apply_updates(new.params, updates)
        learn = (b.size >= c.learning_starts) & active(new.log)
        params = freeze(learn, params, new.params)
        opt_state = freeze(learn, opt_state, new.opt_state)
        crossed = (before.step // c.target_update) != (new.step // c.target_update)
        target = freeze(crossed & active(new.log), params, new.target)
        diag = new.diag
        if diag is not None:
            values = (loss, max_q, self.epsilon(new.step, _progress(new.log)), step_size)
            diag = add_diag(diag, values, learn, active(before.log))
        average = new.average
        if average is not None:
            d = c.greedy_average
            moved = jax.tree.map(lambda a, p: d * a + (1.0 - d) * p, average, params)
            average = freeze(learn, moved, average)
        return new._replace(
            params=params, target=target, opt_state=opt_state, diag=diag, average=average
        )


def _progress(log):
    """The share of the experiment's episodes finished, in [0, 1]."""
    return log.count.astype(jnp.float32) / log.num_episodes


def _update_count(opt_state):
    """The number of optimiser updates so far (the step-size schedule's clock)."""
    for leaf in jax.tree.leaves(
        opt_state, is_leaf=lambda x: isinstance(x, optax.ScaleByScheduleState)
    ):
        if isinstance(leaf, optax.ScaleByScheduleState):
            return leaf.count
    raise ValueError("opt_state: no step-size schedule in the optimiser state")
