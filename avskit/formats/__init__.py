"""File formats avskit reads and writes: AVDB benchmark files and submissions (``avdb``),
COCO ground truth and results (``coco``), detector calibration files (``calibration``) and
the episode records of an evaluation (``records``).

Imports the scene model and the contract (:mod:`avskit.interfaces`), nothing above.
"""
