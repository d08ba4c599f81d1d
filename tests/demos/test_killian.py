"""The Killian Court demo end to end on a thinned-out log, and its output's shape."""

import json

import numpy as np
import pytest

pytest.importorskip("rtbdata")
pytest.importorskip("gtsam")

from gpom.demos import SCENES, run_killian
from gpom.kernels import NeuralNetworkKernel

#: Small mapper settings (4 m tiles, 80 points, one GP a tile: this tests the demo, not split
#: tiles) on 400 scans, every 4th of the first 1,600, at 1 m. The hyperparameters are fixed
#: (near those the whole log learns) so that the two estimates differ in their poses and
#: covariances only: a hyperparameter fit on so few scans can land on the flat end of the prior
#: for either.
FAST = dict(
    tile_size=4.0,
    margin=1.0,
    max_points=80,
    split_points=None,
    quadrature_points=2,
    n_fit_regions=2,
    kernel=NeuralNetworkKernel(variance=4.0, bias=10.0, lengthscale=0.17),
    noise=0.66,
    optimize=False,
)


BARS: dict[str, list[tuple[int, int]]] = {}  # what the run's progress bars were told


def _bar(label: str):
    calls = BARS.setdefault(label, [])
    return lambda done, total: calls.append((done, total))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("killian")
    metrics = run_killian(
        out,
        resolution=1.0,
        stride=4,
        max_scans=400,
        workers=1,
        figures=True,
        mapper_params=FAST,
        progress=_bar,
    )
    return out, metrics


def test_progress_follows_training_points_and_tiles(run):
    for case in ("odometry", "loop-closed", "odometry exact"):
        scans = BARS[f"{case}: training points"]
        assert scans[0][0] == 0 and scans[-1][0] == scans[-1][1] > 0
        tiles = BARS[f"{case}: tiles"]
        assert tiles[-1][0] == tiles[-1][1] > 0


def test_metrics_file_has_the_exact_keys(run):
    out, metrics = run
    saved = json.loads((out / "metrics.json").read_text())
    assert set(saved) == {"odometry", "loop_closed", "resolution", "n_scans", "seconds"}
    score = {"auc", "fpr_at_tpr95", "nll", "brier", "ece", "max_calibration_gap"}
    assert set(saved["odometry"]) == {
        "uncertain_share", "gp", "grid", "gp_exact_poses", "against_loop_closed"
    }  # fmt: skip
    assert set(saved["odometry"]["against_loop_closed"]) == {"gp", "grid", "gp_exact_poses"}
    for s in saved["odometry"]["against_loop_closed"].values():
        assert set(s) == score and 0.0 <= s["auc"] <= 1.0
    assert set(saved["loop_closed"]) == {"uncertain_share", "gp", "grid"}
    for case in ("odometry", "loop_closed"):
        for method in ("gp", "grid", "gp_exact_poses"):
            if method in saved[case]:
                s = saved[case][method]
                assert set(s) == score
                assert 0.0 <= s["auc"] <= 1.0 and 0.0 <= s["fpr_at_tpr95"] <= 1.0
                assert s["nll"] > 0 and 0.0 <= s["ece"] <= s["max_calibration_gap"] + 1e-12
                assert s["max_calibration_gap"] <= 1.0
        assert 0.0 <= saved[case]["uncertain_share"] <= 1.0
    assert saved["resolution"] == 1.0 and saved["n_scans"] == 400 and saved["seconds"] > 0
    assert {label for label, _ in metrics["_rows"]} >= {"odometry GP", "loop-closed grid"}
    details = json.loads((out / "details.json").read_text())
    assert details["covariance"] == "relative" and details["stride"] == 4
    assert details["loop_closed"]["n_held_out_scans"] == 40
    assert not list(out.glob("*.tmp*"))


def test_dead_reckoning_leaves_more_cells_uncertain(run):
    _, metrics = run
    # measured: 0.996 before loop closure (the held-out scans say the drifted map is not to be
    # trusted: its PLSC is nearly flat), 0.132 after
    assert metrics["odometry"]["uncertain_share"] > 1.2 * metrics["loop_closed"]["uncertain_share"]


def test_figures(run):
    out, _ = run
    for case in ("odometry", "loop_closed"):
        for kind in ("probability", "variance", "histogram", "grid", "reliability"):
            assert (out / f"{case}_{kind}.png").stat().st_size > 1000
    assert (out / "before_after.png").stat().st_size > 20000  # both maps, both diagrams


def test_registered_as_a_scene():
    assert SCENES["killian"] is run_killian


def test_poses_relative_and_marginal():
    from gpom.demos.killian import killian_poses
    from gpom.io import datasets

    log = datasets.killian(stride=40)
    rel = killian_poses(log, "relative")
    mar = killian_poses(log, "marginal")
    for case in ("odometry", "loop_closed"):
        np.testing.assert_allclose(rel[case][0], mar[case][0])
        sig_rel = np.sqrt(rel[case][1][:, 0, 0])
        sig_mar = np.sqrt(mar[case][1][:, 0, 0])
        assert np.all(sig_rel <= sig_mar + 1e-9)
    # after loop closure every scan is within a metre of the map around it; before, not
    assert np.sqrt(rel["loop_closed"][1][:, 0, 0]).max() < 1.0
    assert np.sqrt(rel["odometry"][1][:, 0, 0]).max() > 10.0
    with pytest.raises(Exception, match="covariance"):
        killian_poses(log, "absolute")
