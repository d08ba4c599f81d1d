"""Seconds of the expected Gram of spread inputs: the neural-network kernel summing each pair's
nodes in one compiled loop (gpom's default with ``gpom[fast]``) against the grouped sums (every
pair of node-count groups a block of the kernel at all their nodes, then two weighted sums).

Inputs as a tile's GP sees them on a dead-reckoned log: 150 points in a 4 m window, their
spreads a mix from points to ``rho`` 0.4 (1 to 64 nodes each), and 400 test points; the
tile's Gram (fit) and its covariances to the test points (prediction), ``--tiles`` of them,
CPU seconds of one process (``time.process_time``), each way in turn, twice. Both give the
same matrices to rounding; the largest difference is printed.
``python benchmarks/experiments/quadrature_speed.py [--tiles 200]``.
"""

import argparse
import time

import numpy as np

from gpom.kernels import quadrature
from gpom.kernels.neural_network import NeuralNetworkKernel
from gpom.kernels.quadrature import GaussHermite

#: The widest axis's spread (times the kernel's quadrature scale) and how often it occurs.
SPREADS = {0.005: 0.10, 0.05: 0.45, 0.15: 0.25, 0.25: 0.12, 0.35: 0.08}


def tile(rng, scale: float, n: int = 150, m: int = 400):
    mu = rng.uniform(-2.0, 2.0, (n, 2))
    rho = rng.choice(list(SPREADS), n, p=list(SPREADS.values()))
    thin = rng.uniform(0.05, 1.0, n)  # the other axis's share of the widest
    angle = rng.uniform(0.0, np.pi, n)
    c, s = np.cos(angle), np.sin(angle)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    D = np.zeros((n, 2, 2))
    D[:, 0, 0], D[:, 1, 1] = (rho * scale) ** 2, (thin * rho * scale) ** 2
    return mu, R @ D @ R.swapaxes(1, 2), rng.uniform(-1.0, 1.0, (m, 2))


def run(tiles, kernel, rule, fused: bool):
    quadrature.FUSED = fused
    out, t0 = [], time.process_time()
    for mu, S, X in tiles:
        nodes = kernel.nodes(mu, S, rule) if fused else None  # once for fit and prediction
        out.append(kernel.expected(mu, S, quadrature=rule, nodes=nodes))
        out.append(kernel.expected(mu, S, X, quadrature=rule, nodes=nodes))
    return time.process_time() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tiles", type=int, default=200)
    args = parser.parse_args()
    kernel = NeuralNetworkKernel(1.0, 10.0, 0.1)  # a dead-reckoned map's short length scale
    rule = GaussHermite(2)
    rng = np.random.default_rng(0)
    tiles = [tile(rng, kernel.quadrature_scale()) for _ in range(args.tiles)]
    nodes = [np.prod(rule.node_counts(S, kernel.quadrature_scale()), axis=1) for _, S, _ in tiles]
    print(f"{args.tiles} tiles, mean nodes an input {np.mean(np.concatenate(nodes)):.1f}")
    run(tiles[:2], kernel, rule, True)  # compile (or load the cache) first
    for _ in range(2):
        grouped, a = run(tiles, kernel, rule, False)
        fused, b = run(tiles, kernel, rule, True)
        diff = max(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True))
        print(
            f"grouped {grouped:.2f} s, compiled {fused:.2f} s ({grouped / fused:.1f}x); "
            f"largest difference {diff:.1e}"
        )
    quadrature.FUSED = True


if __name__ == "__main__":
    main()
