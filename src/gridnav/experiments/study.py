"""The paper's study: every method on one map, N experiments x M episodes, written to a run folder.

``run_study(config, out)`` trains the learners (each vmapped over its experiments), plans with
the classic planners, evaluates every greedy path with the same metrics, and writes
``config.json``, ``map.txt``, ``episodes.parquet``, ``evaluation.parquet``, ``paths.json``,
``policies/<learner>.npz`` and ``manifest.json``. Files are first written to a work folder
beside ``out`` and moved into place at the end, so an interrupted run leaves no partial results.
"""

from __future__ import annotations

import math
import shutil
import threading
import time
from pathlib import Path

from gridnav import runfolder
from gridnav.experiments import provenance
from gridnav.experiments.config import MAX_STATE_BYTES, StudyConfig  # noqa: F401  (re-exported)
from gridnav.experiments.interrupts import (  # noqa: F401  (re-exported: the study's API)
    StudyInterrupted,
    finishing,
    results_of,
)
from gridnav.experiments.preflight import (  # noqa: F401  (re-exported: the study's API)
    check_before_training,
    discount_of,
    estimate_state_bytes,
    learner_discounts,
)
from gridnav.experiments.progress import progress_bar
from gridnav.experiments.provenance import (  # noqa: F401  (re-exported: the study's API)
    PACKAGE,
    SIMD_FLAG,
    _cpu,
    _packages,
    manifest,
    source_state,
)
from gridnav.experiments.results import Results, evaluation_rows  # noqa: F401  (re-exported)
from gridnav.experiments.workfolder import (  # noqa: F401  (re-exported: the study's API)
    RESULT_FILES,
    check_output,
    first_source,
    move_into_place,
    prepare_work,
    work_dir,
)


def study_map(config: StudyConfig):
    """The study's GridMap (its ``map`` spec at its ``connectivity``)."""
    from gridnav.world.mapfiles import load_map

    try:
        return load_map(config.map, connectivity=config.connectivity)
    except ValueError as e:
        msg = str(e)
        if not msg.startswith("map"):  # name the field, once
            msg = f"map: {msg}".replace(f"map: {config.map}: map: ", f"map: {config.map}: ")
        raise ValueError(msg) from None


def run_study(
    config: StudyConfig,
    out,
    progress: bool = True,
    log=print,
    checkpoint_every_s: float = 15.0,
    chunk_steps: int = 2000,
    tensorboard=None,
    meanwhile=None,
) -> Path:
    """Run the whole study into ``out`` (see the module docstring); returns ``out``.

    Checkpoints of every learner's batched state are written to :func:`work_dir` at chunk
    boundaries (at most every ``checkpoint_every_s`` seconds); running the same config on the
    same ``out`` again resumes from them. Ctrl-C saves a checkpoint and raises
    :class:`StudyInterrupted`. One run at a time writes ``out`` (``runfolder.RunLock``).
    ``tensorboard`` (a folder) gets live event files of every learner's diagnostics.
    ``meanwhile()``, if given, runs once in this thread while the learners train, after the
    first chunk (whose tracing it would slow, both needing the interpreter): the CLI imports
    what its report needs there.
    """
    out = Path(out)
    if tensorboard is not None:
        from gridnav.experiments.tensorboard import check_logdir

        check_logdir(tensorboard)
    config, scaling = scaled_study(config)
    if check_output(out, config) == "finished":
        log(f"{out} already holds this finished run; nothing to recompute")
        return out
    with runfolder.RunLock(out, log):
        if check_output(out, config) == "finished":  # another run finished it meanwhile
            log(f"{out} already holds this finished run; nothing to recompute")
            return out
        return _run_study_locked(
            config,
            out,
            progress,
            log,
            checkpoint_every_s,
            chunk_steps,
            tensorboard,
            meanwhile,
            scaling,
        )


def scaled_study(config: StudyConfig):
    """``(config, record)``: the study's config with the map's rule applied to the settings
    the user did not give (:func:`gridnav.experiments.scaling.scaled_config`)."""
    from gridnav.experiments.scaling import scaled_config

    return scaled_config(config, study_map(config))


def _run_study_locked(
    config,
    out,
    progress,
    log,
    checkpoint_every_s,
    chunk_steps,
    tensorboard=None,
    meanwhile=None,
    scaling=None,
) -> Path:
    from gridnav.world.env import GridNavEnv

    t_start, source = time.perf_counter(), provenance.source_state()
    grid_map = study_map(config)
    env = GridNavEnv.for_world(grid_map, config.world, config.observation)
    check_before_training(config, grid_map, env, log)
    if scaling is not None:  # said once the study is known to fit and its world to be safe
        from gridnav.experiments.scaling import changed_words

        if words := changed_words(scaling, config):
            log(words)
    work = work_dir(out)
    if prepare_work(work, config):
        log(f"resuming the unfinished run in {work}")
    source = first_source(work, source)
    trained = _train_learners(
        config,
        grid_map,
        env,
        work,
        progress,
        checkpoint_every_s,
        chunk_steps,
        tensorboard,
        meanwhile,
    )
    with finishing(log):  # training is done: a Ctrl-C now no longer loses anything
        results = Results(grid_map)
        for name, result in zip(config.learners, trained, strict=True):
            results.add_learner(name, result)
        for name in config.planners:
            results.add_planner(name)
        # A failure below leaves the work folder and its checkpoints for a resume.
        results.write(work, config)
        man = provenance.manifest(config, results.timings, t_start, source)
        if scaling is not None:
            man["scaling"] = scaling
        runfolder.write_json(work / "manifest.json", man)
        shutil.rmtree(work / "checkpoints", ignore_errors=True)
        move_into_place(work, out)
    return out


def turn_aware_learners() -> tuple[str, ...]:
    """The learners a turn-aware companion trains (network learners: the heading is an input);
    their records say ``turn_aware``."""
    from gridnav.agents.registry import records

    return tuple(r.name for r in records() if r.turn_aware)


def turn_aware_config(config: StudyConfig, turn_cost, turn_warmup=0) -> StudyConfig:
    """The companion study of ``gridnav reproduce --turn-aware C [--turn-warmup K]``:
    ``config``'s DQN and PPO with the same map, protocol, seeds and settings, in its world with
    the heading observed and ``turn_cost`` charged per right angle turned (ramped in over the
    first ``turn_warmup`` episodes, ``WorldConfig.turn_warmup``). Checked like any study (the
    exact check refuses a cost above the map's bound) before the main study trains."""
    import dataclasses

    from gridnav.world.env import GridNavEnv

    if isinstance(turn_cost, bool) or not isinstance(turn_cost, int | float):
        raise ValueError(f"turn_aware: got {turn_cost!r}, allowed a turn cost > 0")
    if not math.isfinite(turn_cost) or turn_cost <= 0:
        raise ValueError(f"turn_aware: got {turn_cost!r}, allowed a finite turn cost > 0")
    if config.world.heading:
        raise ValueError(
            "turn_aware: the study's world already has heading true; allowed with a world "
            "without heading (the companion adds it, and the study is the plain reference)"
        )
    aware = turn_aware_learners()
    learners = tuple(m for m in aware if m in config.learners)
    if not learners:
        raise ValueError(
            f"turn_aware: the methods {', '.join(config.methods)} have no "
            f"{' or '.join(aware)}, allowed only with one of them"
        )
    world = dataclasses.replace(
        config.world, heading=True, turn_cost=float(turn_cost), turn_warmup=turn_warmup
    )
    companion = dataclasses.replace(config, world=world, methods=learners)
    grid_map = study_map(companion)
    env = GridNavEnv.for_world(grid_map, companion.world, companion.observation)
    try:  # checked as it will run: with the map's rule applied
        check_before_training(scaled_study(companion)[0], grid_map, env, log=lambda *_: None)
    except ValueError as err:  # name the option the cost came from
        raise ValueError(str(err).replace("turn_cost:", "turn_aware:", 1)) from None
    return companion


def _train_learners(
    config,
    grid_map,
    env,
    work,
    progress,
    checkpoint_every_s,
    chunk_steps,
    tensorboard=None,
    meanwhile=None,
):
    """Every learner's ``TrainResult``, in ``config.learners`` order, a few at a time;
    ``meanwhile`` as in :func:`run_study`."""
    from concurrent.futures import ThreadPoolExecutor

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.parallel import workers

    n, m, seed = (config.protocol.experiments, config.protocol.episodes, config.protocol.seed)
    stop = threading.Event()
    running = threading.Event()  # a learner has run its first chunk

    def train_one(position, name):
        cls, _ = learner_classes(name)
        learner = cls(env, config.algos[name])
        # The shaping's gamma follows the learner's discount unless the world fixes it.
        env_params = env.make_params(grid_map, config.world, discount=discount_of(learner.config))
        bar = progress_bar(name, n * m, progress, position)

        def chunk_done(*done):
            running.set()
            bar.update_to(*done)

        writer = None
        if tensorboard is not None:
            from gridnav.experiments.tensorboard import ChunkWriter

            writer = ChunkWriter(tensorboard, name)
        try:
            return runner.train(
                learner,
                env_params,
                n,
                m,
                seed=seed,
                chunk_steps=chunk_steps,
                progress=chunk_done,
                checkpoint=work / "checkpoints" / f"{name}.npz",
                checkpoint_every_s=checkpoint_every_s,
                stop=stop,
                on_chunk=writer,
            )
        finally:
            bar.close()
            if writer is not None:
                writer.close()

    # One XLA program keeps about one core busy, so learners train in parallel, one per core
    # (results do not depend on the number of workers).
    pool = ThreadPoolExecutor(max_workers=workers(len(config.learners)))
    futures = [pool.submit(train_one, i, name) for i, name in enumerate(config.learners)]
    try:
        return results_of(futures, meanwhile, running)
    except (KeyboardInterrupt, runner.Interrupted):
        stop.set()  # every running learner saves a checkpoint at its next chunk boundary
        runfolder.mark("stopping")
        pool.shutdown(wait=True, cancel_futures=True)
        raise StudyInterrupted(
            f"interrupted; checkpoints are saved in {work}; run the same command again to resume"
        ) from None
    finally:
        pool.shutdown(wait=True)
