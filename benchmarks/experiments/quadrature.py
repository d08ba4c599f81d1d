"""The Gauss-Hermite rule's error against the input's spread, behind
:data:`gpom.kernels.quadrature.SPREAD_LIMITS` and ``POINT_SPREAD``.

For neural-network kernels of several length scales and biases (variance 1), inputs in a
tile's frame (+-2 m, a fifth of them near its origin) with covariances of widest standard
deviation ``rho * kernel.quadrature_scale()`` (random shape and heading): the largest error of a
fixed ``q x q`` rule (thin axes one node, as gpom's) against a 30 x 30 rule, over the Girard
Gram of the inputs and their expected kernel at 40 test points. The 30-point reference is
checked against Monte Carlo (400,000 draws a pair) on overlapping pairs, where the kernel's
kink makes the rule converge slowest. ``python benchmarks/experiments/quadrature.py``.

``--dim 3``: the same in 3-D for inputs round, planar (one thin axis, as a ground robot's points)
and needle-like (two thin axes), fixed ``n^3`` rules against gpom's rule, which gives each
principal axis its own count: the largest error against Monte Carlo (200,000 draws a pair, less
two standard errors) over the Gram's pairs and against a 16^3 rule at test points, and the mean
number of nodes an input gets.
"""

import sys

import numpy as np

from gpom.kernels.neural_network import NeuralNetworkKernel
from gpom.kernels.quadrature import GaussHermite

KERNELS = [(10.0, 0.05), (10.0, 0.2), (10.0, 1.0), (1.0, 0.5), (1.0, 2.0), (3.0, 0.3)]
SPREADS = [0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7]
COUNTS = [1, 2, 4, 6, 8, 10]
#: 30 nodes on every axis, thin ones too (a scale so small that no axis counts as a point)
REFERENCE = GaussHermite(30, max_points=30, scale=1e-9)


def inputs(rng, n, sd):
    mu = rng.uniform(-2, 2, (n, 2))
    mu[: n // 5] = rng.uniform(-0.3, 0.3, (n // 5, 2))
    mu[1] = mu[0] + 0.5 * sd  # overlapping
    ang = rng.uniform(0, np.pi, n)
    c, s = np.cos(ang), np.sin(ang)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    D = np.zeros((n, 2, 2))
    D[:, 0, 0] = sd**2
    D[:, 1, 1] = (sd * rng.uniform(0.1, 1, n)) ** 2
    return mu, R @ D @ R.swapaxes(1, 2)


def monte_carlo(kernel, mu, S, i, j, rng, draws=400_000):
    La, Lb = np.linalg.cholesky(S[i]), np.linalg.cholesky(S[j])
    xa = mu[i] + rng.normal(size=(draws, 2)) @ La.T
    xb = mu[j] + rng.normal(size=(draws, 2)) @ Lb.T
    k = nn_pairs(kernel, xa, xb)
    return k.mean(), k.std() / np.sqrt(draws)


def main() -> None:
    rng = np.random.default_rng(0)
    worst = {q: {} for q in COUNTS}
    reference_gap = 0.0
    for bias, lengthscale in KERNELS:
        kernel = NeuralNetworkKernel(1.0, bias, lengthscale)
        scale = kernel.quadrature_scale()
        print(f"bias {bias}, length scale {lengthscale} (quadrature scale {scale:.2f} m)")
        for rho in SPREADS:
            mu, S = inputs(rng, 50, rho * scale)
            X = rng.uniform(-2, 2, (40, 2))
            ref = REFERENCE.expectation(kernel, mu, S, X)
            ref_gram = REFERENCE.expectation(kernel, mu, S)
            mc, se = monte_carlo(kernel, mu, S, 0, 1, rng)
            reference_gap = max(reference_gap, abs(ref_gram[0, 1] - mc) - 3 * se)
            row = []
            for q in COUNTS:
                gh = GaussHermite(q, max_points=q)
                err = max(  # one node: each input as a point at its mean
                    np.abs(gh.expectation(kernel, mu, S, X) - ref).max(),
                    np.abs(gh.expectation(kernel, mu, S) - ref_gram).max(),
                )
                worst[q][rho] = max(worst[q].get(rho, 0.0), err)
                row.append(f"{q}: {err:.4f}")
            print(f"  rho {rho:<5} " + "  ".join(row))
    print("\nlargest error over the kernels, nodes per axis against rho:")
    print("rho     " + "  ".join(f"{rho:>6}" for rho in SPREADS))
    for q in COUNTS:
        print(f"{q:>2} nodes " + "  ".join(f"{worst[q][rho]:.4f}" for rho in SPREADS))
    print(f"30-point reference beyond 3 Monte Carlo standard errors by at most {reference_gap:.5f}")


SHAPES_3D = {"round": (0.1, 1.0), "planar": None, "needle": (0.001, 0.05)}
KERNELS_3D = [(10.0, 0.05), (10.0, 0.2), (1.0, 0.5), (3.0, 0.3)]
SPREADS_3D = [0.02, 0.05, 0.1, 0.2, 0.3, 0.4]


def inputs_3d(rng, n, sd, shape):
    mu = rng.uniform(-2, 2, (n, 3))
    mu[: n // 5] = rng.uniform(-0.3, 0.3, (n // 5, 3))
    mu[1] = mu[0] + 0.5 * sd  # overlapping
    lam = np.empty((n, 3))
    lam[:, 0] = sd**2
    if shape == "planar":
        lam[:, 1] = (sd * rng.uniform(0.3, 1, n)) ** 2
        lam[:, 2] = (sd * rng.uniform(0.001, 0.05, n)) ** 2
    else:
        lam[:, 1:] = (sd * rng.uniform(*SHAPES_3D[shape], (n, 2))) ** 2
    R = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    return mu, np.einsum("nij,nj,nkj->nik", R, lam, R)


def nn_pairs(kernel, xa, xb):
    d = xa.shape[1]
    p = np.r_[kernel.bias**2, np.full(d, kernel.lengthscale**-2)]
    xt = np.column_stack([np.ones(len(xa)), xa])
    yt = np.column_stack([np.ones(len(xb)), xb])
    num = 2 * np.einsum("md,d,md->m", xt, p, yt)
    den = np.sqrt(
        (1 + 2 * np.einsum("md,d,md->m", xt, p, xt)) * (1 + 2 * np.einsum("md,d,md->m", yt, p, yt))
    )
    return 2 / np.pi * np.arcsin(num / den)


def main_3d() -> None:
    rng = np.random.default_rng(0)
    rules = {f"{q}^3": GaussHermite(q, max_points=q) for q in (1, 2, 4, 6, 8)}
    rules["gpom"] = GaussHermite()
    pairs = [(0, 1), (2, 3), (0, 2), (1, 4)]
    for shape in SHAPES_3D:
        worst, nodes = {}, {}
        for bias, lengthscale in KERNELS_3D:
            kernel = NeuralNetworkKernel(1.0, bias, lengthscale)
            scale = kernel.quadrature_scale()
            for rho in SPREADS_3D:
                mu, S = inputs_3d(rng, 12, rho * scale, shape)
                X = rng.uniform(-2, 2, (10, 3))
                X[0] = mu[0]
                ref = GaussHermite(16, max_points=16, scale=1e-9).expectation(kernel, mu, S, X)
                mc = []
                for i, j in pairs:
                    xa = rng.multivariate_normal(mu[i], S[i], 200_000)
                    xb = rng.multivariate_normal(mu[j], S[j], 200_000)
                    k = nn_pairs(kernel, xa, xb)
                    mc.append((k.mean(), k.std() / np.sqrt(len(k))))
                for name, gh in rules.items():
                    K, Kx = gh.expectation(kernel, mu, S), gh.expectation(kernel, mu, S, X)
                    gaps = [
                        max(abs(K[i, j] - m) - 2 * se, 0.0)
                        for (i, j), (m, se) in zip(pairs, mc, strict=True)
                    ]
                    err = max(np.abs(Kx - ref).max(), *gaps)
                    worst.setdefault(name, {})[rho] = max(worst.get(name, {}).get(rho, 0.0), err)
                    n = np.prod(gh.node_counts(S, scale), axis=1).mean()
                    nodes.setdefault(name, {}).setdefault(rho, []).append(n)
        print(f"\n{shape} inputs: largest error (mean nodes per input) against rho")
        print("rule    " + "  ".join(f"{rho:>14}" for rho in SPREADS_3D))
        for name in rules:
            print(
                f"{name:<7} "
                + "  ".join(
                    f"{worst[name][r]:.4f} ({np.mean(nodes[name][r]):5.1f})" for r in SPREADS_3D
                ),
                flush=True,
            )


if __name__ == "__main__":
    main_3d() if "--dim" in sys.argv and sys.argv[sys.argv.index("--dim") + 1] == "3" else main()
