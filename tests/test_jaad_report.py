"""JAAD report helpers: accuracy by track age, the goal statement, ego-label shares."""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf.evaluation import CROSSING, NOT_CROSSING, ScoredSequences
from pystanfldcrf.evaluation.results import scored_entry
from pystanfldcrf.experiments.jaad.report import analysis, rows
from pystanfldcrf.experiments.jaad.report.paper import PAPER_NUMBERS


def onehot(labels) -> np.ndarray:
    return np.eye(2)[np.asarray(labels)]


def test_track_age_accuracy_bins_by_frames_since_the_track_start():
    # a crossing sequence starting at track frame 5, right from track age 15 on; a standing
    # one starting at track frame 40, always right
    cross = onehot([NOT_CROSSING] * 10 + [CROSSING] * 30)        # ages 5..44
    stand = onehot([NOT_CROSSING] * 30)                          # ages 40..69
    sc = ScoredSequences([cross, stand], [NOT_CROSSING, CROSSING], ["crossing", "standing"],
                         [20, 10], ["c", "s"])
    ages = analysis.track_age_accuracy(sc, {"c": 5, "s": 40})
    assert ages["crossing"]["0-9"] == {"accuracy": 0.0, "n": 5}             # ages 5..9
    assert ages["crossing"]["10-19"] == {"accuracy": 50.0, "n": 10}         # 15..19 right
    assert ages["crossing"]["40-49"] == {"accuracy": 100.0, "n": 5}
    assert set(ages["standing"]) == {"40-49", "50-59", "60+"}
    assert ages["standing"]["60+"]["n"] == 10
    # spread over bins with enough frames only
    assert analysis.age_spread(ages["crossing"], min_frames=5) == 100.0
    assert analysis.age_spread(ages["crossing"], min_frames=10) == 50.0    # 10-19 vs 20-29
    assert analysis.age_spread(ages["crossing"], min_frames=11) is None
    with pytest.raises(ValueError, match="track start"):
        analysis.track_age_accuracy(sc, {"c": 5})


def test_age_spread_interval_resamples_whole_sequences():
    # crossing: every sequence right at every age -> the spread is 0 in every draw;
    # standing: half the sequences wrong from track age 30 on -> spread 50 in the full
    # draw, and the draws of sequences move it both ways
    n, T = 8, 60
    cross = [onehot([CROSSING] * T) for _ in range(n)]
    stand = [onehot([NOT_CROSSING] * T) if k % 2 else
             onehot([NOT_CROSSING] * 30 + [CROSSING] * 30) for k in range(n)]
    ids = [f"c{k}" for k in range(n)] + [f"s{k}" for k in range(n)]
    sc = ScoredSequences(cross + stand, [NOT_CROSSING, CROSSING],
                         ["crossing"] * n + ["standing"] * n, [30] * (2 * n), ids)
    starts = dict.fromkeys(ids, 0)
    ages = analysis.track_age_accuracy(sc, starts)
    assert analysis.age_spread(ages["standing"]) == 50.0
    ci = analysis.age_spread_interval(sc, starts, n_boot=500, seed=1)
    assert ci["crossing"] == (0.0, 0.0)
    lo, hi = ci["standing"]
    assert lo < 50.0 < hi and hi - lo >= 20.0
    assert ci == analysis.age_spread_interval(sc, starts, n_boot=500, seed=1)  # seeded
    assert "stopping" not in ci


def _entry(types, preds, events):
    sc = ScoredSequences([onehot(p) for p in preds], [NOT_CROSSING, CROSSING], types, events)
    return scored_entry(sc), sc


def test_goal_status_names_the_windows_below_the_paper():
    types = ["crossing", "stopping", "starting", "standing"]
    n = 60
    perfect = [[CROSSING] * n, [NOT_CROSSING] * n, [CROSSING] * n, [NOT_CROSSING] * n]
    entry, sc = _entry(types, perfect, [30] * 4)
    refs = analysis.reference_entries(sc)
    lines = rows.goal_status({"FLDCRF-mtn+veh": entry}, refs)
    assert "at or above the paper in every window" in lines[0]
    assert "at or above the paper in every window" in lines[1]
    assert "in every window" in lines[2] and "2-0 s 100.0" in lines[2]
    # always crossing: 50 % in the stand/start windows, at 50 % balanced (not above)
    const, _ = _entry(types, [[CROSSING] * n] * 4, [30] * 4)
    lines = rows.goal_status({"FLDCRF-mtn+veh": const}, refs)
    assert "below the paper in 6 of 6 windows" in lines[0] and "2-0 s 50.0 vs 56.0" in lines[0]
    assert lines[2].startswith("- balanced accuracy above both constant predictors (50 %): "
                               "not in 2-0")
    assert "has not been run" in rows.goal_status({}, refs)[0]


def test_ego_distribution_counts_only_the_sequence_frames():
    class Seq:
        id = "s"

        def __init__(self, typ, ego, start, stop, actions=None):
            self.type, self.start, self.stop = typ, start, stop
            self.track_ego = self.track_ego_previous = ego
            self.track_ego_actions = actions

    seqs = [Seq("crossing", ["moving_fast"] * 5 + ["stopped"] * 5, 5, 10,
                ["decelerating"] * 8 + ["stopped"] * 2),
            Seq("crossing", ["moving_slow"] * 10, 0, 5, ["moving_slow"] * 10),
            Seq("standing", [None] * 4, 0, 4, [None] * 4)]
    for encoding in ("velocity", "previous"):
        d = analysis.ego_distribution(seqs, encoding)
        assert d["crossing"] == {"stopped": 50.0, "moving_slow": 50.0}
        assert d["standing"] == {"None": 100.0}
        assert "stopping" not in d
    a = analysis.ego_distribution(seqs, "actions")
    assert a["crossing"] == {"decelerating": 30.0, "stopped": 20.0, "moving_slow": 50.0}
    with pytest.raises(ValueError, match="needs track_ego_actions"):
        analysis.ego_distribution([Seq("crossing", ["stopped"], 0, 1)], "actions")


def test_paper_numbers_match_the_published_tables():
    # spot checks against ../shared/docs/paper-results.md
    assert PAPER_NUMBERS["FLDCRF-mtn+veh"]["stand_start"]["0-(-1)"] == 82.50
    assert PAPER_NUMBERS["LSTM-mtn"]["cross_stop"]["0-(-0.5)"] == 83.93
    assert PAPER_NUMBERS["FLDCRF-mtn+veh"]["overall"] == {"1-0": 78.0, "0.5-0": 82.0}


def test_accuracy_by_track_age_plot_is_written_whole(tmp_path):
    from pystanfldcrf.evaluation import plots

    ages = {"A": {"crossing": {"0-9": {"accuracy": 50.0, "n": 5},
                               "10-19": {"accuracy": 80.0, "n": 40}}},
            "B": {"standing": {"60+": {"accuracy": 100.0, "n": 31}}}}
    path = plots.plot_binned_accuracy(ages, analysis.AGE_BINS, tmp_path / "ages.png", "t",
                                      "age", min_frames=30)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ages.png"]   # no temporary left
