"""The gymnax adapter: gymnax's contract, equality with the core, and a real gymnax client
(``examples/gymnax_ppo.py``, PureJaxRL-style PPO through gymnax's own wrappers) that learns."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("gymnax")

import gridnav  # noqa: E402
from gridnav.world.env import WorldConfig  # noqa: E402
from gridnav.world.maps import paper_map  # noqa: E402

KEY = jax.random.key(0)
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "gymnax_ppo.py"


def _example():
    spec = importlib.util.spec_from_file_location("gymnax_ppo", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules["gymnax_ppo"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_make_returns_a_gymnax_environment_and_its_params():
    from gymnax.environments import environment, spaces

    env, params = gridnav.make("GridNav-v0")
    assert isinstance(env, environment.Environment)
    assert env.name == "GridNav-v0" and env.num_actions == 4
    assert isinstance(env.action_space(params), spaces.Discrete)
    assert env.action_space(params).n == 4
    space = env.observation_space(params)
    obs, state = env.reset(KEY, params)
    assert obs.shape == space.shape == (12,) and space.contains(obs)
    assert params.max_steps_in_episode == 200  # 2 * W * H, the world's default limit
    assert tuple(int(v) for v in state.pos) == paper_map().start
    env8, params8 = gridnav.make("GridNav-v0", map="maze", potential="none", heading=True)
    assert env8.observation_space(params8).shape == (16,)
    assert float(params8.world.shaping_distance.sum()) == 0.0  # potential none: no shaping


@pytest.mark.slow
def test_step_equals_the_core_and_auto_resets_with_the_final_observation():
    env, params = gridnav.make("GridNav-v0")
    core, core_params = env.core, params.world
    obs, state = env.reset(KEY, params)
    c_obs, c_state = core.reset(KEY, core_params)
    rng = np.random.default_rng(3)
    episodes = 0
    for t in range(600):
        action = int(rng.integers(4))
        key = jax.random.fold_in(KEY, t)
        obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)
        c_next, c_state, c_reward, c_term, c_trunc, c_info = core.step(
            key, c_state, jnp.int32(action), core_params
        )
        np.testing.assert_array_equal(info["final_observation"], c_next)
        # jitted (gymnax's step) and eager sums of the same terms may round apart by an ulp
        assert float(reward) == pytest.approx(float(c_reward), abs=1e-5)
        assert bool(terminated) == bool(c_term)
        assert bool(info["collided"]) == bool(c_info["collided"])
        assert float(info["discount"]) == 1.0 - float(c_term)
        if bool(terminated) or bool(truncated):
            episodes += 1
            assert bool(truncated) == (int(c_state.t) >= 200 and not bool(c_term))
            reset_obs, _ = env.reset(key, params)
            np.testing.assert_array_equal(obs, reset_obs)  # gymnax's auto-reset
            assert int(state.time) == 0
            c_obs, c_state = core.reset(key, core_params)
        else:
            np.testing.assert_array_equal(obs, c_next)
    assert episodes >= 2  # at least one time-out was crossed


def test_a_shortened_time_limit_truncates_there():
    env, params = gridnav.make("GridNav-v0")
    params = params.replace(max_steps_in_episode=5)
    _, state = env.reset(KEY, params)
    flags = []
    for t in range(5):
        _, state, _, terminated, truncated, _ = env.step(
            jax.random.fold_in(KEY, t), state, 3, params
        )
        flags.append((bool(terminated), bool(truncated)))
    assert flags == [(False, False)] * 4 + [(False, True)]


def test_make_refuses_unknown_ids_and_options():
    with pytest.raises(ValueError, match="env_id: got 'GridNav-v9', allowed one of GridNav-v0"):
        gridnav.make("GridNav-v9")
    with pytest.raises(ValueError, match="speed: not an option of gridnav.make"):
        gridnav.make("GridNav-v0", speed=2)
    env, params = gridnav.make("GridNav-v0", world=WorldConfig(step_cost=0.5))
    assert float(params.world.step_cost) == 0.5


@pytest.mark.slow
def test_a_purejaxrl_style_ppo_written_against_gymnax_learns_to_reach_the_goal():
    ppo = _example()
    config = {**ppo.CONFIG, "TOTAL_TIMESTEPS": 120_000}
    env, env_params, network, train = ppo.make_train(config)
    out = jax.jit(jax.vmap(train))(jax.random.split(jax.random.key(0), 2))
    lengths = np.asarray(out["metrics"]["returned_episode_lengths"])
    ended = np.asarray(out["metrics"]["returned_episode"])
    for seed in range(2):
        params = jax.tree.map(lambda x, s=seed: x[s], out["runner_state"][0].params)
        cells, reached = ppo.greedy_rollout(env, env_params, network, params, KEY)
        assert reached, f"seed {seed}: the greedy policy did not reach the goal"
        assert len(cells) - 1 <= 24  # close to the 18 moves of a shortest path
        late = lengths[seed, -10:][ended[seed, -10:]]
        assert late.size and late.mean() < 60, "episodes did not get shorter with training"
