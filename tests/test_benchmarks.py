"""Smoke test of benchmarks/vs_sb3.py and checks of its report helpers."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def load(name: str):
    """Import a benchmark script by path (benchmarks/ is not a package)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


def test_wilson_interval_known_values():
    vs = load("vs_sb3")
    p, lo, hi = vs.wilson_interval(3, 3)
    assert p == 1.0 and hi == 1.0
    assert lo == pytest.approx(0.4385, abs=1e-3)  # z^2 / (n + z^2) for n = 3
    p, lo, hi = vs.wilson_interval(0, 10)
    assert p == 0.0 and lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)
    assert all(math.isnan(x) for x in vs.wilson_interval(0, 0))


def test_t_interval_known_values():
    vs = load("vs_sb3")
    mean, lo, hi = vs.t_interval([1.0, 2.0, 3.0])
    # t(0.975, 2) = 4.3027, sd = 1, n = 3
    assert mean == 2.0
    assert hi - mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert lo == pytest.approx(2 * mean - hi)
    assert vs.t_interval([5.0]) == (5.0, 5.0, 5.0)
    assert vs.fmt_mean_ci([5.0]) == "5.0 (n = 1)"


def test_update_section_keeps_the_other_sections(tmp_path):
    vs = load("vs_sb3")
    path = tmp_path / "B.md"
    vs.update_section(path, "one", "first")
    vs.update_section(path, "two", "second")
    vs.update_section(path, "one", "first, again")
    text = path.read_text()
    assert text.startswith("# gridnav benchmarks")
    assert "first, again" in text and "second" in text
    assert "first\n" not in text
    assert text.index("first, again") < text.index("second")
    assert text.count("<!-- begin one -->") == 1


def test_md_table_aligns_numbers_right():
    vs = load("vs_sb3")
    table = vs.md_table(["name", "s"], [["a", "1.5"], ["b", "12 [3, 4]"]])
    lines = table.splitlines()
    assert lines[1] == "| --- | ---: |"
    assert lines[3] == "| b | 12 [3, 4] |"


def test_lr_schedule_matches_gridnav_decay():
    vs = load("vs_sb3")
    schedule = vs.linear_lr_with_floor(1e-3, 0.1, decay_steps=1000, total_steps=10_000)
    assert schedule(1.0) == pytest.approx(1e-3)
    assert schedule(0.95) == pytest.approx(1e-3 * (1 - 0.9 * 0.5))  # step 500 of 1000
    assert schedule(0.5) == pytest.approx(1e-4)  # past the decay: the floor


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
    assert model.exploration_schedule(1.0 - d.eps_decay_steps / total) == pytest.approx(d.eps_end)
    assert model.exploration_schedule(1.0) == pytest.approx(d.eps_start)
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


@pytest.mark.slow
def test_vs_sb3_main_smoke(tmp_path):
    pytest.importorskip("stable_baselines3")
    vs = load("vs_sb3")
    out = tmp_path / "BENCHMARKS.md"
    # DQN only keeps it short (one gridnav compile); the PPO settings are checked above.
    argv = ["--k", "1", "--episodes", "3", "--experiments", "1", "--out", str(out)]
    res = vs.main([*argv, "--algos", "dqn", "--matmul-repeats", "2"])
    for algo in ("dqn",):
        for variant in ("default", "gridnav"):
            (e,) = res["sb3"][algo][variant].experiments
            assert e.episodes == 3
            assert 3 <= e.env_steps <= 3 * 200
            assert 0 <= e.collisions <= e.env_steps
            assert e.seconds > 0
        (g,) = res["gn_k"][algo].experiments
        assert g.episodes == 3 and g.env_steps >= 3
        assert res["gn_n"][algo] is res["gn_k"][algo]
    text = out.read_text()
    assert "## gridnav vs Stable-Baselines3" in text
    assert "SB3 DQN, gridnav" in text and "gridnav DQN, N = 1" in text
    assert "extrapolated from K = 1" in text
    assert "numpy 1024x1024" in text
