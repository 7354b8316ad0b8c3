"""The OpenVINO-native int8 model (issue 19): NNCF on the exported search graph, its check, the backend's choice.

Built once per module on a copy of the session's int8 export (so the QDQ
variant is there too and the backend's choice between them is real), calibrated
on the bundled clip's first :data:`INT8_CALIBRATION_FRAMES` frames like that
export, through the public ``build_openvino_int8`` and ``record_variant``.
Skips cleanly where nncf or openvino is missing (``pip install 'ettrack[nncf]'``).
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from ettrack.common.errors import ModelFileError
from ettrack.export.int8 import compare_trackers
from ettrack.runtime.boxes import read_ground_truth
from ettrack.runtime.loop import read_image_files
from ettrack.runtime.session import GraphPair

from .conftest import INT8_CALIBRATION_FRAMES, export_copy

MISSING = [m for m in ("nncf", "openvino") if importlib.util.find_spec(m) is None]
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"{' and '.join(MISSING)} not installed "
                                "(pip install 'ettrack[nncf]')")

#: NNCF int8 tracker vs the fp32 tracker, one update from the fp32 tracker's state ("step"), bundled clip. Derivation:
#: the model's mean reg error (measured 1.3-1.4 search px on held-out crops, vs 0.22 for the QDQ graph: the convolutions
#: are int8 too) is 0.63 frame px per search px for the clip's 44 x 36 box, ~0.9 px per side, 1 - IoU ~ 4 * 0.9 / 40 ~
#: 0.09 on average: ~0.91; 0.8 leaves 2x on that shortfall. A model off by a good part of the outputs' scale (wrong
#: ranges, saturated products) moves the box by its own size: IoU near 0.
NNCF_STEP_MEAN_IOU_MIN = 0.8
TRACK_FRAMES = 12


@pytest.fixture(scope="module")
def nncf_export(demo_int8_export, tmp_path_factory, bundled_clip):
    """A copy of the int8 export with the NNCF model built and recorded, and its entry."""
    from ettrack.export.int8.calibration import CalibrationSource
    from ettrack.export.int8.openvino_int8 import build_openvino_int8

    out = export_copy(demo_int8_export, tmp_path_factory.mktemp("nncf") / "export")
    entry = build_openvino_int8(out, [CalibrationSource(bundled_clip, max_frames=INT8_CALIBRATION_FRAMES)],
                                check_tracking=False, progress=lambda _m: None)
    return out, entry


def test_variant_recorded_and_within_the_int8_bound(nncf_export):
    from ettrack.export.int8.openvino_int8 import RELATIVE_BOUND

    out, entry = nncf_export
    raw = json.loads((out / "manifest.json").read_text())
    assert raw["variants"]["openvino_int8"] == entry
    assert raw["variants"]["int8"]["search"]["file"] == "search.int8.onnx"  # the QDQ variant left as it was
    assert entry["format"] == "openvino-ir" and entry["search"]["file"].endswith(".xml")
    assert (out / entry["search"]["weights"]["file"]).is_file()
    assert not list(out.glob(".openvino-int8-*")), "the staging folder was left behind"
    parity = entry["parity"]
    assert parity["passed"] and parity["finite"], parity
    for k in ("cls", "reg"):
        # quantized (not fp32 under another name) and within the variant's relative bound
        assert 0 < parity[f"{k}_max_abs"] <= RELATIVE_BOUND * parity[f"{k}_fp32_max_abs_value"], parity
    # the batched shapes a MultiTracker uses were checked too, at both search sizes (the model keeps N and S dynamic)
    assert {(c["batch"] > 1, c["search_size"]) for c in parity["cases"]} >= {(True, 256), (True, 288)}


def test_the_ir_is_int8(nncf_export):
    from ettrack.export.int8.openvino_int8 import int8_op_counts
    from ettrack.runtime.openvino_backend import import_openvino

    out, entry = nncf_export
    model = import_openvino().Core().read_model(str(out / entry["search"]["file"]))
    counts = int8_op_counts(model)
    assert counts["fake_quantize"] > 0 and counts["int8_constants"] > 0, counts
    assert counts["fake_quantize"] == entry["quantization"]["fake_quantize"]


def test_int8_runs_the_nncf_model_where_the_export_has_it(nncf_export, demo_int8_export):
    from ettrack.runtime.openvino_backend import OpenVINOBackend

    out, _ = nncf_export
    nncf = OpenVINOBackend.load(out, "int8", threads=1)
    assert nncf.variant == "openvino_int8" and nncf.describe()["variant"] == "openvino_int8"
    qdq = OpenVINOBackend.load(out, "int8", threads=1, int8_variant="int8")
    assert qdq.variant == "int8"
    assert OpenVINOBackend.load(demo_int8_export, "int8", threads=1).variant == "int8"  # no NNCF model: the QDQ graph
    rng = np.random.default_rng(0)
    features = rng.standard_normal((2, 96, 8, 8)).astype(np.float32)
    crops = rng.integers(0, 256, (2, 288, 288, 3), dtype=np.uint8)
    a, b = nncf.search_maps(features, crops), qdq.search_maps(features, crops)
    assert a[0].shape == b[0].shape == (2, 1, 18, 18) and not np.allclose(a[0], b[0])  # two models, N=2 at S=288


def test_nncf_tracker_follows_fp32(nncf_export, bundled_clip):
    from ettrack.runtime.openvino_backend import OpenVINOBackend

    out, _ = nncf_export
    frames = list(read_image_files(sorted((bundled_clip / "img").glob("*.jpg"))))[:TRACK_FRAMES]
    box = read_ground_truth(bundled_clip / "groundtruth_rect.txt")[0]
    iou = compare_trackers(GraphPair.load(out), OpenVINOBackend.load(out, "int8", threads=1), frames, box)
    assert np.isfinite(iou["free"]).all()
    assert iou["step"].mean() >= NNCF_STEP_MEAN_IOU_MIN, iou


def test_changed_weights_are_refused(nncf_export, tmp_path):
    from ettrack.runtime.openvino_backend import OpenVINOBackend

    out, entry = nncf_export
    copy = export_copy(out, tmp_path / "e")
    weights = copy / entry["search"]["weights"]["file"]
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="sha256"):
        OpenVINOBackend.load(copy, "int8", threads=1)
