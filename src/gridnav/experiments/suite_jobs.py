"""A suite's jobs: which maps train together under which config, and training them.

Each map's study config is the suite's with the map's scaled defaults applied
(:func:`gridnav.experiments.scaling.scaled_config`: what ``gridnav train --map SPEC`` with the
same options would run). A job is one learner on maps of one shape whose resolved world and
learner settings agree, trained in one compiled program
(:func:`gridnav.experiments.suite_batch.train_batch`); maps of one shape that the rule gives
other settings (a 20x20 maze and an open 20x20 map) train in jobs of their own. Jobs run a few
at a time on threads here, or each as a Ray task (:func:`train_ray`).
"""

from __future__ import annotations

import dataclasses
import json
import threading
from dataclasses import dataclass
from pathlib import Path

from gridnav.experiments.config import StudyConfig
from gridnav.experiments.suite_batch import train_batch


@dataclass
class Job:
    learner: str
    maps: list
    study: StudyConfig
    """The maps' resolved config (the rule applied; the same world and learner settings)."""
    part: int = 1
    """1 for the shape's first job of this learner, 2, 3, ... for those the rule split off."""

    @property
    def label(self) -> str:
        w, h, c = self.maps[0].shape
        base = f"{self.learner}-{w}x{h}-c{c}"
        return base if self.part == 1 else f"{base}-{self.part}"


def resolved_configs(config, maps) -> dict:
    """``{folder: (study config, scaling record)}``: each map's config, its rule applied."""
    from gridnav.experiments.scaling import scaled_config

    return {m.folder: scaled_config(config.map_config(m.spec), m.grid_map) for m in maps}


def make_jobs(config, groups, resolved: dict) -> list[Job]:
    """Per shape group and learner, one job per distinct resolved (world, protocol, learner)
    setting, in the order of the maps (the map's rule may give a map more episodes)."""
    jobs = []
    for group in groups:
        for name in config.learners:
            parts: dict[str, list] = {}
            for m in group:
                study = resolved[m.folder][0]
                key = json.dumps(
                    [
                        dataclasses.asdict(study.world),
                        dataclasses.asdict(study.protocol),
                        dataclasses.asdict(study.algos[name]),
                    ],
                    sort_keys=True,
                    default=str,
                )
                parts.setdefault(key, []).append(m)
            for k, members in enumerate(parts.values(), 1):
                jobs.append(Job(name, members, resolved[members[0].folder][0], k))
    return jobs


def done_file(work: Path, job: Job) -> Path:
    return work / "checkpoints" / f"{job.label}.done.npz"


def _learner(job: Job):
    from gridnav.agents.registry import learner_classes
    from gridnav.world.env import GridNavEnv

    cls, _ = learner_classes(job.learner)
    study = job.study
    env = GridNavEnv.for_world(job.maps[0].grid_map, study.world, study.observation)
    return cls(env, study.algos[job.learner])


def train_jobs(jobs, work, progress, checkpoint_every_s, chunk_steps) -> list:
    """Every job's per-map results, in ``jobs`` order, a few jobs at a time."""
    from concurrent.futures import ThreadPoolExecutor

    from gridnav.experiments import runner
    from gridnav.experiments.interrupts import StudyInterrupted, results_of
    from gridnav.experiments.progress import progress_bar
    from gridnav.parallel import workers

    stop = threading.Event()

    def train_one(position, job):
        # the job's own protocol: the map's rule may give its maps more episodes than the
        # suite's (as the Ray path does, from the job's study)
        protocol = job.study.protocol
        n, m, seed = protocol.experiments, protocol.episodes, protocol.seed
        w, h, _ = job.maps[0].shape
        label = f"{job.learner} {w}x{h}x{len(job.maps)}"
        bar = progress_bar(label, n * m * len(job.maps), progress, position)
        try:
            return train_batch(
                _learner(job),
                job.maps,
                job.study.world,
                n,
                m,
                seed=seed,
                chunk_steps=chunk_steps,
                progress=bar.update_to,
                checkpoint=work / "checkpoints" / f"{job.label}.npz",
                checkpoint_every_s=checkpoint_every_s,
                stop=stop,
                done_file=done_file(work, job),
            )
        finally:
            bar.close()

    pool = ThreadPoolExecutor(max_workers=workers(len(jobs)))
    futures = [pool.submit(train_one, i, job) for i, job in enumerate(jobs)]
    try:
        return results_of(futures)
    except (KeyboardInterrupt, runner.Interrupted):
        stop.set()
        pool.shutdown(wait=True, cancel_futures=True)
        raise StudyInterrupted(
            f"interrupted; checkpoints are saved in {work}; run the same command again to resume"
        ) from None
    finally:
        pool.shutdown(wait=True)


def train_ray(ray, jobs, work: Path, progress: bool, chunk_steps: int) -> None:
    """Each job without a done file as a Ray task; its done file written as it returns."""
    from gridnav.experiments.interrupts import StudyInterrupted
    from gridnav.experiments.progress import cells_bar
    from gridnav.experiments.raycluster import stream
    from gridnav.experiments.suite_batch import remote_batch, write_done

    todo = {j.label: j for j in jobs if not done_file(work, j).exists()}
    (work / "checkpoints").mkdir(parents=True, exist_ok=True)
    bar = cells_bar("on Ray", len(todo), progress, unit="batch")

    def returned(label: str, arrays: dict) -> None:
        write_done(done_file(work, todo[label]), arrays)
        bar.update(1)

    calls = {k: (j.study.to_dict(), j.learner, j.maps, chunk_steps) for k, j in todo.items()}
    try:
        stream(ray, remote_batch, calls, returned)
    except KeyboardInterrupt:
        raise StudyInterrupted(
            f"interrupted; finished batches are saved in {work}; run the same command again "
            "to resume"
        ) from None
    finally:
        bar.close()


def job_timing(job: Job, results) -> dict:
    first = results[0]
    done = first.extra.get("batch_flops_done")  # None: a batch finished before it was kept
    return {
        "learner": job.learner,
        "maps": [m.folder for m in job.maps],
        "compile_s": round(first.compile_s, 3),
        "run_s": round(first.run_s, 3),
        "iterations": int(first.iterations),
        "batch_sizes": [int(b) for b in first.extra.get("batch_sizes", [])],
        "env_steps_max": int(max(r.env_steps.max() for r in results)),
        "gflop_done": None if done is None else done / 1e9,
    }
