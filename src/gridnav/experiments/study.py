"""The paper's study: every method on one map, N experiments x M episodes, written to a run folder.

``run_study(config, out)`` trains the learners (each vmapped over its experiments), plans with
the classic planners, evaluates every greedy path with the same metrics, and writes
``config.json``, ``map.txt``, ``episodes.parquet``, ``evaluation.parquet``, ``paths.json``,
``policies/<learner>.npz`` and ``manifest.json``. Files are first written to a work folder
beside ``out`` and moved into place at the end, so an interrupted run leaves no partial results.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from gridnav import __version__, runfolder
from gridnav.experiments.config import MAX_STATE_BYTES, StudyConfig

RESULT_FILES = runfolder.RUN_FILES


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


def discount_of(algo_config) -> float | None:
    """A learner config's discount gamma (None for a learner without one, e.g. random)."""
    gamma = getattr(algo_config, "gamma", None)
    return None if gamma is None else float(gamma)


def learner_discounts(config: StudyConfig) -> dict:
    """``{learner: gamma}`` of the study's learners that have a discount."""
    gammas = {name: discount_of(config.algos[name]) for name in config.learners}
    return {name: g for name, g in gammas.items() if g is not None}


def _mlp_params(sizes) -> int:
    """Weights and biases of a dense network with these layer sizes."""
    return sum(a * b + b for a, b in zip(sizes, sizes[1:], strict=False))


def estimate_state_bytes(config: StudyConfig, obs_size: int) -> int:
    """Rough bytes of the batched training state of the largest learner (the masked variants
    included: their replay buffer or rollout also keeps a mask of allowed moves), with the
    networks, their optimiser moments and gradients, and PPO's minibatch activations
    (``benchmarks/memory.py`` checks it against the measured peak)."""
    n, m = config.protocol.experiments, config.protocol.episodes
    actions = config.connectivity
    largest = 0
    for name in config.learners:
        algo, per = config.algos[name], 0
        mask = 8 if getattr(algo, "safe", False) else 0  # bool[A] per transition, A <= 8
        hidden = tuple(getattr(algo, "hidden", ()))
        if hasattr(algo, "buffer_size"):  # DQN: obs and next obs, action, reward, flag
            moves = 17 if getattr(algo, "relabel", False) else 0  # two cells and a flag
            moves += 1 if getattr(algo, "n_step", 1) > 1 else 0  # the episode-end flag
            per = algo.buffer_size * ((2 * obs_size + 3) * 4 + mask + moves)
            # online and target networks, Adam's two moments, the gradient
            per += 5 * 4 * _mlp_params((obs_size, *hidden, actions))
        elif hasattr(algo, "n_steps"):  # PPO: the rollout and its copies in the update
            per = algo.n_steps * ((obs_size + 8) * 4 * 4 + mask)
            nets = _mlp_params((obs_size, *hidden, actions)) + _mlp_params((obs_size, *hidden, 1))
            per += 4 * 4 * nets  # parameters, Adam's two moments, the gradient
            # forward and backward activations of one minibatch through both networks
            per += 3 * 4 * 2 * (algo.n_steps // algo.minibatches) * sum(hidden)
        largest = max(largest, per)
    return n * (13 * m + largest)


def check_output(
    out: Path, config, config_file: str = "config.json", files=RESULT_FILES, kind: str = "run"
) -> str:
    """``"new"``, or ``"finished"`` for a finished run of the same config; else a ValueError.

    ``config`` is a ``StudyConfig`` (or a suite's config: anything with ``from_dict`` and
    ``diff``), stored as ``config_file`` of a finished folder holding ``files``."""
    out = Path(out)
    try:
        out.resolve(strict=False)
    except (RuntimeError, OSError):  # a symbolic-link loop on the way
        raise ValueError(f"out: {out} goes through a looping symbolic link") from None
    if out.is_symlink() and not out.exists():
        raise ValueError(f"out: {out} is a broken or looping symbolic link")
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a folder; allowed a new or {kind} folder")
    if not out.exists() or not any(out.iterdir()):
        parent = out if out.exists() else _existing_parent(out)
        if not os.access(parent, os.W_OK):
            raise ValueError(f"out: {parent} is not writable")
        return "new"
    cfg_file = out / config_file
    if not (out / "manifest.json").exists() or not cfg_file.exists():
        raise ValueError(
            f"out: {out} is not empty and holds no gridnav {kind}; allowed a new or empty "
            f"folder, or a {kind} folder of the same config"
        )
    try:
        old = type(config).from_dict(json.loads(cfg_file.read_text()))
    except (ValueError, json.JSONDecodeError) as e:
        raise ValueError(f"out: {cfg_file} is not a valid gridnav config ({e})") from None
    differing = old.diff(config)
    if differing:
        raise ValueError(
            f"out: {out} holds a {kind} of a different config (differs in "
            f"{', '.join(differing)}); allowed a new folder"
        )
    missing = [f for f in files if not (out / f).exists()]
    if missing:
        raise ValueError(f"out: {out} is a {kind} folder missing {', '.join(missing)}")
    return "finished"


def _existing_parent(path: Path) -> Path:
    for parent in [path, *path.parents]:
        if parent.exists():
            return parent
    return Path(".")


PACKAGE = Path(__file__).resolve().parents[1]
"""The folder of the gridnav package this process imported."""


def _git(folder: Path, *args: str) -> str | None:
    """``git args`` run in ``folder`` (so paths are relative to it): its output, None where it
    is in no checkout (an installed wheel) or there is no git."""
    try:
        out = subprocess.run(["git", *args], cwd=folder, capture_output=True, text=True, timeout=5)
        return out.stdout if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def source_state(package: Path = PACKAGE) -> dict:
    """The code a run computes with, for its manifest: ``git_revision`` (``unknown`` outside a
    checkout), ``git_dirty`` (whether the ``package`` folder differs from that revision: a
    tracked file changed, or a file git does not ignore added; None when unknown) and
    ``git_diff_sha256`` (of that difference, the added files' contents included, so two runs
    with the same local edits can be told from two with different ones; None when clean or
    unknown).

    A run takes it when it starts (:func:`manifest`'s ``source``): a commit made while it
    trains must not be named as the code that made it."""
    revision = _git(package, "rev-parse", "HEAD")
    diff = None if revision is None else _git(package, "diff", "HEAD", "--", ".")
    added = (
        None
        if diff is None
        else _git(package, "ls-files", "--others", "--exclude-standard", "-z", ".")
    )
    if diff is None or added is None:
        revision = revision.strip() if revision else "unknown"
        return {"git_revision": revision, "git_dirty": None, "git_diff_sha256": None}
    digest = hashlib.sha256(diff.encode())
    new_files = sorted(name for name in added.split("\0") if name)  # relative to the package
    for name in new_files:
        digest.update(b"\0" + name.encode() + b"\0" + (package / name).read_bytes())
    dirty = bool(diff or new_files)
    return {
        "git_revision": revision.strip(),
        "git_dirty": dirty,
        "git_diff_sha256": digest.hexdigest() if dirty else None,
    }


def _packages() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("jax", "jaxlib", "optax", "numpy", "scipy", "matplotlib", "pyarrow", "gymnasium"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


SIMD_FLAG = re.compile(r"^(sse4_[12]|avx\w*|fma|amx\w*|f16c)$")
"""The CPU's vector extensions a manifest records: XLA compiles for the host's, so two hosts
with the same platform string but different extensions (AVX-512 or not) can round differently
and give other bits (README, "Determinism")."""


def _cpu(cpuinfo: str | None = None) -> dict:
    """The CPU's model name and vector extensions, read from ``/proc/cpuinfo`` on Linux (or
    ``cpuinfo`` text); elsewhere the model as ``platform`` gives it and no extensions."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        except OSError:
            cpuinfo = ""
    fields = {}
    for line in cpuinfo.splitlines():
        name, sep, value = line.partition(":")
        if sep and name.strip() not in fields:  # the first processor's
            fields[name.strip()] = value.strip()
    flags = fields.get("flags", "").split()
    return {
        "model": fields.get("model name") or platform.processor() or "unknown",
        "simd": " ".join(sorted(f for f in flags if SIMD_FLAG.match(f))),
    }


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


def work_dir(out: Path) -> Path:
    """Where an unfinished run keeps its config and checkpoints: ``.<name>.partial`` beside it."""
    out = Path(out)
    return out.parent / f".{out.name}.partial"


def prepare_work(work: Path, config, config_file: str = "config.json") -> bool:
    """Create the work folder, or check that it belongs to ``config`` (a ``StudyConfig`` or a
    suite's, stored as ``config_file``); True when resuming."""
    cfg_file = work / config_file
    if work.exists():
        try:
            old = type(config).from_dict(json.loads(cfg_file.read_text()))
        except (OSError, ValueError, json.JSONDecodeError) as e:
            raise ValueError(
                f"out: {work} holds an unfinished run whose config cannot be read ({e}); "
                "delete it to start again"
            ) from None
        differing = old.diff(config)
        if differing:
            raise ValueError(
                f"out: {work} holds an unfinished run of a different config (differs in "
                f"{', '.join(differing)}); rerun with that config to resume, or delete it"
            )
        for stale in [*work.glob("**/.*.tmp")]:
            stale.unlink(missing_ok=True)  # left by a write that was killed midway
        return True
    # Built under another name and renamed into place, so the work folder appears with its
    # config or not at all: a run killed in between left one without, which every rerun refused.
    new = work.with_name(work.name + ".new")
    shutil.rmtree(new, ignore_errors=True)  # left by a run killed while building it
    new.mkdir(parents=True)
    (new / "checkpoints").mkdir()
    runfolder.write_json(new / config_file, config.to_dict())
    os.replace(new, work)
    return False


def first_source(work: Path, source: dict) -> dict:
    """``source`` (:func:`source_state` as this process started the run) as the run in ``work``
    first started: the first start stores it beside the checkpoints and a resumed run reads it
    back, so the manifest names the code the run began with and flags code that differs by its
    end (a resume under other code included)."""
    path = work / "checkpoints" / "source.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # a fresh run (or one begun before this was kept)
        path.parent.mkdir(parents=True, exist_ok=True)
        runfolder.write_json(path, source)
        return source


class StudyInterrupted(Exception):
    """The study was interrupted; its checkpoints are saved and a rerun resumes (a learner's own
    stop is ``runner.Interrupted``)."""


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
    if check_output(out, config) == "finished":
        log(f"{out} already holds this finished run; nothing to recompute")
        return out
    with runfolder.RunLock(out, log):
        if check_output(out, config) == "finished":  # another run finished it meanwhile
            log(f"{out} already holds this finished run; nothing to recompute")
            return out
        return _run_study_locked(
            config, out, progress, log, checkpoint_every_s, chunk_steps, tensorboard, meanwhile
        )


def _run_study_locked(
    config, out, progress, log, checkpoint_every_s, chunk_steps, tensorboard=None, meanwhile=None
) -> Path:
    from gridnav.world.env import GridNavEnv

    t_start, source = time.perf_counter(), source_state()
    grid_map = study_map(config)
    env = GridNavEnv.for_world(grid_map, config.world, config.observation)
    check_before_training(config, grid_map, env, log)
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
        runfolder.write_json(
            work / "manifest.json", manifest(config, results.timings, t_start, source)
        )
        shutil.rmtree(work / "checkpoints", ignore_errors=True)
        move_into_place(work, out)
    return out


class finishing:
    """Once the last chunk has run, finish writing the results even if Ctrl-C comes: the
    interrupt is held until the run folder is complete, then the run says it finished (exit 0),
    since stopping there would only throw away a finished run. Only the main thread can
    install a signal handler; elsewhere this does nothing."""

    def __init__(self, log):
        self.log, self.caught, self.previous = log, False, None

    def __enter__(self):
        import signal

        from gridnav.runfolder import hold, mark

        if threading.current_thread() is threading.main_thread():

            def note(signum, frame):
                self.caught = True
                mark("caught")

            self.previous = signal.signal(signal.SIGINT, note)
        hold("trained", "go-write")
        return self

    def __exit__(self, *exc):
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        if self.caught and exc[0] is None:
            self.log("interrupt received after the last chunk: the run is finished and written")
        return False


TURN_AWARE_LEARNERS = ("dqn", "ppo")
"""The learners a turn-aware companion trains (network learners: the heading is an input)."""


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
    learners = tuple(m for m in TURN_AWARE_LEARNERS if m in config.learners)
    if not learners:
        raise ValueError(
            f"turn_aware: the methods {', '.join(config.methods)} have no "
            f"{' or '.join(TURN_AWARE_LEARNERS)}, allowed only with one of them"
        )
    world = dataclasses.replace(
        config.world, heading=True, turn_cost=float(turn_cost), turn_warmup=turn_warmup
    )
    companion = dataclasses.replace(config, world=world, methods=learners)
    grid_map = study_map(companion)
    env = GridNavEnv.for_world(grid_map, companion.world, companion.observation)
    try:
        check_before_training(companion, grid_map, env, log=lambda *_: None)
    except ValueError as err:  # name the option the cost came from
        raise ValueError(str(err).replace("turn_cost:", "turn_aware:", 1)) from None
    return companion


def check_before_training(config: StudyConfig, grid_map, env, log, batch: int = 1) -> None:
    """Refuse a study that cannot fit in memory or whose world rewards a collision or a detour
    (the exact check of gridnav.world.exact), and say when the learners get an oracle.
    ``batch`` maps train together (a suite's), multiplying the training state."""
    from gridnav.world.exact import require_safe_world

    need = batch * estimate_state_bytes(config, env.observation_size)
    if need > MAX_STATE_BYTES:
        maps = f" x {batch} maps" if batch > 1 else ""
        raise ValueError(
            f"experiments: {config.protocol.experiments} experiments x "
            f"{config.protocol.episodes} episodes{maps} need about {need / 1024**3:.1f} GiB of "
            f"training state; allowed at most {MAX_STATE_BYTES / 1024**3:.0f} GiB"
        )
    require_safe_world(grid_map, config.world, learner_discounts(config))
    for oracle in config.oracles:
        log(f"note: ORACLE information for the learners: {oracle}")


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


def results_of(futures, meanwhile=None, ready=None) -> list:
    """Every future's result, in order, waiting in short slices. The OS may hand a Ctrl-C to
    any thread (XLA runs many); Python runs its handler only when the main thread executes
    bytecode, so a main thread blocked in one long ``result()`` would hold the interrupt back
    until training ends. ``meanwhile()`` runs once in between, as soon as the event ``ready``
    is set."""
    from concurrent.futures import FIRST_EXCEPTION, wait

    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=0.1, return_when=FIRST_EXCEPTION)
        for f in done:
            if f.exception() is not None:
                raise f.exception()
        if meanwhile is not None and ready.is_set():
            call, meanwhile = meanwhile, None
            call()
    return [f.result() for f in futures]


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


def manifest(config, timings: dict, t_start: float, source: dict | None = None) -> dict:
    """Provenance of a run: versions, git revision, machine, seeds, fingerprint and times
    (``config`` a ``StudyConfig`` or a suite's, which has the same ``protocol`` and
    ``learners``). ``source`` is :func:`source_state` as the run started (None: now); where the
    code differs now, ``source_changed_during_run`` is true and ``source_at_end`` says how."""
    import jax

    seed, n = config.protocol.seed, config.protocol.experiments
    now = source_state()
    source = source or now
    changed = {}
    if now != source:
        changed = {"source_changed_during_run": True, "source_at_end": now}
    return {
        "gridnav_version": __version__,
        **source,
        **changed,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": sys.version.split()[0],
        "packages": _packages(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.machine(),
            "cpus": os.cpu_count(),
            "jax_backend": jax.default_backend(),
            "cpu": _cpu(),
        },
        "seeds": {
            name: {
                "base_seed": seed,
                "experiment_keys": f"fold_in(key({seed}), i) for i in 0..{n - 1}",
            }
            for name in config.learners
        },
        "config_fingerprint": config.fingerprint(),
        "timings": timings,
        "wall_s": round(time.perf_counter() - t_start, 3),
    }


def move_into_place(staging: Path, out: Path) -> None:
    if out.exists():
        out.rmdir()  # check_output allowed only an empty folder here
    os.replace(staging, out)


class _NoBar:
    def update_to(self, done, total, collisions):
        pass

    def close(self):
        pass


def progress_bar(name: str, total: int, enabled: bool, position: int = 0):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        desc=f"{name:>9}",
        unit="ep",
        dynamic_ncols=True,
        leave=True,
        file=sys.stderr,
        position=position,
    )

    def update_to(done, total_, collisions):
        bar.n = done
        bar.set_postfix(collisions=collisions, refresh=False)
        bar.refresh()

    bar.update_to = update_to
    return bar
