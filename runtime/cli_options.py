"""The click options every command shares, declared once: version, backend choice, lost-target status, progress.

ettrack-track, ettrack-eval, ettrack-vot, ettrack-bench and ettrack-export
take the same names with the same meaning; declaring them here keeps their
types, defaults and help in one place. Each decorator adds its options to a
click command; the command's function receives them under the names given.
Beside them, what the commands do alike with those values: output files'
folders checked before any work (:func:`check_output_folders`, ``--mkdirs``)
and the export's note about its weights, said once (:func:`weights_note_once`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import click

from ettrack.common.errors import InputError
from ettrack.common.params import StatusParams
from ettrack.common.util import ettrack_version, write_atomic

from .session import BACKENDS, PRECISIONS

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["backend_options", "check_output_folders", "mkdirs_option", "progress_option", "status_options",
           "status_params", "verify_option", "version_option", "weights_note_once"]


def version_option(prog: str) -> Callable[[F], F]:
    """``--version``: ``PROG, ettrack X.Y.Z`` (the installed package's version)."""
    return click.version_option(ettrack_version(), "--version", prog_name=prog, message="%(prog)s, ettrack %(version)s")


def _apply(f: F, decorators: list[Callable[[F], F]]) -> F:
    for d in reversed(decorators):
        f = d(f)
    return f


def verify_option(f: F) -> F:
    """``--no-verify`` (argument ``no_verify``): skip the first-use check of a backend/precision against onnxruntime fp32."""
    return click.option("--no-verify", is_flag=True,
                        help="Skip the first-use check of the backend/precision against onnxruntime fp32 "
                             "(it runs once per export, backend, precision, CPU and library versions, "
                             "recorded in the user's cache).")(f)


def backend_options(f: F) -> F:
    """``--backend`` and ``--precision`` (arguments ``backend``, ``precision``)."""
    return _apply(f, [
        click.option("--backend", type=click.Choice(BACKENDS), default="onnxruntime", show_default=True,
                     help="Runtime of the graphs: onnxruntime (the reference), or openvino "
                          "(pip install 'ettrack[openvino]')."),
        click.option("--precision", type=click.Choice(PRECISIONS), default="fp32", show_default=True,
                     help="fp32, int8 (needs an export made with ettrack-export --int8) or bf16 (--backend openvino, "
                          "on a CPU with AMX-BF16 or AVX512-BF16)."),
    ])


def status_options(f: F) -> F:
    """The lost-target status thresholds (arguments ``lost_below``, ``track_above``, ``status_frames``)."""
    return _apply(f, [
        click.option("--lost-below", type=click.FloatRange(0, 1), default=StatusParams.lost_below, show_default=True,
                     help="Status 'lost' after --status-frames updates in a row with a score below this."),
        click.option("--track-above", type=click.FloatRange(0, 1), default=StatusParams.track_above,
                     show_default=True,
                     help="Status 'tracking' again only after --status-frames updates in a row at or above this."),
        click.option("--status-frames", type=click.IntRange(min=1), default=StatusParams.frames, show_default=True,
                     help="Run length that changes the status (one bad frame never flips it)."),
    ])


def status_params(lost_below: float, track_above: float, status_frames: int) -> StatusParams:
    """The :class:`StatusParams` of :func:`status_options`' three values."""
    return StatusParams(lost_below, track_above, status_frames)


def progress_option(f: F) -> F:
    """``--no-progress`` (argument ``no_progress``)."""
    return click.option("--no-progress", is_flag=True, help="No progress bar (progress goes to stderr).")(f)


def mkdirs_option(f: F) -> F:
    """``--mkdirs`` (argument ``mkdirs``): create the missing folders of the output files (else a missing one is an
    error, so a typo in a path is not a new folder tree)."""
    return click.option("--mkdirs", is_flag=True,
                        help="Create the missing parent folders of the output files (without it a missing folder "
                             "is an error).")(f)


def check_output_folders(outputs: Mapping[str, Path | None], mkdirs: bool = False) -> None:
    """Every output file's folder exists (or, with ``mkdirs``, is created) and is a folder, before any work starts.

    ``outputs`` maps the option (``"--output"``) to its path or ``None``. A
    missing folder is an :class:`InputError` naming the option and ``--mkdirs``:
    writing into ``/new/dir/`` because of a mistyped path would scatter results
    where the user does not look, and failing after the tracking would lose them.
    """
    for option, path in outputs.items():
        if path is None:
            continue
        parent = Path(path).parent
        blocker = next((p for p in (parent, *parent.parents) if p.exists()), None)
        if blocker is not None and not blocker.is_dir():
            raise InputError(f"cannot write {option} {path}: {blocker} is a file, not a folder")
        if parent.is_dir():
            continue
        if not mkdirs:
            raise InputError(f"cannot write {option} {path}: folder {parent} does not exist "
                             "(create it, or give --mkdirs)")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"cannot create folder {parent} for {option} {path}: {e.strerror or e}") from None


#: Folder under the user's cache (:func:`ettrack.runtime.verification.cache_dir`) of the exports whose note was said.
NOTES_SUBDIR = "notes-shown"


def weights_note_once(manifest: Any, say: Callable[[str], None]) -> bool:
    """Say the export's note about its weights (ettrack's demo weights carry one) once per export and user.

    The note keeps demo weights from passing for the authors'; said on every
    run it becomes noise that hides the messages that matter. The export id is
    recorded under the user's cache (never in the export folder, which may be
    read-only or shared); where the cache cannot be written the note is said
    every time. Returns whether it was said.
    """
    note = getattr(manifest, "weights_note", None)
    if not note:
        return False
    from .verification import cache_dir

    safe_id = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(manifest.export_id)) or "unknown"
    marker = cache_dir() / NOTES_SUBDIR / safe_id
    if marker.is_file():
        return False
    say(f"note: {note} (said once per export; its manifest.json keeps it under checkpoint.note)")
    try:
        os.makedirs(marker.parent, exist_ok=True)
        write_atomic(marker, f"{note}\n")
    except OSError:
        pass  # an unwritable cache: the note is said again next time, which is the safe side
    return True
