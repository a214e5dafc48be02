"""One writer per run folder: the lock file beside it (``gridnav.runfolder.RunLock``)."""

from __future__ import annotations

import json
import os

import pytest

from gridnav.runfolder import RunLock, _process_start


def _write_lock(path, pid, start):
    path.write_text(json.dumps({"pid": pid, "process_start": start, "started": "then"}))


def test_a_live_holder_is_named_and_the_lock_is_released_after(tmp_path):
    out = tmp_path / "run"
    with RunLock(out) as held:
        assert json.loads(held.path.read_text())["pid"] == os.getpid()
        _write_lock(held.path, os.getppid(), _process_start(os.getppid()))  # a live other run
        with pytest.raises(
            ValueError, match=rf"run is being written by gridnav PID {os.getppid()}"
        ):
            RunLock(out).__enter__()
    assert not (tmp_path / ".run.lock").exists()


def test_a_dead_or_reused_pid_or_unreadable_lock_is_taken_over(tmp_path):
    out, said = tmp_path / "run", []
    lock = tmp_path / ".run.lock"
    for pid, start in ((2**22 + 12345, None), (os.getppid(), "not-its-start-time")):
        _write_lock(lock, pid, start)
        with RunLock(out, said.append):
            assert json.loads(lock.read_text())["pid"] == os.getpid()
        assert said[-1] == f"taking over the lock of PID {pid}, which no longer runs"
    lock.write_text("{trunc")
    with RunLock(out, said.append):
        pass
    assert not lock.exists()
