"""Tests of the sensing action masks (gridnav.world.masks) and of safe DQN and PPO.

The mask must agree exactly with the env: a move it allows never collides and every move that
does not collide is allowed (a property test against ``env.step``'s ``info["collided"]``). Safe
learners must never collide while training or in evaluation, and a learner with the mask off must
run the same program as before.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gridnav.agents.dqn import DQN, DQNConfig, SafeDQNConfig
from gridnav.agents.ppo import PPO, PPOConfig, Rollout, SafePPOConfig
from gridnav.experiments.runner import train
from gridnav.world.actions import Action
from gridnav.world.env import EnvState, GridNavEnv
from gridnav.world.maps import GridMap, paper_map
from gridnav.world.masks import (
    MASKED_LOGIT,
    allowed_actions,
    allowed_from_occupancy,
    mask_logits,
    masked_argmax,
    random_allowed,
)

SHAPES = ((2, 3), (5, 5), (7, 4))  # (width, height): few shapes, so few compilations


def _state(x, y):
    return EnvState(
        pos=jnp.array([x, y], jnp.int32), t=jnp.zeros((), jnp.int32), heading=jnp.int32(-1)
    )


@functools.cache
def _checker(width: int, height: int, connectivity: int):
    """A jitted ``(obstacles, pos) -> (mask, collided[A], mask from obs, masks in other modes)``."""
    envs = {mode: GridNavEnv(width, height, connectivity, mode) for mode in ("local", "onehot")}
    env = envs["local"]
    base = env.make_params(GridMap(np.zeros((height, width), bool), (0, 0), (width - 1, 0)))
    key = jax.random.key(0)

    def check(obstacles, pos):
        params = env.with_obstacles(base, obstacles)
        state = EnvState(pos=pos, t=jnp.zeros((), jnp.int32), heading=jnp.int32(-1))
        obs = env.observe(state, params)
        mask = allowed_actions(env, obs, state, params)
        collided = jax.vmap(lambda a: env.step(key, state, a, params)[5]["collided"])(
            jnp.arange(env.num_actions)
        )
        from_obs = allowed_from_occupancy(obs[4:12] > 0.5, connectivity)
        onehot = envs["onehot"]
        other = allowed_actions(onehot, onehot.observe(state, params), state, params)
        return mask, collided, from_obs, other

    return jax.jit(check)


@st.composite
def worlds(draw):
    """A random obstacle layout (any density), a robot cell anywhere on it and a connectivity."""
    width, height = draw(st.sampled_from(SHAPES))
    connectivity = draw(st.sampled_from((4, 8)))
    cells = draw(st.lists(st.booleans(), min_size=width * height, max_size=width * height))
    obstacles = np.array(cells, bool).reshape(height, width)
    x = draw(st.integers(0, width - 1))
    y = draw(st.integers(0, height - 1))
    return obstacles, (x, y), connectivity


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=200)
@given(worlds())
def test_mask_allows_exactly_the_moves_that_do_not_collide(world):
    obstacles, (x, y), connectivity = world
    h, w = obstacles.shape
    check = _checker(w, h, connectivity)
    mask, collided, from_obs, other = (
        np.asarray(a) for a in check(jnp.asarray(obstacles), jnp.array([x, y], jnp.int32))
    )
    assert mask.shape == (connectivity,)
    np.testing.assert_array_equal(mask, ~collided)
    # The same mask from the `local` observation's 8 occupancy bits, and in another mode.
    np.testing.assert_array_equal(from_obs, mask)
    np.testing.assert_array_equal(other, mask)


@functools.partial(jax.jit, static_argnums=0)
def _allowed(env, state, params):
    return allowed_actions(env, None, state, params)


def test_mask_by_hand_walls_obstacles_and_corners():
    # 3x3, obstacle at (1, 0): from (0, 0) UP is free, RIGHT hits the obstacle, DOWN and LEFT
    # leave the grid, and UP_RIGHT to the free (1, 1) would cut the blocked corner (1, 0).
    obstacles = np.zeros((3, 3), bool)
    obstacles[0, 1] = True
    for connectivity, want in (
        (4, [True, False, False, False]),
        (8, [True, False, False, False, False, False, False, False]),
    ):
        env = GridNavEnv(3, 3, connectivity)
        params = env.make_params(GridMap(obstacles, (0, 0), (2, 2), connectivity))
        mask = _allowed(env, _state(0, 0), params)
        np.testing.assert_array_equal(np.asarray(mask), want)
    # From the centre (1, 1) on the same map: only DOWN and the two lower diagonals are lost.
    env = GridNavEnv(3, 3, 8)
    params = env.make_params(GridMap(obstacles, (0, 0), (2, 2), 8))
    mask = np.asarray(_allowed(env, _state(1, 1), params))
    blocked = {Action.DOWN, Action.DOWN_RIGHT, Action.DOWN_LEFT}
    np.testing.assert_array_equal(mask, [a not in blocked for a in Action])


def test_masked_argmax_skips_disallowed_maximum():
    q = jnp.array([[1.0, 5.0, 2.0, 0.0], [3.0, 2.0, 1.0, 0.0]])
    allowed = jnp.array([[True, False, True, True], [False, True, True, False]])
    np.testing.assert_array_equal(np.asarray(masked_argmax(q, allowed)), [2, 1])


def test_random_allowed_is_uniform_over_allowed_moves():
    allowed = jnp.array([True, False, True, True, False, False, False, True])
    draws = jax.vmap(random_allowed, in_axes=(0, None))(jnp.arange(4000, dtype=jnp.uint32), allowed)
    counts = np.bincount(np.asarray(draws), minlength=8)
    np.testing.assert_array_equal(counts, [1000, 0, 1000, 1000, 0, 0, 0, 1000])


def test_masked_logits_give_probability_zero_and_finite_entropy():
    logits = jnp.array([0.3, 50.0, -1.0, 2.0])
    allowed = jnp.array([True, False, True, True])
    masked = mask_logits(logits, allowed)
    p = jax.nn.softmax(masked)
    logp = jax.nn.log_softmax(masked)
    assert float(masked[1]) == MASKED_LOGIT
    assert float(p[1]) == 0.0
    np.testing.assert_allclose(np.asarray(p[np.array([0, 2, 3])]).sum(), 1.0, rtol=1e-6)
    entropy = -jnp.sum(p * logp)
    # the entropy of the three allowed moves alone: the masked one adds 0 * log 0 = 0, not NaN
    kept = np.array([0.3, -1.0, 2.0])
    q = np.exp(kept - kept.max()) / np.exp(kept - kept.max()).sum()
    assert float(entropy) == pytest.approx(-(q * np.log(q)).sum(), rel=1e-5)


# ---------------------------------------------------------------------------------------------
# Safe learners: the masked loss ignores disallowed moves
# ---------------------------------------------------------------------------------------------

ENV = GridNavEnv(5, 5, 4)
ALLOWED = jnp.array([[True, True, False, False]] * 6)  # f32 batch of 6, actions 2 and 3 masked


def _bump_last_bias(layers, actions, amount):
    layers = [dict(layer) for layer in layers]
    layers[-1]["b"] = layers[-1]["b"].at[jnp.array(actions)].add(amount)
    return layers


@pytest.mark.slow
def test_safe_dqn_target_maximises_over_allowed_moves_only():
    next_obs = jax.random.uniform(jax.random.key(1), (6, 12))
    reward, terminated = jnp.zeros(6), jnp.zeros(6)
    for double in (False, True):
        dqn = DQN(ENV, DQNConfig(safe=True, double=double, gamma=0.5))
        params = dqn.init_params(jax.random.key(0))
        # Disallowed moves valued far above the rest: a masked target must not see them.
        high = {"q": _bump_last_bias(params["q"], [2, 3], 100.0)}
        td_target = jax.jit(dqn.td_target)
        masked = td_target(high, high, reward, next_obs, terminated, ALLOWED)
        want = 0.5 * dqn.q_values(high, next_obs)[:, :2].max(axis=-1)
        np.testing.assert_allclose(np.asarray(masked), np.asarray(want), rtol=1e-6)
        plain = td_target(high, high, reward, next_obs, terminated)
        assert np.all(np.asarray(plain) > np.asarray(masked) + 10)


@pytest.mark.slow
def test_safe_ppo_loss_does_not_depend_on_disallowed_logits():
    key = jax.random.key(2)
    obs = jax.random.uniform(key, (6, 12))
    batch = Rollout(
        obs=obs,
        action=jnp.array([0, 1, 0, 1, 1, 0]),
        logp=jnp.full(6, -0.7),
        value=jnp.zeros(6),
        reward=jnp.zeros(6),
        next_value=jnp.zeros(6),
        terminated=jnp.zeros(6),
        done=jnp.zeros(6),
        allowed=ALLOWED,
    )
    adv, ret = jnp.arange(6.0) - 2.5, jnp.ones(6)
    losses = {}
    for safe in (True, False):
        ppo = PPO(ENV, PPOConfig(safe=safe, bump_escape=False))  # no mask but safe's
        params = ppo.init_params(jax.random.key(3))
        bumped = dict(params, actor=_bump_last_bias(params["actor"], [2, 3], 3.0))
        loss = jax.jit(ppo.loss)
        losses[safe] = (float(loss(params, batch, adv, ret)), float(loss(bumped, batch, adv, ret)))
        grads = jax.jit(jax.grad(ppo.loss))(params, batch, adv, ret)
        assert all(np.isfinite(np.asarray(g)).all() for g in jax.tree.leaves(grads))
    assert losses[True][0] == losses[True][1]
    assert losses[False][0] != losses[False][1]


# ---------------------------------------------------------------------------------------------
# Safe learners on the paper map: zero collisions; the mask off changes nothing
# ---------------------------------------------------------------------------------------------

EXPERIMENTS, EPISODES = 10, 30
# learner, its config, and the config of its masked method ("DQN+mask", "PPO+mask")
CONFIGS = {"dqn": (DQN, DQNConfig, SafeDQNConfig), "ppo": (PPO, PPOConfig, SafePPOConfig)}


@pytest.fixture(scope="module")
def paper_runs():
    """Per learner: its masked method, the default config (no config given) and the masked
    method's config with the mask switched off."""
    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    runs = {}
    for name, (cls, _, safe_cls) in CONFIGS.items():
        runs[name] = {
            label: train(cls(env, config), params, EXPERIMENTS, EPISODES, seed=0)
            for label, config in (
                ("safe", safe_cls()),
                ("default", None),
                ("off", safe_cls(safe=False)),
            )
        }
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("name", CONFIGS)
def test_safe_learner_never_collides_and_unsafe_one_does(paper_runs, name):
    runs = paper_runs[name]
    safe, default = runs["safe"], runs["default"]
    assert safe.collisions.shape == (EXPERIMENTS, EPISODES)
    assert int(safe.collisions.sum()) == 0
    assert int(safe.eval_collisions.sum()) == 0
    assert safe.success.any()  # it still gets somewhere
    assert default.collisions.sum(axis=1).min() >= 20  # every unmasked experiment collides


@pytest.mark.slow
@pytest.mark.parametrize("name", CONFIGS)
def test_mask_off_gives_the_default_records(paper_runs, name):
    # The masked method's config with the mask off is another config (another class, whose
    # default is safe=True) than the learner's default; the mask must be all that tells them
    # apart, so switching it off must run the default program, draw for draw.
    _, config_cls, safe_cls = CONFIGS[name]
    assert config_cls().safe is False and safe_cls().safe is True
    assert safe_cls(safe=False) != config_cls()
    default, off = paper_runs[name]["default"], paper_runs[name]["off"]
    for field in ("returns", "lengths", "collisions", "success", "env_steps", "eval_collisions"):
        np.testing.assert_array_equal(getattr(off, field), getattr(default, field), err_msg=field)
    assert off.paths == default.paths


@pytest.mark.parametrize("config_cls", [DQNConfig, PPOConfig])
@pytest.mark.parametrize("value", [1, "yes", None])
def test_safe_must_be_a_bool(config_cls, value):
    with pytest.raises(ValueError, match=r"^safe: got .*allowed true or false"):
        config_cls(safe=value)
