"""The package rules of the README's "Architecture" section, checked on the sources and on real imports.

Each package may import only the ettrack packages its arrow points to, and
only the third-party roots its job allows; no module imports another module's
private (``_name``) members; no module of ettrack imports itself round a
circle, a lazy import inside a function included (a circle means the two
modules' jobs are tangled: the shared piece belongs elsewhere). The runtime
tracks with torch and onnx blocked.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from collections import deque
from collections.abc import Iterable, Mapping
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


def module_edges(module: str, source: str, is_package: bool, known: Iterable[str]) -> set[str]:
    """The ettrack modules in ``known`` that ``module``'s imports (anywhere in it, functions included) load.

    ``from pkg import name`` loads ``pkg.name`` where that is a module, else
    ``pkg`` itself (its ``__init__``); the parent packages Python loads on the
    way to a submodule are not counted (every submodule would otherwise
    circle back through its package's ``__init__``).
    """
    known = set(known)
    out: set[str] = set()
    for _, name, names in _imports(ast.parse(source), module, is_package):
        submodules = {f"{name}.{n}" for n in names} & known
        out |= submodules
        if name in known and (not names or len(submodules) < len(names)):
            out.add(name)
    out.discard(module)
    return out


def import_graph() -> dict[str, set[str]]:
    """Every ettrack module -> the ettrack modules it imports, read with ``ast`` (nothing is imported)."""
    files = _sources()
    known = {module for _, _, module, _ in files}
    return {module: module_edges(module, f.read_text(), is_package, known) for _, f, module, is_package in files}


def import_cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """One circle per strongly connected group of ``graph`` (Tarjan), each ``[a, b, ..., a]``, shortest from its
    smallest module; [] when the graph is acyclic."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while not group or w != v:
                w = stack.pop()
                group.add(w)
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_shortest_circle(graph, g) for g in groups)


def _shortest_circle(graph: Mapping[str, Iterable[str]], group: set[str]) -> list[str]:
    """The shortest circle from ``group``'s smallest module back to it, inside the group (breadth first)."""
    start = min(group)
    came_from: dict[str, str] = {}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph.get(v, ())):
            if w == start:
                back = [v]
                while back[-1] != start:
                    back.append(came_from[back[-1]])
                return [*reversed(back), start]
            if w in group and w not in came_from:
                came_from[w] = v
                queue.append(w)
    raise AssertionError(f"no circle through {start}")  # a strongly connected group always has one


def test_no_module_imports_itself_round_a_circle():
    graph = import_graph()
    assert "ettrack.runtime.verification" in graph["ettrack.runtime.session"]  # the reader sees lazy imports too
    circles = import_cycles(graph)
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(c) for c in circles)


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"a"}}, [["a", "b", "a"]]),
    ({"s": {"v"}, "v": {"t", "x"}, "t": {"s"}, "x": set()}, [["s", "v", "t", "s"]]),
    ({"a": {"b", "c"}, "b": {"c"}, "c": {"a"}, "d": {"e"}, "e": {"d"}}, [["a", "c", "a"], ["d", "e", "d"]]),
])
def test_the_circle_finder_names_each_circle(graph, expected):
    assert import_cycles(graph) == expected


@pytest.mark.parametrize("src, expected", [
    ("def f():\n    from .live import is_stream_url\n", {"ettrack.runtime.live"}),  # a lazy import is an edge
    ("from . import track_math as tm\n", {"ettrack.runtime.track_math"}),
    ("from ettrack.runtime import Tracker\n", {"ettrack.runtime"}),  # the package's __init__
    ("import ettrack.common.params\nfrom ..common import params\n", {"ettrack.common.params"}),
    ("import numpy\nfrom .sources import to_bgr\n", set()),  # sources: the module itself
])
def test_the_graph_reader_sees(src, expected):
    known = {"ettrack.runtime", "ettrack.runtime.live", "ettrack.runtime.track_math", "ettrack.runtime.sources",
             "ettrack.common.params"}
    assert module_edges("ettrack.runtime.sources", src, False, known) == expected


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
