"""gridnav against Stable-Baselines3 on gridnav's own Gymnasium env: speed and quality side by side.

    python benchmarks/vs_sb3.py [--k 3] [--episodes 500] [--experiments 100] [--out BENCHMARKS.md]

In one run: SB3 DQN and PPO, once with SB3's defaults and once with gridnav's defaults translated
to SB3 parameters, K experiments each (seeds 0..K-1, one at a time, device cpu, stopped after M
episodes by ``StopTrainingOnMaxEpisodes``); then gridnav's batched DQN and PPO for the same K
experiments and for N. Per experiment it records wall time, env steps, training collisions and
the greedy policy's success and path length, and it writes a section of ``--out`` (other
sections of that file are kept) with seconds per experiment, the gridnav/SB3 time ratios, the
quality numbers with 95 % intervals, the translation table and the FLOP limit of gridnav's runs.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from train_speed import matmul_gflops  # noqa: E402  (the sibling benchmark)

ALGOS = ("dqn", "ppo")
VARIANTS = ("default", "gridnav")
VARIANT_LABELS = {"default": "SB3 defaults", "gridnav": "gridnav's defaults in SB3"}
EVAL_SEED_OFFSET = 1_000_003


# ---------------------------------------------------------------------------------------------
# Markdown plumbing (shared with scaling.py)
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
    flags = np.asarray(flags, dtype=bool)
    p, lo, hi = wilson_interval(int(flags.sum()), flags.size)
    return f"{100 * p:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


# ---------------------------------------------------------------------------------------------
# One experiment's record (both sides)
# ---------------------------------------------------------------------------------------------


@dataclass
class Experiment:
    """What one experiment produced, whoever trained it."""

    seconds: float
    """Wall time of training (SB3: model construction and learn; gridnav: share of the batch)."""
    env_steps: int
    episodes: int
    collisions: int
    """Blocked moves during training, summed over its episodes."""
    greedy_success: bool
    greedy_length: float
    """Moves of the greedy path to the goal; NaN where it does not arrive."""


@dataclass
class Batch:
    """K (or N) experiments of one method."""

    method: str
    experiments: list[Experiment]
    total_s: float
    """Wall time of the whole batch (gridnav: compile + run; SB3: the sum of its runs)."""
    compile_s: float = 0.0
    run_s: float = 0.0
    flops_per_experiment: float = 0.0
    capped: int = 0
    """Experiments stopped by --max-steps before their M episodes."""

    @property
    def n(self) -> int:
        return len(self.experiments)

    @property
    def seconds_per_experiment(self) -> float:
        return self.total_s / self.n

    def column(self, name: str) -> np.ndarray:
        return np.array([getattr(e, name) for e in self.experiments], dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Stable-Baselines3
# ---------------------------------------------------------------------------------------------


def linear_lr_with_floor(lr: float, final_fraction: float, decay_steps: int, total_steps: int):
    """SB3 schedule (of progress_remaining) for gridnav's DQN lr: linear to lr * final_fraction
    over ``decay_steps`` env steps, constant after; exact because SB3 counts progress in env steps
    of ``total_steps``."""

    def schedule(progress_remaining: float) -> float:
        step = (1.0 - progress_remaining) * total_steps
        frac = min(step / decay_steps, 1.0)
        return lr * (1.0 - (1.0 - final_fraction) * frac)

    return schedule


def sb3_settings(algo: str, variant: str, total_steps: int) -> tuple[dict, list[list[str]]]:
    """Keyword arguments for the SB3 class and the translation table rows
    ``[gridnav field, gridnav value, SB3 parameter, SB3 default, used]``."""
    import torch

    from gridnav.agents.registry import learner_classes

    _, config_cls = learner_classes(algo)
    c = config_cls()
    rows: list[list[str]] = []

    def put(field, value, param, default, used):
        rows.append([field, str(value), param, str(default), str(used)])

    if algo == "dqn":
        eps_fraction = c.eps_decay_steps / total_steps
        put("lr", c.lr, "learning_rate", 1e-4, c.lr)
        put(
            "lr_final_fraction, lr_decay_steps",
            f"{c.lr_final_fraction}, {c.lr_decay_steps}",
            "learning_rate (schedule)",
            "constant",
            f"linear to {c.lr * c.lr_final_fraction:g} over {c.lr_decay_steps} steps",
        )
        put("gamma", c.gamma, "gamma", 0.99, c.gamma)
        put("buffer_size", c.buffer_size, "buffer_size", 1_000_000, c.buffer_size)
        put("batch_size", c.batch_size, "batch_size", 32, c.batch_size)
        put("train_freq", c.train_freq, "train_freq (gradient_steps=1)", 4, c.train_freq)
        put("learning_starts", c.learning_starts, "learning_starts", 100, c.learning_starts)
        put("target_update", c.target_update, "target_update_interval (tau=1)", 10_000,
            c.target_update)  # fmt: skip
        put(
            "eps_start, eps_end, eps_decay_steps",
            f"{c.eps_start}, {c.eps_end}, {c.eps_decay_steps}",
            "exploration_initial_eps, _final_eps, _fraction",
            "1.0, 0.05, 0.1",
            f"{c.eps_start}, {c.eps_end}, {eps_fraction:.4f} (= {c.eps_decay_steps} / "
            f"{total_steps} total_timesteps)",
        )
        put("max_grad_norm", c.max_grad_norm, "max_grad_norm", 10, c.max_grad_norm)
        put("hidden", c.hidden, "policy_kwargs net_arch (ReLU)", "[64, 64] ReLU", list(c.hidden))
        put("q_init", c.q_init, "-", "0 (torch init)", "not translated (no SB3 setting)")
        put("loss", c.loss, "-", "Huber (smooth L1)", "not translated (SB3 fixes Huber)")
        put("weight init", "He normal", "-", "torch default", "not translated")
        kwargs = {}
        if variant == "gridnav":
            kwargs = {
                "learning_rate": linear_lr_with_floor(
                    c.lr, c.lr_final_fraction, c.lr_decay_steps, total_steps
                ),
                "gamma": c.gamma,
                "buffer_size": c.buffer_size,
                "batch_size": c.batch_size,
                "train_freq": c.train_freq,
                "gradient_steps": 1,
                "learning_starts": c.learning_starts,
                "target_update_interval": c.target_update,
                "tau": 1.0,
                "exploration_initial_eps": c.eps_start,
                "exploration_final_eps": c.eps_end,
                "exploration_fraction": eps_fraction,
                "max_grad_norm": c.max_grad_norm,
                "policy_kwargs": {"net_arch": list(c.hidden), "activation_fn": torch.nn.ReLU},
            }
        return kwargs, rows

    batch = c.n_steps // c.minibatches
    put("lr", c.lr, "learning_rate", 3e-4, c.lr)
    put("gamma", c.gamma, "gamma", 0.99, c.gamma)
    put("gae_lambda", c.gae_lambda, "gae_lambda", 0.95, c.gae_lambda)
    put("n_steps", c.n_steps, "n_steps", 2048, c.n_steps)
    put("epochs", c.epochs, "n_epochs", 10, c.epochs)
    put("minibatches", c.minibatches, "batch_size (= n_steps / minibatches)", 64, batch)
    put("clip_eps", c.clip_eps, "clip_range", 0.2, c.clip_eps)
    put("ent_coef", c.ent_coef, "ent_coef", 0.0, c.ent_coef)
    put(
        "vf_coef",
        c.vf_coef,
        "vf_coef",
        0.5,
        f"{c.vf_coef / 2:g} (gridnav weighs (V-R)^2 / 2, SB3 (V-R)^2)",
    )
    put("max_grad_norm", c.max_grad_norm, "max_grad_norm", 0.5, c.max_grad_norm)
    put("normalize_advantages", c.normalize_advantages, "normalize_advantage", True,
        c.normalize_advantages)  # fmt: skip
    put(
        "hidden",
        c.hidden,
        "policy_kwargs net_arch pi/vf, activation_fn",
        "pi [64, 64], vf [64, 64], Tanh",
        f"pi {list(c.hidden)}, vf {list(c.hidden)}, ReLU",
    )
    put("weight init", "He normal, actor head x0.01", "ortho_init", True, "not translated")
    kwargs = {}
    if variant == "gridnav":
        kwargs = {
            "learning_rate": c.lr,
            "gamma": c.gamma,
            "gae_lambda": c.gae_lambda,
            "n_steps": c.n_steps,
            "n_epochs": c.epochs,
            "batch_size": batch,
            "clip_range": c.clip_eps,
            "ent_coef": c.ent_coef,
            "vf_coef": c.vf_coef / 2,
            "max_grad_norm": c.max_grad_norm,
            "normalize_advantage": c.normalize_advantages,
            "policy_kwargs": {
                "net_arch": {"pi": list(c.hidden), "vf": list(c.hidden)},
                "activation_fn": torch.nn.ReLU,
            },
        }
    return kwargs, rows


def make_counter(max_steps: int | None):
    """A callback counting collisions, episodes and successes; it stops at ``max_steps``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Counter(BaseCallback):
        def __init__(self):
            super().__init__()
            self.collisions = 0
            self.episodes = 0
            self.successes = 0
            self.capped = False

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                self.collisions += int(info["collided"])
                if done:
                    self.episodes += 1
                    self.successes += int(info["reached_goal"])
            if max_steps is not None and self.num_timesteps >= max_steps:
                self.capped = True
                return False
            return True

    return Counter()


def sb3_greedy(model, env, seed: int) -> tuple[bool, float]:
    """Deterministic rollout from reset for at most the env's time limit: (arrived, moves)."""
    obs, _ = env.reset(seed=seed)
    limit = int(env.params.max_steps)
    for t in range(1, limit + 1):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(int(action))
        if info["reached_goal"]:
            return True, float(t)
        if terminated or truncated:
            break
    return False, math.nan


def run_sb3(algo: str, variant: str, seed: int, episodes: int, max_steps: int | None) -> tuple:
    """One SB3 experiment: (Experiment, capped)."""
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.callbacks import CallbackList, StopTrainingOnMaxEpisodes

    from gridnav.world.gym_env import GridNavGymEnv

    env = GridNavGymEnv(map="paper")
    # total_timesteps is the hard bound (every episode ends by the time limit), so the episode
    # callback is what stops; SB3's fraction-based schedules are relative to it.
    total = episodes * int(env.params.max_steps)
    kwargs, _ = sb3_settings(algo, variant, total)
    cls = DQN if algo == "dqn" else PPO
    start = time.perf_counter()
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    counter = make_counter(max_steps)
    stop = StopTrainingOnMaxEpisodes(max_episodes=episodes)
    model.learn(total_timesteps=total, callback=CallbackList([stop, counter]))
    seconds = time.perf_counter() - start
    success, length = sb3_greedy(model, GridNavGymEnv(map="paper"), EVAL_SEED_OFFSET + seed)
    record = Experiment(
        seconds=seconds,
        env_steps=int(model.num_timesteps),
        episodes=counter.episodes,
        collisions=counter.collisions,
        greedy_success=success,
        greedy_length=length,
    )
    return record, counter.capped


def sb3_batch(algo, variant, k, episodes, max_steps, log) -> Batch:
    records, capped = [], 0
    for seed in range(k):
        record, was_capped = run_sb3(algo, variant, seed, episodes, max_steps)
        records.append(record)
        capped += int(was_capped)
        log(
            f"  sb3 {algo} {variant} seed {seed}: {record.seconds:.1f} s, "
            f"{record.env_steps} steps, {record.episodes} episodes, "
            f"{record.collisions} collisions, greedy "
            f"{'ok' if record.greedy_success else 'fails'}"
        )
    return Batch(
        method=f"SB3 {algo.upper()} ({VARIANT_LABELS[variant]})",
        experiments=records,
        total_s=sum(r.seconds for r in records),
        capped=capped,
    )


# ---------------------------------------------------------------------------------------------
# gridnav
# ---------------------------------------------------------------------------------------------


def gridnav_batch(algo: str, experiments: int, episodes: int, seed: int = 0) -> Batch:
    """gridnav's batched run of ``experiments`` (experiment i has key fold_in(key(seed), i))."""
    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.maps import paper_map

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, WorldConfig())
    cls, cfg = learner_classes(algo)
    r = runner.train(cls(env, cfg()), params, experiments, episodes, seed)
    total = r.compile_s + r.run_s
    records = [
        Experiment(
            seconds=total / experiments,
            env_steps=int(r.env_steps[i]),
            episodes=int(r.lengths.shape[1]),
            collisions=int(r.collisions[i].sum()),
            greedy_success=bool(r.eval_success[i]),
            greedy_length=float(len(r.paths[i]) - 1) if r.eval_success[i] else math.nan,
        )
        for i in range(experiments)
    ]
    return Batch(
        method=f"gridnav {algo.upper()}",
        experiments=records,
        total_s=total,
        compile_s=r.compile_s,
        run_s=r.run_s,
        flops_per_experiment=r.flops_per_experiment,
    )


# ---------------------------------------------------------------------------------------------
# The machine's matmul rates
# ---------------------------------------------------------------------------------------------


def batched_matmul_gflops(batch: int, m: int, k: int, n: int, repeats: int = 20) -> float:
    """Median float32 GFLOP/s of ``batch`` independent (m x k) @ (k x n) products in NumPy."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((batch, m, k)).astype(np.float32)
    b = rng.standard_normal((batch, k, n)).astype(np.float32)
    np.matmul(a, b)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(10):
            np.matmul(a, b)
        times.append((time.perf_counter() - t) / 10)
    return 2 * batch * m * k * n / statistics.median(times) / 1e9


def jax_batched_matmul_gflops(batch: int, m: int, k: int, n: int, repeats: int = 20) -> float:
    """The same through ``jax.jit`` (XLA on the CPU, as gridnav's learners run)."""
    import jax
    import jax.numpy as jnp

    a = jax.random.normal(jax.random.key(0), (batch, m, k), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (batch, k, n), jnp.float32)
    f = jax.jit(jnp.matmul)
    jax.block_until_ready(f(a, b))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(10):
            out = f(a, b)
        jax.block_until_ready(out)
        times.append((time.perf_counter() - t) / 10)
    return 2 * batch * m * k * n / statistics.median(times) / 1e9


def matmul_rates(experiments: int, repeats: int) -> dict[str, float]:
    """GFLOP/s at 1024^2 and at the learners' per-update shapes batched over experiments."""
    from gridnav.agents.dqn import DQNConfig
    from gridnav.agents.ppo import PPOConfig

    dqn, ppo = DQNConfig(), PPOConfig()
    b, h = dqn.batch_size, dqn.hidden[-1]
    pb, ph = ppo.n_steps // ppo.minibatches, ppo.hidden[-1]
    return {
        "numpy 1024x1024": matmul_gflops(1024, repeats),
        f"numpy {experiments} x ({b}x{h} @ {h}x{h}) [DQN hidden layer]": batched_matmul_gflops(
            experiments, b, h, h, repeats
        ),
        f"numpy {experiments} x ({pb}x{ph} @ {ph}x{ph}) [PPO hidden layer]": (
            batched_matmul_gflops(experiments, pb, ph, ph, repeats)
        ),
        f"jax.jit {experiments} x ({b}x{h} @ {h}x{h})": jax_batched_matmul_gflops(
            experiments, b, h, h, repeats
        ),
        f"jax.jit {experiments} x ({pb}x{ph} @ {ph}x{ph})": jax_batched_matmul_gflops(
            experiments, pb, ph, ph, repeats
        ),
    }


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def _s(x: float) -> str:
    return f"{x:.3f}" if x < 1 else f"{x:.2f}" if x < 100 else f"{x:.0f}"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3g}" if b > 0 else "-"


def _speedup(slow: float, fast: float) -> str:
    if fast <= 0:
        return "-"
    x = slow / fast
    return f"{x:.1f}x" if x < 10 else f"{x:.0f}x"


def quality_row(batch: Batch, label: str) -> list:
    return [
        label,
        batch.n,
        _s(batch.seconds_per_experiment),
        f"{batch.column('env_steps').mean():,.0f}",
        fmt_mean_ci(batch.column("collisions"), 0),
        fmt_rate_ci(batch.column("greedy_success")),
        fmt_mean_ci(batch.column("greedy_length")),
    ]


def build_report(res: dict, args) -> str:
    k, n, m = args.k, args.experiments, args.episodes
    from gridnav.world.maps import paper_map

    optimal = paper_map().optimal_length
    out = [
        "## gridnav vs Stable-Baselines3 on the paper map",
        "",
        f"Generated by `python benchmarks/vs_sb3.py --k {k} --episodes {m} --experiments {n}"
        + (f" --max-steps {args.max_steps}" if args.max_steps else "")
        + "`.",
        "",
        f"- Machine: {machine_line()} ({res['load_start']} at the start). The machine is "
        "shared with other work, so wall times carry noise (a load above 2 means other jobs "
        "shared the 2 cores during the run).",
        f"- Versions: {versions_line(('stable-baselines3', 'torch'))}.",
        f"- Protocol: {m} episodes per experiment on `GridNavGymEnv(map='paper')` (SB3) and on the "
        f"same world through gridnav's JAX core (gridnav); default world `{world_line()}`.",
        f"- SB3: experiments one after another in one process, seeds 0..{k - 1}, `device='cpu'`, "
        f"`torch.set_num_threads({args.torch_threads})`, one env (SB3 wraps it in `DummyVecEnv` "
        f"and `Monitor`), `total_timesteps = {m} x 200` (an upper bound: SB3's exploration "
        "fraction and its progress-based schedules are relative to it) and "
        f"`StopTrainingOnMaxEpisodes({m})`"
        + (
            f"; capped at {args.max_steps} env steps per experiment (a capped run has fewer than "
            f"{m} episodes; count below)"
            if args.max_steps
            else ""
        )
        + ". Wall time is model construction plus `learn`; collisions are counted by a "
        "callback from `info['collided']`.",
        f"- gridnav: `runner.train(learner, params, N, {m}, seed=0)`, experiment i keyed "
        "`fold_in(key(0), i)`; its wall time is compile + run of the whole batch, divided by N "
        "for seconds per experiment.",
        "- Greedy: after training, one deterministic rollout from reset for at most 200 steps; "
        f"path length in moves over the runs that arrive (the optimum is {optimal}).",
        "- Intervals: 95 %; Student-t for means (collisions, path length; clipped at 0), Wilson "
        f"score for success rates. With K = {k} the SB3 intervals are wide.",
        "",
        "### Speed and quality",
        "",
    ]
    headers = [
        "method",
        "experiments",
        "s / experiment",
        "env steps / exp",
        "training collisions / exp [95% CI]",
        "greedy success [95% CI]",
        "greedy path length [95% CI]",
    ]
    rows = []
    for algo in args.algos:
        for variant in args.variants:
            rows.append(quality_row(res["sb3"][algo][variant], f"SB3 {algo.upper()}, {variant}"))
        rows.append(quality_row(res["gn_k"][algo], f"gridnav {algo.upper()}, N = {k}"))
        if n != k:
            rows.append(quality_row(res["gn_n"][algo], f"gridnav {algo.upper()}, N = {n}"))
    out += [md_table(headers, rows), ""]
    capped = [
        f"{b.method}: {b.capped} of {b.n}"
        for a in args.algos
        for b in res["sb3"][a].values()
        if b.capped
    ]
    if capped:
        out += ["Stopped by --max-steps before their episodes: " + "; ".join(capped) + ".", ""]

    out += [
        "### Time ratios (gridnav / SB3; below 1 means gridnav is faster)",
        "",
        f"Per experiment: gridnav's seconds per experiment (compile included) over SB3's mean. "
        f"Whole protocol ({n} x {m}): gridnav's measured batch of {n} against SB3's mean per "
        f"experiment times {n}, **extrapolated from K = {k}** (SB3 runs experiments one by one).",
        "",
    ]
    headers = [
        "learner",
        "SB3 variant",
        "SB3 s / exp",
        f"gridnav s / exp (N = {k})",
        f"ratio (N = {k})",
        f"gridnav s / exp (N = {n})",
        f"ratio (N = {n})",
        f"SB3 {n} x {m}, extrapolated s",
        f"gridnav {n} x {m}, measured s",
        "protocol ratio",
        "speed-up",
    ]
    rows = []
    for algo in args.algos:
        gk, gn = res["gn_k"][algo], res["gn_n"][algo]
        for variant in args.variants:
            sb = res["sb3"][algo][variant]
            sb_total = sb.seconds_per_experiment * n
            rows.append(
                [
                    algo.upper(),
                    variant,
                    _s(sb.seconds_per_experiment),
                    _s(gk.seconds_per_experiment),
                    _ratio(gk.seconds_per_experiment, sb.seconds_per_experiment),
                    _s(gn.seconds_per_experiment),
                    _ratio(gn.seconds_per_experiment, sb.seconds_per_experiment),
                    _s(sb_total),
                    _s(gn.total_s),
                    _ratio(gn.total_s, sb_total),
                    _speedup(sb_total, gn.total_s),
                ]
            )
    out += [md_table(headers, rows), ""]
    out += [
        f"gridnav's batch of {n}: "
        + "; ".join(
            f"{a.upper()} compile {g.compile_s:.1f} s + run {g.run_s:.1f} s"
            for a, g in res["gn_n"].items()
        )
        + f". SB3's time per env step includes the Gymnasium adapter's own step "
        f"({res['adapter_us']:.0f} us per step measured here: one jit dispatch and a device_get).",
        "",
    ]

    out += ["### Per experiment (SB3)", ""]
    headers = ["run", "seed", "s", "env steps", "episodes", "collisions", "greedy", "moves"]
    rows = []
    for algo in args.algos:
        for variant in args.variants:
            for seed, e in enumerate(res["sb3"][algo][variant].experiments):
                rows.append(
                    [
                        f"SB3 {algo.upper()}, {variant}",
                        seed,
                        f"{e.seconds:.1f}",
                        e.env_steps,
                        e.episodes,
                        e.collisions,
                        "arrives" if e.greedy_success else "fails",
                        "-" if math.isnan(e.greedy_length) else int(e.greedy_length),
                    ]
                )
    out += [md_table(headers, rows), ""]

    out += [
        "### Settings: gridnav's defaults translated to SB3",
        "",
        "The `default` runs leave every SB3 parameter at its default; the `gridnav` runs set the "
        "last column. Rows marked *not translated* have no SB3 counterpart and keep SB3's "
        "behaviour.",
        "",
    ]
    headers = ["gridnav field", "gridnav value", "SB3 parameter", "SB3 default", "gridnav run uses"]
    for algo in args.algos:
        _, trows = sb3_settings(algo, "gridnav", m * 200)
        out += [f"**{algo.upper()}**", "", md_table(headers, trows), ""]

    rates = res["rates"]
    out += [
        "### The limit: FLOPs against the machine's matmul rate",
        "",
        "FLOPs per experiment are `TrainResult.flops_per_experiment` (counted from the network "
        "shapes and the lockstep iterations run, so the slowest experiment sets them; "
        "backward ~ 2x forward). Matmul rates are float32 medians measured in this run:",
        "",
        md_table(["shape", "GFLOP/s"], [[name, f"{v:.1f}"] for name, v in rates.items()]),
        "",
        "The FLOP-bound time is the batch's FLOPs divided by a rate; the ratio is gridnav's "
        "measured run time (compile excluded) over it. Against the 1024^2 rate it is the gap to "
        "the machine's peak; against the learner's own small batched shape it is the gap to what "
        "matmuls of that size can do here.",
        "",
    ]
    peak = rates["numpy 1024x1024"]
    small = list(rates.values())
    headers = [
        "learner",
        "N",
        "GFLOP / exp",
        "run s",
        "achieved GFLOP/s",
        "bound at 1024^2, s",
        "x bound (1024^2)",
        "bound at own shape (numpy), s",
        "x bound (own shape)",
    ]
    rows = []
    for algo in args.algos:
        g = res["gn_n"][algo]
        flops = g.flops_per_experiment * g.n
        own = small[1] if algo == "dqn" else small[2]
        rows.append(
            [
                algo.upper(),
                g.n,
                f"{g.flops_per_experiment / 1e9:.2f}",
                f"{g.run_s:.1f}",
                f"{flops / g.run_s / 1e9:.2f}" if g.run_s else "-",
                f"{flops / (peak * 1e9):.2f}",
                _ratio(g.run_s, flops / (peak * 1e9)),
                f"{flops / (own * 1e9):.2f}",
                _ratio(g.run_s, flops / (own * 1e9)),
            ]
        )
    out += [md_table(headers, rows), ""]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def adapter_step_us(steps: int = 500) -> float:
    """Microseconds per ``GridNavGymEnv.step`` with random actions (auto-reset by hand)."""
    from gridnav.world.gym_env import GridNavGymEnv

    env = GridNavGymEnv(map="paper")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, env.action_space.n, steps)
    env.step(int(actions[0]))
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - start) / steps * 1e6


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=3, help="SB3 experiments per configuration")
    parser.add_argument("--episodes", type=int, default=500, help="episodes per experiment")
    parser.add_argument("--experiments", type=int, default=100, help="gridnav's full batch N")
    parser.add_argument("--out", default="BENCHMARKS.md", help="Markdown file to update")
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="cap on env steps per SB3 experiment (default: none, M episodes always)",
    )
    parser.add_argument("--torch-threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--algos", default="dqn,ppo", help="comma-separated: dqn, ppo")
    parser.add_argument("--variants", default="default,gridnav", help="default, gridnav")
    parser.add_argument("--matmul-repeats", type=int, default=20)
    args = parser.parse_args(argv)
    for name in ("k", "episodes", "experiments", "torch_threads", "matmul_repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}: got {getattr(args, name)}, allowed >= 1")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps: got {args.max_steps}, allowed an integer >= 1")
    args.algos = [a.strip() for a in args.algos.split(",") if a.strip()]
    args.variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    for a in args.algos:
        if a not in ALGOS:
            parser.error(f"--algos: got {a!r}, allowed " + ", ".join(ALGOS))
    for v in args.variants:
        if v not in VARIANTS:
            parser.error(f"--variants: got {v!r}, allowed " + ", ".join(VARIANTS))
    if not args.algos or not args.variants:
        parser.error("--algos and --variants: allowed at least one name each")
    return args


def main(argv=None) -> dict:
    """Run the comparison, print the report and write it into ``--out``; returns the results."""
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.torch_threads)

    def log(msg):
        print(msg, flush=True)

    t0 = time.perf_counter()
    res = {"sb3": {}, "gn_k": {}, "gn_n": {}, "load_start": load_average()}
    res["adapter_us"] = adapter_step_us()
    for algo in args.algos:
        res["sb3"][algo] = {}
        for variant in args.variants:
            log(f"SB3 {algo} ({VARIANT_LABELS[variant]}), {args.k} x {args.episodes}")
            res["sb3"][algo][variant] = sb3_batch(
                algo, variant, args.k, args.episodes, args.max_steps, log
            )
    for algo in args.algos:
        log(f"gridnav {algo}, N = {args.k} x {args.episodes}")
        res["gn_k"][algo] = gridnav_batch(algo, args.k, args.episodes)
        if args.experiments == args.k:
            res["gn_n"][algo] = res["gn_k"][algo]
        else:
            log(f"gridnav {algo}, N = {args.experiments} x {args.episodes}")
            res["gn_n"][algo] = gridnav_batch(algo, args.experiments, args.episodes)
    res["rates"] = matmul_rates(args.experiments, args.matmul_repeats)
    report = build_report(res, args)
    report += f"\nWhole benchmark: {time.perf_counter() - t0:.0f} s.\n"
    print(report)
    update_section(args.out, "vs_sb3", report)
    log(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
