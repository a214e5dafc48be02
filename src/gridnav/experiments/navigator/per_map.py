"""The per-map learners beside the navigator: the paper's protocol, trained afresh on each map.

``gridnav navigator eval --per-map dqn,ppo`` takes the first ``--per-map-maps`` (default 20) of
a cell's held-out maps, writes each as an ASCII map file, and runs them as one
:func:`gridnav.experiments.suite.run_suite` (its batching by shape, its resume, its scaled
defaults, its executor): every learner trained ``--per-map-experiments`` times x
``--per-map-episodes`` episodes on every map, in the default map-free world. Each map's mean
over its experiments (the final greedy path's success, SPL, blocked moves and length) is one
value of the cell's row, so a per-map learner's interval is over the same maps as the
navigator's; the row's ``maps`` is the sample's size. The suite folders stay under
``<out>/per-map/`` (their training collisions included: what a new map costs such a learner).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def suffix(learner: str) -> str:
    """A per-map learner's method name in the table."""
    return f"{learner}_per_map"


def grid_maps(batch, count: int, name: str) -> list:
    """The first ``count`` maps of a MapBatch as GridMaps (each cropped to its own size)."""
    from gridnav.world.maps import GridMap

    out = []
    for i in range(min(count, int(batch.obstacles.shape[0]))):
        w, h = (int(v) for v in np.asarray(batch.size[i]))
        out.append(
            GridMap(
                np.asarray(batch.obstacles[i])[:h, :w],
                tuple(int(v) for v in np.asarray(batch.start[i])),
                tuple(int(v) for v in np.asarray(batch.goal[i])),
                name=f"{name}-{i}",
            )
        )
    return out


def cell_rows(batch, cell: str, family: str, size: int, options: dict, out: Path) -> list[dict]:
    """One row per per-map learner for a cell's held-out ``batch``; ``options``: learners,
    maps, experiments, episodes, seed, executor, address, progress."""
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.suite import SuiteConfig, run_suite
    from gridnav.world.mapfiles import write_ascii

    slug = cell.replace(" ", "-")
    folder = Path(out) / "per-map" / slug
    (folder / "maps").mkdir(parents=True, exist_ok=True)
    files = []
    for m in grid_maps(batch, options["maps"], slug):
        path = folder / "maps" / f"{m.name}.txt"
        if not path.exists():  # written once: a rerun resumes the same suite
            write_ascii(m, path)
        files.append(str(path))
    protocol = ProtocolConfig(options["experiments"], options["episodes"], options["seed"])
    # given: --per-map-episodes holds on every map; the map's rule, which doubles the episodes
    # where it picks the sparse reward, sets only what the user left to it
    given = frozenset({"protocol.experiments", "protocol.episodes"})
    study = StudyConfig(methods=tuple(options["learners"]), protocol=protocol, given=given)
    config = SuiteConfig(maps=tuple(files), study=study, name=f"per-map-{slug}")
    suite = run_suite(
        config,
        folder / "suite",
        progress=options.get("progress", False),
        log=lambda _: None,
        executor=options.get("executor", "local"),
        address=options.get("address"),
    )
    return [
        _row(suite / "evaluation.parquet", learner, cell, family, size)
        for learner in options["learners"]
    ]


def _row(table: Path, learner: str, cell: str, family: str, size: int) -> dict:
    """The learner's row: each metric's mean over the maps of its per-map means."""
    import pyarrow.parquet as pq

    from gridnav.experiments.navigator.evaluate import _describe

    t = pq.read_table(table).to_pydict()  # pandas is not a dependency
    keep = np.asarray(t["method"]) == learner
    col = {k: np.asarray(v)[keep] for k, v in t.items()}
    reached = col["success"].astype(bool)
    steps, optimal = col["path_length"].astype(float), col["optimal_length"].astype(float)
    values = {
        "success": reached.astype(float),
        "spl": np.where(reached, optimal / np.maximum(steps, optimal), 0.0),
        "collisions": col["eval_collisions"].astype(float),
        "steps": steps,
    }
    maps, which = np.unique(col["map"], return_inverse=True)
    counts = np.bincount(which, minlength=len(maps))
    row = {
        "source": "family",
        "cell": cell,
        "family": family,
        "size": size,
        "method": suffix(learner),
        "maps": int(len(maps)),
    }
    for name, v in values.items():
        per_map = np.bincount(which, weights=v, minlength=len(maps)) / counts
        for s, d in _describe(per_map).items():
            row[f"{name}{s}"] = round(float(d), 4)
    return row
