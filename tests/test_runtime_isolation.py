"""The runtime (ettrack.runtime) runs on onnxruntime alone: no torch, no onnx, no ettrack.model/export."""

from __future__ import annotations

import ast
import json
import subprocess
import sys

from .conftest import REPO

RUNTIME = REPO / "runtime"
# Top-level modules the runtime must not import; ``onnxruntime`` is a different top-level name.
FORBIDDEN_ROOTS = ("torch", "onnx", "onnxscript", "onnx_ir")
FORBIDDEN_PACKAGES = ("ettrack.model", "ettrack.export")


def _forbidden(name: str) -> bool:
    return name.split(".")[0] in FORBIDDEN_ROOTS or any(
        name == p or name.startswith(p + ".") for p in FORBIDDEN_PACKAGES
    )


BLOCKER = r"""
import importlib.abc, json, sys

ROOTS = {roots!r}
PACKAGES = {packages!r}
blocked = []

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ROOTS or any(name == p or name.startswith(p + ".") for p in PACKAGES):
            blocked.append(name)
            raise ImportError(f"{{name}} is blocked: the runtime must not need it")
        return None

sys.meta_path.insert(0, Block())

import cv2
import ettrack.runtime.cli
import ettrack.runtime.tracker
from ettrack.runtime.tracker import Tracker

onnx_dir, seq, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
from pathlib import Path
images = sorted((Path(seq) / "img").glob("*.jpg"))[:n]
first_line = (Path(seq) / "groundtruth_rect.txt").read_text().splitlines()[0]
box = [float(v) for v in first_line.replace("\t", ",").split(",")]
tracker = Tracker(onnx_dir)
tracker.init(cv2.imread(str(images[0])), box)
boxes = [box]
for p in images[1:]:
    r = tracker.update(cv2.imread(str(p)))
    assert 0.0 <= r.score <= 1.0, r
    boxes.append(list(r.box))
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ROOTS or m.startswith(PACKAGES))
print(json.dumps({{"boxes": boxes, "blocked": blocked, "leaked": leaked}}))
"""


def _iou(a, b) -> float:
    iw = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def test_tracks_with_torch_and_onnx_blocked(ref_export, dev_orbit, ref_tracks):
    code = BLOCKER.format(roots=FORBIDDEN_ROOTS, packages=FORBIDDEN_PACKAGES)
    proc = subprocess.run(
        [sys.executable, "-c", code, str(ref_export), str(dev_orbit), "5"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["leaked"] == []
    # Nothing even tried (and caught the ImportError): the runtime has no optional torch/onnx path either.
    assert report["blocked"] == []
    assert len(report["boxes"]) == 5
    for got, want in zip(report["boxes"], ref_tracks["boxes"]):
        assert _iou(got, want) >= 0.99, (got, want)


def _imports(tree: ast.AST, module: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``tree`` (relative ones resolved from ``module``)."""
    package = module.rsplit(".", 1)[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((node.lineno, name))
            found.extend((node.lineno, f"{name}.{a.name}") for a in node.names)
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if fname in ("import_module", "__import__", "find_spec"):
                found.append((node.lineno, node.args[0].value))
    return found


def test_no_forbidden_imports_in_runtime_sources():
    files = sorted(RUNTIME.rglob("*.py"))
    assert files, RUNTIME
    bad = []
    for f in files:
        rel = f.relative_to(RUNTIME).with_suffix("")
        module = ".".join(("ettrack", "runtime", *rel.parts))  # __init__ too: its package is ettrack.runtime
        for line, name in _imports(ast.parse(f.read_text(), str(f)), module):
            if _forbidden(name):
                bad.append(f"{f.relative_to(REPO)}:{line}: imports {name}")
    assert not bad, "\n".join(bad)


def test_static_check_catches_forbidden_imports():
    """The checker itself: onnxruntime passes, onnx/torch/ettrack.model (absolute or relative) do not."""
    src = (
        "import onnxruntime as ort\nimport onnxruntime.capi\nfrom onnxruntime import InferenceSession\n"
        "import onnx\nfrom torch import nn\nimport onnx.helper\nfrom ..model import etnet\n"
        "from ettrack.export import exporter\nimport importlib\nimportlib.import_module('torch')\n"
    )
    names = [n for _, n in _imports(ast.parse(src), "ettrack.runtime.cli")]
    flagged = sorted({n for n in names if _forbidden(n)})
    assert not any(n.startswith("onnxruntime") for n in flagged)
    assert {"onnx", "torch", "onnx.helper", "ettrack.model", "ettrack.export"} <= set(flagged)
