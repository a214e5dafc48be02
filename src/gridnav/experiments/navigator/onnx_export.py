"""A navigator policy as ONNX: ``gridnav navigator export --policy P --out FILE.onnx``.

Input ``observation`` f32[N, D] (built exactly as :meth:`gridnav.world.navworld.NavWorld.observe`
builds it: the 4 x S x S window flattened channel-major, then the goal offset, heading and
subgoal); outputs ``logits`` f32[N, 4] (the greedy action is their argmax, in Action order),
``value`` f32[N] and ``allowed_logits`` f32[N, 4]: the logits with every move into a cell the
observation shows blocked set to -1e9, as :func:`gridnav.agents.navigator_act.allowed_logits`
gives them. Their argmax is the ``masked`` act rule's move; the default rule, ``revisit``, draws
from their softmax instead on a cell the robot has stood on before (the runtime keeps that
memory). The policy file's header travels in the model's metadata.
"""

from __future__ import annotations

import json

import numpy as np

OPSET = 17


def _weights(p: dict, side: int, d: int, neighbours) -> list:
    """The initializers: the network's weights (conv kernels HWIO -> OIHW) and the constant
    shapes and slice bounds the graph uses."""
    from onnx import numpy_helper

    n_image = 4 * side * side

    def const(name, array):
        return numpy_helper.from_array(np.asarray(array), name)

    weights = [
        const("conv1.w", p["conv1"]["w"].transpose(3, 2, 0, 1)),  # HWIO -> OIHW
        const("conv1.b", p["conv1"]["b"]),
        const("conv2.w", p["conv2"]["w"].transpose(3, 2, 0, 1)),
        const("conv2.b", p["conv2"]["b"]),
        const("dense.w", p["dense"]["w"]),
        const("dense.b", p["dense"]["b"]),
        const("policy.w", p["policy"]["w"]),
        const("policy.b", p["policy"]["b"]),
        const("value.w", p["value"]["w"]),
        const("value.b", p["value"]["b"]),
        const("axis1", np.array([1], np.int64)),
        const("img.start", np.array([0], np.int64)),
        const("img.end", np.array([n_image], np.int64)),
        const("extra.end", np.array([d], np.int64)),
        const("img.shape", np.array([-1, 4, side, side], np.int64)),
        const("flat.shape", np.array([0, -1], np.int64)),
        const("value.shape", np.array([-1], np.int64)),
        const("neighbours", np.asarray(neighbours, np.int64)),
        const("half", np.array(0.5, np.float32)),
        const("masked", np.array(-1e9, np.float32)),
    ]
    return weights


def _nodes() -> list:
    """The graph: split the observation into the 4-channel window and the extras, two 3x3
    convolutions, the dense layer and the two heads (as :mod:`gridnav.agents.navigator_net`)."""
    from onnx import helper

    node = helper.make_node
    return [
        node("Slice", ["observation", "img.start", "img.end", "axis1"], ["img.flat"]),
        node("Slice", ["observation", "img.end", "extra.end", "axis1"], ["extras"]),
        node("Reshape", ["img.flat", "img.shape"], ["img"]),
        node(
            "Conv",
            ["img", "conv1.w", "conv1.b"],
            ["c1"],
            kernel_shape=[3, 3],
            pads=[1, 1, 1, 1],
            strides=[1, 1],
        ),
        node("Relu", ["c1"], ["r1"]),
        # SAME padding at stride 2 on an odd side pads one cell on each side.
        node(
            "Conv",
            ["r1", "conv2.w", "conv2.b"],
            ["c2"],
            kernel_shape=[3, 3],
            pads=[1, 1, 1, 1],
            strides=[2, 2],
        ),
        node("Relu", ["c2"], ["r2"]),
        node("Transpose", ["r2"], ["r2.nhwc"], perm=[0, 2, 3, 1]),  # JAX flattens H, W, C
        node("Reshape", ["r2.nhwc", "flat.shape"], ["features"]),
        node("Concat", ["features", "extras"], ["joined"], axis=1),
        node("MatMul", ["joined", "dense.w"], ["h.mm"]),
        node("Add", ["h.mm", "dense.b"], ["h.pre"]),
        node("Relu", ["h.pre"], ["h"]),
        node("MatMul", ["h", "policy.w"], ["logits.mm"]),
        node("Add", ["logits.mm", "policy.b"], ["logits"]),
        node("MatMul", ["h", "value.w"], ["value.mm"]),
        node("Add", ["value.mm", "value.b"], ["value.col"]),
        node("Reshape", ["value.col", "value.shape"], ["value"]),
        # The obstacle channel at the four neighbours: those moves are masked, unless all are.
        node("Gather", ["observation", "neighbours"], ["ahead"], axis=1),
        node("Greater", ["ahead", "half"], ["blocked"]),
        node("Cast", ["blocked"], ["blocked.f"], to=1),
        node("ReduceMin", ["blocked.f"], ["all.f"], axes=[1], keepdims=1),
        node("Greater", ["all.f", "half"], ["all"]),
        node("Where", ["blocked", "masked", "logits"], ["logits.masked"]),
        node("Where", ["all", "logits", "logits.masked"], ["allowed_logits"]),
    ]


def onnx_bytes(policy) -> bytes:
    """The serialized ONNX model of ``policy`` (a loaded NavigatorPolicy)."""
    try:
        import onnx
        from onnx import TensorProto, helper
    except ModuleNotFoundError:
        raise ValueError("format: onnx needs the onnx package (gridnav's export extra)") from None
    p = {
        k: {part: np.asarray(v, np.float32) for part, v in layer.items()}
        for k, layer in policy.params.items()
    }
    side = 2 * policy.spec["radius"] + 1
    d = policy.spec["observation_size"]

    from gridnav.agents.navigator_act import neighbour_indices

    weights = _weights(p, side, d, neighbour_indices(policy.spec["radius"]))
    nodes = _nodes()
    graph = helper.make_graph(
        nodes,
        "gridnav_navigator",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["N", d])],
        [
            helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["N", 4]),
            helper.make_tensor_value_info("value", TensorProto.FLOAT, ["N"]),
            helper.make_tensor_value_info("allowed_logits", TensorProto.FLOAT, ["N", 4]),
        ],
        weights,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="gridnav"
    )
    model.ir_version = 8
    entry = model.metadata_props.add()
    entry.key, entry.value = "gridnav_navigator", json.dumps(policy.header, sort_keys=True)
    onnx.checker.check_model(model)
    return model.SerializeToString()
