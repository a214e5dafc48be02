"""The Gymnasium adapter: identity with the JAX core, the API checkers, rendering, seeding."""

from __future__ import annotations

import functools
import inspect
import subprocess
import sys
import warnings
from dataclasses import fields

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import gridnav
from gridnav.world import gym_env
from gridnav.world.env import GridNavEnv, WorldConfig, auto_reset
from gridnav.world.gym_env import GridNavGymEnv
from gridnav.world.mapfiles import format_ascii, parse_ascii
from gridnav.world.maps import generate_map, paper_map

KEY = jax.random.key(0)
IDS = tuple(gridnav.GYM_IDS)


# ---------------------------------------------------------------------------- identity
@functools.partial(jax.jit, static_argnums=0)
def reference(env: GridNavEnv, params, actions):
    """The core run over ``actions`` with auto-reset: per step the pre-reset outputs and the
    observation the next step starts from."""

    def body(carry, action):
        _, state = carry
        obs, state, reward, terminated, truncated, info = env.step(KEY, state, action, params)
        next_obs, next_state = auto_reset(env, KEY, params, obs, state, terminated | truncated)
        return (next_obs, next_state), (obs, reward, terminated, truncated, info, next_obs)

    first = env.reset(KEY, params)
    _, out = jax.lax.scan(body, first, actions)
    return first[0], out


# Static configurations (width, height, connectivity, observation): each is one compilation.
FAST_CONFIGS = [(3, 3, 4, "local"), (3, 5, 8, "onehot"), (5, 3, 8, "grid")]
SLOW_CONFIGS = [
    (2, 2, 4, "local"),
    (3, 2, 8, "local"),
    (4, 4, 4, "onehot"),
    (4, 4, 8, "grid"),
    (5, 3, 4, "grid"),
    (10, 10, 8, "local"),
    (6, 6, 8, "onehot"),
    (2, 5, 4, "onehot"),
    (7, 3, 8, "grid"),
    (12, 9, 8, "local"),
]


def check_identity(configs, maps_per_config):
    """Run adapter and core side by side over random maps, rewards and action sequences."""
    seen = {"reached_goal": 0, "truncated": 0, "collided": 0, "terminal_collision": 0}
    for k, (width, height, connectivity, observation) in enumerate(configs):
        for j in range(maps_per_config):
            seed = 100 * k + j
            check_one_map(seed, width, height, connectivity, observation, seen)
    # the random runs really covered every kind of step
    assert all(count > 0 for count in seen.values()), seen


def check_one_map(seed, width, height, connectivity, observation, seen):
    rng = np.random.default_rng(seed)
    grid_map = generate_map(seed, width, height, connectivity=connectivity)
    world = WorldConfig(
        shaping=float(rng.choice([0.0, 0.5])),
        gamma=float(rng.choice([0.9, 1.0])),
        collision_terminal=bool(rng.random() < 0.3),
        max_steps=int(rng.integers(3, 40)),
    )
    genv = GridNavGymEnv(grid_map, observation, world=world)
    core = GridNavEnv.for_map(grid_map, observation)
    params = core.make_params(grid_map, world)
    # random moves, biased up and right (towards the goal) so that episodes also succeed
    bias = np.array([3, 3, 1, 1, 3, 1, 1, 1][:connectivity], float)
    actions = rng.choice(connectivity, size=150, p=bias / bias.sum())
    first, (obs_r, rew_r, term_r, trunc_r, info_r, next_r) = jax.device_get(
        reference(core, params, jnp.asarray(actions, jnp.int32))
    )
    obs, info = genv.reset(seed=seed)
    np.testing.assert_array_equal(obs, first)
    assert info == {"collided": False, "reached_goal": False, "position": grid_map.start}
    for i, action in enumerate(actions):
        where = f"map seed {seed}, step {i}"
        obs, reward, terminated, truncated, info = genv.step(int(action))
        assert obs.dtype == np.float32 and obs.shape == core.observation_shape, where
        assert genv.observation_space.contains(obs), where
        np.testing.assert_allclose(obs, obs_r[i], rtol=0, atol=1e-7, err_msg=where)
        assert type(reward) is float and reward == pytest.approx(rew_r[i], abs=1e-6), where
        assert type(terminated) is bool and terminated == bool(term_r[i]), where
        assert type(truncated) is bool and truncated == bool(trunc_r[i]), where
        assert info == {
            "collided": bool(info_r["collided"][i]),
            "reached_goal": bool(info_r["reached_goal"][i]),
            "position": tuple(int(v) for v in info_r["position"][i]),
        }, where
        seen["collided"] += info["collided"]
        seen["terminal_collision"] += terminated and info["collided"]
        seen["reached_goal"] += terminated and info["reached_goal"]
        if terminated or truncated:
            seen["truncated"] += truncated
            obs, info = genv.reset()
            np.testing.assert_array_equal(obs, next_r[i], err_msg=where)
            assert info["position"] == grid_map.start


@pytest.mark.slow
def test_step_for_step_identity_with_the_jax_core():
    check_identity(FAST_CONFIGS, maps_per_config=2)


@pytest.mark.slow
def test_step_for_step_identity_many_maps():
    check_identity(SLOW_CONFIGS, maps_per_config=4)


def test_step_is_compiled_once_per_shape():
    first = GridNavGymEnv(generate_map(0, 5, 4))
    first.reset(seed=0)
    first.step(0)
    compiled = gym_env._step._cache_size()
    for seed in range(1, 4):  # other maps and rewards, same shape: no new compilation
        env = GridNavGymEnv(generate_map(seed, 5, 4), shaping=0.5, max_steps=seed + 2)
        env.reset(seed=seed)
        for action in [0, 1, np.int64(2), np.array(3)]:
            env.step(action)
    assert gym_env._step._cache_size() == compiled


# ---------------------------------------------------------------------------- checkers
def no_warnings(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    messages = [str(w.message) for w in caught]
    assert messages == []


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("observation", ["local", "onehot", "grid"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "ansi"])
def test_gymnasium_check_env_has_no_warnings(env_id, observation, render_mode):
    env = gym.make(env_id, observation=observation, render_mode=render_mode)
    no_warnings(check_env, env.unwrapped)


def test_gymnasium_check_env_eight_connected_with_shaping():
    env = gym.make(IDS[0], connectivity=8, shaping=1.0, collision_terminal=True, max_steps=3)
    assert env.action_space == spaces.Discrete(8)
    no_warnings(check_env, env.unwrapped)


@pytest.mark.slow
@pytest.mark.parametrize("observation", ["local", "onehot"])
def test_stable_baselines3_check_env_has_no_warnings(observation):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(IDS[0], observation=observation, connectivity=8)
    no_warnings(sb3_checker.check_env, env, warn=True)
    no_warnings(sb3_checker.check_env, GridNavGymEnv(observation=observation), warn=True)


@pytest.mark.slow
def test_stable_baselines3_check_env_grid_only_warns_about_images():
    """SB3 treats a 3-D Box as an image and asks for uint8 pixels; the float grid is otherwise
    clean (the adapter keeps the core's float32 encoding)."""
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(IDS[0], observation="grid")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    messages = [str(w.message) for w in caught]
    assert messages, "expected SB3's image-space warnings for the 3-D grid observation"
    assert all("image" in m.lower() for m in messages), messages


# ---------------------------------------------------------------------------- make and spaces
def test_both_ids_are_registered_and_make_works():
    for env_id in IDS:
        assert env_id in gym.registry
        assert gym.registry[env_id].entry_point == "gridnav.world.gym_env:GridNavGymEnv"
        env = gym.make(env_id)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (12,)
        assert env.unwrapped.grid_map == paper_map()
        assert env.action_space == spaces.Discrete(4)
        env.close()


def test_make_kwargs_configure_everything():
    custom = generate_map(3, 6, 5, connectivity=8)
    world = {
        "goal_reward": 2.0,
        "step_cost": 0.5,
        "collision_penalty": 0.25,
        "potential": "manhattan",
        "shaping": 0.1,
        "gamma": 0.9,
        "collision_terminal": True,
        "max_steps": 11,
    }
    env = gym.make(
        "gridnav/GridNav-v0", map=custom, observation="grid", render_mode="ansi", **world
    ).unwrapped
    assert env.grid_map == custom
    assert env.action_space == spaces.Discrete(8)
    assert env.observation_space.shape == (3, 5, 6)
    assert env.world == WorldConfig(**world)
    assert int(env.params.max_steps) == 11
    assert env.render_mode == "ansi"


def test_constructor_covers_every_world_config_field():
    names = set(inspect.signature(GridNavGymEnv).parameters)
    assert {f.name for f in fields(WorldConfig)} <= names


def test_world_argument_and_single_fields():
    env = GridNavGymEnv(world=WorldConfig(step_cost=0.3, max_steps=9), max_steps=4)
    assert env.world.step_cost == 0.3 and env.world.max_steps == 4


def test_connectivity_override_rebuilds_the_map():
    four = generate_map(5, 6, 6)
    env = GridNavGymEnv(four, connectivity=8)
    assert env.action_space.n == 8
    assert env.grid_map.connectivity == 8
    np.testing.assert_array_equal(env.grid_map.obstacles, four.obstacles)
    assert GridNavGymEnv("paper", connectivity=8).grid_map == paper_map(8)


def test_local_observation_space_bounds():
    env = GridNavGymEnv()
    box = env.observation_space
    assert box.dtype == np.float32 and box.shape == (12,)
    np.testing.assert_array_equal(box.low, [0, 0, -1, -1] + [0] * 8)
    np.testing.assert_array_equal(box.high, [1] * 12)


@pytest.mark.parametrize(("observation", "shape"), [("onehot", (100,)), ("grid", (3, 10, 10))])
def test_other_observation_spaces(observation, shape):
    env = GridNavGymEnv(observation=observation)
    assert env.observation_space == spaces.Box(0.0, 1.0, shape, np.float32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == shape and obs.dtype == np.float32
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"map": "no-such-map"}, "map"),
        ({"map": 7}, "map"),
        ({"observation": "pixels"}, "observation"),
        ({"connectivity": 6}, "connectivity"),
        ({"gamma": 0.0}, "gamma"),
        ({"goal_reward": float("nan")}, "goal_reward"),
        ({"max_steps": 0}, "max_steps"),
        ({"world": {"gamma": 0.5}}, "world"),
        ({"render_mode": "human"}, "render_mode"),
        ({"cell_pixels": 0}, "cell_pixels"),
    ],
)
def test_bad_constructor_arguments_raise_value_error(kwargs, field):
    with pytest.raises(ValueError, match=field):
        GridNavGymEnv(**kwargs)


def test_reset_rejects_unknown_options():
    with pytest.raises(ValueError, match="options"):
        GridNavGymEnv().reset(seed=0, options={"start": (1, 1)})


def test_step_before_reset_raises():
    with pytest.raises(gym.error.ResetNeeded):
        GridNavGymEnv().step(0)


# ---------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    "action", [-1, 4, 8, 1.0, 2.5, "1", True, None, np.array([1]), np.float32(1)]
)
def test_bad_actions_raise_value_error_naming_action_and_range(action):
    env = GridNavGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: got .*allowed an integer in \[0, 3\]") as err:
        env.step(action)
    assert repr(action) in str(err.value)


def test_eight_connected_range_in_the_message():
    env = GridNavGymEnv(connectivity=8)
    env.reset(seed=0)
    env.step(7)
    with pytest.raises(ValueError, match=r"\[0, 7\]"):
        env.step(8)


def test_numpy_integer_actions_are_accepted():
    env, plain = GridNavGymEnv(), GridNavGymEnv()
    env.reset(seed=0)
    plain.reset(seed=0)
    for action in [np.int64(1), np.int32(0), np.array(1), np.uint8(3)]:
        info = env.step(action)[4]
        assert info == plain.step(int(action))[4]
    assert env.position == info["position"] == (1, 1)


# ---------------------------------------------------------------------------- rendering
def cell_pixel(image, x, y, height, px=16):
    """The colour at the middle of cell (x, y) of an rgb_array picture (y up)."""
    row = (height - 1 - y) * px + px // 2
    return tuple(int(v) for v in image[row, x * px + px // 2])


def test_rgb_array_render():
    layout = "..#G\n.#..\nS...\n"  # 4 x 3
    env = GridNavGymEnv(parse_ascii(layout), render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.shape == (3 * 16, 4 * 16, 3)
    assert cell_pixel(image, 0, 0, 3) == gym_env.ROBOT_RGB  # start: bottom-left of the picture
    assert cell_pixel(image, 3, 2, 3) == gym_env.GOAL_RGB  # goal: top-right
    assert cell_pixel(image, 1, 1, 3) == gym_env.OBSTACLE_RGB
    assert cell_pixel(image, 2, 2, 3) == gym_env.OBSTACLE_RGB
    assert cell_pixel(image, 2, 0, 3) == gym_env.FREE_RGB
    assert tuple(int(v) for v in image[-1 - 8, 8]) == gym_env.ROBOT_RGB  # y up: bottom rows
    env.step(0)  # UP to (0, 1)
    moved = env.render()
    assert cell_pixel(moved, 0, 1, 3) == gym_env.ROBOT_RGB
    assert cell_pixel(moved, 0, 0, 3) == gym_env.START_RGB


def test_rgb_array_cell_size():
    env = GridNavGymEnv(generate_map(1, 5, 3), render_mode="rgb_array", cell_pixels=4)
    env.reset(seed=0)
    assert env.render().shape == (12, 20, 3)


def test_ansi_render():
    layout = "..#G\n.#..\nS...\n"
    grid_map = parse_ascii(layout)
    env = GridNavGymEnv(grid_map, render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == format_ascii(grid_map).replace("S", "R")
    env.step(1)  # RIGHT to (1, 0)
    assert env.render() == "..#G\n.#..\nSR..\n"
    for action in [1, 1, 0, 0]:
        env.step(action)
    assert env.render() == "..#R\n.#..\nS...\n"


def test_render_without_mode_returns_none():
    env = GridNavGymEnv()
    env.reset(seed=0)
    assert env.render() is None


def test_render_through_make():
    env = gym.make("gridnav/GridNavPaper-v0", render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (160, 160, 3)


# ---------------------------------------------------------------------------- seeding
def test_reset_seed_determinism():
    env = GridNavGymEnv()
    obs_a, _ = env.reset(seed=42)
    key_a = np.asarray(jax.random.key_data(env._key))
    draws_a = env.np_random.integers(0, 2**31, size=4)
    obs_b, _ = env.reset(seed=42)
    key_b = np.asarray(jax.random.key_data(env._key))
    draws_b = env.np_random.integers(0, 2**31, size=4)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(key_a, key_b)
    np.testing.assert_array_equal(draws_a, draws_b)
    env.reset(seed=43)
    assert not np.array_equal(np.asarray(jax.random.key_data(env._key)), key_a)
    env.reset(seed=42)
    env.reset()  # an unseeded reset continues the seeded stream: a new key
    assert not np.array_equal(np.asarray(jax.random.key_data(env._key)), key_a)


def test_action_space_sampling_is_seedable():
    env = GridNavGymEnv()
    env.action_space.seed(3)
    first = [env.action_space.sample() for _ in range(10)]
    env.action_space.seed(3)
    assert [env.action_space.sample() for _ in range(10)] == first


def test_two_env_determinism_rollout():
    envs = [gym.make("gridnav/GridNav-v0", max_steps=15, connectivity=8) for _ in range(2)]
    trajectories = []
    for env in envs:
        env.action_space.seed(7)
        obs, info = env.reset(seed=7)
        steps = [(obs.tobytes(), info)]
        for _ in range(60):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            steps.append((obs.tobytes(), reward, terminated, truncated, info))
            if terminated or truncated:
                obs, info = env.reset()
                steps.append((obs.tobytes(), info))
        trajectories.append(steps)
    assert trajectories[0] == trajectories[1]
    assert len(trajectories[0]) > 61  # at least one episode ended and restarted


def test_returned_observations_are_fresh_writable_arrays():
    env = GridNavGymEnv()
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(1)
    assert obs0.flags.writeable and obs1.flags.writeable
    assert not np.shares_memory(obs0, obs1)


# ---------------------------------------------------------------------------- import cost
@pytest.mark.slow
@pytest.mark.parametrize(
    "code",
    [
        "import gridnav, sys; assert 'jax' not in sys.modules, 'jax'; "
        "assert 'gymnasium' not in sys.modules, 'gymnasium'; "
        "import gymnasium as gym; assert 'gridnav/GridNavPaper-v0' in gym.registry",
        "import gymnasium as gym, gridnav; assert 'gridnav/GridNav-v0' in gym.registry",
        "import gymnasium as gym; gym.make('gridnav:gridnav/GridNavPaper-v0').reset(seed=0)",
    ],
)
def test_registration_in_any_import_order(code):
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
