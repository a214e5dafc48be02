"""The report: every file, a self-contained HTML page, determinism and no partial output."""

from __future__ import annotations

import base64
import re
import shutil
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from fake_run import write_fake_run

from gridnav.analysis import plots, report, stats

T1 = datetime(2024, 1, 2, 3, 4, 5, tzinfo=UTC)
T2 = datetime(2025, 6, 7, 8, 9, 10, tzinfo=UTC)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    run_dir = write_fake_run(tmp_path_factory.mktemp("run") / "run", experiments=3, episodes=20)
    html_path = report.build_report(run_dir, now=T1)
    return run_dir, html_path


class _Collector(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []
        self.attrs = []
        self.text = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [(tag, k, v or "") for k, v in attrs]

    def handle_data(self, data):
        self.text.append(data)


def _listing(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.mark.slow
def test_every_file_is_written(built):
    run_dir, html_path = built
    assert html_path == run_dir / "report.html"
    for name in report.REPORT_FILES:
        assert (run_dir / name).stat().st_size > 0, name
    for name in plots.FIGURES:
        png = (run_dir / "figures" / f"{name}.png").read_bytes()
        svg = (run_dir / "figures" / f"{name}.svg").read_text()
        assert png.startswith(b"\x89PNG"), name
        assert "<svg" in svg and "Date" not in svg, name
    assert not [p for p in run_dir.iterdir() if p.name.startswith(".report-")]


@pytest.mark.slow
def test_html_parses_embeds_every_figure_and_has_no_external_url(built):
    run_dir, html_path = built
    text = html_path.read_text(encoding="utf-8")
    parser = _Collector()
    parser.feed(text)
    parser.close()
    assert "script" not in parser.tags and "link" not in parser.tags
    srcs = [v for tag, k, v in parser.attrs if k == "src"]
    hrefs = [v for tag, k, v in parser.attrs if k == "href"]
    assert len(srcs) == len(plots.FIGURES)
    prefix = "data:image/png;base64,"
    assert all(s.startswith(prefix) for s in srcs)
    embedded = {base64.b64decode(s[len(prefix) :]) for s in srcs}
    for name in plots.FIGURES:
        assert (run_dir / "figures" / f"{name}.png").read_bytes() in embedded, name
    assert not [h for h in hrefs if "http" in h or "//" in h]
    # Outside the embedded images, no URL at all.
    stripped = text
    for s in srcs:
        stripped = stripped.replace(s, "")
    assert "http" not in stripped and "url(" not in stripped


@pytest.mark.slow
def test_report_states_findings_from_the_data(built):
    run_dir, _ = built
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    rows = stats.read_summary_csv(run_dir / "summary.csv")
    by = {(r["method"], r["metric"]): r for r in rows}
    learners = ["dqn", "ppo", "qlearning", "random"]
    best = min(learners, key=lambda m: by[(m, "train_collisions")]["mean"])
    sentence = f"{stats.method_label(best)} collided least in training: " + report.fmt_ci(
        by[(best, "train_collisions")]
    )
    assert sentence in md
    for name in plots.FIGURES:
        assert f"figures/{name}.png" in md
        assert f"**Figure {report.figure_number(name)}.**" in md
    assert "0123456789abcdef" in md  # git revision from the manifest
    assert "## Reading the results" in md and "DQN vs PPO" in md


@pytest.mark.slow
def test_summary_table_text(built):
    run_dir, _ = built
    text = report.format_summary_table(run_dir)
    lines = text.splitlines()
    assert lines[0].startswith("method") and "train collisions" in lines[0]
    for label in ("DQN", "PPO", "Q-learning", "Random", "A*", "Fewest turns"):
        assert any(line.startswith(label) for line in lines), label
    rows = stats.read_summary_csv(run_dir / "summary.csv")
    assert report.format_summary_table(rows) == text


@pytest.mark.slow
def test_rebuild_is_identical_apart_from_timestamp(built, tmp_path):
    run_dir, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    before = {p: (copy / p).read_bytes() for p in ("summary.csv", "comparisons.csv")}
    old = tmp_path / "old"
    shutil.copytree(copy / "figures", old)
    md1 = (copy / "report.md").read_text().splitlines()
    html1 = (copy / "report.html").read_text().splitlines()
    report.build_report(copy, now=T2)
    for p, data in before.items():
        assert (copy / p).read_bytes() == data, p
    for n in plots.FIGURES:
        _same_figure(old / n, copy / "figures" / n)
    md2 = (copy / "report.md").read_text().splitlines()
    html2 = (copy / "report.html").read_text().splitlines()
    for a, b in ((md1, md2), (html1, html2)):
        assert len(a) == len(b)
        diff = [(x, y) for x, y in zip(a, b, strict=True) if x != y]
        assert len(diff) == 1
        assert T1.isoformat() in diff[0][0] and T2.isoformat() in diff[0][1]


_NUMBER = re.compile(r"-?\d+\.\d+")


def _same_figure(a: Path, b: Path) -> None:
    """The PNGs byte for byte, the SVGs apart from a coordinate's last printed digit (see
    :class:`gridnav.analysis.plots.Renderer` for why two processes may differ there)."""
    assert a.with_suffix(".png").read_bytes() == b.with_suffix(".png").read_bytes(), a.name
    sa, sb = (p.with_suffix(".svg").read_text(encoding="utf-8") for p in (a, b))
    assert _NUMBER.split(sa) == _NUMBER.split(sb), f"{a.name}.svg: the text differs"
    xa, xb = (np.array(_NUMBER.findall(s), dtype=float) for s in (sa, sb))
    assert xa.shape == xb.shape and np.all(np.abs(xa - xb) <= 1.5e-6), f"{a.name}.svg"


@pytest.mark.slow
def test_worker_figures_equal_those_drawn_in_one_process(built, tmp_path):
    run_dir, _ = built
    one = plots.render_all(run_dir, tmp_path / "one", jobs=1)
    two = plots.render_all(run_dir, tmp_path / "two", jobs=2)
    assert sorted(one) == sorted(two) == sorted(plots.FIGURES)
    for name in plots.FIGURES:
        _same_figure(tmp_path / "one" / name, tmp_path / "two" / name)
        assert two[name] == [tmp_path / "two" / f"{name}.{ext}" for ext in ("png", "svg")]


@pytest.mark.slow
def test_svg_clip_paths_are_numbered_not_hashed(built):
    svg = (built[0] / "figures" / "fig2_paths.svg").read_text(encoding="utf-8")
    ids = re.findall(r'<clipPath id="([^"]+)">', svg)
    assert ids == [f"clip{i}" for i in range(len(ids))] and ids
    assert set(re.findall(r"url\(#(clip\d+)\)", svg)) == set(ids)


@pytest.mark.slow
def test_worker_problem_with_the_run_folder_is_one_line(built, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(built[0], copy)
    renderer = plots.Renderer(copy, tmp_path / "figs", jobs=2)
    (copy / "map.txt").write_bytes(b"\x00garbage")  # the worker reads the folder after this
    renderer.start()
    with pytest.raises(ValueError) as err:
        renderer.finish()
    assert "map.txt" in str(err.value) and "\n" not in str(err.value)
    assert renderer.worker is None


@pytest.mark.slow
def test_worker_crash_is_a_runtime_error_naming_its_status(built, tmp_path, monkeypatch):
    renderer = plots.Renderer(built[0], tmp_path / "figs", jobs=2)
    monkeypatch.setattr(plots.render, "_WORKER_FIGURES", ("no_such_figure",))
    renderer.start()
    with pytest.raises(RuntimeError, match=r"figure worker: exited with status 1 \(KeyError"):
        renderer.finish()


@pytest.mark.slow
def test_close_stops_a_running_worker(built, tmp_path):
    renderer = plots.Renderer(built[0], tmp_path / "figs", jobs=2).start()
    worker = renderer.worker
    renderer.close()
    assert worker.returncode is not None and renderer.worker is None
    renderer.close()  # twice is harmless


@pytest.mark.slow
def test_a_worker_started_ahead_draws_the_same_figures_and_one_unused_stops(built, tmp_path):
    """The CLI starts the figure worker before the study trains (spawn_worker): handed to the
    renderer, it draws what a worker started then would; one never given a job is stopped."""
    run_dir, _ = built
    spare = plots.spawn_worker(2)
    ahead = plots.Renderer(run_dir, tmp_path / "ahead", jobs=2, worker=spare).start()
    assert ahead.worker is spare
    drawn = ahead.finish()
    assert spare.returncode == 0 and sorted(drawn) == sorted(plots.FIGURES)
    plots.render_all(run_dir, tmp_path / "fresh", jobs=2)
    for name in plots.FIGURES:
        _same_figure(tmp_path / "ahead" / name, tmp_path / "fresh" / name)
    unused = plots.spawn_worker(2)
    plots.close_worker(unused)
    assert unused.returncode is not None
    alone = plots.Renderer(run_dir, tmp_path / "alone", jobs=1, worker=plots.spawn_worker(2))
    spare = alone.spare
    alone.start()  # one job: every figure draws here, and the spare worker is stopped
    assert alone.worker is None and spare.returncode is not None
    assert plots.spawn_worker(1) is None


@pytest.mark.slow
def test_the_figure_worker_draws_its_figures_without_jax(built, tmp_path):
    """The worker starts while a study trains, on the same two cores: importing JAX there cost
    seconds of a training core, and no figure needs it (the reward note reads the world's
    config, not the env)."""
    import json
    import subprocess
    import sys

    job = {"run": str(built[0]), "out": str(tmp_path / "figs"), "names": list(plots.FIGURES)}
    code = (
        "import io, sys\n"
        "sys.stdin = io.StringIO(sys.argv[1] + '\\n')\n"
        "from gridnav.analysis import figure_worker\n"
        "status = figure_worker.main()\n"
        "print(status, 'jax' in sys.modules, file=sys.stderr)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, json.dumps(job)], capture_output=True, text=True, timeout=300
    )
    assert done.stderr.split()[-2:] == ["0", "False"], done.stderr
    assert sorted(json.loads(done.stdout)) == sorted(plots.FIGURES)


# --- bad input ------------------------------------------------------------------------------------


def test_missing_folder(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        report.build_report(tmp_path / "missing")
    assert not (tmp_path / "missing").exists()


def test_folder_without_results_is_left_alone(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="no results"):
        report.build_report(tmp_path)
    assert _listing(tmp_path) == ["config.json"]


@pytest.mark.parametrize("name", ["episodes.parquet", "manifest.json", "map.txt"])
def test_corrupt_or_missing_file_leaves_no_partial_report(tmp_path, name):
    d = write_fake_run(tmp_path / "run", experiments=2, episodes=5)
    (d / name).write_bytes(b"\x00garbage")
    before = _listing(d)
    with pytest.raises(ValueError) as e:
        report.build_report(d)
    assert name in str(e.value) and "\n" not in str(e.value)
    assert _listing(d) == before


@pytest.mark.slow
def test_failure_while_drawing_leaves_the_old_report_untouched(built, tmp_path, monkeypatch):
    run_dir, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    before = {p: (copy / p).read_bytes() for p in _listing(copy) if (copy / p).is_file()}

    def broken(*args, **kwargs):
        raise RuntimeError("drawing failed")

    monkeypatch.setitem(plots.render._DRAWERS, "fig5_success_length", broken)  # drawn here
    with pytest.raises(RuntimeError, match="drawing failed"):
        report.build_report(copy, now=T2)
    after = {p: (copy / p).read_bytes() for p in _listing(copy) if (copy / p).is_file()}
    assert after == before


@pytest.mark.slow
def test_main_prints_the_table_and_fails_cleanly(built, tmp_path, capsys):
    run_dir, _ = built
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    assert report.main([str(copy)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("method") and "report.html" in out
    assert report.main([str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_small_map_figures(tmp_path):
    import matplotlib

    d = write_fake_run(tmp_path / "small", experiments=3, episodes=10, grid="small")
    run = stats.load_run(d)
    assert (run.grid_map.width, run.grid_map.height) == (5, 5)
    with matplotlib.rc_context(plots.STYLE):
        for draw in (plots.fig1_environment, plots.fig2_paths, plots.fig2b_visitation):
            png, svg = draw(run, tmp_path / "figs")
            assert png.read_bytes().startswith(b"\x89PNG") and svg.stat().st_size > 0


def test_most_common_path_and_visitation():
    a, b = [[0, 0], [1, 0]], [[0, 0], [0, 1]]
    assert plots.most_common_path([a, b, b]) == (b, 2)
    assert plots.most_common_path([a, b]) == (a, 1)  # a tie goes to the earliest
    share = plots.visitation([a, b, [[0, 0], [1, 0], [0, 0]]], width=2, height=2)
    # [y, x]: (0, 0) on every path, (1, 0) on two of three, (0, 1) on one.
    assert share[0, 0] == 1.0 and share[0, 1] == pytest.approx(2 / 3)
    assert share[1, 0] == pytest.approx(1 / 3) and share[1, 1] == 0.0


@pytest.mark.slow
def test_single_learner_without_planners(tmp_path):
    d = write_fake_run(
        tmp_path / "one", experiments=2, episodes=8, learners=("dqn",), planners=False
    )
    report.build_report(d, now=T1)
    md = (d / "report.md").read_text(encoding="utf-8")
    assert "(no other learner to compare with)" in md
    assert all((d / "figures" / f"{n}.png").is_file() for n in plots.FIGURES)
    assert "fewest-turns optimum" not in md and "The planners" not in md


def test_formatting_helpers():
    assert report.fmt_p(0.0004) == "p < 0.001"
    assert report.fmt_p(0.0342) == "p = 0.034"
    row = {"metric": "success", "n": 3, "mean": 0.5, "mean_lo": 0.25, "mean_hi": 0.75}
    assert report.fmt_ci(row) == "50% [25, 75]"
    row = {"metric": "train_collisions", "n": 3, "mean": 242.4, "mean_lo": 239.0, "mean_hi": 245.6}
    assert report.fmt_ci(row) == "242 [239, 246]"
    assert report.figure_number("fig2b_visitation") == "2b"


# --- blocks ---------------------------------------------------------------------------------------

_BLOCK_CASES = [
    (report.Heading(2, "A & B"), "## A & B", "<h2>A &amp; B</h2>"),
    (report.Paragraph("x < y"), "x < y", "<p>x &lt; y</p>"),
    (report.Stamp("made 2024"), "_made 2024_", '<p class="stamp">made 2024</p>'),
    (report.BulletList(["a", "b & c"]), "- a\n- b & c", "<ul><li>a</li><li>b &amp; c</li></ul>"),
    (
        report.Table(["method", "a|b"], [["DQN", "1.5 [1.0, 2.0]"], ["3", "n/a"], ["x", "text"]]),
        "| method | a\\|b |\n| --- | --- |\n| DQN | 1.5 [1.0, 2.0] |\n| 3 | n/a |\n| x | text |",
        "<table><thead><tr><th>method</th><th>a|b</th></tr></thead><tbody>"
        '<tr><td>DQN</td><td class="num">1.5 [1.0, 2.0]</td></tr>'
        '<tr><td>3</td><td class="num">n/a</td></tr>'
        "<tr><td>x</td><td>text</td></tr></tbody></table>",
    ),
    (report.Preformatted("a<b"), "```\na<b\n```", "<pre>a&lt;b</pre>"),
    (
        report.Details("All <seeds>", "dqn: [1]"),
        "<details><summary>All &lt;seeds&gt;</summary>\n\n```\ndqn: [1]\n```\n\n</details>",
        "<details><summary>All &lt;seeds&gt;</summary><pre>dqn: [1]</pre></details>",
    ),
    (
        report.Figure("fig2_paths", "2", "Paths & more."),
        "![Figure 2: Greedy paths](figures/fig2_paths.png)\n\n**Figure 2.** Paths & more.",
        '<figure id="fig2_paths"><img alt="Figure 2: Greedy paths" '
        'src="data:image/png;base64,UE5H"><figcaption><strong>Figure 2.</strong> '
        "Paths &amp; more.</figcaption></figure>",
    ),
]


@pytest.mark.parametrize(
    ("block", "markdown", "html"), _BLOCK_CASES, ids=[type(c[0]).__name__ for c in _BLOCK_CASES]
)
def test_each_block_renders_to_markdown_and_html(tmp_path, block, markdown, html):
    (tmp_path / "fig2_paths.png").write_bytes(b"PNG")  # base64 "UE5H"
    assert block.to_markdown() == markdown
    assert block.to_html(tmp_path) == html
    assert report.render_markdown([block]) == markdown + "\n"
    page = report.render_html([block], tmp_path, "T & U")
    assert f"<main>\n{html}\n</main>" in page and "<title>T &amp; U</title>" in page


def test_blocks_are_frozen_values():
    table = report.Table(["a"], [["1"], ["2"]])
    same = report.Table(("a",), (("1",), ("2",)))
    assert table == same and hash(table) == hash(same)
    assert report.BulletList(["x"]).items == ("x",)
    with pytest.raises(AttributeError):
        table.rows = ()
    with pytest.raises(ValueError, match="heading level"):
        report.Heading(0, "no such level")
    md = report.render_markdown([report.Heading(1, "T"), report.Paragraph("p")])
    assert md == "# T\n\np\n"


def test_scenario_report_lists_every_interval_and_embeds_its_figure(tmp_path):
    import html.parser

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gridnav.analysis.report import write_scenario_report

    plt.figure().savefig(tmp_path / "f.png")
    headline = {
        "scenario": "generalise",
        "experiments": 3,
        "keep": {"collisions": {"mean": 2.0, "lo": 1.0, "hi": 3.0, "n": 3}},
        "by_train_maps": [{"train_maps": 10, "gap": {"mean": 0.4, "lo": 0.3, "hi": 0.5, "n": 3}}],
        "figure": "f.png",
    }
    page = write_scenario_report(tmp_path, headline).read_text()
    md = (tmp_path / "report.md").read_text()
    assert "| keep / collisions | 2 [1, 3] (n = 3) |" in md
    assert "| by_train_maps (K = 10) / gap | 0.4 [0.3, 0.5] (n = 3) |" in md
    assert "data:image/png;base64," in page and "http" not in page
    html.parser.HTMLParser().feed(page)
