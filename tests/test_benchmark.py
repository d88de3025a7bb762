"""The JAAD crossing benchmark: sample rules on hand-made tracks, metrics on hand-computed
cases, class weights, the models, and `pystanfldcrf benchmark jaad-crossing` end to end
on a synthetic JAAD folder (locally and on a Dask LocalCluster)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_jaad_loader import _box, pedestrian_track, write_video

from pystanfldcrf.cli import main
from pystanfldcrf.experiments.crossing_benchmark.metrics import benchmark_metrics, roc_auc
from pystanfldcrf.experiments.crossing_benchmark.models import FLDCRFSamples, LogisticSamples
from pystanfldcrf.experiments.crossing_benchmark.samples import (
    benchmark_inputs,
    build_samples,
    class_weights,
    track_windows,
)
from pystanfldcrf.experiments.jaad.loader import load_jaad

N = 150          # frames per clip
CROSS_AT = 120   # crossing_point of the crossing pedestrians


def _write_attributes(root: Path, video: str, peds: list[tuple[str, int, int]]) -> None:
    attrs = "".join(
        f'<pedestrian age="adult" crossing="{c}" crossing_point="{cp}" decision_point="-1" '
        f'designated="ND" gender="female" group_size="1" id="{pid}" intersection="no" '
        f'motion_direction="LAT" num_lanes="2" old_id="p" signalized="n/a" '
        f'traffic_direction="TW" />' for pid, c, cp in peds)
    (root / "annotations_attributes" / f"{video}_attributes.xml").write_text(
        f"<ped_attributes>{attrs}</ped_attributes>")


def _plain_track(label: str, pid: str, xs, y: float = 600.0, h: float = 120.0) -> str:
    return (f'<track label="{label}">' + "".join(
        _box(f, (x, y, x + h / 2.5, y + h), pid=pid) for f, x in enumerate(xs)) + "</track>")


def write_benchmark_jaad(root: Path, n_videos: int = 12, seed: int = 0) -> Path:
    """Clips with a crossing pedestrian (fast lateral walk, crossing_point 120), a
    non-crossing behaviour pedestrian (crossing 0, standing), a bystander ("ped", walking
    slowly along the sidewalk), a "people" group; splits 1-6 train, 7-8 val, 9-12 test."""
    rng = np.random.default_rng(seed)
    t = np.arange(N)
    for v in range(1, n_videos + 1):
        video = f"video_{v:04d}"
        cross_id, stand_id = f"0_{v}_1b", f"0_{v}_2b"
        xs_c = 200 + 9.0 * t + rng.normal(0, 1.0, N)
        xs_s = 900 + rng.normal(0, 1.0, N)
        tracks = [
            pedestrian_track(cross_id, list(t), xs_c, ["walking"] * N,
                             ["not-crossing" if i < CROSS_AT else "crossing" for i in t]),
            pedestrian_track(stand_id, list(t), xs_s, ["standing"] * N, ["not-crossing"] * N),
            _plain_track("ped", f"0_{v}_3", 1500 + 0.5 * t + rng.normal(0, 1.0, N), y=500.0),
            _plain_track("people", f"0_{v}_4p", 100 + 0.0 * t, y=400.0),
        ]
        ego = ["moving_slow" if i < 70 else "decelerating" for i in range(N)]
        write_video(root, video, N, tracks, [], ego)
        _write_attributes(root, video, [(cross_id, 1, CROSS_AT), (stand_id, 0, -1)])
    split = root / "split_ids" / "default"
    split.mkdir(parents=True, exist_ok=True)
    names = [f"video_{v:04d}" for v in range(1, n_videos + 1)]
    for name, part in (("train", names[:6]), ("val", names[6:8]), ("test", names[8:])):
        (split / f"{name}.txt").write_text("\n".join(part) + "\n")
    return root


@pytest.fixture(scope="module")
def jaad_root(tmp_path_factory):
    return write_benchmark_jaad(tmp_path_factory.mktemp("bench") / "JAAD")


@pytest.fixture(scope="module")
def ann(jaad_root, tmp_path_factory):
    return load_jaad(jaad_root, cache_dir=tmp_path_factory.mktemp("cache"))


def test_window_positions_follow_the_benchmark():
    assert track_windows(75) == []                      # shorter than 16 + 60
    assert track_windows(76) == list(range(0, 31, 3))   # 11 windows, tte 60 ... 30
    starts = track_windows(121)
    assert starts[0] == 121 - 76 and starts[-1] == 121 - 46 and len(starts) == 11


def test_samples_of_each_subset(ann):
    beh = build_samples(ann, "train", "beh")
    # per clip: crossing track cut at its crossing point (121 boxes), the standing one
    # loses its last two boxes (148); 11 windows each; the bystander and people excluded
    assert beh.counts == {"samples": 132, "crossing": 66, "not_crossing": 66, "tracks": 12,
                          "tracks_dropped_short": 0}
    assert set(beh.track) == {f"0_{v}_{k}b" for v in range(1, 7) for k in (1, 2)}
    first = [i for i, tr in enumerate(beh.track) if tr == "0_1_1b"]
    assert beh.frames[first[0]].tolist() == list(range(45, 61))     # 121 - 76 = 45
    assert beh.frames[first[-1]].tolist() == list(range(75, 91))
    assert beh.tte[first].tolist() == list(range(60, 29, -3))
    assert beh.label[first].tolist() == [1] * 11
    stand = [i for i, tr in enumerate(beh.track) if tr == "0_1_2b"]
    assert beh.frames[stand[-1]][-1] == 147 - 30 and beh.label[stand].sum() == 0
    every = build_samples(ann, "train", "all")
    # + the bystander (148 boxes -> 11 windows, label 0); the one-box "ped" of each clip
    # is dropped as short; "people" never counts
    assert every.counts == {"samples": 198, "crossing": 66, "not_crossing": 132,
                            "tracks": 18, "tracks_dropped_short": 6}
    assert not any("p" in tr for tr in every.track)
    assert build_samples(ann, "test", "beh").counts["samples"] == 4 * 22
    with pytest.raises(ValueError, match="subset"):
        build_samples(ann, "train", "some")


def test_benchmark_inputs_are_relative_boxes_and_speed(ann):
    s = build_samples(ann, "train", "beh")
    x = benchmark_inputs(s)
    assert x.shape == (132, 15, 5)
    np.testing.assert_allclose(x[0, 4, :4], s.boxes[0, 5] - s.boxes[0, 0])
    # ego: moving_slow (1) before frame 70, decelerating (3) from it on
    np.testing.assert_array_equal(x[0, :, 4], np.where(s.frames[0, 1:] < 70, 1.0, 3.0))


def test_our_ego_context_is_the_windows_annotated_actions(ann):
    """Only the window's own ego labels: decelerating stays decelerating (the nearest-label
    rule would have read the clip's other frames)."""
    from pystanfldcrf.experiments.crossing_benchmark.inputs import our_features

    s = build_samples(ann, "train", "beh")
    x, cols = our_features(ann, s)
    k = next(i for i in range(len(s)) if s.frames[i].min() < 70 <= s.frames[i].max())
    slow = x[k, :, cols.index("ego_act_moving_slow")]
    dec = x[k, :, cols.index("ego_act_decelerating")]
    np.testing.assert_array_equal(slow, (s.frames[k] < 70).astype(float))
    np.testing.assert_array_equal(dec, (s.frames[k] >= 70).astype(float))
    assert "ego_vel_stopped" not in cols


def test_class_weights_are_the_opposite_class_share():
    assert class_weights(np.array([1, 1, 1, 0])) == {0: 0.75, 1: 0.25}
    with pytest.raises(ValueError):
        class_weights(np.array([], dtype=int))


def test_metrics_on_a_hand_computed_case():
    y = [1, 1, 0, 0]
    p = [0.9, 0.4, 0.6, 0.1]
    m = benchmark_metrics(y, p)
    # hard predictions 1, 0, 1, 0: one of each outcome
    assert (m["tp"], m["fn"], m["fp"], m["tn"]) == (1, 1, 1, 1)
    assert m["acc"] == m["precision"] == m["recall"] == m["f1"] == 0.5
    assert m["auc"] == 0.5                       # AUC of the 0/1 predictions
    assert m["roc_auc"] == 0.75                  # 3 of 4 (pos, neg) pairs ordered
    # numpy rounds 0.5 to 0; ties count one half in the ROC AUC
    half = benchmark_metrics([1, 0], [0.5, 0.5])
    assert half["tp"] == 0 and half["precision"] == 0.0 and half["roc_auc"] == 0.5
    assert roc_auc([1, 0, 1], [0.2, 0.3, 0.9]) == 0.5
    assert np.isnan(roc_auc([1, 1], [0.2, 0.3]))
    with pytest.raises(ValueError, match="labels"):
        benchmark_metrics([2, 0], [0.1, 0.2])


def _toy(n=60, signal=1.0, frames=8, seed=0):
    rng = np.random.default_rng(seed)
    y = np.r_[np.ones(n // 2, int), np.zeros(n // 2, int)]
    X = [np.column_stack([np.full(frames, signal if lab else -signal)
                          + rng.normal(0, 1.0, frames), rng.normal(0, 1, frames)])
         for lab in y]
    return X, y


def test_logistic_reference_learns_and_weights_move_it():
    X, y = _toy()
    fam = LogisticSamples()
    even = fam.fit_predict({"l2": 1.0}, X, y, np.ones(len(y)), [X], 0).proba[0]
    assert np.mean((even > 0.5) == (y == 1)) > 0.9
    X, y = _toy(200, signal=0.3, frames=1)      # overlapping classes
    even = fam.fit_predict({"l2": 1.0}, X, y, np.ones(len(y)), [X], 0).proba[0]
    heavy0 = fam.fit_predict({"l2": 1.0}, X, y, np.where(y == 0, 10.0, 1.0), [X], 0).proba[0]
    assert heavy0.mean() < even.mean() - 0.05    # up-weighting class 0 lowers P(crossing)


@pytest.mark.compiler
def test_fldcrf_samples_use_the_weights_in_the_likelihood():
    X, y = _toy(40)
    fam = FLDCRFSamples(algorithm="bfgs")
    s = {"n_layers": 1, "n_states": 1}
    even = fam.fit_predict(s, X, y, np.ones(len(y)), [X], 0)
    assert np.mean((even.proba[0] > 0.5) == (y == 1)) > 0.8
    X, y = _toy(80, signal=0.3, frames=2)       # overlapping classes
    even = fam.fit_predict(s, X, y, np.ones(len(y)), [X], 0).proba[0]
    heavy1 = fam.fit_predict(s, X, y, np.where(y == 1, 10.0, 1.0), [X], 0).proba[0]
    assert heavy1.mean() > even.mean() + 0.05


VOLATILE = ("seconds", "date_utc", "command", "machine", "executor", "wall")


def _stable(obj):
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items() if not any(w in k for w in VOLATILE)}
    if isinstance(obj, list):
        return [_stable(v) for v in obj]
    return obj


@pytest.mark.slow
def test_cli_end_to_end_and_on_a_local_cluster(jaad_root, tmp_path, capsys):
    common = ["benchmark", "jaad-crossing", "--data", str(jaad_root), "--models", "logreg",
              "--inputs", "box+speed,mtn+veh", "--cache-dir", str(tmp_path / "cache")]
    assert main(common + ["--out", str(tmp_path / "local")]) == 0
    doc = json.loads((tmp_path / "local" / "results.json").read_text())
    assert set(doc["subsets"]) == {"beh", "all"}
    beh = doc["subsets"]["beh"]
    assert beh["counts"]["test"]["samples"] == 88
    assert doc["subsets"]["all"]["counts"]["train"]["not_crossing"] == 132
    assert beh["class_weights"] == {"0": 0.5, "1": 0.5}
    # the synthetic crossers walk fast, the others stand or stroll: easy to tell apart
    for name in ("LOGREG-box+speed", "LOGREG-mtn+veh"):
        assert beh["systems"][name]["test"]["acc"] > 0.9
    assert beh["references"]["always crossing"]["acc"] == 0.5
    text = (tmp_path / "local" / "README.md").read_text()
    assert "PCPA" in text and "Table 2" in text and "| train | 132 | 66 | 66 |" in text
    capsys.readouterr()
    assert main(common + ["--out", str(tmp_path / "dask"), "--scheduler", "local",
                          "--jobs", "2"]) == 0
    assert "dask LocalCluster" in capsys.readouterr().out
    dask = json.loads((tmp_path / "dask" / "results.json").read_text())
    assert _stable(dask) == _stable(doc)


def test_cli_names_a_missing_split(tmp_path, capsys):
    root = write_benchmark_jaad(tmp_path / "JAAD", n_videos=2)
    (root / "split_ids" / "default" / "val.txt").unlink()
    rc = main(["benchmark", "jaad-crossing", "--data", str(root), "--models", "logreg",
               "--inputs", "box+speed", "--cache-dir", str(tmp_path / "c")])
    assert rc == 1
    assert "val" in capsys.readouterr().err


def test_lstm_sample_weight_moves_it_and_ones_change_nothing():
    pytest.importorskip("torch")
    from pystanfldcrf.baselines import LSTMClassifier

    X, y = _toy(60, signal=0.3, frames=3)
    labels = [np.full(len(x), lab) for x, lab in zip(X, y, strict=True)]

    def last_p1(w):
        m = LSTMClassifier(hidden_size=3, epochs=8, eval_every=8, random_state=0,
                           keep_checkpoints=False).fit(X, labels, sample_weight=w)
        return np.array([p[-1, 1] for p in m.predict_proba(X)])

    plain = last_p1(None)
    np.testing.assert_array_equal(last_p1(np.full(len(y), 3.0)), plain)  # w / mean(w) = 1
    assert last_p1(np.where(y == 1, 10.0, 1.0)).mean() > plain.mean() + 0.05
    with pytest.raises(ValueError, match="sample_weight"):
        last_p1(np.ones(len(y) + 1))


def test_report_in_pieces_with_merge(jaad_root, tmp_path, capsys):
    common = ["benchmark", "jaad-crossing", "--data", str(jaad_root), "--models", "logreg",
              "--inputs", "box+speed", "--cache-dir", str(tmp_path / "c"),
              "--out", str(tmp_path / "r")]
    assert main(common + ["--subset", "beh"]) == 0
    assert main(common + ["--subset", "all", "--merge"]) == 0
    doc = json.loads((tmp_path / "r" / "results.json").read_text())
    assert set(doc["subsets"]) == {"beh", "all"}
    runs = [doc["subsets"][s]["run"] for s in ("beh", "all")]    # each piece keeps its run
    assert runs[0]["date_utc"] <= runs[1]["date_utc"] and runs[0]["wall_seconds"] > 0
    text = (tmp_path / "r" / "README.md").read_text()
    assert "## JAAD_beh" in text and "## JAAD_all" in text
    # a piece made with another seed is not merged
    capsys.readouterr()
    assert main(common + ["--subset", "beh", "--merge", "--seed", "3"]) == 1
    assert "seed" in capsys.readouterr().err
    assert main(common + ["--subset", "beh", "--fldcrf-grid", "1-1"]) == 2


def test_report_tool_adds_another_runs_subset(jaad_root, tmp_path):
    from pystanfldcrf.experiments.crossing_benchmark.report import main as report_main

    common = ["benchmark", "jaad-crossing", "--data", str(jaad_root), "--models", "logreg",
              "--inputs", "box+speed", "--cache-dir", str(tmp_path / "c")]
    assert main(common + ["--subset", "beh", "--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--subset", "all", "--out", str(tmp_path / "b")]) == 0
    assert report_main([str(tmp_path / "a"), "--add", str(tmp_path / "b" / "results.json")]) == 0
    doc = json.loads((tmp_path / "a" / "results.json").read_text())
    assert set(doc["subsets"]) == {"beh", "all"}
    assert "## JAAD_all" in (tmp_path / "a" / "README.md").read_text()


def test_the_benchmark_fldcrf_grid_is_the_reported_one():
    """The FLDCRF settings of the benchmark are its own grid (1/1, 1/2, 2/2, as the report's
    protocol paragraph says), not the nested CV's paper grid of the same family."""
    from pystanfldcrf.evaluation.families import FLDCRFFamily
    from pystanfldcrf.experiments.crossing_benchmark.models import FLDCRFSamples
    from pystanfldcrf.experiments.crossing_benchmark.report import protocol_text

    full = [(s["n_layers"], s["n_states"]) for s in FLDCRFSamples().settings(False)]
    assert full == [(1, 1), (1, 2), (2, 2)]
    assert [(s["n_layers"], s["n_states"]) for s in FLDCRFSamples().settings(True)] == \
        [(1, 1), (1, 2)]
    assert full != [(s["n_layers"], s["n_states"]) for s in FLDCRFFamily().settings(False)]
    text = " ".join(protocol_text())
    assert all(f"{a}/{b}" in text for a, b in full)
