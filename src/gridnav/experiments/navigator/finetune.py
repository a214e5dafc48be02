"""``gridnav train|reproduce --init-from P``: the trained navigator fine-tuned on the study's map.

The paper's question asked of a policy that already navigates: over the study's ``N``
experiments of ``M`` episodes on its map (the same seeds), how many collisions does the robot
make while it keeps learning? Each experiment starts from the parameters of the policy file
``P`` and runs :mod:`gridnav.agents.navigator_finetune` (the navigator's own PPO update, in the
navigator's world with the map fixed: the belief observation, the reward and the time limit of
``P``'s training config, planner-assisted where ``P`` observes the subgoal). All experiments
advance together in one compiled program (vmap), a chunk of updates at a time.

The results go to ``RUN/finetune/`` (:data:`gridnav.analysis.stats.FINETUNED`), a run folder
of the usual schema for the one method ``navigator_finetuned``: ``config.json`` (the map, the
protocol, the fine-tuning settings and the policy file with its SHA-256 and training config),
``map.txt``, ``episodes.parquet`` (every training episode's return, length, collisions and
success), ``evaluation.parquet`` (each experiment's final greedy path and its training
collisions), ``paths.json``, ``policies/navigator_finetuned.npz``, ``manifest.json``, and
``summary.csv``: its summary rows beside those of the run's own learners (trained from scratch
on the same map, protocol and seeds). The run's report reads it.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from gridnav import runfolder
from gridnav.analysis.stats import FINETUNED, FINETUNED_METHOD

MAX_CANVAS = 512
"""The navigator's largest canvas (:class:`gridnav.world.navworld.NavWorld`): a map side."""
UPDATES_PER_CHUNK = 8
"""PPO updates per compiled call (the progress bar's step)."""


@dataclass(frozen=True)
class FinetuneTarget:
    """A checked ``--init-from`` policy and the study it fine-tunes on."""

    policy: object  # gridnav.experiments.navigator.policyfile.NavigatorPolicy
    nav: object  # its training config, a NavigatorConfig
    sha256: str

    def to_dict(self) -> dict:
        return {
            "file": str(self.policy.path),
            "sha256": self.sha256,
            "planner_assisted": self.policy.planner_assisted,
            "spec": self.policy.spec,
            "config": self.nav.to_dict(),
        }


def check_init_from(path, config) -> FinetuneTarget:
    """Read and check the policy file ``path`` for the study ``config`` (a ``StudyConfig``)
    before anything trains: each refusal is one ValueError line naming the field."""
    from gridnav.agents.navigator_config import NavigatorConfig
    from gridnav.experiments.navigator import policyfile

    if config.connectivity != 4:
        raise ValueError(
            f"connectivity: got {config.connectivity}, allowed 4 with --init-from (the "
            "navigator moves in 4 directions)"
        )
    if config.world.collision_terminal:
        raise ValueError(
            "collision_terminal: got true, allowed false with --init-from (in the navigator's "
            "world a collision does not end the episode)"
        )
    try:
        policy = policyfile.load(path)
    except ValueError as err:
        msg = str(err).replace("policy: ", "init_from: ", 1)
        if "allowed" not in msg:
            msg += "; allowed a navigator policy file (the policy.npz of `gridnav navigator train`)"
        raise ValueError(msg) from None
    raw = policy.header.get("config")
    try:
        if not isinstance(raw, dict):
            raise ValueError("no training config in its header")
        nav = NavigatorConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
    except (TypeError, ValueError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ValueError(
            f"init_from: {path} holds no navigator training config it can resume ({first})"
        ) from None
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return FinetuneTarget(policy, nav, digest)


def check_map(grid_map) -> None:
    """Refuse a map the navigator's world cannot hold (one line naming its size)."""
    side = max(grid_map.width, grid_map.height)
    if side > MAX_CANVAS:
        raise ValueError(
            f"map: {grid_map.name} is {grid_map.width}x{grid_map.height}, allowed at most "
            f"{MAX_CANVAS} cells a side with --init-from (the navigator's largest canvas; its "
            "window slides over any map up to that)"
        )


def companion_config(target: FinetuneTarget, config, ft) -> dict:
    """``RUN/finetune/config.json``: what the fine-tuning ran (the policy by its digest)."""
    return {
        "map": config.map,
        "connectivity": config.connectivity,
        "observation": "belief-window (the navigator's)",
        "protocol": config.to_dict()["protocol"],
        "methods": [FINETUNED_METHOD],
        "finetune": ft.to_dict(),
        "policy": target.to_dict(),
    }


def _same(old: dict, new: dict) -> list[str]:
    """The top-level fields that differ, the policy compared by its digest, not its path."""

    from gridnav.agents.navigator_config import identity

    def key(d):
        d = dict(d)
        policy = {k: v for k, v in dict(d.get("policy") or {}).items() if k != "file"}
        for part in ("spec", "config"):  # a folder from before a field was added still matches
            if isinstance(policy.get(part), dict):
                policy[part] = identity(policy[part])
        d["policy"] = policy
        return d

    a, b = key(old), key(new)
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def finetune_into(run_dir, target: FinetuneTarget, config, ft=None, progress=True, log=print):
    """Fine-tune ``target`` over ``config``'s protocol on its map into ``RUN/finetune``; a
    finished folder of the same fine-tuning is kept, another one refused. Returns the folder."""
    from gridnav.agents.navigator_config import FinetuneConfig
    from gridnav.experiments import provenance
    from gridnav.experiments.study import study_map
    from gridnav.experiments.workfolder import move_into_place, work_dir

    ft = ft or FinetuneConfig()
    out = Path(run_dir) / FINETUNED
    wanted = companion_config(target, config, ft)
    if (out / "manifest.json").is_file():
        differ = _same(json.loads((out / "config.json").read_text()), wanted)
        if not differ:
            log(f"{out} already holds this fine-tuning; nothing to recompute")
            return out
        raise ValueError(
            f"out: {out} holds a fine-tuning of another policy or protocol (fields differ: "
            f"{', '.join(differ)}); delete it to rerun"
        )
    t_start, source = time.perf_counter(), provenance.source_state()
    grid_map = study_map(config)
    check_map(grid_map)
    p = config.protocol
    with runfolder.RunLock(out, log):
        log(
            f"fine-tuning {target.policy.path} on {grid_map.name}: "
            f"{p.experiments} experiments x {p.episodes} episodes"
        )
        result = run_finetune(target, grid_map, p.experiments, p.episodes, p.seed, ft, progress)
        work = work_dir(out)
        if work.exists():
            import shutil

            shutil.rmtree(work)
        work.mkdir(parents=True)
        _write(work, result, grid_map, wanted, config, t_start, source, Path(run_dir))
        move_into_place(work, out)
    return out


def _write(work, result, grid_map, wanted, config, t_start, source, run_dir) -> None:
    from gridnav.analysis.stats import SUMMARY_COLUMNS, load_run, summarise, write_csv
    from gridnav.experiments import provenance
    from gridnav.experiments.results import Results

    results = Results(grid_map)
    results.add_learner(FINETUNED_METHOD, result)
    results.write(work, SimpleNamespace(to_dict=lambda: wanted))
    fingerprint = hashlib.sha256(json.dumps(wanted, sort_keys=True).encode()).hexdigest()[:16]
    adapter = SimpleNamespace(
        protocol=config.protocol, learners=(FINETUNED_METHOD,), fingerprint=lambda: fingerprint
    )
    manifest = provenance.manifest(adapter, results.timings, t_start, source)
    manifest["command"] = "gridnav train|reproduce --init-from " + str(wanted["policy"]["file"])
    manifest["updates"] = {"max": int(result.iterations), "mean": result.extra["updates_mean"]}
    runfolder.write_json(work / "manifest.json", manifest)
    rows = summarise(work)
    main = load_run(run_dir)
    rows += [r for r in summarise(main) if r["method"] in main.learners]
    write_csv(rows, work / "summary.csv", SUMMARY_COLUMNS)


def _task(grid_map):
    """The study's map as the fine-tuner's :class:`~gridnav.agents.navigator_finetune.Task`
    and a one-map batch for the greedy rollout."""
    from gridnav.agents.navigator_finetune import Task
    from gridnav.experiments.navigator.evaluate import _single_map_batch

    batch = _single_map_batch(np.asarray(grid_map.obstacles), [(grid_map.start, grid_map.goal)])
    row = [x[0] for x in (batch.obstacles, batch.size, batch.start, batch.goal, batch.optimal)]
    return Task(*row), batch


def run_finetune(target, grid_map, experiments, episodes, seed, ft, progress=True):
    """The protocol itself: a :class:`gridnav.experiments.runner.TrainResult` of
    ``experiments`` x ``episodes`` (experiment i from ``fold_in(key(seed), i)``)."""
    import jax
    import jax.numpy as jnp

    from gridnav.agents.navigator_finetune import make_finetuner
    from gridnav.experiments.progress import progress_bar
    from gridnav.experiments.runner import experiment_keys

    task, batch = _task(grid_map)
    world = target.policy.world(int(batch.obstacles.shape[-1]))
    init, update = make_finetuner(target.nav, ft, world, task, episodes)
    params = jax.tree.map(jnp.asarray, target.policy.params)

    def chunk(state):
        return jax.lax.scan(lambda s, _: (update(s), None), state, None, UPDATES_PER_CHUNK)[0]

    state = jax.jit(jax.vmap(init, (0, None)))(experiment_keys(seed, experiments), params)
    t0 = time.perf_counter()
    step = jax.jit(jax.vmap(chunk), donate_argnums=0).lower(state).compile()
    compile_s, t1 = time.perf_counter() - t0, time.perf_counter()
    bar = progress_bar("navigator", experiments * episodes, progress)
    try:
        while True:
            done = np.minimum(np.asarray(state.episode), episodes)
            bar.update_to(int(done.sum()), 0, int(np.asarray(state.collisions).sum()))
            if (done >= episodes).all():
                break
            state = step(state)
    finally:
        bar.close()
    run_s = time.perf_counter() - t1
    return _result(target, world, batch, state, compile_s, run_s, ft)


def _greedy(world, params, batch, limit: int):
    """Each experiment's final greedy episode on the map (leading axis: the experiment)."""
    import jax

    from gridnav.experiments.navigator.rollout import greedy_episodes

    lim = np.asarray([limit], np.int32)
    one = lambda p: greedy_episodes(world, p, batch, lim, limit, record=True)  # noqa: E731
    return jax.device_get(jax.jit(jax.vmap(one))(params))


def _result(target, world, batch, state, compile_s, run_s, ft):
    from gridnav.agents.navigator_net import count_macs
    from gridnav.experiments.runner import TrainResult

    w, h = (int(v) for v in np.asarray(batch.size[0]))
    limit = math.ceil(target.nav.steps_per_cell * w * h)
    ep = _greedy(world, state.params, batch, limit)
    paths = []
    for i in range(ep.steps.shape[0]):
        steps = int(ep.steps[i, 0])
        paths.append([(int(x), int(y)) for x, y in np.asarray(ep.path[i, 0])[: steps + 1]])
    updates = np.asarray(state.updates)
    most, chunks = int(updates.max()), math.ceil(int(updates.max()) / UPDATES_PER_CHUNK)
    # FLOPs of one update: the rollout's forwards, the time-outs' values, the last value and
    # the minibatches' forward and backward passes (about three forwards each).
    macs = count_macs(world.window, world.extras, target.nav.conv, target.nav.hidden)
    per_update = 2 * macs * (2 * ft.n_steps + 1 + 3 * ft.epochs * ft.n_steps)
    return TrainResult(
        algorithm=FINETUNED_METHOD,
        returns=np.asarray(state.returns),
        lengths=np.asarray(state.lengths),
        collisions=np.asarray(state.collisions),
        success=np.asarray(state.success),
        env_steps=np.asarray(state.env_steps),
        paths=paths,
        eval_collisions=np.asarray(ep.collisions[:, 0]),
        eval_success=np.asarray(ep.reached[:, 0]),
        policy=state.params,
        compile_s=compile_s,
        run_s=run_s,
        iterations=most,
        flops_per_experiment=float(per_update * most),
        flops_done=float(per_update * updates.size * UPDATES_PER_CHUNK * chunks),
        extra={
            "updates_mean": float(updates.mean()),
            "collided": np.asarray(state.collided),  # i32[N], counted step by step
        },
    )
