"""Measure the choice behind ``search.onnx``: one graph with a symbolic search side vs one graph per side.

Exports the search graph three times (symbolic S, fixed 256, fixed 288) from
one checkpoint and times them interleaved in one run, so machine noise hits
all variants alike. Usage: ``python -m ettrack.bench.spatial_choice CKPT [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from ettrack.common.util import write_atomic


def main() -> None:
    import onnxruntime as ort
    import torch
    from torch.export import Dim

    from ettrack.export.exporter import OPSET, export_search, quiet_torch_export
    from ettrack.export.graphs import CLS_OUT, REG_OUT, SEARCH_FEATURES_IN, SEARCH_IN
    from ettrack.export.rewrite import SearchGraph
    from ettrack.model import load_model
    from ettrack.runtime.session import SessionConfig

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    model = load_model(args.checkpoint)
    tmp = Path(tempfile.mkdtemp())
    paths = {"symbolic": tmp / "sym.onnx"}
    export_search(model, paths["symbolic"], "bgr")
    for size in (256, 288):
        p = tmp / f"fixed{size}.onnx"
        with quiet_torch_export(), torch.no_grad():
            torch.onnx.export(
                SearchGraph(model).eval(), (torch.zeros(2, 96, 8, 8), torch.zeros(2, size, size, 3, dtype=torch.uint8)),
                str(p), dynamo=True, opset_version=OPSET, external_data=False,
                input_names=[SEARCH_FEATURES_IN, SEARCH_IN], output_names=[CLS_OUT, REG_OUT],
                dynamic_shapes={SEARCH_FEATURES_IN: {0: Dim("N", min=1, max=4096)},
                                SEARCH_IN: {0: Dim("N", min=1, max=4096)}}, verbose=False)
        paths[f"fixed{size}"] = p
    so = SessionConfig(threads=args.threads).options()  # the runtime's settings (no spinning)
    sessions = {k: ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"]) for k, p in paths.items()}
    rng = np.random.default_rng(0)
    feats = rng.standard_normal((1, 96, 8, 8)).astype(np.float32)
    cases = [("symbolic", 256), ("fixed256", 256), ("symbolic", 288), ("fixed288", 288)]
    inputs = {s: rng.integers(0, 256, (1, s, s, 3), dtype=np.uint8) for s in (256, 288)}
    times: dict[str, list[float]] = {f"{k}@{s}": [] for k, s in cases}
    for k, s in cases:  # warm-up
        for _ in range(3):
            sessions[k].run(None, {"template_features": feats, "search": inputs[s]})
    for _ in range(args.repeats):
        for k, s in cases:
            t0 = time.perf_counter()
            sessions[k].run(None, {"template_features": feats, "search": inputs[s]})
            times[f"{k}@{s}"].append((time.perf_counter() - t0) * 1000)
    result = {k: {"median_ms": float(np.median(v)), "p90_ms": float(np.percentile(v, 90))} for k, v in times.items()}
    result["threads"] = args.threads
    print(json.dumps(result, indent=2))
    if args.json:
        write_atomic(args.json, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
