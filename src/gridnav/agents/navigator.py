"""The navigator: one PPO policy trained on a stream of procedural maps, for maps it never saw.

PureJaxRL's shape (``make_trainer(config) -> init(key), update(state)``, both pure and jit-able)
with the details that matter: a rollout of ``n_steps`` across ``envs`` worlds that crosses
episode boundaries, GAE(lambda) with ``1 - terminated`` bootstrapping and a time-out that still
bootstraps from the value of the true next observation (taken before the reset), advantages
normalised per minibatch, the clipped surrogate, global-norm gradient clipping and a linearly
annealed learning rate.

**No fixed pool of maps.** At every update each world gets ``queue`` fresh maps, drawn on device
(:mod:`gridnav.world.procgen`) from seeds below the held-out range; an episode that ends starts
on the world's next map. The families and both placements (the family's start and goal, and
random ones) come in equal shares, the size uniformly from ``sizes``, the random family's
density and the rooms' extra doors uniformly from their ranges.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from gridnav.agents import navigator_net as net
from gridnav.agents.navigator_config import NavigatorConfig  # noqa: F401  (re-exported)
from gridnav.world import procgen
from gridnav.world.navworld import NavState


class TrainState(NamedTuple):
    params: dict
    opt_state: tuple
    env: NavState  # [E]
    obs: jax.Array  # f32[E, D]
    queue: procgen.MapBatch  # [E, Q]
    queue_pos: jax.Array  # i32[E], the next map of each world's queue
    ep_collisions: jax.Array  # i32[E], collisions of each world's running episode
    key: jax.Array
    update: jax.Array  # i32[], updates done


class Rollout(NamedTuple):
    obs: jax.Array  # f32[T, E, D]
    action: jax.Array  # i32[T, E]
    logp: jax.Array  # f32[T, E]
    value: jax.Array  # f32[T, E]
    reward: jax.Array  # f32[T, E], with gamma * V(true next obs) added at a time-out
    done: jax.Array  # bool[T, E], the episode ended (goal or time-out)
    terminated: jax.Array  # bool[T, E]
    collided: jax.Array  # bool[T, E]
    ep_collisions: jax.Array  # i32[T, E], the ended episode's collisions (where done)
    length: jax.Array  # i32[T, E], the ended episode's steps (where done)
    expert: jax.Array  # bool[T, E, 4], the belief planner's moves (NavWorld.planner_moves)


def time_limit(size, steps_per_cell: float):
    """i32[...]: the time limit of maps of ``size`` i32[..., 2]."""
    cells = (size[..., 0] * size[..., 1]).astype(jnp.float32)
    return jnp.ceil(steps_per_cell * cells).astype(jnp.int32)


def draw_stream(key, config: NavigatorConfig, count: int) -> procgen.MapBatch:
    """``count`` training maps (a multiple of twice the families), in a random order."""
    blocks = [(f, p) for f in config.families for p in procgen.PLACEMENTS]
    per = count // len(blocks)
    sizes = jnp.asarray(config.sizes, jnp.int32)
    batches = []
    for b, (family, placement) in enumerate(blocks):
        k_seed, k_size, k_d, k_e = jax.random.split(jax.random.fold_in(key, b), 4)
        side = jax.random.choice(k_size, sizes, (per,))
        batches.append(
            procgen.draw(
                procgen.training_seeds(k_seed, per),
                family,
                jnp.stack([side, side], -1),
                config.canvas,
                placement,
                jax.random.uniform(k_d, (per,), minval=config.density[0], maxval=config.density[1]),
                jax.random.uniform(k_e, (per,), minval=config.extra[0], maxval=config.extra[1]),
            )
        )
    maps = procgen.concat(batches)
    order = jax.random.permutation(jax.random.fold_in(key, len(blocks)), count)
    return jax.tree.map(lambda x: x[order], maps)


def gae(roll: Rollout, last_value, gamma: float, lam: float):
    """CALCULATE ADVANTAGE: GAE(lambda) over a ``[T, E]`` rollout, cut at every episode end.
    Returns ``(advantages, returns)``."""

    def back(carry, x):
        adv, next_value = carry
        reward, value, done = x
        keep = 1.0 - done
        delta = reward + gamma * next_value * keep - value
        adv = delta + gamma * lam * keep * adv
        return (adv, value), adv

    xs = (roll.reward, roll.value, roll.done.astype(jnp.float32))
    init = (jnp.zeros_like(last_value), last_value)
    _, adv = jax.lax.scan(back, init, xs, reverse=True)
    return adv, adv + roll.value


def ppo_loss(params, batch, config: NavigatorConfig, window: int):
    """The clipped surrogate, the value loss, the entropy bonus and the imitation term (the
    cross-entropy to the belief planner's move, where it has one) on one minibatch."""
    obs, action, old_logp, adv, returns, expert = batch
    logits, value = net.apply(params, obs, window)
    logp_all = jax.nn.log_softmax(logits)
    logp = jnp.take_along_axis(logp_all, action[:, None], -1)[:, 0]
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    ratio = jnp.exp(logp - old_logp)
    clipped = jnp.clip(ratio, 1 - config.clip, 1 + config.clip)
    policy_loss = -jnp.minimum(ratio * adv, clipped * adv).mean()
    value_loss = 0.5 * ((value - returns) ** 2).mean()
    entropy = -(jnp.exp(logp_all) * logp_all).sum(-1).mean()
    imitation = imitation_term(logp_all, expert, config.subgoal_ties)
    total = (
        policy_loss
        + config.vf_coef * value_loss
        - config.ent_coef * entropy
        + config.imitation * imitation
    )
    return total, (policy_loss, value_loss, entropy, imitation)


def imitation_term(logp_all, expert, ties: bool, valid=None):
    """The mean over the states where the planner has a move (and ``valid``) of
    ``-log P(the policy picks one of the planner's moves)``: the cross-entropy to the planner's
    move, and with ``ties`` (``subgoal_ties``: several moves may tie) a loss that any
    distribution over the tied moves minimises, leaving the choice among them to PPO."""
    has = expert.any(-1) if valid is None else expert.any(-1) & valid
    if ties:  # -1e9, not -inf: a state without a planner move stays finite (and masked out)
        expert_logp = jax.nn.logsumexp(jnp.where(expert, logp_all, -1e9), axis=-1)
    else:  # one move: its log-probability, read as it always was (the same bits)
        move = jnp.argmax(expert, -1)
        expert_logp = jnp.take_along_axis(logp_all, move[..., None], -1)[..., 0]
    return -jnp.where(has, expert_logp, 0.0).sum() / jnp.maximum(has.sum(), 1)


def ppo_epochs(optimizer, config: NavigatorConfig, window: int, carry, data, key):
    """``epochs`` passes over ``data`` (flat ``[E * T, ...]`` arrays) in ``minibatches``
    random minibatches each; ``carry`` is ``(params, opt_state)``. Returns the new carry and
    the loss terms of every minibatch."""
    n = data[0].shape[0]
    size = n // config.minibatches

    def minibatch(carry, idx):
        params, opt_state = carry
        batch = jax.tree.map(lambda x: x[idx], data)
        grads, terms = jax.grad(ppo_loss, has_aux=True)(params, batch, config, window)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), terms

    def epoch(carry, k):
        idx = jax.random.permutation(k, n).reshape(config.minibatches, size)
        return jax.lax.scan(minibatch, carry, idx)

    return jax.lax.scan(epoch, carry, jax.random.split(key, config.epochs))


def rollout_metrics(roll: Rollout, terms) -> dict:
    """What one update logs: the episodes that ended in its rollout and its loss terms."""
    per = jnp.maximum(roll.done.sum(), 1)
    return {
        "episodes": roll.done.sum(),
        "success": roll.terminated.sum() / per,
        "collisions_per_episode": (roll.ep_collisions * roll.done).sum() / per,
        "steps_per_episode": (roll.length * roll.done).sum() / per,
        "collision_rate": roll.collided.mean(),
        "policy_loss": terms[0].mean(),
        "value_loss": terms[1].mean(),
        "entropy": terms[2].mean(),
        "imitation_loss": terms[3].mean(),
        "agrees_with_planner": jnp.take_along_axis(roll.expert, roll.action[..., None], -1).mean(),
    }


def timeout_value(policy, params, next_obs, trunc):
    """f32[E]: the value of each world's true next observation where it timed out (``trunc``),
    0 elsewhere. Most rollout steps end no world's time, so the forward pass runs only in a
    step where one does; the rewards are the same as with it every step (elsewhere it is
    multiplied by zero)."""
    return jax.lax.cond(
        trunc.any(),
        lambda o: policy(params, o)[1],
        lambda o: jnp.zeros(trunc.shape, jnp.float32),
        next_obs,
    )


def make_optimizer(config: NavigatorConfig):
    """Global-norm clipping, then Adam with the rate annealed linearly to 0 over the run."""
    total = config.updates * config.epochs * config.minibatches
    schedule = optax.linear_schedule(config.lr, 0.0, total)
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm), optax.adam(schedule, eps=1e-5)
    )


def make_trainer(config: NavigatorConfig):
    """``(init, update)``: ``init(key) -> TrainState``; ``update(state) -> (state, metrics)``."""
    world, env_params = config.world, config.params
    window, extras = world.window, world.extras
    optimizer = make_optimizer(config)
    E, T, Q = config.envs, config.n_steps, config.queue

    def policy(params, obs):
        return net.apply(params, obs, window)

    def new_queue(key):
        maps = draw_stream(key, config, E * Q)
        return jax.tree.map(lambda x: x.reshape(E, Q, *x.shape[1:]), maps)

    def reset_from(queue, pos):
        """Each world's episode on map ``pos`` (mod Q) of its queue."""
        m = jax.tree.map(lambda x: x[jnp.arange(E), pos % Q], queue)
        limit = time_limit(m.size, config.steps_per_cell)
        return jax.vmap(world.reset)(m.obstacles, m.size, m.start, m.goal, m.optimal, limit)

    def init(key) -> TrainState:
        k_net, k_maps, key = jax.random.split(key, 3)
        params = net.init(k_net, window, extras, config.conv, config.hidden)
        queue = new_queue(k_maps)
        obs, env = reset_from(queue, jnp.zeros(E, jnp.int32))
        ones, zeros = jnp.ones(E, jnp.int32), jnp.zeros(E, jnp.int32)
        opt_state = optimizer.init(params)
        return TrainState(params, opt_state, env, obs, queue, ones, zeros, key, jnp.int32(0))

    def env_step(carry, key):
        """COLLECT ONE STEP of every world (auto-reset onto its queue)."""
        params, env, obs, queue, pos, ep_coll = carry
        logits, value = policy(params, obs)
        expert = jax.vmap(world.planner_moves)(env)
        action = jax.random.categorical(key, logits)
        logp = jax.nn.log_softmax(logits)[jnp.arange(E), action]
        next_obs, nxt, reward, term, trunc, info = jax.vmap(world.step, (0, 0, None))(
            env, action, env_params
        )
        # A time-out is not an end: bootstrap from the value of the true next observation.
        reward = reward + config.gamma * trunc * timeout_value(policy, params, next_obs, trunc)
        done = term | trunc
        coll = ep_coll + info["collided"]
        reset_obs, reset_env = reset_from(queue, pos)
        pick = lambda a, b: jnp.where(done.reshape(-1, *[1] * (a.ndim - 1)), a, b)  # noqa: E731
        env2 = jax.tree.map(pick, reset_env, nxt)
        obs2 = pick(reset_obs, next_obs)
        step = Rollout(
            obs, action, logp, value, reward, done, term, info["collided"], coll, nxt.t, expert
        )
        carry = (params, env2, obs2, queue, pos + done, jnp.where(done, 0, coll))
        return carry, step

    def update(state: TrainState):
        key, k_maps, k_roll, k_perm = jax.random.split(state.key, 4)
        # Fresh maps for this update's resets (the running episodes keep their maps).
        queue = new_queue(k_maps)
        first = jnp.zeros(E, jnp.int32)
        carry = (state.params, state.env, state.obs, queue, first, state.ep_collisions)
        carry, roll = jax.lax.scan(env_step, carry, jax.random.split(k_roll, T))
        _, env, obs, _, pos, ep_coll = carry
        _, last_value = policy(state.params, obs)
        adv, returns = gae(roll, last_value, config.gamma, config.gae_lambda)

        # UPDATE NETWORK: epochs x minibatches of the clipped surrogate.
        flat = lambda x: x.reshape(E * T, *x.shape[2:])  # noqa: E731
        data = tuple(flat(x) for x in (roll.obs, roll.action, roll.logp, adv, returns, roll.expert))
        (params, opt_state), terms = ppo_epochs(
            optimizer, config, window, (state.params, state.opt_state), data, k_perm
        )
        metrics = rollout_metrics(roll, terms)
        new = TrainState(params, opt_state, env, obs, queue, pos, ep_coll, key, state.update + 1)
        return new, metrics

    return init, update


def greedy(params: dict, obs, window: int):
    """The most probable action for ``obs`` f32[..., D]."""
    logits, _ = net.apply(params, obs, window)
    return jnp.argmax(logits, -1).astype(jnp.int32)
