"""Tests of the learners and the batched runner: returns, TD targets, episode records, seeds,
compilation and config validation.

Training runs use a 5x5 open map (start (0, 0), goal (4, 4), 8 moves) and are shared through
module fixtures, because each ``train`` call compiles its learner afresh (a few seconds).
"""

from __future__ import annotations

import math
from itertools import pairwise

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.agents.episodes import empty_log, record_step
from gridnav.agents.ppo import PPO, PPOConfig, Rollout, gae
from gridnav.agents.qlearning import QLearning, QLearningConfig
from gridnav.agents.random_policy import RandomPolicy
from gridnav.experiments.runner import experiment_keys, train
from gridnav.world.env import GridNavEnv, WorldConfig
from gridnav.world.maps import GridMap

OPEN_MAP = GridMap(np.zeros((5, 5), bool), (0, 0), (4, 4))
ENV = GridNavEnv.for_map(OPEN_MAP)
STEP_COST, COLLISION_PENALTY, GOAL_REWARD = 0.01, 0.1, 1.0
# Shaping off: an episode's return is then -0.01 * length - 0.1 * collisions + 1.0 * success.
PARAMS = ENV.make_params(
    OPEN_MAP,
    WorldConfig(
        goal_reward=GOAL_REWARD,
        step_cost=STEP_COST,
        collision_penalty=COLLISION_PENALTY,
        shaping=0.0,
    ),
)
MAX_STEPS = 2 * 5 * 5
N_BIG, M_SMALL, CHUNK = 100, 3, 16
LEARNER_NAMES = ("random", "qlearning", "dqn", "ppo")


def make_learner(name: str):
    """Learners with small settings for the bookkeeping runs (DQN learns from step 32)."""
    if name == "random":
        return RandomPolicy(ENV)
    if name == "qlearning":
        return QLearning(ENV)
    if name == "dqn":
        return DQN(ENV, DQNConfig(buffer_size=1000, learning_starts=32))
    return PPO(ENV, PPOConfig(n_steps=32))


class CountingLearner:
    """Delegates to a learner, counting how often ``iterate`` is traced (called in Python)."""

    def __init__(self, inner):
        self.inner = inner
        self.traces = 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def iterate(self, state, env_params):
        self.traces += 1
        return self.inner.iterate(state, env_params)


def run(name: str, seed: int = 0):
    learner = CountingLearner(make_learner(name))
    result = train(learner, PARAMS, N_BIG, M_SMALL, seed=seed, chunk_steps=CHUNK)
    return learner, result


@pytest.fixture(scope="module")
def runs():
    """Every learner, 100 experiments x 3 episodes, seed 0, in chunks of 16 env steps."""
    return {name: run(name) for name in LEARNER_NAMES}


# ---------------------------------------------------------------------------------------------
# GAE
# ---------------------------------------------------------------------------------------------


def gae_loop(reward, value, next_value, terminated, done, gamma, lam):
    """The textbook backward recursion, one step at a time in float64."""
    T = len(reward)
    adv = np.zeros(T)
    next_adv = 0.0
    for t in reversed(range(T)):
        bootstrap = 0.0 if terminated[t] else gamma * next_value[t]
        delta = reward[t] + bootstrap - value[t]
        carry = 0.0 if done[t] else gamma * lam * next_adv
        adv[t] = delta + carry
        next_adv = adv[t]
    return adv, adv + np.asarray(value, np.float64)


def test_gae_hand_computed_with_truncation_and_termination():
    # gamma = lambda = 0.5. Step 1 is truncated (done, bootstraps from V(s')), step 3 terminal.
    reward = jnp.array([1.0, 2.0, 3.0, 4.0])
    value = jnp.array([0.5, 1.0, 1.5, 2.0])
    next_value = jnp.array([1.0, 2.0, 4.0, 8.0])
    terminated = jnp.array([0.0, 0.0, 0.0, 1.0])
    done = jnp.array([0.0, 1.0, 0.0, 1.0])
    adv, ret = gae(reward, value, next_value, terminated, done, 0.5, 0.5)
    # deltas: 1 + .5 - .5 = 1; 2 + 1 - 1 = 2; 3 + 2 - 1.5 = 3.5; 4 - 2 = 2
    # A3 = 2; A2 = 3.5 + .25 * 2 = 4; A1 = 2 (cut at done); A0 = 1 + .25 * 2 = 1.5
    np.testing.assert_allclose(adv, [1.5, 2.0, 4.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(ret, [2.0, 3.0, 5.5, 4.0], rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gae_equals_python_loop_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    T = 64
    reward = rng.normal(size=T).astype(np.float32)
    value = rng.normal(size=T).astype(np.float32)
    next_value = rng.normal(size=T).astype(np.float32)
    terminated = rng.random(T) < 0.1
    truncated = (rng.random(T) < 0.1) & ~terminated
    terminated[[7, 30]] = True
    truncated[[15, 45]] = True
    terminated[[15, 45]] = False
    done = terminated | truncated
    gamma, lam = float(rng.uniform(0.8, 1.0)), float(rng.uniform(0.5, 1.0))
    adv, ret = gae(
        jnp.asarray(reward),
        jnp.asarray(value),
        jnp.asarray(next_value),
        jnp.asarray(terminated, jnp.float32),
        jnp.asarray(done, jnp.float32),
        gamma,
        lam,
    )
    want_adv, want_ret = gae_loop(reward, value, next_value, terminated, done, gamma, lam)
    assert adv.shape == ret.shape == (T,)
    np.testing.assert_allclose(adv, want_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-5)
    # the same under jit
    jitted = jax.jit(gae, static_argnums=(5, 6))(
        jnp.asarray(reward),
        jnp.asarray(value),
        jnp.asarray(next_value),
        jnp.asarray(terminated, jnp.float32),
        jnp.asarray(done, jnp.float32),
        gamma,
        lam,
    )
    np.testing.assert_allclose(jitted[0], want_adv, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# DQN TD target
# ---------------------------------------------------------------------------------------------


def _q_net(w2_diag, b2=(0.0, 0.0, 0.0, 0.0)):
    """A 12-4-4 network with Q(s) = relu(s[:4]) @ diag(w2_diag) + b2 (obs[4:] ignored)."""
    w1 = np.zeros((12, 4), np.float32)
    w1[:4, :4] = np.eye(4)
    return {
        "q": [
            {"w": jnp.asarray(w1), "b": jnp.zeros(4, jnp.float32)},
            {"w": jnp.diag(jnp.asarray(w2_diag, jnp.float32)), "b": jnp.asarray(b2, jnp.float32)},
        ]
    }


ONLINE = _q_net((1.0, 1.0, 1.0, 1.0))
TARGET = _q_net((10.0, 1.0, 1.0, 1.0), b2=(0.0, 0.5, 0.0, 0.0))
# Three transitions: non-terminal, terminal (goal), truncated-but-not-terminal (time-out).
NEXT_FIRST4 = np.array(
    [[0.1, 0.05, 0.3, 0.2], [0.9, 0.9, 0.9, 0.9], [0.0, 0.2, 0.0, 0.6]], np.float32
)
REWARD = jnp.array([0.5, 1.0, -0.01], jnp.float32)
TERMINATED = jnp.array([0.0, 1.0, 0.0], jnp.float32)


def _next_obs():
    rest = np.random.default_rng(0).uniform(1.0, 2.0, size=(3, 8)).astype(np.float32)
    return jnp.asarray(np.concatenate([NEXT_FIRST4, rest], axis=1))


@pytest.mark.parametrize("gamma", [0.9, 1.0])  # 1.0: the largest discount allowed
def test_dqn_td_target_by_hand(gamma):
    dqn = DQN(ENV, DQNConfig(hidden=(4,), gamma=gamma))
    # target Q(s'): row 0 [1.0, .55, .3, .2] -> max 1.0; row 2 [0, .7, 0, .6] -> max .7
    y = dqn.td_target(TARGET, ONLINE, REWARD, _next_obs(), TERMINATED)
    np.testing.assert_allclose(y, [0.5 + gamma * 1.0, 1.0, -0.01 + gamma * 0.7], rtol=1e-6)


def test_double_dqn_td_target_by_hand():
    dqn = DQN(ENV, DQNConfig(hidden=(4,), gamma=0.9, double=True))
    # online argmax: row 0 -> action 2 (0.3), row 2 -> action 3 (0.6); valued by the target net
    y = dqn.td_target(TARGET, ONLINE, REWARD, _next_obs(), TERMINATED)
    np.testing.assert_allclose(y, [0.5 + 0.9 * 0.3, 1.0, -0.01 + 0.9 * 0.6], rtol=1e-6)


def test_dqn_loss_is_mean_squared_td_error_by_hand():
    dqn = DQN(ENV, DQNConfig(hidden=(4,), gamma=0.9))
    obs = jnp.asarray(
        np.concatenate([np.array([[0.2, 0.4, 0.0, 0.0]] * 3, np.float32), np.ones((3, 8))], 1),
        jnp.float32,
    )
    action = jnp.array([0, 1, 3], jnp.int32)  # online Q(s, a) = 0.2, 0.4, 0.0
    batch = (obs, action, REWARD, _next_obs(), TERMINATED)
    y = np.array([1.4, 1.0, 0.62])
    want = np.mean((np.array([0.2, 0.4, 0.0]) - y) ** 2)
    np.testing.assert_allclose(dqn.loss(ONLINE, TARGET, batch), want, rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# Episode records
# ---------------------------------------------------------------------------------------------


def _step(log, reward, collided, reached, done):
    return jax.jit(record_step)(
        log, jnp.float32(reward), jnp.bool_(collided), jnp.bool_(reached), jnp.bool_(done)
    )


def test_record_step_scripted_sequence():
    log = empty_log(2)
    # episode 0: bump, step, goal -> return -0.11 - 0.01 + 0.99 = 0.87, length 3, 1 collision
    log = _step(log, -0.11, True, False, False)
    log = _step(log, -0.01, False, False, False)
    assert int(log.ep_length) == 2 and int(log.ep_collisions) == 1 and int(log.count) == 0
    np.testing.assert_allclose(log.ep_return, -0.12, rtol=1e-6)
    log = _step(log, 0.99, False, True, True)
    assert int(log.count) == 1
    assert (int(log.ep_length), int(log.ep_collisions), float(log.ep_return)) == (0, 0, 0.0)
    # episode 1: two bumps, the second one is a time-out (done, not reached)
    log = _step(log, -0.11, True, False, False)
    log = _step(log, -0.11, True, False, True)
    np.testing.assert_allclose(log.returns, [0.87, -0.22], rtol=1e-6)
    np.testing.assert_array_equal(log.lengths, [3, 2])
    np.testing.assert_array_equal(log.collisions, [1, 2])
    np.testing.assert_array_equal(log.success, [True, False])
    assert int(log.count) == 2 and int(log.steps) == 5
    # finished: further steps, ending an episode or not, change nothing at all
    finished = log
    for args in [(5.0, True, True, True), (3.0, True, False, False), (-1.0, False, False, True)]:
        log = _step(log, *args)
        for got, want in zip(log, finished, strict=True):
            np.testing.assert_array_equal(got, want)


def test_record_step_vmapped_experiments_are_independent():
    log = jax.vmap(lambda _: empty_log(1))(jnp.arange(2))
    step = jax.jit(jax.vmap(record_step))
    # experiment 0 ends its only episode at once; experiment 1 keeps going
    # columns: (reward, collided, reached, done) of experiments 0 and 1
    script = [
        ([1.0, -0.01], [False, True], [True, False], [True, False]),
        ([7.0, 0.5], [True, False], [False, True], [True, True]),
    ]
    for reward, collided, reached, done in script:
        log = step(log, jnp.array(reward), jnp.array(collided), jnp.array(reached), jnp.array(done))
    np.testing.assert_allclose(log.returns[:, 0], [1.0, 0.49], rtol=1e-6)
    np.testing.assert_array_equal(log.lengths[:, 0], [1, 2])
    np.testing.assert_array_equal(log.collisions[:, 0], [0, 1])
    np.testing.assert_array_equal(log.steps, [1, 2])
    np.testing.assert_array_equal(log.count, [1, 1])


@pytest.mark.slow
@pytest.mark.parametrize("name", LEARNER_NAMES)
def test_episode_accounting_is_exact(runs, name):
    _, r = runs[name]
    assert r.algorithm == name
    assert r.lengths.shape == r.returns.shape == r.collisions.shape == (N_BIG, M_SMALL)
    # every one of the M slots was written (a written episode has length >= 1)
    assert (r.lengths > 0).all() and (r.lengths <= MAX_STEPS).all()
    # the steps taken while active are exactly the recorded episodes' steps
    np.testing.assert_array_equal(r.lengths.sum(axis=1), r.env_steps)
    assert ((r.collisions >= 0) & (r.collisions <= r.lengths)).all()
    # a failed episode is a time-out; a successful one takes at least the optimal 8 moves
    assert (r.lengths[~r.success] == MAX_STEPS).all()
    assert (r.lengths[r.success] >= OPEN_MAP.optimal_length).all()
    # returns agree with lengths, collisions and success (shaping off)
    expected = -STEP_COST * r.lengths - COLLISION_PENALTY * r.collisions + GOAL_REWARD * r.success
    np.testing.assert_allclose(r.returns, expected, rtol=0, atol=1e-4)
    # greedy paths start at the start, move at most one cell a step, succeed iff at the goal
    assert len(r.paths) == N_BIG
    for path, ok in zip(r.paths, r.eval_success, strict=True):
        assert path[0] == OPEN_MAP.start
        assert (path[-1] == OPEN_MAP.goal) == bool(ok)
        steps = np.abs(np.diff(np.array(path), axis=0)).sum(axis=1)
        assert ((steps == 0) | (steps == 1)).all()
    assert ((r.eval_collisions >= 0) & (r.eval_collisions <= MAX_STEPS)).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_hundred_experiments_finish(runs, name):
    """The deadlock guard: 100 vmapped networks train to the end of their episodes."""
    _, r = runs[name]
    assert r.env_steps.shape == (N_BIG,)
    assert (r.lengths > 0).all()
    policy_leaves = jax.tree.leaves(r.policy)
    assert policy_leaves and all(leaf.shape[0] == N_BIG for leaf in policy_leaves)
    assert all(np.isfinite(leaf).all() for leaf in policy_leaves)


@pytest.mark.slow
@pytest.mark.parametrize("name", LEARNER_NAMES)
def test_iterate_traced_once_over_many_chunks(runs, name):
    learner, r = runs[name]
    chunk = max(1, CHUNK // learner.steps_per_iteration)
    assert r.iterations >= 2 * chunk, "the run should need several chunks"
    assert learner.traces == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", LEARNER_NAMES)
def test_experiments_in_one_run_differ(runs, name):
    _, r = runs[name]
    records = {
        (tuple(ret), tuple(length)) for ret, length in zip(r.returns, r.lengths, strict=True)
    }
    assert len(records) >= 10, f"only {len(records)} distinct records among {N_BIG} experiments"


@pytest.mark.slow
def test_initial_networks_differ_across_experiments():
    learner = make_learner("dqn")
    init = jax.jit(jax.vmap(learner.init, in_axes=(0, None, None)), static_argnums=2)
    state = init(experiment_keys(0, 3), PARAMS, 2)
    layers = state.params["q"]
    # every weight matrix, [N, in, out] (the biases start equal: zeros, and q_init at the output)
    sizes = (ENV.observation_size, *learner.config.hidden, ENV.num_actions)
    assert [layer["w"].shape for layer in layers] == [(3, *pair) for pair in pairwise(sizes)]
    for layer in layers:
        w = np.asarray(layer["w"])
        assert not np.array_equal(w[0], w[1])
        assert not np.array_equal(w[1], w[2])


def test_experiment_keys_do_not_depend_on_n():
    a = jax.random.key_data(experiment_keys(3, 4))
    b = jax.random.key_data(experiment_keys(3, 9))
    np.testing.assert_array_equal(a, b[:4])
    assert not np.array_equal(a, jax.random.key_data(experiment_keys(4, 4)))


def _records(r):
    return {
        "returns": r.returns,
        "lengths": r.lengths,
        "collisions": r.collisions,
        "success": r.success,
        "env_steps": r.env_steps,
        "eval_collisions": r.eval_collisions,
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", ["random", "qlearning"])
def test_same_seed_gives_identical_records(runs, name):
    _, first = runs[name]
    _, again = run(name, seed=0)
    for key, value in _records(first).items():
        np.testing.assert_array_equal(value, _records(again)[key], err_msg=key)
    assert first.paths == again.paths
    for a, b in zip(jax.tree.leaves(first.policy), jax.tree.leaves(again.policy), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_different_seed_gives_different_records(runs):
    _, first = runs["random"]
    _, other = run("random", seed=1)
    assert not np.array_equal(first.returns, other.returns)
    assert not np.array_equal(first.lengths, other.lengths)
    assert first.paths != other.paths


# ---------------------------------------------------------------------------------------------
# Learning (a few seconds each: compile dominates)
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("cls", [DQN, PPO])
def test_learns_open_5x5(cls):
    learner = cls(ENV)
    # the default world, shaped for the learner's own discount as in a study
    params = ENV.make_params(OPEN_MAP, discount=learner.config.gamma)
    r = train(learner, params, 8, 150, seed=0)
    assert r.eval_success.mean() >= 0.9, r.eval_success
    assert r.lengths[:, -20:].mean() < r.lengths[:, :20].mean()
    ok = [len(p) - 1 for p, s in zip(r.paths, r.eval_success, strict=True) if s]
    assert np.mean(ok) <= 1.25 * OPEN_MAP.optimal_length


# ---------------------------------------------------------------------------------------------
# Config validation
# ---------------------------------------------------------------------------------------------

BAD_CONFIGS = [
    (DQNConfig, {"lr": math.nan}, "lr"),
    (DQNConfig, {"lr": math.inf}, "lr"),
    (DQNConfig, {"lr": -1e-3}, "lr"),
    (DQNConfig, {"lr": 0.0}, "lr"),
    (PPOConfig, {"lr": math.nan}, "lr"),
    (PPOConfig, {"lr": -math.inf}, "lr"),
    (PPOConfig, {"lr": -0.1}, "lr"),
    (DQNConfig, {"gamma": 0.0}, "gamma"),
    (DQNConfig, {"gamma": 1.5}, "gamma"),
    (DQNConfig, {"gamma": -0.5}, "gamma"),
    (DQNConfig, {"gamma": math.nan}, "gamma"),
    (PPOConfig, {"gamma": 1.0001}, "gamma"),
    (PPOConfig, {"gamma": 0.0}, "gamma"),
    (QLearningConfig, {"gamma": 2.0}, "gamma"),
    (QLearningConfig, {"alpha": math.nan}, "alpha"),
    (PPOConfig, {"clip_eps": 0.0}, "clip_eps"),
    (PPOConfig, {"clip_eps": -0.2}, "clip_eps"),
    (PPOConfig, {"clip_eps": math.nan}, "clip_eps"),
    (DQNConfig, {"batch_size": 64, "buffer_size": 32}, "batch_size"),
    (PPOConfig, {"n_steps": 128, "minibatches": 3}, "minibatches"),
    (PPOConfig, {"n_steps": 10, "minibatches": 4}, "minibatches"),
]


@pytest.mark.parametrize(("cls", "kwargs", "field"), BAD_CONFIGS)
def test_bad_config_raises_naming_the_field(cls, kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: got ") as err:
        cls(**kwargs)
    assert "allowed" in str(err.value)


def _shapes(tree):
    return jax.tree.map(lambda leaf: (leaf.shape, leaf.dtype), tree)


def _traced(learner):
    """Shapes of a fresh state and of the state after one ``iterate``, traced, not compiled."""
    state = jax.eval_shape(lambda key: learner.init(key, PARAMS, 2), jax.random.key(0))
    return state, jax.eval_shape(learner.iterate, state, PARAMS)


@pytest.mark.parametrize(
    ("learner", "shapes"),
    [
        (DQN(ENV, DQNConfig(hidden=(7, 5))), {"q": [(12, 7), (7, 5), (5, 4)]}),
        (
            DQN(ENV, DQNConfig(hidden=(7, 5), dueling=True)),
            {"trunk": [(12, 7), (7, 5)], "value": [(5, 1)], "advantage": [(5, 4)]},
        ),
        (
            PPO(ENV, PPOConfig(hidden=(6,))),
            {"actor": [(12, 6), (6, 4)], "critic": [(12, 6), (6, 1)]},
        ),
    ],
    ids=["dqn", "dqn-dueling", "ppo"],
)
def test_hidden_widths_give_the_network_shapes(learner, shapes):
    params = jax.eval_shape(learner.init_params, jax.random.key(0))
    got = {name: [layer["w"].shape for layer in layers] for name, layers in params.items()}
    assert got == shapes
    for layers in params.values():
        assert all(layer["b"].shape == layer["w"].shape[1:] for layer in layers)


def test_dqn_batch_as_large_as_the_buffer_fits_its_32_slots():
    dqn = DQN(ENV, DQNConfig(batch_size=32, buffer_size=32))
    state, after = _traced(dqn)
    assert state.buffer.obs.shape == state.buffer.next_obs.shape == (32, ENV.observation_size)
    assert state.buffer.action.shape == state.buffer.reward.shape == (32,)
    assert _shapes(after) == _shapes(state)  # an iteration stores and samples within 32 slots


def test_ppo_rollout_of_12_steps_in_four_minibatches_of_three():
    ppo = PPO(ENV, PPOConfig(n_steps=12, minibatches=4))
    assert ppo.steps_per_iteration == 12  # the runner's chunks count iterations by this
    state, after = _traced(ppo)  # the rollout's permutation reshapes to [4, 3]
    assert _shapes(after) == _shapes(state)


def test_ppo_smallest_clip_bounds_the_ratio_and_gamma_one_is_allowed():
    # One linear layer per network, all zeros: a uniform policy (log-prob -log 4) and V = 0. With
    # the old log-probabilities lowered by log 2 the ratio is 2, so for advantages A > 0 the loss
    # moves by -(min(2, 1 + clip_eps) - 1) * mean(A); the value and entropy terms do not move.
    params = {
        "actor": [{"w": jnp.zeros((12, 4)), "b": jnp.zeros(4)}],
        "critic": [{"w": jnp.zeros((12, 1)), "b": jnp.zeros(1)}],
    }
    zeros = jnp.zeros(3)
    logp = jnp.full(3, -jnp.log(4.0))
    batch = Rollout(
        obs=jnp.linspace(0.0, 1.0, 36).reshape(3, 12),
        action=jnp.array([0, 1, 2]),
        logp=logp,
        value=zeros,
        reward=zeros,
        next_value=zeros,
        terminated=zeros,
        done=zeros,
    )
    adv = jnp.array([1.0, 2.0, 3.0])  # mean 2
    ppos = [
        PPO(
            ENV,
            PPOConfig(gamma=1.0, clip_eps=clip_eps, normalize_advantages=False, bump_escape=False),
        )
        for clip_eps in (1e-3, 0.2)
    ]

    @jax.jit
    def gaps():
        doubled = batch._replace(logp=logp - jnp.log(2.0))
        return [
            ppo.loss(params, doubled, adv, zeros) - ppo.loss(params, batch, adv, zeros)
            for ppo in ppos
        ]

    smallest, default = (float(g) for g in gaps())
    assert smallest == pytest.approx(-1e-3 * 2.0, abs=2e-6)
    assert default == pytest.approx(-0.2 * 2.0, abs=2e-6)


# ---------------------------------------------------------------------------------------------
# Network init: one normal sampler, the numbers of a draw per layer
# ---------------------------------------------------------------------------------------------


def _init_per_layer(key, sizes, last_scale=1.0):
    """The reference: each layer drawn on its own key, then scaled (He; 1/sqrt(m) last)."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, m, n) in enumerate(zip(keys, sizes[:-1], sizes[1:], strict=True)):
        last = i == len(sizes) - 2
        scale = (1.0 / m) ** 0.5 * last_scale if last else (2.0 / m) ** 0.5
        params.append({"w": jax.random.normal(k, (m, n)) * scale, "b": jnp.zeros(n)})
    return params


@pytest.mark.slow
@pytest.mark.parametrize(
    "nets",
    [
        [((12, 32, 32, 4), 1.0)],  # DQN's Q-network
        [((12, 64, 64, 4), 0.01), ((12, 64, 64, 1), 1.0)],  # PPO's actor and critic
        [((12, 32, 32), 1.0), ((32, 1), 1.0), ((32, 4), 1.0)],  # the dueling head's three
    ],
    ids=["one", "same depth", "mixed depths"],
)
def test_one_sampler_draws_the_bits_of_a_sampler_per_layer(nets):
    """Compiled and vmapped over experiments, as a study runs it: bit for bit."""
    from gridnav.agents.networks import mlp_inits

    def reference(key):
        keys = [key] if len(nets) == 1 else jax.random.split(key, len(nets))
        return [_init_per_layer(k, sizes, s) for k, (sizes, s) in zip(keys, nets, strict=True)]

    keys = experiment_keys(0, 20)
    want = jax.jit(jax.vmap(reference))(keys)
    got = jax.jit(jax.vmap(lambda k: mlp_inits(k, nets)))(keys)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("dueling", [False, True])
def test_torch_init_draws_uniform_within_the_fan_in_bound(dueling):
    """``init = "torch"`` draws weights and biases as PyTorch's nn.Linear does: uniform in
    +-1/sqrt(fan_in), the output biases shifted by q_init; He init's hidden weights spread
    wider."""
    from gridnav.agents.dqn import DQN, DQNConfig

    torch = DQN(ENV, DQNConfig(init="torch", dueling=dueling, hidden=(64, 64), q_init=2.0))
    he = DQN(ENV, DQNConfig(dueling=dueling, hidden=(64, 64), q_init=2.0))
    params = torch.init_params(jax.random.key(0))
    layers = [layer for net in params.values() for layer in net]
    for layer in layers:
        fan_in = layer["w"].shape[0]
        bound = 1.0 / np.sqrt(fan_in)
        w = np.asarray(layer["w"])
        assert np.abs(w).max() <= bound and np.abs(w).max() > 0.9 * bound
        assert abs(w.std() - bound / np.sqrt(3)) < 0.15 * bound  # uniform's spread
    head = params["value" if dueling else "q"][-1]["b"]
    assert np.all(np.abs(np.asarray(head) - 2.0) <= 1.0 / np.sqrt(64))
    hidden_he = np.asarray(he.init_params(jax.random.key(0))["trunk" if dueling else "q"][0]["w"])
    hidden_torch = np.asarray(params["trunk" if dueling else "q"][0]["w"])
    assert hidden_he.std() > 2 * hidden_torch.std()  # sqrt(2 / m) against 1 / sqrt(3 m)
    with pytest.raises(ValueError, match=r"^init: got 'xavier', allowed "):
        DQNConfig(init="xavier")
