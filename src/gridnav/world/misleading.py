"""How often a map-free potential points the wrong way: an analysis of a whole map.

The world's default shaping (``potential = manhattan``) rewards every move that lowers the
distance to the goal on an empty grid. On a map whose walls mostly run across that direction
(a maze) most such moves lead into corridors that end before the goal, and the shaping pulls a
learner into them episode after episode. :func:`misleading_fraction` counts the reachable cells
where that happens: some move lowers the empty-grid distance, and none of those moves lowers
the true distance to the goal (4-connected, each of them then lengthens the way; 8-connected, a
move may also keep it). It reads the whole map, so it is the experimenter's knowledge (the
map's rule of ``gridnav.experiments.scaling`` reads it to choose the reward), never an input of a
learner.
"""

from __future__ import annotations

import numpy as np

from gridnav.world.maps import neighbours


def goal_distances(grid_map) -> dict:
    """``{cell: moves to the goal}`` for every cell from which the goal can be reached
    (breadth-first search from the goal; a legal move's reverse is legal, so the distances from
    the goal are the distances to it)."""
    obs = np.asarray(grid_map.obstacles, dtype=bool)
    goal, conn = tuple(grid_map.goal), grid_map.connectivity
    dist, frontier = {goal: 0}, [goal]
    while frontier:
        nxt = []
        for cell in frontier:
            for n in neighbours(obs, *cell, conn):
                if n not in dist:
                    dist[n] = dist[cell] + 1
                    nxt.append(n)
        frontier = nxt
    return dist


def _empty_grid(cell, goal, connectivity: int) -> int:
    """Moves from ``cell`` to ``goal`` on an empty grid: the ``manhattan`` potential's h."""
    dx, dy = abs(cell[0] - goal[0]), abs(cell[1] - goal[1])
    return dx + dy if connectivity == 4 else max(dx, dy)


def misleading_fraction(grid_map) -> float:
    """The share of the cells the robot can reach (the goal excepted) where the ``manhattan``
    potential misleads: at least one legal move lowers the empty-grid distance to the goal and
    none of those moves lowers the true one. 0 on an empty grid; on the paper map 0.02; on the
    bundled 11x11 maze, whose corridors towards the goal end in walls, 0.43."""
    obs = np.asarray(grid_map.obstacles, dtype=bool)
    goal, conn = tuple(grid_map.goal), grid_map.connectivity
    dist = goal_distances(grid_map)
    cells = [c for c in dist if c != goal]
    misled = 0
    for cell in cells:
        here = _empty_grid(cell, goal, conn)
        closer = [n for n in neighbours(obs, *cell, conn) if _empty_grid(n, goal, conn) < here]
        misled += bool(closer) and all(dist[n] >= dist[cell] for n in closer)
    return misled / len(cells) if cells else 0.0
