import numpy as np
import pytest

from gpom import InputError, Scan, SensorModel


def test_valid_scan_and_masks():
    s = Scan(
        [0, 0, 0],
        [1.0, np.inf, np.nan, -1.0, 40.0, 0.05],
        np.zeros(6),
        sensor=SensorModel(max_range=30.0, min_range=0.1),
    )
    np.testing.assert_array_equal(s.valid_mask(), [True, True, False, False, True, False])
    np.testing.assert_array_equal(s.hit_mask(), [True, False, False, False, False, False])
    assert s.n_beams == 6


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(pose=[0, 0]), "Scan.pose: expected shape"),
        (dict(pose=[0, np.nan, 0]), "Scan.pose: contains NaN"),
        (dict(ranges=[1.0, 2.0]), "lengths differ"),
        (dict(bearings=[[0.0, 1.0, 2.0]]), "bearings \\[n\\] for a 2-D pose"),
        (dict(bearings=[0.0, np.inf, 1.0]), "Scan.bearings"),
        (dict(pose_cov=np.eye(2)), "Scan.pose_cov: expected shape"),
        (dict(pose_cov=-np.eye(3)), "positive semi-definite"),
        (dict(pose_cov=[[1, 2, 0], [0, 1, 0], [0, 0, 1]]), "not symmetric"),
        (dict(pose_cov=np.full((3, 3), np.nan)), "NaN"),
        (dict(sensor="laser"), "SensorModel"),
    ],
)
def test_bad_scans_are_rejected_naming_the_field(kwargs, match):
    args = dict(pose=[0, 0, 0], ranges=[1.0, 2.0, 3.0], bearings=[0.0, 0.1, 0.2])
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        Scan(**args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(range_std=-1.0), "range_std"),
        (dict(max_range=0.0), "max_range"),
        (dict(mount=(0.0, 1.0)), "mount"),
        (dict(bearing_std=np.nan), "bearing_std"),
    ],
)
def test_bad_sensor_models_are_rejected(kwargs, match):
    with pytest.raises(InputError, match=match):
        SensorModel(**kwargs)
