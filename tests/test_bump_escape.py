"""Tests of ``bump_escape`` (DQN and PPO): a move felt blocked is not tried again until the robot
has moved.

A bump leaves the robot where it was, facing the same way, so the same move would collide again;
without the escape a greedy learner repeats it until an exploring move breaks the loop. The tests
drive learners whose networks all but force the order up, then right, so the loop happens at
once without the escape; with it, the robot in the top-right corner tries up and right once
each and then a third move. They check what DQN's replay stores for its targets and which mask
PPO's update uses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.agents.dqn import DQN, DQNConfig
from gridnav.agents.ppo import PPO, PPOConfig, Rollout
from gridnav.experiments.runner import train
from gridnav.experiments.scenarios import next_phase
from gridnav.world.actions import Action
from gridnav.world.env import GridNavEnv
from gridnav.world.maps import GridMap, paper_map
from gridnav.world.masks import felt_blocked, no_bumps, not_felt

STEPS = 20  # within the first episode (the time limit is 24 steps here)

# An empty 4 x 3 grid, start lower-left: moving up bumps the top wall after two moves.
OPEN = GridMap(np.zeros((3, 4), bool), (0, 0), (3, 0))


def _favour(layers, by: dict):
    """The network with ``by[a]`` added to the last bias of each move ``a``: an order of moves
    that the small random weights cannot change."""
    bias = layers[-1]["b"]
    for action, value in by.items():
        bias = bias.at[action].add(value)
    return [*layers[:-1], dict(layers[-1], b=bias)]


ORDER = {Action.UP: 100.0, Action.RIGHT: 50.0}


def test_felt_blocked_gathers_bumps_until_a_move_goes_through():
    felt = no_bumps(4)
    np.testing.assert_array_equal(felt, [False] * 4)
    felt = felt_blocked(felt, jnp.int32(Action.UP), jnp.array(True))
    felt = felt_blocked(felt, jnp.int32(Action.RIGHT), jnp.array(True))
    np.testing.assert_array_equal(felt, [True, True, False, False])
    np.testing.assert_array_equal(not_felt(felt), [False, False, True, True])
    np.testing.assert_array_equal(felt_blocked(felt, jnp.int32(2), jnp.array(False)), [False] * 4)
    np.testing.assert_array_equal(not_felt(jnp.ones(8, bool)), [True] * 8)  # boxed in: any


def _check_escape(actions, collided, masks):
    """No move is tried twice between two moves that went through, and each step's mask
    (of the next state) leaves out exactly the moves felt blocked so far."""
    felt = set()
    for t, action in enumerate(actions):
        assert action not in felt, (t, action, felt)
        felt = felt | {int(action)} if collided[t] else set()
        want = np.ones(4, bool)
        want[sorted(felt)] = False
        np.testing.assert_array_equal(masks[t], want, err_msg=str(t))


def _dqn_walk(escape: bool):
    """STEPS greedy steps (epsilon 0) of a DQN that values up, then right, far above the rest:
    per step the move, whether it collided, and the stored next-state mask (escape only)."""
    env = GridNavEnv.for_map(OPEN)
    params = env.make_params(OPEN)
    config = DQNConfig(eps_start=0.0, eps_end=0.0, bump_escape=escape, learning_starts=10**6)
    dqn = DQN(env, config)
    state = dqn.init(jax.random.key(0), params, 4)
    state = state._replace(params={"q": _favour(state.params["q"], ORDER)})

    def step(s, k):
        u, rand = jax.random.uniform(k), jax.random.bits(k, (), jnp.uint32)
        if not escape:
            rand = (rand % env.num_actions).astype(jnp.int32)
        new = dqn._env_step(s, params, u, rand, k)
        slot = (new.buffer.ptr - 1) % new.buffer.action.shape[0]
        collided = new.log.ep_collisions > s.log.ep_collisions
        mask = new.buffer.next_allowed[slot] if escape else jnp.ones(env.num_actions, bool)
        return new, (new.buffer.action[slot], collided, mask)

    keys = jax.random.split(jax.random.key(1), STEPS)
    _, (actions, collided, masks) = jax.jit(lambda s: jax.lax.scan(step, s, keys))(state)
    return np.asarray(actions), np.asarray(collided), np.asarray(masks), dqn, state


@pytest.mark.slow
def test_dqn_without_escape_repeats_a_bump():
    actions, collided, _, _, _ = _dqn_walk(escape=False)
    assert (actions == Action.UP).all()
    assert collided[2:].all()  # two moves up, then the top wall for ever


@pytest.mark.slow
def test_dqn_with_escape_never_repeats_a_move_felt_blocked():
    actions, collided, masks, _, _ = _dqn_walk(escape=True)
    _check_escape(actions, collided, masks)
    # up twice, bump, right, bump, right, bump, right (the corner), bump, bump right: a third move
    assert actions[:8].tolist() == [Action.UP] * 2 + [Action.UP, Action.RIGHT] * 3
    assert collided[:8].tolist() == [False, False] + [True, False] * 3
    assert actions[8:10].tolist() == [Action.UP, Action.RIGHT] and collided[8:10].all()
    assert actions[10] not in (Action.UP, Action.RIGHT) and not collided[10]


@pytest.mark.slow
def test_dqn_escape_target_skips_the_moves_felt_blocked():
    _, _, _, dqn, state = _dqn_walk(escape=True)
    next_obs = jax.random.uniform(jax.random.key(3), (2, dqn.env.observation_size))
    q = {"q": _favour(state.params["q"], ORDER)}
    felt = jnp.array([[True, True, False, False], [False] * 4])
    zeros = jnp.zeros(2)
    target = np.asarray(dqn.td_target(q, q, zeros, next_obs, zeros, not_felt(felt)))
    values = np.asarray(dqn.q_values(q, next_obs))
    want = dqn.config.gamma * np.array([values[0, 2:].max(), values[1].max()])
    np.testing.assert_allclose(target, want, rtol=1e-6)


def _ppo_walk(escape: bool):
    env = GridNavEnv.for_map(OPEN)
    params = env.make_params(OPEN)
    ppo = PPO(env, PPOConfig(bump_escape=escape))
    state = ppo.init(jax.random.key(0), params, 4)
    nets = dict(state.params, actor=_favour(state.params["actor"], ORDER))
    state = state._replace(params=nets)

    def step(s, _):
        new, record = ppo._env_step(s, params)
        collided = new.log.ep_collisions > s.log.ep_collisions
        return new, (record[1], record[2], collided, record[7])

    run = jax.jit(lambda s: jax.lax.scan(step, s, None, length=STEPS))
    _, (actions, logp, collided, allowed) = run(state)
    return np.asarray(actions), np.asarray(logp), np.asarray(collided), allowed


@pytest.mark.slow
def test_ppo_without_escape_repeats_a_bump():
    actions, _, collided, allowed = _ppo_walk(escape=False)
    assert allowed is None
    assert (actions == Action.UP).all() and collided[2:].all()


@pytest.mark.slow
def test_ppo_with_escape_gives_the_moves_felt_blocked_probability_zero():
    actions, logp, collided, allowed = _ppo_walk(escape=True)
    allowed = np.asarray(allowed)  # the mask each step acted under: that of the step before
    assert allowed[0].all()
    _check_escape(actions[:-1], collided[:-1], allowed[1:])
    assert actions[8:10].tolist() == [Action.UP, Action.RIGHT] and collided[8:10].all()
    assert actions[10] not in (Action.UP, Action.RIGHT)
    assert np.isfinite(logp).all()


@pytest.mark.slow
def test_ppo_escape_loss_uses_the_rollout_mask():
    env = GridNavEnv.for_map(OPEN)
    obs = jax.random.uniform(jax.random.key(2), (4, env.observation_size))
    allowed = jnp.array([[True, True, False, True]] * 4)
    batch = Rollout(
        obs=obs,
        action=jnp.array([0, 1, 3, 1]),
        logp=jnp.full(4, -1.1),
        value=jnp.zeros(4),
        reward=jnp.zeros(4),
        next_value=jnp.zeros(4),
        terminated=jnp.zeros(4),
        done=jnp.zeros(4),
        allowed=allowed,
    )
    ppo = PPO(env, PPOConfig(bump_escape=True))
    params = ppo.init_params(jax.random.key(3))
    moved = dict(params, actor=_favour(params["actor"], {2: 5.0}))  # the masked move's logit
    adv, ret = jnp.arange(4.0), jnp.ones(4)
    assert float(ppo.loss(params, batch, adv, ret)) == float(ppo.loss(moved, batch, adv, ret))
    plain = PPO(env, PPOConfig(bump_escape=False))  # acted without a mask: every logit counts
    assert float(plain.loss(params, batch, adv, ret)) != float(plain.loss(moved, batch, adv, ret))


@pytest.mark.slow
@pytest.mark.parametrize("cls, config", [(DQN, DQNConfig), (PPO, PPOConfig)])
def test_escape_trains_on_the_paper_map_and_repeats_itself(cls, config):
    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map, heading=True)
    params = env.make_params(grid_map)
    learner = cls(env, config(bump_escape=True))
    first = train(learner, params, 3, 8, seed=4)
    again = train(learner, params, 3, 8, seed=4)
    np.testing.assert_array_equal(first.collisions, again.collisions)
    np.testing.assert_array_equal(first.lengths, again.lengths)
    assert first.collisions.sum() > 0
    # A new phase starts new episodes: no bump carried over.
    phase = next_phase(learner, first.state, params, 4)
    assert not np.asarray(phase.felt).any()


@pytest.mark.parametrize("config", [DQNConfig, PPOConfig])
def test_escape_is_on_by_default_moot_under_safe_and_must_be_a_bool(config):
    assert config().bump_escape and config().escapes
    assert not config(bump_escape=False).escapes
    assert not config(safe=True).escapes  # a safe learner never bumps: its mask decides
    with pytest.raises(ValueError, match=r"^bump_escape: got 1, allowed true or false"):
        config(bump_escape=1)


@pytest.mark.parametrize("cls, config", [(DQN, DQNConfig), (PPO, PPOConfig)])
def test_safe_with_the_escape_named_trains_as_safe_alone(cls, config):
    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map)
    alone = train(cls(env, config(safe=True, bump_escape=False)), params, 2, 3, seed=1)
    named = train(cls(env, config(safe=True, bump_escape=True)), params, 2, 3, seed=1)
    np.testing.assert_array_equal(alone.lengths, named.lengths)
    np.testing.assert_array_equal(alone.returns, named.returns)
    assert alone.collisions.sum() == 0
