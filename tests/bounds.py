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

__all__ = ["AARCH64_BOX_PX", "INT8_AARCH64_BOUND", "BF16_MAX_ABS", "DECIMALS_6_ABS", "DECIMALS_8_ABS", "DEMO_LAST_IOU", "DEMO_MEAN_IOU", "DEMO_MIN_IOU",
           "DEMO_PEAK_IOU_MIN", "DEMO_SIZE_BIAS_LOG_MAX", "DEMO_SIZE_SLOPE_MIN", "DEMO_SUCCESS50_MIN",
           "F32_FEW_ULPS", "F64_CHAIN", "F64_COMPLEMENT", "F64_EPS", "F64_FEW_ULPS", "F64_LIBM", "F64_SUM_REL",
           "FP16_FILE_RATIO_MAX", "FP16_WEIGHTS_REL", "FP32_BOUND", "FP32_IOU_MIN", "FPS_REL", "HAND_DECIMALS_REL",
           "IOU_SELF_ABS", "MULTI_BOX_PX", "REF_TRACK_IOU_MIN", "RESULT_4_DECIMALS_ABS", "RESUME_WEIGHTS_ABS",
           "SIGMOID_20_TAIL", "TOOLS_TRACK_ABS", "TORCH_REL_BOUND", "UNREACHABLE_BOUND", "VOT_BAG_AREA_REL", "VOT_RECT_CENTRE_ABS",
           "VOT_RECT_SIDE_ABS", "rel_max_abs"]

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

#: A float32 result of a few (<= 8) operations (PyTorch's elementwise log1p / exp / mean, Sleef's AVX2 and AVX-512
#: code paths alike, each within 1 ulp) against the same value reached another way, relative: each operation rounds to
#: within eps32/2 = 6e-8 of its value (1 ulp = 1.2e-7 for the transcendental ones), <= 8 of them: <= 1e-6 (measured 0.0
#: for weighted_bce of logits +-20, positives wrong vs negatives wrong).
F32_FEW_ULPS = 1e-6

#: OpenVINO bf16 against onnxruntime fp32, in the network's units: reported, not held. bf16 keeps 8 bits of mantissa
#: (2^-8 = 3.9e-3 relative per rounding), and the roundings of ~20 layers add as a random walk: ~2e-2 of the outputs'
#: scale, O(1)-O(10) (template features, cls logits, reg / stride). 0.5 is far over FP32_BOUND (the figures are bf16's,
#: not fp32's under another label) and far under the values (a broken graph, e.g. a layer in the wrong precision, gives
#: differences of the values' own size).
BF16_MAX_ABS = 0.5

#: A checkpoint stored in float16 (the shipped demo weights) against its float32 source, outputs relative to their
#: scale (cls logits absolute, their scale is ~1; reg / max(|reg|, 1)). float16 rounds each weight to 2^-11 = 4.9e-4
#: relative (uniform within +-2.4e-4, rms 1.4e-4); a layer's output, a sum of K products each rounded independently,
#: moves by ~1.4e-4 of its scale whatever K (the errors add as a random walk like the products), ~20 layers add as a
#: random walk again: ~6e-4 of the scale rms, the max over 2 pairs' ~4000 outputs ~5 sigma: ~4e-3. 2e-2 leaves 5x for the attention's
#: softmax, which multiplies relative errors by its logits' size; float16 itself is the same on every CPU (a storage
#: format, rounded by the same conversion), only the float32 kernels after it differ, by ~1e-6 (TORCH_REL_BOUND).
#: Measured on the Xeon (seeded random-init model, 2 pairs): reg 2.5e-3, cls 1.5e-5.
FP16_WEIGHTS_REL = 2e-2

#: The float16 checkpoint's file against the float32 one's: every floating tensor takes half the bytes (0.5); what is
#: not halved (the zip and pickle structure, the key names, the note: tens of KB on a ~35 MB file, < 1%) stays under
#: 0.05 (measured 0.503). A ratio over 0.55 means a tensor was stored in float32.
FP16_FILE_RATIO_MAX = 0.55

#: A training run stopped and resumed against the uninterrupted run, max |weight difference|. The resume restores the
#: weights, the SGD momentum and the data RNG exactly (torch.save is bitwise): the same float32 operations on the same
#: batches, so the weights are bitwise equal on one machine (measured 0.0). What could differ is a kernel's summation
#: order between the two processes: a gradient moves by ~TORCH_REL_BOUND of its scale, a weight by lr (<= 0.01) x the
#: clipped gradient (norm <= 10) x 1e-5 x 3 steps / (1 - momentum 0.9) <= 3e-5 only if one element held the whole norm,
#: and by ~1e-7 (float32's rounding of weights of size ~1) in practice. Replaying the wrong batch or losing the momentum
#: moves the weights by ~lr x gradient, >= 1e-4 somewhere among the weights: 1e-5 is kept between the two (tightening
#: it to ~1e-7 would catch nothing more and would hold the kernels' order, which is not the resume's to keep).
RESUME_WEIGHTS_ABS = 1e-5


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
#: tail", 1e-8 being 5x that tail. Likewise the BCE of logits +-20 on the right side: log1p(exp(-20)) = 2.06e-9 per
#: element (measured 1.03e-9 for train.targets.weighted_bce's weighted mean: float32 represents it to 6e-8 relative).
SIGMOID_20_TAIL = 1e-8

#: A sum or a mean of N <= 4096 float64 values of one sign (per-frame IoUs and success indicators, the thresholds of a
#: success curve, per-frame seconds) computed by the code under test and again by the test, possibly in another order
#: or grouping (per sequence then over sequences; numpy's pairwise sum, whose blocking follows the SIMD width, AVX2 or
#: AVX-512, against Python's left-to-right sum): each of the N - 1 additions rounds by <= eps/2 of its partial sum
#: (<= the total), so each result is within (N - 1) * eps/2 of the total and the two within (N - 1) * eps:
#: 4096 * 2.2e-16 = 9.1e-13; 1e-12. Relative for sums of any
#: scale (seconds -> FPS); absolute for means of values in [0, 1] (AUC, precision, AO), where the value is <= 1.
#: Sized for the evaluations' largest reductions (OTB-100's longest sequence has 3872 frames), not for the few dozen
#: frames of the tests' datasets, so that the bound does not change with a fixture's size.
F64_SUM_REL = 1e-12

#: ``iou(a, a) == 1`` for boxes with coordinates in [-500, 500] and sides in [0.01, 300] (the property test's ranges):
#: the intersection's side is (x + w) - max(x, x), which recovers w only to half an ulp of |x + w| <= 800 (5.7e-14),
#: i.e. 5.7e-12 relative on the smallest side 0.01; two sides: 1.1e-11 of the intersection's area; the union adds
#: float64's eps to an area >= 1e-4 (2.2e-12 relative); IoU = I / (2A - I) moves by ~2x the intersection's error:
#: <= 2.5e-11 in all. 1e-10 leaves 4x.
IOU_SELF_ABS = 1e-10

# ----------------------------------------------------------------------------- values written or computed by hand

#: A product worked out by hand to 4 decimals (10031.0046): rounding to 4 decimals is <= 5e-5 absolute, 5e-9 relative;
#: its factors were taken from 2-decimal vertices, whose rounding moves the product by up to ~1e-8 relative. 1e-7.
HAND_DECIMALS_REL = 1e-7

#: ../shared's vot_bag (196 frames): groundtruth_rect.txt is the min/max rectangle of the 2-decimal polygon of
#: groundtruth_polygon.txt, its sides rounded again to 2 decimals (measured: x, y equal to the polygon's minima, w, h
#: within 0.01 of max - min). The rectangle's centre rx + rw/2 is then within 0.005 of the polygon's min/max midpoint;
#: the pysot box's centre is the mean of the 4 vertices, which for a rectangle's opposite vertices equals that midpoint
#: up to the vertices' rounding, (e_a + e_b - e_min - e_max) / 4 <= 0.005. 0.005 + 0.005 = 0.01 (float64 adds ~1e-13 on
#: these fixed values, which are measured 0.0075 at most over the 196 frames, 0.0025 on the first).
VOT_RECT_CENTRE_ABS = 0.01

#: vot_bag's rectangle sides against max - min of its 2-decimal polygon: both are 2-decimal figures, rounded from
#: values 0.01 apart at most (measured 0.01 exactly on h), plus float64's representation of the decimals (ulp(500)
#: = 1.1e-13): one unit in the second decimal, 0.01, with 1e-4 for the representation: 0.0101.
VOT_RECT_SIDE_ABS = 0.0101

#: vot_bag: pysot's box area (w - 1)(h - 1) is the product of two polygon sides |p1p2| |p2p3|; against the polygon's
#: shoelace area, relative. For the exact rectangle both are its area; the file's vertices are rounded to 2 decimals
#: (each moved by <= 0.005 * sqrt(2) = 0.0071 px): the product of sides moves by <= 2 * 0.0071 (1/L1 + 1/L2), the
#: shoelace area by <= 2 * 0.0071 * hypot(L1, L2) / (L1 L2), at most 9.3e-4 over the 196 frames (sides >= 46.8 px);
#: measured 1.6e-4. 1e-3.
VOT_BAG_AREA_REL = 1e-3

#: A value written by hand to 8 decimals (a worked example's figures): within half a unit of the 8th decimal, 5e-9, plus
#: float64's rounding of values <= 1e3 (1.1e-13): 6e-9.
DECIMALS_8_ABS = 6e-9

#: A value written to 6 decimals (vot_bag's first pysot box as the test states it): <= 5e-7 plus float64's rounding of
#: values <= 1e3: 6e-7.
DECIMALS_6_ABS = 6e-7

#: A box written to a result file with 4 decimals (``{:.4f}``: eval's result files) and read back, against the box
#: itself: <= 5e-5 px plus float64's rounding of values <= 1e4 px (1.8e-12): 6e-5. The box is the same float64 value on
#: every CPU (OpenCV's NanoTrack gives integer-valued rectangles; a tracker run twice on the same frames in one
#: library build gives the same box), so nothing else moves it.
RESULT_4_DECIMALS_ABS = 6e-5

#: A video's frame rate read back: the containers store it as a ratio of integers (AVI dwRate/dwScale, MP4 a
#: timescale); OpenCV writes 12 fps as 12/1 and reads exactly 12.0 (opencv 4.x here). 1e-6 admits only the float
#: rounding of such a ratio, never another rate (12.5 would be 4e-2 off).
FPS_REL = 1e-6

#: One sequence tracked by two of our tools (ettrack-track, ettrack-eval, ettrack-vot over TraX, or one TraX tracker
#: started from a polygon, a rectangle and a mask of the same object), frame px. Each tool tracks in float64 with the
#: same graphs from the same start box, but that box reaches it through a different path: 4-decimal box files
#: (<= 5e-5), TraX's float32 regions (<= 3.1e-5 at <= 640 px), the toolkit's mask-to-region conversion. A start
#: difference of ~1e-4 px moves the first crop by that much; the network's outputs are smooth in the crop (bilinear
#: resampling), so later boxes differ by the same order, ~1e-4 px, and 1e-3 leaves 10x for it to grow over a
#: 60-frame clip. The rules the tests tell apart (pysot's box vs the min/max rectangle) differ by ~11 px.
TOOLS_TRACK_ABS = 1e-3


# ----------------------------------------------------------------------------- tracking the demo clip

#: Per-frame IoU of two fp32 trackers that differ only in the kernels (ONNX fp32 vs the PyTorch-backed tracker over the
#: quick bench's 16 frames; OpenVINO fp32 vs onnxruntime fp32 on the bundled clip's 60 frames, the bench's and
#: ``ettrack-export --verify-backend``'s tracking figures). Each update's outputs differ by <= FP32_BOUND in the
#: network's units on either CPU (AVX2 or AVX-512 kernels: common.parity), so reg by <= 1e-4 * 16 = 1.6e-3 search px;
#: the clip's first box (44 x 36 px) gives a 256 crop of s_x = 161 frame px (0.63 frame px per crop px), so each box
#: side moves by <= 1e-3 frame px, 1 - IoU <= 2e-3 / 44 + 2e-3 / 36 ~ 1e-4 per update: <= 1.5e-3 after 15 updates and
#: <= 5.9e-3 after 59 if every difference added up in one direction (the tracker re-centres: they do not). 0.99 leaves
#: 1.7x over that worst case at 60 frames, ~6x at 16; a peak flip (two score peaks within 1e-4 logits) is what it
#: would catch.
FP32_IOU_MIN = 0.99

#: Per-frame IoU of our tracker (onnxruntime, the exported graphs of the authors' checkpoint) against the authors'
#: PyTorch tracker's boxes on ../shared's seq_dev_orbit (50 frames, targets 15-52 px). The network's outputs differ by
#: <= FP32_BOUND (network units) on any CPU, reg by <= 1.6e-3 search px; the smallest target (19 x 15 px: a template
#: side of ~34 frame px, s_x ~ 68, 0.27 frame px per search px) moves by <= 4.3e-4 frame px per side per update,
#: 1 - IoU <= 2 * 4.3e-4 (1/19 + 1/15) ~ 1e-4 per update, <= 5e-3 after 49 updates if all added up. 0.99 leaves 2x
#: over that worst case.
REF_TRACK_IOU_MIN = 0.99

#: MultiTracker (the targets batched in one onnxruntime call) against one Tracker per target, max |box difference| in
#: frame px over 20 frames of the bundled clip. The same graph and kernels on a batch of K vs K batches of 1: at most
#: the sums' order changes with the blocking, ~1e-5 of an output's scale as TORCH_REL_BOUND derives for such
#: reorderings (far under FP32_BOUND, which covers two different libraries), reg up to ~5 search px on the demo
#: weights: <= 5e-5 search px, <= 1.1 frame px per search px for the largest target (80 x 60, s_x ~ 281): <= 5.5e-5
#: frame px per update, 1.0e-3 after 19 updates if all added up in one direction (~2.4e-4 as a random walk). 1e-3.
MULTI_BOX_PX = 1e-3


#: IoU floors of the shipped demo weights tracking the bundled clip (60 frames) against its ground truth: mean,
#: least and last frame. Measured 0.79 / 0.61 / 0.94 on a 2-vCPU AMD EPYC (AVX2, onnxruntime 1.32) and 0.791 / 0.612 /
#: 0.935 on the Intel Xeon (AVX-512/AMX; the same with numpy capped to AVX2: onnxruntime cannot be capped,
#: docs/testing.md). The floors sit 0.09-0.14 below: fp32 kernels on
#: any CPU move a box by ~FP32_BOUND * stride = 1.6e-3 px per frame, which changes the IoU by ~1e-4 on a 40-px target
#: and cannot add up to 0.1 over 60 frames unless the tracker loses the target, which is what the floors catch (a
#: tracker that drifts off scores < 0.3 on the last frames).
DEMO_MEAN_IOU, DEMO_MIN_IOU, DEMO_LAST_IOU = 0.7, 0.5, 0.8

#: Floors of the shipped demo weights' size response (ettrack.train.diagnose.size_response, 48 seeded synthetic pairs,
#: PyTorch fp32): they guard the recipe's stage 2, which made the box head measure size, not float noise. Measured
#: slope 0.584, bias +0.068 (log), peak IoU 0.722, success@0.5 0.917; stage 1 alone gives slope -0.012, which the slope
#: floor 0.4 (halfway) refuses. The figures are rounded to 3 decimals; the kernels of another CPU move the outputs by
#: ~TORCH_REL_BOUND of their scale, which moves a figure by < 1e-3 unless a pair's peak flips (1/48 = 0.021 on
#: success@0.5 and <= 0.02 on the mean IoU per pair); the floors sit 0.12-0.18 below the measured values (>= 5 pairs'
#: flips) and |bias| 0.15 is 2x the measured 0.068.
DEMO_SIZE_SLOPE_MIN, DEMO_SIZE_BIAS_LOG_MAX, DEMO_PEAK_IOU_MIN, DEMO_SUCCESS50_MIN = 0.4, 0.15, 0.6, 0.8

# ----------------------------------------------------------------------------- aarch64 (emulated) against x86

#: onnxruntime's int8 variant on aarch64 against the same graph on x86, same crops and template features, in the
#: network's units (cls logits, reg / stride): tests/aarch64. The integer parts are exact on both (uint8 x int8 ->
#: int32 sums, then the same float scales); what differs is where an activation is quantized. The float layers
#: before each QuantizeLinear differ by fp32 rounding, |dx| ~ 1e-5 (ARM vs x86 fp32, measured below FP32_BOUND),
#: and an element whose x / s lies within |dx| / s of a rounding boundary rounds to the neighbouring step: with the
#: demo int8 graph's activation scales s >= 3.8e-3 (per tensor, 20 weight MatMuls + 10 activation x activation
#: ones), a fraction p <= 2 * 1e-5 / 3.8e-3 ~ 5e-3 of the elements move by one step s each (s * max|W| <= 3.2e-3
#: per output in that layer's O(1) units, the largest over the graph's weights). Against the quantization error
#: the int8 variant already has (every element off by up to s / 2, uniform: rms s / sqrt(12)), those moves are a
#: random walk sqrt(12 p) ~ 0.25 as large, whatever the layer. The int8 error at the heads is bounded by
#: INT8_RELATIVE_BOUND (tests/test_int8.py: 0.1) of the outputs' scale, ~7 network units (cls up to 6.8, reg / 16
#: up to ~6.3): 0.25 * 0.7 ~ 0.18, plus fp32's 1e-4. 0.2. A kernel that saturates (x86 AVX2's u8 x s8 pair sums,
#: which ARM's dot products do not) or a scale read wrong gives differences of the int8 error's own size, ~0.7.
#: Measured 2026-12-18 (qemu-user 10.0 neoverse-n1 on a 2-core AMD EPYC Zen 3, onnxruntime 1.32): 0.042 (cls 0.012,
#: reg / 16 0.042; template features 2.6e-6, no quantized op there), ~5x under the bound.
INT8_AARCH64_BOUND = 0.2

#: The fp32 tracker on aarch64 against x86 over vot_bag's first frames (init + 2 updates), frame px. ARM's network
#: agrees with x86's to ~1e-5 network units (measured, FP32_BOUND's order 10x below), so reg to 1e-5 * 16 = 1.6e-4
#: search px, times vot_bag's ~2.2 frame px per search px (s_z ~ 278 for its 146 x 132 box, 127 / s_z search px per
#: frame px): ~3.5e-4 px per update, and the smoothed size moves less (lr < 1); 2 updates add to <= 7e-4. The crops
#: must be byte-identical for this (a crop off by one grey level moves the net by ~1e-2, the box by ~0.5 px) and the
#: peak must not flip (a margin of 1e-5 between the two best cells is not met on real frames). 1e-3 px: issue 24.
#: Measured 2026-12-18 (as above): 1.35e-5 px; fp32 network 6.7e-6, OpenVINO's ARM plugin 7.6e-6 network units.
AARCH64_BOX_PX = 1e-3
