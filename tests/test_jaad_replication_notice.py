"""The JAAD README's notice of how its draw compares with other draws of the same design
(pystanfldcrf.experiments.jaad.report.replication): read from replication.json, summarised with the
other draws' ranges, left out (with a warning naming the file) when it does not fit."""

from __future__ import annotations

import json
import logging

from pystanfldcrf.experiments.jaad.report.replication import (
    REPLICATION_FILE,
    load_replication,
    replication_section,
)


def _run(seed: int, crossing: float, standing: float, balanced: float, gain: float,
         ids=("a", "b"), mode: str = "paper") -> dict:
    return {"mode": mode, "seed": seed, "ids": list(ids),
            "context_gain": {"balanced": gain},
            "systems": {"FLDCRF-mtn+veh": {"spread": {"crossing": crossing,
                                                      "standing": standing},
                                           "balanced": {"2-0": balanced}}}}


def _data() -> dict:
    return {"command": "pystanfldcrf.experiments.jaad.studies.replication --seeds 0,1,2",
            "runs": {"paper-seed0": _run(0, 15.0, 22.0, 63.0, 4.5),
                     "paper-seed1": _run(1, 40.0, 18.0, 46.0, -4.0, ids=("c",)),
                     "paper-seed2": _run(2, 12.0, 9.0, 58.0, 1.5, ids=("d",)),
                     "all-seed0": _run(0, 1.0, 1.0, 99.0, 9.0, mode="all")}}


def test_notice_states_this_draw_against_the_other_draws_ranges():
    text = "\n".join(replication_section(_data(), seed=0, ids=["b", "a"]))
    assert "crossing: 15.0 here, 12.0 .. 40.0 on the others (within 20 on 1 of 2)" in text
    assert "standing: 22.0 here, 9.0 .. 18.0 on the others (within 20 on 2 of 2)" in text
    # seed 2 is the only draw with both spreads within 20; the all-sequences run is not a draw
    assert "both spreads within 20: 1 of 3 draws" in text
    assert "63.0 % here, 46.0 .. 58.0 % on the others (1 at or below" in text
    assert "this draw is above 2 of 2" in text
    assert "+4.5 points here, -4.0 .. +1.5 on the others (positive on 1 of 2)" in text
    assert "design was chosen" not in text
    chosen_here = "\n".join(replication_section(_data(), seed=0, design_seed=0))
    assert "this draw (seed 0) is the one on whose inner cross-validation" in chosen_here
    assert "design was chosen" not in "\n".join(replication_section(_data(), seed=1,
                                                                     design_seed=0))
    # a rule changed since the design was chosen: the draw of that time held "a" and "x"
    moved = "\n".join(replication_section(_data(), seed=0, ids=["a", "b"], design_seed=0,
                                          design_ids=["x", "a"]))
    assert "shares 1 of its 2 sequences with the draw on whose inner" in moved
    assert "is the one on whose" not in moved


def test_notice_is_left_out_for_a_report_of_other_sequences(caplog):
    with caplog.at_level(logging.WARNING):
        assert replication_section(_data(), seed=0, ids=["a", "z"]) == []
    assert REPLICATION_FILE in caplog.text


def test_notice_needs_this_seed_and_another_draw():
    assert replication_section(None, seed=0) == []
    assert replication_section(_data(), seed=7) == []
    only = {"runs": {"paper-seed0": _run(0, 1.0, 1.0, 60.0, 0.0)}}
    assert replication_section(only, seed=0) == []


def test_load_replication_reads_the_file_and_refuses_a_damaged_one(tmp_path, caplog):
    assert load_replication(tmp_path) is None
    (tmp_path / REPLICATION_FILE).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / REPLICATION_FILE).write_text(json.dumps(_data()))
    assert load_replication(tmp_path)["runs"]["paper-seed1"]["seed"] == 1
    broken = _data()
    del broken["runs"]["paper-seed1"]["systems"]["FLDCRF-mtn+veh"]["balanced"]["2-0"]
    (tmp_path / REPLICATION_FILE).write_text(json.dumps(broken))
    with caplog.at_level(logging.WARNING):
        assert load_replication(tmp_path) is None
    assert str(tmp_path / REPLICATION_FILE) in caplog.text and "paper-seed1" in caplog.text
    (tmp_path / REPLICATION_FILE).write_text("{not json")
    with caplog.at_level(logging.WARNING):
        assert load_replication(tmp_path) is None
