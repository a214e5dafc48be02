"""The two contracts every part of gridnav relies on: what an environment and a learner provide.

Shapes use ``f32[N, T]`` notation; a learner's methods work on ONE experiment (the runner vmaps
them over the experiment axis), and every array they take or return is a JAX array inside jit.
``typing.Protocol`` classes: nothing inherits from them; ``isinstance`` checks the method names
(``runtime_checkable``) and the tests check the signatures and behaviour.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

Array = Any  # a jax.Array (kept loose so this module imports nothing heavy)
PyTree = Any


@runtime_checkable
class Env(Protocol):
    """A pure functional grid world (gymnax style): static shapes here, data in ``params``.

    ``GridNavEnv`` and ``MultiMapEnv`` implement it. ``params`` is an ``EnvParams`` pytree (the
    map and the reward) and ``state`` an ``EnvState`` (the robot's cell ``i32[2]`` and the step
    counter ``i32[]``); the key is always the first argument and never stored.
    """

    width: int
    height: int
    connectivity: int

    @property
    def num_actions(self) -> int:
        """A: the size of the discrete action space (4 or 8)."""

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """The shape of one observation (``(12,)`` for ``local``)."""

    @property
    def observation_size(self) -> int:
        """D: the number of floats in one flattened observation."""

    def reset(self, key: Array, params: PyTree) -> tuple[Array, PyTree]:
        """``(obs f32[*observation_shape], state)`` of a new episode."""

    def step(self, key: Array, state: PyTree, action: Array, params: PyTree) -> tuple:
        """``(obs, state, reward f32[], terminated bool[], truncated bool[], info)``; ``info``
        has the same keys at every step (``collided``, ``reached_goal``, ``position``)."""


@runtime_checkable
class Learner(Protocol):
    """A learner of one experiment, as pure functions of its state (a NamedTuple pytree).

    The state holds everything the experiment needs (networks, optimiser, replay buffer, the
    env state and observation, its ``EpisodeLog`` as ``state.log``, its PRNG key), so the runner
    can vmap, scan, checkpoint and resume it without knowing what is inside.
    """

    name: str
    """The registry name (``dqn``, ``ppo``, ...)."""
    env: Env
    """The env it acts on."""
    config: Any
    """Its frozen, validated hyper-parameter dataclass."""

    @property
    def steps_per_iteration(self) -> int:
        """Env steps taken by one :meth:`iterate` (a rollout length, a train frequency)."""

    def init(self, key: Array, env_params: PyTree, num_episodes: int) -> PyTree:
        """A fresh experiment's state: initial parameters, an empty log of ``num_episodes``
        episodes, the first episode started."""

    def iterate(self, state: PyTree, env_params: PyTree) -> PyTree:
        """``steps_per_iteration`` env steps and the learning they allow; an experiment whose
        log is full is frozen (returns its state unchanged)."""

    def greedy_action(self, state: PyTree, obs: Array, env_state: PyTree, key: Array) -> Array:
        """``i32[]``: the action of the final (greedy) policy in ``obs``."""

    def policy_params(self, state: PyTree) -> PyTree:
        """The arrays a saved policy needs (``policies/<name>.npz``)."""

    def with_policy(self, state: PyTree, policy: PyTree) -> PyTree:
        """``state`` acting with a saved ``policy``: the inverse of :meth:`policy_params`."""

    def flops_per_iteration(self) -> int:
        """Floating-point operations of one :meth:`iterate` (for the FLOP bound)."""
