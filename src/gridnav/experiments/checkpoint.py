"""Whole batched training states on disk, safely: plain arrays in an ``.npz``, never pickle.

A checkpoint holds every leaf of the state pytree (PRNG keys as their raw key data) plus the
iteration count. Loading checks the file against a fresh state of the same run (leaf count,
shapes, dtypes) and names the file and the first mismatch, so a truncated, corrupted or foreign
file is refused instead of silently resumed.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import jax
import numpy as np

from gridnav import runfolder

FORMAT = 1


def _is_key(x) -> bool:
    return jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key)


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
    for i, leaf in enumerate(jax.tree.leaves(state)):
        arrays[f"leaf_{i:04d}"] = np.asarray(jax.random.key_data(leaf) if _is_key(leaf) else leaf)
    return runfolder.write_npz(path, arrays)


def load_state(path: Path, like, meta: dict | None = None):
    """``(state, iterations)`` from ``path``, shaped like the fresh state ``like``."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise ValueError(f"checkpoint: {path} cannot be read ({e})") from None
    if arrays.get("__format__", np.array(-1)).item() != FORMAT:
        raise ValueError(f"checkpoint: {path} is not a gridnav checkpoint of format {FORMAT}")
    for k, v in (meta or {}).items():
        got = arrays.get(f"__meta_{k}__")
        if got is None or got.item() != v:
            raise ValueError(
                f"checkpoint: {path} was written for {k} "
                f"{None if got is None else got.item()!r}, this run has {v!r}"
            )
    leaves, treedef = jax.tree.flatten(like)
    stored = sorted(k for k in arrays if k.startswith("leaf_"))
    if len(stored) != len(leaves):
        raise ValueError(
            f"checkpoint: {path} holds {len(stored)} arrays, this run's state has {len(leaves)}"
        )
    out = []
    for i, (name, leaf) in enumerate(zip(stored, leaves, strict=True)):
        value = arrays[name]
        if _is_key(leaf):
            want_shape, want_dtype = jax.random.key_data(leaf).shape, np.uint32
        else:
            want_shape, want_dtype = leaf.shape, leaf.dtype
        if value.shape != tuple(want_shape) or value.dtype != want_dtype:
            raise ValueError(
                f"checkpoint: {path} array {i} has shape {value.shape} {value.dtype}, this run "
                f"needs {tuple(want_shape)} {np.dtype(want_dtype)}"
            )
        out.append(
            jax.random.wrap_key_data(value, impl=jax.random.key_impl(leaf))
            if _is_key(leaf)
            else jax.numpy.asarray(value)
        )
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
