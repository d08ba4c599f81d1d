"""The two-platform demo end to end on a small yard: its targets' directions."""

import json

import numpy as np

from gpom.demos import run_two_platform
from gpom.sim.worlds import World


def small_yard() -> World:
    # Platform I sweeps the left part, Platform II drives further right; the lower right is unseen
    p1 = np.array([[3.0, 4.0], [3.0, 16.0], [8.0, 16.0], [8.0, 4.0]])
    p2 = np.array([[3.0, 18.0], [20.0, 18.0]])
    w = World.empty(
        (0, 0, 40, 22),
        0.05,
        paths={"platform_1": p1, "platform_2": p2},
        name="yard",
        # the unscanned corner is more than 15 m (both sensors' range) from both paths
        regions={
            "platform_1": (0, 0, 11, 22),
            "platform_2_only": (14, 14, 28, 22),
            "unscanned": (32, 0, 40, 6),
        },
    )
    w.fill_rectangle(0, 0, 40, 0.5).fill_rectangle(0, 21.5, 40, 22)  # yard walls
    w.fill_rectangle(0, 0, 0.5, 22).fill_rectangle(39.5, 0, 40, 22)
    w.fill_rectangle(5, 8, 6.5, 11).fill_rectangle(18, 15, 20, 16).fill_rectangle(
        24, 19.5, 25, 20.5
    )
    return w


def test_two_platform_demo_on_a_small_yard(tmp_path):
    fast = dict(max_points=150, n_restarts=0, tile_size=4.0, margin=1.5)
    run_two_platform(tmp_path, resolution=0.5, world=small_yard(), mapper_params=fast)
    m = json.loads((tmp_path / "metrics.json").read_text())
    v = m["variance_by_region"]
    assert v["platform_1"] < v["platform_2_only"] < v["unscanned"]
    assert m["unsure_share_unscanned"] > 0.9
    assert m["both"]["gp"]["auc"] > max(
        m["platform_1_only"]["gp"]["auc"], m["platform_2_only"]["gp"]["auc"]
    )
    for name in ("truth", "grid", "gp_probability", "gp_classes", "gp_variance", "roc"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
