"""Training-sequence weighting schemes of the FLDCRF model family (beyond the paper)."""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf import FLDCRF
from pystanfldcrf.evaluation.families import (
    FLDCRFFamily,
    equal_sequence_weights,
    label_pattern_weights,
    training_weights,
)


def _labels(first_last_lengths):
    out = []
    for first, last, n in first_last_lengths:
        y = np.full(n, first)
        y[n // 2:] = last
        out.append(y)
    return out


def test_equal_sequence_weights_give_every_sequence_the_same_total():
    lengths = [3, 10, 7, 40]
    w = equal_sequence_weights(lengths)
    totals = w * np.asarray(lengths)
    np.testing.assert_allclose(totals, totals[0])
    assert totals.sum() == pytest.approx(sum(lengths))


def test_label_patterns_weigh_the_same_in_total():
    # 3 "starting" (0 -> 1), 1 "stopping" (1 -> 0), 2 "crossing" (1 -> 1): unequal counts
    labels = _labels([(0, 1, 20), (0, 1, 8), (0, 1, 30), (1, 0, 12), (1, 1, 50), (1, 1, 5)])
    w = label_pattern_weights(labels)
    frames = w * np.array([len(y) for y in labels])
    groups = {"start": frames[:3].sum(), "stop": frames[3], "cross": frames[4:].sum()}
    np.testing.assert_allclose(list(groups.values()), groups["stop"])
    np.testing.assert_allclose(frames[:3], frames[0])      # equal within a pattern
    assert frames.sum() == pytest.approx(sum(len(y) for y in labels))


def test_unknown_or_empty_schemes_are_refused():
    with pytest.raises(ValueError, match="sequence_weights"):
        training_weights("types", [np.zeros(3)])
    with pytest.raises(ValueError, match="sequence_weights"):
        FLDCRFFamily(sequence_weights="frame")
    with pytest.raises(ValueError, match="lengths"):
        equal_sequence_weights([])
    assert training_weights("frames", [np.zeros(3)]) is None


@pytest.mark.compiler
def test_family_fits_with_the_schemes_weights():
    """The family's "patterns" fit is the estimator's fit with those weights, and differs
    from the unweighted fit (the draw is unbalanced)."""
    rng = np.random.default_rng(3)
    labels = _labels([(0, 1, 14), (0, 1, 11), (0, 1, 16), (1, 0, 12), (1, 1, 9), (0, 0, 10)])
    X = [rng.normal(size=(len(y), 2)) + y[:, None] for y in labels]
    setting = {"n_layers": 1, "n_states": 1}
    fam = FLDCRFFamily(sequence_weights="patterns")
    got = fam.fit_predict(setting, X, labels, X[:2], seed=0).proba["final"]
    ref = FLDCRF(n_layers=1, n_states=1, standardize=True, random_state=0)
    ref.fit(X, labels, sample_weight=label_pattern_weights(labels))
    want = ref.predict_proba(X[:2], mode="filter")
    for g, r in zip(got, want, strict=True):
        np.testing.assert_allclose(g, r, rtol=1e-6, atol=1e-8)
    plain = FLDCRFFamily().fit_predict(setting, X, labels, X[:2], seed=0).proba["final"]
    assert max(np.abs(p - g).max() for p, g in zip(plain, got, strict=True)) > 1e-3
