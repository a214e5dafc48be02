"""Statistics: known values on fixed inputs, and reading a run folder."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fake_run import write_fake_run

from gridnav.analysis import stats


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_fake_run(tmp_path_factory.mktemp("run") / "run", experiments=3, episodes=20)


# --- iqm ----------------------------------------------------------------------------------------


def test_iqm_of_known_array_is_mean_of_middle_half():
    # n = 8: floor(8/4) = 2 values cut from each end -> mean of 3, 4, 5, 6.
    assert stats.iqm([100, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # n = 10: 2 cut from each end -> mean of 3..8.
    assert stats.iqm(np.arange(1, 11)) == pytest.approx(5.5)


def test_iqm_of_fewer_than_four_values_is_the_mean():
    assert stats.iqm([1.0, 2.0, 9.0]) == pytest.approx(4.0)


# --- describe -------------------------------------------------------------------------------------


@pytest.mark.parametrize("sample", [[3.0] * 7, [3.0]])
def test_describe_constant_or_single_value_gives_zero_width_ci(sample):
    d = stats.describe(sample)
    assert d.n == len(sample)
    for name in ("mean", "median", "iqm"):
        point, lo, hi = getattr(d, name), getattr(d, f"{name}_lo"), getattr(d, f"{name}_hi")
        assert (point, lo, hi) == (3.0, 3.0, 3.0)


def test_describe_empty_sample_is_nan_with_n_zero():
    d = stats.describe([math.nan, math.nan])
    assert d.n == 0
    assert math.isnan(d.mean) and math.isnan(d.iqm_hi)


def test_describe_drops_nan_and_matches_point_estimates():
    x = [1.0, 2.0, math.nan, 4.0, 10.0]
    d = stats.describe(x, n_resamples=500)
    assert d.n == 4
    assert d.mean == pytest.approx(4.25)
    assert d.median == pytest.approx(3.0)
    assert d.iqm == pytest.approx(3.0)  # n = 4: one value cut from each end -> mean(2, 4)


def test_describe_is_deterministic_and_ci_brackets_the_mean():
    x = np.random.default_rng(1).normal(10.0, 2.0, size=60)
    a = stats.describe(x, seed=3, n_resamples=1000)
    b = stats.describe(x, seed=3, n_resamples=1000)
    assert a == b
    for name in ("mean", "median", "iqm"):
        assert getattr(a, f"{name}_lo") <= getattr(a, name) <= getattr(a, f"{name}_hi")
    # The bootstrap's resampled means have the sd s / sqrt(n) (s the sample's own sd, ddof 0),
    # and with n = 60 they are close to normal: the 95 % percentile interval is about
    # mean +/- 1.96 s / sqrt(n). Its ends are quantiles of 1000 resamples, within a few per cent
    # of that; a 90 % interval would be 1.645 / 1.96 = 0.84 of it.
    sem = x.std() / math.sqrt(x.size)
    assert a.mean_hi - a.mean_lo == pytest.approx(2 * 1.96 * sem, rel=0.07)


def test_the_mean_s_interval_of_0_to_399_by_hand():
    # 0, 1, ..., 399: mean 199.5, sd sqrt((400^2 - 1) / 12) = 115.47, so the resampled means have
    # sd 115.47 / 20 = 5.774 and the 95 % interval is 199.5 +/- 1.96 * 5.774 = [188.18, 210.82]
    # (a 90 % one: [190.0, 209.0]); 2000 resamples place each end within about 1.
    d = stats.describe(np.arange(400.0))
    assert d.n == 400 and d.mean == 199.5 and d.median == 199.5 and d.iqm == 199.5
    assert d.mean_lo == pytest.approx(188.18, abs=1.0)
    assert d.mean_hi == pytest.approx(210.82, abs=1.0)


def test_describe_rejects_bad_n_resamples():
    with pytest.raises(ValueError, match="n_resamples"):
        stats.describe([1.0, 2.0], n_resamples=0)


# --- compare --------------------------------------------------------------------------------------


def test_mann_whitney_matches_hand_value():
    # a = 1, 3, 5 against b = 2, 4, 6, 8: U_a = 3; exactly 7 of the C(7, 3) = 35 rank sets
    # have U <= 3, so the exact two-sided p = 2 * 7 / 35 = 0.4.
    c = stats.compare([1, 3, 5], [2, 4, 6, 8])
    assert c.p_value == pytest.approx(0.4)
    assert (c.n_a, c.n_b) == (3, 4)
    # Fully separated samples of 3 and 3: p = 2 / C(6, 3) = 0.1.
    assert stats.compare([1, 2, 3], [4, 5, 6]).p_value == pytest.approx(0.1)


def test_probability_of_improvement_by_hand():
    # Pairs (a, b): (1,2) (1,3) (2,3) (2,3) are wins for "lower", (2,2) (2,2) ties:
    # (4 + 0.5 * 2) / 6 = 5/6.
    assert stats.compare([1, 2, 2], [2, 3], better="lower").prob_improvement == pytest.approx(5 / 6)
    assert stats.compare([1, 2, 2], [2, 3], better="higher").prob_improvement == pytest.approx(
        1 / 6
    )
    assert stats.compare([1, 2, 3], [4, 5, 6]).prob_improvement == 1.0


def test_compare_all_ties_is_no_difference():
    c = stats.compare([2, 2, 2], [2, 2])
    assert c.p_value == 1.0
    assert c.prob_improvement == 0.5


def test_compare_rejects_empty_and_bad_direction():
    with pytest.raises(ValueError, match="empty"):
        stats.compare([], [1.0])
    with pytest.raises(ValueError, match="better"):
        stats.compare([1.0], [2.0], better="smaller")


def test_normal_band_is_mean_plus_minus_1_96_sem():
    mean, lo, hi = stats.normal_band(np.array([[0.0, 2.0], [2.0, 2.0]]))
    np.testing.assert_allclose(mean, [1.0, 2.0])
    # column 0: sd = sqrt(2), sem = 1; column 1: constant.
    np.testing.assert_allclose(lo, [1.0 - 1.96, 2.0])
    np.testing.assert_allclose(hi, [1.0 + 1.96, 2.0])


# --- run folder -----------------------------------------------------------------------------------


def test_load_run_reads_every_part(run_dir):
    run = stats.load_run(run_dir)
    assert run.learners == ["dqn", "ppo", "qlearning", "random"]
    assert run.methods == ["dqn", "ppo", "qlearning", "random", "astar", "fewest_turns"]
    assert run.episode_matrix("dqn", "collisions").shape == (3, 20)
    assert run.grid_map.width == 10 and run.grid_map.start == (0, 0)
    assert len(run.paths["ppo"]) == 3 and run.paths["astar"][0][0] == (0, 0)


def test_summarise_rows_and_values(run_dir):
    rows = stats.summarise(run_dir, n_resamples=300)
    assert all(tuple(r) == stats.SUMMARY_COLUMNS for r in rows)
    by = {(r["method"], r["metric"]): r for r in rows}
    # Planners have no training metrics; learners have every metric.
    assert ("astar", "train_collisions") not in by
    assert all(("dqn", m.name) in by for m in stats.METRICS)
    ev = pq.read_table(run_dir / "evaluation.parquet").to_pylist()
    dqn = [r["train_collisions"] for r in ev if r["algorithm"] == "dqn"]
    assert by[("dqn", "train_collisions")]["n"] == 3
    assert by[("dqn", "train_collisions")]["mean"] == pytest.approx(np.mean(dqn))
    astar = by[("astar", "path_length")]
    assert astar["n"] == 1 and astar["mean_lo"] == astar["mean_hi"] == astar["mean"]
    # Success-only path metrics: random never reaches the goal in the fake run.
    assert by[("random", "turns")]["n"] == 0
    assert by[("random", "success")]["mean"] == 0.0
    assert rows == stats.summarise(run_dir, n_resamples=300)


def test_compare_learners_covers_every_pair(run_dir):
    rows = stats.compare_learners(run_dir)
    pairs = {(r["a"], r["b"]) for r in rows}
    assert len(pairs) == 6 and ("dqn", "ppo") in pairs
    assert len(rows) == 6 * len(stats.METRICS)
    r = next(r for r in rows if (r["a"], r["b"], r["metric"]) == ("dqn", "ppo", "success"))
    assert r["better"] == "higher" and 0.0 <= r["prob_improvement"] <= 1.0


def test_metric_values_rejects_unknown_metric(run_dir):
    with pytest.raises(ValueError, match="metric"):
        stats.metric_values(stats.load_run(run_dir), "dqn", "speed")


def test_csv_round_trip(run_dir, tmp_path):
    rows = stats.summarise(run_dir, n_resamples=200)
    path = stats.write_csv(rows, tmp_path / "summary.csv", stats.SUMMARY_COLUMNS)
    back = stats.read_summary_csv(path)
    assert [(r["method"], r["metric"], r["n"]) for r in back] == [
        (r["method"], r["metric"], r["n"]) for r in rows
    ]
    for a, b in zip(rows, back, strict=True):
        for c in stats.SUMMARY_COLUMNS[3:]:
            assert (math.isnan(a[c]) and math.isnan(b[c])) or a[c] == pytest.approx(b[c])


# --- bad run folders ------------------------------------------------------------------------------


def _assert_one_line_naming(excinfo, name):
    msg = str(excinfo.value)
    assert name in msg and "\n" not in msg


def test_missing_folder_and_not_a_folder(tmp_path):
    with pytest.raises(ValueError, match="does not exist") as e:
        stats.load_run(tmp_path / "nope")
    _assert_one_line_naming(e, "nope")
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        stats.load_run(f)


def test_folder_without_results(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="no results"):
        stats.load_run(tmp_path)


@pytest.mark.parametrize("name", stats.RUN_FILES)
def test_missing_file_is_named(tmp_path, name):
    d = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    (d / name).unlink()
    with pytest.raises(ValueError) as e:
        stats.load_run(d)
    _assert_one_line_naming(e, name)


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("episodes.parquet", b"PAR1 this is not parquet"),
        ("evaluation.parquet", b""),
        ("config.json", b"{not json"),
        ("paths.json", b'{"dqn": [[[0, 0], [1]]]}'),
        ("manifest.json", b"[1, 2]"),
        ("map.txt", b"S..\n...\n..X\n"),
    ],
)
def test_corrupt_file_is_named(tmp_path, name, content):
    d = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    (d / name).write_bytes(content)
    with pytest.raises(ValueError) as e:
        stats.load_run(d)
    _assert_one_line_naming(e, name)


def test_missing_column_is_named(tmp_path):
    d = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    table = pq.read_table(d / "episodes.parquet").drop(["collisions"])
    pq.write_table(table, d / "episodes.parquet")
    with pytest.raises(ValueError, match="collisions") as e:
        stats.load_run(d)
    _assert_one_line_naming(e, "episodes.parquet")


def test_empty_table_is_no_results(tmp_path):
    d = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    table = pq.read_table(d / "evaluation.parquet")
    pq.write_table(pa.Table.from_pylist([], schema=table.schema), d / "evaluation.parquet")
    with pytest.raises(ValueError, match="no rows"):
        stats.load_run(d)


def test_fake_run_is_consistent(run_dir):
    # The helper itself: training collisions in evaluation equal the episode sums.
    ep = pq.read_table(run_dir / "episodes.parquet").to_pylist()
    ev = pq.read_table(run_dir / "evaluation.parquet").to_pylist()
    for r in ev:
        if r["algorithm"] in ("astar", "fewest_turns"):
            continue
        total = sum(
            e["collisions"]
            for e in ep
            if e["algorithm"] == r["algorithm"] and e["experiment"] == r["experiment"]
        )
        assert r["train_collisions"] == total
    paths = json.loads((run_dir / "paths.json").read_text())
    assert set(paths) == {"dqn", "ppo", "qlearning", "random", "astar", "fewest_turns"}
