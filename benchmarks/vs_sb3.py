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
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the sibling module the benchmarks share)
    batched_matmul_gflops,
    fmt_mean_ci,
    fmt_rate_ci,
    jax_batched_matmul_gflops,
    load_average,
    machine_line,
    matmul_gflops,
    md_table,
    require_positive,
    train_gridnav,
    update_section,
    versions_line,
    world_line,
)

ALGOS = ("dqn", "ppo")
VARIANTS = ("default", "gridnav")
VARIANT_LABELS = {"default": "SB3 defaults", "gridnav": "gridnav's defaults in SB3"}
EVAL_SEED_OFFSET = 1_000_003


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
# Stable-Baselines3: gridnav's defaults translated
# ---------------------------------------------------------------------------------------------


def linear_lr_with_floor(
    lr: float,
    final_fraction: float,
    decay_steps: int,
    total_steps: int,
    train_freq: int = 1,
    learning_starts: int = 0,
):
    """SB3 schedule (of progress_remaining) for gridnav's DQN lr, exact per gradient step.

    gridnav's optimizer steps ``optax.linear_schedule(lr, lr * final_fraction,
    max(1, decay_steps // train_freq))`` once per gradient step it takes, the first at count 0.
    SB3 takes a gradient step after every ``train_freq`` env steps once more than
    ``learning_starts`` have passed, and evaluates this schedule at that env step (progress is
    counted in env steps of ``total_steps``); so its g-th gradient step (from 0) stands at env
    step ``first + g * train_freq`` and gets gridnav's rate for gradient step g."""
    first = (learning_starts // train_freq + 1) * train_freq
    span = max(1, decay_steps // train_freq)

    def schedule(progress_remaining: float) -> float:
        step = (1.0 - progress_remaining) * total_steps
        frac = min(max((step - first) / train_freq / span, 0.0), 1.0)
        return lr * (1.0 - (1.0 - final_fraction) * frac)

    return schedule


def dqn_lr_schedule(c, total_steps: int):
    """The SB3 learning-rate schedule that stands for ``DQNConfig`` ``c``'s decay."""
    return linear_lr_with_floor(
        c.lr, c.lr_final_fraction, c.lr_decay_steps, total_steps, c.train_freq, c.learning_starts
    )


def _rows(c, specs) -> list[list[str]]:
    """Translation table rows ``[gridnav field, gridnav value, SB3 parameter, SB3 default, used]``
    from specs: ``(field, param, default)`` for a field of ``c`` that SB3 takes as it is,
    ``(field, param, default, used)`` where the run uses something else, or a whole row."""
    rows = []
    for spec in specs:
        if isinstance(spec, list):
            field, value, param, default, used = spec
        else:
            field, param, default, *other = spec
            value = getattr(c, field)
            used = other[0] if other else value
        rows.append([field, str(value), param, str(default), str(used)])
    return rows


def dqn_rows(c, total_steps: int) -> list[list[str]]:
    """The translation table of ``DQNConfig`` ``c``."""
    eps_fraction = c.eps_decay_steps / total_steps
    decay = f"linear to {c.lr * c.lr_final_fraction:g} over {c.lr_decay_steps} steps"
    eps = (
        f"{c.eps_start}, {c.eps_end}, {eps_fraction:.4f} (= {c.eps_decay_steps} / "
        f"{total_steps} total_timesteps)"
    )
    specs = [
        ("lr", "learning_rate", 1e-4),
        [
            "lr_final_fraction, lr_decay_steps",
            f"{c.lr_final_fraction}, {c.lr_decay_steps}",
            "learning_rate (schedule)",
            "constant",
            decay,
        ],
        ("gamma", "gamma", 0.99),
        ("buffer_size", "buffer_size", 1_000_000),
        ("batch_size", "batch_size", 32),
        ("train_freq", "train_freq (gradient_steps=1)", 4),
        ("learning_starts", "learning_starts", 100),
        ("target_update", "target_update_interval (tau=1)", 10_000),
        [
            "eps_start, eps_end, eps_decay_steps",
            f"{c.eps_start}, {c.eps_end}, {c.eps_decay_steps}",
            "exploration_initial_eps, _final_eps, _fraction",
            "1.0, 0.05, 0.1",
            eps,
        ],
        ("max_grad_norm", "max_grad_norm", 10),
        ("hidden", "policy_kwargs net_arch (ReLU)", "[64, 64] ReLU", list(c.hidden)),
        ("q_init", "-", "0 (torch init)", "not translated (no SB3 setting)"),
        ("loss", "-", "Huber (smooth L1)", "not translated (SB3 fixes Huber)"),
        ("init", "-", "torch (nn.Linear's uniform draw)", "not translated (SB3 fixes torch's)"),
        ("bump_escape", "-", "-", "not translated (SB3 has no such rule)"),
    ]
    return _rows(c, specs)


def dqn_kwargs(c, total_steps: int, activation) -> dict:
    """SB3 ``DQN`` keyword arguments for ``DQNConfig`` ``c``."""
    for name in ("eps_decay_fraction", "lr_decay_fraction"):
        if getattr(c, name) > 0:  # SB3's schedules run over total_timesteps, not episodes
            raise ValueError(
                f"{name}: got {getattr(c, name)}, allowed only 0 here (SB3 has no schedule "
                "counted in episodes; use the env-step schedules)"
            )
    return {
        "learning_rate": dqn_lr_schedule(c, total_steps),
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
        "exploration_fraction": c.eps_decay_steps / total_steps,
        "max_grad_norm": c.max_grad_norm,
        "policy_kwargs": {"net_arch": list(c.hidden), "activation_fn": activation},
    }


def ppo_rows(c, total_steps: int) -> list[list[str]]:
    """The translation table of ``PPOConfig`` ``c`` (``total_steps`` is not used)."""
    hidden = list(c.hidden)
    specs = [
        ("lr", "learning_rate", 3e-4),
        ("gamma", "gamma", 0.99),
        ("gae_lambda", "gae_lambda", 0.95),
        ("n_steps", "n_steps", 2048),
        ("epochs", "n_epochs", 10),
        ("minibatches", "batch_size (= n_steps / minibatches)", 64, c.n_steps // c.minibatches),
        ("clip_eps", "clip_range", 0.2),
        ("ent_coef", "ent_coef", 0.0),
        (
            "vf_coef",
            "vf_coef",
            0.5,
            f"{c.vf_coef / 2:g} (gridnav weighs (V-R)^2 / 2, SB3 (V-R)^2)",
        ),
        ("max_grad_norm", "max_grad_norm", 0.5),
        ("normalize_advantages", "normalize_advantage", True),
        (
            "hidden",
            "policy_kwargs net_arch pi/vf, activation_fn",
            "pi [64, 64], vf [64, 64], Tanh",
            f"pi {hidden}, vf {hidden}, ReLU",
        ),
        ["weight init", "He normal, actor head x0.01", "ortho_init", True, "not translated"],
        ("bump_escape", "-", "-", "not translated (SB3 has no such rule)"),
    ]
    return _rows(c, specs)


def ppo_kwargs(c, total_steps: int, activation) -> dict:
    """SB3 ``PPO`` keyword arguments for ``PPOConfig`` ``c`` (``total_steps`` is not used)."""
    return {
        "learning_rate": c.lr,
        "gamma": c.gamma,
        "gae_lambda": c.gae_lambda,
        "n_steps": c.n_steps,
        "n_epochs": c.epochs,
        "batch_size": c.n_steps // c.minibatches,
        "clip_range": c.clip_eps,
        "ent_coef": c.ent_coef,
        "vf_coef": c.vf_coef / 2,
        "max_grad_norm": c.max_grad_norm,
        "normalize_advantage": c.normalize_advantages,
        "policy_kwargs": {
            "net_arch": {"pi": list(c.hidden), "vf": list(c.hidden)},
            "activation_fn": activation,
        },
    }


TRANSLATIONS = {"dqn": (dqn_rows, dqn_kwargs), "ppo": (ppo_rows, ppo_kwargs)}


def _default_config(algo: str):
    from gridnav.agents.registry import learner_classes

    _, config_cls = learner_classes(algo)
    return config_cls()


def sb3_settings(algo: str, variant: str, total_steps: int) -> tuple[dict, list[list[str]]]:
    """Keyword arguments for the SB3 class (none for the ``default`` variant) and the translation
    table rows ``[gridnav field, gridnav value, SB3 parameter, SB3 default, used]``."""
    c = _default_config(algo)
    rows_of, kwargs_of = TRANSLATIONS[algo]
    if variant != "gridnav":
        return {}, rows_of(c, total_steps)
    import torch

    return kwargs_of(c, total_steps, torch.nn.ReLU), rows_of(c, total_steps)


def translation_rows(algo: str, total_steps: int) -> list[list[str]]:
    """The translation table of ``algo``'s default config (what ``sb3_settings`` returns with
    the keyword arguments, without importing torch)."""
    rows_of, _ = TRANSLATIONS[algo]
    return rows_of(_default_config(algo), total_steps)


# ---------------------------------------------------------------------------------------------
# Stable-Baselines3: training
# ---------------------------------------------------------------------------------------------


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

    probe = GridNavGymEnv(map="paper")
    # total_timesteps is the hard bound (every episode ends by the time limit), so the episode
    # callback is what stops; SB3's fraction-based schedules are relative to it.
    total = episodes * int(probe.params.max_steps)
    kwargs, _ = sb3_settings(algo, variant, total)
    # The same world as a gridnav study: shaping potential-based for the learner's own discount
    # (SB3's default gamma is 0.99).
    gamma = float(kwargs.get("gamma", 0.99))
    env = GridNavGymEnv(map="paper", gamma=gamma)
    cls = DQN if algo == "dqn" else PPO
    start = time.perf_counter()
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    counter = make_counter(max_steps)
    stop = StopTrainingOnMaxEpisodes(max_episodes=episodes)
    model.learn(total_timesteps=total, callback=CallbackList([stop, counter]))
    seconds = time.perf_counter() - start
    success, length = sb3_greedy(
        model, GridNavGymEnv(map="paper", gamma=gamma), EVAL_SEED_OFFSET + seed
    )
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
    from gridnav.world.maps import paper_map

    r = train_gridnav(algo, paper_map(), experiments, episodes, seed)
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


def _chosen(args) -> str:
    """The options of the command line that name other learners, variants or section than the
    defaults (so the section says which command made it)."""
    out = ""
    if list(args.algos) != list(ALGOS):
        out += f" --algos {','.join(args.algos)}"
    if list(args.variants) != ["default", "gridnav"]:
        out += f" --variants {','.join(args.variants)}"
    if args.section != "vs_sb3":
        out += f" --section {args.section}"
    return out


def report_intro(res: dict, args) -> list[str]:
    """Title, the command line and the protocol notes."""
    k, n, m = args.k, args.experiments, args.episodes
    from gridnav.world.maps import paper_map

    optimal = paper_map().optimal_length
    title = "## gridnav vs Stable-Baselines3 on the paper map"
    if args.section != "vs_sb3":  # a second block of the file: its own heading
        title += f" ({', '.join(a.upper() for a in args.algos)}, K = {k})"
    return [
        title,
        "",
        f"Generated by `python benchmarks/vs_sb3.py --k {k} --episodes {m} --experiments {n}"
        + (f" --max-steps {args.max_steps}" if args.max_steps else "")
        + _chosen(args)
        + "`.",
        "",
        f"- Machine: {machine_line()} ({res['load_start']} at the start). The machine is "
        "shared with other work, so wall times carry noise (a load above 2 means other jobs "
        "shared the 2 cores during the run).",
        f"- Versions: {versions_line(('stable-baselines3', 'torch'))}.",
        f"- Protocol: {m} episodes per experiment on `GridNavGymEnv(map='paper')` (SB3) and on the "
        f"same world through gridnav's JAX core (gridnav); default world `{world_line()}`.",
        sb3_protocol_note(args),
        f"- gridnav: `runner.train(learner, params, N, {m}, seed=0)`, experiment i keyed "
        "`fold_in(key(0), i)`; its wall time is compile + run of the whole batch, divided by N "
        "for seconds per experiment.",
        "- Greedy: after training, one deterministic rollout from reset for at most 200 steps; "
        f"path length in moves over the runs that arrive (the optimum is {optimal}).",
        "- Intervals: 95 %; Student-t for means (collisions, path length; clipped at 0), Wilson "
        f"score for success rates. With K = {k} the SB3 intervals are wide.",
        "",
    ]


def sb3_protocol_note(args) -> str:
    """The bullet on how the SB3 experiments ran."""
    k, m = args.k, args.episodes
    return (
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
        "callback from `info['collided']`."
    )


QUALITY_HEADERS = [
    "method",
    "experiments",
    "s / experiment",
    "env steps / exp",
    "training collisions / exp [95% CI]",
    "greedy success [95% CI]",
    "greedy path length [95% CI]",
]


def quality_section(res: dict, args) -> list[str]:
    """Speed and quality of every method, and which SB3 runs --max-steps stopped."""
    k, n = args.k, args.experiments
    rows = []
    for algo in args.algos:
        for variant in args.variants:
            rows.append(quality_row(res["sb3"][algo][variant], f"SB3 {algo.upper()}, {variant}"))
        rows.append(quality_row(res["gn_k"][algo], f"gridnav {algo.upper()}, N = {k}"))
        if n != k:
            rows.append(quality_row(res["gn_n"][algo], f"gridnav {algo.upper()}, N = {n}"))
    out = ["### Speed and quality", "", md_table(QUALITY_HEADERS, rows), ""]
    capped = [
        f"{b.method}: {b.capped} of {b.n}"
        for a in args.algos
        for b in res["sb3"][a].values()
        if b.capped
    ]
    if capped:
        out += ["Stopped by --max-steps before their episodes: " + "; ".join(capped) + ".", ""]
    return out


def ratio_rows(res: dict, args) -> list[list]:
    """One row per learner and SB3 variant: seconds per experiment and whole-protocol times."""
    n = args.experiments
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
    return rows


def ratio_section(res: dict, args) -> list[str]:
    """gridnav's time over SB3's, per experiment and for the whole protocol."""
    k, n, m = args.k, args.experiments, args.episodes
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
    batches = "; ".join(
        f"{a.upper()} compile {g.compile_s:.1f} s + run {g.run_s:.1f} s"
        for a, g in res["gn_n"].items()
    )
    return [
        "### Time ratios (gridnav / SB3; below 1 means gridnav is faster)",
        "",
        f"Per experiment: gridnav's seconds per experiment (compile included) over SB3's mean. "
        f"Whole protocol ({n} x {m}): gridnav's measured batch of {n} against SB3's mean per "
        f"experiment times {n}, **extrapolated from K = {k}** (SB3 runs experiments one by one).",
        "",
        md_table(headers, ratio_rows(res, args)),
        "",
        f"gridnav's batch of {n}: {batches}. SB3's time per env step includes the Gymnasium "
        f"adapter's own step ({res['adapter_us']:.0f} us per step measured here: one jit "
        "dispatch and a device_get).",
        "",
    ]


def per_experiment_section(res: dict, args) -> list[str]:
    """Every SB3 experiment on its own row."""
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
    return ["### Per experiment (SB3)", "", md_table(headers, rows), ""]


def settings_section(args) -> list[str]:
    """The translation tables of the learners that ran."""
    out = [
        "### Settings: gridnav's defaults translated to SB3",
        "",
        "The `default` runs leave every SB3 parameter at its default; the `gridnav` runs set the "
        "last column. Rows marked *not translated* have no SB3 counterpart and keep SB3's "
        "behaviour.",
        "",
    ]
    headers = ["gridnav field", "gridnav value", "SB3 parameter", "SB3 default", "gridnav run uses"]
    for algo in args.algos:
        trows = translation_rows(algo, args.episodes * 200)
        out += [f"**{algo.upper()}**", "", md_table(headers, trows), ""]
    return out


FLOPS_HEADERS = [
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


def flops_rows(res: dict, args) -> list[list]:
    """Per learner: gridnav's FLOPs and run time against the FLOP-bound times."""
    rates = res["rates"]
    peak = rates["numpy 1024x1024"]
    small = list(rates.values())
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
    return rows


def flops_section(res: dict, args) -> list[str]:
    """The matmul rates measured and how far gridnav's runs are from their FLOP bound."""
    rates = res["rates"]
    return [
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
        md_table(FLOPS_HEADERS, flops_rows(res, args)),
        "",
    ]


REPORT_SECTIONS = (report_intro, quality_section, ratio_section, per_experiment_section)


def build_report(res: dict, args) -> str:
    """The Markdown section of ``--out``: protocol, speed and quality, time ratios, the SB3
    experiments one by one, the translation tables and the FLOP limit."""
    out = [line for section in REPORT_SECTIONS for line in section(res, args)]
    out += settings_section(args)
    out += flops_section(res, args)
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
    parser.add_argument(
        "--section",
        default="vs_sb3",
        help="name of the block of --out to write (another name keeps the full comparison's)",
    )
    args = parser.parse_args(argv)
    positive = ("k", "episodes", "experiments", "torch_threads", "matmul_repeats")
    require_positive(parser, args, positive)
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


def set_torch_threads(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def run_all(args, log) -> dict:
    """Every batch of the comparison, the adapter's step time and the matmul rates."""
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
    return res


def main(argv=None) -> dict:
    """Run the comparison, print the report and write it into ``--out``; returns the results."""
    args = parse_args(argv)
    set_torch_threads(args.torch_threads)

    def log(msg):
        print(msg, flush=True)

    t0 = time.perf_counter()
    res = run_all(args, log)
    report = build_report(res, args)
    report += f"\nWhole benchmark: {time.perf_counter() - t0:.0f} s.\n"
    print(report)
    update_section(args.out, args.section, report)
    log(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
