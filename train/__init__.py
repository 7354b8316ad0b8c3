"""ettrack.train: a reproducible training recipe for E.T.Track on synthetic sequences.

* ``render``    - the synthetic scenes: textures, skimage photographs, objects, compositing (numpy + OpenCV).
* ``pairs``     - template/search training pairs, cropped with the runtime's own crop code
  (``ettrack.runtime.crop`` / ``track_math``), so that training sees exactly what inference sees.
* ``clips``     - OTB-layout tracking clips and LaSOT-layout absence clips (the target leaves or is occluded).
* ``synthetic`` - the three above in one import, and the clip writer's CLI ``python -m ettrack.train.synthetic``.
* ``targets``   - label assignment on the score grid, weighted BCE and the IoU loss (LightTrack / Ocean).
* ``train``     - ``train(TrainConfig)`` and the CLI ``python -m ettrack.train.train``.
* ``recipe``    - the two stages behind the shipped demo weights (``make train-demo``).
* ``diagnose``  - does the box head measure size?

The recipe, its record and its timings are in docs/training.md. The
submodules are not imported here, so that ``python -m ettrack.train.train``
runs without a double import.
"""

import ettrack.common  # noqa: F401  (first: turns the inference libraries' telemetry off)

