"""Single-map runs before and after the defaults that scale with the map, as one suite table.

    gridnav train --algo dqn --map family:maze:20x20:0 --experiments 20 \
        --out runs/scaling/dqn-maze20
    ...
    python benchmarks/map_defaults.py runs/scaling/* \
        --before docs/measured/suite-large-maps/suite_summary.csv \
        --out docs/measured/scaling/suite_summary.csv

Each RUN is a ``gridnav train`` run folder of one learner. Its row is labelled by its map and by
where its settings came from, read from its own files: ``map rule`` when its manifest records
the rule (``gridnav.experiments.scaling``), ``10x10 defaults`` when it was made before the rule
(no ``scaling`` in its manifest). ``--before`` adds, for the same maps, the rows of a saved
suite summary (the suite trained with the 10x10 defaults), labelled with its folder. The file
written has a suite's ``suite_summary.csv`` columns, so the docs render it like a suite's
(greedy successes out of the experiments and the mean length ratio of the successful paths);
a map row is written only where every method has a run.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def _given(config: dict, manifest: dict, every: bool = False) -> list[str]:
    """The run's world, learner and episode settings that are not their class defaults, as
    ``name value``: those the user gave, or with ``every`` also the rule's (marked
    ``(rule)``)."""
    from gridnav.experiments.config import StudyConfig, flatten

    settings = (manifest.get("scaling") or {}).get("settings", [])
    ruled = {s["name"] for s in settings if s["source"] == "rule"}
    # a setting the rule would set that the user gave: shown even at its class default (the
    # rule's value differs from it there)
    pinned = {s["name"] for s in settings if s["source"] == "user"}
    default = flatten(StudyConfig().to_dict())
    out = []
    for key, value in flatten(config).items():
        parts = key.split(".")
        if parts[0] == "algos" and parts[1] not in config.get("methods", []):
            continue
        name = ".".join(parts[-2:])
        if key == "protocol.episodes" and value != default.get(key):
            name = "protocol.episodes"  # a longer or shorter protocol: another row
        elif parts[0] not in ("world", "algos") or (
            value == default.get(key) and name not in pinned
        ):
            continue
        if name not in ruled:
            out.append(f"{name} {value}")
        elif every and parts[-1] not in REWARD_SETTINGS:  # those: _rule_reward
            out.append(f"{name} {value} (rule)")
    return out


def _label(run: Path, config: dict, manifest: dict, every: bool = False) -> str:
    """``MAP, map rule`` or ``MAP, 10x10 defaults``, then the settings the user gave (and with
    ``every`` the rule's that differ from the defaults)."""
    from gridnav.world.mapfiles import load_map

    name = load_map(config["map"], connectivity=config.get("connectivity", 4)).name
    words = [name, "map rule" if "scaling" in manifest else "10x10 defaults"]
    return ", ".join(words + _rule_reward(manifest) + _given(config, manifest, every))


REWARD_SETTINGS = ("potential", "count_bonus", "lr_final_fraction", "episodes")
"""The settings the rule gives on a misleading map (``gridnav.experiments.scaling``)."""


def _rule_reward(manifest: dict) -> list[str]:
    """The reward and episodes the rule gave the run (a misleading map's), as ``name value
    (rule)``: they tell its rows from those of a run under the default reward. The world's
    and the protocol's only, which every learner of a map shares (its count bonus and step
    size go with them)."""
    settings = (manifest.get("scaling") or {}).get("settings", [])
    return [
        f"{s['name']} {s['value']} (rule)"
        for s in settings
        if s["source"] == "rule"
        and s["name"].split(".")[0] in ("world", "protocol")
        and s["name"].split(".")[-1] in REWARD_SETTINGS
    ]


def run_rows(run: Path, every: bool = False) -> tuple[str, list[dict]]:
    """``(map label, rows)`` of one run folder's learners, in suite_summary.csv's shape."""
    import numpy as np

    from gridnav.analysis.stats import describe, load_run, metric_values
    from gridnav.analysis.suite_report import wilson

    config = json.loads((run / "config.json").read_text())
    manifest = json.loads((run / "manifest.json").read_text())
    label = _label(run, config, manifest, every)
    data = load_run(run)
    rows = []
    for method in data.learners:
        ok = data.eval_column(method, "success").astype(bool)
        k, n = int(ok.sum()), len(ok)
        lo, hi = wilson(k, n)
        ratio = describe(metric_values(data, method, "length_ratio"))
        coll = describe(metric_values(data, method, "train_collisions"))
        stats = {
            "success": (k / n, lo, hi, n),
            "length_ratio": (ratio.mean, ratio.mean_lo, ratio.mean_hi, k),
            "train_collisions": (coll.mean, coll.mean_lo, coll.mean_hi, n),
        }
        for metric, (value, low, high, count) in stats.items():
            rows.append(
                {
                    "map": label,
                    "family": "",
                    "size": f"{data.grid_map.width}x{data.grid_map.height}",
                    "method": method,
                    "metric": metric,
                    "n": count,
                    "value": value if not np.isnan(value) else "nan",
                    "lo": low,
                    "hi": high,
                }
            )
    return label, rows


def before_rows(path: Path, names: set[str], methods: set[str]) -> list[dict]:
    """The rows of a saved suite summary for the maps ``names`` and ``methods``."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["map"] in names and r["method"] in methods]
    for r in rows:
        r["map"] = f"{r['map']}, 10x10 defaults ({path.parent.name})"
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="gridnav train run folders")
    p.add_argument("--before", type=Path, default=None, help="a suite_summary.csv to add")
    p.add_argument("--out", type=Path, required=True, help="the suite_summary.csv to write")
    p.add_argument(
        "--every-setting",
        action="store_true",
        help="label each row with every setting off its default, the rule's too",
    )
    args = p.parse_args(argv)
    by_label: dict[str, list[dict]] = {}
    for run in sorted(r for r in args.runs if (r / "manifest.json").is_file()):
        label, rows = run_rows(run, args.every_setting)
        by_label.setdefault(label, []).extend(rows)
    methods = {r["method"] for rows in by_label.values() for r in rows}
    rows = []
    if args.before is not None:
        names = {label.split(", ")[0] for label in by_label}
        rows += before_rows(args.before, names, methods)
    for label in sorted(by_label):
        rows += by_label[label]
    complete = {
        r["map"] for r in rows if {q["method"] for q in rows if q["map"] == r["map"]} == methods
    }
    rows = sorted((r for r in rows if r["map"] in complete), key=lambda r: r["map"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    columns = ("map", "family", "size", "method", "metric", "n", "value", "lo", "hi")
    with open(args.out, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, columns, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    print(f"{len(complete)} map rows, {len(methods)} methods: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
