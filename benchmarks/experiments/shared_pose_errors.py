"""Shared pose errors in the expected Gram (:mod:`gpom.kernels.shared`): does modelling them help?

``python benchmarks/experiments/shared_pose_errors.py [--part accuracy|map|both] [--seeds 3]``

A 10 x 8 m room with two boxes, a 2-D laser (61 beams over 270 degrees, 8 m, range noise
0.02 m) driven once round it and back along the start (60 poses 0.5 m apart), the poses dead
reckoned from noisy odometry (per 0.5 m step 0.01 m along, 0.01 m across, 0.005 rad; "3x":
three times the standard deviations), the first pose exact. Each training point (gpom's own
:func:`~gpom.core.training.training_points`, 1 in 12 kept) has its own covariance (range and
bearing noise, the scan told exact), its map from its scan's pose error (the pose's rotation
about the sensor), and the scans' joint pose covariance along the chain.

- ``accuracy``: the joint expected Gram of 60 points of 6 consecutive scans late in the chain
  (the neural-network kernel, bias 10, length scales 0.05, 0.1 and 0.2 m) by each rule against
  Monte Carlo over 100,000 joint draws of poses and own errors; the largest error as a share of
  the kernel's variance, and the CPU time of each rule on one map's training points.
- ``map``: one GP over the whole room (the NN kernel, bias 10 and length scale 0.1 m fixed, its
  variance and noise fitted by gpom's marginal likelihood on a third of the points from the
  true poses, then fixed),
  told exact (the dead-reckoned means, no covariance), the independent covariances (gpom
  today: each input its marginal), and the joint rule (:func:`joint_expected_gram`); the test
  cross-covariances over each input's marginal. Latent predictions at 0.1 m cells within
  0.3 m of a true beam, the probit fitted on the GP's leave-one-out predictions (the paper's),
  scored against the truth: NLL (log loss) and AUC.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gpom.core.classifier import PLSC
from gpom.core.gp import LocalGP, optimize_hyperparameters
from gpom.core.scan import Scan, SensorModel
from gpom.core.training import training_points
from gpom.evaluation.metrics import log_loss, roc_auc_score
from gpom.kernels import GaussHermite, NeuralNetworkKernel
from gpom.kernels.shared import (
    chain_pose_covariance,
    joint_expected_gram,
    marginal_covariance,
)
from gpom.poses import compose_jacobians, dead_reckoning, relative_increments
from gpom.sim.laser import poses_along, simulate_scans
from gpom.sim.worlds import World

STEP_STD = np.array([0.01, 0.01, 0.005])  # odometry noise per 0.5 m step (x, y, theta)
KEEP_EVERY = 12  # training points kept (1 in KEEP_EVERY, at random)
RULES = ("told exact", "independent", "joint")
LENGTHSCALE = 0.1  # the map's kernel: bias 10 and this length scale fixed [m]


def room() -> tuple[World, np.ndarray]:
    """The room and its path (round the boxes, then back along the start)."""
    world = World.empty((0.0, 0.0, 10.0, 8.0), 0.05)
    for x0, y0, x1, y1 in [(0, 0, 10, 0.2), (0, 7.8, 10, 8), (0, 0, 0.2, 8), (9.8, 0, 10, 8)]:
        world.fill_rectangle(x0, y0, x1, y1)
    world.fill_rectangle(3.0, 3.2, 4.2, 4.8)
    world.fill_rectangle(6.5, 2.5, 7.3, 5.5)
    path = np.array([[1.5, 1.5], [8.5, 1.5], [8.5, 6.5], [1.5, 6.5], [1.5, 1.5], [5.0, 1.5]])
    return world, path


def chain(seed: int, noise: float):
    """True poses, scans told their dead-reckoned poses, and the joint pose covariance."""
    world, path = room()
    true = poses_along(path, 0.5)
    rng = np.random.default_rng(seed)
    inc = relative_increments(true)
    std = noise * STEP_STD
    told, covs = dead_reckoning(
        inc + rng.normal(size=inc.shape) * std, np.tile(np.diag(std**2), (len(inc), 1, 1)), true[0]
    )
    F, _ = compose_jacobians(told[:-1], relative_increments(told))
    joint = chain_pose_covariance(F, covs)
    sensor = SensorModel(range_std=0.02, max_range=8.0)
    scans = simulate_scans(world, true, sensor, 61, 1.5 * np.pi, rng=rng)
    return world, true, told, covs, joint, scans


def training(scans: list[Scan], poses: np.ndarray, covs: np.ndarray | None, keep: np.ndarray):
    """gpom's training points of the scans told ``poses`` (and ``covs``), the ``keep`` ones."""
    told = [
        Scan(
            pose=p,
            ranges=s.ranges,
            bearings=s.bearings,
            pose_cov=np.zeros((3, 3)) if covs is None else c,
            sensor=s.sensor,
        )
        for s, p, c in zip(scans, poses, covs if covs is not None else poses, strict=True)
    ]
    return training_points(told).subset(keep)


def problem(seed: int, noise: float):
    """Everything one map needs: the dead-reckoned points' means, own and marginal covariances,
    Jacobians, scans and joint pose covariance; the true points; the truth at test cells."""
    world, true, told, covs, joint, scans = chain(seed, noise)
    n_all = len(training(scans, told, None, slice(None)))
    keep = np.sort(np.random.default_rng(seed + 100).permutation(n_all)[: n_all // KEEP_EVERY])
    own = training(scans, told, None, keep)  # told exact: own covariances, means at the poses
    full = training(scans, told, covs, keep)  # gpom today: marginal covariances
    exact = training(scans, true, None, keep)  # from the true poses (hyperparameters, test cells)
    # the point's position as a linear map of its pose error: the pose's rotation about itself
    d = own.mean - told[own.scan, :2]
    J = np.zeros((len(own), 2, 3))
    J[:, 0, 0] = J[:, 1, 1] = 1.0
    J[:, 0, 2], J[:, 1, 2] = -d[:, 1], d[:, 0]
    res = 0.1
    gx, gy = np.meshgrid(np.arange(0.25, 9.8, res), np.arange(0.25, 7.8, res))
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    near = np.min(
        np.linalg.norm(cells[:, None] - exact.mean[None, ::3], axis=-1), axis=1
    )  # cells a true beam passed near
    cells = cells[near < 0.3]
    truth = world.is_occupied(cells)
    centre = np.array([5.0, 4.0])  # the GP's frame (the NN kernel is not stationary)
    return dict(
        mean=full.mean - centre,
        own_mean=own.mean - centre,
        own=own.cov,
        total=full.cov,
        J=J,
        scan=own.scan,
        joint=joint,
        y=own.y,
        exact=exact,
        told=told,
        centre=centre,
        cells=cells - centre,
        truth=truth,
    )


def monte_carlo(kernel, mean, own, J, scan, P, n_draws: int, rng, poses=None):
    """``E[k(x_i, x_j)]`` and its standard errors by Monte Carlo over joint draws of the poses
    and the own errors: the inputs moved by ``J e`` (``poses`` None), or each scan's points
    moved rigidly with its drawn pose (``poses [S, 3]``, the told ones: the points' positions in
    their scan's frame kept)."""
    scans = np.unique(scan)
    p = J.shape[-1]
    big = np.block([[P[s, t] for t in scans] for s in scans])
    root = np.linalg.cholesky(big + 1e-15 * np.eye(len(big)))
    own_root = np.linalg.cholesky(own + 1e-15 * np.eye(own.shape[-1]))
    where = np.searchsorted(scans, scan)
    if poses is not None:
        pose = poses[scan]
        c, s_ = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        rel = mean - pose[:, :2]
        local = np.column_stack([c * rel[:, 0] + s_ * rel[:, 1], -s_ * rel[:, 0] + c * rel[:, 1]])
    K, K2 = np.zeros((len(mean), len(mean))), np.zeros((len(mean), len(mean)))
    for _ in range(n_draws):
        e = (root @ rng.normal(size=len(big))).reshape(len(scans), p)[where]
        if poses is None:
            x = mean + np.einsum("nij,nj->ni", J, e)
        else:
            th = pose[:, 2] + e[:, 2]
            c, s_ = np.cos(th), np.sin(th)
            x = pose[:, :2] + e[:, :2]
            x = x + np.column_stack(
                [c * local[:, 0] - s_ * local[:, 1], s_ * local[:, 0] + c * local[:, 1]]
            )
        x += np.einsum("nij,nj->ni", own_root, rng.normal(size=mean.shape))
        k = kernel(x)
        K += k
        K2 += k * k
    K /= n_draws
    return K, np.sqrt(np.clip(K2 / n_draws - K**2, 0.0, None) / n_draws)


RULE_ROWS = [
    ("independent", "unscented"),
    ("difference", "unscented"),
    ("conditional", "mean"),
    ("conditional", "unscented"),
    ("conditional", "gauss-hermite"),
]


def accuracy(n_draws: int = 100_000) -> None:
    print(
        "Largest error of the joint expected Gram against Monte Carlo (share of the kernel's "
        "variance; 60 points of scans 40-45)"
    )
    print(
        "| noise | kernel | MC | independent | difference | conditional, mean | unscented "
        "| 3^p | 3 s.e. |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for noise in (1.0, 3.0):
        pr = problem(0, noise)
        scan = pr["scan"]
        rng = np.random.default_rng(1)
        sel = np.sort(
            np.concatenate(
                [rng.choice(np.flatnonzero(scan == s), 10, replace=False) for s in range(40, 46)]
            )
        )
        args = (pr["own_mean"][sel], pr["own"][sel], pr["J"][sel], scan[sel], pr["joint"])
        told = pr["told"] - np.append(pr["centre"], 0.0)
        sd = np.sqrt(np.diagonal(pr["joint"][43, 43]))
        off = ~np.eye(len(sel), dtype=bool)
        for ell in (0.05, 0.1, 0.2):
            kernel = NeuralNetworkKernel(1.0, 10.0, ell)
            for name, poses in (("linear", None), ("rigid", told)):
                mc, se = monte_carlo(kernel, *args, n_draws, np.random.default_rng(2), poses)
                row = [
                    np.max(
                        np.abs(joint_expected_gram(kernel, *args, rule=r, sigma_points=k) - mc)[off]
                    )
                    for r, k in RULE_ROWS
                ]
                print(
                    f"| {noise:g}x ({sd[0]:.2f} m, {sd[2]:.3f} rad) | l = {ell} m | {name} | "
                    + " | ".join(f"{r:.4f}" for r in row)
                    + f" | {3 * se[off].max():.4f} |"
                )
    # cost on a whole map's training points
    pr = problem(0, 3.0)
    kernel = NeuralNetworkKernel(1.0, 10.0, 0.1)
    print(f"\nCPU seconds of the Gram of one map's {len(pr['scan'])} training points (l = 0.1 m):")
    for rule, kind in RULE_ROWS:
        t0 = time.process_time()
        joint_expected_gram(
            kernel,
            pr["own_mean"],
            pr["own"],
            pr["J"],
            pr["scan"],
            pr["joint"],
            rule=rule,
            sigma_points=kind,
        )
        print(f"  {rule} ({kind}): {time.process_time() - t0:.2f} s")


def scores(gp: LocalGP, pr: dict, K: np.ndarray | None, mean, cov) -> tuple[float, float]:
    """NLL and AUC at the test cells of a GP fitted on the Gram ``K`` (None: its own)."""
    if K is not None:  # fit on the given Gram: the factor and weights by hand
        from scipy.linalg import cho_factor, cho_solve

        Kn = K + gp.noise**2 * np.eye(len(K))
        cf = cho_factor(Kn, lower=True)
        alpha = cho_solve(cf, pr["y"])
        Kinv_diag = np.diag(cho_solve(cf, np.eye(len(K))))
        loo_mean, loo_var = pr["y"] - alpha / Kinv_diag, 1.0 / Kinv_diag
        Ks = gp.kernel.expected(mean, cov, pr["cells"], quadrature=gp.quadrature)
        mu = Ks.T @ alpha
        var = gp.kernel.diag(pr["cells"]) - np.einsum("nm,nm->m", Ks, cho_solve(cf, Ks))
    else:
        gp.fit(mean, cov, pr["y"])
        loo_mean, loo_var = gp.loo()
        mu, var = gp.predict(pr["cells"])
    var = np.clip(var, 1e-12, None)
    plsc = PLSC(prior_variance=float(gp.kernel.variance)).fit(loo_mean, loo_var, pr["y"])
    p = plsc.predict_proba(mu, var)
    t = pr["truth"].astype(int)
    return log_loss(t, p), roc_auc_score(t, p)


def maps(seeds: int) -> None:
    print("| odometry noise | seed | told exact | independent | joint |")
    print("|---|---|---|---|---|")
    fitted = {}
    for noise in (1.0, 3.0):
        for seed in range(seeds):
            pr = problem(seed, noise)
            if seed not in fitted:  # hyperparameters from the true poses' points, per seed
                ex = pr["exact"].subset(slice(None, None, 3))  # a third: a quick fit
                k0 = NeuralNetworkKernel(
                    1.0, 10.0, LENGTHSCALE, bias_bounds="fixed", lengthscale_bounds="fixed"
                )
                k, s, _ = optimize_hyperparameters(
                    k0, 0.3, (0.05, 2.0), [(ex.mean - pr["centre"], ex.cov, ex.y)], n_restarts=0
                )
                fitted[seed] = (k, s)
            k, s = fitted[seed]
            q = GaussHermite().for_kernel(k)
            gp = LocalGP(k, s, q)
            zero = np.zeros_like(pr["own"])
            cells = []
            t0 = time.process_time()
            cells.append(scores(gp, pr, None, pr["own_mean"], zero))
            cells.append(scores(gp, pr, None, pr["mean"], pr["total"]))
            K = joint_expected_gram(
                k, pr["own_mean"], pr["own"], pr["J"], pr["scan"], pr["joint"], quadrature=q
            )
            total = marginal_covariance(pr["own"], pr["J"], pr["scan"], pr["joint"])
            cells.append(scores(gp, pr, K, pr["own_mean"], total))
            low = np.linalg.eigvalsh(K)[0]  # the rule's rounding of a PSD expectation
            print(
                f"| {noise:g}x | {seed} | "
                + " | ".join(f"{nll:.3f} ({auc:.3f})" for nll, auc in cells)
                + f" |  ({len(pr['y'])} points, variance {k.variance:.2f}, noise {s:.2f}, "
                f"joint Gram's least eigenvalue {low:.4f}, {time.process_time() - t0:.0f} s)"
            )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("accuracy", "map", "both"), default="both")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--draws", type=int, default=100_000)
    a = parser.parse_args()
    if a.part in ("accuracy", "both"):
        accuracy(a.draws)
    if a.part in ("map", "both"):
        maps(a.seeds)
