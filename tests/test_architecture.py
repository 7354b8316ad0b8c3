"""The package rules of the README's "Architecture" section, checked on the sources and on real imports.

Each package may import only the ettrack packages its arrow points to, and
only the third-party roots its job allows; no module imports another module's
private (``_name``) members. The runtime tracks with torch and onnx blocked.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import REPO

# package -> the ettrack packages it may import (besides itself)
ALLOWED: dict[str, set[str]] = {
    "common": set(),
    "runtime": {"common"},
    "eval": {"common", "runtime"},
    "model": {"common"},
    "export": {"common", "runtime", "model"},
    "train": {"common", "runtime", "model"},
    "bench": {"common", "runtime", "eval", "model", "export"},
}
HEAVY = {"torch", "onnx", "onnxscript", "onnx_ir"}
# package -> third-party top-level modules it must never import
FORBIDDEN_ROOTS: dict[str, set[str]] = {
    "common": HEAVY | {"onnxruntime", "cv2", "click", "tqdm"},
    "runtime": HEAVY,
    "eval": HEAVY,
    "model": {"onnxruntime", "cv2"},
}


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[int, str, list[str]]]:
    """(line, absolute module, imported names) of every import in ``tree``, relative ones resolved."""
    package = module if is_package else module.rsplit(".", 1)[0]
    found: list[tuple[int, str, list[str]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, a.name, []) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((node.lineno, name, [a.name for a in node.names]))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            fname = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if fname in ("import_module", "__import__", "find_spec"):
                found.append((node.lineno, node.args[0].value, []))
    return found


def _sources() -> list[tuple[str, Path, str, bool]]:
    out = []
    for pkg in ALLOWED:
        for f in sorted((REPO / pkg).rglob("*.py")):
            rel = f.relative_to(REPO / pkg).with_suffix("")
            is_package = rel.name == "__init__"
            parts = rel.parts[:-1] if is_package else rel.parts
            out.append((pkg, f, ".".join(("ettrack", pkg, *parts)), is_package))
    return out


def violations(pkg: str, module: str, source: str, is_package: bool = False) -> list[str]:
    """What one module's imports break: package arrows, forbidden third-party roots, private names."""
    bad = []
    for line, name, names in _imports(ast.parse(source), module, is_package):
        root = name.split(".")[0]
        if root in FORBIDDEN_ROOTS.get(pkg, set()):
            bad.append(f"{line}: {pkg} imports {name}")
        if root == "ettrack":
            target = name.split(".")[1] if "." in name else ""
            if target != pkg and target not in ALLOWED[pkg]:
                bad.append(f"{line}: {pkg} imports ettrack.{target} ({name})")
            if name != module.rsplit(".", 1)[0] and name != module:
                bad.extend(f"{line}: imports private {name}.{n}" for n in names
                           if n.startswith("_") and not n.startswith("__"))
    return bad


def test_package_sources_follow_the_rules():
    files = _sources()
    assert {p for p, *_ in files} == set(ALLOWED), "a package folder is missing"
    bad = []
    for pkg, f, module, is_package in files:
        bad.extend(f"{f.relative_to(REPO)}:{v}" for v in violations(pkg, module, f.read_text(), is_package))
    assert not bad, "\n".join(bad)


def test_every_package_folder_is_covered():
    """A new top-level package folder must get its rule here (and its arrow in the README)."""
    import tomllib

    package_dir = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    assert {k.split(".")[1] for k in package_dir} == set(ALLOWED)


@pytest.mark.parametrize("pkg, src, expected", [
    ("runtime", "import torch\n", "runtime imports torch"),
    ("runtime", "from ettrack.eval import metrics\n", "imports ettrack.eval"),
    ("runtime", "from ..model import etnet\n", "imports ettrack.model"),
    ("common", "import cv2\n", "common imports cv2"),
    ("model", "import onnxruntime\n", "model imports onnxruntime"),
    ("eval", "from ettrack.export.exporter import run_export\n", "imports ettrack.export"),
    ("export", "from ettrack.runtime.session import _open\n", "private ettrack.runtime.session._open"),
    ("runtime", "import importlib\nimportlib.import_module('onnx')\n", "runtime imports onnx"),
])
def test_the_checker_catches(pkg, src, expected):
    assert any(expected in v for v in violations(pkg, f"ettrack.{pkg}.somemodule", src))


@pytest.mark.parametrize("pkg, src", [
    ("runtime", "import onnxruntime as ort\nfrom onnxruntime import InferenceSession\nimport cv2\n"),
    ("runtime", "from .tracker import Tracker\nfrom ettrack.common.errors import InputError\n"),
    ("bench", "from ettrack.export.recording import RecordingBackend\nfrom ettrack.eval.peers import PeerSpec\n"),
    ("eval", "from ._private_helpers import thing\n"),
])
def test_the_checker_allows(pkg, src):
    assert violations(pkg, f"ettrack.{pkg}.somemodule", src) == []


def _loaded_after(code: str) -> set[str]:
    probe = f"import sys\n{code}\nimport json\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_import_model_loads_neither_onnxruntime_nor_opencv():
    pytest.importorskip("torch")
    loaded = _loaded_after("import ettrack.model")
    assert not loaded & {"onnxruntime", "cv2"}, loaded & {"onnxruntime", "cv2"}


def test_import_common_is_light():
    loaded = _loaded_after("import ettrack.common.errors, ettrack.common.params, ettrack.common.geometry, "
                           "ettrack.common.util")
    assert not loaded & (HEAVY | {"onnxruntime", "cv2"})


BLOCKER = r"""
import importlib.abc, json, sys

ROOTS = {roots!r}
blocked = []

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ROOTS or name.startswith(("ettrack.model", "ettrack.export", "ettrack.eval")):
            blocked.append(name)
            raise ImportError(f"{{name}} is blocked: the runtime must not need it")
        return None

sys.meta_path.insert(0, Block())

import ettrack.runtime.cli
from ettrack.runtime import Tracker
from ettrack.runtime.boxes import read_init_file
from ettrack.runtime.data import BUNDLED_CLIP
from ettrack.runtime.loop import read_image_files, track_clip

onnx_dir, n = sys.argv[1], int(sys.argv[2])
images = sorted((BUNDLED_CLIP / "img").glob("*.jpg"))[:n]
clip = track_clip(Tracker.from_export(onnx_dir), read_image_files(images), [read_init_file(BUNDLED_CLIP / "groundtruth_rect.txt")])
leaked = sorted(m for m in sys.modules if m.split(".")[0] in ROOTS or m.startswith(("ettrack.model", "ettrack.export")))
print(json.dumps({{"boxes": clip.first_target.tolist(), "blocked": blocked, "leaked": leaked}}))
"""


def test_runtime_tracks_with_torch_and_onnx_blocked(demo_export):
    """The slim install: no torch, no onnx, and no openvino (an extra) on the default backend."""
    code = BLOCKER.format(roots=tuple(sorted(HEAVY | {"openvino"})))
    proc = subprocess.run([sys.executable, "-c", code, str(demo_export), "5"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["leaked"] == [] and report["blocked"] == []
    assert len(report["boxes"]) == 5
