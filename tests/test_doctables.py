"""The tables of every page (README, BENCHMARKS, docs/) come from saved command output
(``gridnav.analysis.doctables``), never typed, and no measured number stands outside them."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridnav.analysis import doctables

ROOT = Path(__file__).resolve().parents[1]

# Every measured table the pages must carry (README or docs/), by the file it is rendered from.
REQUIRED = {
    "docs/measured/paper/summary.csv",
    "docs/measured/ablation/sweep_cells.csv",
    "docs/measured/exploration/sweep_cells.csv",
    "docs/measured/defaults/sweep_cells.csv",
    "docs/measured/paper/manifest.json",
    "docs/measured/paper-cold/manifest.json",
    "docs/measured/suite-small-maps/suite_summary.csv",
    "docs/measured/suite-small-maps/manifest.json",
    "docs/measured/suite-large-maps/suite_summary.csv",
    "docs/measured/suite-large-maps/manifest.json",
    "docs/measured/smoothness/sweep_cells.csv",
    "docs/measured/smoothness-warmup/sweep_cells.csv",
    "docs/measured/smoothness-strong/sweep_cells.csv",
    "docs/measured/smoothness-double/sweep_cells.csv",
    "docs/measured/smoothness-run-lr/sweep_cells.csv",
    "docs/measured/smoothness-ppo-anneal/sweep_cells.csv",
    "docs/measured/smoothness-gamma/sweep_cells.csv",
    "docs/measured/suite-large-maps-dqn-base/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-sched/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-lrfinal/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-lrfinal-sched/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-double/suite_summary.csv",
    "docs/measured/suite-small-maps-dqn-lrfinal-sched/suite_summary.csv",
    "docs/measured/suite-small-maps-dqn-run-lr/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-run-lr/suite_summary.csv",
    "docs/measured/suite-large-maps-dqn-run-both/suite_summary.csv",
    "docs/measured/suite-small-maps-dqn-run-both/suite_summary.csv",
    "docs/measured/suite-small-maps-ppo-30/suite_summary.csv",
    "docs/measured/suite-small-maps-ppo-lr-anneal/suite_summary.csv",
    "docs/measured/suite-small-maps-ppo-lr-anneal-100/suite_summary.csv",
    "docs/measured/smoothness-suite-warmup/sweep_cells.csv",
    "docs/measured/suite-small-maps-belief-relabel/suite_summary.csv",
    "docs/measured/suite-large-maps-belief-relabel/suite_summary.csv",
    "docs/measured/suite-small-maps-bonus/suite_summary.csv",
    "docs/measured/nstep/sweep_cells.csv",
    "docs/measured/nstep-after-goal/sweep_cells.csv",
    "docs/measured/suite-small-maps-nstep/suite_summary.csv",
    "docs/measured/suite-small-maps-nstep-after-goal/suite_summary.csv",
    "docs/measured/smoothness-escape/sweep_cells.csv",
    "docs/measured/smoothness-suite-escape/sweep_cells.csv",
    "docs/measured/smoothness-escape-explore/sweep_cells.csv",
    "docs/measured/smoothness-escape-entropy/sweep_cells.csv",
    "docs/measured/smoothness-escape-gamma/sweep_cells.csv",
    "docs/measured/smoothness-escape-explore/sweep_cells.csv#turn-goal",
    "docs/measured/smoothness-escape-entropy/sweep_cells.csv#turn-goal",
    "docs/measured/smoothness-escape-gamma/sweep_cells.csv#turn-goal",
    "docs/measured/smoothness-escape-bonus/sweep_cells.csv",
    "docs/measured/smoothness-escape-bonus/sweep_cells.csv#turn-goal",
}


PAGES = doctables.pages(ROOT)


def _page_tables():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in doctables.MARKER.finditer(text):
            yield page, text, m


def test_the_pages_are_the_readme_and_docs_but_not_saved_reports():
    names = {str(p.relative_to(ROOT)) for p in PAGES}
    assert {"README.md", "BENCHMARKS.md", "docs/index.md", "docs/cli.md"} <= names
    assert not [n for n in names if n.startswith("docs/measured/")]  # a run's own report.md


def test_every_page_table_equals_its_saved_output():
    found = set()
    for page, _, m in _page_tables():
        found.add(m["source"])
        assert doctables.render(m["source"], ROOT) == m["table"], (
            f"{page}: {m['source']}: run python -m gridnav.analysis.doctables --write"
        )
    assert found >= REQUIRED, sorted(REQUIRED - found)


def test_every_saved_output_under_docs_measured_is_shown_on_a_page():
    found = {m["source"].partition("#")[0] for _, _, m in _page_tables()}
    saved = {
        str(p.relative_to(ROOT))
        for name in ("sweep_cells.csv", "summary.csv", "suite_summary.csv")
        for p in (ROOT / "docs" / "measured").glob(f"*/{name}")
    }
    assert saved <= found, sorted(saved - found)


def test_each_table_names_its_command_above_it():
    for page, text, m in _page_tables():
        before = text[: m.start()][-700:]
        assert "gridnav " in before or "python " in before, (
            f"{page}: {m['source']}: no command named above its table"
        )


def test_no_measured_number_is_typed_outside_a_marked_table():
    problems = [line for page in PAGES for line in doctables.check(page)]
    assert problems == []
    assert doctables.main([]) == 0 or not (Path.cwd() / "README.md").is_file()


def test_loose_numbers_flags_units_and_plus_minus_but_not_settings_or_code():
    text = (
        "it took 12.5 s and 3 ms, 0.75 GB, a 3.2x speed-up, 1\u202f234 env steps/s, 99 %\n"
        "a 10x10 grid, 100 × 500, gamma 0.99, a 95 % CI and 95 % bootstrap intervals\n"
        "`--checkpoint-every 15 s` and ```inline 4 s```, 20 ± 3\n"
        "```\n41.7 s in a block\n```\n"
        "<!-- begin bench -->\n| 1.2 s |\n<!-- end bench -->\n"
        "<!-- table: x.csv -->\n| 7 s |\n<!-- end table -->\nlast 5 min\n"
    )
    assert doctables.loose_numbers(text) == [
        (1, "12.5 s"),
        (1, "3 ms"),
        (1, "0.75 GB"),
        (1, "3.2x"),
        (1, "1\u202f234 env steps/s"),
        (1, "99 %"),
        (3, "±"),
        (13, "5 min"),
    ]


def test_a_problem_names_the_page_and_the_line(tmp_path):
    (tmp_path / "sweep_cells.csv").write_text(CELLS)
    doc = tmp_path / "DOC.md"
    doc.write_text(
        "# t\n\nrun `gridnav sweep x`\n<!-- table: sweep_cells.csv -->\n| typed |\n"
        "<!-- end table -->\nit took 4 s\n"
    )
    assert doctables.check(doc) == [
        f"{doc}:4: stale table sweep_cells.csv",
        f"{doc}:7: measured number '4 s' outside a marked table; allowed in a <!-- table: "
        "SOURCE --> table, a benchmark section, code or a code span",
    ]
    doc.write_text("a\n<!-- table: gone.csv -->\n| x |\n<!-- end table -->\n")
    with pytest.raises(ValueError, match=r"DOC\.md:2: table: gone\.csv does not exist"):
        doctables.check(doc)


def test_a_source_is_relative_to_the_project_root(tmp_path):
    (tmp_path / "pyproject.toml").write_text("")
    (tmp_path / "docs" / "studies").mkdir(parents=True)
    (tmp_path / "docs" / "measured").mkdir()
    (tmp_path / "docs" / "measured" / "sweep_cells.csv").write_text(CELLS)
    page = tmp_path / "docs" / "studies" / "p.md"
    page.write_text("<!-- table: docs/measured/sweep_cells.csv -->\n| x |\n<!-- end table -->\n")
    (tmp_path / "docs" / "measured" / "report.md").write_text("took 3 s\n")
    assert doctables.project_root(page) == tmp_path
    assert doctables.pages(tmp_path) == [page]
    doctables.check(page, write=True)
    assert doctables.check(page) == []


CELLS = (
    "map,world.potential,algorithm,n,greedy_optimal,success,train_collisions,"
    "train_collisions_lo,train_collisions_hi,length_ratio\n"
    """paper,bfs,dqn,100,99,1,1234.5,1200,1300.25,1
maze,none,ppo,30,0,0,16054,15999,16108,nan
"""
)


def test_cells_render_by_hand(tmp_path):
    path = tmp_path / "sweep_cells.csv"
    path.write_text(CELLS)
    assert doctables.render("sweep_cells.csv", tmp_path) == (
        "| map | potential | learner | greedy optimal | train collisions / experiment [95% CI] |\n"
        "| --- | --- | --- | --- | --- |\n"
        "| paper | bfs | DQN | 99/100 | 1\u202f234 [1\u202f200, 1\u202f300] |\n"
        "| maze | none | PPO | 0/30 | 16\u202f054 [15\u202f999, 16\u202f108] |\n"
    )


def test_a_stale_table_is_found_and_rewritten(tmp_path):
    (tmp_path / "sweep_cells.csv").write_text(CELLS)
    doc = tmp_path / "DOC.md"
    doc.write_text(
        "run `gridnav sweep x`\n<!-- table: sweep_cells.csv -->\n| typed |\n<!-- end table -->\n"
    )
    assert doctables.sync(doc) == ["sweep_cells.csv"]
    assert doctables.main([str(doc)]) == 1
    doctables.sync(doc, write=True)
    assert doctables.sync(doc) == []
    assert "99/100" in doc.read_text()


def test_the_command_line_has_help_and_refuses_a_missing_document(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        doctables.main(["--help"])
    assert exit_.value.code == 0 and "[--write] [DOC ...]" in capsys.readouterr().out
    assert doctables.main([str(tmp_path / "missing.md")]) == 2  # not taken for an empty doc
    assert "doctables: error:" in capsys.readouterr().err


def test_an_unknown_source_is_refused(tmp_path):
    (tmp_path / "other.csv").write_text("a\n")
    with pytest.raises(ValueError, match="table: other.csv: allowed a sweep_cells.csv, a run"):
        doctables.render("other.csv", tmp_path)
    with pytest.raises(ValueError, match="table: missing.csv does not exist"):
        doctables.render("missing.csv", tmp_path)


SUITE_SUMMARY = """map,family,size,method,metric,n,value,lo,hi
paper,paper,10x10,dqn,success,100,0.97,0.9,0.99
paper,paper,10x10,dqn,length_ratio,97,1.0123,1.0,1.02
paper,paper,10x10,dqn,train_collisions,100,186.0,176,197
paper,paper,10x10,astar,success,1,1.0,0.2,1.0
paper,paper,10x10,astar,length_ratio,1,1.0,1.0,1.0
paper,paper,10x10,astar,train_collisions,1,0.0,0.0,0.0
trap-10x10-s0,trap,10x10,dqn,success,100,0.0,0.0,0.04
trap-10x10-s0,trap,10x10,dqn,length_ratio,0,nan,nan,nan
trap-10x10-s0,trap,10x10,dqn,train_collisions,100,900.0,850,950
trap-10x10-s0,trap,10x10,astar,success,1,1.0,0.2,1.0
trap-10x10-s0,trap,10x10,astar,length_ratio,1,1.0,1.0,1.0
trap-10x10-s0,trap,10x10,astar,train_collisions,1,0.0,0.0,0.0
"""


def test_a_suite_summary_renders_by_hand(tmp_path):
    path = tmp_path / "suite_summary.csv"
    path.write_text(SUITE_SUMMARY)
    assert doctables.render("suite_summary.csv", tmp_path) == (
        "| map | DQN: successes (length ratio) | A*: successes (length ratio) |\n"
        "| --- | --- | --- |\n"
        "| paper | 97/100 (1.01) | 1/1 (1.00) |\n"
        "| trap-10x10-s0 | 0/100 | 1/1 (1.00) |\n"
    )


def test_a_suite_manifest_renders_its_batches(tmp_path):
    import json

    batches = {
        "dqn-10x10-c4": {
            "maps": ["a", "b"],
            "compile_s": 6.84,
            "run_s": 91.2,
            "env_steps_max": 100000,
        },
    }
    (tmp_path / "manifest.json").write_text(
        json.dumps({"timings": {"batches": batches}, "wall_s": 123.45})
    )
    assert doctables.render("manifest.json", tmp_path) == (
        "| batch | maps | compile (s) | training (s) | env steps of the slowest experiment |\n"
        "| --- | --- | --- | --- | --- |\n"
        "| dqn-10x10-c4 | 2 | 6.8 | 91.2 | 100\u202f000 |\n"
        "| whole suite (training, evaluation, files) |  |  | 123.5 |  |\n"
    )
    (tmp_path / "manifest.json").write_text(
        json.dumps({"timings": {"batches": batches}, "wall_s": 9.0, "resumed": True})
    )
    assert doctables.render("manifest.json", tmp_path).splitlines()[-1] == (
        "| this run, resumed from batches trained before (evaluation, files) |  |  | 9.0 |  |"
    )


TURN_CELLS = (
    "map,world.heading,world.turn_cost,world.turn_warmup,algorithm,n,greedy_optimal,success,"
    "train_collisions,train_collisions_lo,train_collisions_hi,length_ratio,turns,turns_lo,"
    "turns_hi\n"
    "paper,False,0,0,dqn,100,100,1,90,85,95,1,7.5,7,8\n"
    "paper,True,0,0,dqn,100,100,1,100,95,105,1,8,7.5,8.5\n"
    "paper,True,0,0,ppo,100,99,1,300,290,310,1,11,10,12\n"
    "paper,True,0.3,100,dqn,100,100,1,110,104,116,1,3,2.9,3.1\n"
    "paper,True,0.3,100,ppo,100,98,1,331,320,342,1,3.01,2.9,3.1\n"
)


def test_the_turn_goal_view_pairs_each_cost_with_its_heading_alone_reference(tmp_path):
    (tmp_path / "sweep_cells.csv").write_text(TURN_CELLS)
    lines = doctables.render("sweep_cells.csv#turn-goal", tmp_path).splitlines()
    # the plain world (no heading) is no reference; DQN at exactly a tenth and three turns
    # meets the goal, PPO misses every part by the least amount
    assert lines[2:] == [
        "| paper | DQN | 0.3 | 100 | 100 \u2192 110 | +10 % | 3.00 [2.90, 3.10] | 100/100 | met |",
        "| paper | PPO | 0.3 | 100 | 300 \u2192 331 | +10 % | 3.01 [2.90, 3.10] | 98/100 "
        "| missed: length, turns, collisions |",
    ]


def test_the_turn_goal_view_refuses_what_it_cannot_pair(tmp_path):
    (tmp_path / "sweep_cells.csv").write_text(
        TURN_CELLS.replace("paper,True,0,0,ppo", "maze,True,0,0,ppo")
    )
    with pytest.raises(ValueError, match="map=paper, ppo with turn cost 0.3 has no reference"):
        doctables.render("sweep_cells.csv#turn-goal", tmp_path)
    (tmp_path / "sweep_cells.csv").write_text(CELLS)
    with pytest.raises(ValueError, match="has no world.turn_cost axis"):
        doctables.render("sweep_cells.csv#turn-goal", tmp_path)
    with pytest.raises(ValueError, match="allowed views of a sweep_cells.csv: turn-goal"):
        doctables.render("sweep_cells.csv#other", tmp_path)


def test_a_few_collisions_per_experiment_keep_their_decimals(tmp_path):
    head = "method,metric,n,mean,mean_lo,mean_hi,median,median_lo,median_hi,iqm,iqm_lo,iqm_hi\n"
    rows = (
        "navigator_finetuned,train_collisions,100,0.51,0.39,0.64,0,0,0,0,0,0\n"
        "dqn,train_collisions,100,188.7,178.6,200.3,177,170,182,177,170,185\n"
        "astar,train_collisions,1,0,0,0,0,0,0,0,0,0\n"
    )
    (tmp_path / "summary.csv").write_text(head + rows)
    lines = doctables.render("summary.csv", tmp_path).splitlines()
    assert lines[2].startswith("| Navigator, fine-tuned | 0.51 [0.39, 0.64] |")  # not "1 [0, 1]"
    assert lines[3].startswith("| DQN | 189 [179, 200] |")
    assert lines[4].startswith("| A* | 0 |")


def test_the_suite_collisions_view_gives_each_learner_its_interval(tmp_path):
    head = "map,family,size,method,metric,n,value,lo,hi\n"
    rows = (
        "paper,paper,10x10,dqn,success,100,0.99,0.94,0.99\n"
        "paper,paper,10x10,dqn,train_collisions,100,1188.7,1178.6,1200.3\n"
        "paper,paper,10x10,astar,train_collisions,1,0,0,0\n"
        "maze,maze,11x11,dqn,train_collisions,100,41.2,39.5,43\n"
    )
    (tmp_path / "suite_summary.csv").write_text(head + rows)
    table = doctables.render("suite_summary.csv#collisions", tmp_path)
    lines = table.splitlines()
    assert lines[0] == "| map | DQN: train collisions / experiment |"
    assert lines[2] == "| paper | 1\u202f189 [1\u202f179, 1\u202f200] |"
    assert lines[3] == "| maze | 41 [40, 43] |"
    with pytest.raises(ValueError, match="allowed views of a suite_summary.csv: collisions"):
        doctables.render("suite_summary.csv#other", tmp_path)
