"""``ettrack-export CKPT OUTDIR``."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from ettrack.runtime.errors import EttrackError

from .exporter import ExportConfig, run_export


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("checkpoint", type=click.Path(path_type=Path))
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--no-verify", is_flag=True, help="Skip the onnxruntime-vs-PyTorch parity check.")
@click.option("--color", type=click.Choice(["bgr", "rgb"]), default="bgr", show_default=True,
              help="Channel order of the uint8 pixels the graphs will take.")
def main(checkpoint: Path, out_dir: Path, no_verify: bool, color: str) -> None:
    """Export an E.T.Track checkpoint to template.onnx + search.onnx + manifest.json in OUT_DIR."""
    config = ExportConfig(checkpoint=checkpoint, out_dir=out_dir, color=color, verify=not no_verify)
    try:
        manifest = run_export(config)
    except EttrackError as e:
        click.echo(f"ettrack-export: error: {e}", err=True)
        sys.exit(e.exit_code)
    parity = manifest["parity"]
    figure = "skipped" if parity.get("skipped") else f"max abs {parity['max_abs']:.3g}"
    click.echo(f"exported to {out_dir} (parity {figure})")


if __name__ == "__main__":
    main()
