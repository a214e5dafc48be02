"""The paper's protocol on every map of a suite: N experiments x M episodes per learner per map.

Each map gets the settings ``gridnav train --map SPEC`` with the same options would give it: the
suite's, with the map's scaled defaults (:mod:`gridnav.experiments.scaling`) where the suite
does not set them. Maps of one shape (width, height, connectivity) whose settings agree train
together (:mod:`gridnav.experiments.suite_jobs`): their worlds are stacked on a map axis that
is folded into the experiment axis (experiment ``i`` of map ``g`` is row ``g * N + i``), so a
learner compiles one program per shape and setting, not per map. Experiment ``i`` of every map
starts from the key of experiment ``i`` of a single-map study, ``fold_in(key(seed), i)``, so a
suite's results on a map are the results of ``gridnav train`` on that map.

``run_suite(config, out)`` writes, into ``out``:

- ``maps/<map>/``: a complete run folder per map (the study's files: ``gridnav report`` works on
  it);
- ``evaluation.parquet``: the tidy table of all of them (``runfolder.SUITE_EVALUATION_SCHEMA``:
  map, family, size, method, experiment and the greedy-path metrics);
- ``maps.json``: each map's spec, family, size, start, goal, shortest length and the
  diagnostics the reading uses (:func:`map_facts`);
- ``suite.json`` (the resolved config) and ``manifest.json`` (provenance and timings per
  compiled batch).

Like a study, files are written to a work folder beside ``out`` and moved into place at the
end; checkpoints of every batch make an interrupted suite resumable (rerun the same command).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

from gridnav import runfolder
from gridnav.agents.registry import suite_methods
from gridnav.experiments.config import StudyConfig, flatten, read_config_file
from gridnav.experiments.suite_batch import (  # noqa: F401  (re-exported: the suite's API)
    batch_params,
    train_batch,
)

SIZES = ("10x10", "20x20")
DENSITIES = (0.1, 0.2, 0.3)
DEFAULT_MAPS = (
    "paper",
    *(f"family:random:10x10:0:density={d}" for d in DENSITIES),
    "family:maze:10x10:0",
    "family:rooms:10x10:0",
    "family:trap:10x10:0",
    "maze",
    "rooms",
    "trap",
    *(f"family:random:20x20:0:density={d}" for d in DENSITIES),
    "family:maze:20x20:0",
    "family:rooms:20x20:0",
    "family:trap:20x20:0",
)
"""The default suite: the procedural families at 10x10 and 20x20 (random obstacles at three
densities, a maze, rooms with doors, a concave trap), the paper's map and the bundled maze,
rooms and trap."""
MAX_MAPS = 256


def _default_study() -> StudyConfig:
    return StudyConfig(methods=suite_methods())


@dataclass(frozen=True)
class SuiteConfig:
    """A suite: maps, and one study config (world, methods, protocol, learners) for all."""

    maps: tuple[str, ...] = DEFAULT_MAPS
    """Map specs (those of ``--map``), each map at most once."""
    study: StudyConfig = field(default_factory=_default_study)
    """Everything but the map: the config each map's run folder records (with its map)."""
    name: str = "default"
    """A label for the report."""

    def __post_init__(self):
        maps = self.maps
        if isinstance(maps, str) or not isinstance(maps, list | tuple):
            raise ValueError(f"maps: got {maps!r}, allowed a list of map specs")
        if not maps:
            raise ValueError("maps: got none, allowed one or more map specs")
        if len(maps) > MAX_MAPS:
            raise ValueError(f"maps: got {len(maps)}, allowed at most {MAX_MAPS}")
        for spec in maps:
            if not isinstance(spec, str) or not spec.strip():
                raise ValueError(f"maps: got {spec!r}, allowed map specs (text)")
        repeated = sorted({s for s in maps if maps.count(s) > 1})
        if repeated:
            raise ValueError(f"maps: {repeated[0]!r} is listed twice, allowed each map once")
        object.__setattr__(self, "maps", tuple(maps))
        if not isinstance(self.study, StudyConfig):
            raise ValueError(f"study: got {self.study!r}, allowed a StudyConfig")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: got {self.name!r}, allowed a non-empty text")

    @property
    def protocol(self):
        return self.study.protocol

    @property
    def learners(self) -> tuple[str, ...]:
        return self.study.learners

    def map_config(self, spec: str) -> StudyConfig:
        """The study config of one map: what ``gridnav train --map SPEC`` with the same options
        would run (and what its run folder records)."""
        return dataclasses.replace(self.study, map=spec)

    def to_dict(self) -> dict:
        study = self.study.to_dict()
        del study["map"]
        return {"name": self.name, "maps": list(self.maps), **study}

    @classmethod
    def from_dict(cls, data: dict) -> SuiteConfig:
        """Inverse of :meth:`to_dict`: ``name``, ``maps`` and the study's keys but ``map``."""
        if not isinstance(data, dict):
            raise ValueError(f"suite: got {type(data).__name__}, allowed a table of settings")
        data = dict(data)
        if "map" in data:
            raise ValueError("map: not a suite setting; list the suite's maps in 'maps'")
        name = data.pop("name", "default")
        maps = data.pop("maps", DEFAULT_MAPS)
        if isinstance(maps, list | tuple):
            maps = tuple(m if isinstance(m, str) else map_entry_spec(m) for m in maps)
        study = StudyConfig.from_dict({"methods": list(suite_methods()), **data})
        return cls(maps=maps, study=study, name=name)

    def fingerprint(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def diff(self, other: SuiteConfig) -> list[str]:
        a, b = flatten(self.to_dict()), flatten(other.to_dict())
        return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


_SIZE = re.compile(r"(\d{1,3})x(\d{1,3})")


def map_entry_spec(entry) -> str:
    """The spec of a suite file's map table, ``{family = "maze", size = "10x10", seed = 3,
    ...layout parameters}``: ``family:maze:10x10:3[:k=v,...]``."""
    from gridnav.validation import choice
    from gridnav.world.families import FAMILIES

    if not isinstance(entry, dict):
        raise ValueError(f"maps: got {entry!r}, allowed a map spec or a table with a family")
    entry = dict(entry)
    if "family" not in entry:
        raise ValueError(f"maps: the table {entry!r} has no family; allowed {', '.join(FAMILIES)}")
    family = choice("family", entry.pop("family"), FAMILIES)
    size = entry.pop("size", "10x10")
    if not isinstance(size, str) or not _SIZE.fullmatch(size):
        raise ValueError(f"size: got {size!r}, allowed 'WxH' (e.g. '10x10' or '20x20')")
    seed = entry.pop("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: got {seed!r}, allowed an integer >= 0")
    params = ",".join(
        f"{k}={'x'.join(map(str, v)) if isinstance(v, list) else v}" for k, v in entry.items()
    )
    return f"family:{family}:{size}:{seed}" + (f":{params}" if params else "")


def _line_of(text: str, needle: str) -> int:
    """The 1-based line of ``text`` that first holds ``needle`` (1 if none does)."""
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return number
    return 1


def read_suite_file(path) -> SuiteConfig:
    """A suite from a TOML or JSON file: ``name``, ``maps`` (specs or family tables) and any
    study settings (``world``, ``protocol``, ``algos``, ``methods``, ...). Every map is loaded
    here, so a bad one is refused before anything runs, with the file and line."""
    path = Path(path)
    data = read_config_file(path)
    text = path.read_text(encoding="utf-8")
    maps = data.get("maps")
    if maps is None:
        raise ValueError(f"{path} line 1: maps: missing; allowed a list of map specs or tables")
    if not isinstance(maps, list):
        line = _line_of(text, "maps")
        raise ValueError(f"{path} line {line}: maps: got {maps!r}, allowed a list")
    specs = []
    for entry in maps:
        needle = entry if isinstance(entry, str) else str((entry or {}).get("family", entry))
        try:
            spec = entry if isinstance(entry, str) else map_entry_spec(entry)
            resolve_map(spec, data.get("connectivity", 4))
        except ValueError as err:
            raise ValueError(f"{path} line {_line_of(text, needle)}: {err}") from None
        specs.append(spec)
    try:
        return SuiteConfig.from_dict({**data, "maps": specs})
    except ValueError as err:
        key = str(err).split(":")[0].split(".")[-1]
        raise ValueError(f"{path} line {_line_of(text, key)}: {err}") from None


BUNDLED_SUITES = ("scale",)
"""Suite files shipped in ``gridnav/experiments/suites/`` (``--suite scale``)."""


def load_suite(which: str) -> SuiteConfig:
    """``default``, a bundled suite (``BUNDLED_SUITES``) or a suite file
    (:func:`read_suite_file`)."""
    if which == "default":
        return SuiteConfig()
    if which in BUNDLED_SUITES:
        return read_suite_file(Path(__file__).with_name("suites") / f"{which}.toml")
    if not which.lower().endswith((".toml", ".json")):
        raise ValueError(
            f"suite: got {which!r}, allowed 'default', 'scale' or a .toml or .json file"
        )
    return read_suite_file(which)


# ---------------------------------------------------------------------------------------------
# Maps
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SuiteMap:
    """One map of a suite."""

    spec: str
    grid_map: object  # GridMap
    family: str
    folder: str  # its run folder under maps/

    @property
    def name(self) -> str:
        return self.grid_map.name

    @property
    def size(self) -> str:
        return f"{self.grid_map.width}x{self.grid_map.height}"

    @property
    def shape(self) -> tuple[int, int, int]:
        g = self.grid_map
        return (g.width, g.height, g.connectivity)


def map_family(spec: str) -> str:
    """The family a spec belongs to: a procedural family's name (the bundled maze, rooms and
    trap are of those kinds), ``random`` for ``random:SEED``, ``paper``, ``movingai`` or
    ``file``."""
    if spec.startswith("family:"):
        return spec.split(":")[1]
    if spec.startswith("random:"):
        return "random"
    if spec.startswith("movingai:"):
        return "movingai"
    if spec in ("paper", "maze", "rooms", "trap"):
        return spec
    return "file"


def resolve_map(spec: str, connectivity: int = 4) -> SuiteMap:
    """Load one spec (a ``ValueError`` names what is wrong)."""
    from gridnav.world.mapfiles import load_map

    grid_map = load_map(spec, connectivity=connectivity)
    folder = re.sub(r"[^A-Za-z0-9._-]+", "_", grid_map.name).strip("._") or "map"
    return SuiteMap(spec, grid_map, map_family(spec), folder)


def resolve_maps(config: SuiteConfig) -> list[SuiteMap]:
    """Every map of the suite, with run folder names made unique."""
    maps, seen = [], {}
    for spec in config.maps:
        m = resolve_map(spec, config.study.connectivity)
        count = seen.get(m.folder, 0)
        seen[m.folder] = count + 1
        if count:
            m = dataclasses.replace(m, folder=f"{m.folder}-{count + 1}")
        maps.append(m)
    return maps


def shape_groups(maps: list[SuiteMap]) -> list[list[SuiteMap]]:
    """Maps of the same shape together (one compiled program each), in first-seen order."""
    groups: dict = {}
    for m in maps:
        groups.setdefault(m.shape, []).append(m)
    return list(groups.values())


def map_facts(m: SuiteMap) -> dict:
    """What ``maps.json`` records of a map: its layout, and diagnostics of why a map-free
    learner may find it hard, computed from the whole map for the report only (the learners
    never see them): ``detour`` (shortest length over the obstacle-free distance) and
    ``potential_minima`` (free cells other than the goal from which no move lowers the
    world's map-free potential: where greedy descent on it gets stuck) and ``misleading``
    (the share of cells where that potential points away from the true way,
    :func:`gridnav.world.misleading.misleading_fraction`: the map's rule reads it)."""
    from gridnav.world.misleading import misleading_fraction
    from gridnav.world.planners import potential_minima

    g = m.grid_map
    free_distance = _free_distance(g)
    return {
        "spec": m.spec,
        "name": m.name,
        "family": m.family,
        "size": m.size,
        "folder": m.folder,
        "width": g.width,
        "height": g.height,
        "connectivity": g.connectivity,
        "start": list(g.start),
        "goal": list(g.goal),
        "obstacles": int(g.num_obstacles),
        "optimal_length": int(g.optimal_length),
        "detour": round(g.optimal_length / max(free_distance, 1), 4),
        "potential_minima": len(potential_minima(g)),
        "misleading": round(misleading_fraction(g), 3),
    }


def _free_distance(g) -> int:
    dx, dy = abs(g.goal[0] - g.start[0]), abs(g.goal[1] - g.start[1])
    return dx + dy if g.connectivity == 4 else max(dx, dy)


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------


def run_suite(
    config: SuiteConfig,
    out,
    progress: bool = True,
    log=print,
    checkpoint_every_s: float = 15.0,
    chunk_steps: int = 2000,
    executor: str = "local",
    address: str | None = None,
) -> Path:
    """Run every method of ``config`` on every map into ``out`` (see the module docstring).

    ``executor="ray"`` trains each batch (one learner on the maps of one shape, the same unit
    as local) as a Ray task on the cluster at ``address`` (``"auto"``, ``HOST:PORT``, or None
    for a Ray started on this machine); each batch's results are written into the work folder
    as its task returns, so a rerun skips it, and the suite's files equal the local
    executor's."""
    from gridnav.experiments.raycluster import check_executor
    from gridnav.experiments.workfolder import check_output

    check_executor(executor, address)
    out = Path(out)
    state = check_output(out, config, "suite.json", runfolder.SUITE_FILES, kind="suite")
    if state == "finished":
        log(f"{out} already holds this finished suite; nothing to recompute")
        return out
    with runfolder.RunLock(out, log):
        run = (config, out, progress, log, checkpoint_every_s, chunk_steps)
        if executor == "local":
            return _run_suite_locked(*run)
        from gridnav.experiments.raycluster import connected

        with connected(address) as ray:
            return _run_suite_locked(*run, ray=ray)


def _run_suite_locked(
    config, out, progress, log, checkpoint_every_s, chunk_steps, ray=None
) -> Path:
    from gridnav.experiments import suite_jobs
    from gridnav.experiments.provenance import source_state
    from gridnav.experiments.workfolder import first_source, move_into_place, prepare_work, work_dir

    t_start, source = time.perf_counter(), source_state()
    maps = resolve_maps(config)
    groups = shape_groups(maps)
    resolved = suite_jobs.resolved_configs(config, maps)
    jobs = suite_jobs.make_jobs(config, groups, resolved)
    _check_suite(config, maps, jobs, resolved, log)
    work = work_dir(out)
    resumed = prepare_work(work, config, "suite.json")
    source = first_source(work, source)
    if resumed:
        log(f"resuming the unfinished suite in {work}")
    if ray is not None:  # then every batch is done, and the local pass below only loads them
        suite_jobs.train_ray(ray, jobs, work, progress, chunk_steps)
    local_bars = progress and ray is None
    trained = suite_jobs.train_jobs(jobs, work, local_bars, checkpoint_every_s, chunk_steps)
    timings = {
        job.label: suite_jobs.job_timing(job, results)
        for job, results in zip(jobs, trained, strict=True)
    }
    per_map = {m.folder: {} for m in maps}
    for job, results in zip(jobs, trained, strict=True):
        for m, result in zip(job.maps, results, strict=True):
            per_map[m.folder][job.learner] = result
    import shutil

    from gridnav.experiments.interrupts import finishing

    with finishing(log):  # every batch is trained: a Ctrl-C now no longer loses anything
        _write_suite(config, maps, per_map, work, timings, t_start, resumed, source, resolved)
        shutil.rmtree(work / "checkpoints", ignore_errors=True)
        move_into_place(work, out)
    return out


def _check_suite(config: SuiteConfig, maps, jobs, resolved: dict, log) -> None:
    """Every map's world passes the exact check, and the batches that may train at once fit in
    memory, before any training starts."""
    from gridnav.experiments.preflight import (
        batch_state_bytes,
        check_before_training,
        learner_flags,
        memory_limit,
    )
    from gridnav.parallel import workers
    from gridnav.world.env import GridNavEnv

    for m in maps:  # the exact check and each map's own study, alone
        study = resolved[m.folder][0]
        env = GridNavEnv.for_world(m.grid_map, study.world, study.observation)
        try:
            check_before_training(study, m.grid_map, env, lambda _: None)
        except ValueError as err:
            raise ValueError(f"map {m.spec!r}: {err}") from None
    # Up to workers() batches train at once on this machine (suite_jobs.train_jobs; on Ray each
    # task is one batch, so this bounds a worker of the same size too): the largest of them
    # bound the peak, not a whole shape group, which the rule may split into batches.
    sized = []
    for job in jobs:
        env = GridNavEnv.for_world(job.maps[0].grid_map, job.study.world, job.study.observation)
        need = batch_state_bytes(job.study, job.learner, env.observation_size, len(job.maps))
        sized.append((need, job))
    sized.sort(key=lambda x: -x[0])
    at_once = sized[: workers(len(jobs))]
    need, limit = sum(x[0] for x in at_once), memory_limit()
    if at_once and need > limit[0]:
        job = at_once[0][1]
        flags = learner_flags(job.learner, job.study.algos[job.learner])
        raise ValueError(
            f"experiments: the {len(at_once)} largest batches that train at once ("
            + ", ".join(f"{j.label} x {len(j.maps)} maps" for _, j in at_once)
            + f") need about {need / 1024**3:.1f} GiB of training state; allowed at most "
            f"{limit[1]}; lower it with {flags}, or GRIDNAV_WORKERS=1"
        )
    for oracle in config.study.oracles:  # said once here, not once per map
        log(f"note: ORACLE information for the learners: {oracle}")


def _write_suite(
    config,
    maps,
    per_map,
    work: Path,
    timings: dict,
    t_start: float,
    resumed: bool = False,
    source: dict | None = None,
    resolved: dict | None = None,
) -> None:
    """Each map's run folder, the tidy table, maps.json and the manifest (``source``: the code
    as the suite started, ``provenance.source_state``)."""
    from gridnav.experiments.provenance import manifest
    from gridnav.experiments.results import Results

    (work / "maps").mkdir(exist_ok=True)
    tidy = {c: [] for c in runfolder.SUITE_EVALUATION_COLUMNS}
    for m in maps:
        results = Results(m.grid_map)
        for name in config.learners:
            results.add_learner(name, per_map[m.folder][name])
        for name in config.study.planners:
            results.add_planner(name)
        folder = work / "maps" / m.folder
        folder.mkdir(exist_ok=True)
        map_config, scaling = resolved[m.folder]  # the map's config, its scaled defaults set
        results.write(folder, map_config)
        map_manifest = manifest(map_config, results.timings, t_start, source)
        map_manifest["scaling"] = scaling
        map_manifest["suite"] = {"fingerprint": config.fingerprint(), "batched": True}
        runfolder.write_json(folder / "manifest.json", map_manifest)
        for row in results.evaluation:
            for c in tidy:
                value = {"map": m.folder, "family": m.family, "size": m.size}.get(c)
                tidy[c].append(row["algorithm"] if c == "method" else row.get(c, value))
    runfolder.write_parquet(work / "evaluation.parquet", tidy, runfolder.SUITE_EVALUATION_SCHEMA)
    runfolder.write_json(work / "maps.json", [map_facts(m) for m in maps])
    runfolder.write_json(work / "suite.json", config.to_dict())
    man = manifest(config, {"batches": timings}, t_start, source)
    man["config_fingerprint"] = config.fingerprint()
    man["maps"] = len(maps)
    man["compiled_batches"] = len(timings)
    # wall_s is this process's; a resumed suite's batches may have trained in earlier ones
    man["resumed"] = resumed
    runfolder.write_json(work / "manifest.json", man)
