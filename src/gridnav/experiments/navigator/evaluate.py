"""``gridnav navigator eval``: a policy on held-out maps, MovingAI scenarios and map folders.

Every cell of the table (a family at a size, a MovingAI file, a folder's map) reports, for each
method, success, SPL (Anderson et al. 2018: shortest length / max(length taken, shortest), 0 on
a failure), collisions per episode and steps per episode, each a mean with its 95 % percentile
bootstrap interval over the maps. Held-out family maps use the seeds ``HELD_OUT_BASE + i``,
``i < maps``: never a training seed. Beside the navigator stands Sensing A* (A* on what the
robot has sensed, replanning when that blocks it: the map-free classic), on the same maps with
the same step limit.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from gridnav.agents.navigator_config import DEFAULT_ACT

NAVIGATOR, SENSING = "navigator", "sensing_astar"
METRICS = ("success", "spl", "collisions", "steps")
COLUMNS = ("source", "cell", "family", "size", "method", "maps") + tuple(
    f"{m}{s}" for m in METRICS for s in ("", "_lo", "_hi")
)


def _describe(values) -> dict:
    from gridnav.analysis.stats import describe

    d = describe(np.asarray(values, np.float64), n_resamples=2000)
    return {"": d.mean, "_lo": d.mean_lo, "_hi": d.mean_hi}


def _row(source, cell, family, size, method, reached, steps, collisions, optimal) -> dict:
    reached = np.asarray(reached, bool)
    steps, optimal = np.asarray(steps, np.float64), np.asarray(optimal, np.float64)
    spl = np.where(reached, optimal / np.maximum(steps, optimal), 0.0)
    row = {
        "source": source,
        "cell": cell,
        "family": family,
        "size": size,
        "method": method,
        "maps": int(reached.size),
    }
    for name, values in (
        ("success", reached),
        ("spl", spl),
        ("collisions", collisions),
        ("steps", steps),
    ):
        for suffix, v in _describe(values).items():
            row[f"{name}{suffix}"] = round(float(v), 4)
    return row


def _sensing(maps, limit) -> tuple:
    """Sensing A* on every map of a MapBatch (host), cut at the same step limit."""
    from gridnav.world import procgen
    from gridnav.world.planners import sensing_replanner

    reached, steps, coll = [], [], []
    for i in range(int(maps.seed.shape[0])):
        m = procgen.to_grid_map(maps, i)
        r = sensing_replanner(m.obstacles, m.start, m.goal, 4)
        ok = r.reached_goal and r.steps <= int(limit[i])
        reached.append(ok)
        steps.append(r.steps if ok else int(limit[i]))
        coll.append(r.collisions)
    return reached, steps, coll


def _cell_rows(policy, maps, limit, source, cell, family, size, baselines, act) -> list[dict]:
    from gridnav.experiments.navigator.rollout import episodes

    canvas = int(maps.obstacles.shape[-1])
    world = policy.world(canvas)
    ep = episodes(world, policy.params, maps, limit, int(np.max(limit)), act=act)
    optimal = np.asarray(maps.optimal)
    rows = [
        _row(source, cell, family, size, NAVIGATOR, ep.reached, ep.steps, ep.collisions, optimal)
    ]
    if SENSING in baselines:
        rows.append(_row(source, cell, family, size, SENSING, *_sensing(maps, limit), optimal))
    return rows


def family_rows(
    policy,
    families,
    sizes,
    maps: int,
    placement="family",
    baselines=(SENSING,),
    progress=None,
    ray=None,
    per_map: dict | None = None,
    act: str = DEFAULT_ACT,
) -> list[dict]:
    """Rows for ``maps`` held-out maps of each family at each size, family by family; with
    ``ray`` (a joined Ray), each family x size is a Ray task and the rows are the same. With
    ``per_map`` (:func:`gridnav.experiments.navigator.per_map.cell_rows`'s options and
    ``out``), each cell's rows end with the per-map learners' on a sample of its maps."""
    cells = [(family, size) for family in families for size in sizes]
    if ray is None:
        done = {}
        for family, size in cells:
            done[family, size] = family_cell(policy, family, size, maps, placement, baselines, act)
            if progress:
                progress(done[family, size][-1]["cell"])
    else:
        from gridnav.experiments.raycluster import stream

        done = {}

        def returned(cell, rows) -> None:
            done[cell] = rows
            if progress:
                progress(rows[-1]["cell"])

        calls = {cell: (policy, *cell, maps, placement, baselines, act) for cell in cells}
        stream(ray, family_cell, calls, returned)
    if per_map:
        from gridnav.experiments.navigator.per_map import cell_rows

        for family, size in cells:
            batch = held_out(family, size, maps, placement)
            cell = f"{family} {size}x{size}"
            done[family, size] += cell_rows(batch, cell, family, size, per_map, per_map["out"])
            if progress:
                progress(f"{cell}: per-map learners")
    return [row for cell in cells for row in done[cell]]


def held_out(family: str, size: int, maps: int, placement):
    """The cell's ``maps`` held-out maps (seeds ``HELD_OUT_BASE + i``), checked solvable."""
    import jax.numpy as jnp

    from gridnav.world import procgen

    batch = procgen.draw(
        procgen.held_out_seeds(maps), family, jnp.full((maps, 2), size, jnp.int32), size, placement
    )
    if not bool(np.all(np.asarray(batch.optimal) >= 0)):
        raise ValueError(f"{family} {size}: a held-out map came out unsolvable")
    return batch


def family_cell(
    policy, family: str, size: int, maps: int, placement, baselines, act=DEFAULT_ACT
) -> list[dict]:
    """The rows of one family at one size: the navigator's, then each baseline's."""
    from gridnav.agents.navigator import time_limit

    steps_per_cell = policy.header["config"]["steps_per_cell"]
    batch = held_out(family, size, maps, placement)
    limit = np.asarray(time_limit(batch.size, steps_per_cell))
    cell = f"{family} {size}x{size}"
    return _cell_rows(policy, batch, limit, "family", cell, family, size, baselines, act)


def _single_map_batch(obstacles: np.ndarray, pairs, canvas: int | None = None):
    """A MapBatch of one obstacle layout with several (start, goal) pairs, on a square canvas."""
    import jax.numpy as jnp

    from gridnav.world import procgen
    from gridnav.world.planners import distance_field

    h, w = obstacles.shape
    canvas = canvas or max(h, w)
    grid = np.ones((canvas, canvas), bool)
    grid[:h, :w] = obstacles
    optimal = []
    for start, goal in pairs:
        d = np.asarray(distance_field(jnp.asarray(grid), jnp.asarray(goal, jnp.int32), 4))
        optimal.append(int(d[start[1], start[0]]))
    n = len(pairs)
    return procgen.MapBatch(
        obstacles=jnp.broadcast_to(jnp.asarray(grid), (n, canvas, canvas)),
        size=jnp.tile(jnp.asarray([[w, h]], jnp.int32), (n, 1)),
        start=jnp.asarray([p[0] for p in pairs], jnp.int32),
        goal=jnp.asarray([p[1] for p in pairs], jnp.int32),
        optimal=jnp.asarray(optimal, jnp.int32),
        family=jnp.full(n, -1, jnp.int32),
        seed=jnp.zeros(n, jnp.uint32),
    )


def movingai_rows(
    policy,
    map_path,
    baselines=(SENSING,),
    limit_factor: float = 4.0,
    max_scenarios: int | None = None,
    act: str = DEFAULT_ACT,
) -> list[dict]:
    """Rows for every scenario of a MovingAI map (its ``.scen`` beside it), 4-connected, each
    with a step limit of ``limit_factor`` times its shortest 4-connected length."""
    from gridnav.world import mapfiles

    map_path = Path(str(map_path).removeprefix("movingai:"))
    obstacles = mapfiles.read_movingai_map(map_path)
    scen = mapfiles.movingai_scen_path(map_path)
    if scen is None:
        raise ValueError(f"{map_path}: no .scen beside it; allowed a MovingAI map with its .scen")
    scenarios = mapfiles.read_movingai_scen(scen, obstacles)[:max_scenarios]
    pairs = [(s.start, s.goal) for s in scenarios]
    batch = _single_map_batch(obstacles, pairs)
    optimal = np.asarray(batch.optimal)
    if (optimal < 0).any():
        bad = scenarios[int(np.argmax(optimal < 0))]
        raise ValueError(f"{scen}: line {bad.line}: unsolvable (no 4-connected path)")
    limit = np.ceil(limit_factor * np.maximum(optimal, 1)).astype(np.int32)
    return _cell_rows(
        policy, batch, limit, "movingai", map_path.name, "", max(obstacles.shape), baselines, act
    )


def folder_rows(policy, folder, baselines=(SENSING,), act: str = DEFAULT_ACT) -> list[dict]:
    """Rows for every map file in ``folder`` (any format ``--map`` reads), one map each."""
    from gridnav.world.mapfiles import load_map

    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"maps: {folder} is not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix in (".txt", ".yaml", ".map"))
    if not files:
        raise ValueError(f"maps: {folder} holds no .txt, .yaml or .map file")
    steps_per_cell = policy.header["config"]["steps_per_cell"]
    rows = []
    for path in files:
        m = load_map(str(path), connectivity=4)
        batch = _single_map_batch(m.obstacles, [(m.start, m.goal)])
        limit = np.asarray([int(np.ceil(steps_per_cell * m.width * m.height))], np.int32)
        rows += _cell_rows(
            policy, batch, limit, "folder", path.name, "", max(m.width, m.height), baselines, act
        )
    return rows


def write(
    rows: list[dict], out: Path, policy, command: str, t_start: float, act: str = DEFAULT_ACT
) -> Path:
    """``eval.csv``, ``eval.md``, ``eval.png`` and ``eval.json`` into ``out``."""
    import csv
    import io

    from gridnav import runfolder

    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    runfolder.write_text(out / "eval.csv", buf.getvalue())
    runfolder.write_text(out / "eval.md", markdown(out / "eval.csv", command))
    plot(rows, out / "eval.png")
    runfolder.write_json(
        out / "eval.json",
        {
            "command": command,
            "policy": policy_name(policy.path),
            "policy_sha256": _sha256(policy.path),
            "planner_assisted": policy.planner_assisted,
            "spec": policy.spec,
            "act": act,
            "held_out_seeds": "family maps: HELD_OUT_BASE + i (2**31 + i), i < maps",
            "wall_s": round(time.perf_counter() - t_start, 2),
        },
    )
    return out


def policy_name(path) -> str:
    """How a result names its policy: the packaged one by its place in the package (not this
    machine's path to it), any other as given."""
    from gridnav.experiments.navigator.policyfile import packaged

    if Path(path).resolve() == packaged():
        return "gridnav/policies/navigator.npz (packaged)"
    return str(path)


def _sha256(path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def markdown(csv_path: Path, command: str) -> str:
    """The table of ``eval.csv`` as Markdown (as the docs render it), with its command."""
    from gridnav.analysis.doctables import render_navigator_eval

    return f"Made by `{command}`.\n\n{render_navigator_eval(csv_path)}"


def plot(rows: list[dict], path: Path) -> Path:
    """Success and SPL by cell (family x size, then files), a bar per method, 95 % intervals."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gridnav import runfolder

    cells = list(dict.fromkeys(r["cell"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, axes = plt.subplots(
        2, 1, figsize=(max(6, 0.9 * len(cells) + 2), 5.6), dpi=120, sharex=True
    )
    width = 0.8 / len(methods)
    colors = {NAVIGATOR: "#1f77b4", SENSING: "#8c8c8c"}
    for ax, metric, label in zip(axes, ("success", "spl"), ("success", "SPL"), strict=True):
        for k, method in enumerate(methods):
            got = {r["cell"]: r for r in rows if r["method"] == method}
            offset = (k - (len(methods) - 1) / 2) * width
            xs = [i + offset for i, c in enumerate(cells) if c in got]
            rs = [got[c] for c in cells if c in got]
            ys = [float(r[metric]) for r in rs]
            err = [
                [y - float(r[metric + "_lo"]) for y, r in zip(ys, rs, strict=True)],
                [float(r[metric + "_hi"]) - y for y, r in zip(ys, rs, strict=True)],
            ]
            ax.bar(
                xs,
                ys,
                width,
                yerr=err,
                capsize=2,
                label=method.replace("_", " "),
                color=colors.get(method),
            )
        ax.set_ylabel(f"{label} (95 % CI)")
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower left")
    axes[1].set_xticks(range(len(cells)), cells, rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return runfolder.atomic_write(path, lambda f: f.write(buf.getvalue()))


def replot(folder: Path) -> Path:
    """``eval.png`` drawn again from a folder's ``eval.csv``."""
    import csv

    with (Path(folder) / "eval.csv").open(newline="") as f:
        return plot(list(csv.DictReader(f)), Path(folder) / "eval.png")
