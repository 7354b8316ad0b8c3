"""A hand-edited manifest is refused at load with one line naming the key, the value and what is allowed.

Each edit is made on a private copy of the session's real export (graphs hard-linked, manifest copied) and
run through the real ``ettrack-track`` in a subprocess (exit 2, one line on stderr, no traceback) and the
Python API (:class:`ModelFileError`). The edits are those a user tried (issue 16): ``tracker`` values out of
type or range, and top-level sizes that disagree with ``tracker`` or with the graphs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from ettrack.common.errors import ModelFileError
from ettrack.runtime.manifest import TRACKER_RULES, check_score_side, declared_side, load_manifest
from ettrack.runtime.session import GraphPair, load_backend

from .conftest import export_copy, unchanged


def _set(*path: str, value) -> Callable[[dict], None]:
    def edit(raw: dict) -> None:
        node = raw
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return edit


def _both(*edits: Callable[[dict], None]) -> Callable[[dict], None]:
    def edit(raw: dict) -> None:
        for e in edits:
            e(raw)
    return edit


# (edit, what the one line must say)
EDITS = {
    "tracker.stride 8": (_set("tracker", "stride", value=8), ["stride = 16 disagrees with tracker.stride = 8"]),
    "tracker.template_size 0.5": (_set("tracker", "template_size", value=0.5),
                                  ["tracker.template_size = 0.5 is not allowed: a whole number >= 1"]),
    "tracker.template_size 128": (_set("tracker", "template_size", value=128),
                                  ["template_size = 127 disagrees with tracker.template_size = 128"]),
    "tracker.lr fast": (_set("tracker", "lr", value="fast"), ['tracker.lr = "fast" is not allowed: a number in [0, 1]']),
    "tracker.lr 2": (_set("tracker", "lr", value=2), ["tracker.lr = 2 is not allowed: a number in [0, 1]"]),
    "tracker unknown key": (_set("tracker", "speed", value=2), ["unknown key tracker.speed", "allowed: template_size"]),
    "stride 8": (_set("stride", value=8), ["stride = 8 disagrees with tracker.stride = 16"]),
    "search_sizes 256,320": (_set("search_sizes", value=[256, 320]),
                             ["search_sizes = [256, 320] disagrees with tracker.search_size = 256",
                              "tracker.small_search_size = 288"]),
    # consistent with each other, not with the graphs: the template graph gives 8x8 features (stride 16 on 127 px)
    "stride 8 everywhere": (_both(_set("stride", value=8), _set("tracker", "stride", value=8)),
                            ["the template graph gives ['N', 96, 8, 8] features", "stride = 8 does not match the graphs"]),
    "template_size 128 everywhere": (_both(_set("template_size", value=128), _set("tracker", "template_size", value=128)),
                                     ["the template graph takes ['N', 127, 127, 3], not the template_size 128"]),
    # a search size whose score map the graph does not make: (260 - 1)//16 + 1 = 17 cells, the tracker's grid 16
    "search size 260 everywhere": (_both(_set("search_sizes", value=[260, 288]), _set("tracker", "search_size", value=260),
                                         _set("score_sizes", value={"260": 16, "288": 18})),
                                   ["gives a 17x17 score map for search size 260", "a 16x16 grid"]),
}


def _edited(demo_export: Path, folder: Path, edit: Callable[[dict], None]) -> Path:
    out = export_copy(demo_export, folder)
    raw = json.loads((out / "manifest.json").read_text())
    edit(raw)
    (out / "manifest.json").write_text(json.dumps(raw, indent=2))
    return out


@pytest.mark.parametrize("name", list(EDITS))
def test_edited_manifest_is_refused_by_the_api(demo_export, tmp_path, name):
    edit, needles = EDITS[name]
    folder = _edited(demo_export, tmp_path / "export", edit)
    for load in (load_manifest, GraphPair.load, load_backend):
        with unchanged(folder), pytest.raises(ModelFileError) as e:
            load(folder)
        msg = str(e.value)
        assert all(n in msg for n in needles) and "\n" not in msg and e.value.exit_code == 2, msg
        assert msg.startswith(str(folder / "manifest.json")) or "search graph" in msg, msg


@pytest.mark.parametrize("name", list(EDITS))
def test_edited_manifest_exits_2_from_ettrack_track(demo_export, bundled_clip, tmp_path, name):
    edit, needles = EDITS[name]
    folder = _edited(demo_export, tmp_path / "export", edit)
    script = Path(sys.executable).with_name("ettrack-track")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "ettrack.runtime.cli"]
    proc = subprocess.run([*cmd, "--no-progress", "--onnx", str(folder), str(bundled_clip), "--max-frames", "2",
                           "--output", str(tmp_path / "boxes.txt")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("ettrack-track: error: ") and all(n in line for n in needles), line
    assert not (tmp_path / "boxes.txt").exists() or (tmp_path / "boxes.txt").read_text() == ""


def test_openvino_refuses_the_edit_too(demo_export, tmp_path):
    pytest.importorskip("openvino")
    edit, needles = EDITS["tracker.lr fast"]
    folder = _edited(demo_export, tmp_path / "export", edit)
    with pytest.raises(ModelFileError, match="tracker.lr"):
        load_backend(folder, "openvino", verify=False)


def test_the_export_as_made_loads_with_every_value(demo_export):
    m = load_manifest(demo_export)
    assert set(m.raw["tracker"]) == set(TRACKER_RULES) and m.params.to_dict() == m.raw["tracker"]


def test_legacy_names_load_and_a_name_twice_is_refused(demo_export, tmp_path):
    """0.1 exports stored the sizes under the authors' names: still read; both names at once is ambiguous."""
    def legacy(raw):
        t = raw["tracker"]
        t["exemplar_size"], t["instance_size"] = t.pop("template_size"), t.pop("search_size")

    folder = _edited(demo_export, tmp_path / "legacy", legacy)
    assert load_manifest(folder).params.template_size == 127
    folder = _edited(demo_export, tmp_path / "twice", _set("tracker", "exemplar_size", value=127))
    with pytest.raises(ModelFileError, match="tracker.exemplar_size given twice"):
        load_manifest(folder)
    folder = _edited(demo_export, tmp_path / "missing", lambda raw: raw["tracker"].pop("min_size"))
    with pytest.raises(ModelFileError, match="tracker is missing min_size"):
        load_manifest(folder)


def test_declared_sides_are_evaluated_safely():
    expr = "(((S - 1)//16)) + 1"  # what torch.onnx.export declares for the score map side
    assert [declared_side(expr, s) for s in (256, 288, 260)] == [16, 18, 17]
    assert declared_side(16, 256) == 16
    for bad in ("__import__('os')", "S ** 2", "S / 0", "N", None, True, "(((S - 1)//0)) + 1"):
        assert declared_side(bad, 256) is None, bad


def test_score_side_mismatch_names_the_sizes(demo_export):
    m = load_manifest(demo_export)
    check_score_side("search.onnx", m, 256, (16, 16))
    with pytest.raises(ModelFileError, match=r"gives a 17x17 score map for search size 256.*16x16 grid"):
        check_score_side("search.onnx", m, 256, 17)


def _ir_variant(folder: Path, name: str = "ov_int8", fmt: str = "openvino-ir") -> dict:
    """A variant entry as an OpenVINO IR variant records it: per graph an .xml (``file``) and its .bin (``weights``),
    each with its sha256; the tensor specs are the fp32 graphs'. The files' bytes are not read as a model here: the
    manifest's part is the record and the checksums (the OpenVINO backend reads the model)."""
    from ettrack.common.util import sha256_file

    raw = json.loads((folder / "manifest.json").read_text())
    entry: dict = {"precision": name, "format": fmt, "quantization": {"tool": "nncf (test entry)"}}
    for role in ("template", "search"):
        xml, binary = folder / f"{role}.{name}.xml", folder / f"{role}.{name}.bin"
        xml.write_text(f"<net name='{role}'/>\n")
        binary.write_bytes(bytes(range(256)) * 4)
        entry[role] = {**raw["graphs"][role], "file": xml.name, "sha256": sha256_file(xml),
                       "weights": {"file": binary.name, "sha256": sha256_file(binary)}}
    raw.setdefault("variants", {})[name] = entry
    (folder / "manifest.json").write_text(json.dumps(raw, indent=2))
    return entry


def test_a_variant_may_be_an_openvino_ir_with_weights_files(demo_export, tmp_path):
    """Any variant name with template + search graph specs loads; ``format`` and each graph's ``weights`` file
    (checksummed like the graph) are kept; onnxruntime refuses to run a non-ONNX variant with one line."""
    folder = export_copy(demo_export, tmp_path / "export")
    entry = _ir_variant(folder)
    m = load_manifest(folder, precision="ov_int8")
    t, s = m.graphs_for("ov_int8")
    assert s.weights is not None and s.weights.file == "search.ov_int8.bin" and s.to_dict() == entry["search"]
    assert [f.file for f in t.files()] == ["template.ov_int8.xml", "template.ov_int8.bin"]
    assert m.format_of("ov_int8") == "openvino-ir" and m.format_of("fp32") == "onnx"
    assert m.variant_entry("ov_int8")["quantization"] == {"tool": "nncf (test entry)"}
    with pytest.raises(ModelFileError, match="stored as openvino-ir, which onnxruntime cannot run"):
        GraphPair.load(folder, precision="ov_int8")
    (folder / "search.ov_int8.bin").write_bytes(b"changed")
    with pytest.raises(ModelFileError, match=r"search\.ov_int8\.bin does not match the manifest \(sha256 differs\)"):
        load_manifest(folder, precision="ov_int8")
    load_manifest(folder)  # the fp32 graphs are not touched by a broken variant's files


def test_a_variant_format_or_name_that_is_not_allowed_is_refused(demo_export, tmp_path):
    folder = export_copy(demo_export, tmp_path / "export")
    _ir_variant(folder, fmt="tflite")
    with pytest.raises(ModelFileError, match=r'variants\.ov_int8\.format = "tflite" is not allowed'):
        load_manifest(folder)
    folder = export_copy(demo_export, tmp_path / "export2")
    _ir_variant(folder, name="fp32", fmt="onnx")
    with pytest.raises(ModelFileError, match="variants.fp32 is not allowed"):
        load_manifest(folder)
