"""One learner on the maps of one shape of a suite, trained in one compiled program.

The maps' worlds are stacked on a map axis folded into the experiment axis (experiment ``i`` of
map ``g`` is row ``g * N + i``); every map's rows start from the keys of a single-map study, so
the results on a map are those of ``runner.train`` on that map alone.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gridnav import runfolder

if TYPE_CHECKING:
    from gridnav.experiments.suite import SuiteMap


def batch_params(env, maps: list[SuiteMap], world, discount, experiments: int):
    """``EnvParams`` with a leading axis of ``len(maps) * experiments``: map g's world in rows
    ``g * experiments ... (g + 1) * experiments - 1``."""
    import jax
    import jax.numpy as jnp

    params = [env.make_params(m.grid_map, world, discount=discount) for m in maps]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *params)
    return jax.tree.map(lambda x: jnp.repeat(x, experiments, axis=0), stacked)


def _tile_keys(keys, times: int):
    import jax.numpy as jnp

    return jnp.concatenate([keys] * times)


def train_batch(
    learner,
    maps: list[SuiteMap],
    world,
    experiments: int,
    episodes: int,
    seed: int = 0,
    chunk_steps: int = 2000,
    progress=None,
    checkpoint=None,
    checkpoint_every_s: float = 15.0,
    stop=None,
    done_file=None,
) -> list:
    """One learner on maps of one shape, in one compiled program; a ``runner.TrainResult`` per
    map, equal to ``runner.train`` on that map alone (same keys, same program per experiment).

    With ``done_file``, the finished batch's results (episode logs, greedy rollouts, policies:
    megabytes, where the training state of a suite's DQN batch is about a gigabyte) are saved
    there, and a later call that finds the file returns them without training again."""
    if done_file is not None and Path(done_file).exists():
        return _split(_load_done(done_file), len(maps), experiments, learner.name)
    arrays = batch_arrays(
        learner,
        maps,
        world,
        experiments,
        episodes,
        seed,
        chunk_steps,
        progress,
        checkpoint,
        checkpoint_every_s,
        stop,
    )
    if done_file is not None:
        write_done(done_file, arrays)
        if checkpoint is not None:  # the training state is no longer needed
            Path(checkpoint).unlink(missing_ok=True)
    return _split(arrays, len(maps), experiments, learner.name)


def batch_arrays(
    learner,
    maps: list[SuiteMap],
    world,
    experiments: int,
    episodes: int,
    seed: int = 0,
    chunk_steps: int = 2000,
    progress=None,
    checkpoint=None,
    checkpoint_every_s: float = 15.0,
    stop=None,
) -> dict:
    """The batch trained: its episode logs, greedy rollouts, policies and timings as arrays
    (what a done file holds; :func:`train_batch` splits them per map)."""
    import jax

    from gridnav.experiments import runner
    from gridnav.experiments.preflight import discount_of

    n, g = experiments, len(maps)
    params = batch_params(learner.env, maps, world, discount_of(learner.config), n)
    t0 = time.perf_counter()
    keys = _tile_keys(runner.experiment_keys(seed, n), g)
    state = runner.init_states(learner, params, n * g, episodes, keys=keys, params_axis=0)
    init_s = time.perf_counter() - t0
    done = runner.advance(
        learner,
        state,
        params,
        chunk_steps=chunk_steps,
        progress=progress,
        checkpoint=checkpoint,
        checkpoint_every_s=checkpoint_every_s,
        stop=stop,
        params_axis=0,
    )
    eval_keys = _tile_keys(runner.evaluation_keys(seed, n), g)
    greedy = runner.evaluate_greedy(learner, done.state, params, eval_keys, params_axis=0)
    log = jax.tree.map(np.asarray, done.state.log)
    arrays = {
        "returns": log.returns,
        "lengths": log.lengths,
        "collisions": log.collisions,
        "success": log.success,
        "env_steps": log.steps,
        "positions": greedy.positions,
        "collided": greedy.collided,
        "reached": greedy.reached,
        "compile_s": np.array(init_s + done.compile_s),
        "run_s": np.array(done.run_s),
        "iterations": np.array(done.iterations),
        "flops": np.array(float(learner.flops_per_iteration()) * done.iterations),
        "flops_done": np.array(float(learner.flops_per_iteration()) * done.row_iterations),
        "batch_sizes": np.array(done.batch_sizes, np.int64),
    }
    for key, value in runner.policy_arrays(learner.policy_params(done.state)).items():
        arrays[f"policy{key}"] = value
    return arrays


def write_done(path, arrays: dict) -> None:
    """A finished batch's arrays, written whole (a later suite run loads them, not retrains)."""
    runfolder.write_npz(Path(path), arrays)


def remote_batch(study_dict: dict, learner: str, maps: list, chunk_steps: int) -> dict:
    """One batch of a suite, on whichever machine runs it: the body of a Ray task. ``study_dict``
    is the batch's resolved study config (its maps' rule already applied); the maps travel with
    the task (a map file need not exist there); the arrays come back to the driver, which
    writes them."""
    import os

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments.config import StudyConfig
    from gridnav.world.env import GridNavEnv

    # a task holds one CPU: the runner's split of a batch over cores would oversubscribe it
    os.environ["GRIDNAV_WORKERS"] = "1"
    study = StudyConfig.from_dict(study_dict)
    cls, _ = learner_classes(learner)
    env = GridNavEnv.for_world(maps[0].grid_map, study.world, study.observation)
    protocol = study.protocol
    return batch_arrays(
        cls(env, study.algos[learner]),
        maps,
        study.world,
        protocol.experiments,
        protocol.episodes,
        seed=protocol.seed,
        chunk_steps=chunk_steps,
    )


def _load_done(path) -> dict:
    return runfolder.read_npz(path, "checkpoint", "; delete it to rerun")


def _split(arrays: dict, maps: int, experiments: int, name: str) -> list:
    """Per-map ``TrainResult`` of a batch's arrays (rows ``g * N ... (g + 1) * N - 1``)."""
    from gridnav.experiments.runner import Greedy, TrainResult

    n = experiments
    if arrays["returns"].shape[0] != maps * n:
        raise ValueError(
            f"checkpoint: a finished batch of {name} holds {arrays['returns'].shape[0]} "
            f"experiments, this suite needs {maps * n}; delete the work folder to rerun"
        )
    out = []
    for g in range(maps):
        rows = slice(g * n, (g + 1) * n)
        greedy = Greedy(
            arrays["positions"][rows], arrays["collided"][rows], arrays["reached"][rows]
        )
        policy = {k[len("policy") :]: v[rows] for k, v in arrays.items() if k.startswith("policy")}
        out.append(
            TrainResult(
                algorithm=name,
                returns=arrays["returns"][rows],
                lengths=arrays["lengths"][rows],
                collisions=arrays["collisions"][rows],
                success=arrays["success"][rows],
                env_steps=arrays["env_steps"][rows],
                paths=greedy.paths,
                eval_collisions=greedy.collisions,
                eval_success=greedy.success,
                policy=None,
                compile_s=float(arrays["compile_s"]),
                run_s=float(arrays["run_s"]),
                iterations=int(arrays["iterations"]),
                flops_per_experiment=float(arrays["flops"]),
                # the maps of a batch share its rows, so only the batch's work is known
                extra={
                    "policy_arrays": policy,
                    "batch_sizes": arrays["batch_sizes"].tolist(),
                    "batch_flops_done": float(arrays["flops_done"])
                    if "flops_done" in arrays
                    else None,
                },
            )
        )
    return out
