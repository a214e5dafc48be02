"""The report's section on a run's fine-tuned navigator (``RUN/finetune``, written by
``gridnav train|reproduce --init-from P``): its training collisions per experiment, greedy
success and first successful episode beside each learner's of the run, trained from scratch on
the same map, protocol and seeds."""

from __future__ import annotations

import math

from gridnav.analysis.report.blocks import Block, Heading, Paragraph, Table
from gridnav.analysis.report.formatting import fmt_p, fmt_value
from gridnav.analysis.stats import (
    FINETUNED,
    FINETUNED_METHOD,
    Run,
    compare,
    describe,
    method_label,
    metric_values,
)

COLUMNS = ("train_collisions", "success", "length_ratio", "first_success_episode")
"""The section's metrics, in its table's order."""


def finetuned_run(run: Run) -> Run | None:
    """The fine-tuned navigator's folder inside ``run``, or None when there is none; one of
    another map or protocol is refused (it would not answer the run's question)."""
    from gridnav.analysis.stats import inner_run

    return inner_run(run, FINETUNED, "a fine-tuning")


def _ci(values, metric: str) -> str:
    d = describe(values)
    if d.n == 0 or not math.isfinite(d.mean):
        return "n/a"
    if metric == "success":
        return f"{100 * d.mean:.0f}% [{100 * d.mean_lo:.0f}, {100 * d.mean_hi:.0f}]"
    if d.mean_lo == d.mean_hi:
        return fmt_value(d.mean, metric)
    text = (fmt_value(x, metric) for x in (d.mean, d.mean_lo, d.mean_hi))
    return "{} [{}, {}]".format(*text)


def _world_words(config: dict) -> str:
    """The navigator's observation, reward and time limit, from its policy's training config."""
    policy = config.get("policy") or {}
    nav, spec = policy.get("config") or {}, policy.get("spec") or {}
    seen = "an egocentric window of its belief (what its own sensor reported this episode), the "
    seen += "goal's offset" + (", its heading" if spec.get("heading") else "")
    if policy.get("planner_assisted") and spec.get("subgoal_ties"):
        seen += " and, PLANNER-ASSISTED, every move that starts a shortest path on its belief map"
    elif policy.get("planner_assisted"):
        seen += " and, PLANNER-ASSISTED, the first move of a shortest path on its belief map"
    return (
        f"It observes {seen}. Its reward is its training's (goal {nav.get('goal_reward')}, step "
        f"cost {nav.get('step_cost')}, collision penalty {nav.get('collision_penalty')}, "
        f"belief-distance shaping {nav.get('shaping')}, potential-based at gamma "
        f"{nav.get('gamma')}) and its episodes end after {nav.get('steps_per_cell')} steps per "
        "cell of the map; the learners' reward and time limit are the study's (The reward)."
    )


def finetune_blocks(run: Run, tuned: Run | None) -> list[Block]:
    """The section (nothing without a fine-tuned navigator)."""
    if tuned is None:
        return []
    cfg, ft = tuned.config, tuned.config.get("finetune") or {}
    policy = cfg.get("policy") or {}
    nav = policy.get("config") or {}
    protocol = cfg.get("protocol") or {}
    label = method_label(FINETUNED_METHOD)
    sources = [(FINETUNED_METHOD, tuned)] + [(m, run) for m in run.learners]
    rows = [
        [method_label(m) + ("" if m == FINETUNED_METHOD else ", from scratch")]
        + [_ci(metric_values(src, m, c), c) for c in COLUMNS]
        for m, src in sources
    ]
    mine = metric_values(tuned, FINETUNED_METHOD, "train_collisions")
    against = []
    for m in run.learners:
        c = compare(mine, metric_values(run, m, "train_collisions"), "lower")
        against.append(
            f"against {method_label(m)} from scratch {fmt_p(c.p_value)} (two-sided "
            f"Mann-Whitney U), P(fewer collisions) {fmt_value(c.prob_improvement, decimals=2)}"
        )
    kind = "planner-assisted" if policy.get("planner_assisted") else "pure learned"
    text = (
        f"{label} ({kind}) starts every experiment from the policy file {policy.get('file')} "
        f"(SHA-256 {str(policy.get('sha256'))[:12]}), trained on procedural maps of the families "
        f"{', '.join(nav.get('families') or [])}, never on this map, and keeps learning here "
        f"with its own PPO update ({ft.get('n_steps')} steps per update, {ft.get('epochs')} "
        f"epochs of {ft.get('minibatches')} minibatches, learning rate {ft.get('lr')}, its "
        f"imitation weight {nav.get('imitation')}) over the same {protocol.get('experiments')} "
        f"experiments x {protocol.get('episodes')} episodes and seeds. Its actions are sampled "
        "from the policy as it learns; the training collisions are those of these episodes. "
        + _world_words(cfg)
    )
    return [
        Heading(2, "Fine-tuned navigator"),
        Paragraph(text),
        Table(
            [
                "method",
                "training collisions / experiment",
                "greedy success",
                "length ratio",
                "first successful episode",
            ],
            rows,
        ),  # fmt: skip
        Paragraph(
            "Training collisions per experiment of the fine-tuned navigator: "
            + "; ".join(against or ["no learner of the run to compare with"])
            + f". Its tables are in {FINETUNED}/ (episodes.parquet, evaluation.parquet, "
            "summary.csv)."
        ),
    ]
