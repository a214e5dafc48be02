"""The navigator's subcommands: ``gridnav navigator train | eval | export`` and ``navigate``.

Every field of :class:`~gridnav.agents.navigator.NavigatorConfig` is an option of ``navigator
train`` with its docstring as help (``--updates 300``, ``--sizes 10,20``, ``--subgoal``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from pathlib import Path


def _config_class():
    from gridnav.agents.navigator_config import NavigatorConfig

    return NavigatorConfig


def _tuple_of(kind):
    def parse(text: str):
        try:
            return tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"got {text!r}, allowed comma-separated {kind.__name__}s"
            ) from None

    return parse


def add_parsers(sub, field_docs) -> None:
    """Add ``navigator`` (with ``train``, ``eval``, ``export``) and ``navigate`` to ``sub``."""
    cls = _config_class()
    nav = sub.add_parser("navigator", help="one policy for every map: train | eval | export")
    nsub = nav.add_subparsers(dest="navigator_command", required=True)

    p = nsub.add_parser("train", help="train the navigator on procedural maps of every family")
    p.add_argument(
        "--out",
        default=None,
        help="the run folder (default runs/navigator, runs/navigator-subgoal with --subgoal)",
    )
    p.add_argument(
        "--eval-every", type=int, default=10, help="updates between held-out evaluations"
    )
    p.add_argument(
        "--eval-maps",
        type=int,
        default=64,
        help="held-out maps per family and size at each evaluation",
    )
    p.add_argument(
        "--checkpoint-every", type=float, default=30.0, help="seconds between checkpoints"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        default = f.default
        flag = "--" + f.name.replace("_", "-")
        helptext = f"{docs.get(f.name, '')} (default: {default})"
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=helptext)
        elif f.name == "families":
            p.add_argument(flag, default=None, help=helptext + "; 'all' or comma-separated names")
        elif isinstance(default, tuple):
            kind = float if any(isinstance(v, float) for v in default) else int
            p.add_argument(flag, type=_tuple_of(kind), default=None, help=helptext)
        else:
            p.add_argument(flag, type=type(default), default=None, help=helptext)
    p.set_defaults(func=cmd_train)

    _add_eval_parser(nsub)

    p = nsub.add_parser("export", help="a navigator policy as an ONNX model")
    p.add_argument("--policy", default=None, help="a policy file (default: the pretrained one)")
    p.add_argument("--out", default="navigator.onnx", help="the ONNX file")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("navigate", help="the pretrained navigator on one map: route.json, PNG, GIF")
    p.add_argument("--map", required=True, help="a map spec or file (any format --map reads)")
    p.add_argument("--policy", default=None, help="a policy file (default: the pretrained one)")
    p.add_argument("--out", default="runs/navigate", help="the result folder")
    p.add_argument(
        "--limit",
        type=int,
        default=None,
        help="step limit (default: the policy's training rule, steps_per_cell x cells)",
    )
    _add_act_option(p)
    p.set_defaults(func=cmd_navigate)


def _add_act_option(p) -> None:
    """``--act``: the act rule (gridnav.agents.navigator_act) of ``eval`` and ``navigate``."""
    p.add_argument(
        "--act",
        default=None,
        help="how the policy picks its move: revisit (default: the most probable move not "
        "shown blocked, and a draw from the policy on a cell stood on before), masked (never "
        "a draw) or greedy (the most probable move, blocked or not)",
    )


def _add_eval_parser(nsub) -> None:
    """``navigator eval`` and its options."""
    p = nsub.add_parser("eval", help="a navigator policy on held-out maps, MovingAI files, folders")
    p.add_argument("--policy", default=None, help="a policy file (default: the pretrained one)")
    p.add_argument(
        "--families",
        default="all",
        help="'all', comma-separated family names, or 'none' (only --movingai and --maps)",
    )
    p.add_argument("--sizes", default="10,20", help="map sides, comma-separated (8..32)")
    p.add_argument("--per-cell", type=int, default=1000, help="held-out maps per family and size")
    p.add_argument(
        "--placement",
        default="family",
        help="family (each family's start and goal) or random (drawn among connected cells)",
    )
    p.add_argument(
        "--movingai",
        action="append",
        default=[],
        metavar="FILE.map",
        help="a MovingAI map with its .scen beside it (repeatable; movingai: prefix ok)",
    )
    p.add_argument("--maps", default=None, metavar="DIR", help="a folder of map files")
    p.add_argument("--no-baselines", action="store_true", help="leave Sensing A* out")
    _add_act_option(p)
    p.add_argument(
        "--per-map",
        default=None,
        metavar="LEARNERS",
        help="comma-separated learners (dqn,ppo,qlearning) also trained afresh on a sample of "
        "each cell's maps, the paper's protocol per map (default: none; it takes minutes a cell)",
    )
    p.add_argument("--per-map-maps", type=int, default=20, help="maps of each cell's sample")
    p.add_argument("--per-map-experiments", type=int, default=5, help="experiments per map")
    p.add_argument("--per-map-episodes", type=int, default=500, help="episodes per experiment")
    p.add_argument("--out", default="runs/navigator-eval", help="the result folder")
    from gridnav.experiments.raycluster import add_options

    add_options(p, "family x size of held-out maps")
    p.set_defaults(func=cmd_eval)


def config_from_args(args):
    """The :class:`NavigatorConfig` of ``navigator train``'s options (unset ones: defaults)."""
    cls = _config_class()
    given = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name, None)
        if value is not None:
            given[f.name] = value
    config = cls(**given)
    if "envs" not in given:  # the device's batch (the CPU's is the default; device.py)
        from gridnav.experiments.device import navigator_envs

        envs = navigator_envs(2 * len(config.families), config.envs)
        if envs != config.envs:
            config = dataclasses.replace(config, envs=envs)
    return config


def _act(args) -> str:
    from gridnav.agents.navigator_config import DEFAULT_ACT, check_act

    return check_act(DEFAULT_ACT if args.act is None else args.act)


def _policy(path):
    from gridnav.experiments.navigator import policyfile

    return policyfile.load(path or policyfile.packaged())


def cmd_train(args) -> int:
    from gridnav.experiments.navigator.train import train

    config = config_from_args(args)
    out = Path(args.out or ("runs/navigator-subgoal" if config.subgoal else "runs/navigator"))
    train(
        config,
        out,
        eval_every=args.eval_every,
        eval_maps=args.eval_maps,
        checkpoint_every=args.checkpoint_every,
        progress=not args.no_progress,
        log=lambda m: print(m, file=sys.stderr),
    )
    return 0


def cmd_eval(args) -> int:
    from gridnav.world import procgen_spec as procgen

    if args.per_cell < 1:
        raise ValueError(f"per-cell: got {args.per_cell}, allowed an integer >= 1")
    # 'none': only the MovingAI maps and the map folder given (a user's own maps)
    none = args.families.strip() == "none"
    families = () if none else procgen.check_families(args.families)
    if none and not (args.movingai or args.maps):
        raise ValueError("families: got 'none' with no --movingai and no --maps; nothing to run")
    if none and args.per_map is not None:
        raise ValueError("per-map: trains on family cells, allowed only with --families not 'none'")
    sizes = procgen.check_sizes(args.sizes)
    if args.placement not in procgen.PLACEMENTS:
        raise ValueError(f"placement: got {args.placement!r}, allowed family or random")
    from gridnav.experiments.navigator import evaluate
    from gridnav.experiments.raycluster import check_executor, connected

    check_executor(args.executor, args.address)
    act = _act(args)
    per_map = _per_map_options(args)
    policy = _policy(args.policy)
    baselines = () if args.no_baselines else (evaluate.SENSING,)
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        ray = stack.enter_context(connected(args.address)) if args.executor == "ray" else None
        rows = evaluate.family_rows(
            policy,
            families,
            sizes,
            args.per_cell,
            args.placement,
            baselines,
            progress=lambda c: print(f"  {c}", file=sys.stderr),
            ray=ray,
            per_map=per_map,
            act=act,
        )
    for path in args.movingai:
        rows += evaluate.movingai_rows(policy, path, baselines, act=act)
    if args.maps:
        rows += evaluate.folder_rows(policy, args.maps, baselines, act=act)
    command = (
        "gridnav navigator eval " + " ".join(sys.argv[3:])
        if sys.argv[1:3] == ["navigator", "eval"]
        else "gridnav navigator eval"
    )
    out = evaluate.write(rows, Path(args.out), policy, command.strip(), t0, act)
    print((out / "eval.md").read_text())
    return 0


def _per_map_options(args) -> dict | None:
    """``--per-map``'s options, checked before any work (None without it)."""
    if args.per_map is None:
        return None
    from gridnav.agents.registry import learner_names
    from gridnav.validation import choice, positive_int

    learners = [choice("per-map", x.strip(), learner_names()) for x in args.per_map.split(",")]
    if not learners or len(set(learners)) != len(learners):
        raise ValueError(f"per-map: got {args.per_map!r}, allowed distinct learner names")
    return {
        "learners": learners,
        "maps": positive_int("per-map-maps", args.per_map_maps),
        "experiments": positive_int("per-map-experiments", args.per_map_experiments),
        "episodes": positive_int("per-map-episodes", args.per_map_episodes),
        "seed": 0,
        "executor": args.executor,
        "address": args.address,
        "progress": not getattr(args, "no_progress", False),
        "out": Path(args.out),
    }


def cmd_export(args) -> int:
    from gridnav import runfolder
    from gridnav.experiments.navigator.onnx_export import onnx_bytes

    policy = _policy(args.policy)
    out = Path(args.out)
    data = onnx_bytes(policy)
    runfolder.atomic_write(out, lambda f: f.write(data))
    print(f"navigator: ONNX model written to {out} ({len(data)} bytes)")
    return 0


def cmd_navigate(args) -> int:
    from gridnav.experiments.navigator import navigate
    from gridnav.world.mapfiles import load_map

    act = _act(args)
    policy = _policy(args.policy)
    try:
        grid_map = load_map(args.map, connectivity=4)
    except ValueError as e:
        if "allowed only solvable maps" in str(e):
            raise ValueError(f"map: {args.map} is unsolvable ({str(e).split(';')[0]})") from None
        raise
    if args.limit is not None and args.limit < 1:
        raise ValueError(f"limit: got {args.limit}, allowed an integer >= 1")
    route = navigate.run(policy, grid_map, args.limit, act)
    out = navigate.write(route, grid_map, Path(args.out))
    verdict = "reached the goal" if route["reached_goal"] else "did NOT reach the goal"
    print(
        f"navigate: {grid_map.name}: {verdict} in {route['steps']} steps (optimal "
        f"{route['optimal']}), {route['collisions']} collisions; {out}/route.json, route.png, "
        "route.gif"
    )
    return 0
