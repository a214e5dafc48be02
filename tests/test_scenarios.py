"""Scenarios (gridnav.experiments.scenarios): a map change at a scheduled episode, many maps."""

from __future__ import annotations

import numpy as np
import pytest

from gridnav.experiments import scenarios as sc
from gridnav.world.maps import GridMap

# ------------------------------------------------------------------------------------ seeds


def test_training_and_heldout_seeds_never_overlap():
    held = set(sc.heldout_seeds())
    assert len(held) == sc.HELDOUT_COUNT
    for k in (10, 100, 1000):
        train = set(sc.training_seeds(k))
        assert len(train) == k
        assert not train & held
    assert min(sc.training_seeds(10)) == sc.TRAIN_SEED_BASE
    assert min(held) == sc.HELDOUT_SEED_BASE


def test_overlapping_seed_ranges_are_refused():
    with pytest.raises(ValueError, match="overlap"):
        sc.check_disjoint(range(5, 10), range(9, 12))
    with pytest.raises(ValueError, match="overlap"):
        sc.training_seeds(sc.HELDOUT_SEED_BASE - sc.TRAIN_SEED_BASE + 1)
    sc.check_disjoint(range(5, 9), range(9, 12))


def test_scenario_maps_are_solvable_and_distinct():
    maps = sc.scenario_maps(sc.training_seeds(5))
    assert all(m.obstacles.shape == (sc.MAP_SIZE, sc.MAP_SIZE) for m in maps)
    assert all(m.start == (0, 0) and m.goal == (9, 9) for m in maps)
    assert len({m.obstacles.tobytes() for m in maps}) == 5


# ------------------------------------------------------------------------------ the wrapper


def _env_and_params(maps):
    from gridnav.world.env import GridNavEnv

    env = GridNavEnv(maps[0].width, maps[0].height)
    return env, sc.stack_params([env.make_params(m) for m in maps])


@pytest.mark.slow
def test_multimap_reset_picks_different_maps_and_observes_the_chosen_one():
    import jax

    maps = sc.scenario_maps(sc.training_seeds(4))
    env, params = _env_and_params(maps)
    wrapped = sc.MultiMapEnv(env)
    keys = jax.random.split(jax.random.key(3), 64)
    obs, state = jax.jit(jax.vmap(wrapped.reset, in_axes=(0, None)))(keys, params)
    index = np.asarray(state.map_index)
    assert set(index.tolist()) == {0, 1, 2, 3}
    singles = [env.make_params(m) for m in maps]
    expected = jax.jit(lambda p: env.reset(keys[0], p)[0])
    for i in range(8):
        np.testing.assert_array_equal(np.asarray(obs[i]), np.asarray(expected(singles[index[i]])))
    # A step runs on the episode's map (rewards follow each map's own distance field).
    step_w = jax.jit(lambda s, p: wrapped.step(keys[0], s, 1, p)[:4])
    step_1 = jax.jit(lambda s, p: env.step(keys[0], s, 1, p)[:4])
    for i in range(8):
        one = jax.tree.map(lambda a, i=i: a[i], state)
        obs_w, state_w, *rest_w = step_w(one, params)
        assert int(state_w.map_index) == index[i]
        got = (obs_w, state_w.inner, *rest_w)
        want = step_1(one.inner, singles[index[i]])
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert wrapped.observation_size == env.observation_size
    assert wrapped.num_actions == env.num_actions


@pytest.mark.slow
def test_multimap_with_one_map_is_step_identical_to_the_plain_env():
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import auto_reset

    maps = sc.scenario_maps(sc.training_seeds(1))
    env, stacked = _env_and_params(maps)
    single = env.make_params(maps[0])
    wrapped = sc.MultiMapEnv(env)
    actions = jax.random.randint(jax.random.key(0), (300,), 0, env.num_actions)
    keys = jax.random.split(jax.random.key(1), 300)

    def rollout(e, params):
        obs, state = e.reset(keys[0], params)

        def body(carry, xs):
            obs, state = carry
            k, a = xs
            nobs, nstate, r, term, trunc, info = e.step(k, state, a, params)
            done = term | trunc
            nobs, nstate = auto_reset(e, k, params, nobs, nstate, done)
            return (nobs, nstate), (nobs, r, term, trunc, info["collided"], info["position"])

        return jax.lax.scan(body, (obs, state), (keys, actions))[1]

    a = jax.jit(lambda: rollout(env, single))()
    b = jax.jit(lambda: rollout(wrapped, stacked))()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert bool(jnp.any(a[4]))  # the random walk did collide, so the comparison means something


@pytest.mark.slow
@pytest.mark.parametrize("potential", ["manhattan", "bfs", "none"])
def test_stacked_maps_are_shaped_with_the_runs_potential(potential):
    from gridnav.world.env import GridNavEnv, WorldConfig, potential_table

    maps = sc.scenario_maps(sc.training_seeds(3))
    env = GridNavEnv(10, 10)
    params = sc.stacked_params(env, maps, WorldConfig(potential=potential), discount=0.9)
    for i, m in enumerate(maps):
        expected = potential_table(potential, m.obstacles, np.asarray(m.goal), 4)
        np.testing.assert_array_equal(params.shaping_distance[i], expected)
    np.testing.assert_allclose(params.gamma, 0.9)  # the learner's discount
    tables = np.asarray(params.shaping_distance)
    if potential == "manhattan":  # map-free: the same table for every map (same goal)
        assert (tables == tables[0]).all()
    if potential == "bfs":  # the oracle follows each map
        assert (tables != tables[0]).any()


@pytest.mark.slow
def test_dynamic_gives_phase_two_the_runs_map_free_potential(monkeypatch):
    from gridnav.world.env import GridNavEnv

    seen = []
    make = GridNavEnv.make_params

    def spy(self, grid_map, world=None, discount=None):
        params = make(self, grid_map, world, discount)
        seen.append((grid_map.name, world.potential, np.asarray(params.shaping_distance)))
        return params

    monkeypatch.setattr(GridNavEnv, "make_params", spy)
    monkeypatch.setattr(sc, "run_phase", lambda learner, state, params, **_: state)
    monkeypatch.setattr(
        sc,
        "greedy_on_maps",
        lambda *a, **k: {"success": np.zeros((2, 1), bool), "spl": np.zeros((2, 1))},
    )
    sc.dynamic(experiments=2, episodes=4, change_at=2, maps=(MAP_A, MAP_B))
    by_map = {name: table for name, potential, table in seen if potential == "manhattan"}
    assert set(by_map) == {"a", "b"}
    # B's table is |x - 2| + |y - 0|: the goal's position, not B's wall
    ys, xs = np.mgrid[0:4, 0:4]
    np.testing.assert_array_equal(by_map["b"], np.abs(xs - 2) + ys)


def test_stacked_params_equal_stacking_one_map_at_a_time():
    import jax

    from gridnav.world.env import GridNavEnv, WorldConfig

    maps = sc.scenario_maps(sc.training_seeds(3))
    env, world = GridNavEnv(10, 10), WorldConfig(step_cost=0.02, max_steps=77)
    slow = sc.stack_params([env.make_params(m, world) for m in maps])
    fast = sc.stacked_params(env, maps, world)
    for field in slow._fields:
        a, b = getattr(slow, field), getattr(fast, field)
        assert a.shape == b.shape and a.dtype == b.dtype, field
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=field)
    assert len(jax.tree.leaves(fast)) == len(jax.tree.leaves(slow))
    with pytest.raises(ValueError, match="maps"):
        sc.stacked_params(env, [*maps, sc.scenario_maps([1], size=5)[0]])


# ------------------------------------------------------------------------------ the change

# A: an empty 4x4 (shortest path 6). B: column x=1 blocked below the top row, goal (2, 0):
# the only way round is up, over and down again (shortest path 8).
_EMPTY = np.zeros((4, 4), bool)
_WALL = _EMPTY.copy()
_WALL[0:3, 1] = True
MAP_A = GridMap(_EMPTY, (0, 0), (3, 3), 4, "a")
MAP_B = GridMap(_WALL, (0, 0), (2, 0), 4, "b")


def _start_distance(returns, lengths, collisions):
    """h(start) recovered from a successful episode's return (gamma = 1 shaping telescopes).

    return = -step_cost * L - penalty * C + goal_reward + shaping * h(start), h the Manhattan
    distance to the goal: 6 on A, 2 on B (whose goal is (2, 0)).
    """
    return (returns + 0.01 * lengths + 0.5 * collisions - 1.0) / 0.2


@pytest.fixture(scope="module")
def tiny_dynamic():
    from gridnav.agents.dqn import DQNConfig
    from gridnav.world.env import WorldConfig

    config = DQNConfig(
        hidden=(8,), buffer_size=256, batch_size=8, learning_starts=16, eps_decay_steps=200
    )
    return sc.dynamic(
        experiments=3,
        episodes=10,
        change_at=4,
        seed=1,
        maps=(MAP_A, MAP_B),
        config=config,
        # pinned: the return formula of _start_distance; gamma 1: the shaping telescopes
        world=WorldConfig(
            max_steps=64, gamma=1.0, shaping=0.2, step_cost=0.01, collision_penalty=0.5
        ),
    )


@pytest.mark.slow
def test_the_change_happens_exactly_at_the_scheduled_episode(tiny_dynamic):
    r = tiny_dynamic
    assert MAP_A.optimal_length == 6 and MAP_B.optimal_length == 8
    p1 = r["phase1"]
    assert p1["lengths"].shape == (3, 4) and (p1["lengths"] > 0).all()
    for name in ("keep", "reset"):
        p2 = r[name]["phase2"]
        assert p2["lengths"].shape == (3, 6) and (p2["lengths"] > 0).all()
        assert r[name]["collisions"].shape == (3, 10)
        np.testing.assert_array_equal(r[name]["collisions"][:, :4], p1["collisions"])
        # Every successful phase-2 episode started 2 Manhattan steps from its goal: it ran on B.
        ok = p2["success"]
        assert ok.any()
        d = _start_distance(p2["returns"], p2["lengths"], p2["collisions"])[ok]
        np.testing.assert_allclose(d, 2, atol=1e-3)
        assert (p2["lengths"][ok] >= MAP_B.optimal_length).all()
    ok1 = p1["success"]
    assert ok1.any()
    d1 = _start_distance(p1["returns"], p1["lengths"], p1["collisions"])[ok1]
    np.testing.assert_allclose(d1, 6, atol=1e-3)


@pytest.mark.slow
def test_reset_buffer_empties_it_and_keep_buffer_keeps_it(tiny_dynamic):
    assert tiny_dynamic["reset"]["buffer_size_at_start"] == 0
    assert tiny_dynamic["keep"]["buffer_size_at_start"] > 0


@pytest.mark.slow
def test_next_phase_resets_log_and_buffer_but_keeps_the_networks():
    import jax

    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.world.env import GridNavEnv

    env = GridNavEnv(4, 4)
    learner = DQN(env, DQNConfig(hidden=(4,), buffer_size=16, batch_size=4))
    pa, pb = env.make_params(MAP_A), env.make_params(MAP_B)
    state = sc.init_states(learner, pa, 2, 3, 0)
    filled = state.buffer._replace(
        obs=state.buffer.obs + 1.0, size=state.buffer.size + 5, ptr=state.buffer.ptr + 5
    )
    state = state._replace(buffer=filled, log=state.log._replace(count=state.log.count + 3))
    for reset in (False, True):
        new = sc.next_phase(learner, state, pb, 7, reset_buffer=reset)
        assert new.log.returns.shape == (2, 7)
        assert (np.asarray(new.log.count) == 0).all()
        for x, y in zip(jax.tree.leaves(new.params), jax.tree.leaves(state.params), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        if reset:
            assert (np.asarray(new.buffer.size) == 0).all()
            assert (np.asarray(new.buffer.ptr) == 0).all()
            assert not np.asarray(new.buffer.obs).any()
        else:
            assert (np.asarray(new.buffer.size) == 5).all()
            assert np.asarray(new.buffer.obs).all()
        # The robot stands at B's start and sees B's obstacles.
        expected, _ = env.reset(jax.random.key(0), pb)
        np.testing.assert_array_equal(np.asarray(new.obs[0]), np.asarray(expected))
    # the original state is untouched
    assert (np.asarray(state.buffer.size) == 5).all()


@pytest.mark.slow
def test_next_phase_ends_the_newest_stored_episode_of_an_n_step_replay():
    """A kept n-step replay must not sum map A's last moves with map B's first: the newest
    stored move ends its episode, and its n-step row bootstraps from its own next obs."""
    import jax
    import jax.numpy as jnp

    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.world.env import GridNavEnv

    env = GridNavEnv(4, 4)
    learner = DQN(env, DQNConfig(hidden=(4,), buffer_size=16, batch_size=4, n_step=3))
    pa, pb = env.make_params(MAP_A), env.make_params(MAP_B)
    state = sc.init_states(learner, pa, 3, 3, 0)
    # Three experiments: 5 moves stored mid-episode, a wrapped full buffer (newest at slot 15
    # when ptr = 0), and an empty buffer (nothing to end).
    done = jnp.zeros((3, 16), bool)
    buffer = state.buffer._replace(
        done=done, ptr=jnp.array([5, 0, 0], jnp.int32), size=jnp.array([5, 16, 0], jnp.int32)
    )
    new = sc.next_phase(learner, state._replace(buffer=buffer), pb, 7)
    got = np.asarray(new.buffer.done)
    assert got[0, 4] and got[1, 15] and got.sum() == 2
    # Map B's first move is stored after it; the row of A's last move still sums that move alone.
    row = jax.tree.map(lambda x: x[0], new.buffer)
    obs = jnp.zeros(env.observation_size)
    row = row.push(obs, 0, 1.0, obs, False, done=False)
    *_, discount = row.sample_n_step(jnp.array([4], jnp.uint32), 3, 0.9)
    np.testing.assert_allclose(discount, [0.9], rtol=1e-6)


def test_recovery_episodes_finds_the_first_optimal_success():
    lengths = np.array([[9, 8, 8], [8, 9, 9], [9, 9, 9]])
    success = np.array([[True, False, True], [True, True, True], [True, True, True]])
    rec = sc.recovery_episodes(lengths, success, 8)
    assert rec[0] == 3 and rec[1] == 1 and np.isnan(rec[2])


def test_run_scenario_refuses_unknown_names(tmp_path):
    with pytest.raises(ValueError, match="scenario"):
        sc.run_scenario("nope", tmp_path)


@pytest.mark.slow
def test_run_scenario_dynamic_writes_json_and_figure(tmp_path):
    import json

    head = sc.run_scenario("dynamic", tmp_path, experiments=2, episodes=6, seed=0, change_at=3)
    saved = json.loads((tmp_path / "dynamic.json").read_text())
    assert saved["change_at"] == head["change_at"] == 3
    assert saved["window"] == 3  # min(50, episodes after the change)
    assert (tmp_path / "dynamic_collisions.png").stat().st_size > 1000
    for name in ("keep", "reset"):
        row = saved[name]["collisions_in_window_after"]
        assert row["n"] == 2 and row["lo"] <= row["mean"] <= row["hi"]
    assert saved["reset"]["buffer_size_at_change"] == 0
    assert saved["keep"]["buffer_size_at_change"] > 0
    diff = saved["reset_minus_keep_collisions_after"]["mean"]
    keep, reset = (saved[n]["collisions_in_window_after"]["mean"] for n in ("keep", "reset"))
    assert diff == pytest.approx(reset - keep)
    manifest = json.loads((tmp_path / "manifest.json").read_text())  # a study's provenance
    for key in ("git_revision", "packages", "machine", "seeds", "created", "config"):
        assert key in manifest, key
    assert manifest["config"]["protocol"] == {"experiments": 2, "episodes": 6, "seed": 0}
    assert saved["dqn"]["lr"] == manifest["config"]["algos"]["dqn"]["lr"]
    from gridnav.analysis.report import write_scenario_report

    html = write_scenario_report(tmp_path, head).read_text()
    assert "Provenance" in html and manifest["git_revision"] in html


def test_greedy_recovery_is_the_first_checked_count_with_an_optimal_greedy_path():
    from gridnav.experiments.scenarios import greedy_recovery_episodes

    optimal_after = {
        1: np.array([False, False, True]),
        4: np.array([False, True, True]),
        10: np.array([False, True, False]),
    }
    got = greedy_recovery_episodes(optimal_after)
    assert np.isnan(got[0]) and got[1] == 4 and got[2] == 1


@pytest.mark.slow
def test_a_run_of_e_episodes_is_the_prefix_of_the_full_phase():
    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.world.env import GridNavEnv, WorldConfig

    env = GridNavEnv.for_map(MAP_A)
    learner = DQN(env, DQNConfig(hidden=(8,), buffer_size=256, batch_size=8, learning_starts=16))
    params_a = env.make_params(MAP_A, WorldConfig(max_steps=64))
    params_b = env.make_params(MAP_B, WorldConfig(max_steps=64))
    state = sc.run_phase(learner, sc.init_states(learner, params_a, 3, 4, 2), params_a)
    full = sc.run_phase(learner, sc.next_phase(learner, state, params_b, 6), params_b)
    part = sc.run_phase(learner, sc.next_phase(learner, state, params_b, 2), params_b)
    for field in ("lengths", "collisions", "returns"):
        np.testing.assert_array_equal(
            np.asarray(getattr(part.log, field)), np.asarray(getattr(full.log, field))[:, :2]
        )


@pytest.mark.parametrize(
    "option", [["--map", "maze"], ["--ppo.lr", "0.01"], ["--observation", "onehot"]]
)
def test_scenario_dynamic_refuses_options_it_would_ignore(tmp_path, option):
    from conftest import assert_one_error_line, run_cli

    result = run_cli("scenario", "dynamic", *option, "--out", tmp_path / "o")
    assert_one_error_line(result, "not used by scenario dynamic")
    assert not (tmp_path / "o").exists()
