"""The navigator's act rules (:mod:`gridnav.agents.navigator_act`) on hand-made maps and a
hand-made policy whose logits are fixed: what each rule does where a greedy policy bumps or
cycles for ever."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents import navigator_net as net
from gridnav.agents.navigator_act import allowed_logits, blocked_moves, neighbour_indices
from gridnav.experiments.navigator.evaluate import _single_map_batch
from gridnav.experiments.navigator.rollout import episodes
from gridnav.world.actions import Action
from gridnav.world.navworld import NavWorld, make_params

WORLD = NavWorld(canvas=8, radius=2, heading=False, subgoal=False, sweeps=2)


def fixed_policy(logits) -> dict:
    """A network whose logits are ``logits`` whatever it observes."""
    params = net.init(jax.random.key(0), WORLD.window, WORLD.extras, conv=(2, 2), hidden=4)
    params["policy"]["w"] = jnp.zeros_like(params["policy"]["w"])
    params["policy"]["b"] = jnp.asarray(logits, jnp.float32)
    return params


def run(params, obstacles, start, goal, limit, act, seed=0):
    batch = _single_map_batch(np.asarray(obstacles, bool), [(start, goal)], canvas=8)
    lim = jnp.asarray([limit], jnp.int32)
    ep = episodes(WORLD, params, batch, lim, limit, record=True, act=act, seed=seed)
    steps = int(ep.steps[0])
    return bool(ep.reached[0]), steps, int(ep.collisions[0]), np.asarray(ep.path[0])[: steps + 1]


def test_the_neighbour_indices_read_the_obstacle_channel_of_each_move_s_target():
    # A robot at (3, 3) with walls above and to its left; the window shows exactly those.
    obstacles = np.zeros((8, 8), bool)
    obstacles[4, 3] = obstacles[3, 2] = True  # rows are y: (3, 4) is UP, (2, 3) is LEFT
    batch = _single_map_batch(obstacles, [((3, 3), (7, 7))], canvas=8)
    obs, state = WORLD.reset(
        batch.obstacles[0], batch.size[0], batch.start[0], batch.goal[0], batch.optimal[0], 64
    )
    blocked = np.asarray(blocked_moves(obs, WORLD.radius))
    assert blocked.tolist() == [True, False, False, True]  # UP, RIGHT, DOWN, LEFT
    for action in Action:
        if int(action) > 3:
            continue
        _, _, _, _, _, info = WORLD.step(state, jnp.int32(int(action)), make_params())
        assert bool(info["collided"]) == blocked[int(action)], action
    assert len(set(neighbour_indices(WORLD.radius).tolist())) == 4


def test_a_policy_that_prefers_a_wall_bumps_for_ever_greedily_and_never_when_masked():
    # UP is preferred; from the top row it is blocked by the map's bound.
    params = fixed_policy([5.0, 1.0, 0.0, 0.0])
    free = np.zeros((8, 8), bool)
    reached, steps, collisions, path = run(params, free, (0, 7), (7, 7), 40, "greedy")
    assert not reached and collisions == 40 and (path == [0, 7]).all()
    for act in ("masked", "revisit"):
        reached, steps, collisions, path = run(params, free, (0, 7), (7, 7), 40, act)
        assert reached and collisions == 0 and steps == 7, act  # RIGHT along the top row


def test_revisit_breaks_a_cycle_that_the_masked_rule_walks_for_ever():
    # UP, then DOWN: along the left column the masked rule goes up to the top and then swings
    # between the top two cells; the goal is in the top right corner.
    params = fixed_policy([1.0, 0.5, 0.8, 0.0])
    free = np.zeros((8, 8), bool)
    reached, steps, collisions, path = run(params, free, (0, 0), (7, 7), 600, "masked")
    assert not reached and collisions == 0
    assert {tuple(c) for c in path[-20:]} == {(0, 7), (0, 6)}
    results = [run(params, free, (0, 0), (7, 7), 600, "revisit", seed) for seed in range(5)]
    assert all(r[0] and r[2] == 0 for r in results)
    # The first visit of every cell is greedy: both rules walk the same way up to the top.
    for _, _, _, p in results:
        np.testing.assert_array_equal(p[:9], path[:9])
    # The draws come from the seed: the same seed walks the same way, another one differs.
    again = run(params, free, (0, 0), (7, 7), 600, "revisit", 0)
    np.testing.assert_array_equal(again[3], results[0][3])
    assert len({r[1] for r in results}) > 1


def test_the_greedy_rule_takes_the_argmax_into_a_wall_and_stays_there():
    params = fixed_policy([0.0, 3.0, 0.0, 1.0])  # RIGHT, then LEFT
    obstacles = np.zeros((8, 8), bool)
    obstacles[0, 3] = True  # a wall on the bottom row, three cells from the start
    reached, steps, collisions, path = run(params, obstacles, (0, 0), (7, 0), 30, "greedy")
    assert not reached and steps == 30 and collisions == 28
    assert path[:4].tolist() == [[0, 0], [1, 0], [2, 0], [2, 0]]
    assert (path[2:] == [2, 0]).all()
    # Masked, it never bumps: LEFT is the best allowed move there, then RIGHT again.
    reached, _, collisions, path = run(params, obstacles, (0, 0), (7, 0), 30, "masked")
    assert not reached and collisions == 0
    assert path[:5].tolist() == [[0, 0], [1, 0], [2, 0], [1, 0], [2, 0]]


def test_a_cell_with_every_move_shown_blocked_keeps_the_policy_s_logits():
    logits = jnp.asarray([[0.5, 2.0, -1.0, 0.0], [0.5, 2.0, -1.0, 0.0]])
    obs = jnp.zeros((2, WORLD.observation_size))
    obs = obs.at[0, neighbour_indices(WORLD.radius)].set(1.0)  # all four blocked
    obs = obs.at[1, neighbour_indices(WORLD.radius)[1]].set(1.0)  # RIGHT blocked
    out = np.asarray(allowed_logits(logits, obs, WORLD.radius))
    np.testing.assert_array_equal(out[0], np.asarray(logits[0]))
    assert out[1, 1] == np.float32(-1e9) and out[1].argmax() == 0


def test_an_unknown_rule_is_refused_by_name():
    from gridnav.agents.navigator_act import choose

    with pytest.raises(ValueError, match="act: got 'argmax', allowed one of revisit, masked"):
        choose("argmax", jnp.zeros(4), jnp.zeros(WORLD.observation_size), 2, False, None)
