"""README tables come from saved command output (``gridnav.analysis.doctables``), never typed."""

from __future__ import annotations

from pathlib import Path

import pytest

from gridnav.analysis import doctables

ROOT = Path(__file__).resolve().parents[1]

# Every measured table the README must carry, by the file it is rendered from.
REQUIRED = {
    "docs/measured/paper/summary.csv",
    "docs/measured/ablation/sweep_cells.csv",
    "docs/measured/exploration/sweep_cells.csv",
    "docs/measured/defaults/sweep_cells.csv",
    "docs/measured/paper/manifest.json",
}


def test_every_readme_table_equals_its_saved_output():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = dict(doctables.tables(text))
    assert set(found) >= REQUIRED, sorted(REQUIRED - set(found))
    for source, table in found.items():
        assert doctables.render(source, ROOT) == table, (
            f"{source}: run python -m gridnav.analysis.doctables README.md --write"
        )


def test_each_saved_output_names_its_command_in_the_readme():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for source in REQUIRED:
        before = text.split(f"<!-- table: {source} -->")[0][-600:]
        assert "gridnav " in before, f"{source}: no command named above its table"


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


def test_an_unknown_source_is_refused(tmp_path):
    (tmp_path / "other.csv").write_text("a\n")
    with pytest.raises(ValueError, match="table: other.csv: allowed a sweep_cells.csv, a run"):
        doctables.render("other.csv", tmp_path)
    with pytest.raises(ValueError, match="table: missing.csv does not exist"):
        doctables.render("missing.csv", tmp_path)
