"""Every option a study-like subcommand lists is honoured: setting it changes the resolved config
that the run records (or it is a run control, listed here by name)."""

from __future__ import annotations

import dataclasses

import pytest

from gridnav.cli import _study_config, _suite_config, build_parser
from gridnav.experiments.config import flatten

# Options that steer the run, not the experiment: not part of the recorded config.
RUN_CONTROLS = {
    "out",
    "name",
    "no_progress",
    "checkpoint_every",
    "chunk_steps",
    "debug",
    "config",
    "tensorboard",  # where live curves go, like --out (tests/test_diagnostics.py checks it)
    "turn_aware",  # a companion study with its own recorded config (tests/test_turn_aware.py)
    "turn_warmup",  # the companion's warm-up (tests/test_turn_aware.py)
    "init_from",  # a fine-tuned navigator beside the study, its own config (test_finetune.py)
    "executor",  # where the cells run, not what they run (tests/test_ray.py: the same files)
    "address",  # the Ray cluster the cells run on (tests/test_ray.py)
}
# Values for fields whose generic non-default would be invalid or need a partner.
SPECIAL = {
    "map": "maze",
    "connectivity": "8",
    "observation": "onehot",
    "algos": "dqn,astar",
    "methods": "dqn,astar",
    "world.potential": "bfs",
    "world.turn_cost": None,  # needs --world.heading true: walked as a pair below
    "world.turn_warmup": None,  # needs a turn cost: walked with one below
}
# dest -> (the partner options it needs, the option walked): compared against the partner alone
PAIRS = {
    "world.turn_cost": (["--world.heading", "true"], ["--world.turn_cost", "0.05"]),
    "world.turn_warmup": (
        ["--world.heading", "true", "--world.turn_cost", "0.05"],
        ["--world.turn_warmup", "20"],
    ),
    "dqn.relabel": (["--world.potential", "belief"], ["--dqn.relabel", "true"]),
    "dqn_safe.relabel": (["--world.potential", "belief"], ["--dqn_safe.relabel", "true"]),
    "dqn.n_step_after_goal": (["--dqn.n_step", "3"], ["--dqn.n_step_after_goal", "true"]),
    "dqn_safe.n_step_after_goal": (
        ["--dqn_safe.n_step", "3"],
        ["--dqn_safe.n_step_after_goal", "true"],
    ),
}


def _options(sub: str) -> list:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return [a for a in action.choices[sub]._actions if a.option_strings and a.dest != "help"]


def _value(dest: str, default_config: dict) -> str:
    if dest in SPECIAL:
        return SPECIAL[dest]
    key = dest.replace("experiments", "protocol.experiments")
    key = {"episodes": "protocol.episodes", "seed": "protocol.seed"}.get(dest, key)
    for prefix in ("dqn.", "ppo.", "qlearning.", "random.", "dqn_safe.", "ppo_safe."):
        if dest.startswith(prefix):
            key = "algos." + dest
    default = default_config[key]
    if isinstance(default, bool):
        return "false" if default else "true"
    if isinstance(default, list):
        return "16"
    if isinstance(default, int):
        return str(default * 2 if default else 1)
    if isinstance(default, float):
        return repr(default / 2 if default else 0.125)
    if default is None:
        return {"world.gamma": "0.9", "world.max_steps": "77"}[dest]
    return {
        "world.potential": "bfs",
        "dqn.loss": "huber",
        "dqn_safe.loss": "huber",
        "dqn.init": "torch",
        "dqn_safe.init": "torch",
    }[dest]


def _resolved(sub: str, argv: list) -> dict:
    args = build_parser().parse_args([sub, *argv])
    if sub == "suite":
        return flatten(_suite_config(args).to_dict())
    methods = None
    if sub == "reproduce" and args.algos is not None:
        methods = [m for m in args.algos.split(",") if m]
    return flatten(_study_config(args, methods).to_dict())


@pytest.mark.slow
@pytest.mark.parametrize("sub", ["reproduce", "train", "suite"])
def test_every_listed_option_changes_the_recorded_config(sub):
    base_argv = ["--algo", "dqn"] if sub == "train" else []
    default = _resolved(sub, base_argv)
    walked = 0
    for action in _options(sub):
        dest = action.dest
        if dest in RUN_CONTROLS or dest == "algo" or dest == "suite":
            continue
        flag = action.option_strings[0]
        partner, argv = PAIRS.get(dest) or ([], [flag, _value(dest, default)])
        before = _resolved(sub, base_argv + partner) if partner else default
        changed = _resolved(sub, base_argv + partner + argv)
        differing = {k for k in before.keys() | changed.keys() if before.get(k) != changed.get(k)}
        assert differing, f"{sub} {' '.join(argv)} changed nothing in the recorded config"
        walked += 1
    assert walked > 80  # every learner's and the world's fields, and the protocol


def test_the_walk_can_fail(monkeypatch):
    """An option the resolver dropped is caught: drop --world.shaping and the walk complains."""
    import gridnav.cli as cli

    real = cli._overrides

    def dropping(args, prefix, cls):
        out = real(args, prefix, cls)
        out.pop("shaping", None)
        return out

    monkeypatch.setattr(cli, "_overrides", dropping)
    with pytest.raises(AssertionError, match="world.shaping 0.25 changed nothing"):
        test_every_listed_option_changes_the_recorded_config("train")


def test_config_dataclasses_have_no_field_without_an_option():
    from gridnav.agents.registry import LEARNERS, learner_classes
    from gridnav.world.env import WorldConfig

    listed = {a.dest for a in _options("train")}
    for prefix, cls in [("world", WorldConfig)] + [(n, learner_classes(n)[1]) for n in LEARNERS]:
        for f in dataclasses.fields(cls):
            assert f"{prefix}.{f.name}" in listed, f"{prefix}.{f.name} has no option"
