"""Saved policies, evaluated again: ``gridnav eval RUN_DIR [--map SPEC] [--episodes N]``.

Each learner's final parameters live in ``policies/<learner>.npz`` (plain arrays, loaded with
``allow_pickle=False``, so a file can run no code). They are checked against a fresh policy of
the run's config on the target map (names, shapes, dtypes) and rolled out greedily, writing the
same evaluation table as training does into ``RUN_DIR/eval-<map>/``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from gridnav import runfolder
from gridnav.experiments.config import StudyConfig


def load_policy(path: Path, like) -> object:
    """The pytree ``like`` (a fresh batched policy) filled with the arrays saved in ``path``."""
    import jax

    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ValueError(f"policy: {path} is missing") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"policy: {path} cannot be read ({e})") from None
    leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    names = [jax.tree_util.keystr(k) for k, _ in leaves]
    if sorted(arrays) != sorted(names):
        raise ValueError(
            f"policy: {path} holds {sorted(arrays)[:4]}..., this learner needs "
            f"{names[:4]}... (a policy of another algorithm or network?)"
        )
    out = []
    for name, (_, leaf) in zip(names, leaves, strict=True):
        value = arrays[name]
        if value.shape != leaf.shape or value.dtype != leaf.dtype:
            raise ValueError(
                f"policy: {path} array {name} has shape {value.shape} {value.dtype}, this map "
                f"and config need {tuple(leaf.shape)} {leaf.dtype} (another observation size?)"
            )
        out.append(value)
    return jax.tree.unflatten(jax.tree.structure(like), out)


def evaluate_run(run_dir, map_spec: str | None = None, episodes: int = 1, seed: int = 0) -> Path:
    """Greedy evaluation of every saved policy of ``run_dir``; returns the output folder."""
    import jax

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.experiments.results import evaluation_rows
    from gridnav.validation import positive_int
    from gridnav.world.env import GridNavEnv
    from gridnav.world.mapfiles import load_map

    run_dir = Path(run_dir)
    positive_int("episodes", episodes, 10_000)
    cfg_file = run_dir / "config.json"
    if not run_dir.is_dir():
        raise ValueError(f"run_dir: {run_dir} is not a folder")
    try:
        config = StudyConfig.from_dict(json.loads(cfg_file.read_text()))
    except FileNotFoundError:
        raise ValueError(f"run_dir: {cfg_file} is missing; allowed a gridnav run folder") from None
    except (OSError, ValueError, json.JSONDecodeError) as e:
        raise ValueError(f"run_dir: {cfg_file} is not a valid gridnav config ({e})") from None
    grid_map = load_map(map_spec or config.map, connectivity=config.connectivity)
    env = GridNavEnv.for_world(grid_map, config.world, config.observation)
    env_params = env.make_params(grid_map, config.world)
    n = config.protocol.experiments
    keys = runner.experiment_keys(config.protocol.seed, n)

    rows, paths = [], {}
    for name in config.learners:
        cls, _ = learner_classes(name)
        learner = cls(env, config.algos[name])
        like = jax.vmap(learner.init, in_axes=(0, None, None))(keys, env_params, 1)
        policy = load_policy(run_dir / "policies" / f"{name}.npz", learner.policy_params(like))
        state = learner.with_policy(like, policy)
        paths[name] = []
        for e in range(episodes):
            ekeys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, seed * 100_003 + e)
            greedy = runner.evaluate_greedy(learner, state, env_params, ekeys)
            ps, hits = greedy.paths, greedy.collisions.tolist()
            for row in evaluation_rows(name, ps, grid_map, hits, [0] * n, [-1] * n):
                row["episode"] = e
                rows.append(row)
            paths[name].append([[list(c) for c in p] for p in ps])
    if not rows:
        raise ValueError(f"run_dir: {run_dir} has no learners to evaluate")

    target = run_dir / f"eval-{Path(grid_map.name).stem}"
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=run_dir))
    try:
        for row in rows:
            del row["train_collisions"], row["first_success_episode"]
        runfolder.write_parquet(
            tmp / "evaluation.parquet", {k: [r[k] for r in rows] for k in rows[0]}
        )
        runfolder.write_json(tmp / "paths.json", paths)
        runfolder.write_text(tmp / "map.txt", _ascii(grid_map))
        if target.exists():
            shutil.rmtree(target)
        tmp.replace(target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def _ascii(grid_map) -> str:
    from gridnav.world.mapfiles import format_ascii

    return format_ascii(grid_map)


def summary_lines(out: Path) -> list[str]:
    """One line per learner: success and optimal-length rate of the evaluation in ``out``."""
    t = runfolder.read_parquet(out / "evaluation.parquet").to_pydict()
    lines = []
    for name in dict.fromkeys(t["algorithm"]):
        idx = [i for i, a in enumerate(t["algorithm"]) if a == name]
        ok = sum(t["success"][i] for i in idx)
        opt = sum(t["success"][i] and t["path_length"][i] == t["optimal_length"][i] for i in idx)
        lines.append(
            f"{name:>10}: reached the goal {ok}/{len(idx)}, optimal length {opt}/{len(idx)}"
        )
    return lines
