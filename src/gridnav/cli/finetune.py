"""``--init-from P`` of ``gridnav train`` and ``gridnav reproduce``: the option, its check
before anything trains, the fine-tuning after the study and the line the command prints.

``gridnav train --init-from P`` without ``--algo`` trains DQN from scratch beside the
fine-tuned navigator (the comparison the paper's question asks for)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

DEFAULT_ALGO = "dqn"
"""The learner ``gridnav train --init-from P`` trains from scratch when ``--algo`` is not given."""


def add_option(p) -> None:
    p.add_argument(
        "--init-from",
        default=None,
        metavar="P",
        help="also fine-tune the navigator policy file P (a policy.npz of `gridnav navigator "
        "train`; the shipped one is gridnav/policies/navigator.npz) on the study's map, the same "
        "experiments x episodes and seeds, with its own PPO update, reward and belief "
        "observation (PLANNER-ASSISTED when P observes the subgoal), into RUN/finetune; the "
        "report sets its training collisions beside the learners trained from scratch",
    )


def check(args, config):
    """The checked policy of ``--init-from`` for the study ``config``, or None without it."""
    if getattr(args, "init_from", None) is None:
        return None
    from gridnav.experiments.navigator.finetune import check_init_from, check_map
    from gridnav.experiments.study import study_map

    target = check_init_from(args.init_from, config)
    check_map(study_map(config))
    return target


def run(args, target, config, out: Path):
    """Fine-tune ``target`` into ``out``'s finetune folder (nothing without a target)."""
    if target is None:
        return None
    from gridnav.experiments.navigator.finetune import finetune_into

    return finetune_into(
        out, target, config, progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr)
    )


def summary_line(folder: Path) -> str:
    """The fine-tuned navigator's training collisions per experiment beside each learner's from
    scratch, from the folder's ``summary.csv``."""
    from gridnav.analysis.report.formatting import fmt_ci
    from gridnav.analysis.stats import FINETUNED_METHOD, method_label, read_summary_csv

    rows = [
        r for r in read_summary_csv(folder / "summary.csv") if r["metric"] == "train_collisions"
    ]
    mine = next(r for r in rows if r["method"] == FINETUNED_METHOD)
    others = [
        f"{method_label(r['method'])} from scratch {fmt_ci(r)}" for r in rows if r is not mine
    ]
    policy = json.loads((folder / "config.json").read_text(encoding="utf-8"))["policy"]
    kind = " (planner-assisted)" if policy.get("planner_assisted") else ""
    return (
        f"training collisions per experiment: {method_label(FINETUNED_METHOD)}{kind} "
        f"{fmt_ci(mine)}" + (f"; {'; '.join(others)}" if others else "")
    )
