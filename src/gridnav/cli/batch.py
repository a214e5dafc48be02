"""The batch commands: ``scenario``, ``sweep``, ``suite`` and ``map`` (many cells, or no learner).

The shared option helpers are looked up in :mod:`gridnav.cli` when a command runs (not bound at
import), so the two modules import each other safely and a test that patches one of them there
patches it here too.
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path

from gridnav import cli
from gridnav.agents.registry import learner_names, method_names, suite_methods

SCENARIO_METHODS = {
    "safe": ("dqn", "ppo", "dqn_safe", "ppo_safe", "astar"),
    "unknown": ("dqn", "ppo", "astar", "sensing"),
}


def _cmd_scenario(args):
    from gridnav.experiments.raycluster import check_executor, connected
    from gridnav.validation import choice

    name = choice("scenario", args.scenario, ("safe", "unknown", "dynamic", "generalise"))
    check_executor(args.executor, args.address)
    if name in SCENARIO_METHODS:  # a study with the methods the question needs, and its report
        from gridnav.analysis.report import build_report, format_summary_table

        config = cli._study_config(args, SCENARIO_METHODS[name])
        out = cli._out_dir(args, f"scenario-{name}")
        if args.executor == "ray":
            _study_on_ray(config, out, args.address)
        else:
            cli._run(config, out, args)
        html = build_report(out)
        print(format_summary_table(out))
        print(f"report: {html}")
        return
    import json

    from gridnav.experiments.scenarios import run_scenario
    from gridnav.validation import positive_int

    out = cli._out_dir(args, f"scenario-{name}")
    _refuse_unused_scenario_options(args, name)
    config = cli._study_config(args, ["dqn"])  # the world and DQN settings the options give
    with contextlib.ExitStack() as stack:
        ray = stack.enter_context(connected(args.address)) if args.executor == "ray" else None
        headline = run_scenario(
            name,
            out,
            experiments=20
            if args.experiments is None
            else positive_int("experiments", args.experiments),
            episodes=200 if args.episodes is None else positive_int("episodes", args.episodes),
            seed=0 if args.seed is None else args.seed,
            progress=not args.no_progress and ray is None,
            world=config.world,
            config=config.algos["dqn"],
            study=config,
            ray=ray,
        )
    from gridnav.analysis.report import write_scenario_report

    html = write_scenario_report(out, headline)
    print(json.dumps(headline, indent=2, default=float))
    print(f"report: {html}")


def _study_on_ray(config, out: Path, address) -> None:
    """A scenario's study as one Ray task (sweep's cell: the task writes the run folder, so
    ``out`` must be on a filesystem the node sees)."""
    from gridnav.experiments.raycluster import connected, stream
    from gridnav.experiments.sweep import run_cell

    with connected(address) as ray:
        done = {}
        call = (config.to_dict(), str(out.resolve()), sorted(config.given))
        stream(ray, run_cell, {"study": call}, done.__setitem__)
    if done["study"]["status"] != "done":
        raise ValueError(f"study: failed on the Ray cluster ({done['study']['error']})")


def _refuse_unused_scenario_options(args, name: str) -> None:
    """dynamic and generalise train DQN on their own generated maps: an option they would
    ignore is refused by name rather than silently dropped."""
    from gridnav.agents.registry import config_class

    unused = [k for k in ("map", "connectivity", "observation") if getattr(args, k) is not None]
    # run_scenario trains in one call, with no chunks to size or checkpoint
    if args.checkpoint_every != cli.CHECKPOINT_EVERY_S:
        unused.append("checkpoint_every")
    if args.chunk_steps != cli.CHUNK_STEPS:
        unused.append("chunk_steps")
    for learner in learner_names():
        if learner != "dqn" and cli._overrides(args, learner, config_class(learner)):
            unused.append(f"{learner}.*")
    if args.config:
        from gridnav.experiments.config import read_config_file

        data = read_config_file(args.config)
        unused += [k for k in ("map", "connectivity", "observation") if k in data]
    if unused:
        raise ValueError(
            f"{unused[0].split('.')[0]}: not used by scenario {name}, which trains DQN on its "
            "own generated maps; allowed --world.*, --dqn.*, --experiments, --episodes, --seed "
            "and --config (world and dqn settings)"
        )


def _cmd_sweep(args):
    from gridnav.experiments import sweep

    if args.sweep_file is None and not args.status:
        raise ValueError("sweep_file: missing; allowed a sweep TOML (see examples/sweep.toml)")
    out = args.out or str(Path("runs") / f"sweep-{Path(args.sweep_file or 'sweep').stem}")
    if args.status:
        status = sweep.sweep_status(out)
        print(", ".join(f"{k} {v}" for k, v in status.items()))
        return 0
    result = sweep.run_sweep(
        args.sweep_file,
        out,
        executor=args.executor,
        address=args.address,
        yes=args.yes,
        progress=not args.no_progress,
        log=cli._info,
    )
    print(
        f"{result.done} cells done, {result.failed} failed, {result.skipped} skipped "
        f"in {result.wall_s:.1f} s: {out}"
    )
    return 1 if result.failed else 0


def _suite_config(args):
    """The suite's config: ``--suite`` (default or a file), explicit options on top."""
    from gridnav.agents.registry import config_class
    from gridnav.experiments.suite import SuiteConfig, load_suite
    from gridnav.world.config import WorldConfig

    base = load_suite(args.suite)
    data = base.to_dict()
    for key in ("connectivity", "observation"):
        if getattr(args, key) is not None:
            data[key] = getattr(args, key)
    for key in ("experiments", "episodes", "seed"):
        if getattr(args, key) is not None:
            data["protocol"][key] = getattr(args, key)
    if args.methods is not None:
        data["methods"] = [m.strip() for m in args.methods.split(",") if m.strip()]
    given = set(base.study.given)  # what the suite file names, then what the options do
    given |= {
        f"protocol.{k}" for k in ("experiments", "episodes", "seed") if getattr(args, k) is not None
    }
    world = cli._overrides(args, "world", WorldConfig)
    data["world"].update(world)
    given |= {f"world.{k}" for k in world}
    for name in learner_names():
        options = cli._overrides(args, name, config_class(name))
        data["algos"][name].update(options)
        given |= {f"{name}.{k}" for k in options}
    # every setting is in data now, so from_dict would take them all as given: the map's
    # scaled defaults apply to the others (gridnav.experiments.scaling)
    config = SuiteConfig.from_dict(data)
    return dataclasses.replace(config, study=dataclasses.replace(config.study, given=given))


def _cmd_suite(args):
    from gridnav.analysis.suite_report import build_suite_report, format_suite_table
    from gridnav.experiments.suite import run_suite
    from gridnav.validation import finite, positive_int

    finite("checkpoint_every", args.checkpoint_every, 0)
    positive_int("chunk_steps", args.chunk_steps)
    config = _suite_config(args)
    out = cli._out_dir(args, f"suite-{Path(args.suite).stem}")
    run_suite(
        config,
        out,
        progress=not args.no_progress,
        log=cli._info,
        checkpoint_every_s=args.checkpoint_every,
        chunk_steps=args.chunk_steps,
        executor=args.executor,
        address=args.address,
    )
    html = build_suite_report(out)
    print(format_suite_table(out))
    print(f"report: {html}")
    print(f"        {out / 'report.md'}")


def _add_suite_options(p):

    p.add_argument(
        "--suite",
        default="default",
        metavar="FILE",
        help="default (the families at 10x10 and 20x20, the paper map, maze, rooms, trap), "
        "scale (issue 40's cells: the paper map, the 10x10 families, the 11x11 maze, four "
        "20x20 maps; 20 experiments) or a suite TOML (see examples/suite.toml)",
    )
    p.add_argument(
        "--methods",
        default=None,
        help=f"comma-separated methods of {', '.join(method_names())} "
        f"(default: {','.join(suite_methods())})",
    )
    _add_executor_options(p, "batch (a learner on the maps of one shape)")
    cli._add_run_options(p, "suite folder (default runs/suite-<name>)", per="per map ")


def _add_executor_options(p, unit: str) -> None:
    from gridnav.experiments.raycluster import add_options

    add_options(p, unit)


def _cmd_map(args):
    from gridnav.world.mapfiles import format_ascii, load_map

    grid_map = load_map(args.spec, connectivity=args.connectivity)
    print(format_ascii(grid_map), end="")
    print(
        f"{grid_map.width}x{grid_map.height}, {grid_map.num_obstacles} obstacles, "
        f"start {grid_map.start}, goal {grid_map.goal}, shortest path "
        f"{grid_map.optimal_length} moves"
    )
    from gridnav.experiments.scaling import MISLEADING, MapScale

    scale = MapScale.of(grid_map)
    reward = (
        "the sparse reward with the count bonus, an annealed step size, twice the episodes"
        if scale.sparse
        else "the default reward"
    )
    print(
        f"map rule: area x{scale.area:g}, reach x{scale.reach:g}, misleading "
        f"{scale.misleading:g} (the sparse reward from {MISLEADING:g}): {reward}"
    )
