"""ROC, AUC and FPR at a TPR against scikit-learn and hand-worked cases; scoring against truth."""

import numpy as np
import pytest
from sklearn import metrics

from gpom.errors import InputError
from gpom.evaluation import (
    FREE,
    OCCUPIED,
    UNSURE,
    auc,
    classification_accuracy,
    fpr_at_tpr,
    roc_auc_score,
    roc_curve,
    score_against_truth,
)
from gpom.sim import World


def _random_case(seed: int, n: int = 500, decimals: int | None = 1):
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.3
    s = rng.normal(size=n) + 1.2 * y
    if decimals is not None:
        s = np.round(s, decimals)  # many ties, within and across classes
    return y, s


def _fpr_at_tpr_reference(fpr, tpr, target):
    """Naive: walk the segments of the ROC polyline, return the first point reaching target."""
    for i in range(len(tpr)):
        if tpr[i] >= target:
            if i == 0 or tpr[i] == target:
                return fpr[i]
            u = (target - tpr[i - 1]) / (tpr[i] - tpr[i - 1])
            return fpr[i - 1] + u * (fpr[i] - fpr[i - 1])
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("decimals", [None, 1, 0])
def test_roc_curve_matches_sklearn(seed, decimals):
    y, s = _random_case(seed, decimals=decimals)
    fpr, tpr, thr = roc_curve(y, s)
    f_ref, t_ref, th_ref = metrics.roc_curve(y, s, drop_intermediate=False)
    np.testing.assert_allclose(fpr, f_ref)
    np.testing.assert_allclose(tpr, t_ref)
    assert thr[0] == np.inf
    np.testing.assert_allclose(thr[1:], th_ref[1:])
    assert roc_auc_score(y, s) == pytest.approx(metrics.roc_auc_score(y, s), abs=1e-12)
    assert auc(fpr, tpr) == pytest.approx(metrics.auc(f_ref, t_ref), abs=1e-12)


def test_label_encodings_are_equivalent():
    y, s = _random_case(3)
    ref = roc_auc_score(y, s)
    assert roc_auc_score(y.astype(int), s) == ref
    assert roc_auc_score(np.where(y, 1, -1), s) == ref
    assert roc_auc_score(y.reshape(20, 25), s.reshape(20, 25)) == ref


def test_ties_count_half():
    y = np.array([1, 0, 1, 0, 1, 0], bool)
    assert roc_auc_score(y, np.zeros(6)) == 0.5
    assert roc_auc_score(y, np.array([1, 1, 1, 1, 0, 0])) == pytest.approx(
        metrics.roc_auc_score(y, np.array([1, 1, 1, 1, 0, 0]))
    )
    # one tie group with both classes: a diagonal segment, not an ordering artefact
    fpr, tpr, _ = roc_curve(np.array([0, 1, 0, 1]), np.array([0.5, 0.5, 0.5, 0.5]))
    np.testing.assert_allclose(fpr, [0, 1])
    np.testing.assert_allclose(tpr, [0, 1])


def test_fpr_at_tpr_hand_worked():
    y = np.array([1, 0, 1, 0])
    s = np.array([4.0, 3.0, 2.0, 1.0])  # ROC: (0,0) (0,.5) (.5,.5) (.5,1) (1,1)
    assert fpr_at_tpr(y, s, 0.25) == 0.0
    assert fpr_at_tpr(y, s, 0.5) == 0.0  # first point with tpr 0.5, not the later (.5,.5)
    assert fpr_at_tpr(y, s, 0.75) == 0.5  # on the vertical segment
    assert fpr_at_tpr(y, s, 1.0) == 0.5
    assert fpr_at_tpr(y, s, 0.0) == 0.0
    # a tie group: the diagonal from (0, .5) to (.5, 1)
    y2, s2 = np.array([1, 1, 0, 0]), np.array([2.0, 1.0, 1.0, 0.0])
    assert fpr_at_tpr(y2, s2, 0.75) == pytest.approx(0.25)
    assert fpr_at_tpr(y2, s2, 0.95) == pytest.approx(0.45)
    # everything tied: the diagonal
    assert fpr_at_tpr(y2, np.zeros(4), 0.95) == pytest.approx(0.95)
    # perfect separation
    assert fpr_at_tpr(y2, np.array([3.0, 2.0, 1.0, 0.0]), 0.95) == 0.0
    # perfectly wrong
    assert fpr_at_tpr(y2, np.array([0.0, 1.0, 2.0, 3.0]), 0.95) == 1.0


@pytest.mark.parametrize("seed", [4, 5])
@pytest.mark.parametrize("target", [0.05, 0.5, 0.9, 0.95, 0.99, 1.0])
def test_fpr_at_tpr_against_naive_walk(seed, target):
    y, s = _random_case(seed, n=300)
    f_ref, t_ref, _ = metrics.roc_curve(y, s, drop_intermediate=False)
    assert fpr_at_tpr(y, s, target) == pytest.approx(
        _fpr_at_tpr_reference(f_ref, t_ref, target), abs=1e-12
    )


def test_roc_input_errors():
    with pytest.raises(InputError, match="both classes"):
        roc_curve(np.ones(5, bool), np.arange(5.0))
    with pytest.raises(InputError, match="both classes"):
        fpr_at_tpr(np.zeros(5), np.arange(5.0))
    with pytest.raises(InputError, match="scores"):
        roc_curve(np.array([0, 1]), np.array([0.1, np.nan]))
    with pytest.raises(InputError, match="scores"):
        roc_curve(np.array([0, 1, 1]), np.array([0.1, 0.2]))
    with pytest.raises(InputError, match="y_true"):
        roc_curve(np.array([0, 2]), np.array([0.1, 0.2]))
    with pytest.raises(InputError, match="tpr"):
        fpr_at_tpr(np.array([0, 1]), np.array([0.1, 0.2]), tpr=1.5)
    with pytest.raises(InputError, match="fpr"):
        auc(np.array([0.0, 0.5, 0.2]), np.array([0.0, 0.5, 1.0]))


def test_classification_accuracy():
    truth = np.array([1, 1, 0, 0, 0, 1, 0, 1], bool)
    classes = np.array([OCCUPIED, FREE, FREE, FREE, OCCUPIED, UNSURE, UNSURE, OCCUPIED])
    r = classification_accuracy(classes, truth)
    assert r["n_cells"] == 8 and r["n_confident"] == 6
    assert r["accuracy"] == pytest.approx(4 / 6)
    assert r["unsure_fraction"] == pytest.approx(2 / 8)
    assert r["false_occupied"] == pytest.approx(1 / 6)
    assert r["false_free"] == pytest.approx(1 / 6)
    all_unsure = classification_accuracy(np.full(3, UNSURE), np.array([0, 1, 0]))
    assert np.isnan(all_unsure["accuracy"]) and all_unsure["unsure_fraction"] == 1.0
    with pytest.raises(InputError, match="classes"):
        classification_accuracy(np.array([0, 3]), np.array([0, 1]))
    with pytest.raises(InputError, match="truth"):
        classification_accuracy(np.array([0, 1]), np.array([0, 1, 1]))


@pytest.fixture(scope="module")
def boxes() -> World:
    w = World.empty((0.0, 0.0, 10.0, 6.0), 0.05)
    w.fill_rectangle(2.0, 1.0, 3.0, 5.0).fill_rectangle(6.0, 2.0, 8.5, 2.5).fill_circle(
        8.0, 4.5, 0.6
    )
    return w


def test_score_perfect_and_uninformative_maps(boxes):
    res = 0.1
    truth = boxes.truth_at(boxes.origin, res, (60, 100))
    perfect = score_against_truth(boxes, truth.astype(float), boxes.origin, res)
    assert perfect["auc"] == 1.0 and perfect["fpr_at_tpr95"] == 0.0
    assert perfect["n_cells"] == 6000 and perfect["n_occupied"] == truth.sum()
    assert perfect["unknown_fraction"] == 0.0
    flat = score_against_truth(boxes, np.full((60, 100), 0.5), boxes.origin, res)
    assert flat["auc"] == 0.5 and flat["fpr_at_tpr95"] == pytest.approx(0.95)
    assert flat["unknown_fraction"] == 1.0


def test_score_counts_uncovered_and_nan_cells_as_unknown(boxes):
    res = 0.1
    truth = boxes.truth_at(boxes.origin, res, (60, 100))
    # a perfect map of the left half only (x < 5): the right half scores as p = 0.5
    left = score_against_truth(boxes, truth[:, :50].astype(float), boxes.origin, res)
    assert left["n_cells"] == 6000
    assert left["unknown_fraction"] == pytest.approx(0.5)
    # the same with the right half present but NaN
    nan_map = truth.astype(float)
    nan_map[:, 50:] = np.nan
    assert score_against_truth(boxes, nan_map, boxes.origin, res) == left
    # expected: positives of the left half ranked first, the rest tied at 0.5
    occ_left, occ = truth[:, :50].sum(), truth.sum()
    free_right = (~truth[:, 50:]).sum()
    n_free = truth.size - occ
    tpr0 = occ_left / occ
    expected_fpr = (0.95 - tpr0) / (1 - tpr0) * free_right / n_free
    assert left["fpr_at_tpr95"] == pytest.approx(expected_fpr)
    assert 0.5 < left["auc"] < 1.0


def test_score_on_a_shifted_larger_map(boxes):
    # a map whose lattice is shifted by half a cell and extends beyond the world
    res, shift = 0.1, 0.05
    origin = (-1.0 + shift, -1.0 + shift)
    ny, nx = 80, 120
    truth = boxes.truth_at(origin, res, (ny, nx))
    r = score_against_truth(boxes, truth.astype(float), origin, res)
    assert r["auc"] == 1.0
    # only cells whose centres are inside the world are scored: 60 x 100 of them
    assert r["n_cells"] == 6000
    with pytest.raises(InputError, match="probability"):
        score_against_truth(boxes, np.zeros(5), origin, res)
    with pytest.raises(InputError, match="resolution"):
        score_against_truth(boxes, truth.astype(float), origin, 0.0)
