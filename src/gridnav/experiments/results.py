"""The tables of a finished run, filled learner by learner and planner by planner, and written as
the run folder's result files (``runfolder``'s schema).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gridnav import runfolder
from gridnav.experiments.config import StudyConfig


def evaluation_rows(name, paths, grid_map, eval_collisions, train, first_success):
    """One dict per experiment with the path metrics of
    :func:`gridnav.analysis.metrics.path_metrics`."""
    from gridnav.analysis.metrics import path_metrics

    rows = []
    for i, path in enumerate(paths):
        pm = path_metrics(path, grid_map.goal, grid_map.optimal_length)
        rows.append(
            {
                "algorithm": name,
                "experiment": i,
                "success": bool(pm["success"]),
                "path_length": int(pm["path_length"]),
                "optimal_length": grid_map.optimal_length,
                "length_ratio": float(pm["length_ratio"]),
                "spl": float(pm["spl"]),
                "turns": int(pm["turns"]),
                "reversals": int(pm["reversals"]),
                "heading_change": float(pm["heading_change"]),
                "eval_collisions": int(eval_collisions[i]),
                "train_collisions": int(train[i]),
                "first_success_episode": int(first_success[i]),
            }
        )
    return rows


class Results:
    """The tables of a finished study, filled learner by learner and planner by planner."""

    def __init__(self, grid_map):
        self.grid_map = grid_map
        self.episodes = {c: [] for c in runfolder.EPISODE_COLUMNS}
        self.evaluation, self.paths, self.timings, self.policies = [], {}, {}, {}
        self.training = {c: [] for c, _ in runfolder.TRAINING_SCHEMA}

    def add_learner(self, name: str, result) -> None:
        from gridnav.experiments.runner import policy_arrays

        n, m = result.returns.shape
        self.timings[name] = {
            "compile_s": round(result.compile_s, 3),
            "run_s": round(result.run_s, 3),
            "env_steps_max": int(result.env_steps.max()),
            "env_steps_mean": float(result.env_steps.mean()),
            "gflop_per_experiment": result.flops_per_experiment / 1e9,
            "gflop_done": None if result.flops_done is None else result.flops_done / 1e9,
            "batch_sizes": [int(b) for b in result.extra.get("batch_sizes", [])],
        }
        ep = self.episodes
        ep["algorithm"] += [name] * (n * m)
        ep["experiment"].append(np.repeat(np.arange(n, dtype=np.int32), m))
        ep["episode"].append(np.tile(np.arange(m, dtype=np.int32), n))
        ep["return"].append(result.returns.reshape(-1).astype(np.float32))
        ep["length"].append(result.lengths.reshape(-1).astype(np.int32))
        ep["collisions"].append(result.collisions.reshape(-1).astype(np.int32))
        ep["success"].append(result.success.reshape(-1))
        first = np.where(result.success.any(1), result.success.argmax(1), -1)
        train = result.collisions.sum(1)
        self.evaluation += evaluation_rows(
            name, result.paths, self.grid_map, result.eval_collisions, train, first
        )
        self.paths[name] = [[list(c) for c in p] for p in result.paths]
        self.add_diagnostics(name, result.extra.get("diagnostics"))
        # A suite's resumed batch has its policy as saved arrays already.
        saved = result.extra.get("policy_arrays")
        self.policies[name] = saved if saved is not None else policy_arrays(result.policy)

    def add_diagnostics(self, name: str, diagnostics: dict | None) -> None:
        """The learner's per-chunk diagnostics as tidy rows of ``training.parquet``."""
        if not diagnostics or not len(diagnostics["records"]):
            return
        names, records = diagnostics["names"], diagnostics["records"]
        k = len(names)
        t = self.training
        t["algorithm"] += [name] * (len(records) * k)
        t["experiment"].append(np.repeat(records[:, 0].astype(np.int32), k))
        t["env_step"].append(np.repeat(records[:, 1].astype(np.int64), k))
        t["name"] += list(names) * len(records)
        t["value"].append(records[:, 2:].reshape(-1))

    def add_planner(self, name: str) -> None:
        from gridnav.world.planners import plan, sensing_replanner

        g, hits = self.grid_map, 0
        if name == "sensing":  # it walks the true map, so it can report its own collisions
            walked = sensing_replanner(g.obstacles, g.start, g.goal, g.connectivity)
            path, hits = walked.path, walked.collisions
        else:
            path = plan(name, g) or [g.start]
        self.evaluation += evaluation_rows(name, [path], g, [hits], [0], [-1])
        self.paths[name] = [[list(c) for c in path]]

    def write(self, work: Path, config: StudyConfig) -> None:
        """The result files of the run folder schema (``runfolder``), manifest aside."""
        from gridnav.world.mapfiles import format_ascii

        runfolder.write_json(work / "config.json", config.to_dict())
        runfolder.write_text(work / "map.txt", format_ascii(self.grid_map))
        episodes = {
            c: v if c == "algorithm" or not v else np.concatenate(v)
            for c, v in self.episodes.items()
        }
        runfolder.write_parquet(work / "episodes.parquet", episodes, runfolder.EPISODE_SCHEMA)
        columns = {k: [r[k] for r in self.evaluation] for k in runfolder.EVALUATION_COLUMNS}
        runfolder.write_parquet(work / "evaluation.parquet", columns, runfolder.EVALUATION_SCHEMA)
        runfolder.write_json(work / "paths.json", self.paths)
        if self.training["algorithm"]:
            training = {
                c: v if c in ("algorithm", "name") else np.concatenate(v)
                for c, v in self.training.items()
            }
            runfolder.write_parquet(work / "training.parquet", training, runfolder.TRAINING_SCHEMA)
        (work / "policies").mkdir(exist_ok=True)
        for name, arrays in self.policies.items():
            runfolder.write_npz(work / "policies" / f"{name}.npz", arrays)
