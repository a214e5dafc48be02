"""Every learner and env meets its contract (``gridnav.agents.contracts``)."""

from __future__ import annotations

import inspect

import jax
import numpy as np
import pytest

from gridnav.agents.contracts import Env, Learner
from gridnav.agents.registry import LEARNERS, learner_classes
from gridnav.experiments.scenarios import MultiMapEnv
from gridnav.world.env import GridNavEnv
from gridnav.world.mapfiles import parse_ascii

GRID = parse_ascii("..G\n.#.\nS..\n")


def _methods(protocol):
    return {n: m for n, m in vars(protocol).items() if callable(m) and not n.startswith("_")}


@pytest.mark.parametrize("env", [GridNavEnv(5, 4), MultiMapEnv(GridNavEnv(5, 4))])
def test_envs_meet_the_env_contract(env):
    assert isinstance(env, Env)
    for name, method in _methods(Env).items():
        want = list(inspect.signature(method).parameters)
        assert list(inspect.signature(getattr(type(env), name)).parameters) == want, name


@pytest.mark.parametrize("name", LEARNERS)
def test_learners_meet_the_learner_contract(name):
    cls, config_cls = learner_classes(name)
    env = GridNavEnv.for_map(GRID)
    learner = cls(env, config_cls())
    assert isinstance(learner, Learner)
    assert learner.name == name.removesuffix("_safe")
    for method_name, method in _methods(Learner).items():
        want = list(inspect.signature(method).parameters)
        got = list(inspect.signature(getattr(cls, method_name)).parameters)
        assert got == want, f"{name}.{method_name}{got} != {want}"
    assert learner.steps_per_iteration >= 1 and learner.flops_per_iteration() >= 0


@pytest.mark.parametrize("name", ["dqn", "ppo", "qlearning", "random"])
def test_with_policy_inverts_policy_params(name):
    cls, config_cls = learner_classes(name)
    env = GridNavEnv.for_map(GRID)
    learner = cls(env, config_cls())
    params = env.make_params(GRID)
    state = learner.init(jax.random.key(0), params, 2)
    policy = jax.tree.map(lambda x: x + 1, learner.policy_params(state))  # a different policy
    moved = learner.with_policy(state, policy)
    got, want = learner.policy_params(moved), policy
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    if name == "random":  # nothing to load: the state is unchanged
        assert moved is state
