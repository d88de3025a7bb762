"""Time alignment, window accuracies and the mt metric on hand-computed examples."""

import numpy as np
import pytest

from pystanfldcrf.evaluation import (
    CROSSING,
    NOT_CROSSING,
    ScoredSequences,
    aligned_table,
    appropriate_class,
    balanced_accuracy,
    constant_predictor,
    curves,
    lead_time,
    mt_components,
    window_table,
)


def _p(p_cross):
    p_cross = np.asarray(p_cross, dtype=float)
    return np.column_stack([1 - p_cross, p_cross])  # columns = classes [0, 1]


def test_appropriate_classes():
    assert appropriate_class("crossing") == CROSSING
    assert appropriate_class("starting") == CROSSING
    assert appropriate_class("stopping") == NOT_CROSSING
    assert appropriate_class("standing") == NOT_CROSSING
    with pytest.raises(ValueError, match="walking"):
        appropriate_class("walking")


def test_alignment_offsets_and_time_before():
    sc = ScoredSequences([_p([0.9, 0.9, 0.1, 0.1])], [0, 1], ["stopping"], [2])
    t = aligned_table(sc)
    assert t["offset"].tolist() == [2, 1, 0, -1]
    assert np.allclose(t["time_before"], [2 / 15, 1 / 15, 0, -1 / 15])
    assert t["correct"].tolist() == [False, False, True, True]
    assert np.allclose(t["p_stop"], [0.1, 0.1, 0.9, 0.9])


def test_mt_hand_computed():
    # A, B crossing (event at frame 1, offsets 1, 0, -1); C standing, 25 frames, event at
    # frame 23: offsets 23, 22, 21 are outside [-1 s, 1.33 s] = offsets [-15, 20] (and wrong).
    a = _p([0.8, 0.4, 0.6])
    b = _p([0.6, 0.6, 0.2])
    c = _p([0.9] * 3 + [0.3] * 22)
    sc = ScoredSequences([a, b, c], [0, 1], ["crossing", "crossing", "standing"], [1, 1, 23])
    m = mt_components(aligned_table(sc))
    # correct in window: A 2 of 3, B 2 of 3, C 22 of 22
    assert m["A"] == pytest.approx(26 / 28)
    # appropriate-class probabilities: A .8+.4+.6, B .6+.6+.2, C 22 * .7
    assert m["P"] == pytest.approx((1.8 + 1.4 + 22 * 0.7) / 28)
    # per-(type, offset) std: crossing cells .1, .1, .2; 22 standing cells 0
    assert m["S"] == pytest.approx(0.4 / 25)
    assert m["mt"] == pytest.approx(26 / 28 + 18.6 / 28 - 0.016)


def test_window_membership_at_15_fps():
    # 40 frames, event at frame 20: offsets 20 .. -19.
    T, ev = 40, 20
    offsets = ev - np.arange(T)
    # correct (P(not-crossing) high, stopping) exactly at offsets 0..7
    p_cross = np.where((offsets >= 0) & (offsets <= 7), 0.1, 0.9)
    sc = ScoredSequences([_p(p_cross)], [0, 1], ["stopping"], [ev])
    w = window_table(aligned_table(sc))
    cs = w["cross_stop"]
    assert cs["0.5-0"] == pytest.approx(100.0)          # offsets 0..7
    assert cs["1-0"] == pytest.approx(8 / 16 * 100)     # offsets 0..15
    assert cs["1.5-0"] == pytest.approx(8 / 21 * 100)   # offsets 0..20 (sequence starts at 20)
    assert cs["0-(-0.5)"] == pytest.approx(1 / 8 * 100)  # offsets -7..0
    assert cs["0-(-1)"] == pytest.approx(1 / 16 * 100)   # offsets -15..0
    assert w["stand_start"]["2-0"] is None              # no standing/starting sequence
    assert w["overall"]["0.5-0"] == pytest.approx(100.0)


def test_curves_mean_and_std_per_offset():
    a = _p([0.2, 0.4])   # p_stop .8, .6
    b = _p([0.6, 0.8])   # p_stop .4, .2
    sc = ScoredSequences([a, b], [0, 1], ["stopping", "stopping"], [1, 1])
    c = curves(aligned_table(sc))["stopping"]
    assert c["time_before_s"] == pytest.approx([1 / 15, 0.0])
    assert c["p_stop_mean"] == pytest.approx([0.6, 0.4])
    assert c["p_stop_std"] == pytest.approx([0.2, 0.2])
    assert c["accuracy"] == pytest.approx([50.0, 50.0])
    assert c["n"] == [2, 2]


def test_classes_order_is_respected():
    # columns given as [CROSSING, NOT_CROSSING]
    p = np.array([[0.9, 0.1], [0.2, 0.8]])
    sc = ScoredSequences([p], [1, 0], ["crossing"], [0])
    t = aligned_table(sc)
    assert t["predicted"].tolist() == [1, 0]
    assert np.allclose(t["p_stop"], [0.1, 0.8])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="proba\\[0\\]"):
        ScoredSequences([np.zeros((3, 3))], [0, 1], ["crossing"], [0])
    with pytest.raises(ValueError, match="types\\[0\\]"):
        ScoredSequences([np.zeros((3, 2))], [0, 1], ["jogging"], [0])


def test_constant_predictor_scores_the_class_share():
    # 2 crossing sequences of 4 frames, 1 stopping of 4 frames; events at frame 3
    sc = ScoredSequences([_p([0.2] * 4), _p([0.7] * 4), _p([0.4] * 4)], [0, 1],
                         ["crossing", "crossing", "stopping"], [3, 3, 3])
    always = aligned_table(constant_predictor(sc, CROSSING))
    # crossing frames right, stopping frames wrong: 8 of 12
    assert always["correct"].mean() == pytest.approx(8 / 12)
    never = aligned_table(constant_predictor(sc, NOT_CROSSING))
    assert never["correct"].mean() == pytest.approx(4 / 12)
    assert np.allclose(never["p_stop"], 1.0)
    with pytest.raises(ValueError, match="label 7"):
        constant_predictor(sc, 7)


def test_balanced_accuracy_weights_types_equally():
    per_type = {"crossing": {"2-0": 90.0}, "stopping": {"2-0": 10.0},
                "starting": {"2-0": None}}
    assert balanced_accuracy(per_type, "2-0") == pytest.approx(50.0)
    assert balanced_accuracy({"crossing": {"2-0": None}}, "2-0") is None


def test_lead_time_is_where_accuracy_stays_above_threshold_until_the_event():
    curve = {"time_before_s": [1.0, 0.8, 0.6, 0.4, 0.2, 0.0, -0.2],
             "accuracy": [90.0, 40.0, 75.0, 80.0, 70.0, 95.0, 10.0]}
    # 0.8 s dips below 70 %, so the accuracy holds >= 70 % from 0.6 s to the event
    assert lead_time(curve, 70.0) == pytest.approx(0.6)
    assert lead_time(curve, 96.0) is None          # below the threshold at the event
    assert lead_time(curve, 30.0) == pytest.approx(1.0)
    assert lead_time({"time_before_s": [1.0, 0.5], "accuracy": [99.0, 99.0]}) is None
