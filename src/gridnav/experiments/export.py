"""Policies out of Python: ``gridnav export RUN_DIR --method dqn|ppo --format onnx|npz``.

The file maps a batch of flattened observations ``f32[N, D]`` to action scores ``f32[N, A]``
(Q values for DQN, logits for PPO); the greedy action is their argmax. A robot stack runs it
with any ONNX runtime (C++, ROS nodes) or reads the ``npz`` layers with a NumPy-compatible
loader. The observation must be built as the world builds it (see ``observation_layout`` in the
file's metadata: for ``local``, position / (W-1, H-1), goal offset / (W-1, H-1), then the eight
neighbours' occupancy clockwise from north). A safe run's shield (masking moves into known
obstacles) is not part of the network; the metadata says when the run used one.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from gridnav import __version__, runfolder

FORMATS = ("onnx", "npz")
OPSET = 17
_LAYER = re.compile(r"^\['(\w+)'\]\[(\d+)\]\['([wb])'\]$")


def exportable() -> tuple[str, ...]:
    """The learners whose policy is an MLP this module writes (their records say so)."""
    from gridnav.agents.registry import records

    return tuple(r.name for r in records() if r.exportable)


def layers(policy) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """``{head: [(w, b), ...]}`` of an MLP policy (``q``; ``trunk``/``value``/``advantage``
    for a dueling DQN; ``actor`` for PPO), from the saved leaf paths."""
    heads: dict[str, dict[int, dict[str, np.ndarray]]] = {}
    for name, array in policy.arrays.items():
        m = _LAYER.match(name)
        if m is None:
            raise ValueError(f"policy: leaf {name} is not an MLP layer; cannot export it")
        head, index, part = m.group(1), int(m.group(2)), m.group(3)
        heads.setdefault(head, {}).setdefault(index, {})[part] = np.asarray(array, np.float32)
    return {
        head: [(by_index[i]["w"], by_index[i]["b"]) for i in sorted(by_index)]
        for head, by_index in heads.items()
    }


def metadata(policy) -> dict:
    """What a consumer needs besides the weights: the observation and action layout."""
    from gridnav.world.actions import Action

    env, run = policy.run.env, policy.run
    layout = {
        "local": "x/(W-1), y/(H-1), (goal_x-x)/(W-1), (goal_y-y)/(H-1), occupancy of "
        "the 8 neighbours N, NE, E, SE, S, SW, W, NW (1 = blocked or off the grid)"
        + (", then the one-hot last move" if env.heading else ""),
        "onehot": "one-hot of the cell index y*W + x",
        "grid": "3 x H x W planes (obstacles, robot, goal), flattened row-major",
    }[env.observation]
    return {
        "gridnav_version": __version__,
        "run": run.path.name,
        "method": policy.method,
        "experiment": policy.experiment,
        "scores": "Q values" if policy.kind == "q" else "logits",
        "observation": env.observation,
        "observation_size": env.observation_size,
        "observation_layout": layout,
        "actions": [a.name for a in list(Action)[: env.num_actions]],
        "map": {"width": env.width, "height": env.height, "connectivity": env.connectivity},
        "safe_shield_not_included": bool(getattr(run.config.algos[policy.method], "safe", False)),
    }


def _mlp_nodes(helper, prefix: str, x: str, params, weights: list, nodes: list) -> str:
    """Append MatMul/Add(/Relu) nodes of one MLP head to ``nodes``; returns the output name."""
    from onnx import numpy_helper

    for i, (w, b) in enumerate(params):
        wn, bn = f"{prefix}.{i}.w", f"{prefix}.{i}.b"
        weights += [numpy_helper.from_array(w, wn), numpy_helper.from_array(b, bn)]
        nodes.append(helper.make_node("MatMul", [x, wn], [f"{prefix}.{i}.mm"]))
        nodes.append(helper.make_node("Add", [f"{prefix}.{i}.mm", bn], [f"{prefix}.{i}.out"]))
        x = f"{prefix}.{i}.out"
        if i < len(params) - 1:
            nodes.append(helper.make_node("Relu", [x], [f"{prefix}.{i}.relu"]))
            x = f"{prefix}.{i}.relu"
    return x


def onnx_bytes(policy) -> bytes:
    """The policy as a serialized ONNX model (input ``observation`` f32[N, D], output
    ``scores`` f32[N, A])."""
    try:
        import onnx
        from onnx import TensorProto, helper
    except ModuleNotFoundError:
        raise ValueError(
            "format: onnx needs the onnx package (gridnav's export extra); or use --format npz"
        ) from None
    heads = layers(policy)
    weights, nodes = [], []
    if "q" in heads:
        out = _mlp_nodes(helper, "q", "observation", heads["q"], weights, nodes)
    elif "trunk" in heads:  # dueling: Q = V + A - mean(A), on a shared ReLU trunk
        h = _mlp_nodes(helper, "trunk", "observation", heads["trunk"], weights, nodes)
        nodes.append(helper.make_node("Relu", [h], ["trunk.relu"]))
        v = _mlp_nodes(helper, "value", "trunk.relu", heads["value"], weights, nodes)
        a = _mlp_nodes(helper, "advantage", "trunk.relu", heads["advantage"], weights, nodes)
        nodes.append(helper.make_node("ReduceMean", [a], ["adv.mean"], axes=[-1], keepdims=1))
        nodes.append(helper.make_node("Sub", [a, "adv.mean"], ["adv.centred"]))
        nodes.append(helper.make_node("Add", [v, "adv.centred"], ["q.dueling"]))
        out = "q.dueling"
    elif "actor" in heads:
        out = _mlp_nodes(helper, "actor", "observation", heads["actor"], weights, nodes)
    else:
        raise ValueError(f"policy: no exportable head in {sorted(heads)}")
    nodes.append(helper.make_node("Identity", [out], ["scores"]))
    d, a = policy.run.env.observation_size, policy.num_actions
    graph = helper.make_graph(
        nodes,
        f"gridnav_{policy.method}",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["N", d])],
        [helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["N", a])],
        initializer=weights,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="gridnav"
    )
    model.ir_version = 8  # readable by runtimes from 2021 on
    for key, value in metadata(policy).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value) if not isinstance(value, str) else value
    onnx.checker.check_model(model)
    return model.SerializeToString()


def npz_arrays(policy) -> dict[str, np.ndarray]:
    """Layers as ``<head>.<i>.w`` / ``<head>.<i>.b`` plus ``metadata`` (a JSON string)."""
    arrays = {}
    for head, params in layers(policy).items():
        if head == "critic":
            continue  # the value function is not needed to act
        for i, (w, b) in enumerate(params):
            arrays[f"{head}.{i}.w"], arrays[f"{head}.{i}.b"] = w, b
    arrays["metadata"] = np.array(json.dumps(metadata(policy), sort_keys=True))
    return arrays


def export_policy(run_dir, method: str, experiment: int = 0, fmt: str = "onnx", out=None) -> Path:
    """Write the policy file; returns its path (default ``RUN_DIR/export/<method>-<i>.<fmt>``)."""
    from gridnav.experiments.policies import Run
    from gridnav.validation import choice

    choice("format", fmt, FORMATS)
    choice("method", method, exportable())
    policy = Run(run_dir).policy(method, experiment)
    target = Path(out) if out is not None else policy.run.path / "export"
    if out is None or target.is_dir():
        target = target / f"{method}-{experiment}.{fmt}"
    if not target.parent.is_dir():
        if out is not None:
            raise ValueError(f"out: {target.parent} is not a folder")
        target.parent.mkdir()
    if fmt == "onnx":
        data = onnx_bytes(policy)
        return runfolder.atomic_write(target, lambda f: f.write(data))
    return runfolder.write_npz(target, npz_arrays(policy))
