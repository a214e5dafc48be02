"""The navigator's edges: training into a run folder, policy files, ONNX, eval and navigate.

One tiny training run (module fixture) serves every test that needs a policy; the learning
test (``slow``) trains a real one and asserts it beats a random policy on held-out maps.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from conftest import assert_one_error_line, run_cli

TINY = dict(
    sizes=(8,), envs=8, n_steps=8, updates=2, minibatches=2, epochs=1, conv=(4, 8), hidden=16
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from gridnav.agents.navigator_config import NavigatorConfig
    from gridnav.experiments.navigator.train import train

    out = tmp_path_factory.mktemp("nav") / "run"
    train(
        NavigatorConfig(**TINY), out, eval_every=1, eval_maps=2, progress=False, log=lambda m: None
    )
    return out


@pytest.mark.slow
def test_a_run_folder_holds_config_curve_policy_and_manifest(tiny_run):
    for name in ("config.json", "curve.csv", "curve.png", "policy.npz", "manifest.json"):
        assert (tiny_run / name).stat().st_size > 0, name
    assert not (tiny_run / "checkpoint.npz").exists()  # removed once the run is complete
    import csv

    with (tiny_run / "curve.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["update"]) for r in rows] == [1, 2]
    assert {f"heldout_{fam}_8" for fam in ("random", "maze", "rooms", "trap")} <= set(rows[0])
    assert int(rows[-1]["env_steps"]) == 2 * 8 * 8
    config = json.loads((tiny_run / "config.json").read_text())
    assert config["sizes"] == [8] and config["updates"] == 2


@pytest.mark.slow
def test_a_finished_run_recomputes_nothing_and_another_config_is_refused(tiny_run):
    from gridnav.agents.navigator_config import NavigatorConfig
    from gridnav.experiments.navigator.train import train

    said = []
    before = (tiny_run / "policy.npz").read_bytes()
    train(NavigatorConfig(**TINY), tiny_run, progress=False, log=said.append)
    assert said and "finished already" in said[0]
    assert (tiny_run / "policy.npz").read_bytes() == before
    with pytest.raises(ValueError, match=r"fields differ: lr"):
        train(NavigatorConfig(**{**TINY, "lr": 1e-4}), tiny_run, progress=False)


@pytest.mark.slow
def test_a_policy_file_round_trips_and_refuses_another_observation(tiny_run, tmp_path):
    from gridnav.experiments.navigator import policyfile

    policy = policyfile.load(tiny_run / "policy.npz")
    assert policy.spec["radius"] == 5 and policy.spec["subgoal"] is False
    copy = policyfile.save(
        tmp_path / "p.npz",
        policy.params,
        policy.spec,
        policy.header["network"],
        policy.header["config"],
    )
    again = policyfile.load(copy)
    for layer in policyfile.LAYERS:
        np.testing.assert_array_equal(again.params[layer]["w"], policy.params[layer]["w"])
    with pytest.raises(ValueError, match="trained for radius 5, this world has 3"):
        policy.check({**policy.spec, "radius": 3})
    with pytest.raises(ValueError, match="trained for actions"):
        policy.check({**policy.spec, "actions": ["UP", "RIGHT", "DOWN", "LEFT", "UP_RIGHT"]})
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot be read"):
        policyfile.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="no navigator header"):
        policyfile.load(tmp_path / "other.npz")


@pytest.mark.slow
def test_onnx_gives_the_jax_policy_s_actions(tiny_run, tmp_path):
    pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    import jax
    import jax.numpy as jnp

    from gridnav.agents import navigator_net as net
    from gridnav.agents.navigator_act import allowed_logits, neighbour_indices
    from gridnav.experiments.navigator import policyfile
    from gridnav.world import procgen

    result = run_cli(
        "navigator", "export", "--policy", tiny_run / "policy.npz", "--out", tmp_path / "nav.onnx"
    )
    assert result.code == 0, result.err
    policy = policyfile.load(tiny_run / "policy.npz")
    session = ort.InferenceSession(str(tmp_path / "nav.onnx"))
    # Real observations of held-out maps, and random ones.
    world = policy.world(8)
    maps = procgen.draw(procgen.held_out_seeds(16), "maze", jnp.full((16, 2), 8, jnp.int32), 8)
    obs, _ = jax.vmap(world.reset)(
        maps.obstacles, maps.size, maps.start, maps.goal, maps.optimal, jnp.full(16, 64)
    )
    rng = np.random.default_rng(0)
    batch = np.concatenate([np.asarray(obs), rng.random((48, obs.shape[1]))]).astype(np.float32)
    # Random windows with a cell or all four of the robot's neighbours blocked, for the mask.
    batch[16:32, neighbour_indices(world.radius)] = 1.0
    batch[32:40, neighbour_indices(world.radius)] = [1.0, 0.0, 0.0, 0.0]
    logits_onnx, value_onnx, allowed_onnx = session.run(None, {"observation": batch})
    params = jax.tree.map(jnp.asarray, policy.params)
    logits, value = net.apply(params, jnp.asarray(batch), world.window)
    np.testing.assert_allclose(logits_onnx, np.asarray(logits), atol=1e-5)
    np.testing.assert_allclose(value_onnx, np.asarray(value), atol=1e-5)
    assert (logits_onnx.argmax(1) == np.asarray(logits).argmax(1)).all()
    allowed = np.asarray(allowed_logits(logits, jnp.asarray(batch), world.radius))
    np.testing.assert_allclose(allowed_onnx, allowed, atol=1e-5)
    assert (allowed_onnx.argmax(1) == allowed.argmax(1)).all()
    assert (allowed_onnx[16:32] == np.asarray(logits_onnx)[16:32]).all()  # all four: unmasked
    assert (allowed_onnx[32:40, 0] == -1e9).all()


@pytest.mark.slow
def test_navigate_writes_the_route_on_a_map_larger_than_the_training_canvas(tiny_run, tmp_path):
    # Trained on 8x8 maps; a 40x40 map runs with the same window sliding over it.
    result = run_cli(
        "navigate",
        "--map",
        "family:maze:40x40:3",
        "--policy",
        tiny_run / "policy.npz",
        "--out",
        tmp_path / "go",
        "--limit",
        "30",
    )
    assert result.code == 0, result.err
    route = json.loads((tmp_path / "go" / "route.json").read_text())
    assert (route["width"], route["height"]) == (40, 40)
    assert route["steps"] == len(route["path"]) - 1 <= 30
    assert route["path"][0] == route["start"]
    assert isinstance(route["reached_goal"], bool) and route["collisions"] >= 0
    steps = np.abs(np.diff(np.asarray(route["path"]), axis=0)).sum(1)
    assert set(steps.tolist()) <= {0, 1}  # one cell at a time (0: a blocked move)
    for name in ("route.png", "route.gif"):
        assert (tmp_path / "go" / name).read_bytes()[:4] in (b"\x89PNG", b"GIF8")


@pytest.mark.slow
def test_navigate_refuses_an_unsolvable_map_in_one_line(tiny_run, tmp_path):
    (tmp_path / "walled.txt").write_text("S.#.\n..#.\n..#G\n")
    result = run_cli(
        "navigate",
        "--map",
        tmp_path / "walled.txt",
        "--policy",
        tiny_run / "policy.npz",
        "--out",
        tmp_path / "go",
    )
    assert_one_error_line(result, "unsolvable")
    assert not (tmp_path / "go").exists()


@pytest.mark.slow
def test_eval_writes_a_table_with_intervals_beside_sensing_astar(tiny_run, tmp_path):
    result = run_cli(
        "navigator",
        "eval",
        "--policy",
        tiny_run / "policy.npz",
        "--sizes",
        "8",
        "--families",
        "maze,trap",
        "--per-cell",
        "6",
        "--movingai",
        "tests/data/sample.map",
        "--out",
        tmp_path / "ev",
    )
    assert result.code == 0, result.err
    import csv

    with (tmp_path / "ev" / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    cells = [(r["cell"], r["method"]) for r in rows]
    assert cells == [
        ("maze 8x8", "navigator"),
        ("maze 8x8", "sensing_astar"),
        ("trap 8x8", "navigator"),
        ("trap 8x8", "sensing_astar"),
        ("sample.map", "navigator"),
        ("sample.map", "sensing_astar"),
    ]
    for r in rows:
        for m in ("success", "spl", "collisions", "steps"):
            assert float(r[m + "_lo"]) <= float(r[m]) <= float(r[m + "_hi"])
    sensing = [r for r in rows if r["method"] == "sensing_astar"]
    assert all(float(r["success"]) == 1.0 and float(r["collisions"]) == 0 for r in sensing)
    assert "Made by `gridnav navigator eval" in (tmp_path / "ev" / "eval.md").read_text()


def test_eval_of_only_a_movingai_map_names_the_packaged_policy_by_its_place(tmp_path):
    import json

    out = tmp_path / "only"
    result = run_cli(
        "navigator", "eval", "--families", "none", "--movingai", "tests/data/sample.map",
        "--out", out,
    )  # fmt: skip
    assert result.code == 0, result.err
    import csv

    with (out / "eval.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["cell"], r["method"]) for r in rows] == [
        ("sample.map", "navigator"),
        ("sample.map", "sensing_astar"),
    ]
    meta = json.loads((out / "eval.json").read_text())
    assert meta["policy"] == "gridnav/policies/navigator.npz (packaged)"
    from gridnav.experiments.navigator.policyfile import packaged

    assert meta["policy_sha256"] == hashlib.sha256(packaged().read_bytes()).hexdigest()


def test_bad_navigator_options_get_one_line(tmp_path):
    assert_one_error_line(
        run_cli("navigator", "eval", "--families", "none", "--out", tmp_path / "e"),
        "families: got 'none' with no --movingai and no --maps",
    )
    assert_one_error_line(
        run_cli("navigator", "train", "--envs", "12", "--out", tmp_path / "x"), "envs: got 12"
    )
    assert_one_error_line(
        run_cli("navigator", "train", "--families", "mazes", "--out", tmp_path / "x"),
        "did you mean 'maze'",
    )
    assert_one_error_line(
        run_cli("navigator", "eval", "--sizes", "64", "--out", tmp_path / "e"), "sizes: got"
    )
    assert_one_error_line(
        run_cli("navigator", "eval", "--policy", tmp_path / "none.npz"), "is not a file"
    )
    assert_one_error_line(
        run_cli("navigator", "eval", "--act", "sample", "--out", tmp_path / "e"),
        "act: got 'sample', allowed one of revisit, masked, greedy",
    )
    assert_one_error_line(
        run_cli("navigate", "--map", "paper", "--act", "argmax", "--out", tmp_path / "n"),
        "act: got 'argmax'",
    )
    assert not (tmp_path / "x").exists()
    assert not (tmp_path / "e").exists() and not (tmp_path / "n").exists()


@pytest.mark.slow
def test_a_short_training_beats_a_random_policy_on_held_out_maps(tmp_path):
    """Planner-assisted with imitation, 8x8 maps, a few updates: the trained greedy policy
    reaches the goal on held-out maps far more often than a uniformly random walk."""
    import jax
    import jax.numpy as jnp

    from gridnav.agents.navigator import time_limit
    from gridnav.agents.navigator_config import NavigatorConfig
    from gridnav.experiments.navigator import policyfile
    from gridnav.experiments.navigator.rollout import greedy_episodes
    from gridnav.experiments.navigator.train import train
    from gridnav.world import procgen
    from gridnav.world.navworld import make_params

    config = NavigatorConfig(
        sizes=(8,),
        envs=32,
        n_steps=32,
        updates=48,
        lr=1e-3,
        subgoal=True,
        imitation=1.0,
        conv=(8, 16),
        hidden=64,
    )
    train(config, tmp_path / "run", eval_every=48, eval_maps=8, progress=False, log=lambda m: None)
    policy = policyfile.load(tmp_path / "run" / "policy.npz")
    world = policy.world(8)
    n = 64
    successes = {}
    for family in procgen.FAMILIES:
        maps = procgen.draw(procgen.held_out_seeds(n), family, jnp.full((n, 2), 8, jnp.int32), 8)
        limit = time_limit(maps.size, config.steps_per_cell)
        ep = greedy_episodes(
            world, jax.tree.map(jnp.asarray, policy.params), maps, limit, int(limit.max())
        )

        def walk(m, lim, key):
            _, s = world.reset(m.obstacles, m.size, m.start, m.goal, m.optimal, lim)

            def body(c, k):
                s, done = c
                _, s2, _, term, trunc, _ = world.step(
                    s, jax.random.randint(k, (), 0, 4), make_params()
                )
                s = jax.tree.map(lambda a, b: jnp.where(done, b, a), s2, s)
                return (s, done | term | trunc), None

            (s, _), _ = jax.lax.scan(body, (s, jnp.array(False)), jax.random.split(key, 128))
            return (s.pos == s.goal).all()

        keys = jax.random.split(jax.random.key(1), n)
        rand = jax.jit(jax.vmap(walk))(maps, limit, keys)
        successes[family] = (float(ep.reached.mean()), float(rand.mean()))
    trained = np.mean([t for t, _ in successes.values()])
    random_walk = np.mean([r for _, r in successes.values()])
    assert trained >= random_walk + 0.3, successes


def test_a_policy_file_from_before_subgoal_ties_observes_the_first_tied_move(tmp_path):
    from gridnav.experiments.navigator import policyfile

    with np.load(policyfile.packaged()) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays["__header__"]))
    assert header["spec"]["subgoal_ties"] is True  # the shipped policy picks among ties
    del header["spec"]["subgoal_ties"]  # as a file written before the field existed
    arrays["__header__"] = np.asarray(json.dumps(header))
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    policy = policyfile.load(old)
    assert policy.spec["subgoal_ties"] is False
    world = policy.world(32)
    assert world.subgoal_ties is False and world.subgoal is True
    policy.check(world.spec())  # the world it builds is the one it was trained for
    shipped = policyfile.load(policyfile.packaged())
    assert shipped.world(32).subgoal_ties is True


def test_a_run_folder_from_before_subgoal_ties_still_matches_its_config(tmp_path):
    from gridnav.agents.navigator_config import NavigatorConfig, identity
    from gridnav.experiments.navigator.train import _check_folder

    config = NavigatorConfig(**TINY)
    saved = config.to_dict()
    del saved["subgoal_ties"]
    (tmp_path / "config.json").write_text(json.dumps(saved))
    _check_folder(tmp_path, config)  # no error: the old folder is this run
    assert identity(config.to_dict()) == saved
    ties = NavigatorConfig(**TINY, subgoal_ties=True)
    with pytest.raises(ValueError, match="fields differ: subgoal_ties"):
        _check_folder(tmp_path, ties)


def test_subgoal_ties_is_a_train_option():
    from gridnav.cli import build_parser
    from gridnav.experiments.navigator.commands import config_from_args

    args = build_parser().parse_args(["navigator", "train", "--subgoal", "--subgoal-ties"])
    config = config_from_args(args)
    assert config.subgoal_ties and config.world.subgoal_ties
    assert config.world.spec()["subgoal_ties"] is True


def test_families_none_with_per_map_is_refused(tmp_path):
    r = run_cli(
        "navigator", "eval", "--families", "none", "--movingai", "tests/data/sample.map",
        "--per-map", "dqn", "--out", tmp_path / "e",
    )  # fmt: skip
    assert_one_error_line(r, "per-map: trains on family cells")
    assert not (tmp_path / "e").exists()


def test_subgoal_ties_without_a_use_is_refused(tmp_path):
    r = run_cli(
        "navigator", "train", "--no-subgoal", "--subgoal-ties", "--imitation", "0",
        "--out", tmp_path / "x",
    )  # fmt: skip
    assert_one_error_line(r, "subgoal_ties: got true with subgoal off and imitation 0")
    assert not (tmp_path / "x").exists()
