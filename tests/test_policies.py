"""Policies out of a run folder: ``gridnav.load(RUN).policy(m, i).act(obs)``, ``gridnav export``
(ONNX and npz, checked with onnxruntime on every free cell against the JAX greedy action) and
``gridnav animate`` (the GIF's frames are the env's ``rgb_array`` frames)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

import gridnav
from gridnav.experiments.animate import animate, episode_frames, read_gif
from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.export import export_policy
from gridnav.experiments.study import run_study
from gridnav.world.gym_env import GridNavGymEnv

TINY = """\
....G
.#...
.#.#.
.....
S....
"""
N = 3


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("policies")
    (base / "tiny.txt").write_text(TINY)
    config = StudyConfig(
        map=str(base / "tiny.txt"),
        methods=("dqn", "ppo", "qlearning", "astar"),
        protocol=ProtocolConfig(N, 40, 0),
        algos={"dqn": {"dueling": True}},  # the dueling head is the harder graph to export
    )
    return run_study(config, base / "run", progress=False, log=lambda _: None)


def _free_cell_observations(run):
    """(cells, observations) of every free cell, as the env observes the robot there."""
    import jax.numpy as jnp

    from gridnav.world.env import EnvState

    env, params = run.env, run.env_params()
    cells = [
        (x, y)
        for y in range(env.height)
        for x in range(env.width)
        if not run.grid_map.obstacles[y, x]
    ]
    obs = np.stack(
        [
            np.asarray(
                env.observe(
                    EnvState(jnp.asarray(c, jnp.int32), jnp.int32(0), jnp.int32(-1)), params
                )
            )
            for c in cells
        ]
    )
    return cells, obs


def _jax_greedy(policy, cells, obs):
    """The learner's own greedy_action, the one the run's evaluation used."""
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import EnvState

    learner = policy.learner
    state = learner.with_policy(
        learner.init(jax.random.key(0), policy.run.env_params(), 1), policy.params
    )
    return np.array(
        [
            int(
                learner.greedy_action(
                    state,
                    jnp.asarray(o),
                    EnvState(jnp.asarray(c, jnp.int32), jnp.int32(0), jnp.int32(-1)),
                    jax.random.key(0),
                )
            )
            for c, o in zip(cells, obs, strict=True)
        ]
    )


@pytest.mark.slow
def test_load_gives_every_learner_and_acts_like_its_greedy_action(run_dir):
    run = gridnav.load(run_dir)
    assert run.methods == ("dqn", "ppo", "qlearning") and run.experiments == N
    cells, obs = _free_cell_observations(run)
    for method in run.methods:
        for experiment in range(N):
            policy = run.policy(method, experiment)
            want = _jax_greedy(policy, cells, obs)
            assert np.array_equal(policy.act(obs), want), (method, experiment)
            assert policy.act(obs[0]) == want[0]  # one observation gives an int
            assert policy.scores(obs).shape == (len(cells), 4)


@pytest.mark.slow
def test_the_greedy_episode_replayed_through_load_is_the_saved_path(run_dir):
    run = gridnav.load(run_dir)
    paths = json.loads((run_dir / "paths.json").read_text())
    for method in run.methods:
        for experiment in range(N):
            _, cells, _ = episode_frames(run, method, experiment, cell_pixels=4)
            assert [list(c) for c in cells] == paths[method][experiment], (method, experiment)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["dqn", "ppo"])
def test_onnx_actions_equal_jax_greedy_actions_on_every_free_cell(run_dir, method, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    run = gridnav.load(run_dir)
    cells, obs = _free_cell_observations(run)
    for experiment in range(N):
        path = export_policy(run_dir, method, experiment, "onnx", tmp_path / f"{experiment}.onnx")
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        (scores,) = session.run(["scores"], {"observation": obs.astype(np.float32)})
        policy = run.policy(method, experiment)
        np.testing.assert_allclose(scores, policy.scores(obs), rtol=1e-5, atol=1e-5)
        assert np.array_equal(scores.argmax(axis=1), _jax_greedy(policy, cells, obs))
        meta = {p.key: p.value for p in __import__("onnx").load(str(path)).metadata_props}
        assert meta["method"] == method and meta["observation"] == "local"


@pytest.mark.slow
def test_npz_export_holds_the_layers_and_its_metadata(run_dir, tmp_path):
    path = export_policy(run_dir, "ppo", 1, "npz", tmp_path)
    assert path == tmp_path / "ppo-1.npz"
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        x = _free_cell_observations(gridnav.load(run_dir))[1]
        for i in range(len([k for k in data.files if k.startswith("actor.") and k.endswith("w")])):
            x = x @ data[f"actor.{i}.w"] + data[f"actor.{i}.b"]
            last = f"actor.{i + 1}.w" not in data.files
            x = x if last else np.maximum(x, 0)
        assert not any(k.startswith("critic.") for k in data.files)
    assert meta["actions"] == ["UP", "RIGHT", "DOWN", "LEFT"] and meta["experiment"] == 1
    want = (
        gridnav.load(run_dir)
        .policy("ppo", 1)
        .act(_free_cell_observations(gridnav.load(run_dir))[1])
    )
    assert np.array_equal(x.argmax(axis=1), want)


@pytest.mark.slow
def test_gif_frames_are_the_rgb_array_frames(run_dir, tmp_path):
    run = gridnav.load(run_dir)
    out = animate(run_dir, "dqn", 2, tmp_path / "dqn.gif", cell_pixels=12)
    gif = read_gif(out)
    env = GridNavGymEnv(
        run.grid_map, world=run.config.world, render_mode="rgb_array", cell_pixels=12
    )
    policy = run.policy("dqn", 2)
    obs, _ = env.reset(seed=0)
    frames, done = [env.render()], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        frames.append(env.render())
        done = terminated or truncated
    assert len(gif) == len(frames)
    for i, (a, b) in enumerate(zip(gif, frames, strict=True)):
        assert np.array_equal(a, b), f"frame {i} differs"


@pytest.mark.slow
def test_ansi_render_gives_text_of_the_same_episode(run_dir):
    run = gridnav.load(run_dir)
    env = GridNavGymEnv(run.grid_map, world=run.config.world, render_mode="ansi")
    env.reset(seed=0)
    assert env.render().splitlines()[-1].startswith("R")  # the robot on the start cell


@pytest.mark.slow
def test_report_embeds_one_animation_per_learner(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    assert run_cli("report", str(copy)).code == 0
    html = (copy / "report.html").read_text()
    assert html.count("data:image/gif;base64,") == 3  # dqn, ppo, qlearning
    assert sorted(p.name for p in (copy / "animations").iterdir()) == [
        "dqn-0.gif",
        "ppo-0.gif",
        "qlearning-0.gif",
    ]
    md = (copy / "report.md").read_text()
    # the answer first: the headline table and the paper's figures before the provenance
    assert md.index("## Results") < md.index("fig3_collisions") < md.index("## What was run")
    assert md.index("fig2_paths") < md.index("## Reading the results") < md.index("## The reward")


@pytest.mark.slow
def test_cli_export_and_animate_write_their_files(run_dir, tmp_path):
    """The command line writes what the functions tested above write: experiment 0's policy
    and its greedy episode, frame for frame."""
    done = run_cli("export", str(run_dir), "--method", "dqn", "--out", str(tmp_path / "q.onnx"))
    assert done.code == 0, done.err
    api = export_policy(run_dir, "dqn", 0, "onnx", tmp_path / "api.onnx")
    assert (tmp_path / "q.onnx").read_bytes() == api.read_bytes()
    done = run_cli("animate", str(run_dir), "--method", "ppo", "--out", str(tmp_path / "p.gif"))
    assert done.code == 0, done.err
    frames, _, _ = episode_frames(gridnav.load(run_dir), "ppo", 0)
    gif = read_gif(tmp_path / "p.gif")
    assert len(gif) == len(frames)
    assert all(np.array_equal(a, b) for a, b in zip(gif, frames, strict=True))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["export", "{run}", "--method", "random"], ["method: got 'random'", "dqn, ppo"]),
        (["export", "{run}", "--method", "dqn", "--format", "tflite"], ["format: got 'tflite'"]),
        (["export", "{run}", "--method", "dqn", "--experiment", "3"], ["experiment: got 3"]),
        (["animate", "{run}", "--method", "sarsa"], ["method: got 'sarsa'"]),
        (["animate", "{run}", "--experiment", "-1"], ["experiment: got -1"]),
        (["animate", "{run}", "--out", "{tmp}/x.png"], ["out: got", ".gif"]),
        (["animate", "{tmp}/nowhere"], ["run_dir:", "is not a folder"]),
    ],
)
def test_bad_input_gives_one_line_and_writes_nothing(run_dir, tmp_path, argv, words):
    argv = [a.format(run=run_dir, tmp=tmp_path) for a in argv]
    before = sorted(p.name for p in run_dir.iterdir())
    done = run_cli(*argv)
    assert_one_error_line(done, *words)
    assert sorted(p.name for p in run_dir.iterdir()) == before
