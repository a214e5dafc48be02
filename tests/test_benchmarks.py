"""Checks of the benchmark scripts (benchmarks/) and the helpers they share (benchmarks/common.py).

Nothing here trains: SB3 models are only constructed, and the runs behind a report are
stand-ins, so the whole file takes seconds.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = (
    "vs_sb3",
    "scaling",
    "train_speed",
    "env_throughput",
    "suite_batching",
    "memory",
    "vector_env",
    "dqn_breakdown",
    "compile_time",
    "xla_profile",
    "threefry_lowering",
    "report_time",
    "reproduce_time",
    "compaction",
    "suite_bound",
    "batch_invariance",
    "import_time",
    "xla_threads",
    "update_budget",
    "navigator_speed",
)


def load(name: str):
    """Import a benchmark script by path (benchmarks/ is not a package)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def shared():
    """benchmarks/common.py as the scripts import it (one module object for all of them)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    module = importlib.import_module("common")
    assert Path(module.__file__).resolve() == BENCHMARKS / "common.py"
    return module


# ---------------------------------------------------------------------------------------------
# benchmarks/common.py
# ---------------------------------------------------------------------------------------------


def test_wilson_interval_known_values():
    common = shared()
    p, lo, hi = common.wilson_interval(3, 3)
    assert p == 1.0 and hi == 1.0
    assert lo == pytest.approx(0.4385, abs=1e-3)  # z^2 / (n + z^2) for n = 3
    p, lo, hi = common.wilson_interval(0, 10)
    assert p == 0.0 and lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)
    assert all(math.isnan(x) for x in common.wilson_interval(0, 0))
    assert common.fmt_rate_ci([True, True, True]) == "100% [44, 100]"


def test_t_interval_known_values():
    common = shared()
    mean, lo, hi = common.t_interval([1.0, 2.0, 3.0])
    # t(0.975, 2) = 4.3027, sd = 1, n = 3
    assert mean == 2.0
    assert hi - mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert lo == pytest.approx(2 * mean - hi)
    assert common.t_interval([5.0]) == (5.0, 5.0, 5.0)
    assert common.fmt_mean_ci([5.0]) == "5.0 (n = 1)"
    # The interval of 3 values reaches below 0 and is clipped there; NaNs are left out.
    assert common.fmt_mean_ci([0.0, 0.0, 3.0, math.nan], 0) == "1 [0, 5]"
    assert common.fmt_mean_ci([math.nan]) == "-"


def test_update_section_keeps_the_other_sections(tmp_path):
    common = shared()
    path = tmp_path / "B.md"
    common.update_section(path, "one", "first")
    common.update_section(path, "two", "second")
    common.update_section(path, "one", "first, again")
    text = path.read_text()
    assert text.startswith("# gridnav benchmarks")
    assert "first, again" in text and "second" in text
    assert "first\n" not in text
    assert text.index("first, again") < text.index("second")
    assert text.count("<!-- begin one -->") == 1


def test_md_table_aligns_numbers_right():
    common = shared()
    table = common.md_table(["name", "s"], [["a", "1.5"], ["b", "12 [3, 4]"]])
    lines = table.splitlines()
    assert lines[0] == "| name | s |"
    assert lines[1] == "| --- | ---: |"
    assert lines[3] == "| b | 12 [3, 4] |"
    assert common.md_table(["x"], [["3x"], ["-"], ["85%"]]).splitlines()[1] == "| ---: |"


def test_median_seconds_times_every_call():
    common = shared()
    calls, finished = [], []
    seconds = common.median_seconds(
        lambda: calls.append(1) or len(calls), repeats=3, inner=4, finish=finished.append
    )
    assert len(calls) == 12
    assert finished == [4, 8, 12]  # the last result of each repeat
    assert 0 <= seconds < 1


def test_require_positive_names_the_option():
    common = shared()
    parser = argparse.ArgumentParser()
    with pytest.raises(SystemExit):
        common.require_positive(parser, SimpleNamespace(k=1, map_episodes=0), ("k", "map_episodes"))
    common.require_positive(parser, SimpleNamespace(k=1), ("k",))  # no error


def test_scripts_take_the_shared_helpers_from_common():
    """No benchmark script defines again a function that benchmarks/common.py has."""
    common = shared()
    helpers = {
        node.name
        for node in ast.parse((BENCHMARKS / "common.py").read_text()).body
        if isinstance(node, ast.FunctionDef)
    }
    assert {"md_table", "update_section", "machine_line", "t_interval"} <= helpers
    for name in SCRIPTS:
        tree = ast.parse((BENCHMARKS / f"{name}.py").read_text())
        defined = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert not defined & helpers, f"{name}.py defines {sorted(defined & helpers)} again"
    vs = load("vs_sb3")
    assert vs.md_table is common.md_table and vs.fmt_mean_ci is common.fmt_mean_ci
    assert load("train_speed").matmul_gflops is common.matmul_gflops


def test_xla_cache_is_the_one_asked_for_even_after_the_process_used_another(tmp_path):
    """JAX decides once per process whether it uses the persistent cache and where; the
    benchmarks that time cold compiles set it through common.xla_cache, which takes effect however
    the process used the cache before (an in-process CLI test leaves it on), and restores it."""
    import jax
    import jax.numpy as jnp

    common = load("common")
    before = jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir
    for i, folder in enumerate([tmp_path / "a", tmp_path / "b", None]):
        with common.xla_cache(None if folder is None else str(folder)):
            jax.block_until_ready(jax.jit(lambda x, i=i: jnp.sin(x) * (i + 2.0))(1.0))
        if folder is not None:
            assert any(folder.iterdir()), f"nothing cached in {folder.name}"
    assert len(list((tmp_path / "a").iterdir())) == len(list((tmp_path / "b").iterdir()))
    assert (jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir) == before


def test_train_speed_shape_rate_is_the_learners_own_product():
    from gridnav.world.maps import paper_map

    bench, common = load("train_speed"), load("common")
    dqn, _ = common.default_learner("dqn", paper_map())
    ppo, _ = common.default_learner("ppo", paper_map())
    qlearning, _ = common.default_learner("qlearning", paper_map())
    calls = []
    original = bench.jax_chained_matmul_gflops
    try:
        bench.jax_chained_matmul_gflops = lambda *shape: calls.append(shape) or 1.0
        assert bench.shape_rate(dqn, 3) == bench.shape_rate(ppo, 3) == 1.0
        assert bench.shape_rate(qlearning, 3) is None
    finally:
        bench.jax_chained_matmul_gflops = original
    # DQN: 32 rows of its 32-wide layer; PPO: a minibatch of 128 / 2 rows of its 64-wide one
    assert calls == [(3, 32, 32), (3, 64, 64)]  # = common.layer_shape, as xla_profile reads it
    assert original(3, 4, 8, loops=3, repeats=2) > 0


# ---------------------------------------------------------------------------------------------
# vs_sb3.py: the translation of gridnav's defaults
# ---------------------------------------------------------------------------------------------


def gridnav_step_size(dqn, grad_step: int) -> float:
    """The step size gridnav's own DQN optimizer takes at gradient step ``grad_step``.

    It is the first Adam update of a unit gradient (whose size is the learning rate, up to
    Adam's eps) with the learning-rate schedule's count set to ``grad_step``.
    """
    import jax
    import jax.numpy as jnp
    import optax

    def is_schedule(s):
        return isinstance(s, optax.ScaleByScheduleState)

    def at_step(s):
        return s._replace(count=jnp.asarray(grad_step, s.count.dtype)) if is_schedule(s) else s

    params = {"w": jnp.zeros(())}
    state = jax.tree_util.tree_map(at_step, dqn.optimizer.init(params), is_leaf=is_schedule)
    updates, _ = dqn.optimizer.update({"w": jnp.ones(())}, state, params)
    return -float(updates["w"])


def sb3_gradient_step_env_steps(train_freq: int, learning_starts: int, count: int) -> list[int]:
    """Env steps of SB3 DQN's first ``count`` gradient steps with one env: it collects
    ``train_freq`` steps, then trains once if ``num_timesteps > learning_starts``."""
    steps = range(train_freq, train_freq * (count + learning_starts + 1) + 1, train_freq)
    return [s for s in steps if s > learning_starts][:count]


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {
            "train_freq": 3,
            "learning_starts": 100,
            "lr_decay_steps": 1000,
            "lr_final_fraction": 0.25,
        },
    ],
    ids=["defaults", "odd-train-freq"],
)
def test_lr_schedule_matches_gridnav_decay(overrides):
    """gridnav's DQN optimizer and the SB3 schedule the benchmark gives SB3 agree at every
    gradient step: before, during and after the decay."""
    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.world.env import GridNavEnv
    from gridnav.world.maps import paper_map

    vs = load("vs_sb3")
    c = DQNConfig(**overrides)
    total = 500 * 200
    dqn = DQN(GridNavEnv.for_map(paper_map()), c)
    schedule = vs.dqn_lr_schedule(c, total)
    span = max(1, c.lr_decay_steps // c.train_freq)
    grad_steps = sorted({0, 1, 7, span // 3, span // 2, span - 1, span, span + 1, 3 * span})
    env_steps = sb3_gradient_step_env_steps(c.train_freq, c.learning_starts, grad_steps[-1] + 1)
    assert env_steps[-1] < total
    for g in grad_steps:
        progress_remaining = 1.0 - env_steps[g] / total  # as SB3 computes it
        assert schedule(progress_remaining) == pytest.approx(gridnav_step_size(dqn, g), rel=1e-5), g
    # The schedule decays at all (so agreement is not two constants) and ends at the floor.
    assert gridnav_step_size(dqn, span // 2) < 0.9 * c.lr
    assert gridnav_step_size(dqn, 3 * span) == pytest.approx(c.lr * c.lr_final_fraction, rel=1e-5)
    # SB3 builds its optimizer with the schedule at progress 1: gridnav's first rate.
    assert schedule(1.0) == pytest.approx(c.lr)


def test_translation_tables_name_every_row():
    vs = load("vs_sb3")
    from gridnav.agents.dqn import DQNConfig

    d = DQNConfig()
    rows = vs.translation_rows("dqn", 500 * 200)
    assert all(len(r) == 5 and all(isinstance(x, str) for x in r) for r in rows)
    by_field = {r[0]: r for r in rows}
    assert by_field["gamma"] == ["gamma", str(d.gamma), "gamma", "0.99", str(d.gamma)]
    assert by_field["q_init"][-1] == "not translated (no SB3 setting)"
    assert by_field["eps_start, eps_end, eps_decay_steps"][-1].startswith(
        f"{d.eps_start}, {d.eps_end}, {d.eps_decay_steps / (500 * 200):.4f}"
    )
    ppo = {r[0]: r for r in vs.translation_rows("ppo", 500 * 200)}
    assert "(V-R)^2 / 2" in ppo["vf_coef"][-1]
    assert vs.sb3_settings("ppo", "default", 500 * 200) == ({}, list(ppo.values()))


@pytest.mark.parametrize("field", ["eps_decay_fraction", "lr_decay_fraction"])
def test_a_schedule_in_episodes_is_not_translated(field):
    """SB3 counts its schedules in env steps: a run-fraction schedule is refused, not guessed."""
    from gridnav.agents.dqn import DQNConfig

    vs = load("vs_sb3")
    with pytest.raises(ValueError, match=f"{field}: got 0.5, allowed only 0 here"):
        vs.dqn_kwargs(DQNConfig(**{field: 0.5}), 500 * 200, None)


@pytest.mark.slow
def test_translated_settings_reach_the_sb3_models():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import DQN, PPO

    from gridnav.agents.dqn import DQNConfig
    from gridnav.agents.ppo import PPOConfig
    from gridnav.world.gym_env import GridNavGymEnv

    vs = load("vs_sb3")
    total = 500 * 200
    env = GridNavGymEnv(map="paper")
    d, p = DQNConfig(), PPOConfig()

    kwargs, rows = vs.sb3_settings("dqn", "gridnav", total)
    model = DQN("MlpPolicy", env, device="cpu", **kwargs)
    assert model.gamma == d.gamma and model.batch_size == d.batch_size
    assert model.target_update_interval == d.target_update
    assert model.train_freq.frequency == d.train_freq
    assert model.learning_starts == d.learning_starts
    assert model.exploration_schedule(1.0 - d.eps_decay_steps / total) == pytest.approx(d.eps_end)
    assert model.exploration_schedule(1.0) == pytest.approx(d.eps_start)
    mid = 1.0 - (d.learning_starts + d.lr_decay_steps / 2) / total
    assert model.lr_schedule(mid) == pytest.approx(vs.dqn_lr_schedule(d, total)(mid))
    assert model.lr_schedule(mid) < d.lr
    assert [m.out_features for m in model.q_net.q_net if hasattr(m, "out_features")] == [
        *d.hidden,
        4,
    ]
    assert any("not translated" in r[-1] for r in rows if r[0] == "q_init")
    assert vs.sb3_settings("dqn", "default", total)[0] == {}

    kwargs, rows = vs.sb3_settings("ppo", "gridnav", total)
    model = PPO("MlpPolicy", env, device="cpu", **kwargs)
    assert model.n_steps == p.n_steps and model.n_epochs == p.epochs
    assert model.batch_size == p.n_steps // p.minibatches
    assert model.gae_lambda == p.gae_lambda and model.ent_coef == p.ent_coef
    assert model.vf_coef == p.vf_coef / 2  # SB3's value loss has no 1/2
    assert model.policy.net_arch == {"pi": list(p.hidden), "vf": list(p.hidden)}
    assert vs.sb3_settings("ppo", "default", total)[0] == {}


# ---------------------------------------------------------------------------------------------
# vs_sb3.py: results and the report, from stand-in runs
# ---------------------------------------------------------------------------------------------


def stand_in_batch(vs, method: str, n: int, seconds: float, **extra):
    """``n`` experiments of ``seconds`` each; the second one fails its greedy rollout."""
    experiments = [
        vs.Experiment(
            seconds=seconds,
            env_steps=1000 + 2 * i,
            episodes=5,
            collisions=10 * (i + 1),
            greedy_success=i != 1,
            greedy_length=math.nan if i == 1 else 18.0,
        )
        for i in range(n)
    ]
    return vs.Batch(method, experiments, total_s=extra.pop("total_s", seconds * n), **extra)


def test_gridnav_batch_turns_a_train_result_into_experiments(monkeypatch):
    vs = load("vs_sb3")
    result = SimpleNamespace(
        compile_s=3.0,
        run_s=1.0,
        env_steps=np.array([120, 80]),
        lengths=np.zeros((2, 7)),
        collisions=np.array([[1, 2, 0, 0, 0, 0, 0], [0] * 7]),
        eval_success=np.array([True, False]),
        paths=[[(0, 0)] * 19, [(0, 0)] * 5],
        flops_per_experiment=2e9,
    )
    monkeypatch.setattr(vs, "train_gridnav", lambda *args: result)
    batch = vs.gridnav_batch("dqn", 2, 7)
    first, second = batch.experiments
    assert batch.total_s == 4.0 and batch.seconds_per_experiment == 2.0
    assert (first.env_steps, first.episodes, first.collisions) == (120, 7, 3)
    assert first.greedy_success and first.greedy_length == 18.0  # 19 cells, 18 moves
    assert not second.greedy_success and math.isnan(second.greedy_length)
    assert batch.flops_per_experiment == 2e9 and batch.compile_s == 3.0


def test_main_writes_the_report_from_its_batches(monkeypatch, tmp_path):
    vs = load("vs_sb3")
    calls = []

    def sb3_batch(algo, variant, k, episodes, max_steps, log):
        calls.append(("sb3", algo, variant, k, episodes, max_steps))
        return stand_in_batch(vs, f"SB3 {algo} {variant}", k, 10.0, capped=1)

    def gridnav_batch(algo, experiments, episodes):
        calls.append(("gridnav", algo, experiments, episodes))
        run_s = 0.5 * experiments - 1.0
        return stand_in_batch(
            vs,
            f"gridnav {algo}",
            experiments,
            0.5,
            compile_s=1.0,
            run_s=run_s,
            flops_per_experiment=1e9,
        )

    rates = {"numpy 1024x1024": 100.0, "dqn": 10.0, "ppo": 20.0, "jax dqn": 1.0, "jax ppo": 2.0}
    monkeypatch.setattr(vs, "sb3_batch", sb3_batch)
    monkeypatch.setattr(vs, "gridnav_batch", gridnav_batch)
    monkeypatch.setattr(vs, "matmul_rates", lambda experiments, repeats: rates)
    monkeypatch.setattr(vs, "adapter_step_us", lambda: 42.0)
    monkeypatch.setattr(vs, "set_torch_threads", lambda threads: calls.append(("threads", threads)))
    out = tmp_path / "BENCHMARKS.md"
    out.write_text("# gridnav benchmarks\n\n<!-- begin other -->\nkept\n<!-- end other -->\n")
    argv = ["--k", "2", "--episodes", "4", "--experiments", "4", "--max-steps", "50"]
    res = vs.main([*argv, "--out", str(out), "--torch-threads", "2"])

    assert ("threads", 2) in calls
    assert ("sb3", "dqn", "gridnav", 2, 4, 50) in calls
    assert ("sb3", "ppo", "default", 2, 4, 50) in calls
    assert ("gridnav", "ppo", 2, 4) in calls and ("gridnav", "ppo", 4, 4) in calls
    assert res["gn_n"]["dqn"].n == 4 and res["adapter_us"] == 42.0
    text = out.read_text()
    assert "<!-- begin other -->\nkept\n<!-- end other -->" in text
    assert text.count("<!-- begin vs_sb3 -->") == 1 and "Whole benchmark:" in text
    assert "--k 2 --episodes 4 --experiments 4 --max-steps 50`" in text
    # SB3 10 s per experiment, gridnav 0.5 s at N = 2 and N = 4: ratios 0.05; the protocol of
    # 4 experiments takes SB3 40 s (extrapolated) and gridnav 2 s (measured), 20x.
    ratios = "| DQN | gridnav | 10.00 | 0.500 | 0.05 | 0.500 | 0.05 | 40.00 | 2.00 | 0.05 | 20x |"
    assert ratios in text
    quality = "| SB3 DQN, default | 2 | 10.00 | 1,001 | 15 [0, 79] | 50% [9, 91] | 18.0 (n = 1) |"
    assert quality in text
    assert "| gridnav PPO, N = 4 | 4 |" in text
    assert "| SB3 PPO, gridnav | 1 | 10.0 | 1002 | 5 | 20 | fails | - |" in text
    assert "Stopped by --max-steps before their episodes: SB3 dqn default: 1 of 2;" in text
    assert "42 us per step" in text and "**PPO**" in text
    # 4 x 1 GFLOP in 1 s of run time: 4 GFLOP/s; the 1024^2 bound is 0.04 s, 25x below.
    assert "| DQN | 4 | 1.00 | 1.0 | 4.00 | 0.04 | 25 | 0.40 | 2.5 |" in text


def test_main_reuses_the_k_batch_when_n_equals_k(monkeypatch, tmp_path):
    vs = load("vs_sb3")
    counts = []
    monkeypatch.setattr(vs, "sb3_batch", lambda a, v, k, *_: stand_in_batch(vs, a, k, 2.0))

    def gridnav_batch(algo, experiments, episodes):
        counts.append(experiments)
        return stand_in_batch(vs, algo, experiments, 1.0, run_s=1.0)

    monkeypatch.setattr(vs, "gridnav_batch", gridnav_batch)
    monkeypatch.setattr(vs, "matmul_rates", lambda *_: {"numpy 1024x1024": 1.0, "a": 1, "b": 1})
    monkeypatch.setattr(vs, "adapter_step_us", lambda: 1.0)
    monkeypatch.setattr(vs, "set_torch_threads", lambda threads: None)
    argv = ["--k", "3", "--experiments", "3", "--algos", "dqn", "--variants", "gridnav"]
    res = vs.main([*argv, "--out", str(tmp_path / "B.md")])
    assert counts == [3]
    assert res["gn_n"]["dqn"] is res["gn_k"]["dqn"]
    text = (tmp_path / "B.md").read_text()
    assert "gridnav DQN, N = 3" in text and "SB3 DQN, default" not in text
    assert "**PPO**" not in text and "Stopped by --max-steps" not in text


def test_parse_args_refuses_bad_values():
    vs = load("vs_sb3")
    for argv in (["--k", "0"], ["--algos", "sac"], ["--variants", ""], ["--max-steps", "0"]):
        with pytest.raises(SystemExit):
            vs.parse_args(argv)
    assert vs.parse_args(["--algos", "ppo, dqn"]).algos == ["ppo", "dqn"]


# ---------------------------------------------------------------------------------------------
# scaling.py
# ---------------------------------------------------------------------------------------------


def test_scaling_report_and_throughput_section(monkeypatch):
    scaling = load("scaling")
    row = {"sweep": "experiments", "algo": "dqn", "map": "10x10", "cells": 100}
    row |= {"experiments": 10, "episodes": 5, "compile_s": 1.3, "run_s": 5.5, "total_s": 6.8}
    row |= {"env_steps": 123456, "steps_per_s": 22446.4, "success": 0.5, "optimal": 18}
    row |= {"computed_steps": 200000, "computed_per_s": 36363.6}
    args = scaling.parse_args(["--experiments", "1", "1000", "--big-episodes", "50"])
    args.load_start = "1.00, 1.00, 1.00"
    text = scaling.build_report([row], args, Path("scaling.png"), 12.0)
    assert text.startswith("## Scaling: experiments and map size")
    table_row = (
        "| experiments | DQN | 10x10 | 10 | 5 | 1.3 | 5.50 | 0.680 | 123,456 | 22,446 | 200,000 "
        "| 36,364 | 50% | 18 |"
    )
    assert table_row in text
    assert "(N >= 1000: 50 episodes" in text and "![scaling](scaling.png)" in text
    args = scaling.parse_args(["--experiments", "1", "10"])
    args.load_start = "-"
    assert "(N >= " not in scaling.build_report([row], args, Path("s.png"), 1.0)

    import env_throughput

    rows = [{"envs": 100, "steps": 10, "compile_s": 0.5, "run_s": 0.0125, "episodes": 3}]
    rows[0] |= {"steps_per_s": 80000.4, "best_steps_per_s": 90000.0}
    monkeypatch.setattr(env_throughput, "main", lambda argv: rows)
    section = scaling.throughput_section(["--envs", "100"])
    assert "`python benchmarks/env_throughput.py --envs 100`" in section
    assert section.splitlines()[-1] == "| 100 | 10 | 0.50 | 0.0125 | 80,000 | 90,000 | 3 |"


def test_vector_env_benchmark_prints_both_modes_and_their_ratio(capsys):
    load("vector_env").main(["--envs", "1,3", "--seconds", "0.05", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "| envs | vector_entry_point (steps/s) | sync (steps/s) | ratio |" in out
    rows = [
        line for line in out.splitlines() if line.startswith("| 1 |") or line.startswith("| 3 |")
    ]
    assert len(rows) == 2 and all(row.rstrip(" |").endswith("x") for row in rows)


@pytest.mark.slow
def test_dqn_breakdown_times_the_parts_it_is_asked_for(capsys):
    rows = load("dqn_breakdown").main(
        ["--experiments", "2", "--trips", "2", "--repeats", "1", "--parts", "env,write,whole"]
    )
    names = [row[0] for row in rows]
    assert names[0].startswith("env step") and names[1] == "replay write"
    assert names[-1].startswith("whole iterate") and rows[-1][-1] == "100.0%"
    assert "| part | calls / iteration |" in capsys.readouterr().out


@pytest.mark.slow
def test_compile_time_lists_every_program_a_study_compiles(capsys):
    rows = load("compile_time").main(["--experiments", "2", "--episodes", "2", "--algos", "random"])
    assert [r["program"] for r in rows] == ["init", "chunk x2", "eval"]  # 2 < COMPACT_MIN_ROWS
    assert all(r["compile_s"] > 0 and r["warm_s"] >= 0 and r["hlo"] > 0 for r in rows)
    assert all(r["loaded_s"] > 0 and r["warm_all_s"] >= r["warm_s"] for r in rows)
    assert "| random | **all** |" in capsys.readouterr().out


def test_compile_time_counts_the_tail_programs_each_learner_compiles():
    from gridnav.agents.registry import learner_classes
    from gridnav.world.env import GridNavEnv
    from gridnav.world.mapfiles import load_map

    bench, env = load("compile_time"), GridNavEnv.for_map(load_map("paper"))
    made = {name: learner_classes(name) for name in ("dqn", "ppo")}
    dqn, ppo = (cls(env, cfg()) for cls, cfg in made.values())
    # DQN's stragglers run as one compacted batch in halves; PPO's in parts of its own size
    assert bench.chunk_programs(dqn, 100, 8) == [("chunk x100 (2 x 50)", 50), ("chunk x8", 8)]
    assert bench.chunk_programs(dqn, 100, 16) == [
        ("chunk x100 (2 x 50)", 50),
        ("chunk x16 (2 x 8)", 8),
    ]
    assert bench.chunk_programs(ppo, 100, 8) == [
        ("chunk x100 (2 x 50)", 50),
        (f"chunk, tail in parts of {ppo.tail_part_rows}", ppo.tail_part_rows),
    ]
    assert bench.chunk_programs(ppo, 10, 8) == [("chunk x10", 10)]  # too few to compact


@pytest.mark.slow
def test_import_time_times_fresh_imports_and_a_folder_put_first(tmp_path, capsys):
    bench = load("import_time")
    shadow = tmp_path / "shadow"  # a stand-in for another version of a package
    (shadow / "ml_dtypes").mkdir(parents=True)
    (shadow / "ml_dtypes" / "__init__.py").write_text("__version__ = 'shadowed'\n")
    seen = bench.import_seconds("ml_dtypes", str(shadow))
    assert seen["ml_dtypes"] == "shadowed" and seen["s"] >= 0
    rows = bench.main(["--repeats", "1"])
    assert [r["module"] for r in rows] == list(bench.MODULES)
    assert all(r["source"] == "installed" and r["median_s"] > 0 for r in rows)
    assert "| `jax` | installed |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main(["--compare", str(tmp_path / "missing")])


@pytest.mark.slow
def test_xla_threads_runs_each_count_with_both_pools_to_the_same_bits(capsys):
    import os

    bench = load("xla_threads")
    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("a pool of one thread needs os.sched_setaffinity (Linux)")
    rows = bench.main(["--algos", "random", "--rows", "2", "--programs", "1,2", "--repeats", "1"])
    assert [(r["programs"], r["pool"]) for r in rows] == [
        (k, pool) for k in (1, 2) for pool in bench.POOLS
    ]
    assert all(r["wall_s"] > 0 and r["cpu_s"] > 0 and r["same_bits"] for r in rows)
    assert "| random | 2 | one thread |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main(["--programs", "0"])


@pytest.mark.slow
def test_xla_profile_splits_a_chunk_into_compile_phases_and_kinds(capsys):
    bench = load("xla_profile")
    (row,) = bench.main(
        ["--experiments", "2", "--algos", "random", "--iterations", "random=5", "--top", "3"]
    )
    phases = {p["phase"]: p for p in row["phases"]}
    assert phases["whole compile"]["s"] > 0 and phases["whole compile"]["count"] == 1
    assert phases["fused kernels generated"]["count"] > 0
    assert row["iterations"] == 5 and row["untraced_ms"] > 0 and row["shape"] is None
    shares = [k["share"] for k in row["kinds"]]
    assert shares == sorted(shares, reverse=True) and abs(sum(shares) - 1) < 1e-9
    assert not any(k["kind"].startswith(bench.CONTAINERS) for k in row["kinds"])
    assert "| learner | phase | s | events |" in capsys.readouterr().out


def test_xla_profile_names_kinds_and_refuses_bad_iterations():
    bench = load("xla_profile")
    assert bench.kind_of("ynn_fusion.16") == "ynn_fusion"
    assert bench.kind_of("end: copy.3") == "copy"
    assert bench.kind_of("broadcast_add_fusion") == "broadcast_add_fusion"
    assert bench.parse_iterations("ppo=3")["ppo"] == 3
    with pytest.raises(ValueError, match="--iterations: got 'ppo=0'"):
        bench.parse_iterations("ppo=0")


@pytest.mark.slow
def test_threefry_lowering_compares_both_and_leaves_gridnavs_in_place(capsys):
    from gridnav.world import threefry

    (row,) = load("threefry_lowering").main(
        ["--experiments", "2", "--algos", "qlearning", "--repeats", "1", "--run-pairs", "1"]
    )
    assert row["same"] and row["loop_wall"] > 0 and row["written out_cpu"] > 0
    assert row["loop_fusions"] > 0 and row["written out_loops"] <= row["loop_loops"]
    assert threefry.UNROLLED
    assert "| learner | compile wall s, loop |" in capsys.readouterr().out


@pytest.mark.slow
def test_report_time_times_both_modes_and_checks_their_figures(tmp_path, capsys):
    from fake_run import write_fake_run

    run = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    rows = load("report_time").main(["--run", str(run), "--repeats", "1"])
    assert [r[0] for r in rows] == list(load("report_time").MODES)
    assert rows[1][-1] == "1.00x" and all(float(r[1]) > 0 for r in rows)
    out = capsys.readouterr().out
    assert "| report phase | median wall (s) |" in out and "PNG figures equal" in out
    with pytest.raises(SystemExit):
        load("report_time").main(["--run", str(tmp_path / "none")])


@pytest.mark.slow
def test_reproduce_time_runs_cold_then_warm_and_refuses_an_unknown_revision(capsys):
    bench = load("reproduce_time")
    protocol = ["--experiments", "2", "--episodes", "3", "--algos", "random", "--rounds", "1"]
    rows = bench.main(protocol)
    assert [(r["source"], r["mode"]) for r in rows] == [
        ("this checkout", "cold"),
        ("this checkout", "warm"),
    ]
    assert all(r["wall"] > r["study"] > 0 and r["rest"] > 0 for r in rows)
    # the child's own CPU (it imports JAX and trains), counted once it has been waited for
    assert all(r["cpu"] > 0.3 for r in rows)
    out = capsys.readouterr().out
    assert "| source | XLA cache | median wall s |" in out and "paths.json" in out
    assert f"| CPU s | CPU s / {bench.cores()} cores |" in out
    with pytest.raises(SystemExit, match="cannot archive"):
        bench.main([*protocol, "--baseline", "no-such-revision"])


@pytest.mark.slow
def test_reproduce_time_puts_a_folder_of_packages_first_on_the_baselines_path(tmp_path, capsys):
    bench = load("reproduce_time")
    protocol = ["--experiments", "2", "--episodes", "3", "--algos", "random", "--rounds", "1"]
    shadow = tmp_path / "packages"  # empty: the same packages, so the same results
    shadow.mkdir()
    rows = bench.main([*protocol, "--baseline-packages", str(shadow)])
    assert [r["source"] for r in rows] == [f"this checkout, {shadow} first"] * 2 + [
        "this checkout"
    ] * 2
    assert "byte for byte" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main([*protocol, "--baseline-packages", str(tmp_path / "missing")])


@pytest.mark.slow
def test_compaction_benchmark_times_each_size_and_every_rule(capsys):
    cost, whole = load("compaction").main(
        [
            "--algos",
            "random",
            "--rows",
            "1,4",
            "--experiments",
            "64",
            "--episodes",
            "2",
            "--repeats",
            "1",
        ]
    )
    assert [(r[0], r[1]) for r in cost] == [("random", 1), ("random", 4)]
    assert cost[0][-1] == "1.0x" and all(float(r[2]) > 0 for r in cost)
    assert [r[1] for r in whole] == [
        "once",
        "down to one row, by eighths",
        "down to one row, by halves",
        "once, then in parts of 2 rows",
    ]
    assert [r[-1] for r in whole] == ["yes", "", "", ""]  # the random policy: compacted once
    assert all(r[-2] == "64 of 64" for r in whole)  # random walks share no arithmetic
    assert all(r[6:8] == ["0.0", "0.0"] for r in whole)  # no network: no FLOPs done or needed
    assert all(int(r[8].replace(",", "")) > 0 for r in whole)  # the slowest one's env steps
    parts = whole[-1][5].split(" → ")
    assert all(int(n) % 2 == 0 for n in parts[1:])  # whole parts of two rows
    from gridnav.agents.random_policy import RandomPolicy

    assert "tail_part_rows" not in vars(RandomPolicy)  # the rule's attribute was put back
    out = capsys.readouterr().out
    assert "| learner | rows | ms / iteration |" in out
    assert "| slowest (steps) | same episode logs | the runner's |" in out


@pytest.mark.slow
def test_chunk_level_runs_both_levels_and_names_the_runners(capsys):
    rows = load("chunk_level").main(
        ["--algos", "random", "--experiments", "4", "--episodes", "3", "--repeats", "1"]
    )
    assert [r[:2] for r in rows] == [["random", "default"], ["random", "level 1"]]
    assert all(len(r[4].split(" / ")) == 2 for r in rows)  # each run's compile and run s
    assert all(r[5] == "-" for r in rows)  # no network: no FLOPs
    assert all(r[6] == "yes" for r in rows)  # random's chunk gives the same bits at both
    assert [r[7] for r in rows] == ["", "yes"]  # random says level1_chunk
    assert "| chunk level | compile s | run s |" in capsys.readouterr().out


def test_suite_bound_counts_each_experiments_own_iterations(tmp_path, capsys):
    """Two maps of a stand-in suite folder with hand-made episode lengths: the work needed is
    each experiment's own env steps in whole iterations times the learner's FLOPs per
    iteration, scaled to the requested experiments; Q-learning needs no FLOPs."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments.config import StudyConfig
    from gridnav.world.env import GridNavEnv
    from gridnav.world.mapfiles import load_map

    config = StudyConfig()
    lengths = {"dqn": [[10, 11], [30, 3]], "ppo": [[100, 29], [200, 57]], "qlearning": [[5], [7]]}
    for name in ("paper", "maze"):
        folder = tmp_path / "suite" / "maps" / name
        folder.mkdir(parents=True)
        data = config.to_dict()
        data["map"] = name
        (folder / "config.json").write_text(json.dumps(data))
        rows = {"algorithm": [], "experiment": [], "episode": [], "length": []}
        for algo, per_experiment in lengths.items():
            for i, episode_lengths in enumerate(per_experiment):
                for j, length in enumerate(episode_lengths):
                    for key, value in zip(rows, (algo, i, j, length), strict=True):
                        rows[key].append(value)
        pq.write_table(pa.table(rows), folder / "episodes.parquet")

    bound = load("suite_bound")
    bound.PEAK_SIZES = (128,)  # the rate's value does not matter here, only its use
    out = bound.main([str(tmp_path / "suite"), "--experiments", "10"])

    expected = {}
    for name in ("paper", "maze"):
        grid_map = load_map(name)
        env = GridNavEnv.for_world(grid_map, config.world, config.observation)
        for algo, per_experiment in lengths.items():
            cls, _ = learner_classes(algo)
            learner = cls(env, config.algos[algo])
            own = [math.ceil(sum(e) / learner.steps_per_iteration) for e in per_experiment]
            flops = np.mean(own) * learner.flops_per_iteration() * 10 / 1e12
            expected[algo] = expected.get(algo, 0.0) + flops
    assert expected["dqn"] > 0 and expected["ppo"] > 0 and expected["qlearning"] == 0
    for algo, tflop in expected.items():
        assert out["totals"][algo][0] == pytest.approx(tflop, rel=1e-12)
    assert out["seconds"][0] == pytest.approx(sum(expected.values()) * 1e3 / out["peak"])
    printed = capsys.readouterr().out
    assert "| maze | 11x11 | dqn | 2 |" in printed and "**all maps**" in printed


def test_suite_bound_refuses_a_folder_without_maps(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        load("suite_bound").main([str(tmp_path)])
    assert err.value.code == 2
    assert "has no maps/<map>/episodes.parquet" in capsys.readouterr().err


def test_suite_bound_refuses_a_map_in_two_runs(tmp_path, capsys):
    for run in ("a", "b"):
        folder = tmp_path / run / "maps" / "paper"
        folder.mkdir(parents=True)
        (folder / "episodes.parquet").write_bytes(b"")
    with pytest.raises(SystemExit) as err:
        load("suite_bound").main([str(tmp_path / "a"), str(tmp_path / "b")])
    assert err.value.code == 2
    assert "map paper is in more than one run" in capsys.readouterr().err


@pytest.mark.slow
def test_batch_invariance_finds_differing_leaves_and_checks_each_size(capsys):
    bench = load("batch_invariance")
    a = {"w": np.array([1.0, 2.0]), "b": np.array([0.5])}
    assert bench.differing_leaves(a, a) == []
    (path, diff), *rest = bench.differing_leaves(a, {"w": np.array([1.0, 2.5]), "b": a["b"]})
    assert path == "['w']" and diff == 0.5 and not rest
    out = bench.main(["--algos", "random", "--rows", "4", "--sizes", "64,768"])
    diffs, leaves = out["learners"]["random"]
    assert leaves > 0 and diffs == []  # elementwise work only, no reduction: any batch, same bits
    assert set(out["reductions"]) == {64, 768}
    assert "| random | yes | 0 of" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench.main(["--rows", "3"])


def stand_in_sweep(folder: Path, cells: list[tuple[dict, dict]]) -> Path:
    """A finished sweep folder as ``update_budget`` reads it: ``cells`` are (overrides, {learner:
    (gflop, run_s, collisions)}), every cell done; the base config holds the learners' defaults
    (``train_freq`` 2, ``epochs`` 8)."""
    import csv
    import json

    fields = ["map", "algos.dqn.train_freq", "algos.ppo.epochs"]
    index = {
        "base": {"algos": {"dqn": {"train_freq": 2}, "ppo": {"epochs": 8}}},
        "fields": fields,
        "cells": [],
    }
    rows = []
    for i, (overrides, learners) in enumerate(cells):
        path = folder / "cells" / f"c{i}"
        path.mkdir(parents=True)
        timings = {
            name: {"gflop_done": g, "env_steps_max": 1000 + i, "run_s": s}
            for name, (g, s, _) in learners.items()
        }
        (path / "manifest.json").write_text(json.dumps({"timings": timings}))
        index["cells"].append(
            {"cell_id": f"c{i}", "overrides": overrides, "path": f"cells/c{i}", "status": "done"}
        )
        for name, (_, _, c) in learners.items():
            rows.append(
                {**overrides, "algorithm": name, "n": 10, "success": 0.9, "greedy_optimal": 8}
                | {
                    "train_collisions": c,
                    "train_collisions_lo": c - 1,
                    "train_collisions_hi": c + 1,
                }
            )
    index["cells"].append({"cell_id": "x", "overrides": {}, "path": "cells/x", "status": "failed"})
    (folder / "cells.json").write_text(json.dumps(index))
    with open(folder / "sweep_cells.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return folder


def test_update_budget_compares_each_setting_with_its_maps_default(tmp_path, capsys):
    budget = load("update_budget")
    setting = {"algos.dqn.train_freq": 2, "algos.ppo.epochs": 8}
    cheaper = {"algos.dqn.train_freq": 4, "algos.ppo.epochs": 4}
    sweep = stand_in_sweep(
        tmp_path,
        [
            ({"map": "paper", **setting}, {"dqn": (100.0, 10.0, 50.0), "ppo": (400.0, 20.0, 80.0)}),
            ({"map": "paper", **cheaper}, {"dqn": (50.0, 4.0, 75.0), "ppo": (100.0, 5.0, 40.0)}),
            ({"map": "maze", **cheaper}, {"dqn": (30.0, 3.0, 9.0), "ppo": (60.0, 6.0, 7.0)}),
        ],
    )
    rows = budget.main(["--sweep", str(sweep)])
    by = {(r["shared"]["map"], r["learner"], tuple(r["own"].values())): r for r in rows}
    assert len(rows) == 6  # the failed cell is left out
    assert by[("paper", "dqn", (2,))]["default"] and not by[("paper", "dqn", (4,))]["default"]
    assert by[("paper", "dqn", (4,))]["ref"] is by[("paper", "dqn", (2,))]
    assert by[("paper", "ppo", (4,))]["ref"] is by[("paper", "ppo", (8,))]
    assert by[("maze", "ppo", (4,))]["ref"] is None  # no default cell on that map
    out = capsys.readouterr().out
    # dqn at train_freq 4 on the paper map: half the GFLOP, 0.4x the run, 1.5x the collisions
    line = next(x for x in out.splitlines() if "| paper | dqn | train_freq 4 |" in x)
    assert "| 0.50x |" in line and "| 0.40x |" in line and line.rstrip().endswith("| 1.50x |")
    assert "| 75 [74, 76] |" in line and "| 8/10 |" in line
    maze = next(x for x in out.splitlines() if "| maze | ppo | epochs 4 |" in x)
    assert maze.count("| - |") == 3


def test_update_budget_refuses_a_folder_that_is_no_sweep(tmp_path):
    with pytest.raises(SystemExit):
        load("update_budget").main(["--sweep", str(tmp_path)])


@pytest.mark.slow
def test_env_rollout_counts_every_episode_of_every_env():
    """The throughput rollout's totals (kept per env, reduced at the end): with a time limit of
    5 steps, 20 steps of 3 envs end between 4 and 20 episodes per env, and the reward total
    stays within what 60 steps can earn."""
    import jax

    load("env_throughput")
    from env_throughput import make_rollout

    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.maps import paper_map

    grid_map = paper_map(4)
    env = GridNavEnv.for_map(grid_map)
    world = WorldConfig(max_steps=5)
    params = env.make_params(grid_map, world)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(0), 3), params
    )
    _, _, reward_sum, episodes = make_rollout(env, params, 3, 20)(jax.random.key(1), obs, state)
    assert reward_sum.shape == () and episodes.shape == ()
    assert 3 * 4 <= int(episodes) <= 3 * 20
    # one step earns at most the goal and the shaping's w * (h_old + h_new) in size
    far = float(params.shaping_distance.max())
    bound = world.goal_reward + world.step_cost + world.collision_penalty + 2 * world.shaping * far
    assert np.isfinite(float(reward_sum)) and abs(float(reward_sum)) <= 60 * bound


@pytest.mark.slow
@pytest.mark.parametrize("sampler,actions", [("bits", 4), ("bits", 8), ("randint", 4)])
def test_action_sampler_draws_every_action_for_every_env(sampler, actions):
    import jax

    draw, cut = load("env_throughput").action_sampler(1000, actions, sampler)
    drawn = cut(draw(jax.random.key(0)))
    assert drawn.shape == (1000,) and drawn.dtype == np.int32
    counts = np.bincount(np.asarray(drawn), minlength=actions)
    assert len(counts) == actions and counts.min() > 1000 / actions / 2  # all, about uniformly
