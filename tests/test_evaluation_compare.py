"""Paired bootstrap over sequences: exact cases where the answer is known."""

import numpy as np
import pytest

from pystanfldcrf.evaluation import ScoredSequences
from pystanfldcrf.evaluation.compare import paired_bootstrap


def _scored(p_cross_per_seq, types, n=40, event=30):
    proba = [np.column_stack([np.full(n, 1 - p), np.full(n, p)]) for p in p_cross_per_seq]
    return ScoredSequences(proba, [0, 1], list(types), [event] * len(types),
                           [f"s{i}" for i in range(len(types))])


TYPES = ["crossing"] * 10 + ["stopping"] * 10


def test_identical_systems_differ_by_exactly_zero():
    a = _scored(np.linspace(0.1, 0.9, 20), TYPES)
    d = paired_bootstrap(a, a, n_boot=200)
    for diff in d.values():
        assert (diff.observed, diff.low, diff.high) == (0.0, 0.0, 0.0)


def test_right_vs_wrong_everywhere_is_one_hundred_points():
    # a: crossing sequences say crossing, stopping ones not-crossing; b: the opposite
    a = _scored([0.9] * 10 + [0.1] * 10, TYPES)
    b = _scored([0.1] * 10 + [0.9] * 10, TYPES)
    d = paired_bootstrap(a, b, n_boot=200)
    assert d["pooled"].observed == pytest.approx(100.0)
    assert d["balanced"].low == pytest.approx(100.0)


def test_one_differing_sequence_is_not_significant():
    # b is wrong on one crossing sequence only: +5 points pooled, +10 on crossing -> +5
    # balanced; resamples that leave it out give 0, so the interval reaches 0
    a = _scored([0.9] * 10 + [0.1] * 10, TYPES)
    b = _scored([0.1] + [0.9] * 9 + [0.1] * 10, TYPES)
    d = paired_bootstrap(a, b, n_boot=500, seed=3)
    assert d["pooled"].observed == pytest.approx(5.0)
    assert d["balanced"].observed == pytest.approx(5.0)
    assert d["pooled"].low == pytest.approx(0.0) and d["pooled"].high > 5.0


def test_sequences_must_match_and_order_does_not_matter():
    a = _scored([0.9] * 10 + [0.1] * 10, TYPES)
    shuffled = ScoredSequences(a.proba[::-1], [0, 1], a.types[::-1], a.events[::-1],
                               a.ids[::-1])
    assert paired_bootstrap(a, shuffled, n_boot=50)["pooled"].observed == 0.0
    other = _scored([0.9] * 20, ["crossing"] * 20)
    other.ids = [f"x{i}" for i in range(20)]
    with pytest.raises(ValueError, match="same sequences"):
        paired_bootstrap(a, other)
    with pytest.raises(ValueError, match="window"):
        paired_bootstrap(a, a, window="3-0")
