"""Runs survive being killed: checkpoints at chunk boundaries, resume, byte-identical results."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gridnav.experiments.study import work_dir

RESULTS = ("episodes.parquet", "evaluation.parquet", "paths.json", "training.parquet")


def _command(out: Path, tensorboard: Path | None = None) -> list[str]:
    """The run every test here interrupts; ``tensorboard``: its chunks' event file there."""
    board = [] if tensorboard is None else ["--tensorboard", str(tensorboard)]
    return [
        sys.executable,
        "-m",
        "gridnav.cli",
        "train",
        "--algo",
        "dqn",
        "--map",
        "paper",
        "--experiments",
        "6",
        "--episodes",
        "150",
        "--seed",
        "3",
        "--out",
        str(out),
        "--no-progress",
        "--checkpoint-every",
        "0",
        "--chunk-steps",
        "100",
        *board,
    ]


def _env(cache: Path) -> dict:
    return {**os.environ, "GRIDNAV_CACHE_DIR": str(cache)}


def _run(out: Path, cache: Path, tensorboard: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        _command(out, tensorboard), env=_env(cache), capture_output=True, text=True, timeout=300
    )


def _chunks(tensorboard: Path) -> list[tuple[int, float]]:
    """``(env step, episodes done)`` at every chunk boundary that the one run writing into
    ``tensorboard`` ran (gridnav.experiments.tensorboard: one record per chunk it computed)."""
    from tensorboard.backend.event_processing import event_accumulator

    (events,) = (tensorboard / "dqn").glob("events.out.tfevents.*")
    acc = event_accumulator.EventAccumulator(str(events), size_guidance={"scalars": 0})
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars("dqn/episodes_done")]


def _checkpoint(out: Path) -> Path:
    return work_dir(out) / "checkpoints" / "dqn.npz"


def _wait_for_new_checkpoint(proc, path: Path, after: float, timeout: float = 120) -> bool:
    """True once ``path`` has been written after ``after`` (and the process still runs)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        if path.exists() and path.stat().st_mtime > after:
            return True
        time.sleep(0.02)
    raise AssertionError("no checkpoint was written in time")


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    """This module's XLA cache, empty at first: the reference run compiles every program and the
    runs after it load them, as a user's rerun would. Every kill still lands mid-training: each
    waits for a checkpoint written after the process started, i.e. after its compiles."""
    return tmp_path_factory.mktemp("xla")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache) -> Path:
    """The uninterrupted run (its chunks' event file in ``tb`` beside it)."""
    out = tmp_path_factory.mktemp("ref") / "run"
    done = _run(out, cache, out.parent / "tb")
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.slow
def test_sigkill_five_times_then_resume_gives_byte_identical_results(tmp_path, reference, cache):
    out = tmp_path / "run"
    rng = random.Random(1234)
    kills = []
    for _ in range(5):
        before = time.time()
        proc = subprocess.Popen(
            _command(out), env=_env(cache), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        if not _wait_for_new_checkpoint(proc, _checkpoint(out), before):
            proc.wait()
            break  # it finished before we could kill it: nothing left to interrupt
        delay = rng.uniform(0.0, 0.4)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills.append(round(delay, 3))
        assert not (out / "manifest.json").exists() or proc.returncode == 0
    assert len(kills) >= 3, f"only {len(kills)} kills landed during training"
    with np.load(_checkpoint(out), allow_pickle=False) as saved:
        done_iterations, chunk = int(saved["__iterations__"]), int(saved["__meta_chunk__"])
    assert done_iterations > 0 and done_iterations % chunk == 0, (done_iterations, chunk)
    done = _run(out, cache, tmp_path / "tb")
    assert done.returncode == 0, done.stderr
    assert "resuming the unfinished run" in done.stderr
    # The resumed run computed only the chunks after its checkpoint's: its first chunk is the
    # uninterrupted run's chunk number done_iterations / chunk + 1, and it ran the rest.
    finished = done_iterations // chunk
    everything, resumed = _chunks(reference.parent / "tb"), _chunks(tmp_path / "tb")
    assert 0 < finished < len(everything)
    assert resumed == everything[finished:]
    for name in RESULTS:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert not work_dir(out).exists()


# A background job of a non-interactive shell starts with SIGINT ignored, and a Python started
# that way never turns SIGINT into KeyboardInterrupt: run the CLI with the default handler put
# back, so the Ctrl-C tests behave alike wherever the test suite itself was started.
_INTERRUPTIBLE = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv = ['gridnav', *sys.argv[1:]]; runpy.run_module('gridnav.cli', run_name='__main__')"
)


def _interruptible(command: list[str]) -> list[str]:
    """``command`` (``python -m gridnav.cli ...``) with SIGINT raising KeyboardInterrupt."""
    assert command[1:3] == ["-m", "gridnav.cli"]
    return [command[0], "-c", _INTERRUPTIBLE, *command[3:]]


def _held(tmp_path: Path, cache: Path):
    """The env of a run that waits at its first chunk boundary (and before writing its results)
    until the test says go: the signal lands where the test wants, whatever the load."""
    folder = tmp_path / "hold"
    folder.mkdir()
    return {**_env(cache), "GRIDNAV_TEST_HOLD": str(folder)}, folder


def _wait_for(path: Path, proc, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f"the run ended before {path.name}"
        assert time.monotonic() < deadline, f"no {path.name} in time"
        time.sleep(0.01)


@pytest.mark.slow
def test_ctrl_c_mid_training_saves_a_checkpoint_and_says_how_to_resume(tmp_path, reference, cache):
    out = tmp_path / "run"
    env, hold = _held(tmp_path, cache)
    proc = subprocess.Popen(
        _interruptible(_command(out)),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(hold / "held", proc)  # certainly mid-training: the first chunk has just run
    proc.send_signal(signal.SIGINT)
    _wait_for(hold / "stopping", proc)  # the main thread took it and asked the learners to stop
    (hold / "go").touch()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "resume" in err and "Traceback" not in err
    assert _checkpoint(out).exists() and not out.exists()
    done = _run(out, cache)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    for name in RESULTS:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name


@pytest.mark.slow
def test_ctrl_c_after_the_last_chunk_finishes_the_run_and_exits_0(tmp_path, reference, cache):
    out = tmp_path / "run"
    env, hold = _held(tmp_path, cache)
    proc = subprocess.Popen(
        _interruptible(_command(out)),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(hold / "held", proc)
    (hold / "go").touch()  # let it train to the end
    _wait_for(hold / "trained", proc)  # every chunk has run; the results are not written yet
    proc.send_signal(signal.SIGINT)
    _wait_for(hold / "caught", proc)  # the handler that holds Ctrl-C while writing took it
    (hold / "go-write").touch()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "the run is finished" in err and "Traceback" not in err
    for name in RESULTS:
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert not work_dir(out).exists()


def test_a_different_config_refuses_to_resume_and_names_the_field(tmp_path):
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.study import prepare_work

    work = work_dir(tmp_path / "run")
    a = StudyConfig(methods=("random",), protocol=ProtocolConfig(2, 3, 0))
    assert prepare_work(work, a) is False
    (work / "checkpoints" / ".random.npz.abc.tmp").write_bytes(b"half")
    assert prepare_work(work, a) is True
    assert not (work / "checkpoints" / ".random.npz.abc.tmp").exists()  # stale temp cleaned
    b = StudyConfig(methods=("random",), protocol=ProtocolConfig(2, 4, 0))
    with pytest.raises(ValueError, match=r"differs in protocol\.episodes"):
        prepare_work(work, b)


def test_a_run_killed_while_making_its_work_folder_leaves_none_a_rerun_refuses(
    tmp_path, monkeypatch
):
    """The work folder is built under another name and renamed into place: a kill before the
    rename (here: the config's write fails) leaves no work folder without a config, which
    every rerun would refuse, and the next start builds it afresh."""
    from gridnav import runfolder
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.study import prepare_work

    work = work_dir(tmp_path / "run")
    config = StudyConfig(methods=("random",), protocol=ProtocolConfig(2, 3, 0))
    write_json = runfolder.write_json

    def killed(path, data):
        raise KeyboardInterrupt  # stands in for SIGKILL between the mkdir and the config

    monkeypatch.setattr(runfolder, "write_json", killed)
    with pytest.raises(KeyboardInterrupt):
        prepare_work(work, config)
    assert not work.exists()
    monkeypatch.setattr(runfolder, "write_json", write_json)
    assert prepare_work(work, config) is False  # the half-built folder is swept away
    assert (work / "config.json").is_file() and (work / "checkpoints").is_dir()
    assert [p.name for p in work.parent.iterdir()] == [work.name]


@pytest.mark.slow
def test_a_corrupt_or_foreign_checkpoint_is_refused_naming_the_file(tmp_path):
    import numpy as np

    from gridnav.agents.random_policy import RandomPolicy
    from gridnav.experiments import runner
    from gridnav.experiments.checkpoint import save_state
    from gridnav.world.env import GridNavEnv
    from gridnav.world.maps import GridMap

    grid_map = GridMap(np.zeros((4, 4), bool), (0, 0), (3, 3))
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    learner = RandomPolicy(env)
    bad = tmp_path / "random.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ValueError, match=r"checkpoint: .*random\.npz cannot be read"):
        runner.train(learner, params, 2, 3, checkpoint=bad)
    save_state(bad, {"x": np.zeros(3)}, 5, {"learner": "random", "chunk": 125})
    with pytest.raises(ValueError, match=r"random\.npz lacks leaf "):
        runner.train(learner, params, 2, 3, checkpoint=bad)
    save_state(bad, {"x": np.zeros(3)}, 5, {"learner": "dqn", "chunk": 125})
    with pytest.raises(ValueError, match=r"written for learner 'dqn', this run has 'random'"):
        runner.train(learner, params, 2, 3, checkpoint=bad)


@pytest.mark.slow
def test_eval_reloads_saved_policies_and_refuses_mismatched_files(tmp_path):
    import numpy as np
    import pyarrow.parquet as pq

    from gridnav.cli import main

    layout = "...G\n.#..\n....\nS...\n"
    (tmp_path / "tiny.txt").write_text(layout)
    out = tmp_path / "run"
    args = [
        "train",
        "--algo",
        "qlearning",
        "--map",
        str(tmp_path / "tiny.txt"),
        "--experiments",
        "3",
        "--episodes",
        "40",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    table = pq.read_table(out / "eval-tiny" / "evaluation.parquet").to_pydict()
    trained = pq.read_table(out / "evaluation.parquet").to_pydict()
    assert table["episode"] == [0, 0, 0, 1, 1, 1]
    assert table["path_length"][:3] == trained["path_length"]  # the same greedy policy
    # A policy file from another map size: the table does not fit, and the error says so.
    np.savez(out / "policies" / "qlearning.npz", **{"['table']": np.zeros((3, 9, 4), np.float32)})
    with pytest.raises(ValueError, match=r"qlearning\.npz array \['table'\] has shape \(3, 9, 4\)"):
        from gridnav.experiments.evaluate import evaluate_run

        evaluate_run(out)
    (out / "policies" / "qlearning.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"qlearning\.npz cannot be read"):
        evaluate_run(out)


@pytest.mark.slow
def test_one_writer_per_run_folder_and_a_killed_run_s_lock_is_taken_over(tmp_path, cache):
    from conftest import assert_one_error_line, run_cli

    out = tmp_path / "run"
    lock = tmp_path / ".run.lock"
    env, hold = _held(tmp_path, cache)  # the first run waits mid-training: alive, holding the lock
    proc = subprocess.Popen(
        _command(out), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    _wait_for(hold / "held", proc)
    assert lock.exists(), "the first run never took the lock"
    second = run_cli(*_command(out)[3:])  # the same command, in this process
    assert_one_error_line(second, f"PID {proc.pid}", "being written")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert lock.exists()  # a killed run cannot remove its lock ...
    done = _run(out, cache)  # ... and the next run takes it over
    assert done.returncode == 0, done.stderr
    assert f"taking over the lock of PID {proc.pid}" in done.stderr
    assert not lock.exists() and (out / "manifest.json").exists()
