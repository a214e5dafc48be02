"""The table of malformed inputs: each gets exactly one line naming the field, the value and
what is allowed, exit status 2, and nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import assert_one_error_line, run_cli


def _files(T: Path) -> None:
    (T / "ragged.txt").write_text("S..\n..\n..G\n")
    (T / "twoS.txt").write_text("S.S\n...\n..G\n")
    (T / "unsolvable.txt").write_text("S#.\n##.\n..G\n")
    (T / "chars.txt").write_text("S.x\n...\n..G\n")
    (T / "empty.txt").write_text("\n\n")
    (T / "adir.txt").mkdir()
    (T / "binary.txt").write_bytes(b"\x00\x01\x02S.G")
    (T / "huge.txt").write_bytes(b"." * (4 * 1024 * 1024 + 1))
    (T / "bad.toml").write_text("x = [")
    (T / "bad.json").write_text('{"protocol": ')
    (T / "list.json").write_text("[1, 2]")
    (T / "unknown.toml").write_text("[protocol]\nepisods = 3\n")
    (T / "wrongtype.toml").write_text("[protocol]\nexperiments = 'ten'\n")
    (T / "c.yaml").write_text("a: 1\n")
    (T / "foreign").mkdir()
    (T / "foreign" / "notes.txt").write_text("mine")
    os.symlink(T / "loop", T / "loop")


base = ["train", "--algo", "random", "--no-progress", "--experiments", "2", "--episodes", "2"]

CASES = [
    (
        "unknown algo",
        lambda T: ["train", "--algo", "dpn", "--out", str(T / "o")],
        "gridnav: error: algo: got 'dpn', allowed one of dqn, ppo, qlearning, random, dqn_safe,"
        " ppo_safe (did you mean 'dqn'?)",
    ),
    (
        "experiments 0",
        lambda T: base + ["--experiments", "0", "--out", str(T / "o")],
        "gridnav: error: experiments: got 0, allowed an integer >= 1 and <= 100000",
    ),
    (
        "episodes -1",
        lambda T: base + ["--episodes", "-1", "--out", str(T / "o")],
        "gridnav: error: episodes: got -1, allowed an integer >= 1 and <= 1000000",
    ),
    (
        "experiments huge memory",
        lambda T: [
            "train",
            "--algo",
            "dqn",
            "--experiments",
            "100000",
            "--dqn.buffer_size",
            "1000000",
            "--out",
            str(T / "o"),
        ],
        "gridnav: error: experiments: 100000 experiments x 500 episodes need about "
        "10061.9 GiB of training state; allowed at most 8 GiB; lower it with --experiments or "
        "--dqn.buffer_size (now 1000000)",
    ),
    (
        "lr nan",
        lambda T: base + ["--dqn.lr", "nan", "--out", str(T / "o")],
        "gridnav: error: lr: got nan, allowed a finite number in (0, 1]",
    ),
    (
        "lr negative",
        lambda T: base + ["--ppo.lr", "-0.1", "--out", str(T / "o")],
        "gridnav: error: lr: got -0.1, allowed a finite number in (0, 1]",
    ),
    (
        "gamma 1.5",
        lambda T: base + ["--ppo.gamma", "1.5", "--out", str(T / "o")],
        "gridnav: error: gamma: got 1.5, allowed a finite number in (0, 1]",
    ),
    (
        "clip 0",
        lambda T: base + ["--ppo.clip_eps", "0", "--out", str(T / "o")],
        "gridnav: error: clip_eps: got 0.0, allowed a finite number in (0, inf)",
    ),
    (
        "batch > buffer",
        lambda T: (
            base + ["--dqn.batch_size", "64", "--dqn.buffer_size", "32", "--out", str(T / "o")]
        ),
        "gridnav: error: batch_size: got 64, allowed at most buffer_size (32)",
    ),
    (
        "minibatches not dividing",
        lambda T: base + ["--ppo.minibatches", "3", "--out", str(T / "o")],
        "gridnav: error: minibatches: got 3, allowed a divisor of n_steps (128)",
    ),
    (
        "hidden 0",
        lambda T: base + ["--dqn.hidden", "0", "--out", str(T / "o")],
        "gridnav: error: hidden: got 0, allowed an integer >= 1 and <= 4096",
    ),
    (
        "alpha 0",
        lambda T: base + ["--qlearning.alpha", "0", "--out", str(T / "o")],
        "gridnav: error: alpha: got 0.0, allowed a finite number in (0, 1]",
    ),
    (
        "max_steps 0",
        lambda T: base + ["--world.max_steps", "0", "--out", str(T / "o")],
        "gridnav: error: max_steps: got 0, allowed an integer >= 1",
    ),
    (
        "goal_reward inf",
        lambda T: base + ["--world.goal_reward", "inf", "--out", str(T / "o")],
        "gridnav: error: goal_reward: got inf, allowed a finite number",
    ),
    (
        "collision_terminal maybe",
        lambda T: base + ["--world.collision_terminal", "maybe", "--out", str(T / "o")],
        "gridnav: error: collision_terminal: got 'maybe', allowed true or false",
    ),
    (
        "connectivity 5",
        lambda T: base + ["--connectivity", "5", "--out", str(T / "o")],
        "gridnav: error: connectivity: got 5, allowed 4 or 8",
    ),
    (
        "observation bad",
        lambda T: base + ["--observation", "pixels", "--out", str(T / "o")],
        "gridnav: error: observation: got 'pixels', allowed one of local, onehot, grid",
    ),
    (
        "seed negative",
        lambda T: base + ["--seed", "-3", "--out", str(T / "o")],
        "gridnav: error: seed: got -3, allowed an integer >= 0",
    ),
    (
        "map missing",
        lambda T: base + ["--map", str(T / "missing.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/missing.txt: no such file; allowed an existing ASCII map",
    ),
    (
        "map name unknown",
        lambda T: base + ["--map", "papr", "--out", str(T / "o")],
        "gridnav: error: map: unknown map 'papr' (did you mean 'paper'?); allowed "
        "'paper', 'random:SEED', 'random:SEED:WxH', 'family:NAME:WxH:SEED[:k=v,...]', a bundled "
        "map name, a .txt or .yaml path, a MovingAI .map path (read by its header), "
        "'movingai:PATH.map' or 'movingai:PATH.map#N'",
    ),
    (
        "map ragged",
        lambda T: base + ["--map", str(T / "ragged.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/ragged.txt: line 2 has 2 characters, line 1 has 3; "
        "allowed only rectangular maps",
    ),
    (
        "map two S",
        lambda T: base + ["--map", str(T / "twoS.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/twoS.txt: start: got 2 'S' cells at (0, 2), (2, 2), "
        "allowed exactly one",
    ),
    (
        "map unsolvable",
        lambda T: base + ["--map", str(T / "unsolvable.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/unsolvable.txt: obstacles: no 4-connected path from "
        "start (0, 2) to goal (2, 0); allowed only solvable maps",
    ),
    (
        "map unknown char",
        lambda T: base + ["--map", str(T / "chars.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/chars.txt: unknown character 'x' at line 1, column 3; "
        "allowed '#' (obstacle), '.' (free), 'S' (start), 'G' (goal)",
    ),
    (
        "map empty",
        lambda T: base + ["--map", str(T / "empty.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/empty.txt: got an empty ASCII map, allowed rows of '#',"
        " '.', 'S', 'G'",
    ),
    (
        "map is a directory",
        lambda T: base + ["--map", str(T / "adir.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/adir.txt: is a directory; allowed an ASCII map file",
    ),
    (
        "map binary",
        lambda T: base + ["--map", str(T / "binary.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/binary.txt: looks binary (contains NUL bytes); allowed "
        "a UTF-8 ASCII map",
    ),
    (
        "map huge",
        lambda T: base + ["--map", str(T / "huge.txt"), "--out", str(T / "o")],
        "gridnav: error: map: {T}/huge.txt: is larger than MAX_MAP_FILE_BYTES = 4194304 "
        "bytes (4 MiB); allowed an ASCII map of at most that size",
    ),
    (
        "random map bad size",
        lambda T: base + ["--map", "random:1:1x9", "--out", str(T / "o")],
        "gridnav: error: map 'random:1:1x9': width: got 1, allowed an integer in [2, 256]",
    ),
    (
        "config toml parse",
        lambda T: base + ["--config", str(T / "bad.toml"), "--out", str(T / "o")],
        "gridnav: error: config: {T}/bad.toml does not parse as TOML (Invalid value (at "
        "end of document))",
    ),
    (
        "config json parse",
        lambda T: base + ["--config", str(T / "bad.json"), "--out", str(T / "o")],
        "gridnav: error: config: {T}/bad.json does not parse as JSON (Expecting value: "
        "line 1 column 14 (char 13))",
    ),
    (
        "config json list",
        lambda T: base + ["--config", str(T / "list.json"), "--out", str(T / "o")],
        "gridnav: error: config: {T}/list.json holds a list, allowed a table",
    ),
    (
        "config unknown key",
        lambda T: base + ["--config", str(T / "unknown.toml"), "--out", str(T / "o")],
        "gridnav: error: protocol.episods: unknown setting (did you mean 'episodes'?); "
        "allowed experiments, episodes, seed",
    ),
    (
        "config wrong type",
        lambda T: [
            "train",
            "--algo",
            "random",
            "--no-progress",
            "--config",
            str(T / "wrongtype.toml"),
            "--out",
            str(T / "o"),
        ],
        "gridnav: error: experiments: got 'ten', allowed an integer >= 1 and <= 100000",
    ),
    (
        "config suffix",
        lambda T: base + ["--config", str(T / "c.yaml"), "--out", str(T / "o")],
        "gridnav: error: config: {T}/c.yaml has suffix '.yaml', allowed .toml or .json",
    ),
    (
        "config missing",
        lambda T: base + ["--config", str(T / "nope.toml"), "--out", str(T / "o")],
        "gridnav: error: config: {T}/nope.toml does not exist",
    ),
    (
        "out foreign",
        lambda T: base + ["--out", str(T / "foreign")],
        "gridnav: error: out: {T}/foreign is not empty and holds no gridnav run; allowed "
        "a new or empty folder, or a run folder of the same config",
    ),
    (
        "out symlink loop",
        lambda T: base + ["--out", str(T / "loop")],
        "gridnav: error: out: {T}/loop goes through a looping symbolic link",
    ),
    (
        "out under symlink loop",
        lambda T: base + ["--out", str(T / "loop" / "run")],
        "gridnav: error: out: {T}/loop/run goes through a looping symbolic link",
    ),
    (
        "checkpoint every negative",
        lambda T: base + ["--checkpoint-every", "-1", "--out", str(T / "o")],
        "gridnav: error: checkpoint_every: got -1.0, allowed a finite number in [0, inf)",
    ),
    (
        "chunk steps 0",
        lambda T: base + ["--chunk-steps", "0", "--out", str(T / "o")],
        "gridnav: error: chunk_steps: got 0, allowed an integer >= 1",
    ),
    (
        "report missing",
        lambda T: ["report", str(T / "nothing")],
        "gridnav: error: run_dir: {T}/nothing is not a folder",
    ),
    (
        "report empty",
        lambda T: ["report", str(T / "adir.txt")],
        "gridnav: error: {T}/adir.txt: no results in this folder (episodes.parquet and "
        "evaluation.parquet missing)",
    ),
    (
        "eval missing",
        lambda T: ["eval", str(T / "nothing")],
        "gridnav: error: run_dir: {T}/nothing is not a folder",
    ),
    (
        "eval episodes 0",
        lambda T: ["eval", str(T / "foreign"), "--episodes", "0"],
        "gridnav: error: episodes: got 0, allowed an integer >= 1 and <= 10000",
    ),
    (
        "unknown potential",
        lambda T: base + ["--world.potential", "octile", "--out", str(T / "o")],
        "gridnav: error: potential: got 'octile', allowed one of manhattan, bfs, none, belief",
    ),
    (
        "negative step cost",
        lambda T: base + ["--world.step_cost", "-0.01", "--out", str(T / "o")],
        "gridnav: error: step_cost: got -0.01, allowed >= 0 (a negative step cost pays the "
        "robot to wander)",
    ),
    (
        "world whose optimum detours",
        lambda T: [
            "train",
            "--algo",
            "qlearning",
            "--map",
            "maze",
            "--world.gamma",
            "1",
            "--no-progress",
            "--out",
            str(T / "o"),
        ],
        "gridnav: error: world: refused for qlearning (gamma 0.95) on this map: at cell (0, 3) "
        "the move UP (a move off every shortest path, worth 4.821) beats the best shortest-path "
        "move (4.306); the exact check (gridnav.world.exact) requires that only shortest-path "
        "moves are optimal: lower the shaping or its gamma mismatch, or raise the collision "
        "penalty",
    ),
]


@pytest.fixture(scope="module")
def T(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bad")
    _files(folder)
    return folder


@pytest.mark.parametrize(
    ("argv", "message"), [pytest.param(argv, message, id=name) for name, argv, message in CASES]
)
def test_bad_input_gets_one_exact_line_and_writes_nothing(T, argv, message):
    before = sorted(p.name for p in T.iterdir())
    line = assert_one_error_line(run_cli(*argv(T)))
    assert line == message.format(T=T)
    assert sorted(p.name for p in T.iterdir()) == before  # no run, work or temp folder left
