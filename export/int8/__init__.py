"""The int8 variant of an export: onnxruntime static quantization (QDQ), calibrated on real crops.

Split by stage, as onnxruntime's own ``quantization`` tools are:

* :mod:`.calibration`: the clips, the crops the fp32 tracker records on them, the feeds and readers;
* :mod:`.selection`: the node groups a configuration names (which nodes stay float, which are smoothed);
* :mod:`.quantization`: :class:`QuantConfig`, tensor ranges, SmoothQuant, ``quantize_static``;
* :mod:`.checks`: output differences and tracker agreement against the fp32 graphs;
* :mod:`.variant`: the manifest entry, staging, and installing a checked variant (``int8``, ``int8_full``);
* :mod:`.pipeline`: :func:`add_int8_variant`, the stages composed (``ettrack-export --int8``).

Every public name is importable from here. What int8 does, the calibration,
which nodes and why, and the study's figures: docs/int8.md.
"""

from __future__ import annotations

from .calibration import (
    CalibrationError,
    CalibrationSet,
    CalibrationSource,
    FeedReader,
    collect_calibration,
    default_calibration_sources,
    search_feeds,
    template_feeds,
)
from .checks import compare_trackers, in_network_units, output_difference, tracking_agreement
from .pipeline import add_int8_variant
from .quantization import (
    ACTIVATION_TYPES,
    ALL_QUANTIZABLE,
    DEFAULT_CONFIG,
    FULL_CONFIG,
    METHODS,
    QuantConfig,
    QuantizationError,
    calibrate,
    prepare_graph,
    preprocess,
    quantize_graph,
    smooth_matmul_inputs,
)
from .selection import NODE_GROUPS, node_groups
from .variant import (
    INT8,
    INT8_FULL,
    INT8_VARIANTS,
    SEARCH_INT8_FILE,
    TEMPLATE_INT8_FILE,
    calibration_summary,
    install_variant,
    load_variant,
    stage_variant,
    variant_entry,
    variant_files,
)

__all__ = [
    "ACTIVATION_TYPES", "ALL_QUANTIZABLE", "DEFAULT_CONFIG", "FULL_CONFIG", "INT8", "INT8_FULL", "INT8_VARIANTS", "METHODS", "NODE_GROUPS", "SEARCH_INT8_FILE", "TEMPLATE_INT8_FILE",
    "CalibrationError", "CalibrationSet", "CalibrationSource", "FeedReader", "QuantConfig", "QuantizationError",
    "add_int8_variant", "calibrate", "calibration_summary", "collect_calibration", "compare_trackers", "default_calibration_sources",
    "in_network_units", "install_variant", "load_variant", "node_groups", "output_difference", "prepare_graph", "preprocess",
    "quantize_graph", "search_feeds", "smooth_matmul_inputs", "stage_variant", "template_feeds",
    "tracking_agreement", "variant_entry", "variant_files",
]
