"""The command line: ``gridnav reproduce | train | report | eval | animate | export | scenario |
sweep | suite | map``.

Every error is one line on stderr and exit status 2 (``--debug`` shows the traceback).
Config fields are exposed as options generated from the dataclasses, with their docstrings as
help, e.g. ``--dqn.lr 0.001`` or ``--world.shaping 0``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from gridnav.agents.registry import default_methods, learner_names, method_names, records
from gridnav.cli import batch, finetune
from gridnav.cli.batch import SCENARIO_METHODS, _suite_config  # noqa: F401  (re-exported)
from gridnav.validation import field_docs as _field_docs

CHECKPOINT_EVERY_S = 15.0
CHUNK_STEPS = 2000
"""The defaults of ``--checkpoint-every`` and ``--chunk-steps``."""


def _parse_value(text: str, default):
    if isinstance(default, bool):
        low = text.lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        return text
    if isinstance(default, tuple):
        try:
            return tuple(int(x) for x in text.replace("(", "").replace(")", "").split(",") if x)
        except ValueError:
            return text
    if isinstance(default, int) or default is None:
        try:
            return int(text)
        except ValueError:
            pass
    if isinstance(default, float | int) or default is None:
        try:
            return float(text)
        except ValueError:
            return text
    return text


def _add_config_options(parser, prefix: str, cls):
    group = parser.add_argument_group(f"{prefix} settings")
    docs = _field_docs(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else None
        group.add_argument(
            f"--{prefix}.{f.name}",
            dest=f"{prefix}.{f.name}",
            metavar="V",
            default=None,
            help=f"{docs.get(f.name, '')} (default: {default})",
        )


def _overrides(args, prefix: str, cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        raw = getattr(args, f"{prefix}.{f.name}", None)
        if raw is not None:
            default = f.default if f.default is not dataclasses.MISSING else None
            out[f.name] = _parse_value(raw, default)
    return out


def _add_run_options(p, out_help: str, per: str = ""):
    """The options a study and a suite share: protocol, moves, observation, where the results
    go, run controls, and every world and learner setting."""
    from gridnav.agents.registry import config_class
    from gridnav.world.config import WorldConfig

    p.add_argument(
        "--experiments",
        type=int,
        default=None,
        help=f"independent experiments N {per}(default 100)",
    )
    p.add_argument(
        "--episodes", type=int, default=None, help="episodes per experiment M (default 500)"
    )
    p.add_argument("--seed", type=int, default=None, help="base seed (default 0)")
    p.add_argument("--connectivity", type=int, default=None, help="4 (default) or 8")
    p.add_argument("--observation", default=None, help="local (default), onehot or grid")
    p.add_argument("--out", default=None, help=out_help)
    p.add_argument("--name", default=None, help="run name under runs/")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--checkpoint-every",
        type=float,
        default=CHECKPOINT_EVERY_S,
        metavar="S",
        help="seconds between checkpoints of the training state (0 = every chunk)",
    )
    p.add_argument(
        "--chunk-steps",
        type=int,
        default=CHUNK_STEPS,
        metavar="N",
        help="env steps per compiled chunk (progress and checkpoint granularity)",
    )
    _add_config_options(p, "world", WorldConfig)
    for name in learner_names():
        _add_config_options(p, name, config_class(name))


def _add_study_options(p, algos_default: str):
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="a TOML or JSON study config (a run's config.json works); options win",
    )
    p.add_argument(
        "--map",
        default=None,
        help="paper (default), a bundled map (maze, rooms, trap), random:SEED[:WxH], "
        "family:NAME:WxH:SEED[:k=v,...], a MovingAI PATH.map[#N] (read by its header) or "
        "movingai:PATH.map[#N], an ASCII .txt or a ROS .yaml",
    )
    _add_run_options(p, "run folder (default runs/<name>)")


def _study_config(args, methods):
    """The study's config: ``--config FILE`` as the base, explicit options on top."""
    from gridnav.agents.registry import config_class
    from gridnav.experiments.config import StudyConfig, read_config_file
    from gridnav.world.config import WorldConfig

    data = read_config_file(args.config) if args.config else {}
    for key in ("map", "connectivity", "observation"):
        if getattr(args, key) is not None:
            data[key] = getattr(args, key)
    protocol = dict(data.get("protocol") or {})
    for key in ("experiments", "episodes", "seed"):
        if getattr(args, key) is not None:
            protocol[key] = getattr(args, key)
    data["protocol"] = protocol
    if methods is not None:
        data["methods"] = list(methods)
    world = dict(data.get("world") or {})
    world.update(_overrides(args, "world", WorldConfig))
    data["world"] = world
    algos = {k: dict(v) for k, v in dict(data.get("algos") or {}).items()}
    for name in learner_names():
        given = _overrides(args, name, config_class(name))
        if given:
            algos.setdefault(name, {}).update(given)
    data["algos"] = algos
    return StudyConfig.from_dict(data)


def _out_dir(args, default_name: str) -> Path:
    if args.out:
        return Path(args.out)
    return Path("runs") / (args.name or default_name)


def _run(config, out, args, meanwhile=None):
    from gridnav.experiments.study import run_study
    from gridnav.validation import finite, positive_int

    finite("checkpoint_every", args.checkpoint_every, 0)
    positive_int("chunk_steps", args.chunk_steps)
    run_study(
        config,
        out,
        progress=not args.no_progress,
        log=_info,
        checkpoint_every_s=args.checkpoint_every,
        chunk_steps=args.chunk_steps,
        tensorboard=getattr(args, "tensorboard", None),
        meanwhile=meanwhile,
    )


def _cmd_reproduce(args):
    from gridnav.analysis.plots import close_worker, spawn_worker
    from gridnav.analysis.report import build_report, format_summary_table, preload
    from gridnav.analysis.stats import TURN_AWARE
    from gridnav.experiments.animate import animate_learners
    from gridnav.experiments.study import turn_aware_config

    methods = (
        None if args.algos is None else [m.strip() for m in args.algos.split(",") if m.strip()]
    )
    config = _study_config(args, methods)
    out = _out_dir(args, Path(config.map).stem.split(":")[0])
    # Checked before anything trains, so a refused cost loses no time.
    if args.turn_warmup is not None and args.turn_aware is None:
        raise ValueError(
            f"turn_warmup: got {args.turn_warmup}, allowed only with --turn-aware (it ramps in "
            "the companion's turn cost)"
        )
    companion = None
    if args.turn_aware is not None:
        companion = turn_aware_config(config, args.turn_aware, args.turn_warmup or 0)
    target = finetune.check(args, config)
    # The figure worker imports its libraries on the core that the study's start leaves idle.
    worker = spawn_worker()
    try:
        _run(config, out, args, meanwhile=preload)
        if companion is not None:  # its own study (resumable, locked) inside the run folder
            _info(f"turn-aware companion: {', '.join(companion.learners)} in {out / TURN_AWARE}")
            _run(companion, out / TURN_AWARE, args)
        tuned = finetune.run(args, target, config, out)
        html = build_report(out, meanwhile=lambda: animate_learners(out), worker=worker)
    finally:
        close_worker(worker)  # one the report did not take (a failed or interrupted study)
    print(format_summary_table(out))
    if tuned is not None:
        print(finetune.summary_line(tuned))
    print(f"report: {html}")
    print(f"        {out / 'report.md'}")


def _cmd_train(args):
    config = _study_config(args, [args.algo])
    out = _out_dir(args, f"{args.algo}-{Path(config.map).stem.split(':')[0]}")
    target = finetune.check(args, config)
    _run(config, out, args)
    tuned = finetune.run(args, target, config, out)
    if tuned is not None:
        print(finetune.summary_line(tuned))
    print(f"run folder: {out}")


def _cmd_report(args):
    from gridnav.analysis.report import build_report, format_summary_table
    from gridnav.experiments.animate import animate_learners

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"run_dir: {run_dir} is not a folder")
    html = build_report(run_dir, meanwhile=lambda: animate_learners(run_dir))
    print(format_summary_table(run_dir))
    print(f"report: {html}")


def _cmd_eval(args):
    from gridnav.experiments.evaluate import evaluate_run, summary_lines

    out = evaluate_run(args.run_dir, map_spec=args.map, episodes=args.episodes, seed=args.seed)
    for line in summary_lines(out):
        print(line)
    print(f"evaluation: {out / 'evaluation.parquet'}")


def _cmd_animate(args):
    from gridnav.experiments.animate import animate

    out = animate(args.run_dir, args.method, args.experiment, args.out, args.fps, args.cell_pixels)
    print(f"animation: {out}")


def _cmd_export(args):
    from gridnav.experiments.export import export_policy

    out = export_policy(args.run_dir, args.method, args.experiment, args.format, args.out)
    print(f"policy: {out}")


JAX_COMMANDS = (
    "train",
    "reproduce",
    "scenario",
    "sweep",
    "suite",
    "report",
    "eval",
    "animate",
    "navigator",
    "navigate",
)
"""The commands that run JAX programs, so they keep them in the XLA cache (``report`` too: the
greedy episodes it replays for its animations are small programs that every new process
compiled again without it)."""


def _enable_compilation_cache() -> None:
    """Keep XLA's compiled programs on disk, so a rerun skips most compile time.

    ``GRIDNAV_CACHE_DIR`` names the folder (default ``~/.cache/gridnav/xla``); set it empty to
    turn the cache off. Results do not depend on it: the same program is loaded or rebuilt.
    """
    import os

    from gridnav.cli.doctor import cache_folder

    folder = cache_folder()
    if folder is None:
        return
    folder = str(folder)
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # an unwritable cache only costs compile time
    # Every program is kept, the smallest too: each eager op outside jit (a map's params, the
    # exact check, the animations' replays) compiles a program of its own in every new process,
    # dozens of them per study, and loading one from the cache costs a fraction of compiling it
    # (benchmarks/reproduce_time.py times the whole study, cold and warm).
    if "jax" in sys.modules:
        import jax

        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    else:  # JAX reads these when first imported: a config refused before then never waits for it
        os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
        os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"


def _info(msg):
    print(msg, file=sys.stderr)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (not the whole usage of a 130-option command)."""

    def error(self, message):
        self.exit(2, f"gridnav: error: {message} (see {self.prog} --help)\n")


def _add_tensorboard_option(p) -> None:
    p.add_argument(
        "--tensorboard",
        default=None,
        metavar="DIR",
        help="write live TensorBoard event files of the training diagnostics into DIR",
    )


def _add_study_parsers(sub) -> None:
    """``reproduce`` and ``train``: the paper's protocol into a new run folder."""
    p = sub.add_parser("reproduce", help="the paper's study: every method, figures, report")
    _add_study_options(p, ",".join(method_names()))
    p.add_argument(
        "--algos",
        default=None,
        help=f"comma-separated methods of {', '.join(method_names())} "
        f"(default: {','.join(default_methods())})",
    )
    _add_tensorboard_option(p)
    finetune.add_option(p)
    p.add_argument(
        "--turn-aware",
        type=float,
        default=None,
        metavar="C",
        help="also train DQN and PPO with the heading observed and turn cost C per right angle "
        "(a companion study in RUN/turn-aware) and set them beside the plain ones in Figure 4",
    )
    p.add_argument(
        "--turn-warmup",
        type=int,
        default=None,
        metavar="K",
        help="with --turn-aware: ramp the turn cost in linearly over each experiment's first K "
        "episodes (world.turn_warmup; default 0, the full cost from the first episode)",
    )
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("train", help="one learner's N x M protocol into a run folder")
    p.add_argument(
        "--algo",
        default=None,
        help=f"one of {', '.join(learner_names())} (required; with --init-from, default "
        f"{finetune.DEFAULT_ALGO})",
    )
    _add_study_options(p, "")
    _add_tensorboard_option(p)
    finetune.add_option(p)
    p.set_defaults(func=_cmd_train, usage_error=p.error)


def _add_run_folder_parsers(sub) -> None:
    """``report``, ``eval``, ``animate`` and ``export``: what is read from a saved run folder."""
    p = sub.add_parser("report", help="figures, tables and report of a saved run")
    p.add_argument("run_dir")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("eval", help="evaluate a run's saved policies, on its map or another")
    p.add_argument("run_dir")
    p.add_argument("--map", default=None, help="another map spec (default: the run's map)")
    p.add_argument("--episodes", type=int, default=1, help="greedy episodes per experiment")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("animate", help="an animated GIF of a trained policy's greedy episode")
    p.add_argument("run_dir")
    p.add_argument("--method", default=None, help="a learner of the run (default: the first)")
    p.add_argument("--experiment", type=int, default=0, help="which experiment's policy")
    p.add_argument("--out", default=None, help="the GIF (default RUN_DIR/animations/M-I.gif)")
    p.add_argument("--fps", type=int, default=4, help="frames per second")
    p.add_argument("--cell-pixels", type=int, default=24, help="side of one cell in pixels")
    p.set_defaults(func=_cmd_animate)

    p = sub.add_parser("export", help="a trained policy as an ONNX or npz file")
    p.add_argument("run_dir")
    p.add_argument(
        "--method",
        required=True,
        help="a learner with an exportable policy: "
        + ", ".join(r.name for r in records() if r.exportable),
    )
    p.add_argument("--experiment", type=int, default=0, help="which experiment's policy")
    p.add_argument("--format", default="onnx", help="onnx (default) or npz")
    p.add_argument("--out", default=None, help="the file (default RUN_DIR/export/M-I.FORMAT)")
    p.set_defaults(func=_cmd_export)


def _add_batch_parsers(sub) -> None:
    """``scenario``, ``sweep``, ``suite`` and ``map``: many cells, or no learner at all."""
    p = sub.add_parser("scenario", help="beyond the paper: safe | unknown | dynamic | generalise")
    p.add_argument("scenario", help="safe, unknown, dynamic or generalise")
    _add_study_options(p, "")
    batch._add_executor_options(p, "map count of generalise, or the whole of the others")
    p.set_defaults(func=batch._cmd_scenario)

    p = sub.add_parser("sweep", help="many configurations x many experiments (local or Ray)")
    p.add_argument("sweep_file", nargs="?", help="a sweep TOML (see examples/sweep.toml)")
    p.add_argument("--out", default=None, help="the sweep folder (default runs/sweep-<name>)")
    batch._add_executor_options(p, "cell (one study)")
    p.add_argument("--yes", action="store_true", help="run a sweep of more than 64 cells")
    p.add_argument("--status", action="store_true", help="show done / running / failed cells")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=batch._cmd_sweep)

    p = sub.add_parser("suite", help="the paper's protocol on every map of a suite, and a report")
    batch._add_suite_options(p)
    p.set_defaults(func=batch._cmd_suite)

    p = sub.add_parser("map", help="print a map and its shortest-path length")
    p.add_argument("spec", nargs="?", default="paper")
    p.add_argument("--connectivity", type=int, default=4)
    p.set_defaults(func=batch._cmd_map)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    parser = _Parser(
        prog="gridnav", description="Reinforcement-learning robot navigation on grids."
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_study_parsers(sub)
    _add_run_folder_parsers(sub)
    _add_batch_parsers(sub)
    from gridnav.cli import doctor
    from gridnav.experiments.navigator.commands import add_parsers

    add_parsers(sub, _field_docs)
    doctor.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--debug" in argv:  # a global flag, accepted anywhere (after the subcommand too)
        argv = ["--debug", *(a for a in argv if a != "--debug")]
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "command", None) == "train" and args.algo is None:
            if args.init_from is None:  # argparse's own refusal of a missing required option
                args.usage_error("the following arguments are required: --algo")
            args.algo = finetune.DEFAULT_ALGO
    except SystemExit as e:
        return int(e.code or 0)
    try:
        if getattr(args, "command", None) == "train":
            from gridnav.validation import choice

            choice("algo", args.algo, learner_names())
        if args.command in JAX_COMMANDS:
            _enable_compilation_cache()
        code = args.func(args)
    except (ValueError, OSError) as e:
        if args.debug:
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"gridnav: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gridnav: interrupted; no results were written", file=sys.stderr)
        return 130
    except Exception as e:
        from gridnav.experiments.interrupts import StudyInterrupted

        if not isinstance(e, StudyInterrupted):
            raise
        print(f"gridnav: {e}", file=sys.stderr)
        return 130
    return code or 0
