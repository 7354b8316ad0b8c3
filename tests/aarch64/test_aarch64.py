"""ettrack on aarch64 (emulated by qemu-user) against x86, the same work done by the same code on both sides.

Why: users run the tracker on ARM boards and servers, whose onnxruntime,
OpenVINO and OpenCV kernels are not x86's. One emulated process does all
of the ARM side (tests/aarch64/inside.py, imports paid once); this x86
process builds its inputs from real frames (../shared's vot_bag), runs the
same job in-process and makes every assertion. Run by ``make test-aarch64``
(``ETTRACK_AARCH64=1``) after scripts/aarch64/qemu.sh and python_env.sh; a
plain ``make test`` skips the whole module.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

if os.environ.get("ETTRACK_AARCH64") != "1":
    pytest.skip("the aarch64 check runs with ETTRACK_AARCH64=1 (bash scripts/aarch64/test.sh)",
                allow_module_level=True)

from ettrack.common import parity
from ettrack.runtime import load_backend
from ettrack.runtime import track_math as tm
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.crop import channel_means
from ettrack.runtime.manifest import load_manifest

from ..bounds import AARCH64_BOX_PX, FP32_BOUND, INT8_AARCH64_BOUND
from ..conftest import OTB_CROSSING, VOT_BAG, need
from . import inside
from .emulator import CPU_VAR, DEFAULT_CPU, EmulatorError, emulator

#: Frames of vot_bag: the init frame and 2 updates (the emulated tracker takes ~20 s an update on a quiet 2-core
#: AMD EPYC, and the whole check has 8 minutes of CI).
FRAMES = 3
#: One deadline for the emulated job: measured ~3-4 min on a quiet 2-core AMD EPYC (imports ~25 s, each search call
#: ~20 s), 2.5x more when the machine is shared; 15 min ends a hung emulator long before CI's own limit.
JOB_TIMEOUT_S = 900.0
#: One thread on both sides: onnxruntime's split of a layer over threads is part of what is compared otherwise.
THREADS = 1


def _job(tmp: Path, fp32: Path, int8: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The job and its inputs: x86-decoded frames of vot_bag, x86 crops of them and x86 fp32 template features."""
    clip = need(VOT_BAG)
    video = {"path": str(clip / "bag.avi"), "frames": FRAMES}
    frames = inside._video({"video": video})
    box = list(read_init_file(clip / "groundtruth_rect.txt"))
    p = load_manifest(fp32).params
    center, size = tm.box_to_center_size(np.array([box], dtype=np.float64))
    template_side = int(tm.template_side(size, p.context_amount)[0])
    sides = {s: int(tm.search_geometry(size, p, s)[1][0]) for s in (p.search_size, p.small_search_size)}
    c = [float(v) for v in center[0]]
    h, w = frames.shape[1:3]
    crops = [  # the tracker's own crops: template at init, search crops of both sizes; one half off the frame (pads)
        {"frame": 0, "center": c, "side": template_side, "out": p.template_size},
        {"frame": 1, "center": c, "side": sides[p.search_size], "out": p.search_size},
        {"frame": 2, "center": c, "side": sides[p.small_search_size], "out": p.small_search_size},
        {"frame": 1, "center": [w - 10.0, h - 20.0], "side": sides[p.search_size], "out": p.search_size},
    ]
    pad = channel_means(frames[0])
    images = {"paths": [str(p) for p in sorted((need(OTB_CROSSING) / "img").glob("*.jpg"))[:FRAMES]]}
    job: dict[str, Any] = {"threads": THREADS, "pad": pad.tolist(), "crops": crops, "video": video, "images": images,
                           "track": {"export": str(fp32), "box": box},
                           "networks": [{"name": "fp32", "export": str(fp32), "backend": "onnxruntime", "precision": "fp32"},
                                        {"name": "int8", "export": str(int8), "backend": "onnxruntime", "precision": "int8"},
                                        {"name": "openvino", "export": str(fp32), "backend": "openvino",
                                         "precision": "fp32"}]}
    cropped: dict[str, np.ndarray] = {}
    inside._crops(job, {"frames": frames}, cropped)
    template_crops = cropped["crop_0"][None]
    features = load_backend(fp32, threads=THREADS, verify=False).template_features(template_crops)
    arrays = {"frames": frames, "template_crops": template_crops, "features": features,
              f"search_{p.search_size}": cropped["crop_1"][None]}
    job.update(inputs=str(tmp / "in.npz"), output=str(tmp / "out.npz"), report=str(tmp / "report.json"))
    return job, arrays


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory, demo_int8_export: Path) -> dict[str, Any]:
    """Both sides' outputs and reports: ``arm``/``x86`` arrays, ``arm_report``/``x86_report``, the stride."""
    try:
        emu = emulator()
    except EmulatorError as e:
        pytest.fail(str(e), pytrace=False)
    tmp = tmp_path_factory.mktemp("aarch64")
    job, arrays = _job(tmp, demo_int8_export, demo_int8_export)
    np.savez(job["inputs"], **arrays)
    (tmp / "job.json").write_text(json.dumps(job))
    try:
        emu.run([str(Path(inside.__file__)), str(tmp / "job.json")], JOB_TIMEOUT_S)
    except EmulatorError as e:
        pytest.fail(str(e), pytrace=False)
    with np.load(job["output"]) as data:
        arm = {k: data[k] for k in data.files}
    x86, x86_report = inside.run_job(job, arrays)
    return {"arm": arm, "x86": x86, "arm_report": json.loads(Path(job["report"]).read_text()),
            "x86_report": x86_report, "frames": arrays["frames"], "job": job,
            "stride": load_manifest(demo_int8_export).params.stride}


def _network_figures(results: dict[str, Any], name: str) -> dict[str, Any]:
    arm, x86 = results["arm"], results["x86"]
    assert name not in results["x86_report"]["refusals"], results["x86_report"]["refusals"][name]
    ref = {"template_features": x86[f"{name}_template"]}
    got = {"template_features": arm[f"{name}_template"]}
    cases = [parity.case_figures(ref, got, graph="template")]
    for key in sorted(k for k in x86 if k.startswith(f"{name}_cls_")):
        size = key.rsplit("_", 1)[1]
        cases.append(parity.case_figures({"cls": x86[key], "reg": x86[f"{name}_reg_{size}"]},
                                         {"cls": arm[key], "reg": arm[f"{name}_reg_{size}"]}, search_size=int(size)))
    return parity.summarise(cases, results["stride"])


def test_emulated_side_is_aarch64(results: dict[str, Any]) -> None:
    """The comparison is ARM against x86 (not x86 twice), with the libraries' versions recorded on both sides."""
    arm, x86 = results["arm_report"]["versions"], results["x86_report"]["versions"]
    print(f"aarch64: {arm}\nx86: {x86}\naarch64 seconds: {results['arm_report']['seconds']}")
    assert arm["machine"] == "aarch64" and x86["machine"] == "x86_64"
    # the CPU report on ARM: qemu 10 gives the guest an ARM /proc/cpuinfo of the emulated CPU, and the aux vector's
    # HWCAP bits (read through getauxval, for real here) name the same features. A Neoverse N1 has NEON, fp16 and
    # dot products, no SVE, i8mm or bf16.
    assert "NEON" in arm["cpu"] and "AVX" not in arm["cpu"], arm["cpu"]
    if (os.environ.get(CPU_VAR) or DEFAULT_CPU) == "neoverse-n1":
        assert re.match(r"\d+x Neoverse-N1, |aarch64 emulated on ", arm["cpu"]), arm["cpu"]
        assert arm["cpu"].endswith(": NEON, FP16, dotprod"), arm["cpu"]
        assert arm["hwcap"] == "asimd asimddp asimdhp", arm["hwcap"]


def test_crops_bit_exact(results: dict[str, Any]) -> None:
    """The runtime's crops of real frames: byte-identical on ARM and x86 (the resize is the tracker's input)."""
    diffs = []
    for i, spec in enumerate(results["job"]["crops"]):
        a, b = results["arm"][f"crop_{i}"], results["x86"][f"crop_{i}"]
        assert a.shape == b.shape and a.dtype == b.dtype == np.uint8
        d = np.abs(a.astype(np.int16) - b.astype(np.int16))
        diffs.append(f"crop {i} (side {spec['side']} -> {spec['out']}): {int(np.count_nonzero(d))} of {d.size} "
                     f"values differ, by up to {int(d.max())}")
    print("\n".join(diffs))
    assert all(": 0 of" in line for line in diffs), "; ".join(diffs)


def test_jpeg_frames_decode_identically_videos_may_not(results: dict[str, Any]) -> None:
    """Image folders (JPEG, libjpeg-turbo) decode to the same bytes on ARM as on x86, so a benchmark layout gives x86's
    boxes there. A video does not: FFmpeg's ARM build decodes vot_bag's AVI up to 3 levels apart (measured
    2026-12-18: 81 % of the values, mean 0.85; docs/arm.md), which ettrack cannot undo; printed, not held."""
    a, b = results["arm"]["images"], results["x86"]["images"]
    assert a.shape == b.shape and np.array_equal(a, b), f"{int(np.count_nonzero(a != b))} of {a.size} JPEG values differ"
    v, w = results["arm"]["video"].astype(np.int16), results["frames"].astype(np.int16)
    assert v.shape == w.shape
    d = np.abs(v - w)
    print(f"video decode, aarch64 vs x86: {np.count_nonzero(d)} of {d.size} values differ, by up to {int(d.max())}")


def test_fp32_parity(results: dict[str, Any]) -> None:
    """onnxruntime fp32 on ARM against x86 on the same crops and features: within the product's FP32_BOUND."""
    fig = _network_figures(results, "fp32")
    print(json.dumps(fig))
    assert fig["max_abs"] <= FP32_BOUND, fig


def test_int8_parity(results: dict[str, Any]) -> None:
    """onnxruntime's int8 variant on ARM against x86 on the same inputs: within INT8_AARCH64_BOUND (tests/bounds.py)."""
    fig = _network_figures(results, "int8")
    print(json.dumps(fig))
    assert fig["max_abs"] <= INT8_AARCH64_BOUND, fig


def test_tracked_boxes(results: dict[str, Any]) -> None:
    """The fp32 tracker over vot_bag's first frames: ARM's boxes within AARCH64_BOX_PX of x86's."""
    arm, x86 = np.array(results["arm_report"]["boxes"]), np.array(results["x86_report"]["boxes"])
    assert arm.shape == x86.shape == (FRAMES - 1, 4)
    worst = float(np.max(np.abs(arm - x86)))
    print(f"boxes: worst {worst:.3g} px\naarch64 {arm.tolist()}\nx86 {x86.tolist()}")
    assert worst <= AARCH64_BOX_PX, f"boxes differ by up to {worst:.4g} px (bound {AARCH64_BOX_PX})"


def test_openvino_fp32(results: dict[str, Any]) -> None:
    """OpenVINO's aarch64 wheel (its ARM CPU plugin): fp32 within FP32_BOUND of x86 OpenVINO fp32."""
    refusal = results["arm_report"]["refusals"].get("openvino")
    assert refusal is None, f"OpenVINO did not run on aarch64: {refusal}"
    fig = _network_figures(results, "openvino")
    print(json.dumps(fig))
    assert fig["max_abs"] <= FP32_BOUND, fig

