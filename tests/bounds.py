"""Every numeric bound of the tests this module serves, each with its derivation; one place to read them all.

The bound between two ways of running the network (PyTorch, onnxruntime,
OpenVINO fp32) is the product's own, :data:`ettrack.common.parity.FP32_BOUND`,
in the network's units (template features, cls logits, reg / stride); tests
compare backends with :mod:`ettrack.common.parity` and that bound. The rest are
the tests' own. Each holds on the kernels of AVX2-only CPUs (AMD EPYC Zen 3) and
of AVX-512/AMX Xeons: the figures quoted were measured on the 2-core Intel Xeon
(AVX-512, AMX) both uncapped and with the libraries capped to AVX2
(``ATEN_CPU_CAPABILITY=avx2``, ``ONEDNN_MAX_CPU_ISA=AVX2``,
``NPY_DISABLE_CPU_FEATURES`` of numpy's AVX-512 targets: docs/testing.md),
and the bounds are set from the derivation, not from the figures.
"""

from __future__ import annotations

import numpy as np

from ettrack.common.parity import FP32_BOUND

__all__ = ["DEMO_LAST_IOU", "DEMO_MEAN_IOU", "DEMO_MIN_IOU", "F64_CHAIN", "F64_COMPLEMENT", "F64_EPS", "F64_FEW_ULPS",
           "F64_LIBM", "FP32_BOUND", "FPS_REL", "HAND_DECIMALS_REL", "SIGMOID_20_TAIL", "TORCH_REL_BOUND",
           "UNREACHABLE_BOUND", "VOT_RECT_CENTRE_ABS", "rel_max_abs"]

# ----------------------------------------------------------------------------- float32 networks

#: Two PyTorch fp32 computations of one network output that differ only in the order of the sums: the export's
#: rewritten modules (batched exemplar attention, the pixel normalisation folded into the graph) against the faithful
#: model, a batch of 3 against three batches of 1, the model against the reference outputs of ../shared. Relative to
#: the output's own scale (``rel_max_abs``), since float noise scales with the values (reg in pixels is up to ~5 on
#: the fixture weights, ~100 on trained ones). Derivation: float32 rounds to eps/2 = 6e-8 relative; a sum of K
#: products summed in another order differs by a random walk of K roundings, ~sqrt(K) * eps/2 of the values' scale,
#: K <= 1152 here: ~2e-6 per reordered layer, and successive layers' errors add as a random walk too (the layer
#: norms keep the scale ~1), so a few e-6 of the scale at the heads. Measured at most 2.1e-6
#: of the scale: 2.0e-6 uncapped (AVX-512/AMX: reg of a batch of 3, 9.8e-6 px on values up to 4.9), 1.9e-6 with ATen
#: and oneDNN capped to AVX2 (cls, 3.9e-6 on logits up to 2.07), 2.1e-6 capped to SSE4.1; 1e-5 leaves ~5x over each.
TORCH_REL_BOUND = 1e-5

#: A parity tolerance no real pair of kernels meets, to make the export's check fail on purpose. The worst difference
#: of onnxruntime vs PyTorch is ~1e-6-1e-5 (FP32_BOUND's derivation): float32 values of scale ~1 are 1.19e-7 apart,
#: so any element the two kernels round differently differs by >= ~6e-8, five orders of magnitude above 1e-12.
UNREACHABLE_BOUND = 1e-12


def rel_max_abs(reference, candidate) -> float:
    """max |candidate - reference| / max |reference| (float64): a difference measured in the output's own scale."""
    ref = np.asarray(reference, dtype=np.float64)
    diff = np.abs(np.asarray(candidate, dtype=np.float64) - ref).max()
    scale = np.abs(ref).max()
    return float(diff / scale) if scale > 0 else float(diff)


# ----------------------------------------------------------------------------- float64 arithmetic (numpy, math)

#: float64's machine epsilon, 2.22e-16: the spacing of float64 numbers in [1, 2).
F64_EPS = float(np.finfo(np.float64).eps)

#: A float64 result of a few (<= 4) correctly rounded operations (+ - * / sqrt), or of one of numpy's vectorised
#: transcendental functions (cos, exp), against the same formula written another way: each operation rounds to within
#: half an ulp, and numpy's SIMD exp/cos (AVX-512 and AVX2 code paths alike) are within 1-4 ulp. 4.5 eps bounds that
#: sum on either path.
F64_FEW_ULPS = 1e-15

#: ``sigmoid(x) + sigmoid(-x) == 1`` in float64, absolute: one term is in [0.5, 1] (half-ulp rounding 5.6e-17), the
#: other in [0, 0.5] (<= 2.8e-17), their sum rounds once more near 1 (<= 1.1e-16): <= 1.9e-16 in all.
F64_COMPLEMENT = 2e-16

#: A chain of 10-20 float64 operations (sqrt, divisions, exp: the size penalty) against the same chain in Python's
#: scalar ``math`` (correctly rounded or within 1 ulp): each step adds at most ~1 ulp relative, so <= ~20 eps = 4.4e-15
#: in the worst case; 1e-14 (45 eps) leaves 2x for numpy's SIMD exp/sqrt being up to 4 ulp.
F64_CHAIN = 1e-14

#: ``sigmoid(-700) == exp(-700)`` to relative 1e-13: sigmoid computes 1 / (1 + exp(700)) (exp(700) = 1.0e304, within
#: 4 ulp in numpy's SIMD exp, then one division), math.exp(-700) within 1 ulp: ~6 ulp, 1.3e-15 relative. 1e-13 is what
#: the test asks of the tail (that it keeps its relative accuracy instead of rounding to 0), with room for a libm that
#: loses a few bits near the overflow threshold.
F64_LIBM = 1e-13

#: The score of a peak of logit 20 times an unpenalised window is sigmoid(20) = 1 - 2.06e-9: "1 up to the logistic's
#: tail", 1e-8 being 5x that tail.
SIGMOID_20_TAIL = 1e-8

# ----------------------------------------------------------------------------- values written or computed by hand

#: A product worked out by hand to 4 decimals (10031.0046): rounding to 4 decimals is <= 5e-5 absolute, 5e-9 relative;
#: its factors were taken from 2-decimal vertices, whose rounding moves the product by up to ~1e-8 relative. 1e-7.
HAND_DECIMALS_REL = 1e-7

#: ../shared's vot_bag: groundtruth_rect.txt is the polygon's min/max rectangle written with 2 decimals, so its centre
#: rx + rw/2 is within 0.005 + 0.0025 = 0.0075 of the exact rectangle's; the pysot box's centre is the mean of the
#: polygon's 2-decimal vertices. 0.011 covers both roundings; measured 0.0025.
VOT_RECT_CENTRE_ABS = 0.011

#: A video's frame rate read back: the containers store it as a ratio of integers (AVI dwRate/dwScale, MP4 a
#: timescale); OpenCV writes 12 fps as 12/1 and reads exactly 12.0 (opencv 4.x here). 1e-6 admits only the float
#: rounding of such a ratio, never another rate (12.5 would be 4e-2 off).
FPS_REL = 1e-6


# ----------------------------------------------------------------------------- tracking the demo clip


#: IoU floors of the shipped demo weights tracking the bundled clip (60 frames) against its ground truth: mean,
#: least and last frame. Measured 0.79 / 0.61 / 0.94 on a 2-vCPU AMD EPYC (AVX2, onnxruntime 1.32) and 0.791 / 0.612 /
#: 0.935 on the Intel Xeon (AVX-512/AMX; the same with numpy capped to AVX2: onnxruntime cannot be capped,
#: docs/testing.md). The floors sit 0.09-0.14 below: fp32 kernels on
#: any CPU move a box by ~FP32_BOUND * stride = 1.6e-3 px per frame, which changes the IoU by ~1e-4 on a 40-px target
#: and cannot add up to 0.1 over 60 frames unless the tracker loses the target, which is what the floors catch (a
#: tracker that drifts off scores < 0.3 on the last frames).
DEMO_MEAN_IOU, DEMO_MIN_IOU, DEMO_LAST_IOU = 0.7, 0.5, 0.8
