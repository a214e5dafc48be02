"""A batched run equals the same experiments run alone (the README's stated tolerance)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import bits

from gridnav.experiments import chunks, runner
from gridnav.world.env import GridNavEnv
from gridnav.world.maps import paper_map


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_experiment_in_a_batch_equals_it_alone(name):
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes(name)
    learner = cls(env, cfg())
    batch = runner.train(learner, params, 3, 20, seed=5, chunk_steps=500)
    alone = runner.train(learner, params, 1, 20, seed=5, chunk_steps=500)
    np.testing.assert_array_equal(batch.lengths[0], alone.lengths[0])
    np.testing.assert_array_equal(batch.collisions[0], alone.collisions[0])
    np.testing.assert_allclose(batch.returns[0], alone.returns[0], atol=1e-5)
    assert not np.array_equal(batch.lengths[0], batch.lengths[1])  # and experiments differ


@pytest.mark.slow
def test_compacting_the_stragglers_changes_no_result(monkeypatch):
    """With 64 experiments the runner goes on with the unfinished few alone (a second, smaller
    compiled program), and with ``floor`` 1 and ``tail_fraction`` 2 again each time half of
    those have finished, down to one row (a rule benchmarks/compaction.py measures); both run
    their 64 rows as two halves of 32. Episode logs equal those of one whole uncompacted batch
    (the bits of DQN's networks at 100 rows = 50 + 50: benchmarks/batch_invariance.py)."""
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes("dqn")
    learner = cls(env, cfg())
    runs = {}
    for name, compact, floor, split in (
        ("down", True, 1, 16),
        ("once", True, 64, 16),
        ("none", False, 1, 10**9),
    ):
        monkeypatch.setattr(runner._Compacting, "floor", floor)
        monkeypatch.setattr(runner._Compacting, "tail_fraction", 2)  # only below 64 rows
        monkeypatch.setattr(chunks, "SPLIT_MIN_ROWS", split)
        state = runner.init_states(learner, params, 64, 25, seed=1)
        runs[name] = runner.advance(learner, state, params, chunk_steps=40, compact=compact)
    down, once = runs["down"].batch_sizes, runs["once"].batch_sizes
    assert len(down) > 2 and down[:2] == once and down[-1] <= 2  # 64, 8, 4, 2, 1 here
    assert all(2 * b <= a for a, b in zip(down[1:], down[2:], strict=False))  # by halves
    assert runs["none"].batch_sizes == (64,)
    assert len({r.iterations for r in runs.values()}) == 1
    # the work done (the FLOP count of benchmarks/train_speed.py): every row of every chunk
    # without compaction, less with it, and least when compacting down to one row
    work = {name: r.row_iterations for name, r in runs.items()}
    assert work["none"] == 64 * runs["none"].iterations
    assert work["down"] < work["once"] < work["none"]
    b = runs["none"].state.log
    for a in (runs["down"].state.log, runs["once"].state.log):
        np.testing.assert_array_equal(np.asarray(a.lengths), np.asarray(b.lengths))
        np.testing.assert_array_equal(np.asarray(a.collisions), np.asarray(b.collisions))
        np.testing.assert_allclose(np.asarray(a.returns), np.asarray(b.returns), atol=1e-5)


@pytest.mark.slow
def test_the_halves_give_the_same_bits_on_one_thread_as_on_two(monkeypatch):
    """A batch of 16 or more even rows runs as two halves of one program, on two threads
    (``GRIDNAV_WORKERS=2``) or one after the other (``1``): the same bits either way, PPO's
    included, whose bits depend on the batch size (the split is the batch's rule, not the
    machine's; DQN's halves are checked against its whole batch above)."""
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes("ppo")
    learner = cls(env, cfg())
    assert runner.parts_of(32) == 2 and runner.parts_of(31) == runner.parts_of(8) == 1
    parts = set()
    run_parts = chunks._run_parts

    def spy(program, subs, p):
        parts.add(len(subs))
        return run_parts(program, subs, p)

    monkeypatch.setattr(chunks, "_run_parts", spy)
    runs = {}
    for workers in ("1", "2"):
        monkeypatch.setenv("GRIDNAV_WORKERS", workers)
        state = runner.init_states(learner, params, 32, 6, seed=2)
        runs[workers] = runner.advance(learner, state, params, chunk_steps=300)
    assert parts == {2}
    for a, b in zip(bits(runs["1"].state), bits(runs["2"].state), strict=True):
        np.testing.assert_array_equal(a, b)
    assert runs["1"].iterations == runs["2"].iterations > 1


def assert_same_tables_and_logs(a, b):
    """Two Q-learning states' tables and episode logs equal bit for bit (a finished
    experiment's walker state goes on moving in the full batch, unlogged, and is not a result)."""
    for name in ("table", "log"):
        leaves = zip(
            jax.tree.leaves(getattr(a, name)), jax.tree.leaves(getattr(b, name)), strict=True
        )
        for x, y in leaves:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
def test_q_learning_is_not_compacted_and_would_give_the_same_results(monkeypatch):
    """Q-learning says ``compacts = False`` (a second program would cost more than it saves);
    its experiments share no arithmetic, so compacting would give bit-identical logs and tables
    (checked here by turning it on)."""
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes("qlearning")
    learner = cls(env, cfg())
    plain = runner.advance(learner, runner.init_states(learner, params, 64, 40, 3), params, 100)
    assert plain.batch_sizes == (64,)
    monkeypatch.setattr(cls, "compacts", True)
    compacted = runner.advance(learner, runner.init_states(learner, params, 64, 40, 3), params, 100)
    assert len(compacted.batch_sizes) > 1
    assert_same_tables_and_logs(plain.state, compacted.state)


@pytest.mark.slow
@pytest.mark.parametrize("part", [2, 3])
def test_stragglers_in_parts_of_a_few_rows_change_no_result(part, monkeypatch):
    """A learner that says ``tail_part_rows`` runs its compacted stragglers as parts of that
    many rows (the last padded) and gathers them again whenever one part fewer would do, down
    to a single part. Q-learning's experiments share no arithmetic, so its tables and episode
    logs equal those of the whole batch run uncompacted, whatever the parts."""
    from gridnav.agents.registry import learner_classes

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes("qlearning")
    learner = cls(env, cfg())
    fresh = lambda: runner.init_states(learner, params, 64, 40, seed=3)  # noqa: E731
    steps = 16  # two iterations a chunk: the stragglers finish over many chunk boundaries
    plain = runner.advance(learner, fresh(), params, steps)
    monkeypatch.setattr(cls, "compacts", True)
    once = runner.advance(learner, fresh(), params, steps)
    monkeypatch.setattr(cls, "tail_part_rows", part, raising=False)
    parts = runner.advance(learner, fresh(), params, steps)
    sizes = parts.batch_sizes
    assert plain.batch_sizes == (64,) and sizes[:1] == once.batch_sizes[:1]
    assert len(sizes) > 2 and all(s % part == 0 for s in sizes[1:])  # whole parts
    assert all(b < a for a, b in zip(sizes[1:], sizes[2:], strict=False))  # a part fewer each
    assert sizes[-1] == part  # the last straggler alone in one part
    assert parts.iterations == plain.iterations
    assert parts.row_iterations < once.row_iterations < plain.row_iterations
    assert_same_tables_and_logs(plain.state, parts.state)


@pytest.mark.slow
@pytest.mark.parametrize(
    "part, then", [(None, None), (2, 2), (None, 3)], ids=["halves", "parts", "halves-then-parts"]
)
def test_a_run_stopped_while_compacted_resumes_to_the_same_logs(part, then, tmp_path, monkeypatch):
    """Stopped at the first chunk boundary after compacting (with parts of 2 rows: after the
    second gathering, so the resumed run goes on from the parts' rows). Resumed under another
    rule (parts of 3 rows from the halves' 8 rows, not a whole number of parts), the rows run
    by the halves' rule until the next gathering makes parts; Q-learning's logs are the same."""
    import threading

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments.checkpoint import load_extra

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    cls, cfg = learner_classes("qlearning")
    monkeypatch.setattr(cls, "compacts", True)  # off by default for Q-learning (below)
    monkeypatch.setattr(cls, "tail_part_rows", part, raising=False)
    learner = cls(env, cfg())
    fresh = lambda: runner.init_states(learner, params, 64, 40, seed=3)  # noqa: E731
    steps = 16  # two iterations a chunk: the stragglers finish over many chunk boundaries
    reference = runner.advance(learner, fresh(), params, chunk_steps=steps)
    gathered = 2 if part is None else 3
    assert len(reference.batch_sizes) >= gathered  # the reference compacted
    ckpt, stop = tmp_path / "q.npz", threading.Event()

    compact = runner._Compacting.compact

    def compact_then_stop(self):  # stop at the first boundary after compacting: deterministic
        compact(self)
        if len(self.batch_sizes) >= gathered:
            stop.set()

    monkeypatch.setattr(runner._Compacting, "compact", compact_then_stop)

    with pytest.raises(runner.Interrupted):
        runner.advance(
            learner,
            fresh(),
            params,
            chunk_steps=steps,
            checkpoint=ckpt,
            checkpoint_every_s=0,
            stop=stop,
        )
    assert len(load_extra(ckpt)["rows"]) < 64  # stopped while running the stragglers alone
    monkeypatch.setattr(runner._Compacting, "compact", compact)
    monkeypatch.setattr(cls, "tail_part_rows", then, raising=False)
    resumed = runner.advance(learner, fresh(), params, chunk_steps=steps, checkpoint=ckpt)
    assert resumed.iterations == reference.iterations
    if then == part:
        assert resumed.row_iterations == reference.row_iterations  # the work before the stop too
    else:
        assert len(load_extra(ckpt)["rows"]) % then  # not a whole number of parts
        assert resumed.batch_sizes[-1] % then == 0 and len(resumed.batch_sizes) > 1
    pairs = zip(
        jax.tree.leaves(resumed.state.log), jax.tree.leaves(reference.state.log), strict=True
    )
    for a, b in pairs:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


ONE_SHOT_CASES = {
    "dqn": ("dqn", {}, {}, False),
    "ppo": ("ppo", {}, {}, False),
    "qlearning": ("qlearning", {}, {}, False),
    "random": ("random", {}, {}, False),
    # a suite's shape (one world per row) on the belief world, with the variants' networks
    "dqn-dueling-double-belief-rows": (
        "dqn",
        {"dueling": True, "double": True},
        {"potential": "belief"},
        True,
    ),
    "ppo-safe-heading-rows": ("ppo", {"safe": True}, {"heading": True, "turn_cost": 0.05}, True),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", ONE_SHOT_CASES, ids=str)
def test_one_shot_programs_give_the_default_levels_bits(case):
    """``runner.ONE_SHOT`` compiles the fresh states and the greedy evaluation at a cheaper
    LLVM level; both must equal what XLA's default level computes, bit for bit (the keys'
    data included), or every saved result would move."""
    import dataclasses

    from gridnav.agents.registry import learner_classes
    from gridnav.world.env import WorldConfig
    from gridnav.world.mapfiles import load_map

    name, overrides, world, per_row = ONE_SHOT_CASES[case]
    world = WorldConfig(**world)
    grid_map = paper_map()
    env = GridNavEnv.for_world(grid_map, world)
    cls, cfg = learner_classes(name)
    learner = cls(env, dataclasses.replace(cfg(), **overrides))
    params, axis = env.make_params(grid_map, world), None
    if per_row:  # rows 0-2 on the paper map, 3-5 on another 10x10 map, as a suite stacks them
        other = env.make_params(load_map("family:rooms:10x10:1"), world)
        params = jax.tree.map(lambda a, b: jnp.stack([a] * 3 + [b] * 3), params, other)
        axis = 0
    keys = runner.experiment_keys(3, 6)

    cheap = runner.init_states(learner, params, 6, 20, keys=keys, params_axis=axis)
    init = jax.vmap(learner.init, in_axes=(0, axis, None))
    default = jax.jit(init, static_argnums=2)(keys, params, 20)
    for a, b in zip(bits(cheap), bits(default), strict=True):
        np.testing.assert_array_equal(a, b)
    state = cheap  # the untrained networks: the same forward passes as trained ones
    eval_keys = runner.evaluation_keys(3, 6)
    fast = runner._rollouts(learner, 40, axis)(state, params, eval_keys)
    one = jax.vmap(
        lambda s, p, k: runner.greedy_rollout(learner, s, p, k, 40), in_axes=(0, axis, 0)
    )
    for a, b in zip(bits(fast), bits(jax.jit(one)(state, params, eval_keys)), strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_one_shot_options_are_all_known_to_this_jaxlib():
    # the pinned jaxlib takes every option: otherwise one_shot() falls back to the level alone
    # and the one-shot bit checks above would compare level 1 only
    assert runner.one_shot() == runner.ONE_SHOT
    assert runner.ONE_SHOT["xla_cpu_use_fusion_emitters"] is False
