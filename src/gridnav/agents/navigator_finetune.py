"""Fine-tuning a trained navigator on one fixed map: the paper's question asked of a policy that
starts out knowing how to navigate (``gridnav train --init-from P``).

One experiment is one robot on one map for ``M`` episodes, as in the paper's protocol. It
starts from the policy's parameters (and a fresh Adam state) and keeps training with the
navigator's own PPO update (:mod:`gridnav.agents.navigator`: the clipped surrogate, the value
loss, the entropy bonus and the imitation term towards the belief planner's move, with the
policy's own weights), in the navigator's world (:class:`~gridnav.world.navworld.NavWorld`: the
same belief observation, reward and information rule) with the map fixed instead of drawn: an
episode that ends restarts on the same map, the robot's belief wiped (it remembers nothing
between episodes but what its weights learned).

Each update collects ``n_steps`` sampled steps, crossing episode ends, and runs ``epochs``
passes of ``minibatches`` minibatches over them. Steps after the experiment's ``M``-th episode
ended are neither counted nor learned from (their loss weight is 0), and an experiment that has
finished keeps its parameters; the per-episode records (return, length, collisions, success)
are fixed-size ``[M]`` arrays in the state. The functions are for one experiment: the edges
vmap them over experiments.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from gridnav.agents import navigator_net as net
from gridnav.agents.navigator import gae, imitation_term, time_limit
from gridnav.agents.navigator_config import FinetuneConfig, NavigatorConfig
from gridnav.world.navworld import NavState, NavWorld


class Task(NamedTuple):
    """The one map an experiment trains on (a :class:`~gridnav.world.procgen.MapBatch` row)."""

    obstacles: jax.Array  # bool[P, P], True off the map
    size: jax.Array  # i32[2], (width, height)
    start: jax.Array  # i32[2]
    goal: jax.Array  # i32[2]
    optimal: jax.Array  # i32[], shortest-path moves (a metric, never observed)


class FinetuneState(NamedTuple):
    params: dict
    opt_state: tuple
    env: NavState
    obs: jax.Array  # f32[D]
    key: jax.Array
    episode: jax.Array  # i32[], episodes finished (at most M)
    ep_collisions: jax.Array  # i32[], the running episode's collisions
    ep_return: jax.Array  # f32[], the running episode's return
    returns: jax.Array  # f32[M]
    lengths: jax.Array  # i32[M]
    collisions: jax.Array  # i32[M]
    success: jax.Array  # bool[M]
    env_steps: jax.Array  # i32[], steps taken in the M episodes
    collided: jax.Array  # i32[], blocked moves in the M episodes, counted step by step
    updates: jax.Array  # i32[], PPO updates applied


class Step(NamedTuple):
    obs: jax.Array  # f32[T, D]
    action: jax.Array  # i32[T]
    logp: jax.Array  # f32[T]
    value: jax.Array  # f32[T]
    reward: jax.Array  # f32[T]; the update adds gamma * V(next_obs) at a time-out
    done: jax.Array  # bool[T], the episode ended (goal or time-out)
    truncated: jax.Array  # bool[T], it ended by the time limit
    next_obs: jax.Array  # f32[T, D], the true next observation (before a reset)
    expert: jax.Array  # bool[T, 4], the belief planner's moves (NavWorld.planner_moves)
    valid: jax.Array  # bool[T], the step belongs to one of the M episodes


def masked_loss(params, batch, nav: NavigatorConfig, window: int):
    """The navigator's PPO loss (:func:`gridnav.agents.navigator.ppo_loss`) with a weight per
    sample: means, and the advantages' normalisation, over the valid samples only."""
    obs, action, old_logp, adv, returns, expert, valid = batch
    w = valid.astype(jnp.float32)
    n = jnp.maximum(w.sum(), 1.0)
    mean = lambda x: (w * x).sum() / n  # noqa: E731
    logits, value = net.apply(params, obs, window)
    logp_all = jax.nn.log_softmax(logits)
    logp = jnp.take_along_axis(logp_all, action[:, None], -1)[:, 0]
    centred = adv - mean(adv)
    adv = centred / (jnp.sqrt(mean(centred**2)) + 1e-8)
    ratio = jnp.exp(logp - old_logp)
    clipped = jnp.clip(ratio, 1 - nav.clip, 1 + nav.clip)
    policy_loss = -mean(jnp.minimum(ratio * adv, clipped * adv))
    value_loss = 0.5 * mean((value - returns) ** 2)
    entropy = mean(-(jnp.exp(logp_all) * logp_all).sum(-1))
    imitation = imitation_term(logp_all, expert, nav.subgoal_ties, valid)
    return (
        policy_loss + nav.vf_coef * value_loss - nav.ent_coef * entropy + nav.imitation * imitation
    )


def fresh_state(params, opt_state, obs, env, key, episodes: int) -> FinetuneState:
    """An experiment before its first step: ``params`` and nothing recorded yet."""
    zero, zeros = jnp.int32(0), jnp.zeros(episodes, jnp.int32)
    return FinetuneState(
        params=params,
        opt_state=opt_state,
        env=env,
        obs=obs,
        key=key,
        episode=zero,
        ep_collisions=zero,
        ep_return=jnp.float32(0),
        returns=jnp.zeros(episodes, jnp.float32),
        lengths=zeros,
        collisions=zeros,
        success=jnp.zeros(episodes, bool),
        env_steps=zero,
        collided=zero,
        updates=zero,
    )


def make_collect(nav: NavigatorConfig, world: NavWorld, reset, episodes: int):
    """``collect(state, key) -> (state, Step)``: COLLECT ONE STEP, sampled from the policy, with
    the auto-reset onto the same map (``reset()``) and the record of the episode that ends."""
    env_params, window, M = nav.params, world.window, episodes

    def collect(state: FinetuneState, key):
        logits, value = net.apply(state.params, state.obs, window)
        action = jax.random.categorical(key, logits)
        logp = jax.nn.log_softmax(logits)[action]
        expert = world.planner_moves(state.env)
        next_obs, nxt, reward, term, trunc, info = world.step(state.env, action, env_params)
        done, valid = term | trunc, state.episode < M
        step = Step(state.obs, action, logp, value, reward, done, trunc, next_obs, expert, valid)
        coll = state.ep_collisions + info["collided"]
        ret = state.ep_return + reward
        i, end = jnp.minimum(state.episode, M - 1), done & valid
        put = lambda logs, x: logs.at[i].set(jnp.where(end, x, logs[i]))  # noqa: E731
        reset_obs, reset_env = reset()
        pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
        state = state._replace(
            env=jax.tree.map(pick, reset_env, nxt),
            obs=pick(reset_obs, next_obs),
            episode=state.episode + end,
            ep_collisions=jnp.where(done, 0, coll),
            ep_return=jnp.where(done, 0.0, ret),
            returns=put(state.returns, ret),
            lengths=put(state.lengths, nxt.t),
            collisions=put(state.collisions, coll),
            success=put(state.success, term),
            env_steps=state.env_steps + valid,
            collided=state.collided + (valid & info["collided"]),
        )
        return state, step

    return collect


def ppo_epochs(optimizer, nav: NavigatorConfig, ft: FinetuneConfig, window: int, carry, data, key):
    """UPDATE NETWORK: ``epochs`` passes of ``minibatches`` random minibatches over ``data``
    (``[T, ...]`` arrays); ``carry`` is ``(params, opt_state)``, returned updated."""
    T = data[0].shape[0]
    size = T // ft.minibatches

    def minibatch(carry, idx):
        params, opt_state = carry
        batch = jax.tree.map(lambda x: x[idx], data)
        grads = jax.grad(masked_loss)(params, batch, nav, window)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), None

    def epoch(carry, k):
        idx = jax.random.permutation(k, T).reshape(ft.minibatches, size)
        return jax.lax.scan(minibatch, carry, idx)[0], None

    return jax.lax.scan(epoch, carry, jax.random.split(key, ft.epochs))[0]


def make_finetuner(
    nav: NavigatorConfig, ft: FinetuneConfig, world: NavWorld, task: Task, episodes: int
):
    """``(init, update)`` for one experiment on ``task``: ``init(key, params) ->
    FinetuneState`` starts from ``params`` (the policy's); ``update(state) -> state`` collects
    one rollout and applies one PPO update. ``nav`` is the policy's training config."""
    window, T = world.window, ft.n_steps
    limit = time_limit(task.size, nav.steps_per_cell)
    optimizer = optax.chain(
        optax.clip_by_global_norm(nav.max_grad_norm), optax.adam(ft.lr, eps=1e-5)
    )

    def reset():
        return world.reset(task.obstacles, task.size, task.start, task.goal, task.optimal, limit)

    collect = make_collect(nav, world, reset, episodes)

    def init(key, params) -> FinetuneState:
        obs, env = reset()
        return fresh_state(params, optimizer.init(params), obs, env, key, episodes)

    def update(state: FinetuneState) -> FinetuneState:
        key, k_roll, k_perm = jax.random.split(state.key, 3)
        before = state
        state, roll = jax.lax.scan(collect, state, jax.random.split(k_roll, T))
        # CALCULATE ADVANTAGE (GAE, cut at every episode end). A time-out is not an end: it
        # bootstraps from the value of the true next observation, computed here for the whole
        # rollout at once (one batched forward instead of one per step).
        _, v_next = net.apply(before.params, roll.next_obs, window)
        roll = roll._replace(reward=roll.reward + nav.gamma * roll.truncated * v_next)
        _, last_value = net.apply(before.params, state.obs, window)
        adv, returns = gae(roll, last_value, nav.gamma, nav.gae_lambda)
        data = (roll.obs, roll.action, roll.logp, adv, returns, roll.expert, roll.valid)
        carry = (before.params, before.opt_state)
        params, opt_state = ppo_epochs(optimizer, nav, ft, window, carry, data, k_perm)
        # A finished experiment (no valid step in this rollout) keeps its parameters.
        live = roll.valid.any()
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(live, a, b), new, old)  # noqa: E731
        return state._replace(
            params=keep(params, before.params),
            opt_state=keep(opt_state, before.opt_state),
            key=key,
            updates=state.updates + live,
        )

    return init, update
