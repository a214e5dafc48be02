"""Checkpoints are matched leaf by leaf path, never by position."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

from gridnav.experiments.checkpoint import leaf_path, load_state, save_state


class Nets(NamedTuple):
    params: dict
    target: dict


class Swapped(NamedTuple):  # the same two fields, declared in the other order
    target: dict
    params: dict


class Renamed(NamedTuple):
    params: dict
    frozen: dict


def _nets():
    return Nets({"w": jnp.ones((2, 3))}, {"w": jnp.full((2, 3), 7.0)})


def test_fields_declared_in_another_order_are_restored_by_name(tmp_path):
    path = tmp_path / "c.npz"
    save_state(path, _nets(), 4)
    like = Swapped({"w": jnp.zeros((2, 3))}, {"w": jnp.zeros((2, 3))})
    state, iterations = load_state(path, like)
    assert iterations == 4
    np.testing.assert_array_equal(state.params["w"], np.ones((2, 3)))  # not the target's 7s
    np.testing.assert_array_equal(state.target["w"], np.full((2, 3), 7.0))


def test_a_renamed_field_is_refused_naming_the_missing_leaf(tmp_path):
    path = tmp_path / "c.npz"
    save_state(path, _nets(), 1)
    like = Renamed({"w": jnp.zeros((2, 3))}, {"w": jnp.zeros((2, 3))})
    with pytest.raises(ValueError, match=r"c\.npz lacks leaf frozen/w"):
        load_state(path, like)


def test_an_extra_or_reshaped_leaf_is_refused_naming_it(tmp_path):
    path = tmp_path / "c.npz"
    save_state(path, _nets(), 1)
    with pytest.raises(ValueError, match=r"holds leaf target/w, which this run's state has not"):
        load_state(path, Nets({"w": jnp.zeros((2, 3))}, {}))
    with pytest.raises(
        ValueError, match=r"leaf params/w has shape \(2, 3\) float32, this run needs"
    ):
        load_state(path, Nets({"w": jnp.zeros((3, 2))}, {"w": jnp.zeros((2, 3))}))


def test_a_real_dqn_state_has_distinct_paths_for_its_two_networks():
    import jax

    from gridnav.agents.dqn import DQN, DQNConfig
    from gridnav.world.env import GridNavEnv
    from gridnav.world.maps import paper_map

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    state = DQN(env, DQNConfig()).init(jax.random.key(0), env.make_params(grid_map), 3)
    paths = [leaf_path(k) for k, _ in jax.tree_util.tree_flatten_with_path(state)[0]]
    assert len(set(paths)) == len(paths)
    assert "params/q/0/w" in paths and "target/q/0/w" in paths
