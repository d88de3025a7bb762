"""`pystanfldcrf evaluate`: time-aligned evaluation with event columns, plain otherwise."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from test_cli_tables import make_data, run_cli, to_frame, write

from pystanfldcrf import FLDCRF

pytestmark = pytest.mark.compiler

APPROPRIATE = {"crossing": 1, "starting": 1, "stopping": 0, "standing": 0}
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    from pystanfldcrf.cli import main
    d = tmp_path_factory.mktemp("evaluate")
    table = write(to_frame(make_data()), d / "train.csv")
    model = d / "model.json"
    assert main(["fit", table, "--prefix", "f_", "--layers", "2", "--states", "2",
                 "--max-iter", "300", "-o", str(model)]) == 0
    return model


@pytest.fixture
def eval_data():
    return make_data(n_seq=8, T=40, seed=11, event=25)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_time_aligned_evaluation(fitted, tmp_path, capsys, eval_data, suffix):
    table = write(to_frame(eval_data), tmp_path / f"test{suffix}")
    out = tmp_path / "eval"
    rc, stdout, err = run_cli(["evaluate", fitted, table, "-o", out], capsys)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["accuracy.png", "frames.csv", "probability.png", "results.json",
                     "sequences.png", "windows.csv"]
    for png in ("accuracy.png", "probability.png", "sequences.png"):
        assert (out / png).read_bytes()[:8] == PNG
    res = json.loads((out / "results.json").read_text())
    entry = res["systems"]["FLDCRF"]
    assert res["counts"] == {"crossing": 2, "stopping": 2, "starting": 2, "standing": 2}

    # expected numbers computed here from the model's filtered probabilities
    m = FLDCRF.load(fitted)
    proba = m.predict_proba([s["X"] for s in eval_data])
    correct, in_window, label_ok = [], [], []
    for s, p in zip(eval_data, proba, strict=True):
        pred = m.classes_[np.argmax(p, axis=1)]
        offset = 25 - np.arange(40)                       # frames before the event
        correct.append(pred == APPROPRIATE[s["type"]])
        in_window.append((offset >= -15) & (offset <= 0))  # "0-(-1)" at 15 fps
        label_ok.append(pred == s["y"])
    correct, in_window = np.concatenate(correct), np.concatenate(in_window)
    assert entry["frame_accuracy"] == pytest.approx(100 * correct.mean())
    assert entry["windows"]["overall"]["0-(-1)"] == pytest.approx(
        100 * correct[in_window].mean())
    assert entry["label_accuracy"] == pytest.approx(100 * np.concatenate(label_ok).mean())
    assert f"per-frame accuracy: {100 * correct.mean():.2f} %" in stdout
    assert "mt = A + P - S" in stdout

    windows = pd.read_csv(out / "windows.csv")
    assert list(windows["group"]) == ["stand_start", "cross_stop", "overall", "crossing",
                                      "stopping", "starting", "standing"]
    assert windows.set_index("group").loc["overall", "0-(-1)"] == pytest.approx(
        100 * correct[in_window].mean())
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == 8 * 40
    row = frames[(frames["seq"] == "s1") & (frames["frame"] == eval_data[1]["frames"][3])]
    assert row["offset"].item() == 25 - 3
    assert row["p_stop"].item() == pytest.approx(proba[1][3, 0])


def test_plain_accuracy_without_event_columns(fitted, tmp_path, capsys, eval_data):
    df = to_frame(eval_data).drop(columns=["type", "event_frame"])
    table = write(df, tmp_path / "plain.csv")
    out = tmp_path / "eval"
    rc, stdout, err = run_cli(["evaluate", fitted, table, "--mode", "smooth", "-o", out],
                              capsys)
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["frames.csv", "results.json",
                                                     "sequences.csv"]
    m = FLDCRF.load(fitted)
    proba = m.predict_proba([s["X"] for s in eval_data], mode="smooth")
    pred = np.concatenate([m.classes_[np.argmax(p, axis=1)] for p in proba])
    truth = np.concatenate([s["y"] for s in eval_data])
    entry = json.loads((out / "results.json").read_text())["systems"]["FLDCRF"]
    assert entry["frame_accuracy"] == pytest.approx(100 * np.mean(pred == truth))
    assert entry["confusion"]["1"]["0"] == int(np.sum((truth == 1) & (pred == 0)))
    assert sum(v for row in entry["confusion"].values() for v in row.values()) == 8 * 40
    assert entry["class_accuracy"]["1"] == pytest.approx(100 * np.mean(pred[truth == 1] == 1))
    seqs = pd.read_csv(out / "sequences.csv")
    assert list(seqs["seq"]) == [s["id"] for s in eval_data]
    assert f"per-frame accuracy: {100 * np.mean(pred == truth):.2f} %" in stdout


def test_labels_the_model_never_saw_are_counted_and_named(fitted, tmp_path, capsys,
                                                          eval_data):
    df = to_frame(eval_data).drop(columns=["type", "event_frame"])
    relabel = df["seq"] == eval_data[0]["id"]
    df.loc[relabel, "label"] = 7          # a class the model was never trained on
    out = tmp_path / "eval"
    rc, stdout, err = run_cli(["evaluate", fitted, write(df, tmp_path / "t.csv"), "-o", out],
                              capsys)
    assert rc == 0, err
    entry = json.loads((out / "results.json").read_text())["systems"]["FLDCRF"]
    assert entry["unseen_labels"] == {"7": int(relabel.sum())}
    assert entry["class_accuracy"]["7"] == 0.0
    assert f"never saw in training, counted as errors: 7 ({int(relabel.sum())} frames)" \
        in stdout


def test_rerun_replaces_outputs_and_removes_stale_ones(fitted, tmp_path, capsys, eval_data):
    out = tmp_path / "eval"
    timed = write(to_frame(eval_data), tmp_path / "timed.csv")
    assert run_cli(["evaluate", fitted, timed, "-o", out], capsys)[0] == 0
    (out / "notes.txt").write_text("mine")
    assert run_cli(["evaluate", fitted, timed, "--no-events", "-o", out], capsys)[0] == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["frames.csv", "notes.txt", "results.json", "sequences.csv"]
    assert "time_aligned" in json.loads((out / "results.json").read_text())["protocol"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_evaluate_errors_write_nothing(fitted, tmp_path, capsys, eval_data):
    out = tmp_path / "eval"
    df = to_frame(eval_data)
    cases = [
        (df.drop(columns=["event_frame"]), ["missing event column 'event_frame'",
                                            "--event-col"]),
        (df.drop(columns=["label", "type", "event_frame"]), ["nothing to evaluate against",
                                                            "--label-col"]),
        (df.assign(type=df["type"].replace("standing", "waiting")), ["'waiting'",
                                                                     "--type-col"]),
        (df.drop(columns=["f_a"]), ["['f_a']", "model.json"]),
    ]
    for i, (bad, needles) in enumerate(cases):
        table = write(bad, tmp_path / f"bad{i}.csv")
        rc, _, err = run_cli(["evaluate", fitted, table, "-o", out], capsys)
        assert rc == 1, (i, err)
        for n in needles:
            assert n in err, (i, err)
        assert not out.exists()
    rc, _, err = run_cli(["evaluate", fitted, write(df, tmp_path / "ok.csv"), "--fps", "0",
                          "-o", out], capsys)
    assert rc == 1 and "--fps" in err and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_time_aligned_needs_crossing_classes(tmp_path, capsys, eval_data):
    df = to_frame(eval_data).assign(label=lambda d: d["label"] + 1)   # classes 1, 2
    table = write(df, tmp_path / "t.csv")
    model = tmp_path / "m.json"
    assert run_cli(["fit", table, "--prefix", "f_", "--layers", "1", "--states", "1",
                    "-o", model], capsys)[0] == 0
    out = tmp_path / "eval"
    rc, _, err = run_cli(["evaluate", model, table, "-o", out], capsys)
    assert rc == 1 and "classes [1, 2]" in err and "--no-events" in err
    assert not out.exists()
    rc, _, err = run_cli(["evaluate", model, table, "--no-events", "-o", out], capsys)
    assert rc == 0, err


def test_type_and_event_column_options(fitted, tmp_path, capsys, eval_data):
    df = to_frame(eval_data).rename(columns={"type": "kind", "event_frame": "ev"})
    table = write(df, tmp_path / "t.csv")
    out = tmp_path / "eval"
    rc, _, err = run_cli(["evaluate", fitted, table, "-o", out], capsys)
    assert rc == 0, err                     # the default names are absent: plain accuracy
    assert not (out / "windows.csv").exists()
    rc, _, err = run_cli(["evaluate", fitted, table, "--type-col", "kind", "--event-col", "ev",
                          "--fps", "30", "-o", out], capsys)
    assert rc == 0, err
    res = json.loads((out / "results.json").read_text())
    assert res["protocol"]["columns"]["type"] == "kind" and res["protocol"]["fps"] == 30
    curve = res["systems"]["FLDCRF"]["curves"]["crossing"]
    assert curve["time_before_s"][0] == pytest.approx(25 / 30)   # frame 0, 25 frames early
