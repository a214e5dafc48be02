"""What a run's manifest says of where it came from: the code (git revision and local changes),
the versions of the packages, the machine and its CPU, the seeds and the times.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from gridnav import __version__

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
