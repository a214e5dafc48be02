"""navigator eval --per-map: the per-map learners trained afresh on a sample of a cell's maps."""

from __future__ import annotations

import csv

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import assert_one_error_line, run_cli

from gridnav.experiments.navigator import evaluate, per_map


def test_the_sample_s_grid_maps_are_the_held_out_maps():
    """Same cells, start, goal and shortest length as the device's maps (the axes agree)."""
    batch = evaluate.held_out("rooms", 12, 5, "family")
    maps = per_map.grid_maps(batch, 3, "rooms-12x12")
    assert [m.name for m in maps] == ["rooms-12x12-0", "rooms-12x12-1", "rooms-12x12-2"]
    for i, m in enumerate(maps):
        assert (m.width, m.height) == (12, 12)
        assert np.array_equal(m.obstacles, np.asarray(batch.obstacles[i])[:12, :12])
        assert m.start == tuple(int(v) for v in np.asarray(batch.start[i]))
        assert m.optimal_length == int(batch.optimal[i])


@pytest.mark.slow
def test_per_map_rows_are_means_over_maps_of_the_suite_s_experiments(tmp_path):
    r = run_cli(
        "navigator", "eval", "--families", "maze", "--sizes", "8", "--per-cell", "4",
        "--no-baselines", "--per-map", "qlearning", "--per-map-maps", "3",
        "--per-map-experiments", "2", "--per-map-episodes", "60", "--out", tmp_path,
    )  # fmt: skip
    assert r.code == 0, r.err
    rows = list(csv.DictReader((tmp_path / "eval.csv").open()))
    assert [row["method"] for row in rows] == ["navigator", "qlearning_per_map"]
    row = rows[1]
    assert row["maps"] == "3"
    table = pq.read_table(tmp_path / "per-map" / "maze-8x8" / "suite" / "evaluation.parquet")
    t = table.to_pydict()
    assert sorted(set(t["map"])) == [f"maze-8x8-{i}" for i in range(3)]
    assert len(t["map"]) == 3 * 2  # maps x experiments
    by_map = {}
    for m, ok in zip(t["map"], t["success"], strict=True):
        by_map.setdefault(m, []).append(float(ok))
    expected = np.mean([np.mean(v) for v in by_map.values()])
    assert float(row["success"]) == round(expected, 4)
    assert float(row["success_lo"]) <= float(row["success"]) <= float(row["success_hi"])


def test_a_bad_per_map_learner_is_one_line_before_any_work(tmp_path):
    out = tmp_path / "o"
    r = run_cli("navigator", "eval", "--per-map", "dqn,sarsa", "--out", out)
    assert_one_error_line(r, "per-map: got 'sarsa', allowed one of")
    r = run_cli("navigator", "eval", "--per-map", "dqn", "--per-map-maps", "0", "--out", out)
    assert_one_error_line(r, "per-map-maps")
    assert not out.exists()


def test_per_map_episodes_hold_where_the_map_s_rule_would_double_them(tmp_path, monkeypatch):
    from gridnav.experiments import suite, suite_jobs
    from gridnav.experiments.scaling import scaled_config

    seen = {}

    def fake_run_suite(config, out, **_):
        seen["config"] = config
        raise RuntimeError("stop before training")

    monkeypatch.setattr(suite, "run_suite", fake_run_suite)
    batch = evaluate.held_out("maze", 20, 4, "family")  # maps 2 and 3 mislead above the rule's
    # 500, the protocol's class default: a value that differs from it the rule keeps anyway
    options = dict(learners=["dqn"], maps=4, experiments=3, episodes=500, seed=0)
    with pytest.raises(RuntimeError, match="stop before training"):
        per_map.cell_rows(batch, "maze 20x20", "maze", 20, options, tmp_path)
    config = seen["config"]
    maps = suite.resolve_maps(config)
    resolved = suite_jobs.resolved_configs(config, maps)
    sparse = 0
    for m in maps:
        study = resolved[m.folder][0]
        assert study.protocol.episodes == 500 and study.protocol.experiments == 3
        alone = scaled_config(type(config.study)(map=m.spec), m.grid_map)[0]
        if study.world.potential == "none":  # the rule picked the sparse reward here, and
            sparse += 1  # with no episodes given it doubles them
            assert alone.protocol.episodes == 2 * type(config.study)().protocol.episodes
    assert sparse == 2
