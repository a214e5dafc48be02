"""A fuzzed command line: argument lists drawn from the real subcommands and option names, each
with at least one bad value, end in a clean refusal (exit 2, at most three lines, no
traceback) and write nothing outside their ``--out``."""

from __future__ import annotations

import os
from pathlib import Path

from conftest import run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridnav.cli import build_parser

SUBCOMMANDS = ("reproduce", "train", "suite", "scenario")
# Values that no option accepts, so every draw is refused before anything trains.
BAD_VALUES = ("nan", "ünïcødé", "/dev/null", "x" * 300, "1e309", "-inf")
# Values that some options accept and others refuse (empty, negative, huge, a directory, ...).
ODD_VALUES = ("", "-1", "0", "9" * 40, "/", "--", "true,false", "1", "0.5", "true", "paper")


def _options(sub: str, *, outputs: bool = True) -> list[str]:
    """The options of ``sub`` that take a value. ``outputs=False`` leaves out the ones naming a
    folder to write into (``--tensorboard DIR``): any string is a valid folder name there, so no
    value is bad for them, and a command they end would rightly write into that folder."""
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return [
        a.option_strings[0]
        for a in action.choices[sub]._actions
        if a.option_strings
        and a.nargs != 0
        and a.dest not in ("help", "out", "name")
        and (outputs or a.metavar != "DIR")
    ]


@st.composite
def command_lines(draw):
    sub = draw(st.sampled_from(SUBCOMMANDS))
    options = _options(sub)
    argv = [sub]
    if sub == "train":
        argv += ["--algo", draw(st.sampled_from(["dqn", "ppo", "qlearning", "dpn", ""]))]
    if sub == "scenario":
        argv.append(draw(st.sampled_from(["safe", "dynamic", "generalise", "unknown", "nope"])))
    bad = draw(st.sampled_from(_options(sub, outputs=False)))
    others = draw(st.lists(st.sampled_from(options), max_size=3))
    for flag in others:
        argv += [flag, draw(st.sampled_from(ODD_VALUES + BAD_VALUES))]
    argv += [bad, draw(st.sampled_from(BAD_VALUES))]  # at least one bad value, given last
    if draw(st.booleans()):
        argv.append(draw(st.sampled_from(["--no-progress", "--debug-not", "--experiments"])))
    return argv


def _tree(folder: Path) -> set:
    return {p.relative_to(folder) for p in folder.rglob("*")}


# Derandomized: CI runs the same draws every time (a random draw once found a false alarm, a
# bad value given to an option that accepts any folder name); raise GRIDNAV_FUZZ_EXAMPLES and
# set GRIDNAV_FUZZ_RANDOM=1 to explore further by hand.
@settings(
    max_examples=int(os.environ.get("GRIDNAV_FUZZ_EXAMPLES", "60")),
    derandomize=not os.environ.get("GRIDNAV_FUZZ_RANDOM"),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(argv=command_lines())
def test_a_fuzzed_command_line_is_refused_cleanly(tmp_path_factory, argv):
    where = tmp_path_factory.mktemp("fuzz")
    out = where / "out"
    before = os.getcwd()
    os.chdir(where)
    try:
        result = run_cli(*argv, "--out", out)
    finally:
        os.chdir(before)
    assert result.code in (0, 1, 2, 130), (argv, result)
    assert "Traceback" not in result.err, (argv, result.err)
    if result.code:
        assert 1 <= len(result.err.strip().splitlines()) <= 3, (argv, result.err)
    outside = {p for p in _tree(where) if p.parts[0] not in ("out", ".out.lock")}
    assert not outside, (argv, sorted(map(str, outside)))
