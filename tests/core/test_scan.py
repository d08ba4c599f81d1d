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


def test_labels_and_probabilities_are_optional_and_checked():
    s = Scan([0, 0, 0], [1.0, 2.0, 3.0], [0.0, 0.1, 0.2])
    assert s.labels is None and s.label_probabilities is None
    p = np.array([[0.5, 0.5], [1.0, 0.0], [0.2, 0.8]])
    s = Scan(
        [0, 0, 0],
        [1.0, 2.0, 3.0],
        [0.0, 0.1, 0.2],
        labels=np.array([3, 0, 40000], dtype=np.uint32),
        label_probabilities=p,
    )
    assert s.labels.dtype == np.int64 and s.labels.tolist() == [3, 0, 40000]
    np.testing.assert_array_equal(s.label_probabilities, p)
    assert Scan([0, 0, 0], [1.0], [0.0], labels=[2.0]).labels.tolist() == [2]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(labels=[1, 2]), r"Scan\.labels: expected shape \(3,\)"),
        (dict(labels=[[1, 2, 3]]), r"Scan\.labels: expected shape"),
        (dict(labels=[1.5, 2, 3]), r"Scan\.labels: expected integer class ids"),
        (dict(labels=["a", "b", "c"]), r"Scan\.labels: expected integer class ids"),
        (dict(label_probabilities=np.ones((2, 1))), r"Scan\.label_probabilities: expected shape"),
        (dict(label_probabilities=np.ones(3)), r"Scan\.label_probabilities: expected shape"),
        (dict(label_probabilities=np.full((3, 2), 0.4)), r"label_probabilities: row 0 sums to"),
        (dict(label_probabilities=[[2, -1]] * 3), r"label_probabilities: NaN, inf or negative"),
    ],
)
def test_bad_labels_are_rejected_naming_the_field(kwargs, match):
    with pytest.raises(InputError, match=match):
        Scan([0, 0, 0], [1.0, 2.0, 3.0], [0.0, 0.1, 0.2], **kwargs)


def test_labels_survive_replace_and_thinning():
    from dataclasses import replace

    from gpom.bench.online import thin_beams
    from gpom.io import Log

    n = 12
    probs = np.tile([0.25, 0.75], (n, 1))
    s = Scan(
        [0, 0, 0], np.ones(n), np.linspace(-1, 1, n), labels=np.arange(n), label_probabilities=probs
    )
    moved = replace(s, pose=np.array([1.0, 2.0, 0.0]))
    assert moved.labels.tolist() == list(range(n))
    thin = thin_beams(Log(scans=[s], source="x", format="carmen"), 4).scans[0]
    assert thin.n_beams == 4 and thin.labels.tolist() == [0, 3, 6, 9]
    assert thin.label_probabilities.shape == (4, 2)
