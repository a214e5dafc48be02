"""Fine-tuning the navigator on the study's map (``gridnav train|reproduce --init-from P``).

A small protocol (3 experiments x 20 episodes on the paper map, module fixture) from the shipped
policy: it starts from the policy's parameters, learns (its parameters move, differently per
seed), its per-episode records add up to what was counted step by step, and it reaches the goal.
The command line's end-to-end run and its refusals of a bad policy file follow.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

N, M = 3, 20


@pytest.fixture(scope="module")
def target():
    from gridnav.experiments.config import StudyConfig
    from gridnav.experiments.navigator import policyfile
    from gridnav.experiments.navigator.finetune import check_init_from

    return check_init_from(policyfile.packaged(), StudyConfig())


@pytest.fixture(scope="module")
def paper():
    from gridnav.world.mapfiles import load_map

    return load_map("paper")


@pytest.fixture(scope="module")
def tuned(target, paper):
    from gridnav.agents.navigator_config import FinetuneConfig
    from gridnav.experiments.navigator.finetune import run_finetune

    return run_finetune(target, paper, N, M, 0, FinetuneConfig(), progress=False)


def _leaves(params):
    import jax

    return jax.tree.leaves(params)


def test_every_experiment_starts_from_the_policy_parameters(target, paper):
    import jax
    import jax.numpy as jnp

    from gridnav.agents.navigator_config import FinetuneConfig
    from gridnav.agents.navigator_finetune import make_finetuner
    from gridnav.experiments.navigator.finetune import _task
    from gridnav.experiments.runner import experiment_keys

    task, batch = _task(paper)
    world = target.policy.world(int(batch.obstacles.shape[-1]))
    init, _ = make_finetuner(target.nav, FinetuneConfig(), world, task, M)
    params = jax.tree.map(jnp.asarray, target.policy.params)
    state = jax.jit(jax.vmap(init, (0, None)))(experiment_keys(0, N), params)
    for start, given in zip(_leaves(state.params), _leaves(target.policy.params), strict=True):
        for i in range(N):
            np.testing.assert_array_equal(np.asarray(start[i]), given)
    assert int(np.asarray(state.episode).sum()) == 0
    assert int(np.asarray(state.updates).sum()) == 0


def test_it_learns_and_each_seed_learns_its_own(tuned, target):
    assert (tuned.extra["updates_mean"] >= 1) and tuned.iterations >= 1
    final = [np.asarray(x) for x in _leaves(tuned.policy)]
    given = _leaves(target.policy.params)
    assert any(not np.array_equal(f[0], g) for f, g in zip(final, given, strict=True))
    assert any(not np.array_equal(f[0], f[1]) for f in final)  # independent experiments


def test_the_records_add_up_to_what_was_counted_step_by_step(tuned):
    assert tuned.collisions.shape == (N, M)
    np.testing.assert_array_equal(tuned.collisions.sum(1), tuned.extra["collided"])
    np.testing.assert_array_equal(tuned.lengths.sum(1), tuned.env_steps)
    assert (tuned.lengths >= 18).all() and (tuned.lengths <= 100).all()  # optimal 18, limit 100
    assert (tuned.collisions <= tuned.lengths).all()


def test_fine_tuned_it_reaches_the_goal_on_the_paper_map(tuned, paper):
    assert tuned.success.mean() >= 0.95
    assert tuned.eval_success.all()
    for path in tuned.paths:
        assert tuple(path[0]) == paper.start and tuple(path[-1]) == paper.goal
    assert tuned.collisions.sum(1).mean() <= 20


@pytest.mark.slow
def test_train_init_from_writes_the_folder_and_the_report_section(tmp_path):
    from gridnav.analysis.stats import FINETUNED, FINETUNED_METHOD, load_run
    from gridnav.experiments.navigator import policyfile

    out = tmp_path / "run"
    base = ["--experiments", "2", "--episodes", "4", "--no-progress", "--out", out]
    r = run_cli("train", "--init-from", policyfile.packaged(), *base)
    assert r.code == 0, r.err
    assert "Navigator, fine-tuned (planner-assisted)" in r.out and "DQN from scratch" in r.out
    tuned = load_run(out / FINETUNED)
    assert tuned.learners == [FINETUNED_METHOD]
    per_episode = tuned.episode_matrix(FINETUNED_METHOD, "collisions").sum(1)
    np.testing.assert_array_equal(
        per_episode, tuned.eval_column(FINETUNED_METHOD, "train_collisions")
    )
    config = json.loads((out / FINETUNED / "config.json").read_text())
    assert config["policy"]["planner_assisted"] is True
    assert config["protocol"] == json.loads((out / "config.json").read_text())["protocol"]
    methods = {line.split(",")[0] for line in (out / FINETUNED / "summary.csv").open()}
    assert {FINETUNED_METHOD, "dqn"} <= methods
    again = run_cli("train", "--init-from", policyfile.packaged(), *base)
    assert again.code == 0 and "already holds this fine-tuning" in again.err
    assert run_cli("report", out).code == 0
    report = (out / "report.md").read_text()
    assert "## Fine-tuned navigator" in report and "DQN, from scratch" in report


def test_the_report_sets_the_fine_tuned_navigator_beside_the_learners(tmp_path, tuned, paper):
    import time
    from types import SimpleNamespace

    from fake_run import write_fake_run

    from gridnav.analysis.report import build_report
    from gridnav.analysis.stats import FINETUNED
    from gridnav.experiments.config import ProtocolConfig
    from gridnav.experiments.navigator.finetune import _write

    run = write_fake_run(tmp_path / "run", experiments=N, episodes=M)
    build_report(run)
    plain = (run / "report.md").read_text()
    assert "Fine-tuned navigator" not in plain and not (run / FINETUNED).exists()
    wanted = json.loads((run / "config.json").read_text())  # the study's map and protocol
    wanted = {k: wanted[k] for k in ("map", "protocol")}
    wanted["policy"] = {"file": "P.npz", "sha256": "ab" * 32, "planner_assisted": True}
    config = SimpleNamespace(protocol=ProtocolConfig(N, M, 0))
    (run / FINETUNED).mkdir()
    _write(run / FINETUNED, tuned, paper, wanted, config, time.perf_counter(), {}, run)
    build_report(run)
    section = (run / "report.md").read_text().split("## Fine-tuned navigator")[1]
    section = section.split("\n## ")[0]
    mean = tuned.collisions.sum(1).mean()
    row = next(line for line in section.splitlines() if line.startswith("| Navigator, fine-tuned"))
    shown = float(row.split(" | ")[1].split()[0])  # the mean, before its interval
    assert shown == pytest.approx(mean, rel=0.01, abs=0.01)
    assert "| DQN, from scratch |" in section and "| PPO, from scratch |" in section
    assert "P.npz" in section and "PLANNER-ASSISTED" in section and "Mann-Whitney" in section
    other = dict(wanted, protocol={"experiments": N, "episodes": M + 1, "seed": 0})
    (run / FINETUNED / "config.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="finetune: its map or protocol"):
        build_report(run)


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda T: T / "missing.npz", "is not a file"),
        (lambda T: _text(T / "policy.npz"), "cannot be read"),
        (lambda T: _npz(T / "dqn.npz"), "has no navigator header"),
    ],
)
def test_a_bad_policy_file_is_refused_in_one_line(tmp_path, make, needle):
    path = make(tmp_path)
    out = tmp_path / "out"
    r = run_cli("train", "--init-from", path, "--experiments", "2", "--episodes", "2", "--out", out)
    line = assert_one_error_line(r, f"init_from: {path}", needle, "allowed")
    assert "navigator" in line
    assert not out.exists()  # refused before anything trained


def test_a_map_or_move_set_the_navigator_cannot_act_in_is_refused(tmp_path):
    from gridnav.experiments.navigator import policyfile

    out = tmp_path / "out"
    P = policyfile.packaged()
    r = run_cli("train", "--init-from", P, "--connectivity", "8", "--out", out)
    assert_one_error_line(r, "connectivity: got 8, allowed 4 with --init-from")
    r = run_cli("train", "--init-from", P, "--world.collision_terminal", "true", "--out", out)
    assert_one_error_line(r, "collision_terminal: got true, allowed false with --init-from")
    assert not out.exists()


def test_train_still_needs_an_algo_without_init_from():
    r = run_cli("train", "--experiments", "2")
    assert_one_error_line(r, "the following arguments are required: --algo")


def test_a_map_larger_than_the_navigator_canvas_is_refused():
    from types import SimpleNamespace

    from gridnav.experiments.navigator.finetune import MAX_CANVAS, check_map

    big = SimpleNamespace(name="big", width=MAX_CANVAS + 1, height=4)
    with pytest.raises(ValueError, match=rf"map: big is {MAX_CANVAS + 1}x4, allowed at most"):
        check_map(big)
    check_map(SimpleNamespace(name="ok", width=MAX_CANVAS, height=MAX_CANVAS))


def _text(path):
    path.write_text("not a policy")
    return path


def _npz(path):
    np.savez(path, **{"['q']['w']": np.zeros((2, 2), np.float32)})
    return path


def test_a_finetune_folder_from_before_subgoal_ties_is_the_same_finetuning():
    from gridnav.experiments.navigator.finetune import _same

    spec = {"radius": 5, "subgoal": True, "subgoal_ties": False}
    new = {"map": "paper", "policy": {"file": "a/P.npz", "sha256": "ab" * 32, "spec": spec}}
    new["policy"]["config"] = {"updates": 80, "subgoal_ties": False}
    old = json.loads(json.dumps(new))
    del old["policy"]["spec"]["subgoal_ties"], old["policy"]["config"]["subgoal_ties"]
    old["policy"]["file"] = "b/P.npz"  # the same policy by its digest, wherever it lies
    assert _same(old, new) == []
    ties = json.loads(json.dumps(new))
    ties["policy"]["spec"]["subgoal_ties"] = True
    assert _same(old, ties) == ["policy"]
