"""Faults of the machine and property tests of the boundaries (issue: runs that survive)."""

from __future__ import annotations

import errno
import io
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gridnav import runfolder
from gridnav.cli import main
from gridnav.experiments.study import work_dir

LAYOUT = "...G\n.#..\n....\nS...\n"


def _train(tmp_path, out, extra=()):
    (tmp_path / "tiny.txt").write_text(LAYOUT)
    argv = [
        "train",
        "--algo",
        "qlearning",
        "--map",
        str(tmp_path / "tiny.txt"),
        "--experiments",
        "3",
        "--episodes",
        "30",
        "--out",
        str(out),
        "--no-progress",
        "--checkpoint-every",
        "0",
        "--chunk-steps",
        "40",
        *extra,
    ]
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue().splitlines()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("code", "text"), [(errno.ENOSPC, "No space left on device"), (errno.EROFS, "Read-only")]
)
def test_disk_full_or_read_only_gives_one_line_and_keeps_the_last_checkpoint(
    tmp_path, monkeypatch, code, text
):
    out = tmp_path / "run"
    real = runfolder.atomic_write
    calls = {"n": 0}

    def failing(path, write):
        calls["n"] += 1
        if calls["n"] == 4:  # after the config, the source record and a checkpoint
            raise OSError(code, text, str(path))
        return real(path, write)

    monkeypatch.setattr(runfolder, "atomic_write", failing)
    status, lines = _train(tmp_path, out)
    assert status == 2
    assert len(lines) == 1 and lines[0].startswith("gridnav: error: [Errno") and text in lines[0]
    assert not out.exists()  # no half-written results
    checkpoint = work_dir(out) / "checkpoints" / "qlearning.npz"
    with np.load(checkpoint, allow_pickle=False) as saved:  # the previous checkpoint, intact:
        assert str(saved["__meta_learner__"]) == "qlearning"
        # the first chunk's: the second chunk's save is the write that failed
        assert int(saved["__iterations__"]) == int(saved["__meta_chunk__"]) == 5
    assert not list(work_dir(out).glob("**/.*.tmp"))  # and no temporary file is left

    monkeypatch.setattr(runfolder, "atomic_write", real)
    assert _train(tmp_path, out)[0] == 0  # the disk is back: the run resumes and finishes
    reference = tmp_path / "reference"
    assert _train(tmp_path, reference)[0] == 0
    for name in ("episodes.parquet", "evaluation.parquet", "paths.json"):
        assert (out / name).read_bytes() == (reference / name).read_bytes()


# ------------------------------------------------------------------------- property tests
_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 10**7),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.lists(st.integers(-3, 70), max_size=3),
)
_keys = st.sampled_from(
    ["map", "connectivity", "observation", "methods", "world", "protocol", "algos", "protocl"]
)
_nested = st.dictionaries(
    st.sampled_from(
        [
            "experiments",
            "episodes",
            "seed",
            "lr",
            "gamma",
            "shaping",
            "max_steps",
            "hidden",
            "safe",
            "epochs",
            "bogus",
        ]
    ),
    _values,
    max_size=4,
)


@settings(derandomize=True, deadline=None, max_examples=300)
@given(
    st.dictionaries(
        _keys,
        st.one_of(
            _values,
            _nested,
            st.dictionaries(st.sampled_from(["dqn", "ppo", "x"]), _nested, max_size=2),
        ),
        max_size=5,
    )
)
@example({"algos": {"dqn": {"hidden": 5}}})
@example({"algos": {"ppo": {"hidden": "ab"}}})
@example({"methods": None})
def test_the_config_validator_only_ever_raises_value_error(data):
    from gridnav.experiments.config import StudyConfig

    try:
        config = StudyConfig.from_dict(data)
    except ValueError as e:
        assert str(e).splitlines() and len(str(e).splitlines()) == 1
    else:
        assert StudyConfig.from_dict(config.to_dict()) == config


@pytest.mark.slow
@settings(derandomize=True, deadline=None, max_examples=60)
@given(
    seed=st.integers(0, 10_000),
    size=st.integers(2, 8),
    connectivity=st.sampled_from([4, 8]),
    actions=st.lists(st.integers(0, 7), min_size=1, max_size=60),
)
def test_the_robot_never_enters_an_obstacle_and_counts_every_blocked_move(
    seed, size, connectivity, actions
):
    import jax

    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.maps import generate_map, neighbours

    grid_map = generate_map(seed, size, size, density=(0.0, 0.3), connectivity=connectivity)
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, WorldConfig(max_steps=1000))
    step = _jitted_step(env)
    _, state = env.reset(jax.random.key(0), params)
    pos, blocked, flagged = grid_map.start, 0, 0
    for a in actions:
        a = a % connectivity
        dx, dy = (int(v) for v in __import__("gridnav.world.actions").world.actions.MOVES[a])
        target = (pos[0] + dx, pos[1] + dy)
        legal = target in set(neighbours(grid_map.obstacles, *pos, connectivity))
        _, state, _, terminated, _, info = step(state, a, params)
        new = tuple(int(v) for v in state.pos)
        assert grid_map.is_free(*new)  # never off the grid or on an obstacle
        assert new == (target if legal else pos)
        blocked += not legal
        flagged += int(info["collided"])
        pos = new
        if bool(terminated):
            break
    assert flagged == blocked


_STEPS: dict = {}


def _jitted_step(env):
    import jax

    if env not in _STEPS:
        _STEPS[env] = jax.jit(lambda s, a, p: env.step(jax.random.key(0), s, a, p))
    return _STEPS[env]
