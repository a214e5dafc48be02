"""examples/greedy_vs_training.py: trained well but failing greedily, counted on synthetic runs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from fake_run import write_fake_run


def _script():
    path = Path(__file__).resolve().parents[1] / "examples" / "greedy_vs_training.py"
    spec = importlib.util.spec_from_file_location("greedy_vs_training", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_two_cell_loops_are_told_from_other_failures():
    script = _script()
    assert script._two_cell_loop([(0, 0)] + [(0, 1), (0, 2)] * 5)
    assert not script._two_cell_loop([(0, 0), (0, 1), (0, 2), (0, 3)] * 3)  # a walk, no loop
    assert not script._two_cell_loop([(0, 0), (0, 1)] * 2)  # too short to call
    assert not script._two_cell_loop([(0, 1)] * 10)  # stuck in one cell, not alternating


def test_the_counts_of_a_run_and_a_failed_greedy_path_that_loops(tmp_path, capsys):
    script = _script()
    run = write_fake_run(tmp_path / "run", experiments=3, episodes=20)
    rows = {r["learner"]: r for r in script.run_rows(run)}
    assert set(rows) == {"dqn", "ppo", "qlearning", "random"}
    for r in rows.values():
        assert r["experiments"] == 3
        assert r["found"] <= 3 and r["ended_well"] <= 3 and r["greedy"] <= 3
        assert r["loops"] <= r["failed_anyway"] <= r["ended_well"]
    # make experiment 0 of DQN end training at the shortest length but loop greedily
    import pyarrow.parquet as pq

    table = pq.read_table(run / "episodes.parquet")
    cols = table.to_pydict()
    evaluation = pq.read_table(run / "evaluation.parquet").to_pydict()
    i = next(k for k, a in enumerate(evaluation["algorithm"]) if a == "dqn")
    optimal = int(evaluation["optimal_length"][i])
    cols["length"] = [
        optimal if a == "dqn" and e == 0 else n
        for a, e, n in zip(cols["algorithm"], cols["experiment"], cols["length"], strict=True)
    ]
    pq.write_table(table.from_pydict(cols, schema=table.schema), run / "episodes.parquet")
    evaluation["success"][i] = False
    ev_table = pq.read_table(run / "evaluation.parquet")
    pq.write_table(
        ev_table.from_pydict(evaluation, schema=ev_table.schema), run / "evaluation.parquet"
    )
    paths = json.loads((run / "paths.json").read_text())
    paths["dqn"][0] = [[0, 0]] + [[0, 1], [0, 2]] * 5
    (run / "paths.json").write_text(json.dumps(paths))
    dqn = {r["learner"]: r for r in script.run_rows(run)}["dqn"]
    assert dqn["failed_anyway"] >= 1 and dqn["loops"] >= 1
    script.main([str(run)])
    assert sum(line.startswith("| ") for line in capsys.readouterr().out.splitlines()) == 6
