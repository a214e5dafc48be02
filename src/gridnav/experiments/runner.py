"""Host-side driver: N independent experiments of one learner, advanced together in compiled chunks.

Every learner is a pure ``init(key, env_params, M)`` / ``iterate(state, env_params)`` pair for
one experiment. The runner vmaps both over experiments (independent keys from
``fold_in(key(seed), i)``), scans ``iterate`` for a chunk of iterations inside one ``jit``, and
loops on the host until every experiment has finished its M episodes.
After training it rolls out each greedy policy once.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.experiments.chunks import (  # noqa: F401  (re-exported: the runner's API)
    COMPACT_FRACTION,
    COMPACT_MIN_ROWS,
    LEVEL1,
    ONE_SHOT,
    SPLIT_MIN_ROWS,
    _Compacting,
    _run_parts,
    concat_rows,
    make_chunk,
    one_shot,
    parts_of,
    put_rows,
    take_rows,
)
from gridnav.runfolder import HOLD_ENV, hold  # noqa: F401  (re-exported: the runner's hook)

SAVE_SHARE = 10
"""With a checkpoint interval above 0, checkpoints come at least this many times their own
write time apart, so writing them costs at most about a tenth of the run."""


class Interrupted(Exception):
    """Training was asked to stop; a checkpoint was saved if one was configured."""


def experiment_keys(seed: int, experiments: int):
    """key[N]: experiment i gets ``fold_in(key(seed), i)``, independent of N."""
    base = jax.random.key(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(experiments))


@dataclass
class TrainResult:
    """What one learner's batched run produced (host NumPy arrays, axis 0 = experiment)."""

    algorithm: str
    returns: np.ndarray  # f32[N, M]
    lengths: np.ndarray  # i32[N, M]
    collisions: np.ndarray  # i32[N, M]
    success: np.ndarray  # bool[N, M]
    env_steps: np.ndarray  # i32[N], steps taken while active
    paths: list  # N lists of (x, y), the greedy path of each experiment
    eval_collisions: np.ndarray  # i32[N], blocked moves during the greedy rollout
    eval_success: np.ndarray  # bool[N]
    policy: object  # pytree with a leading N axis (the final parameters)
    compile_s: float = 0.0
    run_s: float = 0.0
    iterations: int = 0
    flops_per_experiment: float = 0.0  # one iteration's FLOPs times ``iterations`` (lockstep)
    flops_done: float | None = None  # FLOPs computed: rows each chunk ran x its iterations
    state: object = None  # the final batched learner state (device arrays)
    extra: dict = field(default_factory=dict)


def greedy_rollout(learner, state, env_params, key, max_steps: int):
    """Positions i32[T+1, 2] of the greedy policy from the start, with its collision flags.

    Positions after the goal is reached repeat the goal cell; ``T = max_steps``.
    """
    env = learner.env
    obs, env_state = env.reset(key, env_params)

    def body(carry, k):
        obs, env_state, done = carry
        action = learner.greedy_action(state, obs, env_state, k)
        nobs, nstate, _, term, trunc, info = env.step(k, env_state, action, env_params)
        nstate = jax.tree.map(lambda n, o: jnp.where(done, o, n), nstate, env_state)
        nobs = jnp.where(done, obs, nobs)
        collided = info["collided"] & ~done
        return (nobs, nstate, done | term), (nstate.pos, collided, done | term)

    keys = jax.random.split(key, max_steps)
    _, (pos, collided, reached) = jax.lax.scan(body, (obs, env_state, jnp.array(False)), keys)
    pos = jnp.concatenate([env_params.start[None], pos])
    return pos, collided, reached


def init_states(
    learner,
    env_params,
    experiments: int,
    episodes: int,
    seed: int = 0,
    keys=None,
    params_axis: int | None = None,
):
    """Batched fresh states of ``experiments`` experiments; experiment i from
    ``fold_in(key(seed), i)``, so it is the same whatever the batch size (``keys``, key[N],
    overrides them; ``params_axis`` as in :func:`make_chunk`)."""
    from gridnav.experiments import programs

    def build():
        def init(keys, env_params):
            return jax.vmap(learner.init, in_axes=(0, params_axis, None))(
                keys, env_params, episodes
            )

        return jax.jit(init, compiler_options=one_shot())

    if keys is None:
        keys = experiment_keys(seed, experiments)
    args = (keys, env_params)
    init = programs.compiled("init", learner, (episodes, params_axis), build, args, jitted=True)
    return init(*args)


@dataclass
class Advanced:
    """What :func:`advance` did: the final batched state and the work it took."""

    state: object
    iterations: int
    compile_s: float
    run_s: float
    batch_sizes: tuple = ()  # the rows of each batch advanced (all, then fewer; parts_of)
    diagnostics: dict | None = None  # {"names": (K,), "records": f64[R, 2 + K]} (Diagnostics)
    row_iterations: int = 0  # sum over chunks of the rows run times the iterations they ran


def advance(
    learner,
    state,
    env_params,
    chunk_steps: int = 2000,
    progress=None,
    max_iterations: int | None = None,
    checkpoint=None,
    checkpoint_every_s: float = 15.0,
    stop=None,
    params_axis: int | None = None,
    compact: bool = True,
    on_chunk=None,
) -> Advanced:
    """Advance every experiment of the batched ``state`` until its episode log is full: the one
    chunk loop of gridnav (studies and scenarios alike).

    ``progress(done_episodes, total_episodes, collisions_so_far)`` is called after every chunk.
    ``max_iterations`` bounds the loop (a safety net: every learner here always ends episodes
    through the env's time limit, so the loop terminates on its own).

    With ``checkpoint`` (a path), the whole batched state is saved there at chunk boundaries
    (at most every ``checkpoint_every_s`` seconds and ``SAVE_SHARE`` times the last write's
    duration; 0 = every chunk) and a run finding one
    resumes from it. Results do not depend on where a run was interrupted: every chunk is the
    same deterministic program. ``params_axis`` is :func:`make_chunk`'s. ``compact`` lets the
    last stragglers run without the finished experiments (:class:`_Compacting`) unless the
    learner says ``compacts = False``. ``stop`` (a
    ``threading.Event``) ends the run at the next chunk
    boundary with a checkpoint saved, raising :class:`Interrupted`. ``state`` is consumed (its
    buffers are donated): pass a copy to keep it. ``on_chunk(names, records, done_episodes,
    total_episodes, collisions)`` is called after every chunk with that chunk's diagnostics
    rows (experiment, env step, one value per name; see ``_Compacting``).
    """
    chunk = max(1, chunk_steps // learner.steps_per_iteration)
    batch = _Compacting(learner, chunk, params_axis, env_params, compact)
    meta = {"learner": learner.name, "chunk": chunk}
    iterations = _start(batch, state, checkpoint, meta)
    t1 = time.perf_counter()
    saves = _Saves(checkpoint, checkpoint_every_s, meta)
    first_boundary = True
    while batch.any_active():
        iterations += batch.run_chunk()
        if first_boundary:
            hold("held", "go")
            first_boundary = False
        if progress is not None:
            progress(*batch.progress())
        if on_chunk is not None:  # this chunk's diagnostics rows and the progress so far
            latest = batch.records[-1] if batch.names and batch.records else np.zeros((0, 2))
            on_chunk(batch.names, latest, *batch.progress())
        stopping = stop is not None and stop.is_set()
        saves.after_chunk(batch, iterations, stopping)
        if stopping:
            raise Interrupted(f"{learner.name}: stopped after {iterations} iterations")
        if max_iterations is not None and iterations >= max_iterations:
            raise RuntimeError(
                f"max_iterations: {learner.name} still had unfinished experiments after "
                f"{iterations} iterations"
            )
        batch.compact()
    state, _ = batch.full()
    jax.block_until_ready(state)
    run_s = time.perf_counter() - t1 - batch.compile_s
    return Advanced(
        state,
        iterations,
        batch.compile_s,
        run_s,
        tuple(batch.batch_sizes),
        batch.diagnostics(),
        batch.row_iterations,
    )


def _start(batch, state, checkpoint, meta: dict) -> int:
    """Start ``batch`` from the state saved in ``checkpoint`` where there is one (its rows and
    diagnostics included), else from ``state``; the iterations already run."""
    if checkpoint is None or not Path(checkpoint).exists():
        batch.start(state)
        return 0
    from gridnav.experiments.checkpoint import load_extra, load_state

    state, iterations = load_state(checkpoint, state, meta)
    extra = load_extra(checkpoint)
    batch.start(state, extra.get("rows"), extra)
    return iterations


class _Saves:
    """When :func:`advance` saves its batched state to ``checkpoint`` (None: never): at a chunk
    boundary at most every ``every_s`` seconds and ``SAVE_SHARE`` times the last write's
    duration (0: every chunk), and whenever the run is stopping."""

    def __init__(self, checkpoint, every_s: float, meta: dict):
        self.checkpoint, self.every_s, self.meta = checkpoint, every_s, meta
        self.last, self.every = time.perf_counter(), every_s

    def after_chunk(self, batch, iterations: int, stopping: bool) -> None:
        due = time.perf_counter() - self.last >= self.every
        if self.checkpoint is None or not (due or stopping):
            return
        from gridnav.experiments.checkpoint import save_state

        t_save = time.perf_counter()
        full, rows = batch.full()
        kept = {"rows": rows, "row_iterations": batch.row_iterations, **batch.diag_extra()}
        save_state(self.checkpoint, full, iterations, self.meta, kept)
        self.last = time.perf_counter()
        if self.every_s > 0:  # a big state (a suite's replay buffers) saves less
            self.every = max(self.every_s, SAVE_SHARE * (self.last - t_save))


@dataclass
class Greedy:
    """Greedy rollouts of a batch of experiments (host NumPy, axis 0 = experiment)."""

    positions: np.ndarray  # i32[N, T+1, 2], the start first; the goal repeats once reached
    collided: np.ndarray  # bool[N, T], blocked moves before the goal
    reached: np.ndarray  # bool[N, T], the goal reached at or before step t

    @property
    def success(self) -> np.ndarray:
        """bool[N]: the greedy policy reached the goal within the time limit."""
        return self.reached.any(axis=1)

    @property
    def paths(self) -> list:
        """N lists of (x, y): the cells up to and including the goal (or all of them)."""
        return [trim_path(p, r) for p, r in zip(self.positions, self.reached, strict=True)]

    @property
    def collisions(self) -> np.ndarray:
        """i32[N]: blocked moves on each greedy path."""
        moves = [len(p) - 1 for p in self.paths]
        return np.array([c[:m].sum() for c, m in zip(self.collided, moves, strict=True)], np.int32)


@functools.lru_cache(maxsize=64)
def _rollouts(learner, max_steps: int, params_axis: int | None = None):
    def one(state, env_params, key):
        return greedy_rollout(learner, state, env_params, key, max_steps)

    return jax.jit(jax.vmap(one, in_axes=(0, params_axis, 0)), compiler_options=one_shot())


def evaluate_greedy(
    learner, state, env_params, keys, max_steps: int | None = None, params_axis=None
) -> Greedy:
    """The one greedy evaluation: every experiment of the batched ``state`` rolls out its greedy
    policy once on ``env_params`` (key ``keys[i]`` for experiment i; the time limit
    ``max_steps``, default the env's, the largest one with per-experiment params).
    Compiled once per learner and limit; ``params_axis`` as in :func:`make_chunk`."""
    steps = int(np.max(np.asarray(env_params.max_steps))) if max_steps is None else int(max_steps)
    from gridnav.experiments import programs

    args = (state, env_params, keys)
    rollouts = programs.compiled(
        "rollouts",
        learner,
        (steps, params_axis),
        lambda: _rollouts(learner, steps, params_axis),
        args,
        jitted=True,
    )
    pos, collided, reached = (np.asarray(a) for a in rollouts(*args))
    return Greedy(pos, collided, reached)


def evaluation_keys(seed: int, experiments: int):
    """key[N] of the final greedy evaluation, distinct from the training keys."""
    keys = experiment_keys(seed, experiments)
    return jax.vmap(lambda k: jax.random.fold_in(k, 1_000_003))(keys)


def train(
    learner,
    env_params,
    experiments: int,
    episodes: int,
    seed: int = 0,
    chunk_steps: int = 2000,
    progress=None,
    max_iterations: int | None = None,
    checkpoint=None,
    checkpoint_every_s: float = 15.0,
    stop=None,
    state=None,
    on_chunk=None,
) -> TrainResult:
    """Train ``experiments`` independent experiments of ``episodes`` episodes each, then
    evaluate each greedy policy once (:func:`evaluate_greedy`).

    ``state`` (optional) is the initial batched state, e.g. the final state of an earlier
    phase on another map; by default fresh states from :func:`init_states`. The final state is
    returned in ``TrainResult.state``. The other arguments are :func:`advance`'s.
    """
    t0 = time.perf_counter()
    if state is None:
        state = init_states(learner, env_params, experiments, episodes, seed)
    init_s = time.perf_counter() - t0
    done = advance(
        learner,
        state,
        env_params,
        chunk_steps=chunk_steps,
        progress=progress,
        max_iterations=max_iterations,
        checkpoint=checkpoint,
        checkpoint_every_s=checkpoint_every_s,
        stop=stop,
        on_chunk=on_chunk,
    )
    greedy = evaluate_greedy(learner, done.state, env_params, evaluation_keys(seed, experiments))
    log = jax.tree.map(np.asarray, done.state.log)
    return TrainResult(
        algorithm=learner.name,
        returns=log.returns,
        lengths=log.lengths,
        collisions=log.collisions,
        success=log.success,
        env_steps=log.steps,
        paths=greedy.paths,
        eval_collisions=greedy.collisions,
        eval_success=greedy.success,
        policy=jax.tree.map(np.asarray, learner.policy_params(done.state)),
        compile_s=init_s + done.compile_s,
        run_s=done.run_s,
        iterations=done.iterations,
        flops_per_experiment=float(learner.flops_per_iteration()) * done.iterations,
        flops_done=float(learner.flops_per_iteration()) * done.row_iterations,
        state=done.state,
        extra={"batch_sizes": list(done.batch_sizes), "diagnostics": done.diagnostics},
    )


def policy_arrays(policy) -> dict:
    """``{leaf path: array}`` of a policy pytree: the entries of ``policies/<learner>.npz``."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(policy)
    return {jax.tree_util.keystr(k): np.asarray(x) for k, x in leaves}


def trim_path(pos: np.ndarray, reached: np.ndarray) -> list:
    """The cells visited up to and including the step that reached the goal (or all of them)."""
    hit = np.flatnonzero(reached)
    end = hit[0] + 2 if hit.size else len(pos)
    return [(int(x), int(y)) for x, y in pos[:end]]
