"""A fuzzed command line: each draw is a command of a real subcommand with valid options, in a
drawn order, and exactly one bad input of a known class. The refusal is exit status 2 and
exactly one stderr line, the one its class gives (the whole line, or its fixed start where the
rest lists what is allowed), never a traceback, and nothing is written.

The classes, by where the input is refused:

- argparse: a value that looks like an option (``--seed -inf``), a non-integer for an integer
  option, a non-number for a number option, an option no subcommand has;
- validation: a non-finite number, a bad value for a config field (``--world.*``, ``--dqn.*``,
  ...), a config file that does not exist or is not a file, an unknown map, observation, method
  list, learner, scenario or suite, an option a scenario would ignore.
"""

from __future__ import annotations

import os
import re
from functools import cache
from pathlib import Path

import pytest
from conftest import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.agents.registry import learner_names, method_names
from gridnav.cli import build_parser
from gridnav.world.config import OBSERVATION_MODES

SUBCOMMANDS = ("reproduce", "train", "suite", "scenario")
SCENARIOS = ("safe", "unknown", "dynamic", "generalise")
DQN_ONLY = ("dynamic", "generalise")  # scenarios that refuse the options they would ignore
# Options and values every subcommand and scenario accepts (dynamic and generalise all but the
# chunk options, which they refuse as unused): the valid rest of a draw.
GOOD = (
    ("--experiments", "2"),
    ("--episodes", "3"),
    ("--seed", "7"),
    ("--chunk-steps", "100"),
    ("--checkpoint-every", "0"),
    ("--world.step_cost", "0.02"),
    ("--world.shaping", "0.1"),
    ("--no-progress", None),
)
LONG = "x" * 300


@cache
def _actions(sub: str) -> dict:
    """``{first option string: action}`` of the options of ``sub`` that take a value."""
    parser = build_parser()
    command = next(a for a in parser._actions if a.dest == "command")
    return {
        a.option_strings[0]: a
        for a in command.choices[sub]._actions
        if a.option_strings and a.nargs != 0 and a.dest not in ("help", "out", "name")
    }


def _flags(sub: str, action) -> str:
    return "/".join(action.option_strings)


def _usage(message: str, sub: str) -> str:
    """An argparse refusal (``cli._Parser.error``): the whole line."""
    return f"gridnav: error: {message} (see gridnav {sub} --help)"


def _exact(line: str) -> str:
    return "^" + re.escape(line) + "$"


def _starts(line: str) -> str:
    return "^" + re.escape(line)


def _choice(line: str) -> str:
    """A refused choice (``validation.choice``): the whole line, or with a guess added for a
    near miss (`` (did you mean 'dqn'?)``)."""
    return _exact(line) + "|" + _starts(line) + r" \(did you mean '\w+'\?\)$"


# --- the classes: each draws (subcommand, its scenario or None, bad argv, expected regex) ----


@st.composite
def looks_like_an_option(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    flag = draw(st.sampled_from(sorted(_actions(sub))))
    value = draw(st.sampled_from(("-inf", "-nan", "-x")))
    message = f"argument {_flags(sub, _actions(sub)[flag])}: expected one argument"
    return sub, None, [flag, value], _exact(_usage(message, sub))


def _typed(sub: str, kind) -> list[str]:
    return sorted(f for f, a in _actions(sub).items() if a.type is kind)


@st.composite
def not_an_integer(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    flag = draw(st.sampled_from(_typed(sub, int)))
    value = draw(st.sampled_from(("nan", "ünïcødé", "/dev/null", LONG, "1e309", "0.5", "true", "")))
    message = f"argument {_flags(sub, _actions(sub)[flag])}: invalid int value: {value!r}"
    return sub, None, [flag, value], _exact(_usage(message, sub))


@st.composite
def not_a_number(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    flag = draw(st.sampled_from(_typed(sub, float)))
    value = draw(st.sampled_from(("ünïcødé", "/dev/null", LONG, "true", "")))
    message = f"argument {_flags(sub, _actions(sub)[flag])}: invalid float value: {value!r}"
    return sub, None, [flag, value], _exact(_usage(message, sub))


@st.composite
def not_finite(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    flag = draw(st.sampled_from(_typed(sub, float)))
    value = draw(st.sampled_from(("nan", "inf", "1e309", "NaN")))
    shown = float(value)  # what argparse made of it
    dest = _actions(sub)[flag].dest
    # dynamic and generalise refuse it as unused (ignored_by_the_scenario)
    scenario = draw(st.sampled_from(("safe", "unknown"))) if sub == "scenario" else None
    expected = _starts(f"gridnav: error: {dest}: got {shown}, allowed a finite ")
    return sub, scenario, [flag, value], expected


@st.composite
def a_bad_field(draw):
    """A config field (``--group.field``) given a value no field accepts: ``FIELD: got 'V',
    allowed ...`` (checked for every field of every subcommand when this test was written)."""
    sub = draw(st.sampled_from(SUBCOMMANDS))
    scenario = draw(st.sampled_from(("safe", "unknown"))) if sub == "scenario" else None
    flag = draw(st.sampled_from(sorted(f for f in _actions(sub) if "." in f)))
    value = draw(st.sampled_from(("ünïcødé", LONG, "/dev/null")))
    field = flag.split(".", 1)[1]
    return (
        sub,
        scenario,
        [flag, value],
        _starts(f"gridnav: error: {field}: got {value!r}, allowed "),
    )


@st.composite
def a_bad_config_file(draw):
    sub = draw(st.sampled_from(("reproduce", "train", "scenario")))
    value = draw(st.sampled_from(("nan", "ünïcødé", "no/such/config.toml", "/dev/null", "/")))
    why = (
        "does not exist" if value in ("nan", "ünïcødé", "no/such/config.toml") else "is not a file"
    )
    scenario = draw(st.sampled_from(SCENARIOS)) if sub == "scenario" else None
    return sub, scenario, ["--config", value], _exact(f"gridnav: error: config: {value} {why}")


@st.composite
def an_unknown_name(draw):
    """An unknown map, observation, method list or suite: ``NAME: ... 'V'...allowed ...``."""
    kind = draw(st.sampled_from(("map", "observation", "methods", "suite")))
    value = draw(st.sampled_from(("nan", "ünïcødé", "1e309")))
    if kind == "map":
        sub = draw(st.sampled_from(("reproduce", "train")))
        line = f"gridnav: error: map: unknown map {value!r}; allowed 'paper', "
        return sub, None, ["--map", value], _starts(line)
    if kind == "observation":
        sub = draw(st.sampled_from(("reproduce", "train", "suite")))
        line = f"gridnav: error: observation: got {value!r}, allowed one of "
        return sub, None, ["--observation", value], _choice(line + ", ".join(OBSERVATION_MODES))
    if kind == "methods":
        sub, flag = draw(st.sampled_from((("reproduce", "--algos"), ("suite", "--methods"))))
        line = f"gridnav: error: algos: got {value!r}, allowed one of {', '.join(method_names())}"
        return sub, None, [flag, value], _choice(line)
    line = (
        f"gridnav: error: suite: got {value!r}, allowed 'default', 'scale' or a .toml or .json file"
    )
    return "suite", None, ["--suite", value], _exact(line)


@st.composite
def an_unknown_option(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    flag = draw(st.sampled_from(("--debug-not", "--no-such-option", "--world.no_such_field")))
    return (
        sub,
        None,
        [flag],
        _exact(f"gridnav: error: unrecognized arguments: {flag} (see gridnav --help)"),
    )


@st.composite
def an_unknown_learner_or_scenario(draw):
    value = draw(st.sampled_from(("nan", "", "dpn", "ünïcødé", "DQN")))
    if draw(st.booleans()):
        line = f"gridnav: error: algo: got {value!r}, allowed one of {', '.join(learner_names())}"
        return "train", None, ["--algo", value], _choice(line)
    line = f"gridnav: error: scenario: got {value!r}, allowed one of {', '.join(SCENARIOS)}"
    return "scenario", value, [], _choice(line)


@st.composite
def ignored_by_the_scenario(draw):
    """dynamic and generalise train DQN on their own maps: an option they would ignore is
    refused by name (the group for a learner's options)."""
    scenario = draw(st.sampled_from(DQN_ONLY))
    flag, value, name = draw(
        st.sampled_from(
            (
                ("--map", "paper", "map"),
                ("--connectivity", "8", "connectivity"),
                ("--observation", "onehot", "observation"),
                ("--ppo.lr", "0.001", "ppo"),
                ("--qlearning.alpha", "0.5", "qlearning"),
                ("--chunk-steps", "100", "chunk_steps"),
                ("--checkpoint-every", "5", "checkpoint_every"),
            )
        )
    )
    line = f"gridnav: error: {name}: not used by scenario {scenario}, which trains DQN on its "
    return "scenario", scenario, [flag, value], _starts(line + "own generated maps; allowed ")


CLASSES = (
    looks_like_an_option,
    not_an_integer,
    not_a_number,
    not_finite,
    a_bad_field,
    a_bad_config_file,
    an_unknown_name,
    an_unknown_option,
    an_unknown_learner_or_scenario,
    ignored_by_the_scenario,
)


@st.composite
def command_lines(draw, which):
    """``(argv, expected regex)``: a bad input of class ``which`` at a drawn place among valid
    options (an ``--algo`` for ``train``, a scenario's name for ``scenario``); none of them
    repeats the bad option (a later valid value would replace it)."""
    sub, scenario, bad, expected = draw(which())
    if sub == "scenario" and scenario is None:
        scenario = draw(st.sampled_from(SCENARIOS if "." not in bad[0] else ("safe", "unknown")))
    skip = set(bad[:1])
    if scenario in DQN_ONLY:
        skip |= {"--chunk-steps", "--checkpoint-every"}
    good = [(f, v) for f, v in GOOD if f not in skip]
    options = []
    for flag, value in draw(st.lists(st.sampled_from(good), max_size=4, unique=True)):
        options.append([flag] if value is None else [flag, value])
    if sub == "train" and bad[:1] != ["--algo"]:
        options.append(["--algo", draw(st.sampled_from(learner_names()))])
    options.insert(draw(st.integers(0, len(options))), bad)
    head = [sub] if scenario is None else [sub, scenario]
    argv = head + [token for group in options for token in group]
    return argv, expected


def _tree(folder: Path) -> set:
    return {p.relative_to(folder) for p in folder.rglob("*")}


# Derandomized with the rest of the suite (the "ci" Hypothesis profile, tests/conftest.py):
# the same draws every run. HYPOTHESIS_PROFILE=dev draws new ones; raise
# GRIDNAV_FUZZ_EXAMPLES to draw more of each class.
@pytest.mark.parametrize("which", CLASSES, ids=[c.__name__ for c in CLASSES])
@settings(
    max_examples=int(os.environ.get("GRIDNAV_FUZZ_EXAMPLES", "15")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_a_fuzzed_command_line_gets_its_class_s_one_line_refusal(tmp_path_factory, which, data):
    argv, expected = data.draw(command_lines(which), label="argv, expected")
    kind = which.__name__
    where = tmp_path_factory.mktemp("fuzz")
    out = where / "out"
    before = os.getcwd()
    os.chdir(where)
    try:
        result = run_cli(*argv, "--out", out)
    finally:
        os.chdir(before)
    assert "Traceback" not in result.err, (argv, result.err)
    assert result.code == 2, (kind, argv, result)
    lines = result.err.splitlines()
    assert len(lines) == 1, (kind, argv, lines)
    assert re.search(expected, lines[0]), (kind, argv, lines[0], expected)
    assert result.out == "", (kind, argv, result.out)
    assert _tree(where) == set(), (kind, argv, sorted(map(str, _tree(where))))


@pytest.mark.parametrize("flag", ["--map", "--config"])
def test_an_over_long_path_names_its_option(tmp_path, flag):
    result = run_cli("train", "--algo", "dqn", flag, LONG, "--out", tmp_path / "o")
    assert result.code == 2 and len(result.err.splitlines()) == 1
    assert result.err.startswith(f"gridnav: error: {flag[2:]}: "), result.err


@pytest.mark.parametrize("scenario", DQN_ONLY)
@pytest.mark.parametrize("option", [("--checkpoint-every", "inf"), ("--chunk-steps", "100")])
def test_a_scenario_refuses_the_chunk_options_it_ignores(tmp_path, monkeypatch, scenario, option):
    from gridnav.experiments import scenarios

    def trained(*args, **kwargs):
        raise RuntimeError("the scenario ran")

    monkeypatch.setattr(scenarios, "run_scenario", trained)
    result = run_cli("scenario", scenario, *option, "--out", tmp_path / "o")
    assert result.code == 2 and len(result.err.splitlines()) == 1, result
    assert result.err.startswith(f"gridnav: error: {option[0][2:].replace('-', '_')}: "), result.err
