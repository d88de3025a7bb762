"""The simulator's features are online: a feature of frame t reads frames up to t only.

Checked by the definition: change every observation after frame t (the pedestrian's boxes
in both cameras, the vehicles' boxes, the rendered frames) and the features of frames
<= t must not move. The construction of the reports before
(``OFFLINE_CONSTRUCTION``) fails the same checks, which shows that they can fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf.evaluation.labels import training_labels
from pystanfldcrf.evaluation.metrics import ScoredSequences, aligned_table
from pystanfldcrf.evaluation.records import (
    RecordMismatch,
    fingerprint,
    load_record,
    save_record,
)
from pystanfldcrf.experiments.ntu_sim import ExperimentConfig, FeatureConstruction, scene_features
from pystanfldcrf.experiments.ntu_sim.experiment import ntu_cv_data
from pystanfldcrf.experiments.ntu_sim.scenes import (
    OFFLINE_CONSTRUCTION,
    scene_record,
    sequence_start,
)
from pystanfldcrf.simulator import SceneCamera, SimulationConfig, simulate_scene
from pystanfldcrf.simulator.world import TrafficConfig


def _features(table: pd.DataFrame) -> np.ndarray:
    """The columns computed from the observations (not "frame" / "observed")."""
    return table.drop(columns=["frame", "observed"]).to_numpy(float)


@pytest.fixture(scope="module")
def rendered():
    # camera A misses the pedestrian in frames 6 and 23-26 (a gap of 4); camera B in none
    s = simulate_scene("stopping", 1, render=True)
    assert list(np.flatnonzero(~s.views[0].ped_observed)) == [6, 23, 24, 25, 26]
    return s


def _change_after(scene, t: int):
    """``scene`` with every observation after frame ``t`` changed: pedestrian boxes moved
    and made taller, vehicle boxes moved, rendered frames inverted."""
    views = []
    for v in scene.views:
        ped = v.ped_boxes.copy()
        ped[t + 1:] += [-5.0, -4.0, -3.0, 2.0]
        veh = v.vehicle_boxes.copy()
        veh[t + 1:] += [3.0, 1.0, 3.0, 1.0]
        frames = v.frames.copy()
        frames[t + 1:] = 255 - frames[t + 1:]
        views.append(dataclasses.replace(v, ped_boxes=ped, vehicle_boxes=veh, frames=frames))
    return dataclasses.replace(scene, views=views)


def _rows_moved(scene, t: int, construction=None) -> np.ndarray:
    """Per frame <= t: does any feature change when the observations after t change?"""
    a = _features(scene_features(scene, construction))[:t + 1]
    b = _features(scene_features(_change_after(scene, t), construction))[:t + 1]
    return ~np.isclose(a, b, rtol=1e-9, atol=1e-9).all(axis=1)


def test_gap_frames_do_not_read_the_detection_after_the_gap(rendered):
    # t = 24: inside camera A's gap 23-26, the pedestrian is detected again at 27
    assert not _rows_moved(rendered, 24).any()
    # the interpolating fill of the reports before reads frame 27 for frames 23..24
    moved = _rows_moved(rendered, 24, dataclasses.replace(OFFLINE_CONSTRUCTION,
                                                         first_flow="zero"))
    assert list(np.flatnonzero(moved)) == [23, 24]


def test_no_frame_reads_a_later_one(rendered):
    for t in (0, 6, 40, 100):
        assert not _rows_moved(rendered, t).any(), t
    # the reports' construction: frame 0's flow reads frame 1
    moved = _rows_moved(rendered, 0, OFFLINE_CONSTRUCTION)
    assert moved[0]


def test_first_frame_has_no_flow_and_later_frames_keep_theirs(rendered):
    online = scene_features(rendered)
    before = scene_features(rendered, FeatureConstruction(first_flow="next"))
    # a vehicle on each side in frame 0, so its speed proxy had a value
    assert (online.loc[0, ["ncl", "ncr"]] >= 0).all()
    assert (before.loc[0, ["nclf", "ncrf"]] > 0).all()
    assert (online.loc[0, ["nclf", "ncrf"]] == 0).all()
    pd.testing.assert_frame_equal(online.iloc[1:], before.iloc[1:])


def test_a_camera_places_no_vehicle_before_it_detects_the_pedestrian(rendered):
    # camera B misses the pedestrian in frames 0-19 (camera A sees it from frame 0)
    views = list(rendered.views)
    b = views[1]
    obs = b.ped_observed.copy()
    obs[:20] = False
    boxes = b.ped_boxes.copy()
    boxes[:20] = np.nan
    views[1] = dataclasses.replace(b, ped_observed=obs, ped_boxes=boxes)
    scene = dataclasses.replace(rendered, views=views)
    table = scene_features(scene)
    assert len(table) == scene.n_frames  # camera A's sequence still starts at frame 0
    assert (table.loc[:19, ["ncl_B", "ncr_B"]] == -1.0).all().all()
    assert (table.loc[20:, "ncl_B"] >= 0).any() or (table.loc[20:, "ncr_B"] >= 0).any()
    # the merged context takes camera A's vehicles alone there
    pd.testing.assert_series_equal(table.loc[:19, "ncl"], table.loc[:19, "ncl_A"],
                                   check_names=False)
    assert not _rows_moved(scene, 10).any()
    # before: camera B measured from its first detected box (frame 20) back to frame 0
    moved = _rows_moved(scene, 10, dataclasses.replace(OFFLINE_CONSTRUCTION,
                                                       first_flow="zero"))
    assert moved.all()


@pytest.fixture(scope="module")
def occluded_start():
    """A scene the simulator starts with the pedestrian occluded: a low camera across the
    road from a standing pedestrian, dense traffic, no random misses."""
    cam = SceneCamera(position=(20.0, 14.0, 1.5), yaw_deg=-60.0, pitch_deg=5.0)
    cfg = SimulationConfig(cameras=(cam,), miss_rate=0.0,
                           traffic=TrafficConfig(mean_headway_range=(1.5, 2.0),
                                                 min_headway=1.0))
    return simulate_scene("standing", 0, cfg, render=True)


def _cut_by_hand(scene, k: int):
    views = [dataclasses.replace(v, ped_boxes=v.ped_boxes[k:], ped_observed=v.ped_observed[k:],
                                 vehicle_boxes=v.vehicle_boxes[k:], frames=v.frames[k:])
             for v in scene.views]
    return dataclasses.replace(scene, views=views, event_frame=scene.event_frame - k,
                               truth=None)


def test_a_sequence_starts_at_the_first_detection(occluded_start):
    s = occluded_start
    obs = s.ped_observed
    # the simulator keeps the occlusion of frame 0 (it used to mark frame 0 detected)
    assert not obs[0]
    k = int(np.argmax(obs))
    assert k == 3 and sequence_start(s) == 3
    rec = scene_record(s)
    assert rec.first_frame == k and rec.n_frames == s.n_frames - k
    assert rec.event_frame == s.event_frame - k and len(rec.table) == rec.n_frames
    assert rec.table["observed"].iloc[0]
    # the sequence is the scene cut at its first detection, built from nothing before it
    pd.testing.assert_frame_equal(rec.table, scene_features(_cut_by_hand(s, k)))
    # trained and scored on the sequence's frames only: no frame before the detection
    data, _ = ntu_cv_data([rec], "mtn+spa+veh")
    assert len(data.X[0]) == s.n_frames - k and data.events == [s.event_frame - k]
    np.testing.assert_array_equal(data.y[0], training_labels("standing", s.n_frames - k,
                                                             s.event_frame - k, 30))
    scored = ScoredSequences([np.full((len(data.X[0]), 2), 0.5)], [0, 1], data.types,
                             data.events, data.ids, data.fps)
    first_scored = aligned_table(scored)["time_before"].max()
    assert first_scored == pytest.approx((s.event_frame - k) / s.fps)  # seconds before
    assert rec.true_approaching.shape[0] == rec.n_frames


def test_the_reports_construction_repeats_the_first_detected_box(occluded_start):
    s = occluded_start
    table = scene_features(s, OFFLINE_CONSTRUCTION)
    assert len(table) == s.n_frames
    boxes = table[["x1", "y1", "x2", "y2"]].to_numpy()
    np.testing.assert_array_equal(boxes[:3], np.repeat(boxes[3:4], 3, axis=0))
    # so frames 0-2 read frame 3, which the online construction leaves out of the sequence
    changed = _change_after(s, 2)
    assert not np.allclose(_features(scene_features(changed, OFFLINE_CONSTRUCTION))[:3],
                           _features(table)[:3])


def test_scenes_without_a_usable_detection_are_refused(rendered):
    def with_camera_a_observed(obs):
        a = rendered.views[0]
        boxes = a.ped_boxes.copy()
        boxes[~obs] = np.nan
        return dataclasses.replace(rendered, views=[
            dataclasses.replace(a, ped_observed=obs, ped_boxes=boxes), *rendered.views[1:]])

    never = with_camera_a_observed(np.zeros(rendered.n_frames, bool))
    with pytest.raises(ValueError, match="camera A never detects the pedestrian"):
        scene_features(never)
    late = np.zeros(rendered.n_frames, bool)
    late[rendered.event_frame:] = True
    with pytest.raises(ValueError, match=f"first detected at frame {rendered.event_frame}, "
                                         "not before the event"):
        scene_record(with_camera_a_observed(late))
    # a second camera that never detects the pedestrian only contributes no vehicles
    b = rendered.views[1]
    blind = dataclasses.replace(rendered, views=[rendered.views[0], dataclasses.replace(
        b, ped_observed=np.zeros(rendered.n_frames, bool),
        ped_boxes=np.full_like(b.ped_boxes, np.nan))])
    table = scene_features(blind)
    assert (table[["ncl_B", "ncr_B"]] == -1.0).all().all()
    with pytest.raises(ValueError, match="track_start must be one of"):
        FeatureConstruction(track_start="annotated")


def test_records_of_the_reports_construction_are_refused_by_an_online_run(tmp_path):
    online, offline = ExperimentConfig(), ExperimentConfig(features=OFFLINE_CONSTRUCTION)
    assert online.protocol() == dict(offline.protocol(), gap_fill="predict",
                                     track_start="detection", first_flow="zero")

    def key(cfg):
        return fingerprint(version="0", sequence_ids=["s"], protocol=cfg.protocol(),
                           model="fldcrf", feature_set="mtn", feature_columns=["c"])

    scored = ScoredSequences([np.full((3, 2), 0.5)], [0, 1], ["crossing"], [1], ["s"], 15.0)
    save_record(tmp_path, "FLDCRF-mtn", key(offline), {"windows": {}}, scored, {})
    assert load_record(tmp_path, "FLDCRF-mtn", key(offline)) is not None
    with pytest.raises(RecordMismatch, match="gap_fill"):
        load_record(tmp_path, "FLDCRF-mtn", key(online))


def test_the_report_states_the_construction_it_was_made_with():
    from dataclasses import asdict

    from pystanfldcrf.experiments.ntu_sim.report import construction_text

    def text(c: FeatureConstruction, cut=None) -> str:
        pr = {"feature_construction": dict(asdict(c), online=c.online)}
        if cut is not None:
            pr["sequences_cut_at_first_detection"] = cut
        return construction_text(pr)

    online = text(FeatureConstruction(), {"n": 2, "frames_left_out": 7})
    assert online.startswith("Every feature of frame t reads frames up to t only")
    assert "filter's own prediction" in online and "first detection" in online
    assert "2 sequences start after their scene's first frame, 7 frames left out" in online
    offline = text(OFFLINE_CONSTRUCTION)
    assert offline.startswith("**Not online**")
    assert "interpolated" in offline and "frame 0 to 1" in offline
    # a payload made before the construction was recorded is the offline one
    assert construction_text({}) == offline
    assert not FeatureConstruction(gap_fill="interpolate").online
    assert FeatureConstruction(gap_fill="hold").online
