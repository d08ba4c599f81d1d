"""The semantic scores against a hand-made confusion matrix (and scikit-learn), the ignore label,
the top-label ECE of constructed calibrated and over-confident cases, and the NLL by hand."""

import math

import numpy as np
import pytest
from sklearn import metrics

from gpom.errors import InputError
from gpom.evaluation import (
    class_iou,
    confusion_matrix,
    mean_iou,
    multiclass_nll,
    overall_accuracy,
    semantic_scores,
    top_label_ece,
)

# rows: the true class, columns: the prediction; class 3 in neither
CONFUSION = np.array(
    [
        [5, 1, 0, 0],
        [2, 6, 2, 0],
        [0, 1, 3, 0],
        [0, 0, 0, 0],
    ]
)


def _labels(confusion: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points giving ``confusion``, shuffled."""
    t, p = np.nonzero(confusion)
    n = confusion[t, p]
    y_true, y_pred = np.repeat(t, n), np.repeat(p, n)
    order = np.random.default_rng(seed).permutation(len(y_true))
    return y_true[order], y_pred[order]


def test_confusion_matrix_and_iou_by_hand():
    y_true, y_pred = _labels(CONFUSION)
    conf = confusion_matrix(y_true, y_pred, n_classes=4)
    np.testing.assert_array_equal(conf, CONFUSION)
    np.testing.assert_array_equal(
        conf, metrics.confusion_matrix(y_true, y_pred, labels=[0, 1, 2, 3])
    )
    # without n_classes: one more than the largest label seen
    assert confusion_matrix(y_true, y_pred).shape == (3, 3)
    # IoU = TP / (TP + FP + FN): class 0: 5 / (5 + 2 + 1); class 1: 6 / (6 + 2 + 4); class 2:
    # 3 / (3 + 2 + 1); class 3 in neither the truth nor the predictions: left out
    iou = class_iou(conf)
    np.testing.assert_allclose(iou[:3], [5 / 8, 6 / 12, 3 / 6])
    assert np.isnan(iou[3])
    np.testing.assert_allclose(
        iou[:3], metrics.jaccard_score(y_true, y_pred, labels=[0, 1, 2], average=None)
    )
    assert mean_iou(conf) == pytest.approx((5 / 8 + 1 / 2 + 1 / 2) / 3)
    assert overall_accuracy(conf) == pytest.approx(14 / 20)
    assert overall_accuracy(conf) == pytest.approx(metrics.accuracy_score(y_true, y_pred))


def test_the_ignore_label():
    y_true, y_pred = _labels(CONFUSION)
    conf = confusion_matrix(y_true, y_pred, n_classes=4)
    # ignore = 0: its row goes (the points of true class 0), its class leaves the mean; class 1
    # loses the false positive of a true-0 point (6 / (6 + 1 + 4)), and the points of class 1
    # predicted 0 stay misses
    iou = class_iou(conf, ignore=0)
    assert np.isnan(iou[0]) and np.isnan(iou[3])
    np.testing.assert_allclose(iou[1:3], [6 / 11, 3 / 6])
    assert mean_iou(conf, ignore=0) == pytest.approx((6 / 11 + 1 / 2) / 2)
    assert overall_accuracy(conf, ignore=0) == pytest.approx(9 / 14)
    # the same from the labels: confusion_matrix drops the row itself
    dropped = confusion_matrix(y_true, y_pred, n_classes=4, ignore=0)
    np.testing.assert_array_equal(dropped[0], 0)
    np.testing.assert_array_equal(dropped[1:], CONFUSION[1:])
    assert mean_iou(dropped, ignore=0) == pytest.approx(mean_iou(conf, ignore=0))
    # an ignore label outside the classes (255): its points count nowhere, whatever predicted
    t = np.concatenate([y_true, [255, 255, 255]])
    p = np.concatenate([y_pred, [0, 1, 3]])
    np.testing.assert_array_equal(confusion_matrix(t, p, n_classes=4, ignore=255), CONFUSION)
    # ... not even towards C (the prediction 3 was of an ignored point)
    assert confusion_matrix(t, p, ignore=255).shape == (3, 3)
    # nothing left: NaN
    assert np.isnan(mean_iou(np.zeros((3, 3))))
    assert np.isnan(overall_accuracy(np.zeros((3, 3))))


def test_ece_of_a_calibrated_case_is_zero():
    # 10 points said 0.7 sure of class 0, 7 of them class 0; 5 said 0.8 sure of class 1, 4 right
    proba = np.array([[0.7, 0.2, 0.1]] * 10 + [[0.1, 0.8, 0.1]] * 5)
    y = np.array([0] * 7 + [1] * 3 + [1] * 4 + [2])
    assert top_label_ece(y, proba) == pytest.approx(0.0, abs=1e-12)


def test_ece_of_an_over_confident_case_by_hand():
    # 4 points 0.9 sure of class 0, half right: gap 0.4; 6 points 0.6 sure of class 1, half
    # right: gap 0.1; weighted by the bins' shares: 0.4 * 4/10 + 0.1 * 6/10 = 0.22
    proba = np.array([[0.9, 0.05, 0.05]] * 4 + [[0.2, 0.6, 0.2]] * 6)
    y = np.array([0, 0, 1, 2] + [1, 1, 1, 0, 2, 0])
    assert top_label_ece(y, proba) == pytest.approx(0.22)
    # bins closed on the right: with 4 bins a confidence of 0.5 is in (0.25, 0.5], 0.55 in the
    # next: 5 points each, right at 0.5 and wrong at 0.55: 0.5 * 0.5 + 0.5 * 0.55 = 0.525 (one
    # bin would give |0.5 - 0.525| = 0.025)
    proba = np.array([[0.5, 0.3, 0.2]] * 5 + [[0.55, 0.25, 0.2]] * 5)
    y = np.array([0] * 5 + [1] * 5)
    assert top_label_ece(y, proba, n_bins=4) == pytest.approx(0.525)
    # the ignored points count nowhere
    y_ign = np.concatenate([y, [9, 9]])
    p_ign = np.vstack([proba, [[0.99, 0.005, 0.005]] * 2])
    assert top_label_ece(y_ign, p_ign, n_bins=4, ignore=9) == pytest.approx(0.525)


def test_nll_by_hand():
    # the true class's probability 0.5, 0.25, 0 (clipped at 1e-12) and 1
    proba = np.array([[0.5, 0.5, 0.0], [0.25, 0.5, 0.25], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    y = np.array([0, 2, 1, 2])
    want = (math.log(2) + math.log(4) + 12 * math.log(10) + 0.0) / 4  # 7.4276
    assert multiclass_nll(y, proba) == pytest.approx(want)
    assert want == pytest.approx(7.42762, abs=1e-5)
    # uniform over C classes: log C; the ignored points count nowhere
    assert multiclass_nll([0, 1, 2, 7], np.full((4, 3), 1 / 3), ignore=7) == pytest.approx(
        math.log(3)
    )


def test_semantic_scores_together():
    proba = np.array([[0.7, 0.2, 0.1], [0.1, 0.8, 0.1], [0.3, 0.3, 0.4], [0.6, 0.3, 0.1]])
    y = np.array([0, 1, 1, 5])
    s = semantic_scores(y, proba, ignore=5)
    # predictions 0, 1, 2 for truths 0, 1, 1: IoU 1, 1/2, 0
    np.testing.assert_allclose(s["iou"], [1.0, 0.5, 0.0])
    assert s["miou"] == pytest.approx(0.5)
    assert s["accuracy"] == pytest.approx(2 / 3)
    assert s["nll"] == pytest.approx(-(math.log(0.7) + math.log(0.8) + math.log(0.3)) / 3)
    assert s["ece"] == pytest.approx(top_label_ece(y[:3], proba[:3]))
    assert s["n_points"] == 3


def test_bad_input():
    with pytest.raises(InputError, match="y_pred"):
        confusion_matrix([0, 1], [0])
    with pytest.raises(InputError, match="integer"):
        confusion_matrix([0.5, 1], [0, 1])
    with pytest.raises(InputError, match=r"0 \.\. 1"):
        confusion_matrix([0, 1], [0, 2], n_classes=2)
    with pytest.raises(InputError, match="square"):
        class_iou(np.zeros((2, 3)))
    with pytest.raises(InputError, match="proba"):
        multiclass_nll([0, 1], np.full((3, 2), 0.5))
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        top_label_ece([0, 1], np.array([[1.5, -0.5], [0.5, 0.5]]))
    with pytest.raises(InputError, match="y_true"):
        multiclass_nll([0, 3], np.full((2, 2), 0.5))
    with pytest.raises(InputError, match="no points"):
        multiclass_nll([4, 4], np.full((2, 2), 0.5), ignore=4)
    with pytest.raises(InputError, match="n_bins"):
        top_label_ece([0], np.array([[1.0, 0.0]]), n_bins=0)
