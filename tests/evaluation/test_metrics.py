"""ROC, AUC and FPR at a TPR against scikit-learn and hand-worked cases; calibration scores
against scikit-learn and a brute-force ECE; scoring against truth."""

import itertools

import numpy as np
import pytest
from sklearn import calibration, metrics

from gpom.errors import InputError
from gpom.evaluation import (
    FREE,
    OCCUPIED,
    UNSURE,
    auc,
    brier_score,
    calibration_curve,
    classification_accuracy,
    expected_calibration_error,
    fpr_at_tpr,
    log_loss,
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


def _probability_case(seed: int, n: int = 2000):
    """Labels and probabilities with the awkward values: 0, 1, the bin edges of 15 and 10 bins
    exactly, and a mild miscalibration (y drawn from p^1.3)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 1.0, n)
    edges = np.r_[np.linspace(0, 1, 16)[1:-1], np.linspace(0, 1, 11)[1:-1]]
    special = np.r_[np.zeros(10), np.ones(10), edges, edges]
    p[: special.size] = special
    y = rng.random(n) < p**1.3
    return y, p


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_log_loss_and_brier_match_sklearn(seed):
    y, p = _probability_case(seed)
    # scikit-learn 1.9 clips at the machine epsilon (no eps argument any more): same eps, same loss
    eps = np.finfo(float).eps
    assert log_loss(y, p, eps=eps) == pytest.approx(metrics.log_loss(y, p), rel=1e-12)
    inside = np.clip(p, 0.01, 0.99)  # no clipping at either eps: the default agrees too
    assert log_loss(y, inside) == pytest.approx(metrics.log_loss(y, inside), rel=1e-12)
    assert brier_score(y, p) == pytest.approx(metrics.brier_score_loss(y, p), rel=1e-12)
    # a confident mistake costs -log(eps), not infinity
    assert log_loss([1], [0.0]) == pytest.approx(-np.log(1e-15))
    assert log_loss([0, 1], [0.5, 0.5]) == pytest.approx(np.log(2))
    assert brier_score([0, 1], [0.5, 0.5]) == 0.25


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_bins", [1, 2, 10, 15])
def test_calibration_curve_matches_sklearn(seed, n_bins):
    # scikit-learn's strategy="uniform" bins: edges np.linspace(0, 1, n_bins + 1) and
    # np.searchsorted(edges[1:-1], p) (side "left"), i.e. bins closed on the right,
    # (e[k], e[k + 1]], the first [0, e[1]]: p = 0 in the first bin, p = 1 in the last, and a p
    # exactly on an inner edge in the bin below it (the case puts p on every edge). Matched
    # exactly: the same bins, the same counts, equal means.
    y, p = _probability_case(seed)
    mean_predicted, observed, counts = calibration_curve(y, p, n_bins)
    prob_true, prob_pred = calibration.calibration_curve(y, p, n_bins=n_bins, strategy="uniform")
    np.testing.assert_allclose(mean_predicted, prob_pred, rtol=1e-12)
    np.testing.assert_allclose(observed, prob_true, rtol=1e-12)
    assert counts.sum() == y.size and np.all(counts > 0)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    ref_counts = [np.sum((p > lo) & (p <= hi)) for lo, hi in itertools.pairwise(edges)]
    ref_counts[0] += np.sum(p == 0.0)
    np.testing.assert_array_equal(counts, [c for c in ref_counts if c])
    # empty bins are dropped, as scikit-learn does
    few = np.array([0.05, 0.1, 0.95, 1.0])
    m, o, c = calibration_curve(np.array([0, 1, 1, 1]), few, 10)
    ref_true, ref_pred = calibration.calibration_curve([0, 1, 1, 1], few, n_bins=10)
    np.testing.assert_allclose(m, ref_pred)
    np.testing.assert_allclose(o, ref_true)
    np.testing.assert_array_equal(c, [2, 2])  # 0.1 on the edge joins 0.05; 1.0 joins 0.95


def _ece_brute_force(y, p, n_bins):
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    total, worst = 0.0, 0.0
    for k in range(n_bins):
        lo, hi = edges[k], edges[k + 1]
        members = [
            i for i in range(len(p)) if (p[i] > lo or (k == 0 and p[i] >= lo)) and p[i] <= hi
        ]
        if not members:
            continue
        gap = abs(
            sum(y[i] for i in members) / len(members) - sum(p[i] for i in members) / len(members)
        )
        total += len(members) / len(p) * gap
        worst = max(worst, gap)
    return total, worst


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("n_bins", [1, 7, 15])
def test_ece_against_brute_force(seed, n_bins):
    y, p = _probability_case(seed, n=600)
    ece, max_gap = expected_calibration_error(y, p, n_bins)
    ref_ece, ref_gap = _ece_brute_force(y.astype(float), p, n_bins)
    assert ece == pytest.approx(ref_ece, abs=1e-12)
    assert max_gap == pytest.approx(ref_gap, abs=1e-12)
    assert 0.0 <= ece <= max_gap <= 1.0


def test_ece_of_calibrated_and_over_confident_maps():
    rng = np.random.default_rng(7)
    p = rng.uniform(0.0, 1.0, 200_000)
    y = rng.random(p.size) < p  # y ~ Bernoulli(p): calibrated by construction
    ece, max_gap = expected_calibration_error(y, p)
    assert ece < 0.01 and max_gap < 0.02
    # the same ranking, pushed towards 0 and 1: over-confident
    confident = 1.0 / (1.0 + np.exp(-4.0 * np.log(p / (1.0 - p))))
    over, over_gap = expected_calibration_error(y, confident)
    assert over > 0.1 and over_gap > 0.2
    assert roc_auc_score(y, confident) == pytest.approx(roc_auc_score(y, p))  # AUC can't tell
    assert log_loss(y, confident) > log_loss(y, p) + 0.1
    assert brier_score(y, confident) > brier_score(y, p)


def test_calibration_labels_and_nan():
    y, p = _probability_case(3, n=300)
    ref = (log_loss(y, p), brier_score(y, p), expected_calibration_error(y, p))
    for labels in (y.astype(int), np.where(y, 1, -1), y.reshape(15, 20)):
        shaped = p.reshape(15, 20) if labels.ndim == 2 else p
        got = (log_loss(labels, shaped), brier_score(labels, shaped))
        assert got + (expected_calibration_error(labels, shaped),) == ref
    # NaN counts as unknown, p = 0.5
    gaps = p.copy()
    gaps[::7] = np.nan
    filled = np.where(np.isnan(gaps), 0.5, gaps)
    assert log_loss(y, gaps) == log_loss(y, filled)
    assert brier_score(y, gaps) == brier_score(y, filled)
    for a, b in zip(calibration_curve(y, gaps), calibration_curve(y, filled), strict=True):
        np.testing.assert_array_equal(a, b)
    # one class alone is fine for calibration (unlike ROC)
    assert brier_score(np.ones(4, bool), np.full(4, 0.75)) == 0.0625
    assert expected_calibration_error(np.zeros(3), np.array([0.0, 0.0, 0.3])) == pytest.approx(
        (0.1, 0.3)
    )


def test_calibration_input_errors():
    y, p = np.array([0, 1, 1]), np.array([0.2, 0.7, 0.9])
    for f in (log_loss, brier_score, calibration_curve, expected_calibration_error):
        with pytest.raises(InputError, match="p:"):
            f(y, np.array([0.2, 0.7]))  # shapes differ
        with pytest.raises(InputError, match=r"\[0, 1\]"):
            f(y, np.array([0.2, 1.5, 0.9]))
        with pytest.raises(InputError, match=r"\[0, 1\]"):
            f(y, np.array([-0.1, 0.5, 0.9]))
        with pytest.raises(InputError, match=r"\[0, 1\]"):
            f(y, np.array([0.2, np.inf, 0.9]))
        with pytest.raises(InputError, match="y_true"):
            f(np.array([0, 2, 1]), p)
        with pytest.raises(InputError, match="y_true"):
            f(np.array(["a", "b", "c"]), p)
        with pytest.raises(InputError, match="y_true"):
            f(np.zeros(0), np.zeros(0))
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InputError, match="n_bins"):
            calibration_curve(y, p, n_bins=bad)
        with pytest.raises(InputError, match="n_bins"):
            expected_calibration_error(y, p, n_bins=bad)
    for bad in (0.0, 0.5, -1e-3, np.nan):
        with pytest.raises(InputError, match="eps"):
            log_loss(y, p, eps=bad)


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
    # calibration: the perfect map scores (almost) nothing, the flat one log 2, 1/4 and its
    # distance from the share of occupied cells
    assert 0.0 < perfect["nll"] < 2e-15 and perfect["brier"] == 0.0  # clipped at 1e-15
    assert perfect["ece"] == 0.0 and perfect["max_calibration_gap"] == 0.0
    share = truth.mean()
    assert flat["nll"] == pytest.approx(np.log(2)) and flat["brier"] == 0.25
    assert flat["ece"] == pytest.approx(0.5 - share) == flat["max_calibration_gap"]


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
    # the calibration keys score the same cells, the uncovered ones at 0.5
    scores = np.full(truth.shape, 0.5)
    scores[:, :50] = truth[:, :50]
    assert left["brier"] == pytest.approx(brier_score(truth, scores))
    assert left["nll"] == pytest.approx(log_loss(truth, scores))
    assert (left["ece"], left["max_calibration_gap"]) == pytest.approx(
        expected_calibration_error(truth, scores)
    )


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
