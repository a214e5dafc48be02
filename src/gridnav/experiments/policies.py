"""Trained policies of a saved run, to load and act with: ``gridnav.load(RUN_DIR)``.

    run = gridnav.load("runs/paper")
    policy = run.policy("dqn", experiment=0)
    action = policy.act(obs)           # obs: the env's observation (GridNavGymEnv, gymnax, core)
    scores = policy.scores(obs)        # Q values (DQN, Q-learning) or logits (PPO)

A run folder keeps every learner's final parameters for every experiment in
``policies/<learner>.npz`` (plain arrays, loaded with ``allow_pickle=False``); the world the
policy was trained in is rebuilt from ``config.json`` and ``map.txt``. ``act`` is the same
greedy action the run's evaluation took (``greedy_action`` of the learner, including the
shield of a safe run).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridnav.agents.registry import learner
from gridnav.experiments.config import StudyConfig


class Run:
    """A saved run folder: its config, map, world and the learners that saved a policy."""

    def __init__(self, run_dir):
        from gridnav.world.env import GridNavEnv
        from gridnav.world.mapfiles import read_ascii

        self.path = Path(run_dir)
        if not self.path.is_dir():
            raise ValueError(f"run_dir: {self.path} is not a folder; allowed a gridnav run folder")
        cfg = self.path / "config.json"
        try:
            self.config = StudyConfig.from_dict(json.loads(cfg.read_text()))
        except FileNotFoundError:
            raise ValueError(f"run_dir: {cfg} is missing; allowed a gridnav run folder") from None
        except (OSError, ValueError, json.JSONDecodeError) as e:
            raise ValueError(f"run_dir: {cfg} is not a valid gridnav config ({e})") from None
        try:
            self.grid_map = read_ascii(self.path / "map.txt", self.config.connectivity)
        except FileNotFoundError:
            raise ValueError(f"run_dir: {self.path / 'map.txt'} is missing") from None
        self.env = GridNavEnv.for_world(self.grid_map, self.config.world, self.config.observation)

    @property
    def methods(self) -> tuple[str, ...]:
        """The learners of the run that saved a trained policy (the random policy has none)."""
        return tuple(
            m
            for m in self.config.learners
            if learner(m).scores and (self.path / "policies" / f"{m}.npz").is_file()
        )

    @property
    def experiments(self) -> int:
        return self.config.protocol.experiments

    def env_params(self):
        """The core's params of the run's world (map and reward)."""
        return self.env.make_params(self.grid_map, self.config.world)

    def policy(self, method: str, experiment: int = 0) -> Policy:
        """The trained policy of ``method`` in experiment ``experiment``."""
        methods = self.methods
        if method not in methods:
            allowed = ", ".join(methods) if methods else "none: the run saved no policy"
            raise ValueError(f"method: got {method!r}, allowed one of {allowed} (in {self.path})")
        n = self.experiments
        if isinstance(experiment, bool) or not isinstance(experiment, int | np.integer):
            raise ValueError(f"experiment: got {experiment!r}, allowed an integer in [0, {n - 1}]")
        if not 0 <= experiment < n:
            raise ValueError(f"experiment: got {experiment}, allowed an integer in [0, {n - 1}]")
        return Policy(self, method, int(experiment), self._arrays(method, int(experiment)))

    def _arrays(self, method: str, experiment: int) -> dict[str, np.ndarray]:
        path = self.path / "policies" / f"{method}.npz"
        try:
            with np.load(path, allow_pickle=False) as data:
                return {k: np.asarray(data[k][experiment]) for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError, IndexError) as e:
            raise ValueError(f"policy: {path} cannot be read ({e})") from None


@dataclass
class Policy:
    """One experiment's trained policy: greedy actions and action scores from observations."""

    run: Run
    method: str
    experiment: int
    arrays: dict[str, np.ndarray]
    """``{leaf path: array}`` as saved (``"['q'][0]['w']"``), this experiment's slice."""

    def __post_init__(self):
        import jax

        from gridnav.agents.registry import learner_classes

        cls, _ = learner_classes(self.method)
        self.record = learner(self.method)
        self.learner = cls(self.run.env, self.run.config.algos[self.method])
        env_params = self.run.env_params()
        # the saved tree's structure, traced (eval_shape) rather than computed: no buffers built
        like = jax.eval_shape(
            lambda key: self.learner.policy_params(self.learner.init(key, env_params, 1)),
            jax.random.key(0),
        )
        leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
        names = [jax.tree_util.keystr(k) for k, _ in leaves]
        if sorted(names) != sorted(self.arrays):
            raise ValueError(
                f"policy: {self.method}.npz holds {sorted(self.arrays)[:3]}..., the run's config "
                f"needs {names[:3]}... (saved by another version?)"
            )
        self.params = jax.tree.unflatten(treedef, [self.arrays[n] for n in names])
        self._obstacles = env_params.obstacles
        if self.record.network is not None:
            self._network = jax.jit(getattr(self.learner, self.record.network))

    @property
    def kind(self) -> str:
        """``"q"`` (scores are Q values: DQN, Q-learning) or ``"logits"`` (PPO)."""
        return self.record.scores

    @property
    def num_actions(self) -> int:
        return self.run.env.num_actions

    def _batch(self, obs) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        shape = self.run.env.observation_shape
        if obs.shape[obs.ndim - len(shape) :] != shape:
            raise ValueError(
                f"obs: got shape {obs.shape}, allowed {shape} or a batch of them (..., "
                + ", ".join(map(str, shape))
                + ")"
            )
        return obs.reshape(-1, *shape)

    def scores(self, obs) -> np.ndarray:
        """f32[..., A]: the action scores of ``obs`` (one observation or a batch)."""
        import jax
        import jax.numpy as jnp

        batch = self._batch(obs)
        lead = np.asarray(obs).shape[: np.asarray(obs).ndim - len(self.run.env.observation_shape)]
        if self.record.network is not None:
            out = self._network(self.params, jnp.asarray(batch.reshape(len(batch), -1)))
        else:  # a tabular policy: the robot's cell indexes its table
            cells = [y * self.run.env.width + x for x, y in map(self.cell_of, batch)]
            out = self.params["table"][np.asarray(cells, np.int64)]
        return np.asarray(jax.device_get(out), np.float32).reshape(*lead, self.num_actions)

    def act(self, obs):
        """The greedy action of ``obs`` (an int; an int array for a batch), as the run's
        evaluation chose it: argmax of the scores, over the shield's allowed moves in a safe
        run."""
        import jax
        import jax.numpy as jnp

        scores = self.scores(obs)
        config = self.run.config.algos[self.method]
        if getattr(config, "safe", False):
            from gridnav.world.masks import allowed_at

            cells = jnp.asarray([self.cell_of(o) for o in self._batch(obs)], jnp.int32)
            allowed = jax.vmap(lambda c: allowed_at(self.run.env, c, self._obstacles))(cells)
            scores = np.where(np.asarray(allowed).reshape(scores.shape), scores, -np.inf)
        actions = np.argmax(scores, axis=-1)
        return int(actions) if actions.ndim == 0 else actions

    def cell_of(self, obs) -> tuple[int, int]:
        """The robot's cell ``(x, y)`` read back from one observation."""
        env = self.run.env
        obs = np.asarray(obs, np.float32).reshape(env.observation_shape)
        if env.observation == "local":
            x, y = np.rint(obs[:2] * [env.width - 1, env.height - 1]).astype(int)
            return int(x), int(y)
        if env.observation == "onehot":
            i = int(np.argmax(obs))
            return i % env.width, i // env.width
        y, x = np.unravel_index(int(np.argmax(obs[1])), obs[1].shape)
        return int(x), int(y)
