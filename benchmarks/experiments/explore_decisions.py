"""What a decision costs with the GP map's tiles refitted at every change or by a share.

``gp-variance`` drives ``floorplan:SEED`` for 120 m (the default robot of
:class:`~gpom.explore.loop.ExploreConfig`, the map never fitted again: ``refit_growth=None``)
with ``refit_share`` SHARE: 0, a tile refitted whenever its data change, or 0.5 (the default),
once the observations added near it pass half of those it was fitted on. Each run is scored with
both maps (:func:`gpom.explore.metrics.score_run`, every 6 m). Printed per world:
the decision seconds (median, largest), the metres to 80 % correct and the share correct at
120 m (GP map / grid).

``python benchmarks/experiments/explore_decisions.py SHARE [SEED ...]`` (default seeds 0-4);
``docs/explore.md`` has what shares 0 and 0.5 measured, the two commands run side by side.
"""

import sys

from gpom.explore.loop import ExploreConfig, explore, load_world
from gpom.explore.metrics import score_run


def main(share: float, seeds: list[int]) -> None:
    for seed in seeds:
        world = load_world(f"floorplan:{seed}")
        cfg = ExploreConfig(refit_share=share, refit_growth=None)
        run = explore(world, "gp-variance", cfg, seed=seed)
        s, sc = run.summary(), score_run(run, world, every_m=6.0)
        to80 = " / ".join(f"{sc[k].metres_to[0.8]:.1f}" for k in ("gp", "grid"))
        right = " / ".join(f"{sc[k].correct[-1]:.3f}" for k in ("gp", "grid"))
        print(
            f"floorplan:{seed} refit_share {share:g}: decision "
            f"{s['decision_seconds_median']:.2f} s (largest {s['decision_seconds_max']:.2f}), "
            f"to 80 % {to80} m, correct at {s['metres']:.0f} m {right}",
            flush=True,
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(float(sys.argv[1]), [int(v) for v in sys.argv[2:]] or [0, 1, 2, 3, 4])
