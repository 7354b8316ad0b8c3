"""The click options every command shares, declared once: version, backend choice, lost-target status, progress.

ettrack-track, ettrack-eval, ettrack-vot, ettrack-bench and ettrack-export
take the same names with the same meaning; declaring them here keeps their
types, defaults and help in one place. Each decorator adds its options to a
click command; the command's function receives them under the names given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import click

from ettrack.common.params import StatusParams
from ettrack.common.util import ettrack_version

from .session import BACKENDS, PRECISIONS

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["backend_options", "progress_option", "status_options", "status_params", "verify_option", "version_option"]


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
