"""Helpers under every layer of gpom: atomic file writes (:mod:`gpom.utils.files`) and the
process helpers (:mod:`gpom.utils.processes`: one BLAS thread, workers that end with their
parent, resident memory). They import nothing of gpom but its errors."""
