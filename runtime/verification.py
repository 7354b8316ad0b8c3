"""A backend/precision checked against onnxruntime fp32 once per export and machine, recorded in the user's cache.

Why: the export holds onnxruntime fp32 to PyTorch (``manifest["parity"]``);
every other way of running the same graphs (OpenVINO's kernels, bf16, int8)
computes other numbers, and how far off depends on the CPU, its instruction
sets (an ISA cap included) and the library versions. So the first time a
backend/precision is loaded (:func:`ensure_verified`, called by
``load_backend(verify=True)``), it runs beside onnxruntime fp32 on the export's
own verification crops (:func:`verification_crops`: the seeded crops
``ettrack-export`` held onnxruntime to PyTorch with, every N and search size).

Loading never writes to the export folder (it may be read-only, or shared by
several processes): the record goes to the user's cache,
``$XDG_CACHE_HOME/ettrack/backend-checks/`` (default ``~/.cache/ettrack``), one
file per key (export id, backend, precision, CPU, instruction sets, oneDNN
cap, library versions: :func:`cache_path`), written atomically. A later load
with the same key reads it; an unwritable cache is a one-line warning, and
the check then runs again on the next load. A record in the manifest, written
by ``ettrack-export --verify-backend`` at export time
(:func:`ettrack.export.backend_check.record_backend_check`, the one writer of such records),
counts when it matches the same key.

This module compares backends it is handed and never opens an export itself:
the onnxruntime fp32 reference comes from its caller (:func:`~.session.load_backend`,
which opens it only when a check really runs), and the tracking agreement of
the export-time check, which needs the tracker, lives above the tracker in
:mod:`ettrack.export.backend_check`. So the tracker, which loads its backend through
:func:`~.session.load_backend`, and this module never import each other.

The first-use check compares the crops only, no tracking: on the 2-core Xeon
(loaded by other jobs) the crop comparison of OpenVINO fp32 took 31-35 s and
tracking the bundled clip with both backends another 40-60 s, and only the
crops decide (fp32 is held to the export's bound, ``parity.tolerance``; over
it, loading fails with the figures); the tracker IoU of the bundled clip is a
report, kept in the export-time record. bf16 and int8 are expected to differ:
their figures are reported, not held.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ettrack.common.cpu import cpu_model, has_native_bf16, instruction_sets
from ettrack.common.errors import EttrackError
from ettrack.common.parity import FP32_BOUND
from ettrack.common.util import ettrack_version, write_atomic

__all__ = ["BACKENDS_KEY", "CACHE_SUBDIR", "DEFAULT_BOUND", "REFERENCE", "VERIFY_SEED", "BackendMismatchError",
           "cache_dir", "cache_key", "cache_path", "describe", "ensure_verified", "environment", "is_current",
           "refuse_mismatch", "say", "verification_crops", "verify_backend"]

#: Seed of the export's verification crops (``ettrack.export.exporter.verify_parity`` draws them from here too).
VERIFY_SEED = 20230103
#: What every other backend/precision is compared with: the export checked it against PyTorch.
REFERENCE = ("onnxruntime", "fp32")
BACKENDS_KEY = "backends"
#: The export's bound when its manifest does not state one (``ettrack-export --no-verify``).
DEFAULT_BOUND = FP32_BOUND
#: Folder of the records under :func:`cache_dir`.
CACHE_SUBDIR = "backend-checks"
#: What a first-use check costs, said before it starts: measured 31-35 s for OpenVINO fp32 on a 2-core Xeon
#: loaded by other jobs (the four crop cases, the OpenVINO compiles of their shapes included).
CHECK_TAKES = "up to ~30 s"
Notify = Callable[[str], None] | None


class BackendMismatchError(EttrackError):
    """An fp32 backend computes outside the export's bound on this machine: its results would not be the tracker's."""


def verification_crops(batches: Sequence[int], sizes: Sequence[int], template_size: int = 127,
                       seed: int = VERIFY_SEED) -> list[tuple[np.ndarray, dict[int, np.ndarray]]]:
    """The export's verification crops: per N, the template crops and the search crops of every size.

    Drawn in the order ``verify_parity`` draws them (per N: the templates,
    then one batch per search size), so these are the very crops the export
    held onnxruntime to PyTorch on.
    """
    rng = np.random.default_rng(seed)
    out = []
    for n in batches:
        z = rng.integers(0, 256, (n, template_size, template_size, 3), dtype=np.uint8)
        out.append((z, {int(s): rng.integers(0, 256, (n, s, s, 3), dtype=np.uint8) for s in sizes}))
    return out


def _export_cases(raw: dict[str, Any], search_sizes: Sequence[int]) -> tuple[list[int], list[int]]:
    """The batches and search sizes the export verified (from its parity cases), else N=1,3 and its sizes."""
    cases = (raw.get("parity") or {}).get("cases") or []
    batches = list(dict.fromkeys(int(c["batch"]) for c in cases)) or [1, 3]
    sizes = list(dict.fromkeys(int(c["search_size"]) for c in cases)) or [int(s) for s in search_sizes]
    return batches, sizes


def environment(backend: str, loaded: Any) -> dict[str, Any]:
    """What the figures depend on besides the graphs: the CPU, its relevant instruction sets, the libraries
    (ettrack's own version included: it sets how the graphs are run), and for OpenVINO oneDNN's ISA cap."""
    import onnxruntime as ort

    versions = {"onnxruntime": ort.__version__, "ettrack": ettrack_version()}
    env: dict[str, Any] = {"cpu": cpu_model(),
                           "instruction_sets": instruction_sets(),
                           "native_bf16": has_native_bf16(), "versions": versions}
    if backend == "openvino":
        from .openvino_backend import onednn_isa_cap

        versions["openvino"] = str(getattr(loaded, "versions", {}).get("openvino", "unknown"))
        env["onednn_max_cpu_isa"] = onednn_isa_cap()
    return env


def _graphs(loaded: Any, precision: str) -> dict[str, str]:
    """The checksums of the graphs this load runs (a record holds for them only): the backend's own variant
    (OpenVINO's int8 may be the NNCF model), else the precision's, else fp32 (bf16 runs the fp32 graphs with
    bf16 arithmetic); an IR's weights file counts too."""
    variant = getattr(loaded, "variant", None) or (precision if precision in loaded.manifest.variants else "fp32")
    t, s = loaded.manifest.graphs_for(variant)
    out = {"template": t.sha256, "search": s.sha256}
    weights = ((loaded.manifest.raw.get("variants", {}).get(variant) or {}).get("search") or {}).get("weights")
    if weights:
        out["search_weights"] = weights["sha256"]
    return out


def _bound(raw: dict[str, Any], precision: str) -> float | None:
    return float((raw.get("parity") or {}).get("tolerance", DEFAULT_BOUND)) if precision == "fp32" else None


def is_current(entry: Any, env: dict[str, Any], graphs: dict[str, str], bound: Any = ...) -> bool:
    """A record that holds for this load: these graphs, this CPU, instruction sets, cap and libraries, and (when
    ``bound`` is given) the export's bound as it is now. A failed record holds too: it is that key's answer."""
    return (isinstance(entry, dict) and entry.get("graphs") == graphs
            and all(entry.get(k) == v for k, v in env.items() if k != "native_bf16")
            and (bound is ... or entry.get("bound") == bound))


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/ettrack``, else ``~/.cache/ettrack`` (a relative XDG_CACHE_HOME is ignored, as the XDG
    base directory specification says)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and os.path.isabs(base) else Path.home() / ".cache"
    return root / "ettrack"


def cache_key(export_id: str, backend: str, precision: str, env: dict[str, Any]) -> dict[str, Any]:
    """What a record is about: the export, the backend/precision and :func:`environment` (less native_bf16,
    which follows from the instruction sets)."""
    return {"export_id": export_id, "backend": backend, "precision": precision,
            **{k: v for k, v in env.items() if k != "native_bf16"}}


def cache_path(key: dict[str, Any]) -> Path:
    """The record file of ``key``: readable names, then a digest of the whole key (any change is another file)."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    name = f"{key['export_id']}-{key['backend']}-{key['precision']}-{digest}.json"
    return cache_dir() / CACHE_SUBDIR / "".join(c if c.isalnum() or c in "-._" else "_" for c in name)


def verify_backend(reference: Any, candidate: Any, backend: str, precision: str) -> dict[str, Any]:
    """The record of ``candidate`` (``backend``/``precision``) vs ``reference``, the export's onnxruntime fp32.

    Max abs differences on the export's verification crops in the network's
    units (:func:`~.openvino_backend.compare_backends`, through
    :mod:`ettrack.common.parity`), the bound for fp32 and whether it held,
    the environment (:func:`environment`), the graphs' checksums and the date.
    The export-time check adds the tracking agreement
    (:func:`ettrack.export.backend_check.record_backend_check`).
    """
    from .openvino_backend import compare_backends

    manifest = candidate.manifest
    batches, sizes = _export_cases(manifest.raw, manifest.search_sizes)
    cases: list[dict[str, Any]] = []
    worst, units = 0.0, ""
    for z, searches in verification_crops(batches, sizes, manifest.template_size):
        fig = compare_backends(reference, candidate, z, searches, stride=manifest.stride)
        cases += fig["cases"]
        worst, units = max(worst, fig["max_abs"]), fig["units"]
    bound = _bound(manifest.raw, precision)
    entry: dict[str, Any] = {
        "backend": backend, "precision": precision, "reference": "/".join(REFERENCE),
        "crops": f"the export's verification crops (seed {VERIFY_SEED}, N={','.join(map(str, batches))}, "
                 f"S={','.join(map(str, sizes))}); search calls take the reference's template features",
        "max_abs": worst, "units": units, "bound": bound, "passed": (worst <= bound) if bound is not None else None,
        "cases": cases,
    }
    entry.update(environment(backend, candidate))
    entry["graphs"] = _graphs(candidate, precision)
    entry["date"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return entry


def _read_cached(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent, unreadable or half-written by hand: checked again


def say(notify: Notify, text: str, warning: bool = False) -> None:
    """A check's one-line message to ``notify``, else to stderr (``ettrack: ...``); a warning starts ``warning: ``."""
    text = f"warning: {text}" if warning else text
    if notify is not None:
        notify(text)
    else:
        print(f"ettrack: {text}", file=sys.stderr, flush=True)


def describe(entry: dict[str, Any]) -> str:
    """One line of a record's figures, for a command's output."""
    text = f"max abs {entry['max_abs']:.3g} vs onnxruntime fp32"
    if entry.get("bound") is not None:
        text += f" (bound {entry['bound']:g}: {'passed' if entry['passed'] else 'FAILED'})"
    tr = entry.get("tracking")
    if tr:
        text += f", tracker IoU vs fp32 on the bundled clip mean {tr['mean_iou']:.3f} / min {tr['min_iou']:.3f}"
    return text


def ensure_verified(open_reference: Callable[[], Any], loaded: Any, backend: str, precision: str,
                    notify: Notify = None) -> dict[str, Any] | None:
    """Check ``loaded`` once per key (see the module docstring); returns its record.

    onnxruntime fp32, the reference, has nothing to check (None). A matching
    record in the manifest or the cache is used as it is; otherwise the check
    runs against ``open_reference()`` (the export's onnxruntime fp32, opened
    only then), said first in one line (what, how long, where it is recorded,
    how to skip it), and is recorded in the cache. ``notify`` receives the
    one-line messages (a warning starts with ``"warning: "``); without it they
    go to stderr. Raises :class:`BackendMismatchError` when fp32 is outside
    the export's bound.
    """
    if (backend, precision) == REFERENCE:
        return None
    name = f"{backend}/{precision}"
    manifest = loaded.manifest
    env, graphs, bound = environment(backend, loaded), _graphs(loaded, precision), _bound(manifest.raw, precision)
    entry = (manifest.raw.get(BACKENDS_KEY) or {}).get(name)
    if not is_current(entry, env, graphs, bound):
        key = cache_key(manifest.export_id, backend, precision, env)
        path = cache_path(key)
        entry = _read_cached(path)
        if not is_current(entry, env, graphs, bound) or entry.get("export_id") != manifest.export_id:
            say(notify, f"checking {name} against onnxruntime fp32 on the export's verification crops "
                        f"({CHECK_TAKES}, once per export, backend, precision, CPU and library versions; "
                        f"recorded in {path.parent}); --no-verify (verify=False) skips it")
            entry = {**verify_backend(open_reference(), loaded, backend, precision), "export_id": manifest.export_id}
            say(notify, f"{name}: {describe(entry)}")
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(path, json.dumps(entry, indent=2) + "\n")
            except OSError as e:
                say(notify, f"the {name} figures could not be recorded in {path.parent} "
                            f"({getattr(e, 'strerror', None) or e}); it will be checked again on the next load",
                    warning=True)
    refuse_mismatch(name, entry)
    return entry


def refuse_mismatch(name: str, entry: dict[str, Any]) -> None:
    """Raise :class:`BackendMismatchError` for a record whose fp32 figures are outside the export's bound.

    Said with the figures and where they were measured, since on another CPU
    or library version the same backend may well pass.
    """
    if entry.get("passed") is False:
        libs = ", ".join(f"{k} {v}" for k, v in entry["versions"].items())
        raise BackendMismatchError(
            f"{name} differs from onnxruntime fp32 by {entry['max_abs']:.3g} > {entry['bound']:g}, the export's bound "
            f"(in the network's units: template features, cls logits, reg / stride), on its verification crops on "
            f"this CPU ({entry['cpu']}; {libs}; measured {entry.get('date', '?')}): its boxes would not be the "
            "reference tracker's; use --backend onnxruntime"
        )
