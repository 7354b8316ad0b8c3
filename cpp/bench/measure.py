"""End-to-end speed of ettrack-track-cpp beside ettrack-track on one clip, interleaved (docs/cpp.md, "Measured").

Why interleaved: the machines these figures come from are shared, so their load drifts; running every tool once
per round, round after round, spreads that drift over all of them instead of favouring whichever ran in a quiet
minute. The clip's frames are decoded once beforehand and handed to every run as PNG files, so every tool sees
the same pixels, and each tool's "mean FPS" (its end line) counts the tracker's init/update calls only, decoding
excluded. The split (crops / network / decoding of the maps) comes from the C++ tool's ``--timing`` and from
the Python tracker's ``last_timing`` on the same frames.

    .venv/bin/python cpp/bench/measure.py --onnx EXPORT --clip ../shared/data/vot_bag --rounds 2 --json out.json
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from ettrack.common.cpu import cpu_model, features_summary
from ettrack.runtime import Tracker
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.loop import track_sequence
from ettrack.runtime.sources import list_images, read_capture

REPO = Path(__file__).resolve().parents[2]
TOOL = REPO / "build" / "cpp" / "ettrack-track-cpp"
PY_TOOL = Path(sys.executable).parent / "ettrack-track"
FPS = re.compile(r"mean FPS ([0-9.]+)")
SPLIT = re.compile(r"crops ([0-9.]+), network ([0-9.]+), decoding ([0-9.]+)")


def decode(clip: Path, out: Path) -> tuple[list, tuple]:
    """The clip's frames (a video in the folder, else img/ or the folder's images) as PNG files in ``out``."""
    videos = sorted(clip.glob("*.avi")) + sorted(clip.glob("*.mp4"))
    frames = []
    if videos:
        cap = cv2.VideoCapture(str(videos[0]))
        while (f := read_capture(cap)) is not None:
            frames.append(f)
        cap.release()
    else:
        frames = [cv2.imread(str(p)) for p in list_images(clip / "img" if (clip / "img").is_dir() else clip)]
    for i, f in enumerate(frames):
        cv2.imwrite(str(out / f"{i + 1:05d}.png"), f)
    return frames, read_init_file(clip / "groundtruth_rect.txt")


def run_tool(cmd: list[str]) -> dict:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed: {r.stderr.strip()[-500:]}")
    out = {"fps": float(FPS.search(r.stdout).group(1)), "wall_s": round(wall, 2)}
    split = SPLIT.search(r.stderr)
    if split:
        out.update(crops_ms=float(split.group(1)), network_ms=float(split.group(2)), decode_ms=float(split.group(3)))
    return out


def python_split(onnx: Path, frames: list, box: tuple, precision: str, threads: int) -> dict:
    """The Python tracker on OpenVINO on the same frames: update time and where it goes (``last_timing``)."""
    tracker = Tracker.from_export(onnx, backend="openvino", precision=precision, threads=threads, verify=False)
    upd, pre, net, post = [], [], [], []
    for rec in track_sequence(tracker, frames, [box]):
        if rec.scores is not None:
            upd.append(rec.seconds * 1e3)
            pre.append(rec.timing.pre_s * 1e3)
            net.append(rec.timing.network_s * 1e3)
            post.append(rec.timing.post_s * 1e3)
    med = statistics.median
    return {"fps": round(len(upd) / (sum(upd) / 1e3), 2), "update_ms": med(upd), "crops_ms": med(pre),
            "network_ms": med(net), "decode_ms": med(post)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--onnx", type=Path, required=True)
    ap.add_argument("--clip", type=Path, required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--precision", action="append", default=None, help="OpenVINO precisions (default: fp32)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    precisions = a.precision or ["fp32"]
    rows: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        frames, box = decode(a.clip, folder)
        bbox = ",".join(repr(float(v)) for v in box)
        common = [str(folder), "--bbox", bbox, "--threads", str(a.threads)]
        for r in range(a.rounds):
            for p in precisions:
                rows.setdefault(f"cpp openvino {p}", []).append(
                    run_tool([str(TOOL), "--onnx", str(a.onnx), *common, "--precision", p, "--timing"]))
                rows.setdefault(f"python openvino {p}", []).append(
                    run_tool([str(PY_TOOL), "--onnx", str(a.onnx), *common, "--backend", "openvino",
                              "--precision", p, "--no-progress"]))
                rows.setdefault(f"python openvino {p} (API split)", []).append(
                    python_split(a.onnx, frames, box, p, a.threads))
            rows.setdefault("python onnxruntime fp32", []).append(
                run_tool([str(PY_TOOL), "--onnx", str(a.onnx), *common, "--no-progress"]))
            print(f"round {r + 1}/{a.rounds} done", file=sys.stderr)
    report = {"cpu": cpu_model(), "features": features_summary(), "clip": str(a.clip), "frames": len(frames),
              "threads": a.threads, "rounds": rows}
    text = json.dumps(report, indent=2)
    print(text)
    if a.json:
        a.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
