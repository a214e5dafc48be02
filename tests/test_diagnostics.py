"""Training diagnostics: DQN and PPO report theirs for every chunk and every experiment into
``training.parquet``, the report draws them, and ``--tensorboard`` writes event files that
TensorBoard's own reader reads."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.agents.ppo import PPO
from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.study import run_study

TINY = """\
....G
.#...
.#.#.
.....
S....
"""
N, M, CHUNK = 4, 40, 300


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("diag")
    (base / "tiny.txt").write_text(TINY)
    config = StudyConfig(
        map=str(base / "tiny.txt"),
        methods=("dqn", "ppo", "qlearning"),
        protocol=ProtocolConfig(N, M, 0),
    )
    return run_study(
        config,
        base / "run",
        progress=False,
        log=lambda _: None,
        chunk_steps=CHUNK,
        tensorboard=base / "tb",
    )


def _table(run_dir):
    return pq.read_table(run_dir / "training.parquet").to_pydict()


@pytest.mark.slow
def test_every_chunk_and_every_experiment_has_every_diagnostic(run_dir):
    t = _table(run_dir)
    algo, name = np.asarray(t["algorithm"]), np.asarray(t["name"])
    exp, step = np.asarray(t["experiment"]), np.asarray(t["env_step"])
    episodes = pq.read_table(run_dir / "episodes.parquet").to_pydict()
    assert set(algo) == {"dqn", "ppo"}  # Q-learning has none
    for learner, names, per_iteration in (
        ("dqn", DQN.diagnostics, 2),
        ("ppo", PPO.diagnostics, 128),
    ):
        chunk_env_steps = (CHUNK // per_iteration) * per_iteration
        for e in range(N):
            rows = (algo == learner) & (exp == e)
            assert set(name[rows]) == set(names), (learner, e)
            counts = {n: int(np.sum(rows & (name == n))) for n in names}
            assert len(set(counts.values())) == 1, counts  # one value of each per chunk
            steps = np.unique(step[rows])
            assert len(steps) == counts[names[0]] and np.all(np.diff(steps) > 0)
            # a chunk per boundary: every full chunk advanced the same env steps ...
            assert np.all(np.diff(steps)[:-1] == chunk_env_steps), steps
            # ... and the last one came within a chunk of the experiment's total env steps (its
            # episodes' lengths): the iteration that fills the log makes no update, so a chunk
            # holding only that iteration records nothing
            sel = (np.asarray(episodes["algorithm"]) == learner) & (
                np.asarray(episodes["experiment"]) == e
            )
            total = int(np.sum(np.asarray(episodes["length"])[sel]))
            assert total - chunk_env_steps - per_iteration < steps[-1] < total + per_iteration


@pytest.mark.slow
def test_the_values_are_what_they_say(run_dir):
    t = _table(run_dir)
    values = {}
    for a, n, v in zip(t["algorithm"], t["name"], t["value"], strict=True):
        values.setdefault((a, n), []).append(v)
    assert all(math.isfinite(x) for vs in values.values() for x in vs)
    eps = np.asarray(values[("dqn", "epsilon")])
    default = DQNConfig()
    assert np.all((eps >= default.eps_end - 1e-6) & (eps <= 1.0)) and eps[0] > eps[-1]
    lr = np.asarray(values[("dqn", "learning_rate")])
    assert np.all((lr > 0) & (lr <= default.lr + 1e-9))
    assert min(values[("dqn", "td_loss")]) >= 0
    clip = np.asarray(values[("ppo", "clip_fraction")])
    assert np.all((clip >= 0) & (clip <= 1))
    assert min(values[("ppo", "approx_kl")]) >= -1e-6
    entropy = np.asarray(values[("ppo", "entropy")])
    assert np.all((entropy >= 0) & (entropy <= math.log(4) + 1e-5))
    assert max(values[("ppo", "explained_variance")]) <= 1.0


@pytest.mark.slow
def test_the_report_draws_them(run_dir):
    assert run_cli("report", str(run_dir)).code == 0
    assert (run_dir / "figures" / "fig7_training.png").is_file()
    assert "figures/fig7_training.png" in (run_dir / "report.md").read_text()


@pytest.mark.slow
def test_tensorboard_reads_the_event_files(run_dir):
    event_accumulator = pytest.importorskip(
        "tensorboard.backend.event_processing.event_accumulator"
    )
    for learner, names in (("dqn", DQN.diagnostics), ("ppo", PPO.diagnostics)):
        files = list((run_dir.parent / "tb" / learner).glob("events.out.tfevents.*"))
        assert len(files) == 1
        acc = event_accumulator.EventAccumulator(str(files[0]))
        acc.Reload()
        tags = set(acc.Tags()["scalars"])
        assert {f"{learner}/{n}" for n in names} <= tags
        assert f"{learner}/episodes_done" in tags
        done = acc.Scalars(f"{learner}/episodes_done")
        assert done[-1].value == N * M  # the last chunk: every episode of every experiment
        t = _table(run_dir)
        first = [
            v
            for a, n, s, v in zip(t["algorithm"], t["name"], t["env_step"], t["value"], strict=True)
            if a == learner and n == names[0]
        ]
        logged = acc.Scalars(f"{learner}/{names[0]}")
        # the logged curve is the mean over experiments of the parquet's values, per chunk
        assert len(logged) >= 1 and min(first) - 1e-6 <= logged[0].value <= max(first) + 1e-6


def test_a_tensorboard_folder_that_cannot_be_written_is_refused(tmp_path):
    (tmp_path / "tiny.txt").write_text(TINY)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    done = run_cli(
        "train",
        "--algo",
        "ppo",
        "--map",
        str(tmp_path / "tiny.txt"),
        "--experiments",
        "2",
        "--episodes",
        "3",
        "--out",
        str(tmp_path / "run"),
        "--tensorboard",
        str(blocker / "tb"),
    )
    assert_one_error_line(done, "tensorboard: got", "allowed a writable folder")
    assert not (tmp_path / "run").exists()
