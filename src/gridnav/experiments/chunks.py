"""The compiled training chunk and the batch of experiments it advances.

:func:`make_chunk` is up to ``chunk`` iterations of every experiment in one ``jit``;
:class:`_Compacting` is the batch :func:`gridnav.experiments.runner.advance` runs it on: every
experiment, then only the unfinished ones (the compaction of the stragglers), each batch as one
or two equal parts side by side on the cores (:func:`parts_of`), with rows moved between
batches on the host (:func:`take_rows`, :func:`put_rows`, :func:`concat_rows`).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from gridnav.agents.episodes import active

LEVEL1 = {"xla_backend_optimization_level": 1}
"""LLVM's cheaper level. The training chunks of the learners that say ``level1_chunk`` compile
with it (:func:`make_chunk`): DQN's compiled and ran faster at level 1 when measured
(``benchmarks/chunk_level.py``), with the same bits (tested); PPO's chunk computed no faster
per unit of work and its bits moved, so it stays at the default, as does DQN's dueling head
(whose bits moved too)."""

ONE_SHOT = {**LEVEL1, "xla_cpu_use_fusion_emitters": False}
"""XLA options of the programs a run calls once (the fresh states, the greedy evaluation), where
run time hardly counts: LLVM's level 1 about halved the fresh states' compile time when
measured (``benchmarks/compile_time.py`` before and after), and XLA:CPU's older loop emitters
in place of its fusion emitters cut the compile of every learner's fresh states and
evaluation further (a cold ``gridnav reproduce`` spent about an eighth fewer CPU seconds,
``benchmarks/reproduce_time.py`` against the commit before). Their results are the same bits
as at the default options (tested: ``tests/test_determinism.py``); level 0's are not (it
changed the initial weights). A training chunk keeps the fusion emitters: without them DQN's
bits move, and in a probe the tabular learners' chunks compiled faster but ran slower. On a
jaxlib without the emitters' switch only the level applies (:func:`one_shot`)."""


def one_shot() -> dict:
    """``ONE_SHOT``, less the options this jaxlib does not know (probed once per process, by
    compiling a trivial program with them)."""
    global _ONE_SHOT
    if _ONE_SHOT is None:
        try:
            jax.jit(lambda x: x + 1).lower(np.float32(0)).compile(ONE_SHOT)
            _ONE_SHOT = ONE_SHOT
        except Exception as e:  # XLA refuses the whole set for one unknown option
            if "No such compile option" not in str(e):
                raise
            _ONE_SHOT = LEVEL1
    return dict(_ONE_SHOT)


_ONE_SHOT = None


def make_chunk(learner, chunk: int, params_axis: int | None = None, level1: bool | None = None):
    """Up to ``chunk`` iterations of every experiment, compiled once per shape.

    A ``while_loop`` around the vmapped ``iterate`` stops as soon as every experiment has
    finished, so the last chunk does not run on for nothing. ``params_axis`` is None when every
    experiment acts on the same ``env_params``, 0 when ``env_params`` carries one world per
    experiment (a suite batches the maps of one shape this way). ``level1``: compile with
    ``LEVEL1``'s options (None: where the learner says ``level1_chunk``; False: XLA's default,
    what the tests compare it with).
    """
    step_all = jax.vmap(learner.iterate, in_axes=(0, params_axis))

    def run(state, env_params):
        if getattr(state, "diag", None) is not None:  # diagnostics: this chunk's sums only
            state = state._replace(diag=jnp.zeros_like(state.diag))

        def cond(carry):
            i, s = carry
            return (i < chunk) & jnp.any(active(s.log))

        def body(carry):
            i, s = carry
            return i + 1, step_all(s, env_params)

        return jax.lax.while_loop(cond, body, (jnp.int32(0), state))

    if level1 is None:
        level1 = bool(getattr(learner, "level1_chunk", False))
    return jax.jit(run, donate_argnums=0, compiler_options=LEVEL1 if level1 else None)


COMPACT_FRACTION = 8
"""When at most 1/8 of the experiments being advanced are still active, the runner goes on with
those alone (:class:`_Compacting`)."""


COMPACT_MIN_ROWS = 64
"""Batches smaller than this are not compacted (runs of fewer experiments never are): one more
compiled program (seconds when the XLA cache is cold) costs more than the short tail it would
shorten. Measured on the paper's protocol by ``benchmarks/compaction.py`` (BENCHMARKS.md): an
iteration of 8 PPO rows costs several times one row's, and compacting PPO's tail again by halves
down to one row shortened its run, but the four more programs cost a first run more than it
saved; DQN's iteration costs about the same at 8 rows as at one, so it gained nothing."""


SPLIT_MIN_ROWS = 16
"""A running batch of at least this many rows, and of an even number, runs as two halves: two
calls of one compiled program on half the rows each, side by side on two threads where there
are two cores (``GRIDNAV_WORKERS=1``: one after the other). One XLA program gets little from a
second core here (its small batched dots run on one thread), so without the halves a learner
alone, or the last one still training, would leave a core idle (``benchmarks/train_speed.py``
times a learner alone). The split is a rule of the batch, not of the machine: a learner whose
last bits depend on its batch size (PPO: XLA's CPU sums change order with it,
``benchmarks/batch_invariance.py``) gives the same results on one core as on many. Smaller
batches stay whole: the cost per row grows as a batch shrinks (BENCHMARKS.md, compaction), so
halving a few rows buys little."""


def parts_of(rows: int) -> int:
    """Equal parts a running batch of ``rows`` experiments is advanced as (1 or 2; always 1 on
    an accelerator, which runs the whole batch at once: :mod:`gridnav.experiments.device`)."""
    from gridnav.experiments.device import on_accelerator

    if on_accelerator():
        return 1
    return 2 if rows >= SPLIT_MIN_ROWS and rows % 2 == 0 else 1


_PARTS_POOL = None


def _run_parts(program, subs, params):
    """``program`` on every part, the parts side by side on threads where there are cores for
    them; the results in part order."""
    global _PARTS_POOL
    from gridnav.parallel import workers

    if len(subs) == 1 or workers(len(subs)) == 1:
        return [jax.block_until_ready(program(s, p)) for s, p in zip(subs, params, strict=True)]
    if _PARTS_POOL is None:  # threads for the parts after the first (which runs here)
        from concurrent.futures import ThreadPoolExecutor

        _PARTS_POOL = ThreadPoolExecutor(thread_name_prefix="gridnav-part")
    rest = [
        _PARTS_POOL.submit(lambda s, p: jax.block_until_ready(program(s, p)), s, p)
        for s, p in zip(subs[1:], params[1:], strict=True)
    ]
    first = jax.block_until_ready(program(subs[0], params[0]))
    return [first, *(f.result() for f in rest)]


class _Compacting:
    """The experiments :func:`advance` runs: all of them, then only the unfinished ones, each
    batch as one or two equal parts (:func:`parts_of`).

    Every experiment advances in lockstep with its batch, so one slow experiment (a policy that
    wanders for 70,000 steps) would keep all N computing. In a run of at least
    ``COMPACT_MIN_ROWS``, once at most ``1/COMPACT_FRACTION`` of the rows being run are
    active, the active ones are gathered into a batch of the next power of two (padded with a
    finished experiment, which ``iterate`` leaves unchanged), with one compiled program per
    part size (once, see ``floor``), and written back
    into the full state when it is needed. Which rows run is a function of the state at chunk
    boundaries, and checkpoints store it (``rows``), so a resumed run advances exactly the same
    batches. The parts of a batch run each chunk together and meet at its end, so compaction and
    checkpoints see the whole batch at the same iteration.
    """

    floor = COMPACT_MIN_ROWS
    """Batches of fewer rows are not compacted further, so a run compacts once at most; 1 would
    go on down to a single row (``benchmarks/compaction.py`` compares the rules)."""

    tail_fraction = COMPACT_FRACTION
    """With ``floor`` lowered: a batch of fewer than ``COMPACT_MIN_ROWS`` rows compacts again
    once at most 1/``tail_fraction`` of its rows are active (2: whenever half have finished)."""

    part_rows = None
    """The rows of one part of a compacted batch for a learner that does not say
    ``tail_part_rows``: None, the batch's halves (:func:`parts_of`). With a number k the
    stragglers run as parts of k rows each (the last padded), side by side on the cores, and
    the batch is gathered again at a chunk's end whenever one part fewer would hold the active
    rows, however few remain (``floor`` no longer applies): a single straggler runs in a k-row
    program, not in the lockstep batch it was compacted into. Still one compiled program for
    the whole tail, whichever rows remain."""

    def __init__(self, learner, chunk: int, params_axis, env_params, compact: bool = True):
        self.learner, self.chunk, self.params_axis = learner, chunk, params_axis
        self.env_params = env_params
        self.programs: dict = {}  # {rows of a part: its compiled chunk}
        self.batch_sizes: list = []  # the rows of each batch run, parts together
        self.compile_s = 0.0
        self.row_iterations = 0
        self.enabled = compact and getattr(learner, "compacts", True)
        self.part = getattr(learner, "tail_part_rows", self.part_rows)
        self.names = tuple(getattr(learner, "diagnostics", ()))

    def start(self, state, rows=None, extra=None):
        self.whole = state
        self.size = int(state.log.count.shape[0])
        self.rows = None if rows is None or len(rows) == self.size else np.asarray(rows)
        extra = extra or {}
        self.row_iterations = int(extra.get("row_iterations", 0))  # the work before a resume
        self.env_steps = np.asarray(extra.get("diag_steps", np.zeros(self.size)), np.int64)
        kept = extra.get("diag_records")
        self.records = [np.asarray(kept, np.float64)] if kept is not None else []
        self._gather()

    def _rows_run(self) -> np.ndarray:
        """The experiments being run, part after part (a padded batch repeats a finished one)."""
        return np.arange(self.size) if self.rows is None else self.rows

    def _host(self, leaf) -> np.ndarray:
        """One leaf of the running parts as one host array, rows in ``_rows_run`` order."""
        return np.concatenate([np.asarray(leaf(sub)) for sub in self.subs])

    # Diagnostics: per chunk and experiment, the means of the learner's values over the chunk's
    # updates, at the env step the experiment has reached (host side; see agents.episodes).
    def _record(self) -> None:
        if not self.names or getattr(self.subs[0], "diag", None) is None:
            return
        d = self._host(lambda sub: sub.diag).astype(np.float64)
        ids = self._rows_run()
        take = d[:, -1] > 0  # the rows that ran this chunk ...
        if self.first is not None:
            take &= self.first  # ... once each (a padded batch repeats a finished row)
        ids, d = ids[take], d[take]
        self.env_steps[ids] += d[:, -1].astype(np.int64) * self.learner.steps_per_iteration
        updated = d[:, -2] > 0
        values = d[updated, : len(self.names)] / d[updated, -2:-1]
        self.records.append(np.column_stack([ids[updated], self.env_steps[ids[updated]], values]))

    def diagnostics(self) -> dict | None:
        """``{"names", "records"}``: rows (experiment, env step, value per name), chunk order."""
        if not self.names:
            return None
        width = 2 + len(self.names)
        records = [r.reshape(-1, width) for r in self.records]
        return {"names": self.names, "records": np.concatenate(records or [np.zeros((0, width))])}

    def diag_extra(self) -> dict:
        """What a checkpoint keeps so that a resumed run's diagnostics equal an uninterrupted
        run's: the env steps reached and the records so far."""
        if not self.names:
            return {}
        return {"diag_steps": self.env_steps, "diag_records": self.diagnostics()["records"]}

    def _gather(self):
        # Progress: the rows not being run are finished, counted once here; a padded batch
        # repeats a row, counted once (``first``).
        running = self._rows_run()
        counts = np.asarray(self.whole.log.count)
        collisions = np.asarray(self.whole.log.collisions).sum(axis=-1)
        inside = np.zeros(self.size, bool)
        inside[running] = True
        self.outside = (int(counts[~inside].sum()), int(collisions[~inside].sum()))
        self.first = None
        if self.rows is not None:
            self.first = np.zeros(len(self.rows), bool)
            self.first[np.unique(self.rows, return_index=True)[1]] = True
        parts = parts_of(len(running))
        if self.rows is not None and self.part and len(running) % self.part == 0:
            parts = len(running) // self.part  # the stragglers, ``part`` rows per part (a
            # checkpoint from another rule may hold other rows: those run by the halves' rule)
        self.pieces = np.split(running, parts)
        self.batch_sizes.append(len(running))
        if self.rows is None and len(self.pieces) == 1:
            self.subs, self.params = [self.whole], [self.env_params]
            return
        self.subs = [take_rows(self.whole, piece) for piece in self.pieces]
        self.params = [
            self.env_params if self.params_axis is None else take_rows(self.env_params, piece)
            for piece in self.pieces
        ]
        if self.rows is None:  # the parts hold every row: no second copy of the state (it
            # is consumed, as a donated state would be, whoever else still refers to it)
            jax.block_until_ready(self.subs)
            for leaf in jax.tree.leaves(self.whole):
                if isinstance(leaf, jax.Array) and not leaf.is_deleted():  # a leaf seen twice
                    leaf.delete()
            self.whole = None

    def _program(self, rows: int):
        if rows not in self.programs:
            t0 = time.perf_counter()
            from gridnav.experiments import programs

            self.programs[rows] = programs.compiled(
                "chunk",
                self.learner,
                (self.chunk, self.params_axis),  # the level: the learner's (level1_chunk)
                lambda: make_chunk(self.learner, self.chunk, self.params_axis),
                (self.subs[0], self.params[0]),
            )
            self.compile_s += time.perf_counter() - t0
        return self.programs[rows]

    def any_active(self) -> bool:
        return any(bool(np.asarray(active(sub.log)).any()) for sub in self.subs)

    def run_chunk(self) -> int:
        """One chunk of every part; the iterations it took (the longest part's)."""
        rows = int(self.subs[0].log.count.shape[0])
        done = _run_parts(self._program(rows), self.subs, self.params)
        self.subs = [sub for _, sub in done]
        ran = [int(r) for r, _ in done]
        self._record()
        self.row_iterations += rows * sum(ran)  # finished and padding rows compute too
        return max(ran)

    def progress(self) -> tuple[int, int, int]:
        counts = self._host(lambda sub: sub.log.count)
        collisions = self._host(lambda sub: sub.log.collisions).sum(axis=-1)
        if self.first is not None:
            counts, collisions = counts[self.first], collisions[self.first]
        total = self.size * self.subs[0].log.num_episodes
        return (
            self.outside[0] + int(counts.sum()),
            total,
            self.outside[1] + int(collisions.sum()),
        )

    def full(self):
        """The whole batched state (rows written back) and the rows being run (all: every row)."""
        if self.rows is None:
            whole = self.subs[0] if len(self.subs) == 1 else concat_rows(self.subs)
            return whole, np.arange(self.size)
        for piece, sub in zip(self.pieces, self.subs, strict=True):
            self.whole = put_rows(self.whole, piece, sub)
        return self.whole, self.rows

    def _whole_parts(self, rows: int) -> int:
        """The rows of the fewest whole parts that hold ``rows``."""
        return -(-rows // self.part) * self.part

    def compact(self) -> None:
        """Go on with the active rows alone once they are few enough."""
        running = len(self._rows_run())
        if not self.enabled or self.size < COMPACT_MIN_ROWS:
            return
        in_parts = bool(self.part) and self.rows is not None
        if not in_parts and running < self.floor:
            return  # before reading the rows' state back: the halves' tail skips it each chunk
        live = self._host(lambda sub: active(sub.log))
        if not live.any():
            return
        if in_parts:  # gathered again once that would run fewer rows
            if self._whole_parts(int(live.sum())) >= running:
                return
        else:
            fraction = COMPACT_FRACTION if running >= COMPACT_MIN_ROWS else self.tail_fraction
            if live.sum() * fraction > running:
                return
        whole, rows = self.full()
        alive = np.asarray(active(whole.log))
        keep = np.flatnonzero(alive)
        if self.part:  # whole parts, the last one padded
            bucket = self._whole_parts(len(keep))
        else:
            bucket = 1 << int(math.ceil(math.log2(len(keep))))
        pad = np.flatnonzero(~alive)[:1]
        self.whole = whole
        self.rows = np.concatenate([keep, np.repeat(pad, bucket - len(keep))]).astype(np.int32)
        self._gather()


# Moving rows between batches happens on the host: a jitted gather or scatter of a state tree
# traces and lowers the whole tree again for every learner and batch shape, in every process
# (about two seconds of Python per warm study, measured by profiling `gridnav reproduce`; the
# learners' threads wait on each other's tracing), where NumPy copies the same bytes in
# milliseconds and compiles nothing. The arrays come back as fresh device buffers (copies), so
# the chunk programs can still take them as donated.


def _host(leaf) -> np.ndarray:
    """A leaf's values as NumPy (a typed PRNG key as its raw words)."""
    if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(leaf))
    return np.asarray(leaf)


def _device(like, values: np.ndarray):
    """``values`` (from :func:`_host`) as a device array of ``like``'s kind."""
    if jax.dtypes.issubdtype(like.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(values, impl=jax.random.key_impl(like))
    return jax.device_put(values)


def take_rows(tree, rows):
    """The experiments ``rows`` (integer indices) of every leaf of a batched ``tree``."""
    rows = np.asarray(rows)
    return jax.tree.map(lambda x: _device(x, _host(x)[rows]), tree)


def concat_rows(parts):
    """The batched trees ``parts`` as one, rows in order (the inverse of splitting a batch)."""
    return jax.tree.map(lambda *xs: _device(xs[0], np.concatenate([_host(x) for x in xs])), *parts)


def put_rows(whole, rows, sub):
    """``whole`` with its experiments ``rows`` replaced by ``sub``'s (the inverse of
    :func:`take_rows`); ``whole``'s buffers are released, as a donated argument's would be."""
    rows = np.asarray(rows)

    def put(w, s):
        values = np.array(_host(w))  # a writable copy
        values[rows] = _host(s)
        return _device(s, values)

    out = jax.tree.map(put, whole, sub)
    for leaf in jax.tree.leaves(whole):
        if isinstance(leaf, jax.Array) and not leaf.is_deleted():  # a leaf may appear twice
            leaf.delete()
    return out
