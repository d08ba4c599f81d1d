"""Exact GP regression on uncertain inputs for one tile (paper steps 2, 3, 6).

The training covariance is Girard's expected Gram matrix ``Kt`` (see
:meth:`gpom.kernels.Kernel.expected`) plus the noise variance on the diagonal,
``K = Kt + diag(noise^2 + extra_i)``; test points are deterministic. Algorithm 2.1 and eq. 5.9 of
Rasmussen & Williams (2006) give the predictions and the log marginal likelihood; eq. 5.12 the
closed-form leave-one-out predictions.

Shapes: training means ``[N, 2]``, covariances ``[N, 2, 2]``, targets ``[N]``; queries ``[M, 2]``.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.linalg import cho_solve, cholesky, lapack, solve_triangular

from gpom.errors import GpomError
from gpom.kernels import GaussHermite, Kernel
from gpom.utils.processes import single_blas_thread

__all__ = [
    "JitterRecord",
    "LocalGP",
    "jitter_collected",
    "jitter_reported",
    "log_marginal_likelihood",
    "optimize_hyperparameters",
]

log = logging.getLogger(__name__)

Bounds = tuple[float, float] | str


class JitterRecord:
    """Jitter added to Cholesky factorisations within one :func:`jitter_reported` block."""

    def __init__(self) -> None:
        self.depth = 0  # nested blocks: the outermost one reports
        self.count = 0  # factorisations that needed jitter
        self.largest = 0.0  # largest jitter added, relative to the mean of the diagonal


_RECORD = threading.local()  # per thread (tiles may run in threads), hence per process too


def _record() -> JitterRecord:
    if not hasattr(_RECORD, "value"):
        _RECORD.value = JitterRecord()
    return _RECORD.value


@contextlib.contextmanager
def jitter_reported(what: str) -> Iterator[JitterRecord]:
    """Count the jitter added to Cholesky factors inside the block and log it once at its end.

    Blocks nest: only the outermost logs, so a map's fit (hyperparameter search, then one GP
    per region) or a prediction over many tiles says it once, with the number of factorisations
    that needed jitter and the largest jitter. The level is WARNING: jitter is added only when
    ``K`` is numerically indefinite, which with a noise variance on the diagonal means the noise
    is tiny for the points (duplicates, a fixed near-zero noise), and the jitter then changes the
    predictions; it should not go unseen, and once per fit or prediction it is not noise.
    """
    rec = _record()
    if rec.depth == 0:
        rec.count, rec.largest = 0, 0.0
    rec.depth += 1
    try:
        yield rec
    finally:
        rec.depth -= 1
        if rec.depth == 0 and rec.count:
            log.warning(
                "%s: %d covariance matrices were not positive definite and needed jitter on "
                "their diagonal, the largest %.3g of the mean diagonal (ill-conditioned: "
                "duplicate inputs or a tiny noise?)",
                what,
                rec.count,
                rec.largest,
            )


@contextlib.contextmanager
def jitter_collected(into: JitterRecord) -> Iterator[None]:
    """In a worker thread of a :func:`jitter_reported` block (its record ``into``): count the
    jitter of this block into that record, which the block's end reports, instead of logging
    it here."""
    rec = _record()
    saved = (rec.depth, rec.count, rec.largest)
    rec.depth, rec.count, rec.largest = 1, 0, 0.0
    try:
        yield
    finally:
        with _COLLECT:
            into.count += rec.count
            into.largest = max(into.largest, rec.largest)
        rec.depth, rec.count, rec.largest = saved


_COLLECT = threading.Lock()


def _cholesky(K: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor, with a little jitter added if rounding made ``K`` indefinite
    (counted for :func:`jitter_reported`)."""
    if len(K):  # LAPACK's potrf as scipy's cholesky calls it, without its checks a tile
        L, info = lapack.dpotrf(K, lower=1, clean=1)
        if info == 0:
            return L
    try:
        return cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        pass
    scale = float(np.mean(np.diag(K)))
    relative = 1e-10
    for _ in range(5):
        try:
            L = cholesky(K + relative * scale * np.eye(len(K)), lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            relative *= 100.0
            continue
        rec = _record()
        rec.count += 1
        rec.largest = max(rec.largest, relative)
        return L
    raise GpomError("covariance matrix is not positive definite, even with jitter")


def _inverse(L: np.ndarray) -> np.ndarray:
    """``K^-1`` from the lower Cholesky factor ``L`` of ``K`` (zeros above its diagonal), by
    LAPACK ``potri``: less work than solving ``K X = I``."""
    inv, info = lapack.dpotri(L, lower=1)  # K^-1 in the lower triangle, L's zeros above
    if info != 0:
        raise GpomError(f"covariance matrix inverse failed (LAPACK info {info})")
    inv += np.tril(inv, -1).T
    return inv


def _noise_vector(noise: float, n: int, extra_noise: np.ndarray | None) -> np.ndarray:
    v = np.full(n, noise**2)
    return v if extra_noise is None else v + extra_noise


def log_marginal_likelihood(
    kernel: Kernel,
    noise: float,
    mu: np.ndarray,
    S: np.ndarray,
    y: np.ndarray,
    *,
    quadrature: GaussHermite | None = None,
    extra_noise: np.ndarray | None = None,
    eval_gradient: bool = False,
    noise_fixed: bool = False,
):
    """``log p(y | X, theta)`` (R&W eq. 5.8) and its gradient w.r.t. ``[kernel.theta, log noise]``.

    The gradient (R&W eq. 5.9) has ``len(kernel.theta) + 1`` entries, or one fewer when
    ``noise_fixed``.
    """
    out = kernel.expected(mu, S, eval_gradient=eval_gradient, quadrature=quadrature)
    Kt, dK = out if eval_gradient else (out, None)
    K = Kt + np.diag(_noise_vector(noise, len(y), extra_noise))
    with jitter_reported("log marginal likelihood"):
        L = _cholesky(K)
    alpha = cho_solve((L, True), y, check_finite=False)
    lml = -0.5 * y @ alpha - np.log(np.diag(L)).sum() - 0.5 * len(y) * np.log(2.0 * np.pi)
    if not eval_gradient:
        return lml
    inner = np.outer(alpha, alpha) - _inverse(L)
    grad = 0.5 * np.einsum("ij,jip->p", inner, dK)
    if not noise_fixed:  # dK / dlog(noise) = 2 noise^2 I
        grad = np.append(grad, noise**2 * np.trace(inner))
    return lml, grad


def optimize_hyperparameters(
    kernel: Kernel,
    noise: float,
    noise_bounds: Bounds,
    datasets: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    *,
    quadrature: GaussHermite | None = None,
    n_restarts: int = 2,
    rng: np.random.Generator | None = None,
    n_jobs: int = 1,
) -> tuple[Kernel, float, float]:
    """Maximise the log marginal likelihood over the free hyperparameters, in log space.

    ``datasets`` are independent training sets ``(mu [N, 2], S [N, 2, 2], y [N])`` (for example
    a few sub-regions of a map, each in its own local frame) that share the hyperparameters:
    their log marginal likelihoods add up. L-BFGS-B with analytic gradients from the given
    values, then from ``n_restarts`` points drawn log-uniformly within the bounds; the best
    optimum wins (the first of equals). The starts run on ``n_jobs`` threads (one BLAS thread
    each; the compiled kernels and LAPACK release the GIL), with the result of one thread.
    Returns ``(kernel, noise, lml)``.
    """
    from scipy.optimize import minimize  # here: tile workers never fit, nor import it

    rng = np.random.default_rng(0) if rng is None else rng
    noise_fixed = isinstance(noise_bounds, str)
    theta0 = kernel.theta if noise_fixed else np.append(kernel.theta, np.log(noise))
    bounds = kernel.bounds
    if not noise_fixed:
        bounds = np.vstack([bounds, np.log(np.asarray(noise_bounds, dtype=float))])
    n_k = len(kernel.theta)
    if len(theta0) == 0:
        lml = sum(
            log_marginal_likelihood(kernel, noise, *d, quadrature=quadrature) for d in datasets
        )
        return kernel, noise, float(lml)

    def split(theta):
        return kernel.with_theta(theta[:n_k]), noise if noise_fixed else float(np.exp(theta[n_k]))

    def objective(theta):
        k, s = split(theta)
        lml, grad = 0.0, np.zeros_like(theta)
        for d in datasets:
            try:
                part, part_grad = log_marginal_likelihood(
                    k, s, *d, quadrature=quadrature, eval_gradient=True, noise_fixed=noise_fixed
                )
            except GpomError:
                return np.inf, np.zeros_like(theta)
            lml, grad = lml + part, grad + part_grad
        return -lml, -grad

    starts = [np.clip(theta0, bounds[:, 0], bounds[:, 1])]
    starts += [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(n_restarts)]
    best = None
    with jitter_reported("hyperparameter search") as jitter:

        def search(start: np.ndarray):
            with jitter_collected(jitter):
                return minimize(objective, start, jac=True, method="L-BFGS-B", bounds=bounds)

        threads = min(int(n_jobs or 1), len(starts))
        with single_blas_thread():  # each start's search its own: the same bits on any threads
            if threads > 1:
                with ThreadPoolExecutor(threads) as pool:
                    found = list(pool.map(search, starts))
            else:
                found = [search(start) for start in starts]
        for start, res in zip(starts, found, strict=True):
            log.debug("hyperparameter start %s -> lml %.3f", np.exp(start), -res.fun)
            if np.isfinite(res.fun) and (best is None or res.fun < best.fun):
                best = res
    if best is None:
        raise GpomError("hyperparameter optimisation failed from every start")
    k, s = split(best.x)
    return k, s, float(-best.fun)


class LocalGP:
    """Exact GP on uncertain inputs: factorise once, then predict anywhere near the data.

    Parameters
    ----------
    kernel : the covariance function (its hyperparameters are used as given).
    noise : observation noise standard deviation.
    quadrature : the rule for expected kernels without a closed form.
    """

    def __init__(self, kernel: Kernel, noise: float, quadrature: GaussHermite | None = None):
        self.kernel = kernel
        self.noise = noise
        self.quadrature = quadrature

    def fit(
        self,
        mu: np.ndarray,
        S: np.ndarray,
        y: np.ndarray,
        extra_noise: np.ndarray | None = None,
    ) -> LocalGP:
        """Factorise ``K = Kt + diag(noise^2 + extra)`` (R&W Algorithm 2.1, lines 2-3)."""
        self.mu_, self.S_ = mu, S
        # the inputs' quadrature nodes, once for the fit and every prediction (None: unused)
        self.nodes_ = self.kernel.nodes(mu, S, self.quadrature)
        K = self.kernel.expected(mu, S, quadrature=self.quadrature, nodes=self.nodes_)
        idx = np.arange(len(y))
        K[idx, idx] += _noise_vector(self.noise, len(y), extra_noise)
        with jitter_reported("GP fit"):
            self.L_ = _cholesky(K)
        if len(y):  # LAPACK's potrs as cho_solve calls it
            self.alpha_, _ = lapack.dpotrs(self.L_, np.asarray(y, dtype=float), lower=1)
        else:
            self.alpha_ = cho_solve((self.L_, True), y, check_finite=False)
        self.y_ = y
        return self

    @property
    def nbytes(self) -> int:
        """Bytes of the fitted arrays (the factor dominates: 8 n^2)."""
        nodes = getattr(self, "nodes_", None)
        extra = 0 if nodes is None else nodes.X.nbytes + nodes.w.nbytes + nodes.offsets.nbytes
        return extra + sum(getattr(self, a).nbytes for a in ("mu_", "S_", "L_", "alpha_", "y_"))

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent mean and variance ``[M]`` at deterministic points ``X [M, d]`` (lines 4-6)."""
        nodes = getattr(self, "nodes_", None)  # a GP fitted before nodes were kept: None
        Ks = self.kernel.expected(self.mu_, self.S_, X, quadrature=self.quadrature, nodes=nodes)
        mean = Ks.T @ self.alpha_
        if Ks.size:  # LAPACK's trtrs as solve_triangular calls it, in place of Ks
            v, _ = lapack.dtrtrs(self.L_, Ks, lower=1, overwrite_b=1)
        else:
            v = solve_triangular(self.L_, Ks, lower=True, check_finite=False)
        var = self.kernel.diag(X) - np.einsum("nm,nm->m", v, v)
        return mean, np.clip(var, 0.0, None)

    def loo(self) -> tuple[np.ndarray, np.ndarray]:
        """Leave-one-out predictive means and variances ``[N]`` in closed form (R&W eq. 5.12)."""
        K_inv = _inverse(self.L_)
        d = np.diag(K_inv)
        return self.y_ - self.alpha_ / d, 1.0 / d
