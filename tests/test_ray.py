"""gridnav suite --executor ray: the local executor's work unit as Ray tasks, the same files.

The slow test starts a real Ray cluster on this machine (a head with no CPU and two one-CPU
worker nodes, each its own raylet), runs a 4-batch suite through the CLI joined to it by
``--address``, kills one worker node while its batch trains, and asserts that the suite still
finishes with every file equal to the local executor's.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.suite import SuiteConfig, run_suite

# Ray starts its processes by fork and exec; JAX warns about any fork of a threaded process
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")

# two shapes x two learners: four batches, four Ray tasks
MAPS = ("family:random:6x6:1:density=0.1", "family:trap:6x6:0", "family:maze:7x7:0")
SUITE = """\
name = "ray"
maps = ["family:random:6x6:1:density=0.1", "family:trap:6x6:0", "family:maze:7x7:0"]
methods = ["dqn", "qlearning", "astar"]
[protocol]
experiments = 3
episodes = 40
seed = 2
"""


def _config() -> SuiteConfig:
    study = StudyConfig(methods=("dqn", "qlearning", "astar"), protocol=ProtocolConfig(3, 40, 2))
    return SuiteConfig(maps=MAPS, study=study, name="ray")


def _quiet(_):
    pass


def _differences(a: Path, b: Path) -> list[str]:
    """Files of ``a`` missing from ``b`` or with other bytes (manifests hold wall times)."""
    bad = []
    for p in sorted(a.rglob("*")):
        if p.is_file() and p.name != "manifest.json":
            q = b / p.relative_to(a)
            if not q.is_file() or q.read_bytes() != p.read_bytes():
                bad.append(str(p.relative_to(a)))
    return bad


@pytest.fixture(scope="module")
def local_suite(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "suite"
    run_suite(_config(), out, progress=False, log=_quiet)
    return out


def test_the_ray_executor_writes_the_local_executor_s_files(local_suite, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        said = []
        run_suite(_config(), tmp_path / "suite", progress=False, log=said.append, executor="ray")
    finally:
        ray.shutdown()
    files = list(local_suite.rglob("*.parquet"))
    assert len(files) == 1 + 2 * len(MAPS)  # the tidy table, and each map's two tables
    assert _differences(local_suite, tmp_path / "suite") == []
    assert _differences(tmp_path / "suite", local_suite) == []


def test_a_rerun_on_ray_skips_the_batches_already_done(local_suite, tmp_path, monkeypatch):
    """Done files in the work folder are loaded, never sent to Ray again."""
    from gridnav.experiments import raycluster

    ray = pytest.importorskip("ray")
    sent = []
    real = raycluster.stream

    def counting(ray_, fn, calls, on_done, *a, **k):
        sent.extend(calls)
        return real(ray_, fn, calls, on_done, *a, **k)

    monkeypatch.setattr(raycluster, "stream", counting)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "suite"
        work = out.parent / f".{out.name}.partial" / "checkpoints"

        # a suite stopped after its first batch: run it on Ray with the others' tasks failing
        def first_only(ray_, fn, calls, on_done, *a, **k):
            key = sorted(calls)[0]
            real(ray_, fn, {key: calls[key]}, on_done, *a, **k)
            raise KeyboardInterrupt

        monkeypatch.setattr(raycluster, "stream", first_only)
        from gridnav.experiments.interrupts import StudyInterrupted

        with pytest.raises(StudyInterrupted, match="resume"):
            run_suite(_config(), out, progress=False, log=_quiet, executor="ray")
        assert len(list(work.glob("*.done.npz"))) == 1
        monkeypatch.setattr(raycluster, "stream", counting)
        run_suite(_config(), out, progress=False, log=_quiet, executor="ray")
    finally:
        ray.shutdown()
    assert len(sent) == 3  # four batches, one done before
    assert _differences(local_suite, out) == []


def test_ray_executor_bad_input_is_one_line(tmp_path, monkeypatch):
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE)
    r = run_cli("suite", "--suite", str(suite), "--executor", "dask", "--out", str(tmp_path / "o"))
    assert_one_error_line(r, "executor: got 'dask', allowed one of local, ray")
    r = run_cli("suite", "--suite", str(suite), "--address", "auto", "--out", str(tmp_path / "o"))
    assert_one_error_line(r, "address: got 'auto', allowed only with executor ray")
    assert not (tmp_path / "o").exists()


def test_an_unreachable_address_is_refused_within_seconds(tmp_path):
    import socket

    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE)
    t0 = time.monotonic()
    r = run_cli(
        "suite", "--suite", str(suite), "--executor", "ray", "--address", f"127.0.0.1:{port}",
        "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert time.monotonic() - t0 < 30
    assert_one_error_line(r, f"address: got '127.0.0.1:{port}', but nothing answers there")
    assert not (tmp_path / "o").exists()


def test_without_ray_installed_the_error_names_the_extra(tmp_path, monkeypatch):
    import builtins

    from gridnav.experiments import raycluster

    real_import = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError, match=r"Ray is not installed.*gridnav\[ray\]"):
        raycluster.ray_init(None)


# --- a real cluster, a worker lost -------------------------------------------------------------


def _suite_command(suite: Path, out: Path, address: str) -> list[str]:
    return [
        sys.executable, "-m", "gridnav.cli", "suite", "--suite", str(suite), "--out", str(out),
        "--no-progress", "--executor", "ray", "--address", address,
    ]  # fmt: skip


@pytest.mark.slow
def test_a_suite_on_a_local_cluster_survives_a_lost_worker(local_suite, tmp_path):
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    # the test's cluster and the driver it starts agree to run without an auth token
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    suite = tmp_path / "suite.toml"
    suite.write_text(SUITE)
    out = tmp_path / "suite"
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False}
    )
    try:
        workers = [cluster.add_node(num_cpus=1) for _ in range(2)]
        cluster.wait_for_nodes()
        driver = subprocess.Popen(
            _suite_command(suite, out, cluster.address),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        # kill a worker once the driver has sent the batches, before any has come back
        work = out.parent / f".{out.name}.partial" / "checkpoints"
        deadline = time.monotonic() + 120
        while not work.is_dir() and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the tasks are compiling or training now
        done_before = len(list(work.glob("*.done.npz")))
        cluster.remove_node(workers[0], allow_graceful=False)
        stdout, stderr = driver.communicate(timeout=600)
    finally:
        cluster.shutdown()
    assert driver.returncode == 0, stderr[-2000:]
    assert done_before < 4  # the worker was lost with work still to do
    assert _differences(local_suite, out) == []  # the CLI adds the report beside them


# --- navigator eval ------------------------------------------------------------------------------


def test_navigator_eval_on_ray_gives_the_local_table(tmp_path):
    """Each family x size is a task; the table and its figure are the local executor's."""
    ray = pytest.importorskip("ray")

    args = ["navigator", "eval", "--families", "maze,trap", "--sizes", "8", "--per-cell", "6"]
    local = run_cli(*args, "--out", tmp_path / "local")
    assert local.code == 0, local.err
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_cli(*args, "--out", tmp_path / "ray", "--executor", "ray")
    finally:
        ray.shutdown()
    assert remote.code == 0, remote.err
    for name in ("eval.csv", "eval.png"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()
    csv = (tmp_path / "local" / "eval.csv").read_text().splitlines()
    assert len(csv) == 1 + 2 * 2  # a header, then navigator and Sensing A* per cell
    assert [line.split(",")[1] for line in csv[1:]] == ["maze 8x8"] * 2 + ["trap 8x8"] * 2


def test_navigator_eval_refuses_a_bad_executor(tmp_path):
    r = run_cli("navigator", "eval", "--executor", "spark", "--out", tmp_path / "o")
    assert_one_error_line(r, "executor: got 'spark', allowed one of local, ray")
    assert not (tmp_path / "o").exists()


# --- scenario ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_scenario_generalise_on_ray_gives_the_local_numbers(tmp_path):
    """Each map count is a task; generalise.json is the local executor's, byte for byte."""
    from gridnav.experiments.scenarios import run_scenario

    ray = pytest.importorskip("ray")
    protocol = {"experiments": 2, "episodes": 6, "seed": 3, "train_maps": (2, 5)}
    run_scenario("generalise", tmp_path / "local", **protocol)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_scenario("generalise", tmp_path / "ray", **protocol, ray=ray)
    finally:
        ray.shutdown()
    local = (tmp_path / "local" / "generalise.json").read_bytes()
    assert (tmp_path / "ray" / "generalise.json").read_bytes() == local
    rows = __import__("json").loads(local)["by_train_maps"]
    assert [r["train_maps"] for r in rows] == [2, 5]


def test_scenario_refuses_a_bad_executor_before_any_work(tmp_path):
    r = run_cli("scenario", "generalise", "--executor", "mpi", "--out", tmp_path / "o")
    assert_one_error_line(r, "executor: got 'mpi', allowed one of local, ray")
    assert not (tmp_path / "o").exists()
