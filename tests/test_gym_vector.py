"""The JAX-backed Gymnasium vector env: ``gym.make_vec`` builds it, it steps exactly like N
single envs (Gymnasium's own ``SyncVectorEnv`` in the same autoreset mode), Gymnasium's
wrappers and checks accept it, and Stable-Baselines3 trains on it."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

import gridnav  # noqa: F401  (registers the ids)
from gridnav.world.gym_vector import GridNavVectorEnv, sb3_vec_env

ID = "gridnav/GridNav-v0"


def _make(n, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns when the autoreset mode is missing
        return gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def _sync(n, **kwargs):
    return gym.make_vec(
        ID,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        **kwargs,
    )


def _plain(info):
    """Sync's object arrays of position tuples as int arrays, recursively (the only
    representational difference: the vector env keeps positions as int[N, 2])."""
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _plain(v)
        elif k == "position":
            mask = info["_position"]
            out[k] = np.array([p if m else (0, 0) for p, m in zip(v, mask, strict=True)], np.int32)
        else:
            out[k] = v
    return out


def test_make_vec_builds_the_jax_vector_env_with_its_autoreset_mode():
    env = _make(4)
    assert isinstance(env.unwrapped, GridNavVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert env.observation_space == batch_space(env.single_observation_space, 4)
    assert env.action_space == batch_space(env.single_action_space, 4)
    default = gym.make_vec(ID, num_envs=2)  # the vector entry point is the default mode
    assert isinstance(default.unwrapped, GridNavVectorEnv)
    paper = gym.make_vec("gridnav/GridNavPaper-v0", num_envs=2)
    assert isinstance(paper.unwrapped, GridNavVectorEnv)


@pytest.mark.slow
@pytest.mark.parametrize(
    "kwargs",
    [{}, {"map": "maze", "connectivity": 8}, {"observation": "onehot", "max_steps": 30}],
)
def test_step_equals_n_single_envs_stepped_by_gymnasium(kwargs):
    n = 6
    env, ref = _make(n, **kwargs), _sync(n, **kwargs)
    obs, info = env.reset(seed=5)
    ref_obs, ref_info = ref.reset(seed=5)
    assert data_equivalence(obs, ref_obs, exact=True)
    assert data_equivalence(info, _plain(ref_info), exact=True)
    rng = np.random.default_rng(11)
    ended = 0
    for _ in range(300):
        actions = rng.integers(0, env.single_action_space.n, n)
        got = env.step(actions)
        want = ref.step(actions)
        assert data_equivalence(got[0], want[0], exact=True)
        np.testing.assert_allclose(got[1], want[1], atol=1e-5)  # jitted vs eager rounding
        assert data_equivalence(got[2:4], want[2:4], exact=True)
        assert data_equivalence(got[4], _plain(want[4]), exact=True)
        assert env.observation_space.contains(got[0])
        ended += int(np.sum(got[2] | got[3]))
    assert ended > 0, "no episode ended: the autoreset path was not exercised"


def test_gymnasium_vector_wrappers_accept_it():
    env = gym.wrappers.vector.RecordEpisodeStatistics(_make(8, max_steps=20))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    lengths = []
    for _ in range(45):
        *_, info = env.step(rng.integers(0, 4, 8))
        if "episode" in info:
            lengths += list(info["episode"]["l"][info["_episode"]])
    assert lengths and all(0 < n <= 20 for n in lengths)


def test_reset_seed_is_deterministic_and_render_gives_one_frame_per_env():
    env = _make(3, render_mode="rgb_array")
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=1)
    assert np.array_equal(a, b)
    frames = env.render()
    assert len(frames) == 3 and frames[0].dtype == np.uint8 and frames[0].ndim == 3
    text = _make(2, render_mode="ansi")
    text.reset()
    assert all("R" in f for f in text.render())


@pytest.mark.parametrize("n", [0, -1, 2.5, True, "4"])
def test_num_envs_below_one_or_not_an_integer_is_refused(n):
    with pytest.raises(ValueError, match=r"num_envs: got .*, allowed an integer in \[1, "):
        GridNavVectorEnv(num_envs=n)


def test_bad_actions_are_refused_naming_the_shape_or_value():
    env = _make(3)
    env.reset()
    with pytest.raises(ValueError, match=r"actions: got .* of shape \(2,\), allowed integers"):
        env.step(np.array([0, 1]))
    with pytest.raises(ValueError, match=r"actions: got 7, allowed integers in \[0, 3\]"):
        env.step(np.array([0, 7, 1]))
    with pytest.raises(gym.error.ResetNeeded):
        _make(2).step(np.array([0, 0]))


@pytest.mark.slow
def test_stable_baselines3_trains_on_it_and_bootstraps_time_outs():
    sb3 = pytest.importorskip("stable_baselines3")
    venv = sb3_vec_env(8, max_steps=40)
    obs = venv.reset()
    assert obs.shape == (8, 12)
    venv.step_async(np.zeros(8, np.int64))
    seen_truncation = False
    for _ in range(45):
        venv.step_async(np.full(8, 3))  # LEFT into the wall: every episode times out
        _, _, done, infos = venv.step_wait()
        for i in np.flatnonzero(done):
            assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == (
                12,
            )
            seen_truncation = True
    assert seen_truncation
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(sb3_vec_env(8))  # SB3's own episode bookkeeping over our VecEnv
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=128, seed=0, verbose=0)
    model.learn(total_timesteps=2048)
    # 256 steps per env and a 200-step limit: every env finished at least one episode
    assert model.num_timesteps >= 2048 and len(model.ep_info_buffer) >= 8
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (8,)
