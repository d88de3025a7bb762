"""The simulated NTU experiment: two-camera context, features, lead times, end to end."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf.evaluation import CROSSING, NOT_CROSSING, WINDOWS
from pystanfldcrf.experiments.ntu_sim import scene_features
from pystanfldcrf.experiments.ntu_sim.analysis import pooled_curve, positive_context_ids
from pystanfldcrf.experiments.ntu_sim.context import (
    MAX_TIME_TO_ARRIVAL,
    camera_vehicle_offsets,
    link_tracks,
    merged_vehicle_context,
    time_to_arrival,
    track_velocities,
)
from pystanfldcrf.experiments.ntu_sim.experiment import GROUPS, run_order
from pystanfldcrf.experiments.ntu_sim.leads import (
    curve_crossing_time,
    paired_advance,
    stopping_lead_times,
)
from pystanfldcrf.experiments.ntu_sim.scenes import SceneRecord
from pystanfldcrf.simulator import RoadLayout, simulate_scene


def _table(pred_by_seq: dict[str, list[int]], event: int, fps: float = 15.0) -> pd.DataFrame:
    rows = []
    for sid, preds in pred_by_seq.items():
        for t, p in enumerate(preds):
            rows.append({"seq": sid, "type": "stopping", "frame": t,
                         "time_before": (event - t) / fps, "predicted": p})
    return pd.DataFrame(rows)


def test_stopping_lead_times_by_hand():
    S, C = NOT_CROSSING, CROSSING
    table = _table({
        "early": [C] * 10 + [S] * 20,  # stop from frame 10, event at 15: 5 frames = 1/3 s
        "flicker": [C] * 5 + [S] * 5 + [C] * 5 + [S] * 15,  # for good from frame 15
        "late": [C] * 20 + [S] * 10,  # from frame 20: after the event
        "never": [S] * 10 + [C] * 20,
    }, event=15)
    lead = stopping_lead_times(table)
    assert lead["early"] == pytest.approx(5 / 15)
    assert lead["flicker"] == pytest.approx(0.0)
    assert lead["late"] == pytest.approx(-5 / 15)
    assert math.isnan(lead["never"])


def test_paired_advance_counts_never_as_late():
    base = pd.Series({"a": 0.5, "b": float("nan"), "c": 1.0})
    other = pd.Series({"a": 1.0, "b": 0.0, "c": 1.0})
    out = paired_advance(base, other, seed=0, n_boot=200)
    # differences: 0.5, 0 - (-1.5) = 1.5, 0
    assert out["mean_s"] == pytest.approx(2.0 / 3)
    assert (out["earlier"], out["same"], out["later"]) == (2, 1, 0)
    assert out["ci95_s"][0] <= out["mean_s"] <= out["ci95_s"][1]


def test_curve_crossing_time():
    curve = {"time_before_s": [2.0, 1.5, 1.0, 0.5, 0.0], "p_stop_mean": [0.6, 0.4, 0.55, 0.7,
                                                                         0.9],
             "n": [5, 5, 5, 5, 5]}
    assert curve_crossing_time(curve) == 1.0
    curve["p_stop_mean"][-1] = 0.3
    assert curve_crossing_time(curve) is None


def test_pooled_curve_pools_every_sequence_per_offset():
    table = pd.DataFrame({"offset": [1, 0, 1, 0, 1], "time_before": [1 / 15, 0, 1 / 15, 0,
                                                                      1 / 15],
                          "correct": [True, True, False, True, False]})
    c = pooled_curve(table)
    assert c["offset"] == [1, 0] and c["n"] == [3, 2]
    assert c["accuracy"] == pytest.approx([100 / 3, 100.0])


class _FakeCamera:
    """CameraOffsets stand-in: given offsets (and velocities), flow = 10 * camera index +
    vehicle index."""

    def __init__(self, index, offsets, velocity=None):
        self.index, self.offsets, self.velocity = index, offsets, velocity

    def flow(self, t, i):
        return 10.0 * self.index + i


def test_merged_context_takes_the_nearest_vehicle_of_either_camera_per_side():
    # frame 0: camera 1 sees vehicles 5 m left and 12 m right, camera 2 one 3 m left;
    # frame 1: nothing anywhere; frame 2: only camera 2, one vehicle exactly level (right)
    cam1 = _FakeCamera(1, [np.array([-5.0, 12.0]), np.zeros(0), np.zeros(0)])
    cam2 = _FakeCamera(2, [np.array([-3.0]), np.zeros(0), np.array([0.0])])
    out = merged_vehicle_context([cam1, cam2])
    np.testing.assert_allclose(out[0], [3.0, 12.0, 20.0, 11.0])
    np.testing.assert_allclose(out[1], [-1.0, -1.0, 0.0, 0.0])
    np.testing.assert_allclose(out[2], [-1.0, 0.0, 0.0, 20.0])
    np.testing.assert_allclose(merged_vehicle_context([cam1])[0], [5.0, 12.0, 10.0, 11.0])
    np.testing.assert_allclose(merged_vehicle_context([cam1], with_flow=False)[0],
                               [5.0, 12.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="frame counts"):
        merged_vehicle_context([cam1, _FakeCamera(3, [np.zeros(0)])])


def test_approaching_context_leaves_out_vehicles_moving_away():
    # frame 0, left side: a vehicle 3 m away driving off (-x, away from the pedestrian)
    # and one 20 m away coming (+x at 10 m/s); right side: one 5 m away coming (-x at
    # 5 m/s) and one 2 m away of unknown velocity (a new track: does not count)
    cam = _FakeCamera(1, [np.array([-3.0, -20.0, 5.0, 2.0])],
                      [np.array([-8.0, 10.0, -5.0, np.nan])])
    np.testing.assert_allclose(merged_vehicle_context([cam])[0], [3.0, 2.0, 10.0, 13.0])
    np.testing.assert_allclose(merged_vehicle_context([cam], vehicles="approaching")[0],
                               [20.0, 5.0, 11.0, 12.0])
    np.testing.assert_allclose(time_to_arrival([cam])[0], [2.0, 1.0])
    nobody = _FakeCamera(1, [np.array([-3.0])], [np.array([-8.0])])
    np.testing.assert_allclose(time_to_arrival([nobody])[0], [MAX_TIME_TO_ARRIVAL] * 2)
    with pytest.raises(ValueError, match="vehicles must be"):
        merged_vehicle_context([cam], vehicles="all")


def test_tracks_link_boxes_by_overlap_and_give_causal_velocities():
    # two vehicles: one sliding right by 2 px / frame (position +0.5 m / frame), one
    # sliding left (position -1 m / frame) from frame 2 on; 15 fps
    boxes, positions = [], []
    for t in range(10):
        b = [[100.0 + 2 * t, 50.0, 140.0 + 2 * t, 80.0]]
        p = [10.0 + 0.5 * t]
        if t >= 2:
            b.append([300.0 - 2 * t, 60.0, 330.0 - 2 * t, 90.0])
            p.append(80.0 - (t - 2))
        boxes.append(np.array(b))
        positions.append(np.array(p))
    ids = link_tracks(boxes)
    assert all(i[0] == ids[0][0] for i in ids)
    assert len({int(i[1]) for i in ids[2:]}) == 1 and ids[2][1] != ids[0][0]
    vel = track_velocities(boxes, positions, 15.0)
    assert np.isnan(vel[2][0]) and np.isfinite(vel[3][0])  # 4 frames needed
    np.testing.assert_allclose([v[0] for v in vel[3:]], 7.5)
    assert np.isnan(vel[4][1]) and vel[5][1] == pytest.approx(-15.0)
    # causal: changing a later frame leaves the earlier velocities alone
    positions[9] = positions[9] + 100.0
    vel2 = track_velocities(boxes, positions, 15.0)
    np.testing.assert_allclose([v[0] for v in vel2[3:9]], 7.5)


@pytest.fixture(scope="module")
def rendered():
    return simulate_scene("stopping", 1, render=True)


def test_each_camera_measures_where_the_vehicles_are(rendered):
    """Offsets from the depth lines and detections follow the true positions along the
    road (ground truth used by the test only), in the world frame for both cameras."""
    s, layout = rendered, RoadLayout()
    errors: dict[int, list[float]] = {0: [], 1: []}
    for c, view in enumerate(s.views):
        offsets = camera_vehicle_offsets(view).offsets
        for t in range(0, s.n_frames, 5):
            seen = np.flatnonzero(np.isfinite(view.vehicle_boxes[t, :, 0]))
            truth = np.array([s.truth.traffic.vehicles[j].x(s.truth.t[t], layout)
                              - s.truth.ped_xy[t, 0] for j in seen])
            # each offset is close to a visible vehicle's, up to 150 m (the projective
            # depth-line model is exact for the pinhole cameras; the paper's exponential
            # one was 4-7 m off at 20-60 m)
            for off in offsets[t][np.abs(offsets[t]) < 150.0]:
                # (a box's bottom is the vehicle's nearer end, ~2 m from its centre; a
                # wrong side or direction would be off by about twice the offset)
                j = int(np.argmin(np.abs(truth - off)))
                assert abs(truth[j] - off) < 3.5 + 0.02 * abs(off), (c, t, off, truth)
                errors[c].append((truth[j], off))
    for c in (0, 1):
        pairs = np.array(errors[c])
        assert len(pairs) > 5
        # the box bottoms bias distances by about half a vehicle length but keep their
        # order, and the side (sign) is right
        assert np.corrcoef(pairs.T)[0, 1] > 0.995, (c, pairs)
        far = np.abs(pairs[:, 0]) > 5.0
        assert (np.sign(pairs[far, 0]) == np.sign(pairs[far, 1])).all(), (c, pairs)


def test_scene_features_use_observable_outputs_only(rendered):
    table = scene_features(rendered)
    assert len(table) == rendered.n_frames
    for col in ("mtn_a0_0", "spa_below", "ncl", "ncr", "nclf", "ncrf", "ncl_A", "ncr_B"):
        assert col in table.columns
    assert np.isfinite(table.drop(columns=["frame", "observed"]).to_numpy(float)).all()
    # the merged context is the nearer of the two cameras' on each side
    for side in ("ncl", "ncr"):
        a, b, m = table[f"{side}_A"], table[f"{side}_B"], table[side]
        expect = np.where(a < 0, b, np.where(b < 0, a, np.minimum(a, b)))
        np.testing.assert_allclose(m, expect)
    # without the ground truth the features are identical: nothing reads it
    truth, rendered.truth = rendered.truth, None
    try:
        pd.testing.assert_frame_equal(scene_features(rendered), table)
    finally:
        rendered.truth = truth
    assert (table["nclf"] + table["ncrf"]).max() > 0.5


def test_scene_features_need_frames():
    with pytest.raises(ValueError, match="render"):
        scene_features(simulate_scene("crossing", 0))


def _record(kind: str, seed: int, ncl: list[float], event: int) -> SceneRecord:
    n = len(ncl)
    table = pd.DataFrame({"frame": np.arange(n), "ncl": ncl, "ncr": [-1.0] * n})
    return SceneRecord(kind, seed, n, event, table)


def test_positive_vehicle_context_needs_a_vehicle_in_half_the_last_two_seconds():
    # event at frame 40: the window is frames 10..40 (31 frames)
    full = _record("stopping", 0, [5.0] * 50, 40)
    early_only = _record("stopping", 1, [5.0] * 10 + [-1.0] * 40, 40)  # before the window
    half = _record("stopping", 2, [-1.0] * 25 + [5.0] * 25, 40)  # frames 25..40 = 16 of 31
    crossing = _record("crossing", 3, [5.0] * 50, 40)
    assert positive_context_ids([full, early_only, half, crossing]) == \
        ["stopping-0", "stopping-2"]


def test_run_order_puts_the_compared_systems_first():
    systems = (("fldcrf", "mtn"), ("fldcrf", "mtn+spa"), ("fldcrf", "mtn+spa+veh"),
               ("lstm", "mtn+spa+veh"))
    assert run_order(systems) == [systems[2], systems[1], systems[3], systems[0]]
    assert run_order(systems[:1]) == [systems[0]]


@pytest.mark.compiler
def test_quick_demo_end_to_end(tmp_path, capsys):
    from pystanfldcrf.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out), "--seed", "0", "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    assert "2-0" in printed and "FLDCRF-mtn+spa+veh" in printed
    assert "one fixed FLDCRF setting" in printed and f"report: {out}/README.md" in printed
    res = json.loads((out / "results.json").read_text())
    assert res["counts"] == {"crossing": 6, "stopping": 6}
    from pystanfldcrf.evaluation import system_name
    from pystanfldcrf.experiments.ntu_sim.experiment import CHOSEN_SYSTEM
    from pystanfldcrf.features import feature_columns

    chosen = system_name(*CHOSEN_SYSTEM)
    assert list(res["systems"]) == ["FLDCRF-mtn", "FLDCRF-mtn+spa", "FLDCRF-mtn+spa+veh",
                                    chosen]
    n_features = {name: e["n_features"] for name, e in res["systems"].items()}
    assert n_features == {"FLDCRF-mtn": 27, "FLDCRF-mtn+spa": 30, "FLDCRF-mtn+spa+veh": 34,
                          chosen: len(feature_columns(CHOSEN_SYSTEM[1],
                                                      res["systems"][chosen]
                                                      ["feature_columns"]))}
    for name, entry in res["systems"].items():
        assert set(entry["windows"]) == set(GROUPS)
        for group, row in entry["windows"].items():
            assert set(row) == set(WINDOWS)
            assert all(0.0 <= v <= 100.0 for v in row.values()), (name, group)
        assert {"crossing", "stopping"} <= set(entry["curves"])
        assert entry["train_seconds"] > 0 and entry["infer_us_per_frame"] > 0
        # single-setting mode: one refit per outer fold, no inner fits
        assert entry["n_fits"] == 2 and len(entry["folds"]) == 2
        assert res["analysis"]["systems"][name]["stopping_lead"]["n"] == 6
    # a working pipeline gets the frames after the event mostly right (a broken one, e.g.
    # with swapped labels or misaligned events, would not)
    assert res["systems"]["FLDCRF-mtn"]["windows"]["overall"]["0-(-1)"] >= 70.0
    for name in ("camera_plan.png", "camera_views.png", "stopping_curves.png",
                 "crossing_overall_curves.png", "sequences_FLDCRF-mtn_spa_veh.png",
                 "README.md", "systems/FLDCRF-mtn.json", "scenes_still.png"):
        assert (out / name).stat().st_size > 0
    # the animation: one frame per FRAME_STEP frames of the longer of its two scenes
    from PIL import Image

    from pystanfldcrf.experiments.ntu_sim.animation import FRAME_STEP

    anim = res["protocol"]["animation"]
    assert anim["systems"] == ["FLDCRF-mtn+spa", chosen]
    assert anim["scenes"] == ["stopping-0", "crossing-0"]
    with Image.open(out / "scenes.gif") as gif:
        longest = max(res["protocol"]["sequence_frames"]["max"], 1)
        assert 1 < gif.n_frames <= -(-longest // FRAME_STEP)
    report = (out / "README.md").read_text()
    assert report.index("## At a glance") < report.index("## Set-up")
    assert "scenes_still.png" in report and "protocols differ" in report
    assert "FLDCRF-mtn+spa+veh vs FLDCRF-mtn+spa" in report
    assert "| camera | position" in report and "critical gap ~ N(1.5, 0.6)" in report
    # the report states the online construction it was made with
    assert res["protocol"]["feature_construction"] == {
        "gap_fill": "predict", "track_start": "detection", "first_flow": "zero", "online": True}
    assert "Every feature of frame t reads frames up to t only" in report
    assert "filter's own prediction" in report and "interpolated" not in report
    # and the FLDCRF transition prior the systems were fitted with
    from pystanfldcrf.experiments.ntu_sim.experiment import SIM_TRANSITION_SIGMA2

    assert res["protocol"]["transition_sigma2"] == SIM_TRANSITION_SIGMA2
    assert f"transition weights {SIM_TRANSITION_SIGMA2:g}" in report


@pytest.mark.compiler
def test_quick_full_protocol_selects_by_mt_and_resumes(tmp_path, capsys):
    from pystanfldcrf.cli import main

    out = tmp_path / "full"
    args = ["demo", "--full", "--quick", "--models", "fldcrf", "--out", str(out), "--jobs", "1"]
    assert main(args) == 0
    first = json.loads((out / "results.json").read_text())
    for name, entry in first["systems"].items():
        # nested: 2 outer folds x (2 inner folds x the grid's settings + 1 refit); the
        # per-layer variant's grid is its two-layer settings only
        k = 1 if name.startswith("FLDCRF-PL-") else 2
        assert len(entry["grid"]) == k
        assert entry["n_fits"] == 2 * (2 * k + 1)
        assert all(len(f["inner_mt"]) == k for f in entry["folds"])
    capsys.readouterr()
    assert main(args + ["--resume"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("[reused]") == len(first["systems"]) >= 4
    again = json.loads((out / "results.json").read_text())
    assert again["systems"] == first["systems"]
    assert "Systems reused from earlier runs" in (out / "README.md").read_text()


def test_selection_summary_reads_the_inner_mt_of_each_fold():
    from pystanfldcrf.experiments.ntu_sim.analysis import selection_summary
    from pystanfldcrf.experiments.ntu_sim.report import _setting_text

    k11, k21 = '{"n_layers": 1, "n_states": 1}', '{"n_layers": 2, "n_states": 1}'
    entry = {"folds": [
        {"fold": 0, "selected_key": k21, "variant": "final",
         "inner_mt": {k11: {"final": 1.2}, k21: {"final": 1.4}}},
        {"fold": 1, "selected_key": k11, "variant": "final",
         "inner_mt": {k11: {"final": 1.5}, k21: {"final": 1.1}}},
    ]}
    s = selection_summary(entry)
    assert s["counts"] == {k21: 1, k11: 1}
    assert s["mean_best_inner_mt"] == pytest.approx((1.4 + 1.5) / 2)
    assert s["mean_best_inner_mt_1_layer"] == pytest.approx((1.2 + 1.5) / 2)
    assert s["mean_best_inner_mt_2_layer"] == pytest.approx((1.4 + 1.1) / 2)
    assert _setting_text(k21) == "2/1"
    assert _setting_text('{"epochs": 200, "hidden_size": 5} epoch=30') == \
        "epochs=200,hidden_size=5 epoch=30"


def test_true_approaching_context_keeps_only_vehicles_coming_towards_the_pedestrian():
    from pystanfldcrf.experiments.ntu_sim.scenes import true_approaching_context
    from pystanfldcrf.simulator import Traffic, Vehicle

    s = simulate_scene("crossing", 0)
    x_ped = s.truth.ped_xy[0, 0]
    layout = RoadLayout()
    # at t = 0: a near-lane car 30 m to the left coming (+x), a near-lane car 10 m to the
    # right going away (+x), a far-lane car 50 m to the right coming (-x)
    def at(lane, x0, speed):
        direction = RoadLayout.lane_direction(lane)
        return Vehicle(lane=lane, speed=speed,
                       arrival=(layout.crossing_x - x0) / (direction * speed))

    s.truth.traffic = Traffic([at(0, x_ped - 30.0, 10.0), at(0, x_ped + 10.0, 12.0),
                               at(1, x_ped + 50.0, 8.0)])
    out = true_approaching_context(s, layout)
    sway = s.truth.ped_xy[0, 0] - x_ped
    np.testing.assert_allclose(out[0], [30.0 + sway, 50.0 - sway, 10.0, 8.0], atol=1e-9)


def test_cached_family_stores_each_fit_and_returns_it_unchanged(tmp_path):
    from pystanfldcrf.evaluation import FitResult
    from pystanfldcrf.experiments.ntu_sim.fitcache import CachedFamily

    calls = []

    class Counting:  # (a family's attributes are its options: they key the cache too)
        name = "counting"

        def settings(self, quick):
            return [{"a": 1}]

        def fit_predict(self, setting, X_train, y_train, X_eval, seed):
            calls.append(seed)
            rng = np.random.default_rng(seed)
            return FitResult({"final": [rng.random((len(x), 2)) for x in X_eval],
                              "epoch=2": [np.zeros((len(x), 2)) for x in X_eval]},
                             1.5, 2e-6, [0, 1], {"n_iter": 7})

    inner = Counting()
    fam = CachedFamily(inner, tmp_path)
    X = [np.arange(6.0).reshape(3, 2), np.ones((4, 2))]
    y = [np.zeros(3, int), np.ones(4, int)]
    first = fam.fit_predict({"a": 1}, X, y, X[:1], 5)
    again = fam.fit_predict({"a": 1}, X, y, X[:1], 5)
    assert len(calls) == 1
    assert list(again.proba) == ["final", "epoch=2"]
    np.testing.assert_array_equal(again.proba["final"][0], first.proba["final"][0])
    assert (again.train_seconds, again.classes, again.info) == (1.5, [0, 1], {"n_iter": 7})
    # another seed, setting or data is another fit
    fam.fit_predict({"a": 1}, X, y, X[:1], 6)
    fam.fit_predict({"a": 2}, X, y, X[:1], 5)
    fam.fit_predict({"a": 1}, [X[0] + 1e-9, X[1]], y, X[:1], 5)
    assert len(calls) == 4
    # a damaged file is refitted, not an error
    for p in tmp_path.glob("*.npz"):
        p.write_bytes(b"junk")
    fam.fit_predict({"a": 1}, X, y, X[:1], 5)
    assert len(calls) == 5


@pytest.mark.compiler
def test_a_rerun_from_the_fit_cache_says_so(tmp_path):
    """The nested protocol keeps every fit; a second run of the same system reads them all,
    and its record and report say how many, so its time is not taken for the fits'."""
    from pystanfldcrf.experiments.ntu_sim.experiment import ExperimentConfig, run_system
    from pystanfldcrf.experiments.ntu_sim.report import _cache_text
    from pystanfldcrf.experiments.ntu_sim.scenes import scene_seeds, simulate_records

    cfg = ExperimentConfig(n_crossing=6, n_stopping=6, n_outer=2, n_inner=2, quick=True,
                           settings={"fldcrf": [{"n_layers": 1, "n_states": 1}]},
                           fit_cache=str(tmp_path / "fits"))
    records = simulate_records(scene_seeds(6, 6, 0))
    first = run_system(records, "fldcrf", "mtn", cfg, tmp_path / "a")
    n_fits = first.entry["n_fits"]
    assert n_fits == 2 * (2 * 1 + 1)
    assert first.run["fits_from_cache"] == 0 and _cache_text(first.run, first.entry) == ""
    assert len(list((tmp_path / "fits").glob("*.npz"))) == n_fits
    again = run_system(records, "fldcrf", "mtn", cfg, tmp_path / "b")
    assert again.run["fits_from_cache"] == n_fits
    assert _cache_text(again.run, again.entry) == f", {n_fits} of {n_fits} fits from the fit cache"
    assert again.entry["windows"] == first.entry["windows"]
    # without the cache nothing is read or stored
    fresh = run_system(records, "fldcrf", "mtn",
                       dataclasses.replace(cfg, cache_fits=False, fit_cache=str(tmp_path / "no")),
                       tmp_path / "c")
    assert "fits_from_cache" not in fresh.run and not (tmp_path / "no").exists()
    assert fresh.entry["windows"] == first.entry["windows"]
