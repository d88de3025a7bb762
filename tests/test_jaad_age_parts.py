"""The lean / balanced split of the track-age accuracies and the per-bin score bounds of
``pystanfldcrf.experiments.jaad.report.analysis``, against their definitions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pystanfldcrf.experiments.jaad.report import analysis


def _ages(rng, n_bins=7, small=()):
    out = {}
    for typ in ("crossing", "standing"):
        out[typ] = {b: {"accuracy": float(rng.uniform(0, 100)),
                        "n": 10 if b in small else int(rng.integers(30, 500))}
                    for b in analysis.AGE_BINS[:n_bins]}
    return out


def test_lean_and_balance_recover_both_accuracies_and_bound_the_spreads():
    rng = np.random.default_rng(3)
    for _ in range(50):
        ages = _ages(rng, small=("0-9",))
        parts = analysis.lean_and_balance(ages)
        assert "0-9" not in parts                      # under 30 frames: left out
        assert set(parts) == set(analysis.AGE_BINS[1:])
        for b, p in parts.items():
            c, s = ages["crossing"][b]["accuracy"], ages["standing"][b]["accuracy"]
            assert p["balanced"] + p["lean"] - 50 == pytest.approx(c)
            assert p["balanced"] - p["lean"] + 50 == pytest.approx(s)
        spread_c = analysis.age_spread(ages["crossing"])
        spread_s = analysis.age_spread(ages["standing"])
        spread_bal = analysis.value_spread(p["balanced"] for p in parts.values())
        assert max(spread_c, spread_s) >= spread_bal - 1e-9


def test_lean_is_flat_for_a_prediction_that_only_gets_better_with_age():
    # crossing and standing both gain 5 points per bin: the lean stays, balanced rises
    ages = {t: {b: {"accuracy": 50.0 + 5 * i, "n": 100}
                for i, b in enumerate(analysis.AGE_BINS)} for t in ("crossing", "standing")}
    parts = analysis.lean_and_balance(ages)
    assert analysis.value_spread(p["lean"] for p in parts.values()) == pytest.approx(0.0)
    assert analysis.value_spread(p["balanced"] for p in parts.values()) == pytest.approx(30.0)
    # a prediction drifting to "crossing": crossing up, standing down by the same
    drift = {"crossing": ages["crossing"],
             "standing": {b: {"accuracy": 80.0 - 5 * i, "n": 100}
                          for i, b in enumerate(analysis.AGE_BINS)}}
    parts = analysis.lean_and_balance(drift)
    assert analysis.value_spread(p["balanced"] for p in parts.values()) == pytest.approx(0.0)
    assert analysis.value_spread(p["lean"] for p in parts.values()) == pytest.approx(30.0)
    assert analysis.value_spread([1.0]) is None


def test_auc_is_the_pairwise_probability_with_ties_halved():
    rng = np.random.default_rng(1)
    pos = np.round(rng.normal(0.4, 1.0, 41), 1)
    neg = np.round(rng.normal(0.0, 1.0, 29), 1)
    diff = pos[:, None] - neg[None, :]
    brute = ((diff > 0).sum() + 0.5 * (diff == 0).sum()) / diff.size
    assert analysis.auc(pos, neg) == pytest.approx(brute, abs=1e-12)
    assert np.isnan(analysis.auc([], neg))


def test_best_balanced_accuracy_is_the_best_of_every_threshold():
    rng = np.random.default_rng(2)
    for _ in range(30):
        pos = np.round(rng.uniform(0, 1, int(rng.integers(1, 40))), 2)   # ties
        neg = np.round(rng.uniform(0, 1, int(rng.integers(1, 40))) ** 1.5, 2)
        # every threshold that can change a decision: the scores, and one above them all
        cuts = itertools.chain(np.unique(np.r_[pos, neg]), [2.0])
        brute = max(50.0 * (np.mean(pos >= c) + np.mean(neg < c)) for c in cuts)
        assert analysis.best_balanced_accuracy(pos, neg) == pytest.approx(brute)
    # separable scores: 100 %; identical scores: no threshold beats a constant
    assert analysis.best_balanced_accuracy([0.9, 0.8], [0.1, 0.2]) == pytest.approx(100.0)
    assert analysis.best_balanced_accuracy([0.5] * 3, [0.5] * 4) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="pos and neg"):
        analysis.best_balanced_accuracy([], [0.1])


def _age_bound_module():
    from pystanfldcrf.experiments.jaad.studies import age_bound

    return age_bound


def test_age_bound_gap_is_strongest_as_it_is_minus_weakest_best_threshold():
    bound = _age_bound_module()
    # bin "10-19": scores that no threshold separates well; bin "60+": separated at 0.5
    weak_pos, weak_neg = np.array([0.3, 0.4, 0.6, 0.2]), np.array([0.35, 0.45, 0.1, 0.7])
    strong_pos, strong_neg = np.array([0.9, 0.8, 0.7, 0.6]), np.array([0.1, 0.2, 0.3, 0.4])
    rows, s = bound.bound_rows("X", {"10-19": (weak_pos, weak_neg),
                                     "60+": (strong_pos, strong_neg)})
    assert s["strongest"] == "60+" and s["has"] == pytest.approx(100.0)
    best_weak = analysis.best_balanced_accuracy(weak_pos, weak_neg)
    assert s["weakest"] == "10-19" and s["best"] == pytest.approx(best_weak)
    assert s["gap"] == pytest.approx(100.0 - best_weak)
    assert len(rows) == 3 and rows[0].startswith("| X | AUC |")
