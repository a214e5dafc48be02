"""Whole batched training states on disk, safely: plain arrays in an ``.npz``, never pickle.

A checkpoint holds every leaf of the state pytree under its path (``state/params/0/w``,
``state/target/0/w``; PRNG keys as their raw key data) plus the iteration count. Loading
matches leaves by path, never by position, against a fresh state of the same run, and names the
file and the first missing, extra or reshaped leaf, so a truncated, corrupted, foreign or
reordered file is refused instead of silently resumed (two same-shaped fields such as DQN's
online and target networks can never be swapped).
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from gridnav import runfolder

FORMAT = 2


def _is_key(x) -> bool:
    return jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key)


def leaf_path(keys) -> str:
    """``params/0/w`` for the key path of a leaf (field names, dict keys, sequence indices)."""
    parts = []
    for k in keys:
        for attr in ("name", "key", "idx"):
            if hasattr(k, attr):
                parts.append(str(getattr(k, attr)))
                break
        else:
            parts.append(str(k))
    return "/".join(parts)


def _named_leaves(state) -> list:
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    named = [(f"state/{leaf_path(keys)}", leaf) for keys, leaf in leaves]
    names = [n for n, _ in named]
    if len(set(names)) != len(names):  # unreachable for gridnav's states; guards new ones
        raise ValueError("checkpoint: two leaves of the state share a path")
    return named


def save_state(
    path: Path, state, iterations: int, meta: dict | None = None, extra: dict | None = None
) -> Path:
    """Write ``state`` (any pytree of arrays) and ``iterations`` to ``path`` atomically;
    ``meta`` values must match on loading, ``extra`` arrays come back from :func:`load_extra`."""
    arrays = {"__format__": np.array(FORMAT), "__iterations__": np.array(iterations)}
    for k, v in (meta or {}).items():
        arrays[f"__meta_{k}__"] = np.array(v)
    for k, v in (extra or {}).items():
        arrays[f"__extra_{k}__"] = np.asarray(v)
    for name, leaf in _named_leaves(state):
        arrays[name] = np.asarray(jax.random.key_data(leaf) if _is_key(leaf) else leaf)
    return runfolder.write_npz(path, arrays)


def load_state(path: Path, like, meta: dict | None = None):
    """``(state, iterations)`` from ``path``, shaped like the fresh state ``like``."""
    path = Path(path)
    arrays = runfolder.read_npz(path, "checkpoint")
    if arrays.get("__format__", np.array(-1)).item() != FORMAT:
        raise ValueError(f"checkpoint: {path} is not a gridnav checkpoint of format {FORMAT}")
    for k, v in (meta or {}).items():
        got = arrays.get(f"__meta_{k}__")
        if got is None or got.item() != v:
            raise ValueError(
                f"checkpoint: {path} was written for {k} "
                f"{None if got is None else got.item()!r}, this run has {v!r}"
            )
    named = _named_leaves(like)
    stored = {k for k in arrays if k.startswith("state/")}
    wanted = [name for name, _ in named]
    missing = [n for n in wanted if n not in stored]
    if missing:
        raise ValueError(
            f"checkpoint: {path} lacks leaf {missing[0][len('state/') :]} of this run's state "
            f"({len(missing)} missing)"
        )
    extra = sorted(stored - set(wanted))
    if extra:
        raise ValueError(
            f"checkpoint: {path} holds leaf {extra[0][len('state/') :]}, which this run's state "
            "has not"
        )
    out = []
    for name, leaf in named:
        value = arrays[name]
        if _is_key(leaf):
            want_shape, want_dtype = jax.random.key_data(leaf).shape, np.uint32
        else:
            want_shape, want_dtype = leaf.shape, leaf.dtype
        if value.shape != tuple(want_shape) or value.dtype != want_dtype:
            raise ValueError(
                f"checkpoint: {path} leaf {name[len('state/') :]} has shape {value.shape} "
                f"{value.dtype}, this run needs {tuple(want_shape)} {np.dtype(want_dtype)}"
            )
        out.append(
            jax.random.wrap_key_data(value, impl=jax.random.key_impl(leaf))
            if _is_key(leaf)
            else jax.numpy.asarray(value)
        )
    treedef = jax.tree.structure(like)
    return jax.tree.unflatten(treedef, out), int(arrays["__iterations__"])


def load_extra(path: Path) -> dict:
    """The ``extra`` arrays :func:`save_state` wrote to ``path`` (after :func:`load_state`
    accepted the file)."""
    with np.load(path, allow_pickle=False) as data:
        return {
            k[len("__extra_") : -2]: data[k]
            for k in data.files
            if k.startswith("__extra_") and k.endswith("__")
        }
