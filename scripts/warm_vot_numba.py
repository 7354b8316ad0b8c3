"""Compile the VOT toolkit's numba region code once, at ``make setup``, as pip compiles bytecode.

vot-toolkit's overlap code (vot.region.raster, vot.region.io) is ``numba.njit(cache=True)``: the first call
in a new environment compiles it, ~50 s of CPU on 2 cores, which the long-term oracle test (tests/test_longterm.py)
would otherwise pay inside ``make test``'s time budget. Calling it once on every kind of region the tests
compare (rectangles, polygons, empty and non-empty masks, the initialisation marker) fills numba's cache in the
environment; nothing is measured or checked here. Exits 0 without the ``vot`` extra.
"""

from __future__ import annotations

import sys


def main() -> int:
    try:
        import numpy as np
        from vot.region import Mask, Polygon, Rectangle, Special, calculate_overlaps
    except ImportError:
        return 0
    mask = np.zeros((5, 6), np.uint8)
    mask[1:3, 2:5] = 1
    kinds = [Rectangle(1, 2, 30, 40), Rectangle(0, 0, 0, 0), Mask(mask, offset=(3, 4)),
             Mask(np.zeros((1, 1), np.uint8)), Polygon([(1, 1), (9, 2), (5, 8)]), Special(1)]
    for a in kinds:  # every pair and both bounds: numba compiles one specialization per combination of types
        for b in kinds:
            calculate_overlaps([a], [b], (100, 80))
            calculate_overlaps([a], [b], None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
