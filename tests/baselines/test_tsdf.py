"""The TSDF baseline (Open3D's TSDF fusion) on a wall seen by hand, its settings and its inputs."""

import numpy as np
import pytest

pytest.importorskip("open3d")

from gpom.baselines.tsdf import TSDFBaseline
from gpom.core.geometry import directions
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError, NotFittedError


def wall_scan(pose=(0, 0, 0, 0, 0, 0), half_angle=10.0, n=21, wall=2.0):
    """A sensor at the origin looking along x at the wall x = ``wall``: a fan of n x n rays."""
    a = np.radians(np.linspace(-half_angle, half_angle, n))
    az, el = np.meshgrid(a, a)
    bearings = np.column_stack([az.ravel(), el.ravel()])
    ranges = wall / directions(bearings)[:, 0]
    return Scan(np.asarray(pose, float), ranges, bearings, sensor=SensorModel(max_range=10.0))


def along_x(xs, y=0.0, z=0.0):
    xs = np.asarray(xs, float)
    return np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, z)])


def test_wall_by_hand():
    # resolution 0.1 m, truncation 0.4 m: Open3D's samples at multiples of 0.1 m, the sdf of
    # the sample at x the projective distance 2 - x (the rays' z-depth), clipped at 0.4 in front
    tsdf = TSDFBaseline(0.1, sdf_trunc=0.4).fit([wall_scan()])
    sdf, weight = tsdf.field(along_x([1.0, 1.8, 1.9, 2.0, 2.1, 2.3, 2.6, 3.0]))
    np.testing.assert_allclose(sdf[:6], [0.4, 0.2, 0.1, 0.0, -0.1, -0.3], atol=1e-5)
    assert np.all(weight[:6] == 1) and np.all(weight[6:] == 0) and np.isnan(sdf[6:]).all()
    p = tsdf.predict_proba(along_x([1.0, 1.9, 2.0, 2.04, 2.2, 2.6, 3.0]))
    # 1 - sigmoid((sdf - 0.05) / 0.025): in front free, the surface and behind it occupied
    want = 1.0 / (1.0 + np.exp((np.array([0.4, 0.1, 0.0, 0.0, -0.2]) - 0.05) / 0.025))
    np.testing.assert_allclose(p[:5], want, rtol=1e-4)
    assert p[0] < 0.01 and p[2] > 0.85 and p[4] > 0.99
    np.testing.assert_array_equal(p[5:], 0.5)  # beyond the truncation behind the wall: unseen
    # off to the side, behind the sensor, above the fan: no ray went there
    side = np.array([[1.0, 1.5, 0.0], [2.0, 0.0, 1.5], [-1.0, 0.0, 0.0], [1.0, 0.3, 0.2]])
    np.testing.assert_array_equal(tsdf.predict_proba(side), 0.5)
    assert tsdf.n_hits_ == tsdf.n_integrated_ == 441 and tsdf.n_blocks_ > 0


def test_resolution_and_truncation_respected():
    scan = wall_scan()
    # a wider truncation sees farther behind the wall; the sdf in front clips at it
    wide = TSDFBaseline(0.1, sdf_trunc=0.8).fit([scan])
    sdf, weight = wide.field(along_x([1.0, 2.6, 2.9, 3.0]))
    np.testing.assert_allclose(sdf[:2], [0.8, -0.6], atol=1e-5)
    assert weight[2] == 0 and weight[3] == 0  # beyond -0.8: unseen
    # the default truncation is 4 voxels; a finer voxel samples the field finer
    fine = TSDFBaseline(0.05).fit([scan])
    assert fine.sdf_trunc_ == pytest.approx(0.2)
    sdf, weight = fine.field(along_x([1.95, 2.05, 2.15, 2.25]))
    np.testing.assert_allclose(sdf[:3], [0.05, -0.05, -0.15], atol=1e-5)
    assert weight[3] == 0  # 0.25 behind: beyond 0.2
    # a point answers for its nearest sample: 1.96 and 2.04 are both read at 2.0 (0.1 m voxels)
    coarse = TSDFBaseline(0.1, sdf_trunc=0.4).fit([scan])
    np.testing.assert_allclose(coarse.field(along_x([1.96, 2.04]))[0], 0.0, atol=1e-5)


def test_scans_fuse_and_sensor_pose_used():
    # a second scan from a sensor 0.5 m back (x = -0.5) sees the same wall 2.5 m away
    back = wall_scan(pose=[-0.5, 0, 0, 0, 0, 0], wall=2.5)
    tsdf = TSDFBaseline(0.1, sdf_trunc=0.4).fit([wall_scan(), back])
    sdf, weight = tsdf.field(along_x([1.0, 2.0, 2.2]))
    np.testing.assert_allclose(sdf, [0.4, 0.0, -0.2], atol=1e-5)
    np.testing.assert_array_equal(weight, 2)
    # a sensor turned round (yaw pi) at x = 4 sees the wall's back, 2 m away
    turned = TSDFBaseline(0.1, sdf_trunc=0.4).fit([wall_scan(pose=[4, 0, 0, 0, 0, np.pi])])
    sdf, _ = turned.field(along_x([3.0, 2.0, 1.8]))
    np.testing.assert_allclose(sdf, [0.4, 0.0, -0.2], atol=1e-5)


def test_bounds_no_returns_and_inputs():
    scan = wall_scan()
    ranges = scan.ranges.copy()
    ranges[: ranges.size // 2] = np.inf  # no-return readings say nothing to a TSDF
    partial = Scan(scan.pose, ranges, scan.bearings, sensor=scan.sensor)
    tsdf = TSDFBaseline(0.1).fit([partial], bounds=(0, -1, -1, 1.95, 1, 1))
    assert tsdf.n_hits_ == tsdf.n_integrated_ == 441 - 220
    p = tsdf.predict_proba(along_x([1.0, 2.0], y=0.05, z=0.1))
    assert p[0] < 0.01 and p[1] == 0.5  # 2.0 lies outside the bounds
    with pytest.raises(InputError, match="3-D scans"):
        TSDFBaseline(0.1).fit([Scan(np.zeros(3), np.ones(3), np.zeros(3))])
    with pytest.raises(InputError, match="sdf_trunc"):
        TSDFBaseline(0.1, sdf_trunc=0.05).fit([scan])
    with pytest.raises(InputError, match="resolution"):
        TSDFBaseline(0.0).fit([scan])
    with pytest.raises(InputError, match="at least one"):
        TSDFBaseline(0.1).fit([])
    with pytest.raises(NotFittedError):
        TSDFBaseline(0.1).predict_proba(np.zeros((1, 3)))
    with pytest.raises(InputError, match="shape"):
        tsdf.predict_proba(np.zeros((2, 2)))


def test_missing_open3d_says_how_to_install(monkeypatch):
    import builtins

    import gpom.baselines.tsdf as module

    real = builtins.__import__

    def no_open3d(name, *args, **kwargs):
        if name == "open3d" or name.startswith("open3d."):
            raise ImportError("No module named 'open3d'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_open3d)
    with pytest.raises(module.TSDFMissingError, match=r"pip install 'gpom\[tsdf\]'"):
        TSDFBaseline(0.1).fit([wall_scan()])
    with pytest.raises(ImportError):  # scoring skips a missing Open3D as an ImportError
        module.import_open3d()
