"""`pystanfldcrf reproduce jaad --quick` end to end on a synthetic JAAD-shaped folder, with
the real FLDCRF family (Stan compile cached after the first run)."""

from __future__ import annotations

import json

import pytest
from test_jaad_loader import write_jaad

from pystanfldcrf.cli import main
from pystanfldcrf.evaluation import WINDOWS


@pytest.mark.compiler
def test_quick_reproduction_end_to_end(tmp_path, capsys, monkeypatch):
    root = write_jaad(tmp_path / "JAAD", n_videos=9, seed=2)
    out = tmp_path / "report"
    rc = main(["reproduce", "jaad", "--quick", "--data", str(root), "--out", str(out),
               "--systems", "mtn,mtn+veh", "--cache-dir", str(tmp_path / "cache"),
               "--jobs", "2"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "stopping" in printed and "report:" in printed       # counts and report printed
    doc = json.loads((out / "results.json").read_text())
    # 9 crossing tracks + 9 crossing onsets inside starting tracks, capped at 10 (quick)
    assert doc["counts"] == {"crossing": 10, "stopping": 9, "starting": 9, "standing": 9}
    assert doc["protocol"]["quick"] is True and doc["protocol"]["n_outer"] == 3
    assert set(doc["systems"]) == {"FLDCRF-mtn", "FLDCRF-mtn+veh"}
    for entry in doc["systems"].values():
        assert set(entry["windows"]) == {"stand_start", "cross_stop", "overall"}
        assert set(entry["windows"]["overall"]) == set(WINDOWS)
        assert len(entry["folds"]) == 3
        assert all(f["selected"]["n_layers"] == 1 for f in entry["folds"])
        assert set(entry["curves"]) == {"crossing", "stopping", "starting", "standing"}
        assert entry["train_seconds"] > 0 and entry["infer_us_per_frame"] > 0
    # after the event, walking (crossing, starting) vs standing (stopping, standing) is plain
    # from the synthetic motion: a working pipeline gets it mostly right
    assert doc["systems"]["FLDCRF-mtn"]["windows"]["overall"]["0-(-1)"] > 75.0
    text = (out / "README.md").read_text()
    assert "QUICK" in text and "not available" in text
    assert "*always crossing (reference)*" in text and "## Training and inference time" in text
    assert "### Stopping lead time" in text and "FLDCRF-mtn+veh - FLDCRF-mtn" in text
    # the paper's rows, with our distance from them, and the checks
    assert "| FLDCRF-mtn+veh (paper) | 90.5 | 91.4 | 91.8 | 93.1 | 93.7 | 95.3 |" in text
    assert "| FLDCRF-mtn (paper) | 46.1 | 47.8 | 50.5 | 55.2 | 70.9 | 78.2 |" in text
    assert "*FLDCRF-mtn+veh: ours - paper (points)*" in text
    assert "FLDCRF-mtn+spa (paper; not run here: needs JAAD's videos)" in text
    assert "### Accuracy by track age" in text and "### The goal" in text
    assert "19,650" in text and "### The sequences the paper names" in text
    # the constant predictor's overall accuracy is the crossing+starting share of the frames
    ref = doc["references"]["always crossing"]
    assert 0 < ref["frame_accuracy"] < 100
    assert ref["windows_per_type"]["crossing"]["2-0"] == 100.0
    assert ref["windows_per_type"]["stopping"]["2-0"] == 0.0
    for png in ("accuracy_vs_time.png", "stopping_probability_vs_time.png",
                "sequences_FLDCRF-mtn.png", "runtime.png"):
        assert (out / png).stat().st_size > 10_000

    # --resume rebuilds the same report from the per-system records without fitting
    from pystanfldcrf.experiments.jaad import protocol

    def no_fit(*args, **kwargs):
        raise AssertionError("--resume refitted a system that has a matching record")

    monkeypatch.setattr(protocol, "run_jaad_system", no_fit)
    (out / "results.json").unlink()
    rc = main(["reproduce", "jaad", "--quick", "--data", str(root), "--out", str(out),
               "--systems", "mtn,mtn+veh", "--cache-dir", str(tmp_path / "cache"), "--resume"])
    assert rc == 0
    assert capsys.readouterr().out.count("reused") == 2
    again = json.loads((out / "results.json").read_text())
    for name, entry in doc["systems"].items():
        assert again["systems"][name]["windows"] == entry["windows"]
        assert again["systems"][name]["folds"] == entry["folds"]
    # another seed is another protocol: the record is refused, naming what differs
    capsys.readouterr()
    rc = main(["reproduce", "jaad", "--quick", "--data", str(root), "--out", str(out),
               "--systems", "mtn", "--cache-dir", str(tmp_path / "cache"), "--resume",
               "--seed", "1"])
    assert rc == 1
    assert "protocol setting 'seed' (0 in the record, 1 now)" in capsys.readouterr().err
    # a damaged record is named, not silently refitted over
    record = out / "systems" / "FLDCRF-mtn.json"
    record.write_text("{not json")
    capsys.readouterr()
    rc = main(["reproduce", "jaad", "--quick", "--data", str(root), "--out", str(out),
               "--systems", "mtn", "--cache-dir", str(tmp_path / "cache"), "--resume"])
    assert rc == 1
    assert "FLDCRF-mtn.json" in capsys.readouterr().err


def test_reproduce_reports_a_missing_folder(tmp_path, capsys):
    rc = main(["reproduce", "jaad", "--data", str(tmp_path / "nowhere"), "--quick",
               "--out", str(tmp_path / "o")])
    assert rc == 1
    assert "not a JAAD folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
