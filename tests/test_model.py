"""The PyTorch model: architecture, checkpoint loading, and parity with the reference outputs.

Parity and batching (held to tests.bounds.TORCH_REL_BOUND: PyTorch against PyTorch, relative to each output's
scale) need ../shared's reference checkpoint and outputs; checkpoint loading and its errors run on the shipped
demo weights.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ettrack.model import DEMO_WEIGHTS, CheckpointError, ETTrack, load_model, read_state_dict, save_checkpoint  # noqa: E402

from .bounds import TORCH_REL_BOUND, rel_max_abs  # noqa: E402
from .conftest import FIXTURES, SHARED, need  # noqa: E402


@pytest.fixture(scope="module")
def model(ref_ckpt):
    return load_model(ref_ckpt)


@pytest.fixture(scope="module")
def demo_model():
    return load_model(DEMO_WEIGHTS)


@pytest.fixture(scope="module")
def ref_io():
    return dict(np.load(need(FIXTURES / "ref_io.npz")))


def test_state_dict_keys_and_shapes_match_official():
    ref = json.loads(need(SHARED / "et_tracker_state_dict_keys.json").read_text())["keys"]
    sd = ETTrack().state_dict()
    assert list(sd) == list(ref)
    for k, v in sd.items():
        assert list(v.shape) == ref[k]["shape"], k
        assert str(v.dtype).replace("torch.", "") == ref[k]["dtype"], k


def test_loaded_model_is_eval_and_cpu(demo_model):
    assert not demo_model.training
    assert all(p.device.type == "cpu" for p in demo_model.parameters())


def test_backbone_matches_reference_zf(model, ref_io):
    with torch.no_grad():
        zf = model.backbone_net(torch.from_numpy(ref_io["z"]))
    assert rel_max_abs(ref_io["zf"], zf.numpy()) <= TORCH_REL_BOUND


@pytest.mark.parametrize("size", [256, 288])
def test_forward_matches_reference(model, ref_io, size):
    x = ref_io["x"] if size == 256 else ref_io["x288"]
    with torch.no_grad():
        cls, reg = model(torch.from_numpy(ref_io["z"]), torch.from_numpy(x))
        feats = model.template(torch.from_numpy(ref_io["z"]))
        cls2, reg2 = model.track(feats, torch.from_numpy(x))
    assert cls.shape == ref_io[f"cls{size}"].shape and reg.shape == ref_io[f"reg{size}"].shape
    assert rel_max_abs(ref_io[f"cls{size}"], cls.numpy()) <= TORCH_REL_BOUND
    assert rel_max_abs(ref_io[f"reg{size}"], reg.numpy()) <= TORCH_REL_BOUND
    assert torch.equal(cls, cls2) and torch.equal(reg, reg2)


def test_batch_of_three_equals_three_singles(model, ref_io):
    torch.manual_seed(0)
    z = torch.from_numpy(ref_io["z"]).repeat(3, 1, 1, 1) + 0.1 * torch.randn(3, 3, 127, 127)
    x = torch.from_numpy(ref_io["x"]).repeat(3, 1, 1, 1) + 0.1 * torch.randn(3, 3, 256, 256)
    with torch.no_grad():
        cls, reg = model(z, x)
        for i in range(3):
            c, r = model(z[i : i + 1], x[i : i + 1])
            assert rel_max_abs(c.numpy(), cls[i : i + 1].numpy()) <= TORCH_REL_BOUND
            assert rel_max_abs(r.numpy(), reg[i : i + 1].numpy()) <= TORCH_REL_BOUND


def test_both_checkpoint_formats_load(tmp_path, demo_model):
    model = demo_model
    bare = tmp_path / "bare.pth"
    torch.save(model.state_dict(), bare)
    wrapped = tmp_path / "wrapped.pth"
    save_checkpoint(model, wrapped, epoch=35)
    raw = torch.load(wrapped, weights_only=True)
    assert all(k.startswith("module.") for k in raw["state_dict"]) and raw["epoch"] == 35
    for path in (bare, wrapped):
        loaded = load_model(path)
        for (k, a), b in zip(loaded.state_dict().items(), model.state_dict().values(), strict=True):
            assert torch.equal(a, b), k


def test_wrong_architecture_names_missing_and_unexpected_keys(tmp_path, demo_model):
    sd = demo_model.state_dict()
    del sd["cls_branch_2.K"], sd["reg_pred_head.bbox_pred.bias"]
    sd["extra_head.weight"] = torch.zeros(3)
    path = tmp_path / "other.pth"
    torch.save({"state_dict": sd}, path)
    with pytest.raises(CheckpointError) as e:
        load_model(path)
    msg = str(e.value)
    assert "missing keys 2: cls_branch_2.K, reg_pred_head.bbox_pred.bias" in msg
    assert "unexpected keys 1: extra_head.weight" in msg


def test_wrong_architecture_counts_many_keys_and_shapes(tmp_path, demo_model):
    sd = {f"backbone.layer{i}.weight": torch.zeros(1) for i in range(40)}
    path = tmp_path / "resnet.pth"
    torch.save(sd, path)
    with pytest.raises(CheckpointError) as e:
        load_model(path)
    assert "missing keys 626:" in str(e.value) and "unexpected keys 40:" in str(e.value)
    assert "(35 more)" in str(e.value)
    sd = demo_model.state_dict()
    sd["cls_branch_2.K"] = torch.zeros(5, 256)
    torch.save(sd, path)
    with pytest.raises(CheckpointError, match=r"wrong shape 1: cls_branch_2.K \(5, 256\) vs \(4, 256\)"):
        load_model(path)


def test_missing_empty_corrupt_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_model(tmp_path / "nope.pth")
    empty = tmp_path / "empty.pth"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        load_model(empty)
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"\x00\x01 not a checkpoint" * 100)
    with pytest.raises(CheckpointError, match="is not a PyTorch checkpoint"):  # named before torch.load sees it
        load_model(garbage)
    not_sd = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], not_sd)
    with pytest.raises(CheckpointError, match="no state dict"):
        load_model(not_sd)


class _Evil:
    def __reduce__(self):
        return (print, ("code ran",))


def test_pickled_code_is_refused(tmp_path):
    """weights_only=True: a checkpoint carrying arbitrary objects is not executed."""
    path = tmp_path / "evil.pth"
    torch.save({"state_dict": {}, "payload": _Evil()}, path)
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        read_state_dict(path)
