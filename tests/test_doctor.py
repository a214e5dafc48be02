"""``gridnav doctor``: what the machine gives gridnav, printed without training or writing."""

from __future__ import annotations

import json

from conftest import run_cli


def test_doctor_reports_the_cpu_backend_cache_and_paper_study(tmp_path, monkeypatch):
    cache = tmp_path / "xla"
    (cache / "sub").mkdir(parents=True)
    (cache / "sub" / "program").write_bytes(b"x" * 2048)
    monkeypatch.setenv("GRIDNAV_CACHE_DIR", str(cache))
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    result = run_cli("doctor", "--json")
    assert result.code == 0, result.err
    data = json.loads(result.out)
    # a CPU-only machine: the CPU backend, its devices, no device memory to report
    assert data["jax"]["backend"] == "cpu"
    assert data["jax"]["devices"] and all(d["platform"] == "cpu" for d in data["jax"]["devices"])
    assert all("memory_gib" not in d for d in data["jax"]["devices"])
    assert data["environment"]["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"
    assert data["cache"] == {"folder": str(cache), "programs": 1, "mib": 0.0}
    assert data["paper_study"]["protocol"] == "100 x 500"
    assert data["paper_study"]["learners"] == ["dqn", "ppo", "qlearning", "random"]
    assert 1 < data["paper_study"]["training_state_mib"] < 8 * 1024
    assert data["machine"]["cores"] >= 1
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["program", "sub", "xla"]  # wrote none


def test_doctor_says_when_the_cache_is_off_or_not_made(tmp_path, monkeypatch):
    monkeypatch.setenv("GRIDNAV_CACHE_DIR", "")
    off = run_cli("doctor")
    assert off.code == 0 and "note: off (GRIDNAV_CACHE_DIR is empty)" in off.out
    monkeypatch.setenv("GRIDNAV_CACHE_DIR", str(tmp_path / "nowhere"))
    fresh = run_cli("doctor")
    assert fresh.code == 0 and "not made yet" in fresh.out
    assert not (tmp_path / "nowhere").exists()
