"""Tests of the sensing replanner: it knows only what it has sensed, replans, and never collides."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gridnav.world import planners
from gridnav.world.maps import generate_map, neighbours, paper_map
from gridnav.world.planners import SensingResult, astar, sensing_replanner


def _legal_path(obstacles, path, connectivity) -> bool:
    steps = itertools.pairwise(path)
    return all(b in set(neighbours(obstacles, *a, connectivity)) for a, b in steps)


def test_never_collides_and_reaches_the_goal_on_500_random_maps():
    replanned = 0
    for seed in range(500):
        connectivity = (4, 8)[seed % 2]
        width, height = 5 + seed % 11, 5 + (seed // 11) % 11
        grid_map = generate_map(seed, width, height, connectivity=connectivity)
        r = sensing_replanner(grid_map.obstacles, grid_map.start, grid_map.goal, connectivity)
        assert r.reached_goal, seed
        assert r.collisions == 0, seed
        assert r.path[0] == grid_map.start and r.path[-1] == grid_map.goal
        assert _legal_path(grid_map.obstacles, r.path, connectivity), seed
        assert r.steps >= grid_map.optimal_length, seed
        assert 0 < r.sensed <= width * height
        replanned += r.replans > 0
    assert replanned > 100  # most maps hide an obstacle from the first plan


def test_replans_on_a_map_built_to_need_it():
    # 5x5, obstacle at (2, 0): the only shortest path on an empty belief runs along y = 0; at
    # (1, 0) the robot senses (2, 0), replans and goes round it.
    obstacles = np.zeros((5, 5), bool)
    obstacles[0, 2] = True
    r = sensing_replanner(obstacles, (0, 0), (4, 0))
    assert r.replans == 1
    assert r.reached_goal and r.collisions == 0
    assert r.path[:2] == [(0, 0), (1, 0)] and (2, 0) not in r.path
    assert r.steps == 6  # two more than the straight line: up, over and down again
    # Seeing the whole map from the start it needs no replan and walks an optimal path.
    full = sensing_replanner(obstacles, (0, 0), (4, 0), sense_radius=5)
    assert full.replans == 0 and full.steps == len(astar(obstacles, (0, 0), (4, 0))) - 1
    assert full.sensed == 25


def test_open_map_no_replan_optimal_and_sensed_count():
    obstacles = np.zeros((4, 6), bool)
    r = sensing_replanner(obstacles, (0, 0), (5, 0))
    assert r.replans == 0 and r.steps == 5
    assert r.sensed == 12  # rows y = 0 and y = 1 of every column


def test_paper_map_longer_than_or_equal_to_the_optimum():
    for connectivity in (4, 8):
        grid_map = paper_map(connectivity)
        r = sensing_replanner(grid_map.obstacles, grid_map.start, grid_map.goal, connectivity)
        assert r.reached_goal and r.collisions == 0
        assert r.steps >= grid_map.optimal_length


def test_unreachable_goal_gives_up_without_colliding():
    obstacles = np.zeros((5, 5), bool)
    obstacles[:, 2] = True  # a full wall
    r = sensing_replanner(obstacles, (0, 0), (4, 4))
    assert not r.reached_goal
    assert r.collisions == 0
    assert r.path[0] == (0, 0) and all(x < 2 for x, _ in r.path)


def test_start_on_an_obstacle_is_blocked():
    obstacles = np.zeros((3, 3), bool)
    obstacles[0, 0] = True
    assert sensing_replanner(obstacles, (0, 0), (2, 2)) == SensingResult([], False, 0, 0, 0)


def test_collisions_are_counted_from_the_true_map(monkeypatch):
    # A planner that ignores the belief drives straight into the obstacle: the count shows it.
    def straight(obstacles, start, goal, connectivity=4):
        return [(x, start[1]) for x in range(start[0], goal[0] + 1)]

    monkeypatch.setattr(planners, "astar", straight)
    obstacles = np.zeros((2, 5), bool)
    obstacles[0, 2] = True
    r = planners.sensing_replanner(obstacles, (0, 0), (4, 0))
    assert r.collisions == 1


@pytest.mark.parametrize("radius", [0, -1, 1.5, True, "1"])
def test_bad_sense_radius_raises_naming_the_field(radius):
    with pytest.raises(ValueError, match=r"^sense_radius: got .*allowed an integer >= 1"):
        sensing_replanner(np.zeros((3, 3), bool), (0, 0), (2, 2), sense_radius=radius)
