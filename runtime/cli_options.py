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
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

import click

from ettrack.common.errors import InputError
from ettrack.common.params import STATUS_QUANTITIES, RedetectParams, StatusParams
from ettrack.common.util import ettrack_version, write_atomic

from .redetect import SEARCHES
from .results import prepare_output_folder
from .session import BACKENDS, PRECISIONS

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["STATUS_OPTION_NAMES", "backend_options", "check_output_folders", "mkdirs_option", "progress_option",
           "redetect_options", "redetect_params", "redetect_search_option", "status_options", "status_options_given", "status_over",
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


#: The arguments :func:`status_options` adds (what :func:`status_over` looks for on the command line).
STATUS_OPTION_NAMES: tuple[str, ...] = ("lost_below", "track_above", "status_frames", "status_quantity")


def status_options(f: F) -> F:
    """The lost-target status (arguments ``lost_below``, ``track_above``, ``status_frames``, ``status_quantity``).

    The thresholds are plain floats: their range depends on the quantity
    (``[0, 1]`` for the score, any finite pair for a logit), which
    :class:`StatusParams` checks as one error (:func:`status_params`).
    """
    return _apply(f, [
        click.option("--lost-below", type=float, default=StatusParams.lost_below,
                     help="Status 'lost' after --status-frames updates in a row with the status quantity below this. "
                          "Default: the export's recorded thresholds (docs/redetect.md), else 0.85."),
        click.option("--track-above", type=float, default=StatusParams.track_above,
                     help="Status 'tracking' again only after --status-frames updates in a row at or above this. "
                          "Default: the export's recorded one, else 0.95."),
        click.option("--status-frames", type=click.IntRange(min=1), default=StatusParams.frames,
                     help="Run length that changes the status (one bad frame never flips it). Default: the "
                          "export's recorded one, else 3."),
        click.option("--status-quantity", type=click.Choice(STATUS_QUANTITIES), default=StatusParams.quantity,
                     help="The number the status thresholds apply to (docs/redetect.md). Default: the export's "
                          "recorded one, else score."),
    ])


def status_params(lost_below: float, track_above: float, status_frames: int,
                  status_quantity: str = StatusParams.quantity) -> StatusParams:
    """The :class:`StatusParams` of :func:`status_options`' values; a bad combination is an :class:`InputError`."""
    try:
        return StatusParams(lost_below, track_above, status_frames, status_quantity)
    except ValueError as e:
        raise InputError(str(e)) from None


def status_options_given(ctx: click.Context | None = None) -> set[str]:
    """The :data:`STATUS_OPTION_NAMES` given on the command line (not left at their defaults)."""
    from click.core import ParameterSource

    ctx = ctx or click.get_current_context()
    return {n for n in STATUS_OPTION_NAMES if ctx.get_parameter_source(n) not in (None, ParameterSource.DEFAULT)}


def status_over(base: StatusParams, lost_below: float, track_above: float, status_frames: int,
                status_quantity: str, ctx: click.Context | None = None) -> StatusParams | None:
    """``base`` (the export's recorded thresholds) with the status options given on the command line in its
    place; None when none was given. Another quantity than ``base``'s needs both its thresholds given (the
    recorded levels are in another quantity's units); a bad combination is an :class:`InputError`."""
    given = status_options_given(ctx)
    if not given:
        return None
    values = {"lost_below": lost_below, "track_above": track_above, "status_frames": status_frames,
              "status_quantity": status_quantity}
    quantity = status_quantity if "status_quantity" in given else base.quantity
    if quantity != base.quantity and not {"lost_below", "track_above"} <= given:
        raise InputError(f"--status-quantity {quantity} needs --lost-below and --track-above in its units (the "
                         f"export's thresholds are for {base.quantity})")
    pick = lambda name, field: values[name] if name in given else getattr(base, field)  # noqa: E731
    return status_params(pick("lost_below", "lost_below"), pick("track_above", "track_above"),
                         pick("status_frames", "frames"), quantity)


def redetect_options(f: F) -> F:
    """``--redetect`` and ``--redetect-budget`` (arguments ``redetect``, ``redetect_budget``)."""
    return _apply(f, [
        click.option("--redetect", is_flag=True,
                     help="While a target is lost, search the whole frame for it (opt-in; while tracking the boxes "
                          "are the same as without; docs/redetect.md)."),
        click.option("--redetect-budget", type=click.IntRange(min=1), default=RedetectParams().budget,
                     show_default=True,
                     help="Search crops per frame while lost (with --redetect): more covers the frame sooner, each "
                          "costs about one more crop's time."),
    ])


def redetect_params(redetect: bool, redetect_budget: int, search: str = "0.3",
                    budget_given: bool = True) -> RedetectParams | None:
    """The :class:`RedetectParams` of :func:`redetect_options`' values, ``None`` without ``--redetect``.

    ``search`` names one of :data:`~.redetect.SEARCHES`; its own budget (a
    time budget for ``multiscale``) holds unless ``--redetect-budget`` was
    given (``budget_given``), which sets the crops per frame.
    """
    if not redetect:
        return None
    base = SEARCHES[search]
    return replace(base, budget=redetect_budget) if budget_given or base.budget is not None else base


def redetect_search_option(f: F) -> F:
    """``--redetect-search`` (argument ``redetect_search``): which search :data:`~.redetect.SEARCHES` names."""
    return click.option("--redetect-search", type=click.Choice(list(SEARCHES)), default="0.3",
                        show_default=True,
                        help="With --redetect: 0.3's search, or multiscale (a lost frame at most 4x a tracked one's "
                             "time unless --redetect-budget is given; tiles at two scales, nearest first to where "
                             "the target left and the borders; a candidate confirmed at three scales over 3 "
                             "updates; docs/redetect.md).")(f)


def progress_option(f: F) -> F:
    """``--no-progress`` (argument ``no_progress``)."""
    return click.option("--no-progress", is_flag=True, help="No progress bar (progress goes to stderr).")(f)


def mkdirs_option(f: F) -> F:
    """``--mkdirs`` (argument ``mkdirs``): create the missing folders of the output paths (else a missing one is an
    error, so a typo in a path is not a new folder tree)."""
    return click.option("--mkdirs", is_flag=True,
                        help="Create the missing parent folders of the output paths (without it a missing folder "
                             "is an error).")(f)


def check_output_folders(outputs: Mapping[str, Path | None], mkdirs: bool = False) -> None:
    """Every output path's folder exists (or, with ``mkdirs``, is created) and is a folder, before any work starts.

    ``outputs`` maps the option (``"--output"``) to its path or ``None``. A
    missing folder is an :class:`InputError` naming the option and ``--mkdirs``:
    writing into ``/new/dir/`` because of a mistyped path would scatter results
    where the user does not look, and failing after the tracking would lose them.
    The rule is the result writers' own (:func:`ettrack.runtime.results.prepare_output_folder`),
    applied here early; the tools then pass ``mkdirs`` on to the writers.
    """
    for option, path in outputs.items():
        if path is not None:
            prepare_output_folder(path, mkdirs, what=f"{option} {path}", hint="give --mkdirs")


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
