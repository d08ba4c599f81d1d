"""The joint expected Gram (:mod:`gpom.kernels.shared`) on dead-reckoned Killian Court: the first
N scans (default 1,000), ``gpom demo killian``'s protocol (every 10th scan held out, one free
point drawn uniformly along each held-out hit beam, hyperparameters learnt from exact-pose
inputs and shared by every variant, the PLSC calibrated on the held-out blocks of a second map
as :meth:`~gpom.core.mapper.GPOccupancyMap.fit` does it), scored at the held-out scans'
dead-reckoned poses ("own") and at their loop-closed poses ("loop closed").

    python benchmarks/experiments/killian_shared_errors.py [N] [variants] [--check]

Variants (comma-separated; default all):

- ``exact``: the dead-reckoned poses told exact (gpom's points, merged at 0.05 m);
- ``relative``: each pose's covariance given the first visit within 5 m (gpom's default);
- ``marginal``: dead reckoning's marginal covariances (gpom's points, merged at 0.05 m);
- ``independent``: the joint variant's inputs with the independent expected Gram: each point
  its own mean (the beam point at its dead-reckoned pose), its marginal covariance
  ``A_i + J_i P_ss J_i^T``, no merging; the control for ``joint``, which differs in the Gram only;
- ``grid``: the log-odds occupancy grid of the dead-reckoned scans (0.2 m, the demo's);
- ``joint``: the same inputs, the tiles' Gram by :func:`~gpom.kernels.shared.joint_expected_gram`
  over the chain's joint pose covariance (:func:`~gpom.kernels.shared.chain_pose_covariance`,
  the conditional rule), the test cross-covariances over each input's marginal.

The joint rule needs each point's scan, so its points are not merged (``merge_resolution=None``):
a merged point mixes the scans of every pass through its cell, and revisits far apart in the
chain are exactly the pairs whose shared error the rule models. Merging within a scan only would
keep the scan, but a scan's own points rarely share a 0.05 m cell (a beam's samples are 0.5 m
apart; neighbouring beams' are centimetres apart only near the robot), so it would save little.
A tile draws its ``max_points`` from the unmerged points as from the merged ones (in proportion
to the observations they stand for).

``--check`` adds the diagnostics of ``docs/shared_errors.md`` ("On the Killian log"): the
spread of the chain's poses; how far the held-out scans' dead-reckoned poses are from their
loop-closed ones, in metres and in the marginal covariance's terms; how much of one scan's
told-exact Gram the joint rule keeps; and the rule's Gram of two 4 m windows against Monte
Carlo over the model it is given.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.linalg import cho_solve

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.calibration import calibration_folds, fold_calibration
from gpom.core.gp import LocalGP, _cholesky, jitter_reported
from gpom.core.mapper import GPOccupancyMap
from gpom.core.training import TrainingSet, training_points
from gpom.core.uncertainty import beam_jacobians
from gpom.demos.killian import ANCHOR_RADIUS, HYPER_STRIDE, KILLIAN_MAPPER, _bounds, _exact
from gpom.evaluation import score_points, split_held_out, uniform_held_out_points
from gpom.io import datasets
from gpom.kernels.shared import chain_pose_covariance, joint_expected_gram
from gpom.parallel.tile_query import predict_tiles
from gpom.poses import (
    compose_jacobians,
    conditional_covariances,
    first_visit_anchors,
    graph_dead_reckoning,
    optimize_pose_graph,
    relative_increments,
)

EVERY = 10  # every EVERY-th scan held out
SEED = 0
VARIANTS = ("exact", "relative", "marginal", "independent", "joint", "grid")
RESOLUTION = 0.2  # the grid's cells [m], as the demo's
UNCERTAIN = (0.35, 0.65)
#: How the joint Gram's tiles went: fitted, least eigenvalue (share of the mean diagonal), tiles
#: whose Gram was not PSD and the mass of their negative eigenvalues (share of the positive).
GRAM = dict(tiles=0, least=np.inf, clipped=0, clipped_share=0.0)


# -- the joint rule in the tiles -------------------------------------------------------------
class JointGP(LocalGP):
    """A tile's GP whose Gram is the joint expected Gram of its points; its predictions (the
    test cross-covariance over each input's marginal ``S``) are :class:`LocalGP`'s."""

    def __init__(self, kernel, noise, quadrature, own, jacobian, scan, pose_cov):
        super().__init__(kernel, noise, quadrature)
        self.own, self.jacobian, self.scan, self.pose_cov = own, jacobian, scan, pose_cov

    def fit(self, mu, S, y, extra_noise=None):
        self.mu_, self.S_ = mu, S
        self.nodes_ = self.kernel.nodes(mu, S, self.quadrature)
        K = joint_expected_gram(
            self.kernel,
            mu,
            self.own,
            self.jacobian,
            self.scan,
            self.pose_cov,
            quadrature=self.quadrature,
        )
        # the rule's Gram approximates a PSD expectation; where it is not PSD (wide pose errors),
        # its negative eigenvalues are set to zero before the noise goes on, and counted
        w, V = np.linalg.eigh(0.5 * (K + K.T))
        low = float(w[0]) / float(np.mean(np.diag(K)))
        GRAM["tiles"] += 1
        GRAM["least"] = min(GRAM["least"], low)
        if w[0] < 0:
            GRAM["clipped"] += 1
            GRAM["clipped_share"] += float(-w[w < 0].sum() / w[w > 0].sum())
            K = (V * np.clip(w, 0.0, None)) @ V.T
        idx = np.arange(len(y))
        K[idx, idx] += self.noise**2 + (0.0 if extra_noise is None else extra_noise)
        with jitter_reported("joint GP fit"):
            self.L_ = _cholesky(K)
        self.alpha_ = cho_solve((self.L_, True), np.asarray(y, dtype=float))
        self.y_ = y
        return self


def _hash(cov: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each covariance's bits (FNV-style)."""
    bits = np.ascontiguousarray(cov.reshape(len(cov), -1)).view(np.uint64)
    h = np.full(len(cov), 0xCBF29CE484222325, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for k in range(bits.shape[1]):
            h = (h ^ bits[:, k]) * np.uint64(0x100000001B3)
    return h


class JointMap(GPOccupancyMap):
    """:class:`GPOccupancyMap` whose tiles (and the calibration's second map) fit
    :class:`JointGP`: ``attach`` gives it each training point's own covariance, Jacobian and
    scan, and the scans' joint pose covariance; a tile's points are found again by their
    covariances' bits (the tile passes them in its own frame, untouched)."""

    def attach(self, mean, own, jacobian, scan, cov, pose_cov) -> JointMap:
        self.joint_ = dict(mean=mean, own=own, J=jacobian, scan=scan, P=pose_cov)
        h = _hash(cov)
        order = np.argsort(h, kind="stable")
        self.joint_.update(order=order, keys=h[order], cov=cov)
        return self

    def _rows(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        j = self.joint_
        h = _hash(cov)
        lo = np.searchsorted(j["keys"], h, "left")
        hi = np.searchsorted(j["keys"], h, "right")
        if np.any(hi == lo):
            raise AssertionError("a tile's point is not in the map's training set")
        rows = j["order"][np.minimum(lo, len(j["order"]) - 1)]
        unique = hi - lo == 1
        shift = np.median(j["mean"][rows[unique]] - mean[unique], axis=0)  # the tile's frame
        for i in np.flatnonzero(~unique):  # equal covariances: the candidate at the right place
            cands = j["order"][lo[i] : hi[i]]
            rows[i] = cands[np.argmin(np.linalg.norm(j["mean"][cands] - mean[i] - shift, axis=1))]
        if not (
            np.allclose(j["mean"][rows] - shift, mean, atol=1e-6)
            and np.array_equal(j["cov"][rows], cov)
        ):
            raise AssertionError("a tile's points were not found again")
        return rows

    def _fit_gp(self, mean, cov, y):
        j = self.joint_
        rows = self._rows(mean, cov)
        scans, local = np.unique(j["scan"][rows], return_inverse=True)
        P = j["P"][np.ix_(scans, scans)]
        gp = JointGP(self.kernel_, self.noise_, self.quadrature_, j["own"][rows], j["J"][rows],
                     local.ravel(), P)  # fmt: skip
        return gp.fit(mean, cov, y)


# -- the log ---------------------------------------------------------------------------------
def setup(n: int) -> dict:
    """The first ``n`` scans: dead-reckoned and loop-closed poses, the covariances, the
    training and held-out scans, the held-out points at both poses, the hyperparameters."""
    log = datasets.killian(max_scans=n)
    v = log.scan_vertex
    dr, marginal = graph_dead_reckoning(log)
    loop_closed, _ = optimize_pose_graph(log)
    relative = conditional_covariances(log, dr, first_visit_anchors(dr, ANCHOR_RADIUS), loops=False)
    zero = np.zeros((len(v), 3, 3))
    scans = log.with_poses(dr[v], zero).scans
    train0, test = split_held_out(scans, EVERY)
    held = np.arange(len(v)) % EVERY == 0
    truth_scans = split_held_out(log.with_poses(loop_closed[v], zero).scans, EVERY)[1]
    params = {**KILLIAN_MAPPER, "random_state": SEED}
    hyper = GPOccupancyMap(**params, n_jobs=1).fit(_exact(train0[::HYPER_STRIDE]))
    shared = {**params, "kernel": hyper.kernel_, "noise": hyper.noise_, "optimize": False}
    return dict(
        log=log,
        v=v,
        dr=dr,
        covs={"exact": np.zeros_like(marginal), "relative": relative, "marginal": marginal},
        train_vertex=v[~held],
        train0=train0,
        own=uniform_held_out_points(test, seed=SEED),
        truth=uniform_held_out_points(truth_scans, seed=SEED),
        loop_closed=loop_closed,
        shared=shared,
    )


def joint_inputs(s: dict) -> dict:
    """The unmerged training points of the training scans with what the joint rule needs: own
    means and covariances (pose exact), Jacobians (at each scan's marginal covariance), scans,
    marginal covariances, and the chain's joint pose covariance of the training scans."""
    train, tv, dr = s["train0"], s["train_vertex"], s["dr"]
    settings = {**GPOccupancyMap(**s["shared"])._point_settings(), "merge_resolution": None}
    own = training_points(train, **settings)  # scans told exact: own means and covariances
    pose = np.stack([sc.pose for sc in train])
    mount = np.stack([sc.mount for sc in train])
    if np.any(mount):
        raise AssertionError("a mounted sensor: the beams' reach is not the distance to the pose")
    d = own.mean - pose[own.scan, :2]
    reach = np.linalg.norm(d, axis=1)
    bearing = np.arctan2(d[:, 1], d[:, 0]) - pose[own.scan, 2]
    from gpom.core.geometry import beam_points

    if not np.allclose(beam_points(pose[own.scan], mount[own.scan], reach, bearing), own.mean):
        raise AssertionError("the beams were not recovered from the points")
    # the chain over the vertices up to the last training scan, then the training scans'
    last = int(tv.max()) + 1
    F, _ = compose_jacobians(dr[: last - 1], relative_increments(dr[:last]))
    t0 = time.perf_counter()
    P = chain_pose_covariance(F, s["covs"]["marginal"][:last])[np.ix_(tv, tv)]
    Pss = P[np.arange(len(tv)), np.arange(len(tv))]
    J = beam_jacobians(pose, Pss, mount, reach, bearing, own.scan)
    cov = own.cov + J @ Pss[own.scan] @ J.swapaxes(-1, -2)
    cov = 0.5 * (cov + cov.swapaxes(-1, -2))
    print(
        f"joint inputs: {len(own)} points, chain covariance {P.shape} "
        f"({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )
    return dict(own=own, J=J, cov=cov, P=P)


def fit_variant(name: str, s: dict, inputs: dict | None):
    """The fitted map of a variant (hyperparameters ``s["shared"]``, its own PLSC)."""
    v, train0 = s["v"], s["train0"]
    if name == "grid":
        settings = GPOccupancyMap(**s["shared"])._point_settings()
        bounds = _bounds(train0, training_points(train0, **settings), RESOLUTION)
        return OccupancyGridMap(resolution=RESOLUTION).fit(train0, bounds=bounds)
    if name in ("exact", "relative", "marginal"):
        c = s["covs"][name]
        train, _ = split_held_out(s["log"].with_poses(s["dr"][v], c[v]).scans, EVERY)
        return GPOccupancyMap(**s["shared"], n_jobs=1).fit(train)
    own = inputs["own"]
    training = TrainingSet(own.mean, inputs["cov"], own.y, own.scan, dict(own.counts))
    # the PLSC calibrated as fit() does it: the held-out blocks kept out of a second map
    folds = calibration_folds(len(train0))
    sets = [training.subset(folds[training.scan] == g) for g in range(int(folds.max()) + 1)]
    anchor = np.asarray(train0[0].pose[:2], dtype=float)
    calibration = fold_calibration(train0, folds, sets, None, anchor, SEED)
    cls = JointMap if name == "joint" else GPOccupancyMap
    gp = cls(**{**s["shared"], "merge_resolution": None}, n_jobs=1)
    if name == "joint":
        gp.attach(own.mean, own.cov, inputs["J"], own.scan, inputs["cov"], inputs["P"])
    return gp.fit_training(training, calibration=calibration, anchor=anchor)


def score(gp, s: dict) -> dict:
    own, truth = s["own"], s["truth"]
    points = np.vstack([own.points, truth.points])
    out = {}
    if isinstance(gp, OccupancyGridMap):
        p = gp.predict_proba(points)
    else:
        mean, var, info = predict_tiles(gp, points, workers=1)
        p = gp.proba_from_latent(mean, var)
        out["plsc"] = (float(gp.classifier_.offset_), float(gp.classifier_.scale_))
        out["calibration"] = gp.calibration_
        out["tiles"] = int(info["tiles"])
    for key, held, q in (("own", own, p[: len(own)]), ("truth", truth, p[len(own) :])):
        sc = score_points(held, q)
        out[key] = (sc["auc"], sc["nll"], sc["ece"])
    q = p[: len(own)]
    out["uncertain"] = float(np.mean((q > UNCERTAIN[0]) & (q < UNCERTAIN[1])))
    if isinstance(gp, JointMap):
        out["gram"] = {**GRAM, "clipped_share": GRAM["clipped_share"] / max(1, GRAM["clipped"])}
    return out


# -- diagnostics -----------------------------------------------------------------------------
def check(s: dict, inputs: dict) -> None:
    """Why the joint rule cannot give the dead-reckoned map its shape back (docs)."""
    tv, P = s["train_vertex"], inputs["P"]
    sd = np.sqrt(np.diagonal(P[np.arange(len(tv)), np.arange(len(tv))], axis1=1, axis2=2))
    print("\nchain pose spread (std x, y [m], heading [rad]) at training scans:")
    for q in (0.1, 0.25, 0.5, 0.75, 1.0):
        k = min(len(tv) - 1, int(q * len(tv)))
        print(f"  scan {tv[k]:4d}: {sd[k, 0]:.2f} {sd[k, 1]:.2f} {sd[k, 2]:.3f}")
    # distance of the held-out scans' dead-reckoned poses from their loop-closed ones
    held = s["v"][np.arange(len(s["v"])) % EVERY == 0]
    gap = np.linalg.norm(s["dr"][held, :2] - s["loop_closed"][held, :2], axis=1)
    print(
        "held-out scans, dead-reckoned to loop-closed position [m]: median "
        f"{np.median(gap):.1f}, 90% {np.quantile(gap, 0.9):.1f}; within 1 m: "
        f"{np.mean(gap < 1):.2f}, within 2 * the tile window (8 m): {np.mean(gap < 8):.2f}"
    )
    # and in the dead reckoning's own marginal standard deviations (chi-square, 2 dof: median
    # 1.39 if the covariance is honest)
    d = s["dr"][held, :2] - s["loop_closed"][held, :2]
    C = s["covs"]["marginal"][held, :2, :2] + 1e-12 * np.eye(2)
    m2 = np.einsum("ni,ni->n", d, np.linalg.solve(C, d[..., None])[..., 0])
    print(
        f"  squared Mahalanobis distance under the marginal covariance: median {np.median(m2):.2f}"
        f" (1.39 if honest), 90% {np.quantile(m2, 0.9):.2f} (4.61)"
    )
    # the Gram of one scan's points in a late tile: how much of the told-exact Gram's contrast
    # (hit against its free neighbours) the joint rule keeps, the translation's share apart
    kernel = s["shared"]["kernel"]
    own = inputs["own"]
    for q in (0.1, 0.5, 0.9):
        k = int(q * len(tv))
        rows = np.flatnonzero(own.scan == k)
        rng = np.random.default_rng(0)
        rows = rows[np.linalg.norm(own.mean[rows] - s["train0"][k].pose[:2], axis=1) < 3.0]
        rows = np.sort(rng.choice(rows, min(80, len(rows)), replace=False))
        mu = own.mean[rows] - own.mean[rows].mean(axis=0)
        Pk = P[k, k][None]
        J = inputs["J"][rows]
        sc = np.zeros(len(rows), dtype=np.int64)
        told = kernel.expected(mu, own.cov[rows])
        joint = joint_expected_gram(kernel, mu, own.cov[rows], J, sc, Pk)
        rot = Pk.copy()
        rot[0, :2, :] = rot[0, :, :2] = 0.0  # the heading's error only
        heading = joint_expected_gram(kernel, mu, own.cov[rows], J, sc, rot)
        indep = joint_expected_gram(kernel, mu, own.cov[rows], J, sc, Pk, rule="independent")
        off = ~np.eye(len(rows), dtype=bool)

        def contrast(K, off=off):  # the spread of a row's off-diagonal values
            return float(np.mean(np.std(K, axis=1, where=off)))

        print(
            f"scan {tv[k]}: {len(rows)} points within 3 m; off-diagonal spread of the Gram "
            f"(told exact 1): joint {contrast(joint) / contrast(told):.2f}, heading error only "
            f"{contrast(heading) / contrast(told):.2f}, independent "
            f"{contrast(indep) / contrast(told):.2f}"
        )


def rule_accuracy(s: dict, inputs: dict, where: float = 0.9, draws: int = 4000) -> None:
    """The joint Gram of one window's points (a 4 m box about a training scan's position
    ``where`` along the chain, 150 points drawn) by the conditional rule against Monte Carlo
    over joint draws of the linear model it is given (poses ``e ~ N(0, P)``, own errors)."""
    own, P, tv = inputs["own"], inputs["P"], s["train_vertex"]
    kernel = s["shared"]["kernel"]
    centre = s["train0"][int(where * len(tv))].pose[:2]
    box = np.flatnonzero(np.all(np.abs(own.mean - centre) <= 2.0, axis=1))
    rows = np.sort(np.random.default_rng(1).choice(box, min(150, len(box)), replace=False))
    scans, local = np.unique(own.scan[rows], return_inverse=True)
    Pw = P[np.ix_(scans, scans)]
    mu, A, J = own.mean[rows] - centre, own.cov[rows], inputs["J"][rows]
    K = {
        k: joint_expected_gram(kernel, mu, A, J, local, Pw, sigma_points=k)
        for k in ("unscented", "gauss-hermite")
    }
    K["independent"] = joint_expected_gram(kernel, mu, A, J, local, Pw, rule="independent")
    big = Pw.transpose(0, 2, 1, 3).reshape(3 * len(scans), 3 * len(scans))
    w, V = np.linalg.eigh(0.5 * (big + big.T))
    root = V * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(2)
    own_root = np.linalg.cholesky(A + 1e-12 * np.eye(2))
    mc = np.zeros((len(rows), len(rows)))
    for _ in range(draws):
        e = (root @ rng.normal(size=len(big))).reshape(len(scans), 3)[local]
        x = (
            mu
            + np.einsum("nij,nj->ni", J, e)
            + np.einsum("nij,nj->ni", own_root, rng.normal(size=mu.shape))
        )
        mc += kernel(x)
    mc /= draws
    off = ~np.eye(len(rows), dtype=bool)
    var = float(kernel.variance)
    sd = np.sqrt(np.diagonal(Pw[np.arange(len(scans)), np.arange(len(scans))], axis1=1, axis2=2))
    print(
        f"window at scan {tv[int(where * len(tv))]} ({len(rows)} points of {len(scans)} scans, "
        f"pose std up to {sd[:, :2].max():.1f} m, {sd[:, 2].max():.2f} rad); largest error "
        f"against {draws} Monte Carlo draws, share of the variance (least eigenvalue):"
    )
    print(f"  Monte Carlo: ({np.linalg.eigvalsh(mc)[0] / var:.3f})")
    for k, G in K.items():
        err = np.abs(G - mc)[off].max() / var
        print(f"  {k}: {err:.3f} ({np.linalg.eigvalsh(G)[0] / var:.3f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n", nargs="?", type=int, default=1000)
    parser.add_argument("variants", nargs="?", default=",".join(VARIANTS))
    parser.add_argument("--check", action="store_true")
    a = parser.parse_args()
    names = a.variants.split(",")
    unknown = set(names) - set(VARIANTS)
    if unknown:
        raise SystemExit(f"unknown variants {sorted(unknown)}; choose from {VARIANTS}")
    t = time.perf_counter()
    s = setup(a.n)
    print(
        f"{len(s['v'])} scans; {len(s['own'])} held-out points; hyperparameters "
        f"{s['shared']['kernel']!r}, noise {s['shared']['noise']:.3f} "
        f"({time.perf_counter() - t:.0f} s)",
        flush=True,
    )
    inputs = joint_inputs(s) if a.check or {"independent", "joint"} & set(names) else None
    if a.check:
        check(s, inputs)
        for where in (0.3, 0.9):
            rule_accuracy(s, inputs, where)
    rows = []
    for name in names:
        t = time.perf_counter()
        gp = fit_variant(name, s, inputs)
        r = score(gp, s)
        r["seconds"] = time.perf_counter() - t
        rows.append((name, r))
        print(f"{name}: {r}", flush=True)
        del gp
    print("\n| variant | own poses AUC / NLL / ECE | loop-closed poses AUC / NLL / ECE "
          "| own p in (0.35, 0.65) | s |")  # fmt: skip
    print("|---|---|---|---|---|")
    for name, r in rows:
        own, truth = (" / ".join(f"{x:.3f}" for x in r[k]) for k in ("own", "truth"))
        print(f"| {name} | {own} | {truth} | {r['uncertain']:.2f} | {r['seconds']:.0f} |")


if __name__ == "__main__":
    main()
