"""The benchmarks behind ``gpom bench`` (:mod:`gpom.cli.bench`): the simulated and Killian
scenes against the occupancy grid and a naive per-cell GP (:mod:`~gpom.bench.scenes`), the
development logs and la3dm's 3-D scans (:mod:`~gpom.bench.logs`), a replayed log
(:mod:`~gpom.bench.online`), exploration on floor plans (:mod:`~gpom.bench.explore`), and their
measuring helpers (:mod:`~gpom.bench.measure`)."""
