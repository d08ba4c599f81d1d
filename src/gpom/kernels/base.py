"""Kernel base class: hyperparameters declared once, optimised in log space, fixable.

A kernel subclass lists its hyperparameters in ``hyperparameter_names``; each ``name`` is a
constructor argument holding its value (a positive float, or for a length scale optionally one
value per input axis) and ``name_bounds`` holds ``(low, high)`` or ``"fixed"``. ``theta`` is the
log of the free values, in declaration order, as in scikit-learn.

Shapes: inputs ``[N, 2]`` (local coordinates of a tile), Gram matrices ``[N, M]``, gradients
``[N, M, P]`` with ``P`` the number of free hyperparameter elements.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpom.errors import InputError

if TYPE_CHECKING:
    from gpom.kernels.quadrature import GaussHermite, NodeSet

__all__ = ["Hyperparameter", "Kernel"]

Bounds = tuple[float, float] | str


@dataclass(frozen=True)
class Hyperparameter:
    """One hyperparameter: its name, how many elements it has, and its bounds (or ``"fixed"``)."""

    name: str
    n_elements: int
    bounds: Bounds

    @property
    def fixed(self) -> bool:
        return isinstance(self.bounds, str) and self.bounds == "fixed"


class Kernel:
    """Base class of covariance functions on 2D inputs, with expectations over Gaussian inputs."""

    hyperparameter_names: ClassVar[tuple[str, ...]] = ()

    # -- hyperparameter plumbing -------------------------------------------------------------
    def _values(self, name: str) -> np.ndarray:
        return np.atleast_1d(np.asarray(getattr(self, name), dtype=float))

    @property
    def hyperparameters(self) -> list[Hyperparameter]:
        """The declared hyperparameters, in order."""
        return [
            Hyperparameter(name, self._values(name).size, getattr(self, f"{name}_bounds"))
            for name in self.hyperparameter_names
        ]

    def _free_mask(self) -> np.ndarray:
        """For every hyperparameter element: True where it is free (not fixed)."""
        return np.concatenate(
            [np.full(h.n_elements, not h.fixed) for h in self.hyperparameters]
        ).astype(bool)

    @property
    def theta(self) -> np.ndarray:
        """Log of the free hyperparameter values ``[P]``."""
        values = [self._values(h.name) for h in self.hyperparameters if not h.fixed]
        return np.log(np.concatenate(values)) if values else np.zeros(0)

    @property
    def bounds(self) -> np.ndarray:
        """Log bounds ``[P, 2]`` of the free hyperparameters."""
        rows = [
            np.tile(np.log(np.asarray(h.bounds, dtype=float)), (h.n_elements, 1))
            for h in self.hyperparameters
            if not h.fixed
        ]
        return np.vstack(rows) if rows else np.zeros((0, 2))

    def with_theta(self, theta: np.ndarray) -> Kernel:
        """A copy of the kernel with the free hyperparameters set to ``exp(theta)``."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != self.theta.shape:
            raise InputError(f"theta: expected shape {self.theta.shape}, got {theta.shape}")
        new = copy.copy(self)
        i = 0
        for h in self.hyperparameters:
            if h.fixed:
                continue
            values = np.exp(theta[i : i + h.n_elements])
            i += h.n_elements
            old = getattr(self, h.name)
            setattr(new, h.name, float(values[0]) if np.ndim(old) == 0 else values)
        return new

    def get_params(self) -> dict:
        """Hyperparameter values and bounds, as constructor keywords."""
        params = {}
        for name in self.hyperparameter_names:
            value = getattr(self, name)
            params[name] = value.tolist() if isinstance(value, np.ndarray) else value
            params[f"{name}_bounds"] = getattr(self, f"{name}_bounds")
        return params

    def __repr__(self) -> str:
        args = ", ".join(
            f"{n}={np.round(getattr(self, n), 4)!r}" for n in self.hyperparameter_names
        )
        return f"{type(self).__name__}({args})"

    # -- point evaluations -------------------------------------------------------------------
    def _gram(self, X: np.ndarray, Y: np.ndarray, eval_gradient: bool):
        """``K [N, M]`` and, if asked, ``dK/dlog(value) [N, M, P_all]`` for all elements."""
        raise NotImplementedError

    def _diag(self, X: np.ndarray, eval_gradient: bool):
        """``k(x_i, x_i) [N]`` and, if asked, its gradient ``[N, P_all]`` for all elements."""
        raise NotImplementedError

    def __call__(self, X: np.ndarray, Y: np.ndarray | None = None, eval_gradient: bool = False):
        """Gram matrix ``k(X, Y)`` ``[N, M]`` (and its gradient w.r.t. ``theta``, ``[N, M, P]``)."""
        X = np.asarray(X, dtype=float)
        Y = X if Y is None else np.asarray(Y, dtype=float)
        if not eval_gradient:
            return self._gram(X, Y, False)
        K, dK = self._gram(X, Y, True)
        return K, dK[..., self._free_mask()]

    def diag(self, X: np.ndarray, eval_gradient: bool = False):
        """``k(x_i, x_i)`` ``[N]`` (and its gradient w.r.t. ``theta``, ``[N, P]``)."""
        X = np.asarray(X, dtype=float)
        if not eval_gradient:
            return self._diag(X, False)
        d, dd = self._diag(X, True)
        return d, dd[..., self._free_mask()]

    # -- expectations over Gaussian inputs (Girard) -------------------------------------------
    def quadrature_scale(self) -> float | None:
        """The length [m] against which an input's spread chooses its quadrature nodes
        (:class:`~gpom.kernels.quadrature.GaussHermite`); None: unknown, a fixed rule."""
        return None

    #: Whether :meth:`node_expectation` sums nodes itself (a class's constant).
    fuses_nodes: ClassVar[bool] = False

    def node_expectation(self, A, B, symmetric: bool) -> np.ndarray | None:
        """The expected Gram ``[N_A, N_B]`` of inputs given by their quadrature nodes
        (:class:`~gpom.kernels.quadrature.NodeSet` ``A``, ``B``: each entry the weighted sum of
        the kernel over both inputs' nodes; ``symmetric``: ``B`` is ``A``, its diagonal left to
        the caller), for kernels that sum the nodes themselves (compiled, without the kernel's
        array at every pair of nodes); None: the quadrature sums them
        (:meth:`GaussHermite.expectation <gpom.kernels.quadrature.GaussHermite.expectation>`)."""
        return None

    def expected(
        self,
        mu1: np.ndarray,
        S1: np.ndarray,
        mu2: np.ndarray | None = None,
        S2: np.ndarray | None = None,
        *,
        eval_gradient: bool = False,
        quadrature: GaussHermite | None = None,
        nodes: NodeSet | None = None,
    ):
        """Expected covariance between Gaussian inputs ``N(mu1_i, S1_i)`` and ``N(mu2_j, S2_j)``.

        With ``mu2`` omitted: the Girard Gram matrix of the first set, ``[N, N]``, whose
        off-diagonal entries are the double expectation ``E[k(x_i, x_j)]`` of independent inputs
        and whose diagonal is the single expectation ``E[k(x_i, x_i)]``. With ``S2`` omitted the
        second set is deterministic (test points). This base implementation uses Gauss-Hermite
        quadrature; kernels with a closed form override it. ``nodes``: the first set's
        quadrature nodes from :meth:`nodes` with the same ``quadrature``, computed once for many
        calls (a GP's fit and its predictions).
        """
        from gpom.kernels.quadrature import GaussHermite

        return (quadrature or GaussHermite()).expectation(
            self, mu1, S1, mu2, S2, eval_gradient=eval_gradient, nodes=nodes
        )

    def nodes(
        self, mu: np.ndarray, S: np.ndarray, quadrature: GaussHermite | None = None
    ) -> NodeSet | None:
        """The quadrature nodes of inputs ``N(mu_i, S_i)`` for :meth:`expected` to reuse; None
        for kernels that do not sum nodes themselves (``fuses_nodes``: a closed form, or the
        NN kernel without numba), which have no use for them."""
        if not self.fuses_nodes:
            return None
        from gpom.kernels.quadrature import GaussHermite

        q = quadrature or GaussHermite()
        return q.node_set(mu, S, self.quadrature_scale() if q.scale is None else q.scale)
