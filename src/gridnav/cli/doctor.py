"""``gridnav doctor``: what this machine gives gridnav, before a long run is started on it.

It prints the versions, the JAX backend and its devices (with their memory where the backend
reports it), the XLA and JAX settings read from the environment, the compilation cache folder
and what it holds, the machine's cores and memory, and what the paper's study needs (its
training state, as the study's own pre-flight check estimates it), and what the device makes of
a batch (:mod:`gridnav.experiments.device`). ``--json`` prints the same
as one JSON object. It trains nothing and writes nothing.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

ENV_SETTINGS = ("JAX_PLATFORMS", "XLA_FLAGS", "JAX_ENABLE_X64", "GRIDNAV_CACHE_DIR")
"""The environment variables that change what gridnav runs on or how it compiles."""


def cache_folder() -> Path | None:
    """The XLA cache folder of the JAX commands (``GRIDNAV_CACHE_DIR``, default
    ``~/.cache/gridnav/xla``); None where it is set empty (the cache is off)."""
    folder = os.environ.get("GRIDNAV_CACHE_DIR", str(Path.home() / ".cache" / "gridnav" / "xla"))
    return Path(folder) if folder else None


def _cache_report() -> dict:
    folder = cache_folder()
    if folder is None:
        return {"folder": None, "note": "off (GRIDNAV_CACHE_DIR is empty)"}
    if not folder.is_dir():
        return {"folder": str(folder), "note": "not made yet (the first JAX command makes it)"}
    files = [p for p in folder.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    return {"folder": str(folder), "programs": len(files), "mib": round(size / 2**20, 1)}


def _machine() -> dict:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        memory = None
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cores": cores,
        "memory_gib": None if memory is None else round(memory / 2**30, 1),
    }


def _devices() -> dict:
    import jax

    devices = []
    for d in jax.devices():
        row = {"id": d.id, "kind": d.device_kind, "platform": d.platform}
        try:
            stats = d.memory_stats() or {}
        except (NotImplementedError, RuntimeError):  # the CPU backend reports none
            stats = {}
        if "bytes_limit" in stats:
            row["memory_gib"] = round(stats["bytes_limit"] / 2**30, 1)
        devices.append(row)
    return {
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None) or _version("jaxlib"),
        "backend": jax.default_backend(),
        "devices": devices,
    }


def _version(package: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return None


def _paper_study() -> dict:
    from gridnav.experiments.config import MAX_STATE_BYTES, StudyConfig
    from gridnav.experiments.preflight import estimate_state_bytes
    from gridnav.world.env import GridNavEnv
    from gridnav.world.mapfiles import load_map

    config = StudyConfig()
    env = GridNavEnv.for_world(load_map(config.map), config.world, config.observation)
    need = estimate_state_bytes(config, env.observation_size)
    return {
        "protocol": f"{config.protocol.experiments} x {config.protocol.episodes}",
        "learners": list(config.learners),
        "training_state_mib": round(need / 2**20, 1),
        "refused_above_gib": MAX_STATE_BYTES / 2**30,
    }


def report() -> dict:
    """Everything ``gridnav doctor`` prints, as a dict."""
    from gridnav import __version__

    return {
        "gridnav": __version__,
        "machine": _machine(),
        "jax": _devices(),
        "environment": {k: os.environ.get(k) for k in ENV_SETTINGS},
        "cache": _cache_report(),
        "paper_study": _paper_study(),
        "device_plan": _device_plan(),
    }


def _device_plan() -> dict:
    from gridnav.experiments.device import plan

    return plan()


def _lines(data: dict, indent: str = "") -> list[str]:
    out = []
    for key, value in data.items():
        if isinstance(value, dict):
            out += [f"{indent}{key}:", *_lines(value, indent + "  ")]
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            out.append(f"{indent}{key}:")
            out += [f"{indent}  - " + ", ".join(f"{k} {v}" for k, v in v_.items()) for v_ in value]
        else:
            shown = ", ".join(map(str, value)) if isinstance(value, list) else value
            out.append(f"{indent}{key}: {'(not set)' if shown is None else shown}")
    return out


def cmd_doctor(args) -> int:
    data = report()
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print("\n".join(_lines(data)))
    sys.stdout.flush()
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("doctor", help="the device, XLA settings, cache and memory gridnav sees")
    p.add_argument("--json", action="store_true", help="one JSON object instead of lines")
    p.set_defaults(func=cmd_doctor)
