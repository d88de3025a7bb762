"""``jaad.report.analysis.age_trend_null``: how much track-age spread the sequences'
composition and a trend-free system (each sequence's right / wrong frames rotated) make."""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation import CROSSING, NOT_CROSSING, ScoredSequences
from pystanfldcrf.experiments.jaad.report import analysis


def onehot(labels) -> np.ndarray:
    return np.eye(2)[np.asarray(labels)]


def _scored(seqs: list[tuple[str, str, list[int]]]) -> ScoredSequences:
    """(id, type, predicted labels per frame) -> ScoredSequences, event at frame 10."""
    return ScoredSequences([onehot(p) for _, _, p in seqs], [NOT_CROSSING, CROSSING],
                           [t for _, t, _ in seqs], [10] * len(seqs), [i for i, _, _ in seqs])


def test_sequences_right_or_wrong_throughout_have_no_within_sequence_part():
    # standing: s0 right at ages 0..59, s1 wrong at ages 30..89. Rotating a constant run
    # changes nothing, so the null, the composition and the observed spread coincide:
    # 0-29 100 %, 30-59 50 %, 60+ 0 %
    sc = _scored([("s0", "standing", [NOT_CROSSING] * 60),
                  ("s1", "standing", [CROSSING] * 60)])
    got = analysis.age_trend_null(sc, {"s0": 0, "s1": 30}, n_draws=50, min_frames=10)
    assert set(got) == {"standing"}
    st = got["standing"]
    assert st["observed"] == st["composition"] == st["null_median"] == 100.0
    assert st["null_within_bound"] == 0.0 and st["p_at_least"] == 1.0
    assert st["sequences"] == 2


def test_a_trend_inside_every_sequence_stands_out_of_the_null():
    # 12 crossing sequences from track age 0: wrong for their first 20 frames, right for
    # the 40 after. Observed: 0 % at 0-19, 100 % later (spread 100); composition: every
    # bin at the sequences' own 2/3 (spread 0); rotated runs almost never line up again
    seqs = [(f"c{k}", "crossing", [NOT_CROSSING] * 20 + [CROSSING] * 40) for k in range(12)]
    sc = _scored(seqs)
    starts = {i: 0 for i, _, _ in seqs}
    got = analysis.age_trend_null(sc, starts, n_draws=400, seed=3)
    cr = got["crossing"]
    assert cr["observed"] == 100.0
    assert abs(cr["composition"]) < 1e-9
    assert cr["null_median"] < 60.0
    assert cr["p_at_least"] < 0.01
    assert analysis.age_trend_null(sc, starts, n_draws=400, seed=3) == got   # seeded


def test_bins_with_too_few_frames_are_left_out_of_every_spread():
    # c0 at ages 0..29, right for 20 frames then wrong; c1 right at ages 0..19. Bins 0-9
    # and 10-19: 20 frames, 100 %; bin 20-29: 10 frames, 0 %
    sc = _scored([("c0", "crossing", [CROSSING] * 20 + [NOT_CROSSING] * 10),
                  ("c1", "crossing", [CROSSING] * 20)])
    starts = {"c0": 0, "c1": 0}
    full = analysis.age_trend_null(sc, starts, n_draws=20, min_frames=10)["crossing"]
    assert full["observed"] == 100.0
    cut = analysis.age_trend_null(sc, starts, n_draws=20, min_frames=11)["crossing"]
    assert cut["observed"] == 0.0
    assert analysis.age_trend_null(sc, starts, n_draws=20, min_frames=21) == {}
