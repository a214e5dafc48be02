"""The report of a run, assembled: the blocks it says, in reading order (:func:`_document`).

Each section is one function from the run (and its summary, comparisons and findings) to
blocks: the introduction, the results table, the paper's two figures, the reading, the
animations, the reward with its oracles, the other figures, the turn-aware companion, every
statistic, the pairwise tests and, last, what was run (the manifest and the resolved config).
"""

from __future__ import annotations

import json
import math

from gridnav.analysis.report.blocks import (
    Animation,
    Block,
    BulletList,
    Details,
    Figure,
    Heading,
    Paragraph,
    Stamp,
    Table,
    figure_number,
)
from gridnav.analysis.report.findings import _episodes, _experiments, _Facts, captions
from gridnav.analysis.report.finetune import finetune_blocks
from gridnav.analysis.report.formatting import HEADLINE_METRICS, fmt_ci, fmt_p, fmt_value
from gridnav.analysis.stats import (
    CONFIDENCE,
    DEFAULT_RESAMPLES,
    METRIC_BY_NAME,
    TURN_AWARE,
    TURN_AWARE_SUFFIX,
    Run,
    method_label,
    order_methods,
    turn_aware_view,
)

PLANNER_KNOWLEDGE = {
    "astar": "A* plans on the whole map (the optimal length: ratio 1 by construction)",
    "fewest_turns": "the fewest-turns planner plans on the whole map (the smoothest shortest path)",
    "sensing": "Sensing A* knows only the cells its range sensors have reported and replans "
    "as it discovers obstacles",
}
"""What each planner knows of the map, in words (the reading says it beside the numbers)."""


def _seeds_text(seeds) -> str:
    seeds = [int(s) for s in seeds] if isinstance(seeds, list) else seeds
    if not isinstance(seeds, list) or not seeds:
        return str(seeds)
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]} ({len(seeds)} seeds)"
    if len(seeds) <= 6:
        return ", ".join(map(str, seeds))
    return f"{seeds[0]}, {seeds[1]}, {seeds[2]}, ..., {seeds[-1]} ({len(seeds)} seeds)"


def _protocol(run: Run) -> tuple[dict, int, int]:
    """(the config's protocol section, experiments, episodes per experiment)."""
    cfg = run.config
    protocol = cfg.get("protocol", {}) if isinstance(cfg.get("protocol"), dict) else {}
    n_exp = protocol.get("experiments", _experiments(run))
    n_ep = protocol.get("episodes", _episodes(run))
    return protocol, n_exp, n_ep


def _learner_names(run: Run) -> str:
    return ", ".join(method_label(m) for m in run.learners)


def _planner_names(run: Run) -> str:
    return ", ".join(method_label(m) for m in run.methods if m not in run.learners)


def _figure_blocks(names, caps: dict[str, str]) -> list[Block]:
    return [Figure(name, figure_number(name), caps[name]) for name in names]


def _intro_blocks(run: Run, stamp: str) -> list[Block]:
    """Title, timestamp and what was done, in one paragraph."""
    _, n_exp, n_ep = _protocol(run)
    learners, planners = _learner_names(run), _planner_names(run)
    return [
        Heading(1, f"gridnav report: {run.grid_map.name} map, {learners}"),
        Stamp(stamp),
        Paragraph(
            f"{n_exp} independent experiments of {n_ep} training episodes for each learner "
            f"({learners}), then one greedy evaluation per experiment; classic planners "
            f"({planners or 'none'}) as references. Every interval is a {CONFIDENCE:.0%} "
            f"percentile bootstrap over experiments ({DEFAULT_RESAMPLES} resamples, seed 0)."
        ),
    ]


def _reward_blocks(run: Run) -> list[Block]:
    """The reward in full (formula, potential, information used, values), stated first: what a
    learner was told shapes every number below."""
    from gridnav.world.env import oracles_of

    world = run.world
    text = world.describe(run.grid_map.connectivity)
    rows = [[k, text[k]] for k in ("formula", "potential", "information", "values")]
    aids = [
        f"{method_label(name)}: count bonus {algo['count_bonus']:g} / sqrt(visits of the cell), "
        "from the robot's own odometry (map-free)"
        for name, algo in (run.config.get("algos") or {}).items()
        if name in run.learners and isinstance(algo, dict) and algo.get("count_bonus")
    ]
    if aids:
        rows.append(["exploration aid", "; ".join(aids)])
    blocks = [Heading(2, "The reward"), Table(["", "the learners' reward"], rows)]
    oracles = oracles_of(world, str(run.config.get("observation", "local")))
    if oracles:
        blocks.append(
            Paragraph(
                "ORACLE: " + "; ".join(oracles) + ". A robot does not have this information, so "
                "the learners' numbers below measure learning with that help, not navigation of "
                "an unknown map."
            )
        )
    return blocks


def _run_table(run: Run) -> Table:
    """Map, observation, protocol and the manifest's provenance, one row each."""
    man, cfg, m = run.manifest, run.config, run.grid_map
    protocol, n_exp, n_ep = _protocol(run)
    info = [
        (
            "map",
            f"{m.name}, {m.width}×{m.height}, {m.num_obstacles} obstacles, "
            f"{m.connectivity}-connected",
        ),
        (
            "observation",
            str(cfg.get("observation") or (cfg.get("env") or {}).get("observation", "n/a")),
        ),
        ("protocol", f"{n_exp} experiments × {n_ep} episodes, seed {protocol.get('seed', 'n/a')}"),
        ("gridnav", str(man.get("gridnav_version", "n/a"))),
        ("git revision", revision_text(man)),
        ("run created", str(man.get("created", "n/a"))),
        ("python", str(man.get("python", "n/a"))),
        ("wall time", f"{fmt_value(float(man['wall_s']))} s" if "wall_s" in man else "n/a"),
    ]
    return Table(["item", "value"], info)


def revision_text(man: dict) -> str:
    """The code a run was made with, as its manifest records it (``study.source_state``): the
    git revision, whether the package had local changes (and the digest of them), and whether
    the code changed while the run went on."""
    text = str(man.get("git_revision", "n/a"))
    if man.get("git_dirty"):
        digest = man.get("git_diff_sha256") or "?"
        text += f" with local changes to the package (diff sha256 {digest[:12]})"
    if man.get("source_changed_during_run"):
        end = man.get("source_at_end") or {}
        text += f"; the code changed during the run (at its end: {revision_text(end)})"
    return text


def _manifest_blocks(man: dict) -> list[Block]:
    """Timings, seeds, package versions and machine, each only where the manifest has it."""
    blocks = []
    if timings := man.get("timings") or {}:
        rows = [
            [
                method_label(a),
                fmt_value(float(t.get("compile_s", math.nan)), decimals=2),
                fmt_value(float(t.get("run_s", math.nan)), decimals=2),
            ]
            for a, t in timings.items()
        ]
        blocks += [Heading(3, "Timings"), Table(["method", "compile (s)", "run (s)"], rows)]
    if seeds := man.get("seeds") or {}:
        blocks += [
            Heading(3, "Seeds"),
            Table(
                ["method", "seeds"], [[method_label(a), _seeds_text(s)] for a, s in seeds.items()]
            ),
            Details("All seeds", "\n".join(f"{a}: {json.dumps(s)}" for a, s in seeds.items())),
        ]
    if packages := man.get("packages") or {}:
        blocks += [
            Heading(3, "Versions"),
            Table(["package", "version"], [[k, str(v)] for k, v in packages.items()]),
        ]
    if man.get("machine"):
        blocks.append(Details("Machine", json.dumps(man["machine"], indent=2)))
    return blocks


def _scaling_blocks(man: dict) -> list[Block]:
    """The settings the map's rule scales, each with its value, its source (the rule or the
    user) and the rule (``manifest.json``'s ``scaling``, written by the study; none in a run
    made before the rule)."""
    scaling = man.get("scaling") or {}
    if not scaling.get("settings"):
        return []
    m = scaling.get("map") or {}
    rows = [
        [
            str(s.get("name")),
            ", ".join(map(str, s["value"]))
            if isinstance(s.get("value"), list)
            else str(s["value"]),
            "the map's rule" if s.get("source") == "rule" else "given by the user",
            str(s.get("rule", "")),
        ]
        for s in scaling["settings"]
    ]
    reward = ""
    if "sparse_from" in scaling:  # a run made before the rule chose the reward has none
        reward = (
            f"; the reward by the share of cells where the Manhattan potential misleads "
            f"({m.get('misleading', 'n/a')}): the sparse reward with the count bonus, an "
            f"annealed step size and twice the episodes from {scaling['sparse_from']} on, "
            "unless a setting of the reward is given"
        )
    return [
        Heading(3, "Defaults from the map"),
        Paragraph(
            f"Settings that scale with the map ({scaling.get('rule', 'the rule')}): the paper "
            f"map's default times area x{m.get('area', 'n/a')} (free cells "
            f"{m.get('free_cells', 'n/a')} / 87) and reach x{m.get('reach', 'n/a')} (shortest "
            f"path {m.get('shortest_path', 'n/a')} / 18), rounded to halves and at least 1"
            f"{reward}. An explicit value wins. The rule reads the whole map, as the "
            "experimenter choosing hyper-parameters does; no observation of the learners uses "
            "it, and the rewards it picks are map-free."
        ),
        Table(["setting", "value", "from", "rule"], rows),
    ]


def _provenance_blocks(run: Run, caps: dict[str, str]) -> list[Block]:
    """What was run: the run table, the manifest and the resolved config (the report's end)."""
    return [
        Heading(2, "What was run"),
        _run_table(run),
        *_scaling_blocks(run.manifest),
        *_manifest_blocks(run.manifest),
        Details("Resolved config (config.json)", json.dumps(run.config, indent=2)),
    ]


def _results_blocks(run: Run, facts: _Facts) -> list[Block]:
    """The headline table: method x headline metric, mean [95% CI]."""
    headers = ["method"] + [METRIC_BY_NAME[m].label for m in HEADLINE_METRICS]
    rows = [
        [method_label(method)]
        + [
            fmt_ci(facts.summary[(method, m)]) if (method, m) in facts.summary else "-"
            for m in HEADLINE_METRICS
        ]
        for method in run.methods
    ]
    return [
        Heading(2, "Results"),
        Paragraph(
            "Mean with 95% CI per method; path metrics count successful greedy paths only, "
            "training metrics learners only. Fewer is better except success."
        ),
        Table(headers, rows),
    ]


def _reading_blocks(run: Run, facts: _Facts, comparisons) -> list[Block]:
    """The honest reading: one verdict per metric, the main pair, what the tests are."""
    reading = (*HEADLINE_METRICS, "mean_return")
    items = [facts.verdict(k) for k in reading]
    pair = tuple(order_methods(run.learners)[:2])  # the paper's DQN and PPO where both ran
    if len(pair) == 2:
        items.insert(0, facts.pair_reading(*pair, reading))
    n_tests = sum(1 for r in comparisons if math.isfinite(r["p_value"]))
    if n_tests:
        items.append(
            f"The p-values are two-sided Mann-Whitney U tests between experiments, {n_tests} in "
            "all and not corrected for multiple comparisons; P(A better than B) counts ties as "
            "half."
        )
    planners = [m for m in run.methods if m not in run.learners]
    if planners:
        known = [
            PLANNER_KNOWLEDGE.get(m, f"{method_label(m)} is a classic planner") for m in planners
        ]
        items.append("The planners are references, not competitors: " + "; ".join(known) + ".")
    return [Heading(2, "Reading the results"), BulletList(items)]


def _statistics_blocks(summary) -> list[Block]:
    """Every summary row: n, mean, median and IQM with their CIs."""
    rows = [
        [
            method_label(r["method"]),
            r["metric"],
            str(r["n"]),
            fmt_ci(r, "mean"),
            fmt_ci(r, "median"),
            fmt_ci(r, "iqm"),
        ]
        for r in summary
    ]
    return [
        Heading(2, "All statistics"),
        Paragraph("Also in summary.csv (one row per method × metric) and comparisons.csv."),
        Table(
            ["method", "metric", "n", "mean [95% CI]", "median [95% CI]", "IQM [95% CI]"],
            rows,
        ),
    ]


def _comparison_blocks(comparisons) -> list[Block]:
    """The pairwise tests of the headline metrics (nothing when there are none)."""
    rows = [
        [
            r["metric"],
            f"{method_label(r['a'])} vs {method_label(r['b'])}",
            fmt_value(r["mean_a"], r["metric"]),
            fmt_value(r["mean_b"], r["metric"]),
            fmt_p(r["p_value"]).removeprefix("p ").removeprefix("= "),
            fmt_value(r["prob_improvement"], decimals=2),
        ]
        for r in comparisons
        if r["metric"] in HEADLINE_METRICS
    ]
    if not rows:
        return []
    return [
        Heading(3, "Pairwise comparisons"),
        Table(["metric", "A vs B", "mean A", "mean B", "p (Mann-Whitney)", "P(A better)"], rows),
    ]


_IQM_NOTE = Paragraph(
    "IQM: interquartile mean, scipy.stats.trim_mean(x, 0.25) (the mean after "
    "cutting floor(n/4) values from each end). Figures are also in figures/ "
    "as SVG."
)


def _document(
    run: Run, summary, comparisons, stamp: str, training: bool = False, aware=None, tuned=None
) -> list[Block]:
    """The whole report, in reading order (``training``: the diagnostics figure was drawn;
    ``aware``: :func:`turn_aware_view`'s, looked up when not given; ``tuned``: the fine-tuned
    navigator's run, :func:`~gridnav.analysis.report.finetune.finetuned_run`'s)."""
    from gridnav.analysis.plots import FIGURES

    facts = _Facts(run, summary, comparisons)
    caps = captions(run, facts)
    aware = aware or turn_aware_view(run)
    if aware is not None:
        companion = aware[0]
        caps["fig4_smoothness"] += (
            f" Beside each learner: the same learner in the turn-aware world (heading observed, "
            f"turn cost {companion.world.turn_cost:g}{_warmup_words(companion.world)}; "
            f"{TURN_AWARE}/, see Smooth paths, learned)."
        )
    first = ("fig3_collisions", "fig2_paths")  # the paper's two figures open the report
    rest = [name for name in FIGURES if name not in first]
    if training:
        rest.append("fig7_training")
        caps["fig7_training"] = (
            "What the learners' updates did, per chunk of training: DQN's TD loss, mean max Q, "
            "epsilon and step size; PPO's policy and value losses, entropy, approximate KL, "
            "clip fraction and explained variance (training.parquet)."
        )
    return [
        *_intro_blocks(run, stamp),
        *_results_blocks(run, facts),
        *_figure_blocks(first, caps),
        *_reading_blocks(run, facts, comparisons),
        *_animation_blocks(run),
        *_reward_blocks(run),
        Heading(2, "More figures"),
        *_figure_blocks(rest, caps),
        *_turn_aware_blocks(run, aware),
        *finetune_blocks(run, tuned),
        *_statistics_blocks(summary),
        *_comparison_blocks(comparisons),
        _IQM_NOTE,
        *_provenance_blocks(run, caps),
    ]


def _warmup_words(world) -> str:
    """How the turn cost came in, where it was ramped (``WorldConfig.turn_warmup``)."""
    if not world.turn_warmup:
        return ""
    return f", ramped in linearly over the first {world.turn_warmup} episodes"


def _turn_aware_blocks(run: Run, aware) -> list[Block]:
    """What the turn-aware companion (``gridnav reproduce --turn-aware C``) bought and cost:
    greedy turns, optimal-length paths, training collisions and the first successful episode
    of each of its learners against the same learner in the plain world (``aware``:
    :func:`turn_aware_view`'s)."""
    if aware is None:
        return []
    companion, merged, merged_summary = aware
    facts = _Facts(merged, merged_summary, [])
    cost = companion.world.turn_cost
    rows, sentences = [], []
    for m in (x for x in companion.learners if x in run.learners):
        t = m + TURN_AWARE_SUFFIX

        def optimal(method):
            ratio = merged.eval_column(method, "length_ratio")
            ok = merged.eval_column(method, "success").astype(bool)
            return f"{int((ok & (ratio == 1.0)).sum())}/{ok.size}"

        plain, turned = facts.row(m, "train_collisions"), facts.row(t, "train_collisions")
        ratio = turned["mean"] / plain["mean"] if plain and turned and plain["mean"] > 0 else None
        change = "n/a" if ratio is None else f"{100 * (ratio - 1):+.0f} %"
        rows.append(
            (
                method_label(m),
                f"{facts.ci(m, 'turns')} → {facts.ci(t, 'turns')}",
                f"{optimal(m)} → {optimal(t)}",
                f"{facts.ci(m, 'train_collisions')} → {facts.ci(t, 'train_collisions')}",
                change,
                f"{facts.ci(m, 'first_success_episode')} → {facts.ci(t, 'first_success_episode')}",
            )
        )
        more = (
            "has no training collisions to compare"
            if ratio is None
            else f"collides {abs(ratio - 1):.0%} {'more' if ratio > 1 else 'less'} often while "
            "training"
        )
        sentences.append(
            f"{method_label(m)} turns {facts.ci(t, 'turns')} times on its greedy paths with the "
            f"turn cost against {facts.ci(m, 'turns')} without, {more}, and first reaches the "
            f"goal in training at episode {facts.ci(t, 'first_success_episode')} against "
            f"{facts.ci(m, 'first_success_episode')}"
        )
    ref = facts.row("fewest_turns", "turns")
    optimum = f" (the fewest-turns optimum: {ref['mean']:.0f})" if ref else ""
    return [
        Heading(2, "Smooth paths, learned"),
        Paragraph(
            f"The same protocol and seeds in the turn-aware world ({TURN_AWARE}/, its own run "
            f"folder): the heading observed and a turn cost of {cost:g} per right angle turned "
            f"(a reversal pays twice){_warmup_words(companion.world)}. "
            + "; ".join(sentences)
            + f"{optimum}. Figure 4 shows "
            "both beside each other."
        ),
        Table(
            (
                "learner",
                "greedy turns (plain → turn-aware)",
                "optimal-length paths",
                "training collisions",
                "change",
                "first successful episode",
            ),
            rows,
        ),
    ]


def _animation_blocks(run: Run) -> list[Block]:
    """One animated greedy episode per learner, where the run folder has one
    (``animations/<learner>-0.gif``, written by ``gridnav report`` and ``reproduce``)."""
    found = [
        (m, run.path / "animations" / f"{m}-0.gif")
        for m in run.learners
        if (run.path / "animations" / f"{m}-0.gif").is_file()
    ]
    if not found:
        return []
    return [
        Heading(2, "Watching the learners"),
        *(
            Animation(
                f"animations/{path.name}",
                str(path),
                f"{method_label(m)}, experiment 0: its final greedy episode (trail filled, "
                "cells its sensors report framed in blue, a blocked move ringed in orange).",
            )
            for m, path in found
        ),
    ]
