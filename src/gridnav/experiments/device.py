"""What the device changes: how a batch of experiments is cut, and how many worlds the navigator
steps at once.

On a CPU nothing here changes a result: a running batch of at least ``SPLIT_MIN_ROWS`` rows
runs as two halves (to fill the second core; :func:`gridnav.experiments.chunks.parts_of`), and
the navigator keeps its default of 128 worlds. On an accelerator (a GPU or TPU backend) one
device runs the whole batch in one call, so a batch is never halved (the halves would only
serialise on the one device), and ``navigator train`` without ``--envs`` steps
``ACCELERATOR_ENVS`` worlds (a rounded multiple of its family blocks), recorded in the run's
config like any other setting. A result computed on an accelerator differs in its last bits
from a CPU's anyway (other kernels, other summation orders), so neither rule breaks a promise
the CPU keeps: a CPU run's files are the same on any number of cores.
"""

from __future__ import annotations

import os

ACCELERATOR_ENVS = 2048
"""Worlds the navigator steps per update on an accelerator when ``--envs`` is not given (16
times the CPU default: the rollout's per-step work is small, and a GPU needs thousands of rows
to be busy)."""

ACCELERATORS = ("gpu", "cuda", "rocm", "tpu")


def backend() -> str:
    """JAX's default backend ("cpu", "gpu", "tpu"); ``JAX_PLATFORMS`` is honoured by JAX."""
    import jax

    return jax.default_backend()


def on_accelerator() -> bool:
    """True where JAX runs on a GPU or TPU (``GRIDNAV_DEVICE=cpu`` treats any as a CPU)."""
    if os.environ.get("GRIDNAV_DEVICE", "") == "cpu":
        return False
    return backend() in ACCELERATORS


def navigator_envs(blocks: int, cpu_default: int) -> int:
    """The navigator's worlds per update on this device: ``cpu_default`` on a CPU, else
    ``ACCELERATOR_ENVS`` rounded up to a multiple of ``blocks`` (twice its families)."""
    if not on_accelerator():
        return cpu_default
    return -(-ACCELERATOR_ENVS // blocks) * blocks


def plan(experiments: int = 100) -> dict:
    """What this device makes of a batch, for ``gridnav doctor``."""
    from gridnav.agents.navigator_config import NavigatorConfig
    from gridnav.experiments.chunks import parts_of

    default = NavigatorConfig()
    return {
        "backend": backend(),
        "accelerator": on_accelerator(),
        f"parts_of_a_batch_of_{experiments}": parts_of(experiments),
        "navigator_envs": navigator_envs(2 * len(default.families), default.envs),
    }
