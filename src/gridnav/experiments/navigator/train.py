"""``gridnav navigator train``: one policy over a stream of procedural maps, into a run folder.

The run folder holds ``config.json`` (the resolved :class:`NavigatorConfig`), ``curve.csv``
(per logged update: env steps, the training episodes' success, collisions and steps, losses,
and the greedy success on held-out maps of every family and size), ``curve.png``,
``policy.npz`` (:mod:`gridnav.experiments.navigator.policyfile`) and ``manifest.json``. While it
trains, ``checkpoint.npz`` holds the whole training state (written atomically at most every
``checkpoint_every`` seconds); rerunning the same command resumes from it, and another config
into the same folder is refused with the differing fields named.

The held-out curve uses seeds from ``HELD_OUT_BASE + CURVE_OFFSET`` up: held out from
training, and apart from the ones ``navigator eval`` reports (which start at the base).
"""

from __future__ import annotations

import csv
import functools
import io
import json
import time
from pathlib import Path

import numpy as np

CURVE_OFFSET = 10**9


@functools.cache
def _curve_maps(family: str, size: int, count: int, canvas: int, steps_per_cell: float):
    """The held-out maps of the training curve and their time limits (drawn once per run)."""
    import jax.numpy as jnp

    from gridnav.agents.navigator import time_limit
    from gridnav.world import procgen

    seeds = procgen.held_out_seeds(count, CURVE_OFFSET)
    maps = procgen.draw(seeds, family, jnp.full((count, 2), size, jnp.int32), canvas)
    limit = time_limit(maps.size, steps_per_cell)
    return maps, limit, int(limit.max())


def held_out_success(config, params, maps_per_cell: int) -> dict:
    """Greedy success on ``maps_per_cell`` held-out maps of each family and training size."""
    from gridnav.experiments.navigator.rollout import greedy_episodes

    out = {}
    for family in config.families:
        for size in config.sizes:
            maps, limit, length = _curve_maps(
                family, size, maps_per_cell, config.canvas, config.steps_per_cell
            )
            ep = greedy_episodes(config.world, params, maps, limit, length)
            out[f"heldout_{family}_{size}"] = float(np.mean(np.asarray(ep.reached)))
    return out


def _check_folder(out: Path, config) -> None:
    saved = out / "config.json"
    if not saved.exists():
        return
    from gridnav.agents.navigator_config import identity

    old, new = identity(json.loads(saved.read_text())), identity(config.to_dict())
    differ = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
    if differ:
        raise ValueError(
            f"out: {out} holds a navigator run with another config (fields differ: "
            f"{', '.join(differ)}); choose another --out or delete it"
        )


def _write_curve(out: Path, rows: list[dict]) -> None:
    from gridnav import runfolder

    buf = io.StringIO()
    names = list(rows[0]) if rows else ["update"]
    writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    runfolder.write_text(out / "curve.csv", buf.getvalue())


def _read_curve(out: Path) -> list[dict]:
    path = out / "curve.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def plot_curve(out: Path, rows: list[dict]) -> Path:
    """``curve.png``: training success and held-out success per family against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gridnav import runfolder

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    steps = [r["env_steps"] / 1e6 for r in rows]
    ax.plot(steps, [r["train_success"] for r in rows], color="0.6", lw=1, label="training episodes")
    for key in rows[0] if rows else []:
        if key.startswith("heldout_"):
            pts = [(s, r[key]) for s, r in zip(steps, rows, strict=True) if r[key] == r[key]]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker=".", label=key[8:].replace("_", " "))
    ax.set_xlabel("env steps (millions)")
    ax.set_ylabel("success")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.set_title("Navigator training: held-out greedy success by family and size")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return runfolder.atomic_write(out / "curve.png", lambda f: f.write(buf.getvalue()))


def train(
    config,
    out: Path,
    *,
    eval_every: int = 10,
    eval_maps: int = 64,
    checkpoint_every: float = 30.0,
    progress: bool = True,
    log=print,
) -> Path:
    """Train ``config`` (a :class:`~gridnav.agents.navigator.NavigatorConfig`) into ``out``."""
    from gridnav import runfolder

    out = Path(out)
    if eval_every < 1 or eval_maps < 1:
        raise ValueError(
            f"eval_every / eval_maps: got {eval_every} / {eval_maps}, allowed integers >= 1"
        )
    _check_folder(out, config)
    if (out / "policy.npz").exists() and not (out / "checkpoint.npz").exists():
        log(f"navigator: {out} is finished already; nothing to do")
        return out
    out.mkdir(parents=True, exist_ok=True)
    with runfolder.RunLock(out, log):
        runfolder.write_json(out / "config.json", config.to_dict())
        return _train(config, out, eval_every, eval_maps, checkpoint_every, progress, log)


def _train(config, out, eval_every, eval_maps, checkpoint_every, progress, log):
    import jax

    from gridnav import runfolder
    from gridnav.agents.navigator import make_trainer
    from gridnav.experiments import checkpoint
    from gridnav.experiments.navigator import policyfile
    from gridnav.experiments.provenance import _packages, source_state

    t_start = time.perf_counter()
    source = source_state()  # the code the run starts with (a change by its end is flagged)
    init, update = make_trainer(config)
    state = jax.jit(init)(jax.random.key(config.seed))
    from gridnav.agents.navigator_config import identity

    # identity(): a checkpoint written before a field was added still resumes
    meta = {"config": json.dumps(identity(config.to_dict()), sort_keys=True)}
    ckpt = out / "checkpoint.npz"
    rows = []
    if ckpt.exists():
        state, done = checkpoint.load_state(ckpt, state, meta)
        rows = [r for r in _read_curve(out) if r["update"] <= done]
        log(f"navigator: resuming {out} at update {done} of {config.updates}")
    step = jax.jit(update, donate_argnums=0)
    bar = _bar(config.updates, int(state.update), progress)
    last_save = time.perf_counter()
    try:
        while int(state.update) < config.updates:
            state, metrics = step(state)
            u = int(state.update)
            row = {
                "update": u,
                "env_steps": u * config.steps_per_update,
                "wall_s": round(time.perf_counter() - t_start, 2),
            }
            row.update({f"train_{k}": float(v) for k, v in metrics.items()})
            if u % eval_every == 0 or u == config.updates:
                row.update(held_out_success(config, state.params, eval_maps))
            elif rows:
                row.update({k: float("nan") for k in rows[-1] if k.startswith("heldout_")})
            rows.append(row)
            bar.update(1)
            bar.set_postfix(success=f"{row['train_success']:.2f}", refresh=False)
            if time.perf_counter() - last_save >= checkpoint_every and u < config.updates:
                rows = _fill(rows)
                _write_curve(out, rows)
                checkpoint.save_state(ckpt, state, u, meta)
                last_save = time.perf_counter()
    finally:
        bar.close()
    rows = _fill(rows)
    _write_curve(out, rows)
    plot_curve(out, rows)
    world = config.world
    network = {"conv": list(config.conv), "hidden": config.hidden, "sweeps": config.sweeps}
    policyfile.save(
        out / "policy.npz", jax.device_get(state.params), world.spec(), network, config.to_dict()
    )
    now = source_state()
    changed = {} if now == source else {"source_changed_during_run": True, "source_at_end": now}
    runfolder.write_json(
        out / "manifest.json",
        {
            "command": "gridnav navigator train",
            "packages": _packages(),
            **source,
            **changed,
            "seed": config.seed,
            "map_seeds": "training maps: seeds below 2**31 drawn on device from the trainer's key",
            "wall_s": round(time.perf_counter() - t_start, 2),
            "env_steps": int(state.update) * config.steps_per_update,
            "jax_backend": jax.default_backend(),
        },
    )
    ckpt.unlink(missing_ok=True)
    log(f"navigator: policy written to {out / 'policy.npz'}")
    return out


def _fill(rows: list[dict]) -> list[dict]:
    """Every row with every held-out column (NaN where not measured), for one CSV header."""
    keys = [k for k in (rows[-1] if rows else {}) if k.startswith("heldout_")]
    return [{**{k: float("nan") for k in keys}, **r} for r in rows]


def _bar(total: int, done: int, enabled: bool):
    import sys

    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=done,
        desc="navigator",
        unit="update",
        disable=not enabled,
        file=sys.stderr,
        dynamic_ncols=True,
    )
