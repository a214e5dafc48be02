"""A suite on Ray against the local executor, and from one Ray worker to two, in one run.

    python benchmarks/ray_scaling.py [--experiments 20] [--episodes 200] [--repeats 3] [--write]

The suite: DQN on four random maps of four shapes (8x8, 8x9, 9x8, 9x9), so four batches of
about the same work, the unit both executors run. Each configuration runs ``--repeats`` times
into fresh folders, after one untimed run that fills the XLA cache (so every timed run loads
its programs, as a rerun does); the table gives the median wall of ``run_suite`` (the driver's
call: joining the cluster, sending the batches, writing the files), not the cluster's start.

- local: the local executor (one batch per core, in threads of this process).
- ray 2 workers: a cluster on this machine (``ray.cluster_utils.Cluster``: a head with no CPU
  and two worker nodes of one CPU, each its own raylet), each worker node pinned to its own
  core (``sched_setaffinity`` on its raylet, which its workers inherit).
- ray 1 worker: the same with one worker node, pinned to core 0.

Ratios are taken between medians of this run. Every Ray run's files are compared with the
local run's (byte for byte, the manifests aside). ``--write`` puts the table into
BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    load_average,
    machine_line,
    md_table,
    update_section,
    versions_line,
)

SHAPES = ("8x8", "8x9", "9x8", "9x9")
MAPS = tuple(f"family:random:{s}:{i}:density=0.2" for i, s in enumerate(SHAPES))


def _suite(experiments: int, episodes: int):
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.suite import SuiteConfig

    study = StudyConfig(methods=("dqn",), protocol=ProtocolConfig(experiments, episodes, 0))
    return SuiteConfig(maps=MAPS, study=study, name="ray-scaling")


def _same_files(a: Path, b: Path) -> bool:
    for p in a.rglob("*"):
        if p.is_file() and p.name != "manifest.json":
            q = b / p.relative_to(a)
            if not q.is_file() or q.read_bytes() != p.read_bytes():
                return False
    return True


def _timed(config, out: Path, **kw) -> float:
    from gridnav.experiments.suite import run_suite

    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    run_suite(config, out, progress=False, log=lambda _: None, **kw)
    return time.perf_counter() - t0


def _pin(node, core: int) -> None:
    raylets = node.all_processes.get("raylet", [])
    if not raylets:
        raise SystemExit("ray: the worker node has no raylet process to pin")
    for info in raylets:
        os.sched_setaffinity(info.process.pid, {core})


def _on_cluster(config, workers: int, repeats: int, root: Path, reference: Path) -> list[float]:
    import ray
    from ray.cluster_utils import Cluster

    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False}
    )
    try:
        for core in range(workers):
            _pin(cluster.add_node(num_cpus=1), core % (os.cpu_count() or 1))
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, log_to_driver=False)
        walls = []
        for i in range(repeats):
            out = root / f"ray{workers}-{i}"
            walls.append(_timed(config, out, executor="ray"))
            if not _same_files(reference, out):
                raise SystemExit(f"ray {workers} workers: files differ from the local run's")
        return walls
    finally:
        ray.shutdown()
        cluster.shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args()
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")  # the driver joins its own cluster
    warnings.filterwarnings("ignore", message=r"os\.fork", category=RuntimeWarning)
    config = _suite(args.experiments, args.episodes)
    root = Path(tempfile.mkdtemp(prefix="gridnav-ray-"))
    load_before = load_average()
    try:
        reference = root / "warm"
        _timed(config, reference)  # fills the XLA cache; untimed
        local = [_timed(config, root / f"local-{i}") for i in range(args.repeats)]
        two = _on_cluster(config, 2, args.repeats, root, reference)
        one = _on_cluster(config, 1, args.repeats, root, reference)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in (("local", local), ("two", two), ("one", one))}
    rows = [
        ["local executor", f"{med['local']:.1f}", ", ".join(f"{w:.1f}" for w in local), "1.00"],
        [
            "ray, 2 workers (one core each)",
            f"{med['two']:.1f}",
            ", ".join(f"{w:.1f}" for w in two),
            f"{med['two'] / med['local']:.2f}",
        ],
        [
            "ray, 1 worker (core 0)",
            f"{med['one']:.1f}",
            ", ".join(f"{w:.1f}" for w in one),
            f"{med['one'] / med['local']:.2f}",
        ],
    ]
    table = md_table(["executor", "median wall (s)", "runs (s)", "÷ local"], rows)
    body = f"""## A suite on Ray: against the local executor, and one worker against two

`python benchmarks/ray_scaling.py --experiments {args.experiments} --episodes {args.episodes} \
--repeats {args.repeats}{" --write" if args.write else ""}`: DQN on four random maps of four
shapes (four batches of about the same work), {args.experiments} experiments x {args.episodes}
episodes each, XLA cache warm; the wall of `run_suite`, not the cluster's start. Every Ray
run's files equal the local run's (checked in the run).

{table}

From 1 worker to 2: **{med["one"] / med["two"]:.2f}x**; ray with 2 workers against the local
executor on the same cores: **{med["two"] / med["local"]:.2f}x**. Load average before the run:
{load_before}.

{machine_line()}
{versions_line(("ray",))}
"""
    print(body)
    if args.write:
        update_section(_HERE.parent / "BENCHMARKS.md", "ray-scaling", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
