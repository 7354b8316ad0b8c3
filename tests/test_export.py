"""The export: rewrite equivalence, the two ONNX graphs, the manifest, self-verification, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
import onnxruntime as ort  # noqa: E402
from click.testing import CliRunner  # noqa: E402

from ettrack.common.parity import case_figures, worst  # noqa: E402
from ettrack.export.cli import main as export_main  # noqa: E402
from ettrack.export.exporter import ExportConfig, ExportError, run_export  # noqa: E402
from ettrack.export.rewrite import (  # noqa: E402
    BatchedExemplarTransformer,
    SearchGraph,
    TemplateGraph,
)
from ettrack.model import load_model  # noqa: E402
from ettrack.model.exemplar_transformer import ExemplarTransformer  # noqa: E402
from ettrack.model.preprocess import normalise  # noqa: E402

from .bounds import FP32_BOUND, TORCH_REL_BOUND, UNREACHABLE_BOUND, rel_max_abs  # noqa: E402
from .conftest import REPO  # noqa: E402
from .conftest import reuse_graphs as conftest_reuse_graphs  # noqa: E402

STRIDE = 16  # the network's stride: reg (search px) / 16 is the box head's own output


@pytest.fixture(scope="module")
def model(ref_ckpt):
    return load_model(ref_ckpt)


@pytest.mark.parametrize("n", [1, 3])
def test_batched_exemplar_layer_equals_faithful(model, n):
    torch.manual_seed(n)
    for layer in model.cls_layers() + model.reg_layers():
        if not isinstance(layer, ExemplarTransformer):
            continue
        x = torch.randn(n, layer.channels, 16, 16)
        with torch.no_grad():
            ref, got = layer(x), BatchedExemplarTransformer(layer)(x)
        assert rel_max_abs(ref.numpy(), got.numpy()) <= TORCH_REL_BOUND


@pytest.mark.parametrize("color", ["bgr", "rgb"])
def test_rewritten_graphs_equal_model_on_pixels(model, color):
    rng = np.random.default_rng(1)
    z = rng.integers(0, 256, (2, 127, 127, 3), dtype=np.uint8)
    x = rng.integers(0, 256, (2, 288, 288, 3), dtype=np.uint8)
    with torch.no_grad():
        feats = TemplateGraph(model, color)(torch.from_numpy(z))
        ref_feats = model.template(normalise(z, color))
        cls, reg = SearchGraph(model, color)(feats, torch.from_numpy(x))
        ref_cls, ref_reg = model.track(ref_feats, normalise(x, color))
    for got, want in ((feats, ref_feats), (cls, ref_cls), (reg, ref_reg)):
        assert rel_max_abs(want.numpy(), got.numpy()) <= TORCH_REL_BOUND


def test_pixel_normalise_holds_only_what_it_uses():
    """The pixel stage keeps the two constants its forward reads (the channel swap is a flip), nothing else."""
    from ettrack.export.rewrite import PixelNormalise

    rng = np.random.default_rng(2)
    pixels = rng.integers(0, 256, (2, 9, 7, 3), dtype=np.uint8)
    for color in ("bgr", "rgb"):
        stage = PixelNormalise(color)
        assert sorted(name for name, _ in stage.named_buffers()) == ["inv_std", "mean"]
        assert list(stage.state_dict()) == []  # non-persistent: checkpoints and graphs are unaffected
        with torch.no_grad():
            got = stage(torch.from_numpy(pixels))
        assert rel_max_abs(normalise(pixels, color).numpy(), got.numpy()) <= TORCH_REL_BOUND


def _dims(vi):
    return [d.dim_param or d.dim_value for d in vi.type.tensor_type.shape.dim]


def test_graphs_have_symbolic_batch_and_search_size(ref_export):
    t = onnx.load(ref_export / "template.onnx")
    s = onnx.load(ref_export / "search.onnx")
    assert [_dims(i) for i in t.graph.input] == [["N", 127, 127, 3]]
    assert _dims(t.graph.output[0]) == ["N", 96, 8, 8]
    assert [_dims(i) for i in s.graph.input] == [["N", 96, 8, 8], ["N", "S", "S", 3]]
    assert t.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert s.graph.input[1].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    for out in s.graph.output:
        assert _dims(out)[0] == "N" and isinstance(_dims(out)[2], str)


def test_no_conv_group_depends_on_batch(ref_export):
    """Every Conv group is a channel count of the model, never a batch-folded N*C."""
    s = onnx.load(ref_export / "search.onnx")
    groups = set()
    for node in s.graph.node:
        if node.op_type == "Conv":
            groups.update(a.i for a in node.attribute if a.name == "group")
    channel_counts = {1, 16, 64, 96, 128, 144, 160, 192, 240, 256, 320, 384, 480, 576}
    assert groups and groups <= channel_counts


@pytest.fixture(scope="module")
def sessions(ref_export):
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return (
        ort.InferenceSession(str(ref_export / "template.onnx"), opts, providers=["CPUExecutionProvider"]),
        ort.InferenceSession(str(ref_export / "search.onnx"), opts, providers=["CPUExecutionProvider"]),
    )


@pytest.mark.parametrize("size", [256, 288])
def test_onnx_matches_pytorch(model, sessions, size):
    """onnxruntime at batches N = 1, 2, 3, 5 (the symbolic batch) against PyTorch, within FP32_BOUND.

    PyTorch runs once, on the batch of 5; the reference of each N is its first N items (the model treats the
    items of a batch independently to TORCH_REL_BOUND, tests/test_model.py, far below FP32_BOUND).
    """
    rng = np.random.default_rng(1000 + size)
    z = rng.integers(0, 256, (5, 127, 127, 3), dtype=np.uint8)
    x = rng.integers(0, 256, (5, size, size, 3), dtype=np.uint8)
    with torch.no_grad():
        ref_feats = model.template(normalise(z, "bgr"))
        ref_cls, ref_reg = model.track(ref_feats, normalise(x, "bgr"))
    t_sess, s_sess = sessions
    score = size // 16
    for n in (1, 2, 3, 5):
        (feats,) = t_sess.run(None, {"template": z[:n]})
        cls, reg = s_sess.run(None, {"template_features": feats, "search": x[:n]})
        assert cls.shape == (n, 1, score, score) and reg.shape == (n, 4, score, score)
        figures = case_figures(
            {"template_features": ref_feats[:n].numpy(), "cls": ref_cls[:n].numpy(), "reg": ref_reg[:n].numpy()},
            {"template_features": feats, "cls": cls, "reg": reg}, batch=n)
        assert worst([figures], STRIDE) <= FP32_BOUND, figures


def test_manifest_describes_the_export(ref_export, ref_ckpt):
    from ettrack.common.util import sha256_file
    from ettrack.runtime.manifest import load_manifest

    raw = json.loads((ref_export / "manifest.json").read_text())
    m = load_manifest(ref_export)
    assert raw["format_version"] == 1
    assert raw["checkpoint"]["sha256"] == sha256_file(ref_ckpt)
    assert raw["pixels"]["color"] == "bgr" and raw["pixels"]["dtype"] == "uint8" and raw["pixels"]["layout"] == "NHWC"
    assert raw["pixels"]["mean_rgb"] == [0.485, 0.456, 0.406] and raw["pixels"]["std_rgb"] == [0.229, 0.224, 0.225]
    assert raw["search_sizes"] == [256, 288] and raw["score_sizes"] == {"256": 16, "288": 18}
    assert raw["template_size"] == 127 and raw["stride"] == 16
    assert raw["tracker"]["window_influence"] == 0.225 and raw["tracker"]["penalty_k"] == 0.007
    assert raw["tracker"]["lr"] == 0.616 and raw["tracker"]["context_amount"] == 0.5
    assert set(raw["versions"]) >= {"torch", "onnx", "onnxruntime"}
    assert raw["exporter"] == {"api": "torch.onnx.export(dynamo=True)", "opset": 18}
    assert raw["parity"]["passed"] and raw["parity"]["max_abs"] <= FP32_BOUND
    assert raw["parity"]["tolerance"] == FP32_BOUND  # the exporter holds itself to the one fp32 bound
    assert {(c["batch"], c["search_size"]) for c in raw["parity"]["cases"]} == {(1, 256), (1, 288), (3, 256), (3, 288)}
    # the bound is in the network's units: reg (search px) counts divided by the stride it was multiplied by
    cases = raw["parity"]["cases"]
    assert raw["parity"]["max_abs"] == worst(cases, STRIDE)
    assert raw["parity"]["units"] == "template features, cls logits, reg / 16 (reg_max_abs in search px)"
    for role in ("template", "search"):
        assert raw["graphs"][role]["sha256"] == sha256_file(ref_export / raw["graphs"][role]["file"])
    assert [t.name for t in m.search.inputs] == ["template_features", "search"]
    assert [t.name for t in m.search.outputs] == ["cls", "reg"]
    assert m.search.inputs[1].shape == ("N", "S", "S", 3)
    # multiply-adds counted on the graphs: ~1.7 G per 256 search, more at 288, ~83 M per template
    assert 1.5e9 < raw["macs"]["search"]["256"]["total"] < 1.9e9
    assert raw["macs"]["search"]["288"]["total"] > raw["macs"]["search"]["256"]["total"]
    assert 5e7 < raw["macs"]["template"] < 1.2e8


def test_third_party_can_run_from_manifest_alone(ref_export):
    """Follow only manifest.json: crops in, score map out, with the documented grid."""
    raw = json.loads((ref_export / "manifest.json").read_text())
    g = raw["graphs"]
    t = ort.InferenceSession(str(ref_export / g["template"]["file"]), providers=["CPUExecutionProvider"])
    s = ort.InferenceSession(str(ref_export / g["search"]["file"]), providers=["CPUExecutionProvider"])
    z = np.zeros((1, raw["template_size"], raw["template_size"], 3), dtype=g["template"]["inputs"][0]["dtype"])
    x = np.zeros((1, raw["search_sizes"][0], raw["search_sizes"][0], 3), dtype=g["search"]["inputs"][1]["dtype"])
    (f,) = t.run([g["template"]["outputs"][0]["name"]], {g["template"]["inputs"][0]["name"]: z})
    outs = s.run([o["name"] for o in g["search"]["outputs"]],
                 {g["search"]["inputs"][0]["name"]: f, g["search"]["inputs"][1]["name"]: x})
    assert outs[0].shape[-1] == raw["score_sizes"][str(raw["search_sizes"][0])]


@pytest.fixture
def reuse_graphs(ref_export, monkeypatch):
    """run_export takes the session's ref_export graphs instead of tracing them again (conftest.reuse_graphs)."""
    conftest_reuse_graphs(monkeypatch, ref_export)


def test_failed_parity_fails_export_with_figures(ref_ckpt, tmp_path, reuse_graphs):
    """A parity figure over the tolerance fails the export, names the figures, and leaves no graphs behind."""
    message = (rf"onnxruntime disagrees with PyTorch by .* > {UNREACHABLE_BOUND:g} "
               r"\(template features, cls logits, reg / 16 .*; N=1 S=256: feat")
    # N=1 only (both search sizes): every case fails a bound no kernel pair meets, and the batch of 3 would add ~2x
    config = ExportConfig(ref_ckpt, tmp_path / "out", tolerance=UNREACHABLE_BOUND, verify_batches=(1,))
    with pytest.raises(ExportError, match=message):
        run_export(config, progress=lambda _m: None)
    assert not list((tmp_path / "out").glob("*.onnx")) and not (tmp_path / "out" / "manifest.json").exists()


def _run_cli(args):
    result = CliRunner().invoke(export_main, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def test_cli_missing_checkpoint(tmp_path):
    r = _run_cli([tmp_path / "none.pth", tmp_path / "out"])
    assert r.exit_code == 2 and "checkpoint not found" in r.output


def test_cli_empty_and_corrupt_checkpoint(tmp_path):
    empty = tmp_path / "empty.pth"
    empty.write_bytes(b"")
    r = _run_cli([empty, tmp_path / "out"])
    assert r.exit_code == 2 and "empty" in r.output
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"PK\x03\x04 truncated zip")
    r = _run_cli([bad, tmp_path / "out"])
    assert r.exit_code == 2 and "cannot read checkpoint" in r.output


def test_cli_wrong_architecture(tmp_path):
    path = tmp_path / "other.pth"
    torch.save({"state_dict": {"module.fc.weight": torch.zeros(2, 2)}}, path)
    r = _run_cli([path, tmp_path / "out"])
    assert r.exit_code == 2
    assert "missing keys 626" in r.output and "unexpected keys 1: fc.weight" in r.output


def test_cli_unwritable_output_folder(ref_ckpt, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("I am a file")
    r = _run_cli([ref_ckpt, blocker / "out"])
    assert r.exit_code == 2 and "cannot write to output folder" in r.output


def test_cli_export_no_verify(ref_ckpt, tmp_path, reuse_graphs):
    r = _run_cli([ref_ckpt, tmp_path / "out", "--no-verify"])
    assert r.exit_code == 0, r.output
    assert "[1/5] loading checkpoint" in r.output and "[5/5] writing" in r.output
    raw = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert raw["parity"] == {"skipped": True}
    assert (tmp_path / "out" / "template.onnx").is_file() and (tmp_path / "out" / "search.onnx").is_file()


def test_cli_too_many_paths(tmp_path):
    r = _run_cli([tmp_path / "a.pth", tmp_path / "b", tmp_path / "c"])
    assert r.exit_code == 2 and "expected [CHECKPOINT] OUT_DIR, got 3 paths" in r.output


def test_cli_default_needs_the_demo_weights(tmp_path, monkeypatch):
    import ettrack.model

    monkeypatch.setattr(ettrack.model, "DEMO_WEIGHTS", tmp_path / "not_installed.pth")
    r = _run_cli([tmp_path / "out"])
    assert r.exit_code == 2
    assert "no checkpoint given and the demo weights are not installed" in r.output and "Traceback" not in r.output


def test_checkpoint_note_reaches_the_manifest_and_the_tracker(ref_ckpt, tmp_path, reuse_graphs):
    """A checkpoint that says what it is (the demo weights do) says it in the manifest and in ettrack-track."""
    from ettrack.model import checkpoint_note, load_model, save_checkpoint
    from ettrack.runtime.cli import main as track_main

    noted = tmp_path / "noted.pth"
    save_checkpoint(load_model(ref_ckpt), noted, note="trained on synthetic data only")
    assert checkpoint_note(noted) == "trained on synthetic data only" and checkpoint_note(ref_ckpt) is None
    r = _run_cli([noted, tmp_path / "out", "--no-verify"])
    assert r.exit_code == 0, r.output
    assert "note: trained on synthetic data only" in r.output
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["checkpoint"]["note"] == (
        "trained on synthetic data only")
    t = CliRunner().invoke(track_main, ["--onnx", str(tmp_path / "out"), str(REPO / "runtime" / "data" / "orbit"),
                                        "--max-frames", "3", "--no-progress"])
    assert t.exit_code == 0, t.output
    assert "ettrack-track: note: trained on synthetic data only" in t.stderr
    # an export without a note says nothing of the kind
    r = _run_cli([ref_ckpt, tmp_path / "plain", "--no-verify"])
    assert "note:" not in r.output and "note" not in json.loads((tmp_path / "plain" / "manifest.json").read_text())["checkpoint"]
