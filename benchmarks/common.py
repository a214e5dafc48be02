"""What the benchmark scripts share: Markdown tables and sections of ``BENCHMARKS.md``, the
machine and versions lines, 95 % intervals, timing, matmul rates and one batched gridnav run.

The scripts import it as a sibling (``from common import ...``); heavy imports (JAX, gridnav,
SciPy) happen inside the functions, so a script pays only for what it uses.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------------------------
# Fresh processes
# ---------------------------------------------------------------------------------------------


def checkout_env(first=None, **extra) -> dict:
    """The environment of a fresh process that imports this checkout's gridnav: ``os.environ``
    with ``extra`` set and ``PYTHONPATH`` led by ``first`` (a folder of other packages, or
    None), then this checkout's ``src``, then what it held before."""
    env = {**os.environ, **extra}
    paths = (first, str(_HERE.parent / "src"), env.get("PYTHONPATH"))
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in paths if p)
    return env


def run_fresh(command: list[str], env: dict, what: str):
    """``command`` as a fresh process (output captured, as text); one line naming ``what``, the
    exit status and the process's last words (``SystemExit``) where it fails."""
    import subprocess

    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        last = done.stderr.strip().splitlines()[-1:] or ["no message"]
        raise SystemExit(f"{what}: exit {done.returncode} ({last[0]})")
    return done


# ---------------------------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------------------------


def md_table(headers: list[str], rows: list[list]) -> str:
    """A GitHub Markdown table; numeric columns right-aligned."""
    cells = [[str(c) for c in row] for row in rows]
    numeric = [
        all(_looks_numeric(r[i]) for r in cells) if cells else False for i in range(len(headers))
    ]
    lines = ["| " + " | ".join(headers) + " |"]
    lines.append("| " + " | ".join("---:" if n else "---" for n in numeric) + " |")
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines)


def _looks_numeric(text: str) -> bool:
    head = text.split(" ")[0].replace(",", "").lstrip("x").rstrip("x%")
    try:
        float(head)
    except ValueError:
        return text in ("-", "n/a")
    return True


def update_section(path, name: str, body: str, title: str = "# gridnav benchmarks") -> Path:
    """Replace (or append) the block between ``<!-- begin NAME -->`` and ``<!-- end NAME -->``.

    Other blocks of the file are kept, so each benchmark script owns its own section and the
    scripts can be rerun in any order. The file is written atomically.
    """
    path = Path(path)
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    block = f"{begin}\n{body.strip()}\n{end}"
    text = path.read_text() if path.exists() else f"{title}\n\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + block + tail
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------------------------------------
# Machine, versions, world
# ---------------------------------------------------------------------------------------------


def load_average() -> str:
    """The 1-, 5- and 15-minute load averages, or '-' where the OS has none."""
    if not hasattr(os, "getloadavg"):
        return "-"
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def machine_line() -> str:
    """CPU model, core count, load average, OS and the date (UTC)."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = load_average()
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"{model}, {os.cpu_count()} cores, load average {load} at the end of the run; "
        f"{platform.system()} {platform.release()}; {date}"
    )


def world_line() -> str:
    """The default ``WorldConfig`` with the paper map's time limit, as one line."""
    from dataclasses import fields

    from gridnav.world.env import WorldConfig
    from gridnav.world.maps import paper_map

    w, m = WorldConfig(), paper_map()
    limit = w.max_steps or 2 * m.width * m.height
    items = [f"{f.name}={getattr(w, f.name)}" for f in fields(w) if f.name != "max_steps"]
    return "WorldConfig(" + ", ".join(items) + f"), time limit {limit} steps"


def git_commit() -> str:
    """Which gridnav source ran: the repository's HEAD (with a note if src/ has local changes),
    or, for a copy elsewhere, the commit named in its ``COMMIT`` file (or the copy's path)."""
    import subprocess

    import gridnav

    src = Path(gridnav.__file__).resolve().parents[1]
    root = _HERE.parent
    if src != (root / "src").resolve():
        stamp = src / "COMMIT"
        return stamp.read_text().strip()[:12] if stamp.exists() else f"copy at {src}"

    def git(*cmd):
        return subprocess.run(["git", *cmd], cwd=root, capture_output=True, text=True).stdout

    try:
        head = git("rev-parse", "--short", "HEAD").strip()
        dirty = git("status", "--porcelain", "--", "src").strip()
    except OSError:
        return ""
    return f"{head} + local changes in src" if head and dirty else head


def versions_line(extra: tuple[str, ...] = ()) -> str:
    """Python and the versions of the packages a benchmark used."""
    from importlib import metadata

    names = ("gridnav", "jax", "jaxlib", "optax", "numpy", "gymnasium", *extra)
    parts = [f"Python {platform.python_version()}"]
    commit = git_commit()
    if commit:
        parts.insert(0, f"gridnav commit {commit}")
    for name in names:
        try:
            parts.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{name} (not installed)")
    return ", ".join(parts)


# ---------------------------------------------------------------------------------------------
# Intervals
# ---------------------------------------------------------------------------------------------


def t_interval(values) -> tuple[float, float, float]:
    """Mean and its 95 % Student-t interval; a single value gives a zero-width interval."""
    from scipy.stats import t

    a = np.asarray(values, dtype=np.float64)
    a = a[~np.isnan(a)]
    if a.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(a.mean())
    if a.size == 1 or np.all(a == a[0]):
        return mean, mean, mean
    half = float(t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return mean, mean - half, mean + half


def wilson_interval(successes: int, n: int) -> tuple[float, float, float]:
    """Success rate and its 95 % Wilson score interval (sound for 0 % and 100 % too)."""
    if n == 0:
        return math.nan, math.nan, math.nan
    z = 1.959963984540054
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


def fmt_mean_ci(values, digits: int = 1, floor: float | None = 0.0) -> str:
    """``mean [lo, hi]``; a single value has no interval and says so. The interval is clipped at
    ``floor`` (counts and lengths cannot be negative; a t-interval on 3 values can be)."""
    a = np.asarray(values, dtype=np.float64)
    a = a[~np.isnan(a)]
    mean, lo, hi = t_interval(a)
    if floor is not None and not math.isnan(lo):
        lo = max(lo, floor)
    if math.isnan(mean):
        return "-"
    if a.size == 1:
        return f"{mean:.{digits}f} (n = 1)"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fmt_rate_ci(flags) -> str:
    """``rate% [lo, hi]`` with the Wilson interval, in whole percent."""
    flags = np.asarray(flags, dtype=bool)
    p, lo, hi = wilson_interval(int(flags.sum()), flags.size)
    return f"{100 * p:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


# ---------------------------------------------------------------------------------------------
# Timing and the machine's matmul rates
# ---------------------------------------------------------------------------------------------


def median_seconds(call, repeats: int, inner: int = 1, finish=None) -> float:
    """Median over ``repeats`` of the seconds per ``call()``, each repeat timing ``inner`` calls
    (and ``finish`` on the last result, e.g. ``jax.block_until_ready``, inside the timing)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            out = call()
        if finish is not None:
            finish(out)
        times.append((time.perf_counter() - start) / inner)
    return statistics.median(times)


def matmul_gflops(n: int, repeats: int = 5) -> float:
    """Median float32 GFLOP/s of an n x n matmul with NumPy."""
    a = np.random.default_rng(0).standard_normal((n, n)).astype(np.float32)
    b = a.T.copy()
    a @ b
    return 2 * n**3 / median_seconds(lambda: a @ b, repeats) / 1e9


def batched_matmul_gflops(batch: int, m: int, k: int, n: int, repeats: int = 20) -> float:
    """Median float32 GFLOP/s of ``batch`` independent (m x k) @ (k x n) products in NumPy."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((batch, m, k)).astype(np.float32)
    b = rng.standard_normal((batch, k, n)).astype(np.float32)
    np.matmul(a, b)
    seconds = median_seconds(lambda: np.matmul(a, b), repeats, inner=10)
    return 2 * batch * m * k * n / seconds / 1e9


def jax_batched_matmul_gflops(batch: int, m: int, k: int, n: int, repeats: int = 20) -> float:
    """The same through ``jax.jit`` (XLA on the CPU, as gridnav's learners run)."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.key(0), (batch, m, k), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (batch, k, n), jnp.float32)
    f = jax.jit(jnp.matmul)
    jax.block_until_ready(f(a, b))
    seconds = median_seconds(lambda: f(a, b), repeats, inner=10, finish=jax.block_until_ready)
    return 2 * batch * m * k * n / seconds / 1e9


def jax_chained_matmul_gflops(batch: int, m: int, k: int, loops: int = 200, repeats: int = 5):
    """Median float32 GFLOP/s of ``batch`` independent (m x k) @ (k x k) products, ``loops`` of
    them in a row inside one ``jax.jit`` (each on the last one's result, so none is hoisted):
    the rate a learner's compiled loop can get at that shape, without a call's dispatch."""
    import jax
    import jax.numpy as jnp

    x = jax.random.normal(jax.random.key(0), (batch, m, k), jnp.float32)
    w = jax.random.normal(jax.random.key(1), (batch, k, k), jnp.float32) / k**0.5  # norms ~ kept

    @jax.jit
    def chain(x):
        return jax.lax.fori_loop(0, loops, lambda _, y: jnp.matmul(y, w), x)

    jax.block_until_ready(chain(x))
    seconds = median_seconds(lambda: chain(x), repeats, finish=jax.block_until_ready)
    return 2 * batch * m * k * k * loops / seconds / 1e9


def layer_shape(config, experiments: int):
    """(N, minibatch rows, width) of a learner's hidden-layer product in its update, the widest
    layer; None for a learner without a network."""
    if not getattr(config, "hidden", None):
        return None
    if hasattr(config, "batch_size"):  # DQN: one replay minibatch per update
        rows = config.batch_size
    else:  # PPO: the rollout split into minibatches
        rows = config.n_steps // config.minibatches
    return experiments, rows, max(config.hidden)


@contextlib.contextmanager
def xla_cache(folder=None):
    """JAX's persistent XLA cache in ``folder`` (None: off) inside the block, and as it was after.
    JAX decides once per process whether it uses the cache and where, so a setting changed later
    is ignored until ``reset_cache``: it is called on the way in and on the way out."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    settings = {
        "jax_enable_compilation_cache": folder is not None,
        "jax_persistent_cache_min_compile_time_secs": 0.0,
    }
    if folder is not None:
        settings["jax_compilation_cache_dir"] = folder
    before = {name: getattr(jax.config, name) for name in settings}
    for name, value in settings.items():
        jax.config.update(name, value)
    compilation_cache.reset_cache()
    try:
        yield
    finally:
        for name, value in before.items():
            jax.config.update(name, value)
        compilation_cache.reset_cache()


# ---------------------------------------------------------------------------------------------
# gridnav and the command line
# ---------------------------------------------------------------------------------------------


def default_learner(algo: str, grid_map):
    """``(learner, env_params)``: the learner's default config on ``grid_map`` in the default
    ``WorldConfig``, as a study builds them."""
    from gridnav.agents.registry import learner_classes
    from gridnav.world.env import GridNavEnv, WorldConfig

    env = GridNavEnv.for_map(grid_map)
    cls, cfg = learner_classes(algo)
    config = cfg()
    # As in a study: the shaping's gamma is the learner's own discount.
    params = env.make_params(grid_map, WorldConfig(), discount=getattr(config, "gamma", None))
    return cls(env, config), params


def train_gridnav(algo: str, grid_map, experiments: int, episodes: int, seed: int = 0):
    """One batched gridnav run with the learner's default config and the default ``WorldConfig``:
    ``runner.train``'s ``TrainResult`` (experiment i keyed ``fold_in(key(seed), i)``)."""
    from gridnav.experiments import runner

    learner, params = default_learner(algo, grid_map)
    return runner.train(learner, params, experiments, episodes, seed)


def differing_leaves(a, b) -> list[tuple[str, float]]:
    """(path, largest |a - b|) of every leaf where two pytrees of arrays differ in any bit (PRNG
    keys by their raw words)."""
    import jax
    import numpy as np

    def words(x):
        return jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x

    out = []
    flat_a = jax.tree_util.tree_flatten_with_path(a)[0]
    for (path, x), y in zip(flat_a, jax.tree.leaves(b), strict=True):
        x, y = np.asarray(words(x)), np.asarray(words(y))
        if not np.array_equal(x, y):
            diff = np.abs(x.astype(np.float64) - y.astype(np.float64))
            out.append((jax.tree_util.keystr(path), float(np.nanmax(diff))))
    return out


def same_leaves(a, b) -> bool:
    """Whether two pytrees hold equal arrays, bit for bit (PRNG keys by their raw words)."""
    return not differing_leaves(a, b)


def require_positive(parser, args, names) -> None:
    """``parser.error`` for the first of ``names`` (attributes of ``args``) below 1."""
    for name in names:
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}: got {getattr(args, name)}, allowed >= 1")
