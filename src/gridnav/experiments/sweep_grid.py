"""A sweep file's grid: its TOML parsed and validated, expanded into cells (nothing runs here).

A sweep file (TOML) holds::

    base = "study.toml"                 # a config file, or a [base] table shaped like config.json
    metric = "train_collisions"         # optional: the metric of the report
    [axes]                              # dotted field names -> lists of values (grid product)
    "world.collision_penalty" = [0.1, 0.5]
    map = ["paper", "random:3"]
    [sample]                            # optional: n seeded random points (one per cell group)
    "algos.dqn.lr" = {low = 1e-4, high = 1e-2, n = 4, log = true, seed = 0}

The cells are the grid product of the axes times the sample points. Every cell's ``StudyConfig``
is built (and so validated) before anything runs; ``cell_id`` is a short hash of the cell's
overrides. :mod:`gridnav.experiments.sweep` runs the cells.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from gridnav import runfolder
from gridnav.experiments.config import StudyConfig, flatten, read_config_file
from gridnav.validation import suggest

MAX_CELLS = 64
"""Sweeps with more cells are refused unless ``yes=True``."""
SWEEP_KEYS = ("base", "axes", "sample", "metric")
SAMPLE_KEYS = ("low", "high", "n", "log", "seed")
DEFAULT_METRIC = "train_collisions"
METRICS = runfolder.EVALUATION_METRICS
"""The metrics a sweep summarises: the metric columns of every cell's ``evaluation.parquet``."""


@dataclass(frozen=True)
class Cell:
    """One cell of a sweep: its overrides of the base config and the resolved config."""

    cell_id: str
    """Short stable hash of ``overrides``."""
    overrides: dict
    """Dotted field name -> value, in axis order."""
    config: StudyConfig
    """The base config with the overrides applied (validated)."""


@dataclass(frozen=True)
class Sweep:
    """A parsed and validated sweep file."""

    base: dict
    """The base config as a dict (``StudyConfig.to_dict`` shape)."""
    fields: tuple[str, ...]
    """The swept dotted field names: the axes, then the sampled fields."""
    cells: tuple[Cell, ...]
    """Every cell, in grid order (first axis slowest), the sample innermost."""
    metric: str
    """The metric of the report."""


def valid_fields() -> dict:
    """Every dotted field name a sweep may vary -> its default value."""
    return flatten(StudyConfig().to_dict())


def _check_field(where: str, name, fields: dict) -> str:
    if not isinstance(name, str) or name not in fields:
        hint = suggest(name, list(fields))
        raise ValueError(
            f"{where}: unknown field {name!r}{hint}; allowed a dotted field of the study config "
            "such as map, world.collision_penalty, protocol.experiments or algos.dqn.lr"
        )
    return name


def _set(d: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        if not isinstance(d.get(k), dict):
            d[k] = {}
        d = d[k]
    d[keys[-1]] = value


def cell_id(overrides: dict) -> str:
    """A short stable hash of a cell's overrides (order of the keys does not matter)."""
    text = json.dumps(overrides, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _absolute_map(value, here: Path):
    """A relative map file that exists beside the sweep file becomes an absolute path."""
    if isinstance(value, str) and not Path(value).is_absolute() and (here / value).is_file():
        return str((here / value).resolve())
    return value


def _sample_values(name: str, spec, default) -> list:
    where = f"sample.{name}"
    if not isinstance(spec, dict):
        raise ValueError(
            f"{where}: got {spec!r}, allowed a table {{low, high, n, log = false, seed = 0}}"
        )
    for key in spec:
        if key not in SAMPLE_KEYS:
            hint = suggest(key, SAMPLE_KEYS)
            raise ValueError(
                f"{where}.{key}: unknown setting{hint}; allowed {', '.join(SAMPLE_KEYS)}"
            )
    for key in ("low", "high", "n"):
        if key not in spec:
            raise ValueError(f"{where}.{key}: missing; allowed {', '.join(SAMPLE_KEYS)}")
    low, high, n = spec["low"], spec["high"], spec["n"]
    log, seed = spec.get("log", False), spec.get("seed", 0)
    for key, val in (("low", low), ("high", high)):
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise ValueError(f"{where}.{key}: got {val!r}, allowed a finite number")
    if not low < high:
        raise ValueError(f"{where}: got low = {low!r}, high = {high!r}, allowed low < high")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CELLS * 16:
        raise ValueError(f"{where}.n: got {n!r}, allowed an integer in [1, {MAX_CELLS * 16}]")
    if not isinstance(log, bool):
        raise ValueError(f"{where}.log: got {log!r}, allowed true or false")
    if log and low <= 0:
        raise ValueError(f"{where}.low: got {low!r}, allowed a number > 0 when log = true")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.seed: got {seed!r}, allowed an integer >= 0")
    if isinstance(default, bool) or not isinstance(default, int | float | None):
        raise ValueError(f"{where}: {name} is not a number; allowed a numeric field")
    import numpy as np

    rng = np.random.default_rng(seed)
    u = rng.uniform(size=n)
    xs = np.exp(np.log(low) + u * np.log(high / low)) if log else low + u * (high - low)
    if default is None or isinstance(default, int):  # an integer field (max_steps: int | None)
        return [int(round(x)) for x in xs]
    return [float(f"{x:.6g}") for x in xs]


def load_sweep(sweep_file) -> Sweep:
    """Read and validate a sweep file; every cell's config is built (nothing runs)."""
    path = Path(sweep_file)
    data = read_config_file(path)
    return parse_sweep(data, here=path.resolve().parent)


def parse_sweep(data: dict, here: Path | None = None) -> Sweep:
    """Validate a sweep given as a dict (parsed TOML); relative paths start at ``here``."""
    here = Path(here) if here is not None else Path.cwd()
    for key in data:
        if key not in SWEEP_KEYS:
            hint = suggest(key, SWEEP_KEYS)
            raise ValueError(f"sweep.{key}: unknown setting{hint}; allowed {', '.join(SWEEP_KEYS)}")
    base_config = _parse_base(data.get("base", {}), here)
    metric = data.get("metric", DEFAULT_METRIC)
    if metric not in METRICS:
        hint = suggest(metric, METRICS)
        raise ValueError(f"metric: got {metric!r}{hint}, allowed one of {', '.join(METRICS)}")
    fields = valid_fields()
    axes, sample = data.get("axes", {}), data.get("sample", {})
    for name, table in (("axes", axes), ("sample", sample)):
        if not isinstance(table, dict):
            raise ValueError(f"{name}: got {table!r}, allowed a table of dotted field names")
    if not axes and not sample:
        raise ValueError("axes: got none, allowed one or more dotted fields with lists of values")
    grid = [_axis(name, values, fields, here) for name, values in axes.items()]
    sampled_names, points = _parse_sample(sample, grid, fields)
    n_cells = math.prod(len(v) for _, v in grid) * len(points)
    if n_cells > MAX_CELLS * 1000:
        raise ValueError(
            f"cells: the sweep has {n_cells} cells, allowed at most {MAX_CELLS * 1000}"
        )
    names = tuple(n for group, _ in grid for n in group) + tuple(sampled_names)
    base_dict = base_config.to_dict()
    cells = _build_cells(base_dict, grid, names, points, sampled_names, base_config.given)
    return Sweep(base_dict, names, cells, metric)


def _parse_base(base, here: Path) -> StudyConfig:
    """The base study: a config file (relative to ``here``) or a table shaped like config.json."""
    if isinstance(base, str):
        base_path = Path(base) if Path(base).is_absolute() else here / base
        try:
            base = read_config_file(base_path)
        except ValueError as e:
            raise ValueError(f"base: {e}") from None
        base_here = base_path.resolve().parent
    elif isinstance(base, dict):
        base_here = here
    else:
        raise ValueError(f"base: got {base!r}, allowed a config file path or a table of settings")
    base = copy.deepcopy(base)
    if "map" in base:
        base["map"] = _absolute_map(base["map"], base_here)
    try:
        return StudyConfig.from_dict(base)
    except ValueError as e:
        raise ValueError(f"base: {e}") from None


def _parse_sample(sample: dict, grid, fields: dict) -> tuple[list[str], list[tuple]]:
    """The sampled field names and the sample points (one tuple of values per point)."""
    if not sample:
        return [], [()]
    names, columns, sizes = [], [], set()
    for name, spec in sample.items():
        _check_field("sample", name, fields)
        if any(name in group for group, _ in grid):
            raise ValueError(f"sample.{name}: also an axis; allowed in one of axes or sample")
        vals = _sample_values(name, spec, fields[name])
        names.append(name)
        columns.append(vals)
        sizes.add(len(vals))
    if len(sizes) > 1:
        raise ValueError(
            f"sample: got n = {sorted(sizes)}, allowed the same n for every sampled field "
            "(each point sets all of them)"
        )
    return names, list(zip(*columns, strict=True))


def _given(name: str) -> str:
    """A swept field's name as ``StudyConfig.given`` names it (``algos.dqn.lr`` -> ``dqn.lr``)."""
    return name.removeprefix("algos.")


def _build_cells(
    base_dict: dict, grid, names, points, sampled_names, given=frozenset()
) -> tuple[Cell, ...]:
    """Every cell of the grid x sample, each with its validated config (duplicates dropped).
    A cell's given settings (``StudyConfig.given``) are the base's and the ones it sweeps; the
    map's scaled defaults apply to the rest."""
    cells, seen = [], set()
    for combo in itertools.product(*(v for _, v in grid), points):
        values = [v for group in combo[:-1] for v in group] + list(combo[-1])
        overrides = dict(zip(names, values, strict=True))
        d = copy.deepcopy(base_dict)
        for name, value in overrides.items():
            _set(d, name, value)
        try:
            config = StudyConfig.from_dict(d)
        except (ValueError, TypeError) as e:
            name = _culprit(overrides, base_dict)
            where = "axes" if name not in sampled_names else "sample"
            raise ValueError(
                f"{where}.{name}: value {overrides.get(name)!r} is refused ({e})"
            ) from None
        config = dataclasses.replace(config, given=given | {_given(n) for n in overrides})
        cid = cell_id(overrides)
        if cid in seen:  # two samples rounded to the same point
            continue
        seen.add(cid)
        cells.append(Cell(cid, overrides, config))
    return tuple(cells)


def _axis(name: str, values, fields: dict, here: Path) -> tuple[tuple[str, ...], list[tuple]]:
    """One axis of the grid: its field names and its values, each a tuple with one value per
    field. A key ``"a+b"`` ties fields: its values are lists ``[a_value, b_value]`` that change
    together (e.g. one exploration bonus per learner), not a product."""
    group = tuple(name.split("+"))
    for field in group:
        _check_field("axes", field, fields)
    if not isinstance(values, list):
        raise ValueError(f"axes.{name}: got {values!r}, allowed a list of values")
    if not values:
        raise ValueError(f"axes.{name}: got an empty list, allowed one or more values")
    raw = values
    if len(group) > 1:
        for val in values:
            if not isinstance(val, list) or len(val) != len(group):
                raise ValueError(
                    f"axes.{name}: got {val!r}, allowed a list of {len(group)} values "
                    f"(one per tied field)"
                )
        values = [tuple(val) for val in values]
    else:
        values = [(val,) for val in values]
    if "map" in group:
        i = group.index("map")
        values = [(*v[:i], _absolute_map(v[i], here), *v[i + 1 :]) for v in values]
    keys = [json.dumps(val, sort_keys=True) for val in values]
    if len(set(keys)) != len(keys):
        raise ValueError(f"axes.{name}: got {raw!r}, allowed each value at most once")
    return group, values


def _culprit(overrides: dict, base_dict: dict) -> str:
    """The first override that alone makes the base config invalid (else the first one)."""
    for name, value in overrides.items():
        d = copy.deepcopy(base_dict)
        _set(d, name, value)
        try:
            StudyConfig.from_dict(d)
        except (ValueError, TypeError):
            return name
    return next(iter(overrides))
