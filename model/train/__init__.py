"""ettrack.model.train: a reproducible training recipe for E.T.Track on synthetic sequences.

* ``geometry``  - the tracker's crop maths (numpy), shared by the generator and the trainer.
* ``synthetic`` - template/search training pairs and OTB-layout evaluation clips (numpy + OpenCV).
* ``targets``   - label assignment on the score grid, weighted BCE and the IoU loss (LightTrack / Ocean).
* ``train``     - ``train(TrainConfig)`` and the CLI ``python -m ettrack.model.train.train``.

Nothing here imports ``ettrack.runtime`` (a test checks it); ``geometry`` and
``synthetic`` themselves use numpy and OpenCV only (their parent package
``ettrack.model`` imports torch). The submodules are not imported here, so that
``python -m ettrack.model.train.train`` runs without a double import.
"""
