"""The robot's heading and the turn cost: exact rewards, resets, the extended exact check."""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.world.actions import MOVES, TURN_UNITS, Action
from gridnav.world.env import GridNavEnv, WorldConfig, auto_reset
from gridnav.world.maps import GridMap, generate_map

OPEN = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4))
KEY = jax.random.key(0)


def _walk(grid_map, world, actions):
    env = GridNavEnv.for_map(grid_map, heading=world.heading)
    params = env.make_params(grid_map, world, discount=1.0)
    obs, state = env.reset(KEY, params)
    out = []
    for a in actions:
        obs, state, reward, *_ = env.step(KEY, state, jnp.int32(int(a)), params)
        out.append((float(reward), int(state.heading), np.asarray(obs)))
    return out


# No shaping: every reward is -0.01 per step, -0.5 per blocked move, -0.1 per right angle.
FLAT = dict(potential="none", step_cost=0.01, collision_penalty=0.5, heading=True)


def test_turn_angles_in_right_angles():
    assert TURN_UNITS[Action.UP, Action.UP] == 0
    assert TURN_UNITS[Action.UP, Action.RIGHT] == 1
    assert TURN_UNITS[Action.UP, Action.DOWN] == 2
    assert TURN_UNITS[Action.RIGHT, Action.UP_RIGHT] == 0.5
    assert TURN_UNITS[Action.UP_RIGHT, Action.DOWN_LEFT] == 2
    assert TURN_UNITS[Action.DOWN_LEFT, Action.LEFT] == 0.5
    assert TURN_UNITS[Action.UP_RIGHT, Action.DOWN_RIGHT] == 1
    assert TURN_UNITS[Action.UP, Action.DOWN_RIGHT] == 1.5


def test_4_connected_turns_reversals_and_a_blocked_move_by_hand():
    world = WorldConfig(**FLAT, turn_cost=0.1)
    a = Action
    steps = _walk(OPEN, world, [a.RIGHT, a.RIGHT, a.UP, a.DOWN, a.DOWN, a.DOWN, a.LEFT])
    rewards = [r for r, _, _ in steps]
    # first move: no heading yet, so no turn; straight on: none; 90 degrees: 0.1;
    # a reversal: 0.2; from (2, 0) DOWN is off the grid: blocked, heading kept, no turn paid;
    # blocked again (still facing DOWN); then LEFT turns 90 degrees from DOWN.
    expected = [-0.01, -0.01, -0.11, -0.21, -0.51, -0.51, -0.11]
    np.testing.assert_allclose(rewards, expected, atol=1e-6)
    assert [h for _, h, _ in steps] == [1, 1, 0, 2, 2, 2, 3]


def test_8_connected_diagonal_turns_cost_their_fraction():
    grid_map = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4), connectivity=8)
    world = WorldConfig(**FLAT, turn_cost=0.1)
    a = Action
    steps = _walk(grid_map, world, [a.RIGHT, a.UP_RIGHT, a.DOWN_LEFT, a.LEFT, a.UP])
    rewards = [r for r, _, _ in steps]
    # 45 degrees: 0.05; a diagonal reversal: 0.2; 45: 0.05; 90: 0.1
    np.testing.assert_allclose(rewards, [-0.01, -0.06, -0.21, -0.06, -0.11], atol=1e-6)


def test_the_observation_shows_the_heading_and_reset_clears_it():
    world = WorldConfig(heading=True)
    env = GridNavEnv.for_map(OPEN, heading=True)
    params = env.make_params(OPEN, world)
    obs, state = env.reset(KEY, params)
    assert obs.shape == (16,) and env.observation_shape == (16,)
    assert int(state.heading) == -1 and not np.asarray(obs[12:]).any()
    obs, state, *_ = env.step(KEY, state, jnp.int32(Action.UP), params)
    np.testing.assert_array_equal(np.asarray(obs[12:]), [1, 0, 0, 0])
    obs, state = auto_reset(env, KEY, params, obs, state, jnp.array(True))
    assert int(state.heading) == -1 and not np.asarray(obs[12:]).any()
    kept_obs, kept = auto_reset(env, KEY, params, obs, state, jnp.array(False))
    assert int(kept.heading) == -1
    headless = GridNavEnv.for_map(OPEN)
    assert headless.observation_shape == (12,)


def test_the_gymnasium_adapter_exposes_the_heading():
    from gridnav.world.gym_env import GridNavGymEnv

    env = GridNavGymEnv("paper", heading=True, turn_cost=0.05)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (16,) and env.observation_space.contains(obs)
    obs, reward, *_ = env.step(int(Action.RIGHT))
    assert obs[12 + Action.RIGHT] == 1 and env.observation_space.contains(obs)
    obs, reward2, *_ = env.step(int(Action.UP))
    assert reward2 < reward  # the turn is paid


# --- the extended exact check ------------------------------------------------------------------


def test_a_small_turn_cost_makes_the_optimum_the_smoothest_shortest_path_on_the_paper_map():
    from gridnav.analysis.metrics import turns
    from gridnav.world.exact import check_world, optimal_path
    from gridnav.world.maps import paper_map
    from gridnav.world.planners import plan

    grid_map = paper_map()
    fewest = turns(plan("fewest_turns", grid_map))
    plain = optimal_path(grid_map, WorldConfig(), 0.95)
    assert turns(plain) > fewest
    for gamma in (0.95, 0.99):
        world = WorldConfig(heading=True, turn_cost=0.05)
        assert check_world(grid_map, world, gamma).ok
        path = optimal_path(grid_map, world, gamma)
        assert len(path) - 1 == grid_map.optimal_length and turns(path) == fewest


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    cost=st.sampled_from([0.01, 0.05, 0.2, 1.0]),
    gamma=st.sampled_from([0.95, 0.99]),
)
def test_the_check_with_a_heading_passes_only_shortest_collision_free_optima(seed, cost, gamma):
    """Property: when the check passes, the optimum from the start is a collision-free shortest
    path, walked through the real env; the bound it finds passes and a little above it fails."""
    from gridnav.world.exact import check_world, optimal_path, turn_bound

    grid_map = generate_map(seed, 7, 7)
    world = WorldConfig(heading=True, turn_cost=cost)
    result = check_world(grid_map, world, gamma)
    if result.ok:
        path = optimal_path(grid_map, world, gamma)
        assert len(path) - 1 == grid_map.optimal_length and path[-1] == grid_map.goal
        env = GridNavEnv.for_map(grid_map, heading=True)
        params = env.make_params(grid_map, world, discount=gamma)
        _, state = env.reset(KEY, params)
        for here, there in zip(path, path[1:], strict=False):
            move = (there[0] - here[0], there[1] - here[1])
            action = [tuple(int(v) for v in m) for m in MOVES].index(move)
            _, state, _, _, _, info = env.step(KEY, state, jnp.int32(action), params)
            assert not bool(info["collided"])
    bound = turn_bound(grid_map, WorldConfig(), gamma, high=1.0, tolerance=0.01)
    if 0 < bound < 1.0:
        at = WorldConfig(heading=True, turn_cost=bound)
        above = WorldConfig(heading=True, turn_cost=bound + 0.01)
        assert check_world(grid_map, at, gamma).ok
        assert not check_world(grid_map, above, gamma).ok


def test_the_heading_property_draws_the_same_examples_in_every_run():
    """The property above takes its randomness from the suite's Hypothesis profile: "ci" (the
    default, tests/conftest.py) derandomizes it, so CI meets no new example by chance;
    ``HYPOTHESIS_PROFILE=dev`` draws fresh ones by hand."""
    import os

    test = test_the_check_with_a_heading_passes_only_shortest_collision_free_optima
    used = test._hypothesis_internal_use_settings
    assert used.max_examples == 12
    if os.environ.get("HYPOTHESIS_PROFILE", "ci") == "ci":
        assert used.derandomize is True
        assert settings.default.derandomize is True


# --- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(heading=True, turn_cost=-0.1), "turn_cost: got -0.1, allowed >= 0"),
        (dict(heading=True, turn_cost=math.inf), "turn_cost: got inf, allowed a finite number"),
        (dict(turn_cost=0.05), "turn_cost: got 0.05 with heading false, allowed only with"),
        (dict(heading="yes"), "heading: got 'yes', allowed true or false"),
    ],
)
def test_bad_turn_settings_name_the_field(kwargs, needle):
    with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
        WorldConfig(**kwargs)


@pytest.mark.parametrize("warmup", [[], ["--world.turn_warmup", "1"]], ids=["", "warm-up"])
def test_a_turn_cost_above_the_bound_is_refused_naming_the_bound(tmp_path, warmup):
    result = run_cli(
        "train",
        "--algo",
        "dqn",
        "--map",
        "random:3:7x7",
        *warmup,
        "--world.heading",
        "true",
        "--world.turn_cost",
        "1.9",
        "--experiments",
        "2",
        "--episodes",
        "2",
        "--out",
        tmp_path / "run",
    )
    line = assert_one_error_line(result, "turn_cost: got 1.9, allowed at most")
    assert "the exact check" in line
    assert not (tmp_path / "run").exists()


def test_the_heading_needs_the_local_observation(tmp_path):
    result = run_cli(
        "train",
        "--algo",
        "dqn",
        "--world.heading",
        "true",
        "--observation",
        "onehot",
        "--experiments",
        "2",
        "--episodes",
        "2",
        "--out",
        tmp_path / "run",
    )
    assert_one_error_line(result, "heading", "local observation")


# --- the turn cost's warm-up ------------------------------------------------------------------


def test_for_episode_ramps_the_turn_cost_and_leaves_it_alone_without_a_warm_up():
    from gridnav.world.env import for_episode

    env = GridNavEnv.for_map(OPEN, heading=True)
    ramped = env.make_params(OPEN, WorldConfig(heading=True, turn_cost=0.2, turn_warmup=4))
    costs = [float(for_episode(ramped, jnp.int32(k)).turn_cost) for k in (0, 1, 2, 4, 9)]
    np.testing.assert_allclose(costs, [0.0, 0.05, 0.1, 0.2, 0.2], rtol=1e-6)
    plain = env.make_params(OPEN, WorldConfig(heading=True, turn_cost=0.2))
    same = for_episode(plain, jnp.int32(0))
    for name, value in plain._asdict().items():  # bit for bit: the scale is exactly 1
        np.testing.assert_array_equal(np.asarray(getattr(same, name)), np.asarray(value))


@pytest.mark.slow
def test_the_warm_up_ramps_the_cost_over_each_experiments_episodes():
    """The random policy's moves do not depend on its rewards, so three runs with the same seed
    walk the same paths and differ only in what the turns cost: the warm-up's episode 0 pays
    nothing, its episodes from the warm-up's end pay the full cost, the ones between pay less."""
    from gridnav.agents.random_policy import RandomPolicy
    from gridnav.experiments.runner import train

    env = GridNavEnv.for_map(OPEN, heading=True)
    warmup, cost = 4, 0.1

    def returns(**turns):
        params = env.make_params(OPEN, WorldConfig(potential="none", heading=True, **turns))
        r = train(RandomPolicy(env), params, 6, 10, seed=3, chunk_steps=64)
        return np.asarray(r.returns), np.asarray(r.lengths)

    (free, len_free), (full, len_full), (ramp, len_ramp) = (
        returns(),
        returns(turn_cost=cost),
        returns(turn_cost=cost, turn_warmup=warmup),
    )
    np.testing.assert_array_equal(len_free, len_full)
    np.testing.assert_array_equal(len_free, len_ramp)
    assert (full < free).any()  # the walks turn, so the cost shows
    np.testing.assert_array_equal(ramp[:, 0], free[:, 0])
    np.testing.assert_array_equal(ramp[:, warmup:], full[:, warmup:])
    between = ramp[:, 1:warmup]
    assert (between <= free[:, 1:warmup] + 1e-6).all()
    assert (between >= full[:, 1:warmup] - 1e-6).all()
    assert (between < free[:, 1:warmup] - 1e-6).any()


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(heading=True, turn_cost=0.1, turn_warmup=-1), "turn_warmup: got -1, allowed an"),
        (dict(heading=True, turn_cost=0.1, turn_warmup=2.5), "turn_warmup: got 2.5, allowed an"),
        (dict(heading=True, turn_warmup=10), "turn_warmup: got 10 with turn_cost 0, allowed"),
    ],
)
def test_bad_warm_ups_name_the_field(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        WorldConfig(**kwargs)


def test_a_warm_up_as_long_as_the_protocol_is_refused():
    from gridnav.experiments.config import ProtocolConfig, StudyConfig

    world = WorldConfig(heading=True, turn_cost=0.1, turn_warmup=40)
    StudyConfig(methods=("dqn",), world=world, protocol=ProtocolConfig(episodes=41))
    with pytest.raises(ValueError, match="turn_warmup: got 40, allowed fewer than the protoco"):
        StudyConfig(methods=("dqn",), world=world, protocol=ProtocolConfig(episodes=40))


def test_the_adapters_refuse_the_warm_up_by_name():
    import gridnav
    from gridnav.world.gym_env import GridNavGymEnv

    world = WorldConfig(heading=True, turn_cost=0.1, turn_warmup=5)
    with pytest.raises(ValueError, match="turn_warmup: got 5, allowed 0 in the adapters"):
        GridNavGymEnv(world=world)
    with pytest.raises(ValueError, match="turn_warmup: got 5, allowed 0 in the adapters"):
        gridnav.make("GridNav-v0", world=world)
    pytest.importorskip("gymnax")
    from gridnav.world.gymnax_env import GridNavGymnax

    with pytest.raises(ValueError, match="turn_warmup: got 5, allowed 0 in the adapters"):
        GridNavGymnax(world=world)
    with pytest.raises(ValueError, match="turn_warmup: got 5, allowed 0 in the adapters"):
        GridNavGymnax().make_params(world=world)


@pytest.mark.slow
def test_a_study_with_the_warm_up_and_the_belief_is_animated_and_reported(tmp_path):
    """The animation replays a greedy policy through the Gymnasium adapter, which refuses the
    warm-up and the belief: it replays in the world less them (rewards the policy never sees)."""
    out = tmp_path / "run"
    result = run_cli(
        "reproduce",
        "--algos",
        "qlearning",
        "--experiments",
        "2",
        "--episodes",
        "6",
        "--no-progress",
        "--world.heading",
        "true",
        "--world.turn_cost",
        "0.05",
        "--world.turn_warmup",
        "3",
        "--world.potential",
        "belief",
        "--out",
        out,
    )
    assert result.code == 0, result.err
    assert list((out / "animations").glob("*.gif"))
    md = (out / "report.md").read_text()
    assert "ramped in over the first 3 episodes" in md and "turn_warmup 3 episodes" in md


def _example(name: str):
    """The script ``examples/<name>.py`` loaded as a module (the examples are not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


@pytest.mark.slow
def test_the_ppo_heading_diagnostic_prints_its_three_rows(capsys):
    """examples/ppo_heading_collisions.py (the note's PPO table) on a tiny protocol: one row per
    observation, the zeroed one as wide as the heading one."""
    script = _example("ppo_heading_collisions")
    script.STEPS = 30
    script.main(["--experiments", "2", "--episodes", "3"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    kinds = [row.split("|")[1].strip() for row in rows[2:]]
    assert kinds == ["plain", "heading", "zeroed"]
    assert [row.split("|")[2].strip() for row in rows[2:]] == ["12", "16", "16"]


def test_the_ppo_heading_diagnostic_blanks_the_heading_after_every_step():
    """The zeroed env's heading inputs stay zero through reset and steps, where the heading
    env's show the move just made (an override the step does not reach would leave the two
    worlds identical, and the diagnostic's third row a copy of its second)."""
    script = _example("ppo_heading_collisions")
    grid, world, zeroed = script._env("zeroed")
    _, _, heading = script._env("heading")
    params = zeroed.make_params(grid, world, discount=0.99)
    key = jax.random.key(0)
    seen = []
    for env in (zeroed, heading):
        obs, state = env.reset(key, params)
        assert not np.asarray(obs[12:]).any()
        for action in range(env.num_actions):  # the first move out of the start that goes through
            obs, _, _, _, _, info = env.step(key, state, jnp.int32(action), params)
            if not bool(info["collided"]):
                break
        seen.append(np.asarray(obs[12:]))
    assert not seen[0].any()
    assert seen[1].sum() == 1.0


def test_the_turn_collisions_diagnostic_reads_a_sweeps_cells(tmp_path, capsys):
    """examples/turn_collisions.py on a synthetic cell: one row per learner, the episode bins sum
    to the total, and the blocked share by hand on a 3x1 corridor."""

    from fake_run import write_fake_run

    script = _example("turn_collisions")
    write_fake_run(tmp_path / "cells" / "a", experiments=3, episodes=20)
    rows = script.cell_row(tmp_path / "cells" / "a")
    assert [r["learner"] for r in rows] == ["dqn", "ppo", "qlearning", "random"]
    for r in rows:
        assert abs(sum(r["bins"]) - r["total"]) < 1e-9
    # a 3x1 corridor: the left cell has 3 of 4 moves blocked, the middle 2; the goal is not counted
    corridor = np.zeros((1, 3), bool)
    assert script._blocked_share([[(0, 0), (1, 0), (2, 0)]], corridor) == (0.75 + 0.5) / 2
    # a 3x3 open grid, (0, 0) to (2, 2): RRUU and UURR turn once, RUUR and URRU twice,
    # RURU and URUR three times
    open_grid = GridMap(np.zeros((3, 3), bool), (0, 0), (2, 2))
    assert script.shortest_paths_by_turns(open_grid) == {1: 2, 2: 2, 3: 2}
    script.main([str(tmp_path)])
    printed = capsys.readouterr().out.splitlines()
    assert len([line for line in printed if line.startswith("| ")]) == 6  # header + 4 learners
    assert any(line.startswith("shortest paths by turns") for line in printed)


def test_the_turn_paths_diagnostic_counts_first_moves_and_turns(tmp_path, capsys):
    """examples/turn_paths.py on a hand-made cell of a 3x3 open grid, (0, 0) to (2, 2): up
    then right turns once, right-up-right-up three times, and a path that stops short of the
    goal is counted in neither."""
    import json

    from gridnav.world.mapfiles import format_ascii

    script = _example("turn_paths")
    cell = tmp_path / "cells" / "a"
    cell.mkdir(parents=True)
    (cell / "map.txt").write_text(format_ascii(GridMap(np.zeros((3, 3), bool), (0, 0), (2, 2))))
    config = {"protocol": {"seed": 3}, "world": {"turn_cost": 0.2}, "algos": {"dqn": {}}}
    (cell / "config.json").write_text(json.dumps(config))
    up_right = [[0, 0], [0, 1], [0, 2], [1, 2], [2, 2]]
    zigzag = [[0, 0], [1, 0], [1, 1], [2, 1], [2, 2]]
    short = [[0, 0], [1, 0], [1, 1]]
    (cell / "paths.json").write_text(json.dumps({"dqn": [up_right, zigzag, zigzag, short]}))
    (row,) = script.cell_rows(cell)
    assert (row["paths"], row["reached"]) == (4, 3)
    assert row["first"] == {"up": 1, "right": 2}
    assert row["turns"] == {1: 1, 3: 2}
    assert row["setting"] == "seed 3, turn cost 0.2, warm-up 0"
    script.main([str(tmp_path)])
    printed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert printed[2] == (
        "| dqn | seed 3, turn cost 0.2, warm-up 0 | 3/4 | 1 | 2 | 0 | 1 | 0 | 2 | 0 | 0 |"
    )
