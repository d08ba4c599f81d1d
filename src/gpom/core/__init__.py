"""The method: scans with uncertain poses (:mod:`~gpom.core.scan`,
:mod:`~gpom.core.geometry`), their points' Gaussian inputs (:mod:`~gpom.core.uncertainty`,
:mod:`~gpom.core.training`), the local GPs (:mod:`~gpom.core.gp`) on tiles
(:mod:`~gpom.core.tiling`, :mod:`~gpom.core.quadtree`) over the map's state
(:mod:`~gpom.core.map_state`), the PLSC (:mod:`~gpom.core.classifier`) and its calibration
(:mod:`~gpom.core.calibration`, on :mod:`~gpom.core.held_out` scans), the estimator
(:mod:`~gpom.core.mapper`), its raster (:mod:`~gpom.core.grid`), the window kept current
around a robot (:mod:`~gpom.core.window`) and the semantic map on top of it
(:mod:`~gpom.core.semantic`).

The core imports only :mod:`gpom.kernels`, :mod:`gpom.utils` and :mod:`gpom.errors`
(``docs/architecture.md``, tested by ``tests/test_layers.py``).
"""
