"""The learner registry: a new learner is one record, and every layer above finds it.

The proof the issue asks for: a toy learner, written in this one file at test time (its config,
its agent and its record), runs through ``gridnav train``, ``suite``, ``sweep`` and ``report``
with no other file touched. It is a softmax bandit over the actions (it learns which move pays
on average, the map never enters it), small enough to read in a minute.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pytest

from gridnav.agents import registry
from gridnav.agents.registry import LearnerRecord

TINY = "...G\n.#..\n....\nS...\n"


@dataclass(frozen=True)
class ToyConfig:
    """The toy bandit's settings."""

    lr: float = 0.1
    """Step size of the action preferences."""
    epsilon: float = 0.2
    """Probability of a uniform action while training."""


class ToyState(NamedTuple):
    env_state: object
    obs: object
    log: object
    key: object
    prefs: object  # f32[A], one preference per action


class Toy:
    """The bandit: the preference of the action taken moves towards its reward."""

    name = "toy"
    steps_per_iteration = 4

    def __init__(self, env, config: ToyConfig | None = None):
        self.env = env
        self.config = config or ToyConfig()

    def flops_per_iteration(self) -> int:
        return 0

    def init(self, key, env_params, num_episodes: int) -> ToyState:
        import jax
        import jax.numpy as jnp

        from gridnav.agents.episodes import empty_log

        k_reset, key = jax.random.split(key)
        obs, env_state = self.env.reset(k_reset, env_params)
        prefs = jnp.zeros(self.env.num_actions, jnp.float32)
        return ToyState(env_state, obs, empty_log(num_episodes), key, prefs)

    def scores(self, params, obs):
        import jax.numpy as jnp

        return jnp.broadcast_to(params["prefs"], (obs.shape[0], self.env.num_actions))

    def greedy_action(self, state, obs, env_state, key):
        import jax.numpy as jnp

        return jnp.argmax(state.prefs).astype(jnp.int32)

    def policy_params(self, state):
        return {"prefs": state.prefs}

    def with_policy(self, state, policy):
        return state._replace(prefs=policy["prefs"])

    def iterate(self, state: ToyState, env_params) -> ToyState:
        import jax
        import jax.numpy as jnp

        from gridnav.agents.episodes import record_step
        from gridnav.world.env import auto_reset, for_episode

        def one(s: ToyState, key):
            k_explore, k_uniform, k_env = jax.random.split(key, 3)
            uniform = jax.random.randint(k_uniform, (), 0, self.env.num_actions)
            explore = jax.random.uniform(k_explore) < self.config.epsilon
            action = jnp.where(explore, uniform, jnp.argmax(s.prefs)).astype(jnp.int32)
            obs, env_state, reward, term, trunc, info = self.env.step(
                k_env, s.env_state, action, for_episode(env_params, s.log.count)
            )
            prefs = s.prefs.at[action].add(self.config.lr * (reward - s.prefs[action]))
            done = term | trunc
            log = record_step(s.log, reward, info["collided"], info["reached_goal"], done)
            obs, env_state = auto_reset(self.env, k_env, env_params, obs, env_state, done)
            return ToyState(env_state, obs, log, s.key, prefs), None

        key, k_steps = jax.random.split(state.key)
        state, _ = jax.lax.scan(one, state, jax.random.split(k_steps, self.steps_per_iteration))
        return state._replace(key=key)


TOY = LearnerRecord(
    name="toy",
    label="Toy bandit",
    agent=Toy,
    config=ToyConfig,
    color="#117733",
    network="scores",
    default=False,
)


@pytest.fixture
def toy():
    registry.register(TOY)
    yield TOY
    registry.unregister("toy")


def test_the_built_in_learners_are_records_in_the_house_order():
    names = registry.learner_names()
    assert names == ("dqn", "ppo", "qlearning", "random", "dqn_safe", "ppo_safe")
    assert registry.default_methods() == (
        "dqn", "ppo", "qlearning", "random", "astar", "fewest_turns", "sensing",
    )  # fmt: skip
    assert registry.suite_methods() == ("dqn", "ppo", "qlearning", "sensing", "astar")
    assert names == registry.LEARNERS  # the earlier constant, read live
    assert [r.label for r in registry.records()] == [
        "DQN", "PPO", "Q-learning", "Random", "DQN+mask", "PPO+mask",
    ]  # fmt: skip


def test_a_record_is_checked_and_a_name_is_taken_once(toy):
    with pytest.raises(ValueError, match="name: got 'Bad name'"):
        LearnerRecord("Bad name", "x", Toy, ToyConfig, "#000000")
    with pytest.raises(ValueError, match="not a planner"):
        LearnerRecord("astar", "x", Toy, ToyConfig, "#000000")
    with pytest.raises(ValueError, match="agent: got 'nocolon'"):
        LearnerRecord("x", "x", "nocolon", ToyConfig, "#000000")
    with pytest.raises(ValueError, match="scores: got 'v'"):
        LearnerRecord("x", "x", Toy, ToyConfig, "#000000", scores="v")
    registry.register(TOY)  # the same record again: nothing changes
    with pytest.raises(ValueError, match="already a registered learner"):
        registry.register(LearnerRecord("toy", "Other", Toy, ToyConfig, "#000000"))
    with pytest.raises(ValueError, match="algo: got 'nope'.*toy"):
        registry.learner("nope")


def test_a_registered_learner_is_known_to_every_layer(toy):
    from gridnav.analysis.plots import method_color
    from gridnav.analysis.stats import method_label, order_methods
    from gridnav.cli import build_parser
    from gridnav.experiments.config import StudyConfig

    assert method_label("toy") == "Toy bandit"
    assert method_color("toy") == "#117733"
    assert order_methods(["astar", "toy", "dqn"]) == ["dqn", "toy", "astar"]
    config = StudyConfig(methods=("toy", "astar"), algos={"toy": {"lr": 0.5}})
    assert config.learners == ("toy",) and config.algos["toy"] == ToyConfig(lr=0.5)
    help_text = build_parser()._subparsers._group_actions[0].choices["train"].format_help()
    assert "--toy.lr" in help_text and "--toy.epsilon" in help_text


def test_a_toy_learner_runs_through_train_suite_sweep_and_report(toy, tmp_path):
    from conftest import run_cli

    import gridnav
    from gridnav.experiments.sweep import run_sweep

    (tmp_path / "tiny.txt").write_text(TINY)
    protocol = ("--experiments", "2", "--episodes", "3")

    # train: a run folder with the toy's episodes and policy, loaded back and acted with
    run = tmp_path / "train"
    result = run_cli(
        "train", "--algo", "toy", "--map", tmp_path / "tiny.txt", *protocol,
        "--toy.lr", "0.5", "--out", run, "--no-progress",
    )  # fmt: skip
    assert result.code == 0, result.err
    assert json.loads((run / "config.json").read_text())["algos"]["toy"] == {
        "lr": 0.5,
        "epsilon": 0.2,
    }
    loaded = gridnav.load(run)
    assert loaded.methods == ("toy",)
    policy = loaded.policy("toy", 1)
    prefs = np.asarray(policy.params["prefs"])
    assert prefs.shape == (4,) and np.any(prefs != 0)  # it learned from the rewards it saw
    assert policy.act(np.zeros(loaded.env.observation_shape, np.float32)) == int(prefs.argmax())

    # report: the toy's label in the report
    assert run_cli("report", run).code == 0
    assert "Toy bandit" in (run / "report.md").read_text()

    # suite: the toy beside A* on two maps
    suite_file = tmp_path / "suite.toml"
    suite_file.write_text(
        f'maps = ["{tmp_path / "tiny.txt"}", "paper"]\nmethods = ["toy", "astar"]\n'
        "[protocol]\nexperiments = 2\nepisodes = 3\n"
    )
    result = run_cli("suite", "--suite", suite_file, "--out", tmp_path / "suite", "--no-progress")
    assert result.code == 0, result.err
    assert "Toy bandit" in (tmp_path / "suite" / "report.md").read_text()

    # sweep: two cells of the toy's own setting
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(
        'metric = "train_collisions"\n[base]\nmap = "tiny.txt"\nmethods = ["toy"]\n'
        "[base.protocol]\nexperiments = 2\nepisodes = 3\n"
        '[axes]\n"algos.toy.lr" = [0.1, 0.9]\n'
    )
    sweep = run_sweep(sweep_file, tmp_path / "sweep", executor="local", progress=False, log=print)
    assert (sweep.done, sweep.failed) == (2, 0)
    configs = [json.loads(p.read_text()) for p in (tmp_path / "sweep").rglob("config.json")]
    assert sorted(c["algos"]["toy"]["lr"] for c in configs if c["methods"] == ["toy"]) == [
        0.1,
        0.9,
    ]
