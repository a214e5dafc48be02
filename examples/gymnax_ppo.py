"""PPO written only against gymnax's API, in the single-file style of PureJaxRL's ``ppo.py``,
trained on gridnav's world through ``gridnav.make``. It knows nothing of gridnav beyond the id.

    python examples/gymnax_ppo.py          # trains on the paper map, prints the greedy outcome

The whole training run (rollouts, GAE, minibatch epochs) is one jitted function of a PRNG key,
so ``jax.vmap(train)(keys)`` trains many seeds at once. Time-outs are bootstrapped from
``info["final_observation"]`` (gymnax >= 1.1 separates terminated from truncated), and only a
termination cuts the value target.
"""

from __future__ import annotations

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.linen.initializers import constant, variance_scaling
from flax.training.train_state import TrainState
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper

import gridnav

CONFIG = {
    "LR": 2.5e-3,
    "NUM_ENVS": 16,
    "NUM_STEPS": 64,
    "TOTAL_TIMESTEPS": 200_000,
    "UPDATE_EPOCHS": 4,
    "NUM_MINIBATCHES": 4,
    "GAMMA": 0.99,
    "GAE_LAMBDA": 0.95,
    "CLIP_EPS": 0.2,
    "ENT_COEF": 0.01,
    "VF_COEF": 0.5,
    "MAX_GRAD_NORM": 0.5,
    "ENV_NAME": "GridNav-v0",
    "ANNEAL_LR": True,
}


def scaled(gain: float):
    """Normal init with variance gain**2 / fan_in. PureJaxRL uses orthogonal init here, but a QR
    decomposition batched under ``jax.vmap`` (many seeds at once) can deadlock XLA's CPU thread
    pool on a 2-core machine; this keeps PureJaxRL's gains without the QR."""
    return variance_scaling(gain**2, "fan_in", "truncated_normal")


class ActorCritic(nn.Module):
    action_dim: int

    @nn.compact
    def __call__(self, x):
        def trunk(x):
            x = nn.tanh(nn.Dense(64, kernel_init=scaled(np.sqrt(2)))(x))
            return nn.tanh(nn.Dense(64, kernel_init=scaled(np.sqrt(2)))(x))

        logits = nn.Dense(self.action_dim, kernel_init=scaled(0.01), bias_init=constant(0))(
            trunk(x)
        )
        value = nn.Dense(1, kernel_init=scaled(1.0), bias_init=constant(0))(trunk(x))
        return logits, jnp.squeeze(value, axis=-1)


class Transition(NamedTuple):
    done: jax.Array
    terminated: jax.Array
    action: jax.Array
    value: jax.Array
    next_value: jax.Array  # V of the true next observation (the final one at an episode end)
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array


def _log_prob(logits, action):
    return jnp.take_along_axis(jax.nn.log_softmax(logits), action[..., None], -1)[..., 0]


def _entropy(logits):
    logp = jax.nn.log_softmax(logits)
    return -(jnp.exp(logp) * logp).sum(-1)


def make_train(config, **env_kwargs):
    config = dict(config)
    config["NUM_UPDATES"] = config["TOTAL_TIMESTEPS"] // config["NUM_STEPS"] // config["NUM_ENVS"]
    config["MINIBATCH_SIZE"] = config["NUM_ENVS"] * config["NUM_STEPS"] // config["NUM_MINIBATCHES"]
    env, env_params = gridnav.make(config["ENV_NAME"], **env_kwargs)
    env = LogWrapper(FlattenObservationWrapper(env))
    network = ActorCritic(env.action_space(env_params).n)

    def linear_schedule(count):
        updates = count // (config["NUM_MINIBATCHES"] * config["UPDATE_EPOCHS"])
        return config["LR"] * (1.0 - updates / config["NUM_UPDATES"])

    def train(rng):
        rng, init_rng = jax.random.split(rng)
        params = network.init(init_rng, jnp.zeros(env.observation_space(env_params).shape))
        lr = linear_schedule if config["ANNEAL_LR"] else config["LR"]
        tx = optax.chain(
            optax.clip_by_global_norm(config["MAX_GRAD_NORM"]), optax.adam(lr, eps=1e-5)
        )
        train_state = TrainState.create(apply_fn=network.apply, params=params, tx=tx)
        rng, reset_rng = jax.random.split(rng)
        reset_rng = jax.random.split(reset_rng, config["NUM_ENVS"])
        obsv, env_state = jax.vmap(env.reset, in_axes=(0, None))(reset_rng, env_params)

        def _update_step(runner_state, unused):
            def _env_step(runner_state, unused):
                train_state, env_state, last_obs, rng = runner_state
                rng, act_rng, step_rng = jax.random.split(rng, 3)
                logits, value = network.apply(train_state.params, last_obs)
                action = jax.random.categorical(act_rng, logits)
                log_prob = _log_prob(logits, action)
                step_rng = jax.random.split(step_rng, config["NUM_ENVS"])
                obsv, env_state, reward, terminated, truncated, info = jax.vmap(
                    env.step, in_axes=(0, 0, 0, None)
                )(step_rng, env_state, action, env_params)
                _, next_value = network.apply(train_state.params, info["final_observation"])
                done = jnp.logical_or(terminated, truncated)
                transition = Transition(
                    done, terminated, action, value, next_value, reward, log_prob, last_obs
                )
                return (train_state, env_state, obsv, rng), (transition, info)

            runner_state, (traj, info) = jax.lax.scan(
                _env_step, runner_state, None, config["NUM_STEPS"]
            )

            def _gae(carry, t):
                delta = t.reward + config["GAMMA"] * t.next_value * (1 - t.terminated) - t.value
                carry = delta + config["GAMMA"] * config["GAE_LAMBDA"] * (1 - t.done) * carry
                return carry, carry

            _, advantages = jax.lax.scan(
                _gae, jnp.zeros_like(traj.value[0]), traj, reverse=True, unroll=16
            )
            targets = advantages + traj.value

            def _update_epoch(update_state, unused):
                def _update_minibatch(train_state, batch):
                    traj, gae, targets = batch

                    def _loss_fn(params):
                        logits, value = network.apply(params, traj.obs)
                        log_prob = _log_prob(logits, traj.action)
                        v_clipped = traj.value + (value - traj.value).clip(
                            -config["CLIP_EPS"], config["CLIP_EPS"]
                        )
                        value_loss = (
                            0.5
                            * jnp.maximum(
                                jnp.square(value - targets), jnp.square(v_clipped - targets)
                            ).mean()
                        )
                        ratio = jnp.exp(log_prob - traj.log_prob)
                        adv = (gae - gae.mean()) / (gae.std() + 1e-8)
                        actor_loss = -jnp.minimum(
                            ratio * adv,
                            jnp.clip(ratio, 1 - config["CLIP_EPS"], 1 + config["CLIP_EPS"]) * adv,
                        ).mean()
                        entropy = _entropy(logits).mean()
                        return (
                            actor_loss
                            + config["VF_COEF"] * value_loss
                            - config["ENT_COEF"] * entropy
                        )

                    grads = jax.grad(_loss_fn)(train_state.params)
                    return train_state.apply_gradients(grads=grads), None

                train_state, traj, advantages, targets, rng = update_state
                rng, perm_rng = jax.random.split(rng)
                batch_size = config["MINIBATCH_SIZE"] * config["NUM_MINIBATCHES"]
                permutation = jax.random.permutation(perm_rng, batch_size)
                batch = jax.tree.map(
                    lambda x: x.reshape((batch_size,) + x.shape[2:]), (traj, advantages, targets)
                )
                shuffled = jax.tree.map(lambda x: jnp.take(x, permutation, axis=0), batch)
                minibatches = jax.tree.map(
                    lambda x: x.reshape([config["NUM_MINIBATCHES"], -1] + list(x.shape[1:])),
                    shuffled,
                )
                train_state, _ = jax.lax.scan(_update_minibatch, train_state, minibatches)
                return (train_state, traj, advantages, targets, rng), None

            train_state, env_state, last_obs, rng = runner_state
            update_state = (train_state, traj, advantages, targets, rng)
            update_state, _ = jax.lax.scan(
                _update_epoch, update_state, None, config["UPDATE_EPOCHS"]
            )
            train_state, rng = update_state[0], update_state[-1]
            metric = {
                "returned_episode_lengths": info["returned_episode_lengths"],
                "returned_episode": info["returned_episode"],
            }
            return (train_state, env_state, last_obs, rng), metric

        rng, _rng = jax.random.split(rng)
        runner_state = (train_state, env_state, obsv, _rng)
        runner_state, metric = jax.lax.scan(_update_step, runner_state, None, config["NUM_UPDATES"])
        return {"runner_state": runner_state, "metrics": metric}

    return env, env_params, network, train


def greedy_rollout(env, env_params, network, params, key, max_steps=None):
    """The greedy episode from the start: (cells visited, reached the goal). gymnax API only."""
    obs, state = env.reset(key, env_params)
    limit = max_steps or int(env_params.max_steps_in_episode)
    cells = [tuple(int(v) for v in state.env_state.pos)]
    for _ in range(limit):
        logits, _ = network.apply(params, obs)
        key, step_key = jax.random.split(key)
        obs, state, _, terminated, truncated, info = env.step(
            step_key, state, jnp.argmax(logits), env_params
        )
        cells.append(tuple(int(v) for v in info["position"]))
        if bool(terminated) or bool(truncated):
            return cells, bool(info["reached_goal"])
    return cells, False


if __name__ == "__main__":
    env, env_params, network, train = make_train(CONFIG)
    out = jax.jit(train)(jax.random.key(0))
    params = out["runner_state"][0].params
    cells, reached = greedy_rollout(env, env_params, network, params, jax.random.key(1))
    print(f"greedy episode: {len(cells) - 1} moves, reached the goal: {reached}")
