"""Killian Court's dead-reckoned maps against the loop-closed truth, given relative or marginal
pose covariances: ``gpom demo killian``'s protocol (every 10th scan held out, 0.2 m) on the
first N scans, with ``run_killian(covariance=...)``.

    python benchmarks/experiments/killian_marginal.py [relative|marginal] [N|all]

Prints the held-out scores (AUC / NLL / ECE) of the GP, the same GP told its poses are exact and
the grid, at their own (dead-reckoned) poses and at the loop-closed poses; the demo's files go
to ``killian_<covariance>_<N>`` in the working folder. Results in ``docs/benchmarks.md``
("Killian Court").
"""

import sys
import time
from pathlib import Path


def main() -> None:
    from gpom.demos.killian import run_killian

    covariance = sys.argv[1] if len(sys.argv) > 1 else "marginal"
    n = sys.argv[2] if len(sys.argv) > 2 else "1000"
    out = Path(f"killian_{covariance}_{n}")
    out.mkdir(exist_ok=True)
    start = time.perf_counter()
    m = run_killian(
        out, covariance=covariance, max_scans=None if n == "all" else int(n), figures=False
    )

    def row(s: dict) -> str:
        return f"{s['auc']:.3f} / {s['nll']:.3f} / {s['ece']:.3f}"

    odometry, truth = m["odometry"], m["odometry"]["against_loop_closed"]
    for name, key in (("GP", "gp"), ("GP told exact", "gp_exact_poses"), ("grid", "grid")):
        print(f"{name}: own poses {row(odometry[key])}, loop-closed poses {row(truth[key])}")
    print(f"loop-closed GP {row(m['loop_closed']['gp'])}, grid {row(m['loop_closed']['grid'])}")
    seconds = time.perf_counter() - start
    print(f"cells 0.35 < p < 0.65: {odometry['uncertain_share']:.3f}; {seconds:.0f} s")


if __name__ == "__main__":
    main()
