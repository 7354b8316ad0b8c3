"""Which nodes: the search graph's nodes sorted into named groups by the module that produced them.

The int8 configuration is written in these groups ("keep the attention in
float", "smooth the feed-forward's first MatMul") rather than in node names,
which change with every exporter release; docs/int8.md says why each group
is where it is.
"""

from __future__ import annotations

import json
from collections import deque

import onnx

__all__ = ["NODE_GROUPS", "node_groups"]

NODE_GROUPS = {
    "pixels": "uint8 input Cast, BGR->RGB flip and normalisation",
    "backbone": "the backbone (and the neck BN)",
    "stem": "the backbone's first conv (reads the normalised pixels)",
    "se": "squeeze-excitation blocks (pooled 1x1 convs and their sigmoid gates)",
    "correlation": "pixel-wise correlation and its channel attention, the fusion 1x1 conv",
    "attention": "exemplar attention: average pooler, q.K^T, softmax and the kernel mixing by the attention weights",
    "depthwise": "depthwise convs (group = channels) of the backbone and the branches",
    "exemplar_dw": "the exemplar depthwise conv (E outputs per channel, weighted by the attention)",
    "dynamic_pw": "the per-sample pointwise MatMul (mixed exemplar kernel x features)",
    "feedforward": "the token mixer's feed-forward linear1/linear2",
    "feedforward_in": "the feed-forward's first MatMul (linear1, reads the LayerNorm output): the SmoothQuant targets",
    "branch_convs": "the separable conv+BN+ReLU blocks at either end of both branches",
    "heads": "the final cls / reg prediction convs",
    "pw_expand": "the backbone's pointwise expansion convs (1x1, followed by Swish: Sigmoid and Mul), SE excluded",
    "pw_project": "the backbone's pointwise projection convs (1x1, no activation, into the residual Add), SE excluded",
}


def _scopes(node: onnx.NodeProto) -> list[str]:
    for p in node.metadata_props:
        if p.key == "pkg.torch.onnx.name_scopes":
            try:
                value = json.loads(p.value.replace("'", '"'))
            except json.JSONDecodeError:
                return []
            return [str(v) for v in value]
    return []


def _classes(node: onnx.NodeProto) -> list[str]:
    for p in node.metadata_props:
        if p.key == "pkg.torch.onnx.class_hierarchy":
            try:
                return [str(v) for v in json.loads(p.value.replace("'", '"'))]
            except json.JSONDecodeError:
                return []
    return []


def node_groups(model: onnx.ModelProto) -> dict[str, list[str]]:
    """Names of the nodes of each :data:`NODE_GROUPS` group, read off the exporter's module scopes.

    The dynamo exporter records each node's module path
    (``pkg.torch.onnx.name_scopes``); graphs without it give empty groups.
    ``quant_pre_process`` keeps node names, so the names found on the exported
    graph select the same nodes in the pre-processed one.
    """
    nodes = list(model.graph.node)
    scopes = {n.name: _scopes(n) for n in nodes}
    producer = {o: n for n in nodes for o in n.output}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for n in nodes:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    groups: dict[str, set[str]] = {g: set() for g in NODE_GROUPS}

    def top(n: onnx.NodeProto) -> str:
        s = scopes[n.name]
        return s[1] if len(s) > 1 else ""

    for n in nodes:
        s, t = scopes[n.name], top(n)
        if t == "pixels":
            groups["pixels"].add(n.name)
        if t.startswith(("model.backbone_net", "model.neck")):
            groups["backbone"].add(n.name)
        if any(x.endswith((".se", ".SE")) for x in s):
            groups["se"].add(n.name)
        if t == "model.feature_fusor":
            groups["correlation"].add(n.name)
        if t in ("model.cls_pred_head", "model.reg_pred_head"):
            groups["heads"].add(n.name)
        if any(x.endswith((".linear1", ".linear2")) for x in s):
            groups["feedforward"].add(n.name)
        if n.op_type == "MatMul" and any(x.endswith(".linear1") for x in s):
            groups["feedforward_in"].add(n.name)
        if len(_classes(n)) > 1 and _classes(n)[1].endswith("SepConvBNReLU"):
            groups["branch_convs"].add(n.name)
    for name in list(groups["pixels"]):
        for o in next(n for n in nodes if n.name == name).output:
            for c in consumers.get(o, []):
                if c.op_type == "Conv":
                    groups["stem"].add(c.name)
    # Exemplar attention: back from each Softmax to the average pooler, forward to the kernel mixing.
    for sm in (n for n in nodes if n.op_type == "Softmax"):
        layer = top(sm)
        found = {sm.name}
        todo = deque([sm])
        while todo:
            n = todo.popleft()
            if n.op_type == "ReduceMean" and any(x.endswith(".average_pooler") for x in scopes[n.name]):
                continue
            for i in n.input:
                p = producer.get(i)
                if p is not None and p.name not in found and top(p) == layer:
                    found.add(p.name)
                    todo.append(p)
        todo = deque([sm])
        while todo:
            n = todo.popleft()
            for o in n.output:
                for c in consumers.get(o, []):
                    if c.name in found or top(c) != layer:
                        continue
                    found.add(c.name)
                    if c.op_type not in ("MatMul", "Mul", "Conv", "Gemm"):
                        todo.append(c)
        groups["attention"] |= found
    inits = {i.name: tuple(i.dims) for i in model.graph.initializer}
    for n in nodes:
        if n.op_type != "Conv" or n.name not in groups["backbone"] or n.name in groups["se"]:
            continue
        kernel = next((tuple(a.ints) for a in n.attribute if a.name == "kernel_shape"), None)
        kernel = kernel or inits.get(n.input[1], (0, 0, 0, 0))[2:]
        if any(a.name == "group" and a.i > 1 for a in n.attribute) or tuple(kernel) != (1, 1):
            continue
        after = {c.op_type for c in consumers.get(n.output[0], [])}
        if "Sigmoid" in after:
            groups["pw_expand"].add(n.name)
        elif "Add" in after:
            groups["pw_project"].add(n.name)
    for n in nodes:
        in_layer = "ExemplarTransformer" in "".join(_classes(n)[1:2])
        if (in_layer and n.op_type == "MatMul" and n.name not in groups["attention"]
                and n.name not in groups["feedforward"]):
            groups["dynamic_pw"].add(n.name)
        if in_layer and n.op_type == "Conv" and n.name not in groups["se"]:
            groups["exemplar_dw"].add(n.name)
        elif n.op_type == "Conv" and any(a.name == "group" and a.i > 1 for a in n.attribute):
            groups["depthwise"].add(n.name)
    return {g: sorted(v) for g, v in groups.items()}
