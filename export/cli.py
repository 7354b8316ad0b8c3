"""``ettrack-export [CKPT] OUTDIR [--int8] [--int8-full] [--calibration SPEC]... [--verify-backend openvino]``.

Without CKPT the embedded default is exported: ettrack's demo weights
(``ettrack.model.DEMO_WEIGHTS``, trained on synthetic data by ``make train-demo``),
with a notice saying so.

The command needs the ``export`` extra (torch, onnx, onnxscript); on a base
install it says which extra to install and exits 2. ``--help`` and
``--version`` work without it: the exporter is imported only when a command runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ettrack.common.errors import EttrackError
from ettrack.common.util import optional_import
from ettrack.runtime.cli_options import version_option
from ettrack.runtime.session import BACKEND_PRECISIONS, BACKENDS, load_backend
from ettrack.runtime.verification import REFERENCE

PROG = "ettrack-export"
#: What ``torch.onnx.export(dynamo=True)`` and the checks need: the ``export`` extra.
EXPORT_MODULES = ("torch", "onnx", "onnxscript")


def require_export_extra() -> None:
    """A :class:`~ettrack.common.errors.MissingExtraError` naming the ``export`` extra unless its modules import."""
    for module in EXPORT_MODULES:
        optional_import(module, "export", PROG)


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option(PROG)
@click.argument("paths", nargs=-1, required=True, metavar="[CHECKPOINT] OUT_DIR", type=click.Path(path_type=Path))
@click.option("--no-verify", is_flag=True, help="Skip the onnxruntime-vs-PyTorch parity check.")
@click.option("--color", type=click.Choice(["bgr", "rgb"]), default="bgr", show_default=True,
              help="Channel order of the uint8 pixels the graphs will take.")
@click.option("--int8", "int8", is_flag=True,
              help="Also write the int8 variant (onnxruntime static quantization, QDQ, calibrated on real clips); "
                   "ettrack-track --precision int8 runs it.")
@click.option("--int8-full", "int8_full", is_flag=True,
              help="Also write the full-int8 variant (convs and MatMuls int8, onnxruntime QLinear ops; docs/int8.md), "
                   "calibrated like --int8; ettrack-track --precision int8_full runs it.")
@click.option("--openvino-int8", "openvino_int8", is_flag=True,
              help="Also write the OpenVINO-native int8 model (NNCF, the nncf extra; docs/openvino.md), calibrated "
                   "like --int8; --backend openvino --precision int8 then runs it. Opt-in: on the CPUs measured it "
                   "does not pay (docs/int8.md), and it adds minutes to the export.")
@click.option("--calibration", "calibration", multiple=True, metavar="SPEC",
              help="Calibration clip for --int8 / --int8-full (repeatable): a sequence folder (img/ + groundtruth_rect.txt or "
                   "groundtruth.txt), or PATH@x,y,w,h for a video or image folder and the first frame's box. "
                   "Default: the clip bundled with ettrack (ettrack.runtime.data.BUNDLED_CLIP), from any folder.")
@click.option("--int8-check", "int8_check", multiple=True, metavar="SPEC",
              help="With --int8 / --int8-full / --openvino-int8: also track this clip (same syntax as --calibration; repeatable) with "
                   "each variant's tracker and the fp32 one and record their IoU in the manifest "
                   "(tracking_held_out): agreement on clips the calibration never saw.")
@click.option("--calibration-frames", type=click.IntRange(min=2), default=None,
              help="Track at most this many frames of each calibration clip (default: all).")
@click.option("--verify-backend", "verify_backends", multiple=True, type=click.Choice(BACKENDS),
              help="Then check every precision this backend offers here (openvino: fp32, bf16 where the CPU has "
                   "native bf16, int8 with --int8) against onnxruntime fp32 and record the figures in the manifest, "
                   "as the first load would (repeatable).")
def main(paths: tuple[Path, ...], no_verify: bool, color: str, int8: bool, int8_full: bool, openvino_int8: bool,
         calibration: tuple[str, ...], int8_check: tuple[str, ...], calibration_frames: int | None, verify_backends: tuple[str, ...]) -> None:
    """Export an E.T.Track checkpoint to template.onnx + search.onnx + manifest.json in OUT_DIR.

    Without CHECKPOINT, exports the demo weights shipped with ettrack (trained on
    synthetic data: for trying the tools; export the official checkpoint for real use).
    """
    try:
        require_export_extra()
        from .exporter import ExportConfig, ExportError, run_export

        if len(paths) > 2:
            raise ExportError(f"expected [CHECKPOINT] OUT_DIR, got {len(paths)} paths")
        if len(paths) == 2:
            checkpoint, out_dir = paths
        else:
            from ettrack.model import DEMO_WEIGHTS

            checkpoint, out_dir = DEMO_WEIGHTS, paths[0]
            if not checkpoint.is_file():
                raise ExportError(f"no checkpoint given and the demo weights are not installed ({checkpoint}); "
                                  "give the checkpoint to export")
            click.echo(f"{PROG}: no checkpoint given: exporting the demo weights ({checkpoint})", err=True)
        config = ExportConfig(checkpoint=checkpoint, out_dir=out_dir, color=color, verify=not no_verify)
        if "openvino" in verify_backends:  # a missing extra is reported now, not after the export
            from ettrack.runtime.openvino_backend import import_openvino

            import_openvino()
        sources = None
        quantized = int8 or int8_full or openvino_int8
        if calibration and not quantized:
            raise ExportError("--calibration is only used with --int8, --int8-full or --openvino-int8")
        if int8_check and not quantized:
            raise ExportError("--int8-check is only used with --int8, --int8-full or --openvino-int8")
        if openvino_int8:  # a missing extra is reported now, not after the export
            from .int8.openvino_int8 import require_nncf

            require_nncf()
        if quantized:
            from .int8 import CalibrationSource, default_calibration_sources

            # Checked before the fp32 export, so a bad clip fails in a second, not after it.
            sources = ([CalibrationSource.parse(s, calibration_frames) for s in calibration] if calibration
                       else [CalibrationSource(s.path, s.box, calibration_frames) for s in default_calibration_sources()])
            checks = [CalibrationSource.parse(s) for s in int8_check]
            for s in [*sources, *checks]:
                s.open()[0].close()
        manifest = run_export(config)
        variants: dict[str, dict] = {}
        if sources is not None:
            from .int8 import DEFAULT_CONFIG, FULL_CONFIG, INT8, INT8_FULL, add_int8_variant

            for name, quant, wanted in ((INT8, DEFAULT_CONFIG, int8), (INT8_FULL, FULL_CONFIG, int8_full)):
                if not wanted:
                    continue
                try:
                    variants[name] = add_int8_variant(out_dir, sources, quant, name=name, check_sources=checks)
                except EttrackError as e:
                    done = "".join(f" and its {v} variant" for v in variants)
                    raise ExportError(f"{name} variant not added ({e}); the fp32 export in {out_dir}{done} is "
                                      "complete") from None
            if openvino_int8:
                from .int8.openvino_int8 import OPENVINO_INT8, build_openvino_int8

                try:
                    variants[OPENVINO_INT8] = build_openvino_int8(out_dir, sources, max_frames=calibration_frames,
                                                                  check_sources=checks)
                except EttrackError as e:
                    done = "".join(f" and its {v} variant" for v in variants)
                    raise ExportError(f"{OPENVINO_INT8} variant not added ({e}); the fp32 export in {out_dir}{done} "
                                      "is complete") from None
        checked = [verify_backend(out_dir, name, precision) for name in dict.fromkeys(verify_backends)
                   for precision in BACKEND_PRECISIONS[name] if (name, precision) != REFERENCE]
    except EttrackError as e:
        click.echo(f"{PROG}: error: {e}", err=True)
        sys.exit(e.exit_code)
    parity = manifest["parity"]
    figure = "skipped" if parity.get("skipped") else f"max abs {parity['max_abs']:.3g}"
    line = f"exported to {out_dir} (parity {figure})"
    for name, variant in variants.items():
        p = variant["parity"]
        line += f"; {name} variant: cls max abs {p['cls_max_abs']:.3g}, reg max abs {p['reg_max_abs']:.3g} vs fp32"
    click.echo(line)
    for text in checked:
        click.echo(text)
    if manifest["checkpoint"].get("note"):
        click.echo(f"note: {manifest['checkpoint']['note']}")


def verify_backend(out_dir: Path, backend: str, precision: str) -> str:
    """``--verify-backend``: check one backend/precision of the new export and record it; one line saying how it went.

    A precision this machine or export cannot run (bf16 without native bf16,
    int8 without ``--int8``) is reported as not checked; an fp32 backend
    outside the export's bound fails the command (the export itself is complete).
    """
    from ettrack.runtime.manifest import load_manifest
    from ettrack.runtime.openvino_backend import BackendUnavailableError
    from ettrack.runtime.verification import BackendMismatchError, describe

    from .backend_check import record_backend_check
    from .exporter import ExportError

    key = f"{backend}/{precision}"
    if precision not in ("fp32", "bf16") and precision not in load_manifest(out_dir, verify_files=False).variants:
        from ettrack.runtime.manifest import VARIANT_FLAGS

        flag = VARIANT_FLAGS.get(precision)
        return f"{key}: not checked: the export has no {precision} variant" + (f" ({flag} adds it)" if flag else "")
    try:
        loaded = load_backend(out_dir, backend, precision, verify=False)
    except BackendUnavailableError as e:
        if precision == "bf16":  # the CPU cannot; the other precisions still are checked
            return f"{key}: not checked: {e}"
        raise
    try:
        entry = record_backend_check(out_dir, loaded, backend, precision,
                                     notify=lambda m: click.echo(f"{PROG}: {m}", err=True))
    except BackendMismatchError as e:
        raise ExportError(f"{e} (the export in {out_dir} is complete; the figures are in its manifest)") from None
    return f"{key}: {describe(entry)}"


if __name__ == "__main__":
    main()
