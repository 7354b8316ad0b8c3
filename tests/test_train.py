"""ettrack.train: the synthetic generator and its crops, label assignment, losses and the training loop.

Training itself is not tested here (it takes hours); a few steps on tiny
batches show that the loop, the losses, the checkpoints and resuming work.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ettrack.common.errors import EttrackError  # noqa: E402
from ettrack.common.params import TrackerParams  # noqa: E402
from ettrack.model import load_model  # noqa: E402
from ettrack.runtime import crop as rt_crop  # noqa: E402
from ettrack.runtime import track_math as rt_math  # noqa: E402
from ettrack.train import synthetic, targets  # noqa: E402
from ettrack.train.train import TrainConfig, latest_checkpoint, lr_at, train  # noqa: E402

from .bounds import (  # noqa: E402
    DEMO_PEAK_IOU_MIN,
    DEMO_SIZE_BIAS_LOG_MAX,
    DEMO_SIZE_SLOPE_MIN,
    DEMO_SUCCESS50_MIN,
    F32_FEW_ULPS,
    FP16_FILE_RATIO_MAX,
    FP16_WEIGHTS_REL,
    RESUME_WEIGHTS_ABS,
    SIGMOID_20_TAIL,
)

torch.set_num_threads(1)

MAGENTA = (255, 0, 255)
SOLID = synthetic.PairConfig(
    solid_colour=MAGENTA, photometric=0.0, blur_prob=0.0, noise=0.0, gray_prob=0.0, occlusion_prob=0.0,
    shapes=("rect",),  # no thin tips that a downscaling crop may skip
)


def _colour_bbox(img: np.ndarray, colour=MAGENTA) -> np.ndarray | None:
    """x1, y1, x2, y2 (exclusive) of the pixels that have exactly ``colour``."""
    m = np.all(img == np.asarray(colour, np.uint8), axis=2)
    if not m.any():
        return None
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], dtype=np.float64)


# ----------------------------------------------------------------------------- crops


def test_search_side_is_the_trackers_and_jitter_scales_it():
    params = TrackerParams()
    rng = np.random.default_rng(1)
    for _ in range(200):
        w, h = (float(v) for v in rng.uniform(3, 300, 2))
        for inst in (256, 288):
            cfg = synthetic.PairConfig(search_size=inst)
            _, side = rt_math.search_geometry(np.array([[w, h]]), params, inst)
            assert synthetic.search_side(w, h, cfg) == int(side[0])
            j = float(rng.uniform(0.6, 1.4))
            assert abs(synthetic.search_side(w, h, cfg, j) - int(side[0]) * j) <= 0.5 * j + 0.5


def test_box_to_crop_maps_pixels_where_the_resize_puts_them():
    frame = np.zeros((100, 120, 3), np.uint8)
    frame[30:50, 40:70] = 255  # box x1=40, y1=30, x2=70, y2=50
    center, side = (57.3, 41.8), 48
    crop = rt_crop.crop_patch(frame, center, side, 96, (0, 0, 0))  # x2 upsampling: edges are exact-ish
    box = synthetic.box_to_crop((40, 30, 70, 50), center, side, 96)
    m = crop[..., 0] >= 128
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    assert np.allclose([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], box, atol=1.0)


# ----------------------------------------------------------------------------- generator


def test_make_pair_is_deterministic_and_shaped():
    a = synthetic.make_pair(synthetic.pair_rng(5, (7, 0)))
    b = synthetic.make_pair(synthetic.pair_rng(5, (7, 0)))
    c = synthetic.make_pair(synthetic.pair_rng(5, (7, 1)))
    t, s, box = a
    assert t.shape == (127, 127, 3) and s.shape == (256, 256, 3) and t.dtype == s.dtype == np.uint8
    assert box.shape == (4,) and box.dtype == np.float64
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[1], c[1])


def test_pair_boxes_are_where_the_target_is():
    for i in range(12):
        p = synthetic.sample_pair(synthetic.pair_rng(11, i), SOLID)
        # the template is centred on the target (up to the template jitter and the crop's rounding)
        tb = p.template_box
        centre = np.array([(tb[0] + tb[2]) / 2, (tb[1] + tb[3]) / 2])
        tw, th = p.frame_boxes[0, 2] - p.frame_boxes[0, 0], p.frame_boxes[0, 3] - p.frame_boxes[0, 1]
        t_side = int(rt_math.template_side(np.array([[tw, th]]), SOLID.context)[0]) * (1 - SOLID.template_scale)
        tol = SOLID.template_shift * (1 + SOLID.template_scale) + 127 / t_side + 1e-6
        assert np.all(np.abs(centre - 63.5) <= tol), (i, centre)
        # context 0.5: the target fills about 127 / (1 + context-ish) of the template
        assert 0.25 * 127 < math.sqrt((tb[2] - tb[0]) * (tb[3] - tb[1])) < 0.8 * 127
        # the search box lies inside the crop, within the shift range of the centre
        sb = p.search_box
        assert np.all(sb >= 0) and np.all(sb <= 256), (i, sb)
        sc = np.array([(sb[0] + sb[2]) / 2, (sb[1] + sb[3]) / 2])
        assert np.all(np.abs(sc - 128) <= SOLID.shift + 2)
        # ... and where the target's pixels are, in both crops (bilinear edges blur over ~1 frame pixel)
        for crop, box, frame_box in ((p.template, tb, p.frame_boxes[0]), (p.search, sb, p.frame_boxes[1])):
            found = _colour_bbox(crop)
            assert found is not None, i
            f = (box[2] - box[0]) / (frame_box[2] - frame_box[0])  # crop px per frame px
            tol = 1.0 + 2.0 * max(1.0, f)
            assert np.all(found[:2] >= box[:2] - 1.0) and np.all(found[2:] <= box[2:] + 1.0), (i, found, box)
            assert np.all(np.abs(found - box) <= tol), (i, found, box, tol)


@pytest.mark.parametrize("kind", synthetic.NEGATIVE_KINDS)
def test_negative_pairs_hide_the_target_and_keep_the_crop_geometry(kind):
    for i in range(6):
        p = synthetic.sample_pair(synthetic.pair_rng(11, i), SOLID, kind)
        assert p.negative == kind
        assert _colour_bbox(p.template) is not None, (kind, i)  # the template shows the target ...
        assert _colour_bbox(p.search) is None, (kind, i)  # ... the search crop has none of its pixels
        sb = p.search_box  # the crop is still taken where the target would be, with the positives' shift range
        sc = np.array([(sb[0] + sb[2]) / 2, (sb[1] + sb[3]) / 2])
        assert np.all(np.abs(sc - 128) <= SOLID.shift + 2), (kind, i, sb)
    with pytest.raises(ValueError, match="unknown negative kind"):
        synthetic.sample_pair(synthetic.pair_rng(11, 0), SOLID, "nothing")


def test_negative_batches_keep_the_positive_pairs_and_label_the_rest_negative():
    from ettrack.train.train import PairBatches

    plain = PairBatches(4, 6, 3, SOLID)[1]
    mixed = PairBatches(4, 6, 3, SOLID, negatives=4)[1]
    # the positive pairs are the ones a run without negatives draws: earlier stages are unchanged
    assert np.array_equal(plain["x"][:2], mixed["x"][:2]) and np.array_equal(plain["cls"][:2], mixed["cls"][:2])
    assert mixed["positive"].tolist() == [True, True, False, False, False, False]
    # four negatives of step 1 are the four kinds in turn, each an all-negative map with no regression target
    neg = mixed["cls"][2:]
    assert not neg.any() and not mixed["reg_weight"][2:].any() and mixed["cls"][:2].any()
    kinds = {synthetic.NEGATIVE_KINDS[(1 + j) % 4] for j in range(2, 6)}
    assert kinds == set(synthetic.NEGATIVE_KINDS)


def test_write_clip_is_deterministic_and_its_boxes_are_the_drawn_object(tmp_path):
    gt = synthetic.write_clip(tmp_path / "a", 3, frames=6, size=(120, 160), solid_colour=MAGENTA, ext=".png",
                              occlusion=False, distractors=2)
    synthetic.write_clip(tmp_path / "b", 3, frames=6, size=(120, 160), solid_colour=MAGENTA, ext=".png",
                         occlusion=False, distractors=2)
    lines = (tmp_path / "a" / "groundtruth_rect.txt").read_text().splitlines()
    assert lines == (tmp_path / "b" / "groundtruth_rect.txt").read_text().splitlines()
    assert len(lines) == 6 and gt.shape == (6, 4)
    for i, line in enumerate(lines):
        x, y, w, h = (int(v) for v in line.split(","))
        img = cv2.imread(str(tmp_path / "a" / "img" / f"{i + 1:04d}.png"))
        assert np.array_equal(img, cv2.imread(str(tmp_path / "b" / "img" / f"{i + 1:04d}.png")))
        assert np.array_equal(_colour_bbox(img), [x, y, x + w, y + h]), i
    # with an occluder, the object's visible pixels stay inside its box
    synthetic.write_clip(tmp_path / "c", 4, frames=40, size=(120, 160), solid_colour=MAGENTA, ext=".png")
    for i, line in enumerate((tmp_path / "c" / "groundtruth_rect.txt").read_text().splitlines()):
        x, y, w, h = (int(v) for v in line.split(","))
        found = _colour_bbox(cv2.imread(str(tmp_path / "c" / "img" / f"{i + 1:04d}.png")))
        if found is not None:
            assert found[0] >= x and found[1] >= y and found[2] <= x + w and found[3] <= y + h, i


def test_clip_and_pair_streams_differ():
    a = np.random.default_rng([synthetic.CLIP_STREAM, 0]).random(4)
    b = synthetic.pair_rng(0, 0).random(4)
    assert not np.allclose(a, b)


_WITHOUT_SKIMAGE = """
import hashlib, sys
sys.modules["skimage"] = None  # what a base install without the train extra meets: import skimage fails
from ettrack.train import synthetic as s
assert not s.photos_available() and s.load_photos() == ()
p = s.make_pair(s.pair_rng(2, 0))
assert p[0].shape == (127, 127, 3) and p[1].shape == (256, 256, 3)
print(hashlib.sha256(b"".join(x.tobytes() for x in p)).hexdigest())
"""


def _pair_digest(pair) -> str:
    import hashlib

    return hashlib.sha256(b"".join(x.tobytes() for x in pair)).hexdigest()


def test_generator_without_skimage_falls_back_to_procedural_textures():
    """The graceful fallback run for real (skimage unimportable in a fresh interpreter): deterministic, and with
    skimage installed here a different stream from the photographs' (which is why the CLI and the log say which)."""
    import subprocess
    import sys

    runs = [subprocess.run([sys.executable, "-c", _WITHOUT_SKIMAGE], capture_output=True, text=True, check=True)
            for _ in range(2)]
    assert runs[0].stdout == runs[1].stdout and len(runs[0].stdout.strip()) == 64
    if synthetic.photos_available():
        assert runs[0].stdout.strip() != _pair_digest(synthetic.make_pair(synthetic.pair_rng(2, 0)))


def test_synthetic_reexports_the_split_modules():
    """``ettrack.train.synthetic`` is the one import other packages and tests use: every name it lists is the
    object of the module that now defines it (render, pairs, clips), so a pair or clip is drawn by one code."""
    from ettrack.train import clips, pairs, render

    homes = {n: m for m in (render, pairs, clips) for n in m.__all__}
    for name in synthetic.__all__:
        if name != "main":
            assert getattr(synthetic, name) is getattr(homes[name], name), name
    assert set(homes) - set(synthetic.__all__) <= {"appearance", "uniquify", "photometric_jitter", "blur",
                                                   "add_noise", "uniform_log"}


@pytest.mark.parametrize("argv, message", [
    (["--size", "360"], "expected HEIGHTxWIDTH"),
    (["--size", "8x8"], "too small"),
    (["--count", "0"], "at least 1"),
    (["--frames", "many"], "at least 1"),
])
def test_clip_cli_refuses_bad_arguments_in_one_line(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        synthetic.main([str(tmp_path / "out"), *argv])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_clip_cli_names_an_unwritable_output_in_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    assert synthetic.main([str(tmp_path / "file" / "out"), "--count", "1", "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "cannot write the clips to" in err and len(err.strip().splitlines()) == 1


def test_skimage_photos_when_installed():
    pytest.importorskip("skimage")
    photos = synthetic.load_photos()
    assert len(photos) >= 10
    assert all(p.dtype == np.uint8 and p.ndim == 3 and p.shape[2] == 3 for p in photos)


# ----------------------------------------------------------------------------- targets and losses


def test_grid_is_the_trackers():
    gx, gy = targets.grid_points(16, 256, 16)
    rx, ry = rt_math.score_grid(16, 256, 16)
    assert np.array_equal(gx, rx) and np.array_equal(gy, ry)
    assert gx[0, 0] == 0 and gx[0, 15] == 240 and gx[0, 8] == 128


def test_cls_label_hand_examples():
    lab = targets.cls_label((96, 96, 160, 160))  # centre (128, 128) = cell (8, 8)
    assert lab.shape == (16, 16) and lab.dtype == np.float32
    assert sorted(zip(*np.nonzero(lab), strict=True)) == [(7, 8), (8, 7), (8, 8), (8, 9), (9, 8)]
    lab = targets.cls_label((104, 104, 168, 168))  # centre (136, 136): the corner of four cells
    assert sorted(zip(*np.nonzero(lab), strict=True)) == [(8, 8), (8, 9), (9, 8), (9, 9)]
    lab = targets.cls_label((20, 40, 60, 80))  # centre (40, 60), row = (60-128)/16+8 = 3.75, col 2.5
    assert lab.sum() >= 1 and all(abs(r * 16 - 60) + abs(c * 16 - 40) <= 16 for r, c in zip(*np.nonzero(lab), strict=True))


def test_reg_label_hand_examples():
    reg, weight = targets.reg_label((96, 96, 160, 160))
    assert reg.shape == (4, 16, 16) and weight.shape == (16, 16)
    assert reg[:, 8, 8].tolist() == [32, 32, 32, 32]
    assert reg[:, 7, 9].tolist() == [48, 16, 16, 48]  # gx = 144, gy = 112
    assert sorted(zip(*np.nonzero(weight), strict=True)) == [(r, c) for r in (7, 8, 9) for c in (7, 8, 9)]  # 96 is on the edge
    t = targets.make_targets(np.array([[96, 96, 160, 160], [-5, -5, 10, 10], [0, 0, 10, 10]], np.float32))
    assert t["cls"].shape == (3, 16, 16) and t["reg"].shape == (3, 4, 16, 16) and t["reg_weight"].shape == (3, 16, 16)
    assert np.array_equal(t["reg"][0], reg) and np.array_equal(t["reg_weight"][0], weight)
    assert t["reg_weight"][1].sum() == 1 and t["reg_weight"][1, 0, 0] == 1  # only the grid point (0, 0)
    assert t["reg"][1, :, 0, 0].tolist() == [5, 5, 10, 10]
    assert t["reg_weight"][2].sum() == 0  # (0, 0) lies on the box's edge: not inside


def test_weighted_bce_hand_examples():
    label = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    assert torch.isclose(targets.weighted_bce(torch.zeros(1, 4), label), torch.tensor(math.log(2)))
    good = torch.tensor([[20.0, -20.0, -20.0, -20.0]])
    assert targets.weighted_bce(good, label) < SIGMOID_20_TAIL  # -log sigmoid(20) = log1p(exp(-20)) = 2.06e-9
    # positives and negatives weigh the same whatever their numbers: one wrong positive costs as much as 3 wrong negatives
    bad_pos = torch.tensor([[-20.0, -20.0, -20.0, -20.0]])
    bad_neg = torch.tensor([[20.0, 20.0, 20.0, 20.0]])
    assert torch.isclose(targets.weighted_bce(bad_pos, label), targets.weighted_bce(bad_neg, label), rtol=F32_FEW_ULPS)
    # no positive at all: half the negatives' BCE (Ocean)
    none = targets.weighted_bce(torch.zeros(1, 4), torch.zeros(1, 4))
    assert torch.isclose(none, torch.tensor(0.5 * math.log(2)))


def test_hard_negative_bce_hand_examples():
    # the k largest logits of each map, BCE toward 0 = softplus: one peak of 5 among zeros, k = 2
    maps = torch.zeros(2, 1, 4, 4)
    maps[0, 0, 1, 2] = 5.0
    want = (math.log1p(math.exp(5.0)) + 3 * math.log(2)) / 4  # the peak, then zeros (softplus(0) = log 2)
    assert torch.isclose(targets.hard_negative_bce(maps, k=2), torch.tensor(want), rtol=F32_FEW_ULPS)
    # only the top k count: lowering a cell outside them changes nothing
    lowered = maps.clone()
    lowered[0, 0, 3, 3] = -30.0
    assert torch.equal(targets.hard_negative_bce(lowered, k=2), targets.hard_negative_bce(maps, k=2))
    # no negative pair in the batch: a zero that still has a graph
    empty = torch.zeros(0, 1, 4, 4, requires_grad=True)
    assert float(targets.hard_negative_bce(empty).detach()) == 0.0 and targets.hard_negative_bce(empty).requires_grad


def test_iou_loss_hand_examples():
    t = torch.tensor([[2.0, 3.0, 4.0, 5.0]])
    assert targets.iou_loss(t.clone(), t) == 0
    p, q = torch.tensor([[1.0, 1.0, 1.0, 1.0]]), torch.tensor([[2.0, 2.0, 2.0, 2.0]])
    # I = 2*2 = 4, U = 16 + 4 - 4 = 16: -log(5/17)
    assert torch.isclose(targets.iou_loss(p, q), torch.tensor(-math.log(5 / 17)))
    # (B,4,S,S) form: only the valid points count; none valid gives 0 and still a graph
    pred = torch.full((1, 4, 2, 2), 3.0, requires_grad=True)
    target = torch.full((1, 4, 2, 2), 3.0)
    target[0, :, 0, 0] = 1.0
    w = torch.tensor([[[0.0, 1.0], [1.0, 1.0]]])
    assert targets.reg_iou_loss(pred, target, w) == 0
    zero = targets.reg_iou_loss(pred, target, torch.zeros(1, 2, 2))
    zero.backward()
    assert zero == 0 and pred.grad is not None


def test_lr_schedule():
    cfg = TrainConfig(steps=100, warmup_steps=10, warmup_lr=0.001, lr=0.01, final_lr=0.0001)
    assert math.isclose(lr_at(0, cfg), 0.001) and math.isclose(lr_at(10, cfg), 0.01)
    assert math.isclose(lr_at(99, cfg), 0.0001)
    lrs = [lr_at(s, cfg) for s in range(100)]
    assert all(a <= b for a, b in zip(lrs[:10], lrs[1:11], strict=True)) and all(a >= b for a, b in zip(lrs[10:], lrs[11:], strict=False))
    cos = TrainConfig(steps=100, warmup_steps=10, schedule="cosine", final_lr=0.0001)
    assert math.isclose(lr_at(99, cos), 0.0001) and math.isclose(lr_at(10, cos), cos.lr)


# ----------------------------------------------------------------------------- the loop


def _cfg(out, **kw) -> TrainConfig:
    base = dict(out_dir=str(out), steps=3, batch_size=2, warmup_steps=1, checkpoint_every=2, log_every=1,
                val_pairs=2, threads=1, progress=False, seed=3)
    base.update(kw)
    return TrainConfig(**base)


def test_training_with_negative_pairs_validates_the_absence_separation(tmp_path):
    out = train(_cfg(tmp_path / "neg", steps=2, batch_size=4, negatives=0.25, val_pairs=4))
    val = out["final_val"]
    assert math.isfinite(out["final_running"]["loss"])
    # one negative of four validation pairs: the AUROC of the crop's largest logit, positives over negatives
    assert 0.0 <= val["val_neg_auroc"] <= 1.0 and val["val_neg_max_logit"] < val["val_pos_max_logit"] + 100
    with pytest.raises(EttrackError, match="negatives"):
        _cfg(tmp_path / "bad", negatives=1.5).negative_pairs()


def test_training_steps_checkpoint_and_resume(tmp_path):
    # an uninterrupted run of 3 steps
    full = train(_cfg(tmp_path / "full"))
    assert full["steps"] == 3 and full["pairs_seen"] == 6
    for key in ("loss", "cls", "reg"):
        assert math.isfinite(full["final_running"][key])
    model = load_model(tmp_path / "full" / "weights.pth")  # strict, official format
    assert not model.training
    log = json.loads((tmp_path / "full" / "train_log.json").read_text())
    assert [r["step"] for r in log["records"]] == [1, 2, 3]
    assert [v["step"] for v in log["val"]] == [2, 3]
    assert json.loads((tmp_path / "full" / "summary.json").read_text())["steps"] == 3
    ckpt = latest_checkpoint(tmp_path / "full")
    assert ckpt is not None and ckpt.name == "step_0000003.pth"
    load_model(ckpt)  # resumable checkpoints are official-format checkpoints too

    # the same run, stopped after 2 steps and resumed
    stopped = train(_cfg(tmp_path / "split", stop_after=2))
    assert stopped["stopped"] and stopped["steps"] == 2
    assert not (tmp_path / "split" / "weights.pth").exists()
    assert latest_checkpoint(tmp_path / "split").name == "step_0000002.pth"
    resumed = train(_cfg(tmp_path / "split"))
    assert resumed["steps"] == 3 and resumed["resumed_at"] == [2]
    log = json.loads((tmp_path / "split" / "train_log.json").read_text())
    assert [r["step"] for r in log["records"]] == [1, 2, 3]

    # resuming replays the same batches: the weights are those of the uninterrupted run
    a = torch.load(tmp_path / "full" / "weights.pth", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "split" / "weights.pth", weights_only=True)["state_dict"]
    assert a.keys() == b.keys()
    worst = max(float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point())
    assert worst < RESUME_WEIGHTS_ABS, worst

    # a finished run does nothing more
    again = train(_cfg(tmp_path / "split"))
    assert again["steps"] == 3


def test_scale_jitter_and_shift_reach_the_pairs():
    cfg = TrainConfig(scale_jitter=0.35, shift=20.0).pair_config()
    assert cfg.scale_jitter == 0.35 and cfg.shift == 20.0
    assert TrainConfig().pair_config().scale_jitter == synthetic.PairConfig().scale_jitter


def test_recipe_stages_chain():
    from ettrack.train.recipe import demo_stages

    s1, s2, s3 = demo_stages("OUT", threads=2)
    assert s1.init_checkpoint is None and s2.init_checkpoint == str(Path("OUT") / "stage1" / "weights.pth")
    assert s3.init_checkpoint == str(Path("OUT") / "stage2" / "weights.pth")
    assert len({s1.seed, s2.seed, s3.seed}) == 3  # every stage sees new pairs, not an earlier stage's again
    assert s2.scale_jitter > s1.scale_jitter and s1.batch_size == s2.batch_size == s3.batch_size == 16
    # negatives only in stage 3: one of each kind in every batch of 16
    assert s1.negative_pairs() == s2.negative_pairs() == 0 and s3.negative_pairs() == len(synthetic.NEGATIVE_KINDS)


def test_ship_writes_float16_with_the_demo_note(tmp_path):
    from ettrack.model import DEMO_NOTE, ETTrack, checkpoint_note, save_checkpoint
    from ettrack.train.recipe import ship

    torch.manual_seed(0)
    model = ETTrack().eval()
    save_checkpoint(model, tmp_path / "fp32.pth")
    figures = ship(tmp_path / "fp32.pth", tmp_path / "demo.pth", check_pairs=2)
    state = torch.load(tmp_path / "demo.pth", weights_only=True)["state_dict"]
    assert all(v.dtype == torch.float16 for v in state.values() if v.is_floating_point())
    assert (tmp_path / "demo.pth").stat().st_size < FP16_FILE_RATIO_MAX * (tmp_path / "fp32.pth").stat().st_size
    assert checkpoint_note(tmp_path / "demo.pth") == DEMO_NOTE and checkpoint_note(tmp_path / "fp32.pth") is None
    shipped = load_model(tmp_path / "demo.pth")  # strict; float16 values in the float32 model
    assert all(p.dtype == torch.float32 for p in shipped.parameters())
    # float16 keeps ~3 decimal digits: the outputs move by about that much, and the figures say so
    assert 0 < figures["reg_max_rel"] < FP16_WEIGHTS_REL and figures["cls_max_abs"] < FP16_WEIGHTS_REL
    assert json.loads((tmp_path / "demo.json").read_text()) == figures


def test_half_refuses_values_beyond_float16(tmp_path):
    from ettrack.model import ETTrack, save_checkpoint

    model = ETTrack()
    with torch.no_grad():
        model.reg_pred_head.bbox_pred.bias[0] = 1e6
    with pytest.raises(ValueError, match="float16"):
        save_checkpoint(model, tmp_path / "x.pth", half=True)


def test_shipped_demo_weights_measure_size():
    """The fix of the recipe's stage 2, checked on the shipped weights: the box head measures size.

    Measured: slope 0.538, bias +0.050 (log), peak IoU 0.710, success@0.5 0.917 (the stage-3 weights; stage 2's:
    0.584, +0.068, 0.722, 0.917; stage 1 alone: slope -0.012).
    """
    from ettrack.model import DEMO_WEIGHTS
    from ettrack.train.diagnose import size_response

    r = size_response(load_model(DEMO_WEIGHTS), pairs=48)
    assert r["size_slope"] > DEMO_SIZE_SLOPE_MIN and abs(r["size_bias_log"]) < DEMO_SIZE_BIAS_LOG_MAX, r
    assert r["peak_iou"] > DEMO_PEAK_IOU_MIN and r["success50"] > DEMO_SUCCESS50_MIN, r


def test_train_commands_refuse_a_missing_checkpoint_in_one_line(tmp_path, capsys):
    """train, recipe --ship-only and diagnose: the user's error is one line and exit 2 (run_cli), no traceback."""
    from ettrack.train import diagnose, recipe
    from ettrack.train import train as train_module

    missing = str(tmp_path / "missing.pth")
    calls = [
        (train_module.main, ["--out", str(tmp_path / "run"), "--init", missing, "--steps", "1", "--no-progress"]),
        (recipe.main, ["--out", str(tmp_path / "recipe"), "--ship-only", missing]),
        (diagnose.main, [missing]),
    ]
    for main, argv in calls:
        assert main(argv) == 2, main.__module__
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "checkpoint not found" in err and missing in err, err
