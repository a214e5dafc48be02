"""Running independent cells as Ray tasks: joining a cluster and streaming results back.

``sweep``, ``suite`` and ``navigator eval`` share this: each of their cells (a study, a batch of
one learner on a suite's maps of one shape, a family x size of held-out maps) becomes one Ray
task, and the driver writes each result into its run folder as the task returns, so no node
needs to see the driver's filesystem (the sweep is the exception: its cells write their own run
folders). A task whose worker or node dies is run again (``retries`` times, Ray's own retry of
system failures); a cell is only ever written by the driver, whole, after its task returned.

Recent Ray releases turn token authentication on by default: a driver joining a cluster started
with ``ray start --head`` then needs the cluster's token (or ``RAY_AUTH_MODE=disabled`` set for
both), else joining fails after a timeout.
"""

from __future__ import annotations

import contextlib

EXECUTORS = ("local", "ray")
CONNECT_TIMEOUT_S = 3.0


def add_options(parser, unit: str) -> None:
    """``--executor`` and ``--address`` on a command whose cells are ``unit``."""
    parser.add_argument(
        "--executor", default="local", help=f"local (default) or ray: one Ray task per {unit}"
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --executor ray: auto (a cluster started on this machine) or HOST:PORT of a "
        "Ray head (default: start Ray here)",
    )


def check_executor(executor: str, address: str | None) -> None:
    """Refuse an unknown executor, or an address without Ray."""
    if executor not in EXECUTORS:
        raise ValueError(f"executor: got {executor!r}, allowed one of {', '.join(EXECUTORS)}")
    if address is not None and executor != "ray":
        raise ValueError(f"address: got {address!r}, allowed only with executor ray")


def check_ray_address(address: str) -> None:
    """Refuse, within seconds, a ``HOST:PORT`` (or ``ray://HOST:PORT``) nobody listens on."""
    import socket

    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"address: got {address!r}, allowed auto or HOST:PORT of a Ray head")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise ValueError(
            f"address: got {address!r}, but nothing answers there ({e}); allowed auto or "
            "HOST:PORT of a running Ray head (start one with `ray start --head`)"
        ) from None


def ray_init(address: str | None):
    """Connect to (or start) Ray; True when this call started it (so it shuts it down)."""
    import warnings

    with warnings.catch_warnings():
        # Ray starts its processes by fork and exec at once, which JAX's warning about forking
        # a multithreaded process (meant for a fork that goes on running Python) does not know
        warnings.filterwarnings(
            "ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning
        )
        return _ray_init(address)


def _ray_init(address: str | None):
    try:
        import ray
    except ImportError:
        raise ValueError(
            "executor: got 'ray', but Ray is not installed; allowed local, or install the "
            "ray extra (pip install 'gridnav[ray]')"
        ) from None
    if ray.is_initialized():
        return ray, False
    if address is None:
        import os

        cpus = os.cpu_count() or 1  # a local Ray gets every core
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        return ray, True
    if address != "auto":
        check_ray_address(address)
    try:
        ray.init(address=address, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ValueError(
            f"address: got {address!r}, but no Ray cluster could be joined ({e}); allowed auto "
            "(a cluster started on this machine) or HOST:PORT of a running Ray head"
        ) from None
    return ray, True


@contextlib.contextmanager
def connected(address: str | None):
    """Ray, joined (or started) for the block and shut down after it if this started it."""
    ray, started = ray_init(address)
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def stream(ray, fn, calls: dict, on_done, retries: int = 3, on_error=None) -> None:
    """Run ``fn(*args)`` for every ``key: args`` of ``calls`` as a one-CPU Ray task and call
    ``on_done(key, result)`` in the driver as each one returns, in the order they finish.

    A task lost with its worker or node is rerun up to ``retries`` times by Ray. A task that
    raises, or is lost more often, goes to ``on_error(key, error)``; without ``on_error`` the
    error is raised after the tasks still running are cancelled."""
    task = ray.remote(num_cpus=1, max_retries=retries)(_in_worker)
    cache = _cache_folder()
    pending = {task.remote(fn, cache, *args): key for key, args in calls.items()}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                key = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - a task's error, or its node lost
                    if on_error is None:
                        raise ValueError(
                            f"cell {key}: failed on the Ray cluster "
                            f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
                        ) from None
                    on_error(key, e)
                    continue
                on_done(key, result)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _cache_folder() -> str | None:
    """The driver's XLA cache folder, for its tasks to use too (None: the cache is off)."""
    import os
    import sys

    if "jax" in sys.modules:
        import jax

        return jax.config.jax_compilation_cache_dir or None
    return os.environ.get("JAX_COMPILATION_CACHE_DIR") or None


def _in_worker(fn, cache: str | None, *args):
    """``fn(*args)`` in a Ray worker, keeping compiled programs in the driver's cache folder:
    a worker is a fresh process, and without it every task compiles its programs again."""
    if cache is not None:
        from pathlib import Path

        import jax

        try:
            Path(cache).mkdir(parents=True, exist_ok=True)
        except OSError:
            cache = None  # a node that cannot write there only compiles
        if cache is not None and jax.config.jax_compilation_cache_dir != cache:
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return fn(*args)
