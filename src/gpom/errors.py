"""The exception family of gpom: every error gpom raises on purpose is a ``GpomError``."""

from __future__ import annotations


class GpomError(Exception):
    """Base class of all errors raised by gpom."""


class InputError(GpomError, ValueError):
    """Input data are malformed: wrong shape, non-finite values, a non-PSD covariance...

    The message names the offending field (and, for files, the file and line).
    """


class NotFittedError(GpomError, AttributeError):
    """A method that needs a fitted estimator was called before ``fit``."""


class ConvergenceWarning(UserWarning):
    """An optimiser stopped without converging; the result it reached is used as it is."""
