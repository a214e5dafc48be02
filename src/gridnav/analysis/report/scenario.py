"""The report of a scenario (``gridnav scenario dynamic | generalise``): its headline numbers
and its figure as ``report.md`` and a self-contained ``report.html``, with the manifest's
provenance where the folder has one."""

from __future__ import annotations

import json
from pathlib import Path

from gridnav.analysis.report.document import revision_text


def _interval(value) -> str | None:
    if isinstance(value, dict) and {"mean", "lo", "hi"} <= value.keys():
        n = value.get("n")
        return f"{value['mean']:.3g} [{value['lo']:.3g}, {value['hi']:.3g}]" + (
            f" (n = {n})" if n is not None else ""
        )
    return None


def _scenario_rows(headline: dict, prefix: str = "") -> list[tuple[str, str]]:
    rows = []
    for key, value in headline.items():
        label = f"{prefix}{key}"
        shown = _interval(value)
        if shown is not None:
            rows.append((label, shown))
        elif isinstance(value, dict):
            rows += _scenario_rows(value, f"{label} / ")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                tag = item.get("train_maps", "")
                rest = {k: v for k, v in item.items() if k != "train_maps"}
                rows += _scenario_rows(rest, f"{label} (K = {tag}) / ")
        elif key != "figure":
            rows.append((label, str(value)))
    return rows


def write_scenario_report(out_dir, headline: dict) -> Path:
    """``report.md`` and a self-contained ``report.html`` of one scenario's headline numbers
    (mean [95 % bootstrap CI over experiments]) and its figure; returns the HTML path."""
    import base64
    import html as _html

    from gridnav import runfolder

    out = Path(out_dir)
    name = headline.get("scenario", "scenario")
    rows = _scenario_rows(headline)
    figure = headline.get("figure")
    md = [
        f"# gridnav scenario: {name}",
        "",
        "Mean [95 % bootstrap CI over experiments] unless a single value is shown.",
        "",
        "| quantity | value |",
        "| --- | --- |",
    ]
    md += [f"| {k} | {v} |" for k, v in rows]
    if figure:
        md += ["", f"![{name}]({figure})"]
    provenance = ""
    if (out / "manifest.json").exists():  # written by run_scenario: versions, revision, config
        man = json.loads((out / "manifest.json").read_text())
        facts = [
            ("gridnav", man.get("gridnav_version")),
            ("git revision", revision_text(man)),
            ("created", man.get("created")),
            ("config fingerprint", man.get("config_fingerprint")),
        ]
        md += ["", "## Provenance", "", "| item | value |", "| --- | --- |"]
        md += [f"| {k} | {v} |" for k, v in facts]
        md += ["", "```", json.dumps(man, indent=2), "```"]
        provenance = (
            "<h2>Provenance</h2><table>"
            + "".join(
                f"<tr><td>{_html.escape(k)}</td><td>{_html.escape(str(v))}</td></tr>"
                for k, v in facts
            )
            + "</table><details><summary>manifest.json</summary><pre>"
            + _html.escape(json.dumps(man, indent=2))
            + "</pre></details>"
        )
    runfolder.write_text(out / "report.md", "\n".join(md) + "\n")
    body = "".join(
        f"<tr><td>{_html.escape(k)}</td><td>{_html.escape(v)}</td></tr>" for k, v in rows
    )
    img = ""
    if figure and (out / figure).exists():
        data = base64.b64encode((out / figure).read_bytes()).decode()
        img = f'<p><img alt="{_html.escape(name)}" src="data:image/png;base64,{data}"></p>'
    page = (
        "<!doctype html><html><head><meta charset='utf-8'>"
        f"<title>gridnav scenario: {_html.escape(name)}</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;}"
        "td{padding:.2em .8em;border-bottom:1px solid #ddd;}img{max-width:100%;}</style>"
        f"</head><body><h1>gridnav scenario: {_html.escape(name)}</h1>"
        "<p>Mean [95 % bootstrap CI over experiments] unless a single value is shown.</p>"
        f"<table>{body}</table>{img}{provenance}</body></html>\n"
    )
    return runfolder.write_text(out / "report.html", page)
