"""Compiled programs kept on disk, keyed by what they are traced from, so a warm run skips tracing.

XLA's persistent cache (the CLI turns it on, ``GRIDNAV_CACHE_DIR``) is keyed by the lowered
program: a warm run still traces and lowers every program again before it finds it there, and
in a study those seconds are Python's, taken in turn by the learners' threads (measured by
profiling a warm ``gridnav reproduce``: a few seconds of the learners' start). This cache sits
beside it, in its folder, and is keyed by the inputs of the tracing instead:

- gridnav's own source (every ``.py`` file of the package, by content),
- the software and the machine (Python, JAX, jaxlib, optax, NumPy; JAX's config; ``XLA_FLAGS``;
  the CPU's model and instruction-set flags, which the compiled code is specialised to),
- the learner: its class, env and config (a registry learner is ``cls(env, config)`` and
  everything else it holds is built from those two),
- the program's name and static arguments, and the shapes, dtypes and tree of its arguments.

A program found under its key is loaded without tracing; one not found is compiled as usual
(XLA's cache still helps there) and saved. Whatever cannot be fingerprinted exactly (a learner
of another class, an object of an unknown type in a config) is compiled as usual, never guessed
at. Results do not depend on this cache: a loaded program is the program a compile makes
(``tests/test_programs.py`` runs both and compares every bit). The files are pickles holding
machine code: the folder is trusted as XLA's cache folder is.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import os
import pickle
import sys
import tempfile
import threading
from pathlib import Path

import jax
import numpy as np

FOLDER = "gridnav-programs"
"""The sub-folder of XLA's cache folder that holds these programs (XLA's own files are named
``<key>-cache`` and ``<key>-atime``, so its eviction never counts these)."""


class Unkeyable(Exception):
    """Something a program depends on that has no exact fingerprint."""


_LOADED: dict = {}  # {key: program} loaded or compiled in this process
COUNTS = {"loaded": 0, "compiled": 0, "saved": 0}
"""This process's programs loaded from the folder, compiled (XLA's cache may have held them)
and saved into it."""


def compiled(name: str, learner, static: tuple, build, args: tuple, *, jitted: bool = False):
    """``build()`` (a jitted function) compiled for ``args``: loaded from the cache where its key
    is there, else lowered, compiled and saved. ``static``: everything else ``build`` closes
    over besides ``learner`` (chunk length, params axis, compile options, ...). With no cache
    folder (or no exact key): ``build().lower(*args).compile()``, or ``build()`` itself where
    ``jitted`` (the caller calls it and JAX keeps it in memory as usual)."""
    path = _path(name, learner, static, args)
    if path is None:
        return build() if jitted else build().lower(*args).compile()
    program = _LOADED.get(path.stem)
    if program is None and path.exists():
        program = _load(path)
        COUNTS["loaded"] += program is not None
    if program is None:
        _listen()
        fn = build()  # first: whatever build() compiles itself is not this program's event
        _EVENTS.hits = _EVENTS.misses = 0
        program = fn.lower(*args).compile()
        COUNTS["compiled"] += 1
        if _EVENTS.misses and not _EVENTS.hits:  # XLA compiled it here (see _listen)
            COUNTS["saved"] += _save(path, program)
    _LOADED[path.stem] = program
    return program


_EVENTS = threading.local()  # XLA cache hits and misses of this thread's current compile

CACHE_HIT, CACHE_MISS = "/jax/compilation_cache/cache_hits", "/jax/compilation_cache/cache_misses"
"""The events JAX records in the compiling thread when XLA's cache held the program, or not."""


@functools.cache
def _listen() -> None:
    """Count XLA cache hits and misses per thread. A program JAX loaded from XLA's cache is not
    saved here: serialised again, it lacks its kernels (measured with jax 0.10: loading it back
    fails with "Function ... not found" at the first call), where a program XLA compiled in
    this process serialises whole. So a program is saved only after a miss without a hit (and
    never, should a later JAX record neither event). This cache fills when XLA compiles (a
    first run, new software); after an edit of gridnav's source that leaves the programs as
    they were, a warm run goes on tracing them, as without it."""
    from jax import monitoring

    def count(event: str, **_) -> None:
        if event in (CACHE_HIT, CACHE_MISS):
            name = "hits" if event == CACHE_HIT else "misses"
            setattr(_EVENTS, name, getattr(_EVENTS, name, 0) + 1)

    monitoring.register_event_listener(count)


def _path(name, learner, static, args) -> Path | None:
    folder = jax.config.jax_compilation_cache_dir
    if not folder:
        return None  # no cache asked for (the tests, the benchmarks, the library by default)
    try:
        key = hashlib.sha256()
        for part in (_machine(), _source(), name, _learner(learner), static, _avals(args)):
            _feed(key, part)
    except Unkeyable:
        return None
    return Path(folder) / FOLDER / f"{key.hexdigest()}.exe"


def _load(path: Path):
    from jax.experimental.serialize_executable import deserialize_and_load

    try:
        with open(path, "rb") as f:
            payload, in_tree, out_tree = pickle.load(f)
        return deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # a partly written or stale file only costs a compile
        return None


def _save(path: Path, program) -> bool:
    from jax.experimental.serialize_executable import serialize

    tmp = None
    try:
        blob = pickle.dumps(serialize(program))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)  # whole or absent: another process never reads half a file
    except Exception:  # an unwritable folder or an unserialisable program only costs time
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        return False
    return True


def cached_classes() -> set[str]:
    """The learner classes this cache keys by class, env and config: those whose registry
    record says ``cached`` (their ``__init__`` keeps ``env`` and ``config`` and builds the rest
    from them); any other learner compiles as usual."""
    from gridnav.agents.registry import records

    def path(agent) -> str:
        if isinstance(agent, str):
            return agent.replace(":", ".")
        return f"{agent.__module__}.{agent.__qualname__}"

    return {path(r.agent) for r in records() if r.cached}


def _learner(learner) -> tuple:
    cls = type(learner)
    path = f"{cls.__module__}.{cls.__qualname__}"
    if path not in cached_classes():
        raise Unkeyable(path)
    return (path, learner.env, learner.config)


def _avals(args) -> tuple:
    leaves, tree = jax.tree.flatten(args)
    out = [str(tree)]
    for leaf in leaves:
        if not isinstance(leaf, (jax.Array, np.ndarray, np.generic)):
            raise Unkeyable(type(leaf).__name__)  # a Python scalar argument: traced by value
        aval = jax.typeof(leaf)
        out.append((tuple(aval.shape), str(aval.dtype), bool(getattr(aval, "weak_type", False))))
    return tuple(out)


@functools.cache
def _source() -> str:
    """A digest of every ``.py`` file of the gridnav package (what the programs are traced
    from), by relative path and content."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for file in sorted(root.rglob("*.py")):
        digest.update(str(file.relative_to(root)).encode() + b"\0" + file.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache
def _cpu() -> str:
    """The CPU's model and flags (first processor of ``/proc/cpuinfo``; the platform elsewhere)."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() + platform.machine()
    wanted = ("model name", "flags", "Features", "CPU part")
    return "\n".join(sorted({ln for ln in lines if ln.split(":")[0].strip() in wanted}))


def _machine() -> tuple:
    from importlib.metadata import version

    versions = tuple(version(p) for p in ("jax", "jaxlib", "optax", "numpy"))
    config = tuple(sorted((k, repr(v)) for k, v in jax.config.values.items()))
    devices = tuple(str(d) for d in jax.devices())
    return (sys.version, versions, config, os.environ.get("XLA_FLAGS", ""), devices, _cpu())


def _feed(h, obj) -> None:
    """Hash ``obj`` exactly, type included; raise :class:`Unkeyable` for what has no exact
    fingerprint (a function, an object of an unknown type)."""
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, enum.Enum):
        h.update(f"enum:{type(obj).__qualname__}.{obj.name};".encode())
    elif isinstance(obj, (np.ndarray, np.generic)):
        a = np.ascontiguousarray(obj)
        if a.dtype == object:
            raise Unkeyable("an object array")
        h.update(f"array:{a.dtype.str}:{a.shape};".encode() + a.tobytes())
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        h.update(f"dataclass:{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        _feed(h, dict(fields))
        h.update(b")")
    elif isinstance(obj, tuple) and hasattr(obj, "_fields"):  # a NamedTuple
        h.update(f"namedtuple:{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for item in obj:
            _feed(h, item)
        h.update(b")")
    elif type(obj) in (tuple, list, frozenset, set):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        h.update(f"{type(obj).__name__}({len(items)}:".encode())
        for item in items:
            _feed(h, item)
        h.update(b")")
    elif type(obj) is dict:
        h.update(f"dict({len(obj)}:".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
        h.update(b")")
    else:
        raise Unkeyable(type(obj).__qualname__)
