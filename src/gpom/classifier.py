"""Probabilistic least-squares classifier (paper step 8; Platt 2000; R&W section 6.5).

The GP's mean ``mu`` and variance ``s^2`` become a probability of occupancy
``p = Phi((a mu + b) / sqrt(1 + a^2 s^2))``, with ``a, b`` fitted by maximising the
leave-one-out log predictive probability
``sum_i log Phi(y_i (a mu_-i + b) / sqrt(1 + a^2 s_-i^2))``.
Two thresholds then label space free, occupied or unsure.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from scipy.special import log_ndtr, ndtr

from gpom.errors import InputError, NotFittedError

__all__ = ["PLSC", "Occupancy", "classify"]


class Occupancy(IntEnum):
    """Class labels of a classified map."""

    FREE = 0
    OCCUPIED = 1
    UNSURE = 2


class PLSC:
    """Probit squashing of GP predictions, fitted on leave-one-out predictions.

    Parameters
    ----------
    a_bounds, b_bounds : bounds on the slope and offset; they keep a degenerate fit (perfectly
        separable LOO predictions) from running away.
    """

    def __init__(self, a_bounds: tuple[float, float] = (1e-2, 50.0), b_bounds=(-5.0, 5.0)) -> None:
        self.a_bounds = a_bounds
        self.b_bounds = b_bounds

    def fit(self, mean: np.ndarray, var: np.ndarray, y: np.ndarray) -> PLSC:
        """Fit ``a, b`` on LOO means and variances ``[N]`` and targets ``y`` in ``{-1, +1}``."""
        mean, var, y = (np.asarray(v, dtype=float) for v in (mean, var, y))
        if not (mean.shape == var.shape == y.shape) or mean.ndim != 1:
            raise InputError(
                f"PLSC.fit: mean, var, y must be 1-D and of equal length, "
                f"got {mean.shape}, {var.shape}, {y.shape}"
            )
        if not np.all(np.isin(y, (-1.0, 1.0))):
            raise InputError("PLSC.fit: y must be -1 (free) or +1 (occupied)")
        if len(np.unique(y)) < 2:
            raise InputError("PLSC.fit: needs both classes, got only one")

        def objective(ab):
            a, b = ab
            s = np.sqrt(1.0 + a**2 * var)
            z = y * (a * mean + b) / s
            lp = log_ndtr(z)
            ratio = np.exp(-0.5 * z**2 - 0.5 * np.log(2 * np.pi) - lp)  # phi(z) / Phi(z)
            dz_da = y * (mean / s - (a * mean + b) * a * var / s**3)
            dz_db = y / s
            return -lp.sum(), -np.array([(ratio * dz_da).sum(), (ratio * dz_db).sum()])

        from scipy.optimize import minimize  # here: tile workers never fit, nor import it

        res = minimize(
            objective,
            np.array([1.0, 0.0]),
            jac=True,
            method="L-BFGS-B",
            bounds=[self.a_bounds, self.b_bounds],
        )
        self.a_, self.b_ = (float(v) for v in res.x)
        return self

    def predict_proba(self, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        """Probability of occupancy for GP means and (predictive) variances."""
        if not hasattr(self, "a_"):
            raise NotFittedError("PLSC is not fitted yet: call fit first")
        return ndtr((self.a_ * mean + self.b_) / np.sqrt(1.0 + self.a_**2 * var))


def classify(proba: np.ndarray, free_threshold: float, occupied_threshold: float) -> np.ndarray:
    """Label each probability: ``p <= free_threshold`` free, ``p >= occupied_threshold``
    occupied, anything between unsure. Returns ``int8`` codes of :class:`Occupancy`."""
    if not 0.0 <= free_threshold < occupied_threshold <= 1.0:
        raise InputError(
            f"thresholds: need 0 <= free ({free_threshold}) < occupied ({occupied_threshold}) <= 1"
        )
    proba = np.asarray(proba)
    out = np.full(proba.shape, Occupancy.UNSURE, dtype=np.int8)
    out[proba <= free_threshold] = Occupancy.FREE
    out[proba >= occupied_threshold] = Occupancy.OCCUPIED
    return out
