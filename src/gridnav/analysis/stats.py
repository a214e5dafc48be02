"""Statistics over a run folder: bootstrap confidence intervals, comparisons, the summary table.

Every interval is a 95 % percentile bootstrap over experiments (``scipy.stats.bootstrap``, seeded,
so the same data always give the same numbers). The unit of replication is the experiment: one
value per experiment and metric, never per episode.

A run folder holds ``config.json``, ``map.txt``, ``episodes.parquet``, ``evaluation.parquet``,
``paths.json`` and ``manifest.json``; :func:`load_run` reads and checks them, and every problem
with the folder is a ``ValueError`` whose one line names the file.
"""

from __future__ import annotations

import csv
import functools
import inspect
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridnav.agents.registry import PLANNERS, learner, learner_names

# ---------------------------------------------------------------------------------------------
# Methods and metrics
# ---------------------------------------------------------------------------------------------

PLANNER_LABELS = {"astar": "A*", "fewest_turns": "Fewest turns", "sensing": "Sensing A*"}
"""The planners' display names (a learner's is its registry record's ``label``)."""


TURN_AWARE = "turn-aware"
"""The folder, inside a run folder, of its turn-aware companion study (``gridnav reproduce
--turn-aware C``): the same protocol and seeds with the heading observed and a turn cost."""
TURN_AWARE_SUFFIX = "+turns"
"""What a companion learner's name gets in a merged run (``dqn`` -> ``dqn+turns``)."""
FINETUNED = "finetune"
"""The folder, inside a run folder, of its fine-tuned navigator (``gridnav train|reproduce
--init-from P``): a run folder of its own, the same map, protocol and seeds."""
FINETUNED_METHOD = "navigator_finetuned"
"""The fine-tuned navigator's method name in that folder's tables."""
OTHER_LABELS = {FINETUNED_METHOD: "Navigator, fine-tuned"}
"""Display names of methods that are neither a registered learner nor a planner."""


def method_label(method: str) -> str:
    """The display name of a method ("dqn" -> "DQN"); unknown methods are shown as given."""
    if method.endswith(TURN_AWARE_SUFFIX):
        return method_label(method[: -len(TURN_AWARE_SUFFIX)]) + " turn-aware"
    if method in learner_names():
        return learner(method).label
    return PLANNER_LABELS.get(method) or OTHER_LABELS.get(method, method)


def order_methods(methods) -> list[str]:
    """``methods`` in the house order: learners (each followed by its turn-aware companion),
    then planners, then any others sorted."""
    known = []
    for m in learner_names() + PLANNERS:  # the house order: the registry's
        known += [x for x in (m, m + TURN_AWARE_SUFFIX) if x in methods]
    return known + sorted(m for m in set(methods) if m not in known)


# The metric registry is the run folder's: one definition, in gridnav.runfolder.
from gridnav.runfolder import METRIC_BY_NAME, METRICS, Metric  # noqa: E402, F401

SUMMARY_COLUMNS = (
    "method",
    "metric",
    "n",
    "mean",
    "mean_lo",
    "mean_hi",
    "median",
    "median_lo",
    "median_hi",
    "iqm",
    "iqm_lo",
    "iqm_hi",
)
COMPARISON_COLUMNS = (
    "metric",
    "a",
    "b",
    "better",
    "n_a",
    "n_b",
    "mean_a",
    "mean_b",
    "p_value",
    "prob_improvement",
)

DEFAULT_RESAMPLES = 2000
CONFIDENCE = 0.95

# ---------------------------------------------------------------------------------------------
# Point statistics and intervals
# ---------------------------------------------------------------------------------------------


def _sample(x) -> np.ndarray:
    """``x`` as a 1-D float array with NaNs dropped."""
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[~np.isnan(a)]


def iqm(x, axis=-1):
    """Interquartile mean: ``scipy.stats.trim_mean(x, 0.25)``.

    It sorts the sample, cuts ``floor(0.25 * n)`` values from each end and averages the rest, so
    for n = 8 it is the mean of the 3rd..6th values; for n < 4 nothing is cut and it is the mean.
    """
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


_STATISTICS = {
    "mean": lambda x, axis=-1: np.mean(x, axis=axis),
    "median": lambda x, axis=-1: np.median(x, axis=axis),
    "iqm": iqm,
}


@dataclass(frozen=True)
class Description:
    """Mean, median and IQM of one sample, each with a 95 % percentile bootstrap interval."""

    n: int
    """Number of values (NaNs dropped)."""
    mean: float
    mean_lo: float
    mean_hi: float
    median: float
    median_lo: float
    median_hi: float
    iqm: float
    iqm_lo: float
    iqm_hi: float

    def as_dict(self) -> dict:
        """The fields as a dict, in ``SUMMARY_COLUMNS`` order (without method and metric)."""
        return {k: getattr(self, k) for k in SUMMARY_COLUMNS[2:]}


def _rng_kwargs(seed: int) -> dict:
    from scipy.stats import bootstrap

    rng = np.random.default_rng(seed)
    name = "rng" if "rng" in inspect.signature(bootstrap).parameters else "random_state"
    return {name: rng}


def describe(x, seed: int = 0, n_resamples: int = DEFAULT_RESAMPLES) -> Description:
    """Mean, median and IQM of ``x`` with 95 % percentile bootstrap intervals (over its values).

    NaNs are dropped first (``n`` counts what is left). A constant sample or a single value gives
    a zero-width interval at the value; an empty sample gives ``n = 0`` and NaN everywhere.
    Each statistic is resampled with a generator seeded by ``seed``, so results are
    deterministic and the three statistics see the same resamples.
    """
    from scipy.stats import bootstrap

    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 1:
        raise ValueError(f"n_resamples: got {n_resamples!r}, allowed an integer >= 1")
    a = _sample(x)
    out = {"n": int(a.size)}
    for name, fn in _STATISTICS.items():
        if a.size == 0:
            point = lo = hi = math.nan
        else:
            point = float(fn(a))
            if a.size == 1 or np.all(a == a[0]):
                lo = hi = point
            else:
                res = bootstrap(
                    (a,),
                    fn,
                    n_resamples=n_resamples,
                    confidence_level=CONFIDENCE,
                    method="percentile",
                    vectorized=True,
                    **_rng_kwargs(seed),
                )
                lo = float(res.confidence_interval.low)
                hi = float(res.confidence_interval.high)
        out[name], out[f"{name}_lo"], out[f"{name}_hi"] = point, lo, hi
    return Description(**out)


@dataclass(frozen=True)
class Comparison:
    """Method ``a`` against method ``b`` on one metric."""

    n_a: int
    n_b: int
    p_value: float
    """Two-sided Mann-Whitney U test (``scipy.stats.mannwhitneyu``); 1.0 when every value ties."""
    prob_improvement: float
    """P(a better than b) + 0.5 P(a = b) over all pairs (one value of each)."""


def compare(a, b, better: str = "lower") -> Comparison:
    """Mann-Whitney U p-value (two-sided) and the probability that ``a`` improves on ``b``.

    With ``better="lower"`` (collisions, path length, turns) the probability of improvement is
    ``P(a < b) + 0.5 P(a = b)``; with ``better="higher"`` (success, return) it is
    ``P(a > b) + 0.5 P(a = b)``, both over all ``n_a * n_b`` pairs. 0.5 means no difference.
    NaNs are dropped; an empty side is an error.
    """
    from scipy.stats import mannwhitneyu

    if better not in ("lower", "higher"):
        raise ValueError(f"better: got {better!r}, allowed 'lower' or 'higher'")
    xa, xb = _sample(a), _sample(b)
    for name, s in (("a", xa), ("b", xb)):
        if s.size == 0:
            raise ValueError(
                f"{name}: got an empty sample (after dropping NaN), allowed >= 1 value"
            )
    diff = xa[:, None] - xb[None, :]
    wins = (diff < 0) if better == "lower" else (diff > 0)
    prob = float(wins.mean() + 0.5 * (diff == 0).mean())
    if np.all(diff == 0):
        p = 1.0
    else:
        p = float(mannwhitneyu(xa, xb, alternative="two-sided").pvalue)
        if math.isnan(p):
            p = 1.0
    return Comparison(int(xa.size), int(xb.size), p, prob)


def normal_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over axis 0 with a 95 % normal-approximation band: mean +/- 1.96 * SEM.

    ``values`` is f[N, T] (experiments x episodes, NaN where missing); returns three f[T]. With
    one experiment the band has zero width.
    """
    import warnings

    v = np.asarray(values, dtype=np.float64)
    count = np.sum(~np.isnan(v), axis=0)
    # a column with one value (or none) has no spread: its band is zero wide, said below
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(v, axis=0) if v.size else np.zeros(v.shape[1:])
        sd = np.nanstd(v, axis=0, ddof=1) if v.shape[0] > 1 else np.zeros(v.shape[1:])
        sem = np.where(count > 1, sd / np.sqrt(np.maximum(count, 1)), 0.0)
    return mean, mean - 1.96 * sem, mean + 1.96 * sem


# ---------------------------------------------------------------------------------------------
# Reading a run folder
# ---------------------------------------------------------------------------------------------

# The run-folder schema is the writer's: one definition, in gridnav.runfolder.
from gridnav.runfolder import (  # noqa: E402, F401
    EPISODE_COLUMNS,
    EVALUATION_COLUMNS,
    RUN_FILES,
    read_parquet,
)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


@dataclass(frozen=True, eq=False)
class Run:
    """A run folder read into memory (host-side NumPy; no pandas)."""

    path: Path
    """The run folder."""
    config: dict
    """The resolved config (``config.json``)."""
    grid_map: object
    """The map (``map.txt``) as a ``gridnav.world.maps.GridMap``."""
    episodes: dict
    """Column name -> array over the rows of ``episodes.parquet``."""
    evaluation: dict
    """Column name -> array over the rows of ``evaluation.parquet``."""
    paths: dict
    """Method -> list of paths, each a list of (x, y) cells (``paths.json``)."""
    manifest: dict
    """Versions, seeds and timings (``manifest.json``)."""

    @property
    def world(self):
        """The run's ``WorldConfig`` (the reward it trained under)."""
        from gridnav.validation import from_dict
        from gridnav.world.config import WorldConfig

        return from_dict(WorldConfig, dict(self.config.get("world") or {}), "world")

    @property
    def reward_note(self) -> str:
        """A short label for figures: the reward's potential, or ORACLE and what the learners
        were given beyond a robot's own information."""
        from gridnav.world.config import oracles_of

        world = self.world
        oracles = oracles_of(world, str(self.config.get("observation", "local")))
        if oracles:
            return "ORACLE: " + "; ".join(oracles)
        if not world.shaped:
            return "reward: sparse (no shaping); map-free learners"
        return f"reward: {world.potential} potential; map-free learners"

    # Cached: the report asks for these over a hundred times, and each scan of a study's
    # 200,000 episode rows costs milliseconds (the Run's tables are read once and never change).
    @functools.cached_property
    def learners(self) -> list[str]:
        """Methods with training episodes, in house order."""
        return order_methods(set(self.episodes["algorithm"].tolist()))

    @functools.cached_property
    def methods(self) -> list[str]:
        """Methods with an evaluation row, in house order."""
        return order_methods(set(self.evaluation["algorithm"].tolist()))

    def eval_column(self, method: str, column: str) -> np.ndarray:
        """``evaluation.parquet[column]`` of ``method``, ordered by experiment."""
        rows = np.flatnonzero(self.evaluation["algorithm"] == method)
        rows = rows[np.argsort(self.evaluation["experiment"][rows], kind="stable")]
        return self.evaluation[column][rows]

    def episode_matrix(self, method: str, column: str) -> np.ndarray:
        """``episodes.parquet[column]`` of ``method`` as f64[N, M] (experiment x episode).

        Row i is the i-th experiment present (sorted), column j episode j; NaN where missing.
        """
        rows = self.episodes["algorithm"] == method
        exp = self.episodes["experiment"][rows]
        ep = self.episodes["episode"][rows]
        vals = self.episodes[column][rows].astype(np.float64)
        experiments, exp_index = np.unique(exp, return_inverse=True)
        out = np.full((experiments.size, int(ep.max()) + 1 if ep.size else 0), np.nan)
        out[exp_index, ep] = vals
        return out


def _read_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: cannot be read as JSON ({_one_line(err)})") from None


def preload_arrow() -> None:
    """Import what reading a run folder imports on first use: pyarrow's ``to_numpy`` imports
    pandas where it is installed, so a process that will read a run imports both ahead, in
    time it would otherwise spend waiting (the figure worker, the report's preload)."""
    import contextlib

    import pyarrow.parquet  # noqa: F401

    with contextlib.suppress(ImportError):
        import pandas  # noqa: F401


def _read_table(path: Path, columns) -> dict:
    try:
        table = read_parquet(path)
    except Exception as err:  # pyarrow raises several unrelated types for a bad file
        raise ValueError(f"{path}: cannot be read as Parquet ({_one_line(err)})") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing)}; required {', '.join(columns)}"
        )
    if table.num_rows == 0:
        raise ValueError(f"{path}: has no rows; a run folder needs results")
    out = {}
    for c in columns:
        col = table.column(c)
        if c == "algorithm":
            out[c] = np.array([str(v) for v in col.to_pylist()], dtype=object)
        else:
            out[c] = np.asarray(col.to_numpy(zero_copy_only=False))
    return out


def load_run(run_dir) -> Run:
    """Read and check a run folder; any problem is a one-line ``ValueError`` naming the file."""
    from gridnav.world.mapfiles import parse_ascii

    if isinstance(run_dir, Run):
        return run_dir
    path = Path(run_dir)
    if not path.exists():
        raise ValueError(f"{path}: run folder does not exist")
    if not path.is_dir():
        raise ValueError(f"{path}: not a folder; allowed a run folder")
    if not any((path / f).exists() for f in ("episodes.parquet", "evaluation.parquet")):
        raise ValueError(
            f"{path}: no results in this folder (episodes.parquet and evaluation.parquet missing)"
        )
    for name in RUN_FILES:
        if not (path / name).is_file():
            raise ValueError(f"{path / name}: missing; a run folder holds {', '.join(RUN_FILES)}")
    config = _read_json(path / "config.json")
    if not isinstance(config, dict):
        raise ValueError(
            f"{path / 'config.json'}: got a {type(config).__name__}, allowed an object"
        )
    map_cfg = config.get("map")
    if isinstance(map_cfg, dict):  # {"name", "connectivity", ...}
        connectivity, map_name = map_cfg.get("connectivity", 4), map_cfg.get("name", "map")
    else:  # StudyConfig: "map" is the spec, connectivity a top-level field
        connectivity, map_name = config.get("connectivity", 4), Path(str(map_cfg or "map")).stem
    try:
        text = (path / "map.txt").read_text(encoding="utf-8")
        grid_map = parse_ascii(text, connectivity=connectivity, name=str(map_name))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"{path / 'map.txt'}: {_one_line(err)}") from None
    episodes = _read_table(path / "episodes.parquet", EPISODE_COLUMNS)
    evaluation = _read_table(path / "evaluation.parquet", EVALUATION_COLUMNS)
    paths = _read_json(path / "paths.json")
    if not isinstance(paths, dict) or not all(isinstance(v, list) for v in paths.values()):
        raise ValueError(f"{path / 'paths.json'}: allowed an object method -> list of paths")
    try:
        paths = {m: [[(int(c[0]), int(c[1])) for c in p] for p in ps] for m, ps in paths.items()}
    except (TypeError, ValueError, IndexError, KeyError):
        raise ValueError(f"{path / 'paths.json'}: a path is not a list of [x, y] cells") from None
    manifest = _read_json(path / "manifest.json")
    if not isinstance(manifest, dict):
        raise ValueError(f"{path / 'manifest.json'}: allowed a JSON object")
    return Run(path, config, grid_map, episodes, evaluation, paths, manifest)


def turn_aware_run(run: Run) -> Run | None:
    """The turn-aware companion study inside ``run`` (its :data:`TURN_AWARE` folder), or None
    when there is none; a companion with a different protocol is refused."""
    return inner_run(run, TURN_AWARE, "a companion")


def inner_run(run: Run, name: str, what: str) -> Run | None:
    """The run folder ``name`` inside ``run`` (a study beside it: the turn-aware companion, the
    fine-tuned navigator), or None when there is none; one of another map or protocol is
    refused, naming ``what`` it should be."""
    folder = run.path / name
    if not (folder / "evaluation.parquet").is_file():
        return None
    inner = load_run(folder)
    mine, theirs = run.config.get("protocol"), inner.config.get("protocol")
    if mine != theirs or run.config.get("map") != inner.config.get("map"):
        raise ValueError(
            f"{folder}: its map or protocol ({inner.config.get('map')}, {theirs}) differs "
            f"from the run's ({run.config.get('map')}, {mine}); allowed {what} of the "
            "same study (remove the folder or rerun it)"
        )
    return inner


def with_turn_aware(run: Run, companion: Run) -> Run:
    """``run`` with the learners of ``companion`` added under the names ``<learner>+turns``
    (episodes, greedy evaluations and paths), so figures and summaries treat them as methods
    of their own. The companion's planner rows are left out (the run has them)."""
    learners = set(companion.learners)

    def joined(mine: dict, theirs: dict) -> dict:
        keep = np.array([a in learners for a in theirs["algorithm"]], bool)
        added = {c: theirs[c][keep] for c in mine}
        added["algorithm"] = np.array([a + TURN_AWARE_SUFFIX for a in added["algorithm"]], object)
        return {c: np.concatenate([mine[c], added[c]]) for c in mine}

    episodes = joined(run.episodes, companion.episodes)
    evaluation = joined(run.evaluation, companion.evaluation)
    paths = dict(run.paths)
    paths.update({m + TURN_AWARE_SUFFIX: p for m, p in companion.paths.items() if m in learners})
    return Run(run.path, run.config, run.grid_map, episodes, evaluation, paths, run.manifest)


def turn_aware_view(run: Run):
    """``(companion, merged run, merged summary)`` of ``run``'s turn-aware companion
    (:func:`turn_aware_run`, :func:`with_turn_aware`, :func:`summarise`), or None without one:
    what Figure 4 and the report's section read, computed once per report."""
    companion = turn_aware_run(run)
    if companion is None:
        return None
    merged = with_turn_aware(run, companion)
    return companion, merged, summarise(merged)


# ---------------------------------------------------------------------------------------------
# Per-experiment values, the summary and the comparisons
# ---------------------------------------------------------------------------------------------


def metric_values(run: Run, method: str, metric: str) -> np.ndarray:
    """One value per experiment of ``metric`` for ``method`` (f64[n]); see ``METRICS``.

    Training metrics are empty for methods without training episodes (the planners); path
    metrics (``success_only``) keep only experiments whose greedy path reached the goal.
    """
    m = METRIC_BY_NAME.get(metric)
    if m is None:
        raise ValueError(f"metric: got {metric!r}, allowed one of {', '.join(METRIC_BY_NAME)}")
    if m.training and method not in run.learners:
        return np.zeros(0)
    if metric == "mean_return":
        return np.nanmean(run.episode_matrix(method, "return"), axis=1)
    values = run.eval_column(method, metric).astype(np.float64)
    if metric == "first_success_episode":
        values = values[values >= 0]
    if m.success_only:
        values = values[run.eval_column(method, "success").astype(bool)]
    return values


def summarise(run_dir, seed: int = 0, n_resamples: int = DEFAULT_RESAMPLES) -> list[dict]:
    """The summary table: one dict per method x metric, keys ``SUMMARY_COLUMNS``.

    Rows for a metric a method has no values for (training metrics of planners) are left out.
    """
    run = load_run(run_dir)
    rows = []
    for method in run.methods:
        for m in METRICS:
            if m.training and method not in run.learners:
                continue
            values = metric_values(run, method, m.name)
            d = describe(values, seed=seed, n_resamples=n_resamples)
            rows.append({"method": method, "metric": m.name, **d.as_dict()})
    return rows


def compare_learners(run_dir) -> list[dict]:
    """Every pair of learners (a before b in house order) on every metric, keys
    ``COMPARISON_COLUMNS``; ``prob_improvement`` is P(a better than b) + 0.5 P(tie)."""
    run = load_run(run_dir)
    learners = [m for m in run.learners if m in run.methods]
    rows = []
    for i, a in enumerate(learners):
        for b in learners[i + 1 :]:
            for m in METRICS:
                va, vb = metric_values(run, a, m.name), metric_values(run, b, m.name)
                if va.size == 0 or vb.size == 0:
                    p, prob = math.nan, math.nan
                else:
                    c = compare(va, vb, m.better)
                    p, prob = c.p_value, c.prob_improvement
                rows.append(
                    {
                        "metric": m.name,
                        "a": a,
                        "b": b,
                        "better": m.better,
                        "n_a": int(va.size),
                        "n_b": int(vb.size),
                        "mean_a": float(np.mean(va)) if va.size else math.nan,
                        "mean_b": float(np.mean(vb)) if vb.size else math.nan,
                        "p_value": p,
                        "prob_improvement": prob,
                    }
                )
    return rows


def _csv_cell(v) -> str:
    if isinstance(v, float | np.floating):
        return "nan" if math.isnan(v) else repr(round(float(v), 10))
    return str(v)


def write_csv(rows: list[dict], path, columns) -> Path:
    """Write ``rows`` as CSV with the given column order (floats rounded to 10 digits)."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_cell(r[c]) for c in columns])
    return path


def read_summary_csv(path) -> list[dict]:
    """Read a ``summary.csv`` back (numbers as float, ``n`` as int)."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        out = []
        for r in rows:
            d = {"method": r["method"], "metric": r["metric"], "n": int(r["n"])}
            d.update({c: float(r[c]) for c in SUMMARY_COLUMNS[3:]})
            out.append(d)
    except (OSError, KeyError, ValueError, TypeError) as err:
        raise ValueError(f"{path}: cannot be read as a summary table ({_one_line(err)})") from None
    return out
