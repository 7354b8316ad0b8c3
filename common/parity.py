"""The one comparison of two ways of running the network (PyTorch, onnxruntime, OpenVINO, int8), and its bound.

Every parity figure in ettrack (the export's check, the OpenVINO backend's
verification, the int8 checks, the bench, the tests) is computed here, in the
network's own units: the template features, the cls logits, and the box head's
conv output, which is ``reg / stride`` (the head multiplies that output by the
stride, 16, to give search-crop pixels). Reg is still reported in pixels.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = ["FP32_BOUND", "case_figures", "max_abs", "summarise", "units", "worst"]

#: fp32 against fp32 (PyTorch vs onnxruntime vs OpenVINO fp32, any x86 CPU), in the network's units.
#: Derivation: float32 rounds to eps = 1.19e-7 relative. Two kernels that sum the same K products in a
#: different order (MLAS vs oneDNN, AVX2 vs AVX-512 block sizes, fused vs unfused) differ per layer by about
#: sqrt(K) * eps of the values' scale: K <= 1152 here (3x3x128 convs, 96-192 wide MatMuls), so ~4e-6 relative
#: per layer, ~1e-5 after the ~10 layers whose errors add up to the heads (layer norms keep the scale ~1).
#: The values are O(1)-O(10) (trained demo weights: cls logits up to ~7, reg conv output up to ~7, features up
#: to ~10), so 1e-4 absolute is the bound with a margin of about 3-10x over what was measured: 9e-6 on an Intel
#: Xeon (AVX-512/AMX), 1.3e-5 (reg 2.1e-4 px / 16) on an AMD EPYC Zen 3 (AVX2). Reg in pixels is up to ~100,
#: where 1e-4 px would be float32's own relative precision (~1e-6 * 100): that is why reg is divided by the stride.
FP32_BOUND = 1e-4


def max_abs(a: Any, b: Any) -> float:
    """Largest absolute difference of two arrays, computed in float64."""
    return float(np.max(np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))))


def case_figures(reference: Mapping[str, Any], candidate: Mapping[str, Any], **labels: Any) -> dict[str, Any]:
    """One case's figures: ``<name>_max_abs`` for every output both give (``template_features``, ``cls``, ``reg``).

    ``labels`` (``batch=``, ``search_size=``) are stored with the figures.
    """
    out: dict[str, Any] = dict(labels)
    for name in ("template_features", "cls", "reg"):
        if name in reference and name in candidate:
            out[f"{name}_max_abs"] = max_abs(reference[name], candidate[name])
    return out


def worst(cases: Iterable[Mapping[str, Any]], stride: float) -> float:
    """The largest figure over ``cases`` in the network's units (reg divided by ``stride``)."""
    figures = [0.0]
    for c in cases:
        figures += [c[k] / stride if k == "reg_max_abs" else c[k]
                    for k in ("template_features_max_abs", "cls_max_abs", "reg_max_abs") if k in c]
    return float(max(figures))


def units(stride: float) -> str:
    """How ``max_abs`` is measured (recorded beside every figure, in the manifest too)."""
    return f"template features, cls logits, reg / {stride:g} (reg_max_abs in search px)"


def summarise(cases: list[dict[str, Any]], stride: float, bound: float | None = None) -> dict[str, Any]:
    """``max_abs`` (network units), ``units`` and the ``cases``; with ``bound`` also ``tolerance`` and ``passed``."""
    w = worst(cases, stride)
    out: dict[str, Any] = {"max_abs": w, "units": units(stride), "cases": cases}
    if bound is not None:
        out.update(tolerance=bound, passed=w <= bound)
    return out
