"""The parity checks on the instruction sets of an AVX2-only CPU (AMD EPYC Zen 3), emulated on any newer x86 CPU.

The suite must pass on AVX2-only CPUs and on AVX-512/AMX Xeons. Where a library
can be told to use a lower instruction set than the CPU has, these tests run its
parity check there too, in a subprocess with the caps set:

* PyTorch: ``ATEN_CPU_CAPABILITY=avx2`` (its own kernels) and ``ONEDNN_MAX_CPU_ISA=AVX2`` (its oneDNN);
* OpenVINO's CPU plugin: ``ONEDNN_MAX_CPU_ISA=AVX2`` caps the oneDNN primitives (convolutions, matmuls);
  the plugin's own JIT kernels (Reduce, MVN) keep the CPU's widest ISA (seen on OpenVINO 2026.5);
* numpy (the tracker's float64 maths): ``NPY_DISABLE_CPU_FEATURES`` of its AVX-512 dispatch targets;
* onnxruntime: none. Its MLAS kernels choose by CPUID at start and read no variable to cap them (its
  platform code has no such switch; only a build option, proposed in onnxruntime PR #20215, would).

So on an AVX-512 machine the capped run is PyTorch at AVX2 against onnxruntime at AVX-512: the pair of kernels
differs more than on either CPU alone, which makes it the harder test of the bound, not an easier one.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ettrack.common.parity import FP32_BOUND

from .conftest import REPO

pytestmark = pytest.mark.slow
PROBE = Path(__file__).with_name("isa_probe.py")


def numpy_avx512_targets() -> list[str]:
    """numpy's dispatch targets above AVX2 that this CPU has (the names differ between numpy versions)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    return [t for t in __cpu_dispatch__ if __cpu_features__.get(t) and (t.startswith("AVX512") or t == "X86_V4")]


def avx2_caps() -> dict[str, str]:
    """The environment that caps every library that can be capped to AVX2 (module docstring)."""
    caps = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
    targets = numpy_avx512_targets()
    if targets:
        caps["NPY_DISABLE_CPU_FEATURES"] = " ".join(targets)
    return caps


def probe(export: Path, caps: dict[str, str]) -> tuple[dict, str]:
    """Run tests/isa_probe.py in a subprocess with ``caps``: its JSON figures and oneDNN's ``isa:`` line."""
    env = {k: v for k, v in os.environ.items() if k not in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA",
                                                            "DNNL_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES")}
    env.update(caps)
    done = subprocess.run([sys.executable, str(PROBE), str(export)], capture_output=True, text=True, env=env,
                          cwd=REPO, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    isa = re.search(r"onednn_verbose,.*,info,cpu,isa:(.*)", done.stdout)
    return json.loads(done.stdout.strip().splitlines()[-1]), isa.group(1).strip() if isa else ""


@pytest.fixture(scope="module")
def capped(demo_export):
    return probe(demo_export, avx2_caps())


def test_caps_take_effect(capped):
    """The capped process really runs PyTorch's kernels and oneDNN at AVX2 (else the test below proves nothing)."""
    figures, isa = capped
    assert figures["aten"] == "AVX2"
    assert isa.endswith("AVX2"), isa  # e.g. "Intel AVX2", never "... AVX-512 ..." / "... AMX ..."
    if "openvino_fp32" in figures:
        onednn = [k for k in figures["openvino_fp32"]["kernels"] if k.startswith(("brgconv", "brgemm", "gemm"))]
        assert onednn and not [k for k in onednn if "avx512" in k or "amx" in k], figures["openvino_fp32"]["kernels"]


def test_export_parity_holds_at_avx2(capped, demo_export):
    """The exporter's own check (onnxruntime vs PyTorch, demo weights) within FP32_BOUND with PyTorch at AVX2.

    The figures of the capped run and of the session's uncapped export are printed (``pytest -s``) to keep them
    in view: docs/testing.md quotes them.
    """
    figures, isa = capped
    uncapped = json.loads((demo_export / "manifest.json").read_text())["parity"]["max_abs"]
    print(f"\nexport parity, network units: capped ({isa}) {figures['export']['max_abs']:.3g}, "
          f"uncapped {uncapped:.3g}; reg px capped {max(c['reg_max_abs'] for c in figures['export']['cases']):.3g}")
    assert figures["export"]["max_abs"] <= FP32_BOUND, figures["export"]
    assert len(figures["export"]["cases"]) == 4  # N in (1, 3) x S in (256, 288), as ettrack-export checks


def test_openvino_fp32_parity_holds_at_avx2(capped):
    """OpenVINO fp32 (oneDNN primitives capped to AVX2) vs onnxruntime fp32 on the export's crops, within FP32_BOUND."""
    figures, _ = capped
    if "openvino_fp32" not in figures:
        pytest.skip("openvino not installed (pip install 'ettrack[openvino]')")
    print(f"\nopenvino fp32 vs onnxruntime fp32, capped: {figures['openvino_fp32']['max_abs']:.3g}")
    assert figures["openvino_fp32"]["max_abs"] <= FP32_BOUND, figures["openvino_fp32"]["cases"]
