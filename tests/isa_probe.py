"""Run in a subprocess by tests/test_isa.py: the export's parity check in this process's instruction-set caps.

``python tests/isa_probe.py EXPORT_DIR`` prints, as its last line, one JSON
object: the ISA each library reports it runs at, the exporter's own
``verify_parity`` figures (onnxruntime vs PyTorch on the demo weights, the
same seeded crops and cases as ``ettrack-export``) and, where OpenVINO is
installed, OpenVINO fp32 vs onnxruntime fp32 on those crops with the kernels
its CPU plugin compiled. Nothing is written to EXPORT_DIR.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def onednn_isa_seen() -> None:
    """Make PyTorch's oneDNN print its ``isa:`` line (stdout, read by the parent) by running one primitive verbosely."""
    import torch

    x = torch.randn(1, 16, 64, 64)
    conv = torch.nn.Conv2d(16, 16, 3, padding=1)
    with torch.no_grad(), torch.backends.mkldnn.verbose(torch.backends.mkldnn.VERBOSE_ON):
        torch.mkldnn_convolution(x, conv.weight, conv.bias, [1, 1], [1, 1], [1, 1], 1)
    sys.stdout.flush()


def openvino_figures(export: Path) -> dict | None:
    """OpenVINO fp32 vs onnxruntime fp32 on the export's verification crops, and the CPU kernels OpenVINO chose."""
    try:
        import openvino as ov
    except ImportError:
        return None
    from ettrack.runtime.manifest import load_manifest
    from ettrack.runtime.openvino_backend import compare_backends
    from ettrack.runtime.session import load_backend
    from ettrack.runtime.verification import verification_crops

    stride = load_manifest(export, verify_files=False).stride
    reference = load_backend(export, "onnxruntime")
    candidate = load_backend(export, "openvino", "fp32", verify=False)
    cases = []
    for z, searches in verification_crops((1, 3), (256, 288)):
        cases += compare_backends(reference, candidate, z, searches, stride)["cases"]
    # fp32 as the backend compiles it (OpenVINO's default on a bf16-capable CPU would be bf16, which an AVX2 cap lacks)
    compiled = ov.Core().compile_model(str(export / "search.onnx"), "CPU", {"INFERENCE_PRECISION_HINT": "f32"})
    kernels = sorted({op.get_rt_info()["primitiveType"].astype(str) for op in compiled.get_runtime_model().get_ordered_ops()
                      if "primitiveType" in op.get_rt_info()})
    return {"cases": cases, "kernels": kernels}


def main(export: Path) -> dict:
    import onnxruntime
    import torch

    from ettrack.common.parity import worst
    from ettrack.export.exporter import ExportConfig, verify_parity
    from ettrack.model import DEMO_WEIGHTS, load_model

    onednn_isa_seen()
    with open(export / "manifest.json") as f:
        stride = float(json.load(f)["stride"])
    config = ExportConfig(checkpoint=DEMO_WEIGHTS, out_dir=export)  # verify_parity reads neither folder nor writes
    parity = verify_parity(load_model(DEMO_WEIGHTS), export / "template.onnx", export / "search.onnx", config)
    out = {"aten": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__,
           "onnxruntime": onnxruntime.__version__, "export": {"max_abs": worst(parity["cases"], stride),
                                                              "cases": parity["cases"]}}
    ov = openvino_figures(export)
    if ov is not None:
        out["openvino_fp32"] = {"max_abs": worst(ov["cases"], stride), **ov}
    return out


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]))))
