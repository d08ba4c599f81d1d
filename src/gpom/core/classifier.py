"""Probabilistic least-squares classifier (paper step 8; Platt 2000; R&W section 6.5).

The GP's latent mean ``mu`` and variance ``s^2`` become a probability of occupancy
``p = Phi((a mu + b) / sqrt(1 + a^2 s^2))``. Written as
``p = Phi((mu - offset) / sqrt(scale^2 + s^2))`` (``a = 1 / scale``, ``b = -offset / scale``),
the fit has an optimum in its closed domain even on separable data, where the paper's slope
``a`` runs off to infinity: ``scale = 0`` is the limit ``Phi((mu - offset) / s)``, a model
like any other.

The offset corrects the GP's lean where it has data; where it has none (``mu = 0``, ``s^2`` the
prior variance) it would move the prior's even odds. With ``prior_variance`` the offset is
weighted by the share of the prior variance the data explain, ``rho = clip(1 - s^2 / prior, 0,
1)``: ``p = Phi((mu - rho offset) / sqrt(scale^2 + s^2))``, so a place no data inform stays at
p = 0.5 (unsure), whatever the labelled predictions' mix of classes there.

``offset`` and ``scale`` maximise the log predictive probability of labelled predictions: the
map's predictions at the points of scans it was not fitted on
(:class:`gpom.core.mapper.GPOccupancyMap`), or leave-one-out predictions. Two thresholds then label
space free, occupied or unsure.

The probit of mean and variance has one shape; held-out predictions of real logs are not
always of that shape (their reliability curves are S-shaped). With ``recalibrate`` the probit's
probability ``q`` is then mapped by a beta calibration (Kull, Silva Filho & Flach 2017),
``p = sigmoid(a log q - b log(1 - q) + c)`` with ``a, b >= 0``, fitted by maximum likelihood
on the same labelled predictions: a monotone map (the ranking is kept) whose family holds the
identity (``a = b = 1``, ``c = 0``), shifts of the odds, and S-shapes either way. Where the
map knows nothing it should stay unsure, whatever the labelled predictions near walls say, so
with ``unseen_variance`` (the GP's prior variance) the calibration applies in log-odds in
proportion to the share of the prior variance the data explain,
``p = sigmoid(rho (a log q - b log(1 - q) + c) + (1 - rho) logit q)``,
``rho = clip(1 - s^2 / unseen_variance, 0, 1)``: a place no data reach keeps the probit's
probability.
"""

from __future__ import annotations

import warnings
from enum import IntEnum

import numpy as np
from scipy.special import expit, log_ndtr, ndtr

from gpom.errors import ConvergenceWarning, InputError, NotFittedError

__all__ = [
    "PLSC",
    "Occupancy",
    "beta_calibration",
    "beta_features",
    "beta_log_odds",
    "classify",
]

#: Floor on ``scale^2 + s^2``: a point predicted with zero variance by a step (``scale = 0``)
#: would otherwise have a probability of exactly 0 or 1.
_VARIANCE_FLOOR = 1e-12


#: Probabilities are kept this far from 0 and 1 before a beta calibration takes their logs.
_BETA_CLIP = 1e-12
#: Bound on the beta calibration's parameters (separable predictions would take them to
#: infinity, as they take the probit's slope).
BETA_LIMIT = 100.0
#: Probabilities recalibrated at a time (the temporaries of a large grid stay small).
_CHUNK = 1 << 16


def beta_features(q: np.ndarray) -> np.ndarray:
    """``[log q, -log(1 - q), 1]`` ``[N, 3]`` of probabilities ``q [N]``: a beta calibration
    is a logistic regression on these."""
    q = np.clip(np.asarray(q, dtype=float), _BETA_CLIP, 1.0 - _BETA_CLIP)
    return np.column_stack([np.log(q), -np.log1p(-q), np.ones_like(q)])


def beta_calibration(
    q: np.ndarray, occupied: np.ndarray, informed: np.ndarray | float = 1.0
) -> np.ndarray:
    """The beta calibration ``(a, b, c)`` of probabilities ``q [N]`` against labels
    ``occupied [N]`` (bool): the maximum-likelihood logistic regression on
    :func:`beta_features`, with ``a, b >= 0`` (monotone) and every parameter within
    :data:`BETA_LIMIT`, from the identity. With ``informed [N]`` in ``[0, 1]`` the model is
    :func:`beta_log_odds`: the calibration applies in proportion, ``q`` as it is for the rest."""
    from scipy.optimize import minimize  # here: tile workers never fit, nor import it

    q = np.asarray(q, dtype=float)
    informed = np.broadcast_to(np.asarray(informed, dtype=float), q.shape)
    F, t = informed[:, None] * beta_features(q), np.asarray(occupied, dtype=float)
    kept = (1.0 - informed) * _logit(q)

    def objective(theta):
        s = F @ theta + kept  # log-odds
        nll = np.sum(t * np.logaddexp(0.0, -s) + (1.0 - t) * np.logaddexp(0.0, s))
        return nll, F.T @ (expit(s) - t)

    bounds = [(0.0, BETA_LIMIT), (0.0, BETA_LIMIT), (-BETA_LIMIT, BETA_LIMIT)]
    res = minimize(objective, [1.0, 1.0, 0.0], jac=True, method="L-BFGS-B", bounds=bounds)
    if not res.success:
        warnings.warn(
            f"beta calibration did not converge ({res.message}); using {res.x}",
            ConvergenceWarning,
            stacklevel=2,
        )
    return np.asarray(res.x, dtype=float)


def beta_log_odds(beta: np.ndarray, q: np.ndarray, informed: np.ndarray | float = 1.0):
    """Log-odds ``[N]`` of the beta calibration ``beta = (a, b, c)`` of probabilities
    ``q [N]``, applied in proportion ``informed``: ``informed * (a log q - b log(1 - q) + c) +
    (1 - informed) * logit(q)``."""
    q = np.asarray(q, dtype=float)
    informed = np.asarray(informed, dtype=float)
    return informed * (beta_features(q) @ beta) + (1.0 - informed) * _logit(q)


def _logit(q: np.ndarray) -> np.ndarray:
    q = np.clip(q, _BETA_CLIP, 1.0 - _BETA_CLIP)
    return np.log(q) - np.log1p(-q)


class Occupancy(IntEnum):
    """Class labels of a classified map."""

    FREE = 0
    OCCUPIED = 1
    UNSURE = 2


class PLSC:
    """Probit squashing of GP predictions: ``p = Phi((mu - rho offset) / sqrt(scale^2 + var))``.

    Parameters
    ----------
    prior_variance : the GP's prior variance (None: the offset applies everywhere, ``rho = 1``).
    offset_bounds, scale_bounds : where ``offset`` and ``scale`` may lie; ``scale = 0`` (the
        paper's ``a -> infinity``) is allowed. An optimum on any other bound is reported by a
        :class:`~gpom.errors.ConvergenceWarning`, as is an optimiser that fails.
    recalibrate : map the probit's probabilities by a beta calibration fitted on the same
        predictions (module notes); False (the default): the probit alone.
    unseen_variance : the GP's prior variance, against which the recalibration fades (module
        notes; ``prior_variance`` when given); None: it applies everywhere.

    Attributes
    ----------
    offset_, scale_ : the fitted parameters.
    beta_ : ``(a, b, c)`` of the beta calibration (``(1, 1, 0)``, the identity, without it).
    a_, b_ : the same as the paper's slope and offset (``a_`` is ``inf`` where ``scale_ = 0``).
    """

    def __init__(
        self,
        prior_variance: float | None = None,
        offset_bounds: tuple[float, float] = (-10.0, 10.0),
        scale_bounds: tuple[float, float] = (0.0, 1e3),
        recalibrate: bool = False,
        unseen_variance: float | None = None,
    ) -> None:
        self.prior_variance = prior_variance
        self.offset_bounds = offset_bounds
        self.scale_bounds = scale_bounds
        self.recalibrate = recalibrate
        self.unseen_variance = unseen_variance

    def fit(self, mean: np.ndarray, var: np.ndarray, y: np.ndarray) -> PLSC:
        """Fit on latent means and variances ``[N]`` of labelled predictions and their targets
        ``y`` in ``{-1, +1}``."""
        mean, var, y = (np.asarray(v, dtype=float) for v in (mean, var, y))
        if not (mean.shape == var.shape == y.shape) or mean.ndim != 1:
            raise InputError(
                f"PLSC.fit: mean, var, y must be 1-D and of equal length, "
                f"got {mean.shape}, {var.shape}, {y.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
            raise InputError("PLSC.fit: mean and var must be finite, var >= 0")
        if not np.all(np.isin(y, (-1.0, 1.0))):
            raise InputError("PLSC.fit: y must be -1 (free) or +1 (occupied)")
        if len(np.unique(y)) < 2:
            raise InputError("PLSC.fit: needs both classes, got only one")
        if self.prior_variance is not None and not self.prior_variance > 0:
            raise InputError(f"PLSC: prior_variance must be > 0, got {self.prior_variance}")
        rho = self._informed(var)

        def objective(theta):
            offset, scale = theta
            r = np.sqrt(scale**2 + var + _VARIANCE_FLOOR)
            z = y * (mean - rho * offset) / r
            lp = log_ndtr(z)
            ratio = np.exp(-0.5 * z**2 - 0.5 * np.log(2 * np.pi) - lp)  # phi(z) / Phi(z)
            dz_doffset = -y * rho / r
            dz_dscale = -z * scale / r**2
            grad = np.array([(ratio * dz_doffset).sum(), (ratio * dz_dscale).sum()])
            return -lp.sum(), -grad

        from scipy.optimize import minimize  # here: tile workers never fit, nor import it

        bounds = [self.offset_bounds, self.scale_bounds]
        # the likelihood is not convex in (offset, scale): from the paper's a = 1, b = 0 and from
        # a sharp and a flat start, the best wins
        lo, hi = np.array(bounds).T
        starts = [np.clip([0.0, s], lo, hi) for s in (1.0, 0.1, 10.0)]
        found = [minimize(objective, x, jac=True, method="L-BFGS-B", bounds=bounds) for x in starts]
        res = min(found, key=lambda r: r.fun if np.isfinite(r.fun) else np.inf)
        if not res.success:
            warnings.warn(
                f"PLSC fit did not converge ({res.message}); using offset {res.x[0]:.4g}, "
                f"scale {res.x[1]:.4g}",
                ConvergenceWarning,
                stacklevel=2,
            )
        offset, scale = (float(v) for v in res.x)
        held = [
            name
            for name, value, (lo, hi), lower_ok in (
                ("offset", offset, self.offset_bounds, False),
                ("scale", scale, self.scale_bounds, True),
            )
            if np.isclose(value, hi) or (not lower_ok and np.isclose(value, lo))
        ]
        if held:
            warnings.warn(
                f"PLSC fit: {' and '.join(held)} at a bound (offset {offset:.4g}, scale "
                f"{scale:.4g}): the predictions carry too little information to calibrate",
                ConvergenceWarning,
                stacklevel=2,
            )
        self.offset_, self.scale_ = offset, scale
        self.beta_ = np.array([1.0, 1.0, 0.0])
        if self.recalibrate:
            self.beta_ = beta_calibration(self._probit(mean, var), y > 0, self._seen(var))
        return self

    @property
    def a_(self) -> float:
        """The paper's slope ``a = 1 / scale``."""
        self._check_fitted()
        return np.inf if self.scale_ == 0 else 1.0 / self.scale_

    @property
    def b_(self) -> float:
        """The paper's offset ``b = -offset / scale`` (``-inf``/``inf``/0 at ``scale = 0``)."""
        self._check_fitted()
        if self.scale_ == 0:
            return -np.sign(self.offset_) * np.inf if self.offset_ else 0.0
        return -self.offset_ / self.scale_

    def _informed(self, var: np.ndarray) -> np.ndarray | float:
        """``rho``: the share of the prior variance the data explain (1 without a prior)."""
        if self.prior_variance is None:
            return 1.0
        return np.clip(1.0 - np.asarray(var) / self.prior_variance, 0.0, 1.0)

    def _check_fitted(self) -> None:
        if not hasattr(self, "offset_"):
            raise NotFittedError("PLSC is not fitted yet: call fit first")

    def _probit(self, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        shift = self._informed(var) * self.offset_
        return ndtr((mean - shift) / np.sqrt(self.scale_**2 + var + _VARIANCE_FLOOR))

    def predict_proba(self, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        """Probability of occupancy for latent GP means and variances."""
        self._check_fitted()
        mean, var = np.broadcast_arrays(np.asarray(mean, dtype=float), np.asarray(var, float))
        beta = getattr(self, "beta_", None)  # models saved before the beta calibration
        identity = beta is None or np.array_equal(beta, [1.0, 1.0, 0.0])
        m, v, out = mean.ravel(), var.ravel(), np.empty(mean.size)
        for i in range(0, mean.size, _CHUNK):  # a map's worth at a time: memory bounded
            part = slice(i, i + _CHUNK)
            q = self._probit(m[part], v[part])
            out[part] = q if identity else expit(beta_log_odds(beta, q, self._seen(v[part])))
        return out.reshape(mean.shape)

    def _seen(self, var: np.ndarray) -> np.ndarray | float:
        """The share of the prior variance the data explain, for the recalibration's fade
        (1 without ``unseen_variance`` or ``prior_variance``)."""
        prior = self.unseen_variance if self.prior_variance is None else self.prior_variance
        if prior is None:
            return 1.0
        return np.clip(1.0 - np.asarray(var) / prior, 0.0, 1.0)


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
