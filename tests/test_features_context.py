"""Vehicle-interaction (NTU, JAAD ego) and static scene context."""

import numpy as np
import pytest

from pystanfldcrf.features import (
    EGO_ACTION_COLUMNS,
    EGO_ACTIONS,
    EGO_COLUMNS,
    EGO_ENCODINGS,
    ego_actions_one_hot,
    ego_context,
    feature_columns,
    impute_ego_velocity,
    static_context,
    track_features,
    vehicle_context,
)

PED = [300, 100, 340, 200]  # centre x 320


def test_nearest_vehicle_on_each_side():
    boxes = [[100, 120, 200, 190], [10, 120, 60, 150], [400, 110, 500, 190],
             [600, 120, 700, 180]]
    depths = [14.0, 11.5, 30.0, 10.5]  # pedestrian at 12 m
    flows = [1.0, 2.0, 3.0, 4.0]
    ncl, ncr, nclf, ncrf = vehicle_context(PED, boxes, 12.0, depths, flows)
    assert (ncl, nclf) == (0.5, 2.0)  # the left vehicle 0.5 m away, not the 2 m one
    assert (ncr, ncrf) == (1.5, 4.0)


def test_no_vehicle_gives_minus_one_and_zero():
    assert vehicle_context(PED, np.zeros((0, 4)), 12.0, [], []) == (-1.0, -1.0, 0.0, 0.0)
    # one on the left of unknown depth is ignored, one on the right is used
    out = vehicle_context(PED, [[0, 0, 50, 50], [500, 0, 550, 50]], 12.0, [np.nan, 20.0],
                          [5.0, 1.0])
    assert out == (-1.0, 8.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="must match"):
        vehicle_context(PED, [[0, 0, 50, 50]], 12.0, [1.0, 2.0], [1.0])


def test_ego_velocity_imputation():
    labels = ["moving_fast", "decelerating", "decelerating", "decelerating", "stopped",
              "accelerating", "accelerating", "moving_slow"]
    # frame 2 is equally far from frames 0 and 4: the earlier wins; 5 is nearer to 4
    assert impute_ego_velocity(labels) == [
        "moving_fast", "moving_fast", "moving_fast", "stopped", "stopped", "stopped",
        "moving_slow", "moving_slow"]
    codes = [2, 3, 3, 3, 0, 4, 4, 1]  # JAAD's integer codes of the same labels
    assert impute_ego_velocity(codes) == impute_ego_velocity(labels)
    assert impute_ego_velocity([float(c) for c in codes]) == impute_ego_velocity(labels)
    dep, vel = ego_context(labels, np.arange(8.0), "velocity")
    np.testing.assert_array_equal(dep, np.arange(8.0))
    np.testing.assert_array_equal(vel.sum(axis=1), 1)
    np.testing.assert_array_equal(vel.argmax(axis=1), [2, 2, 2, 0, 0, 0, 1, 1])


def test_the_default_ego_encoding_is_the_online_one():
    labels = ["moving_fast", "decelerating", "decelerating", "stopped"]
    _, default = ego_context(labels, np.arange(4.0))
    _, prev = ego_context(labels, np.arange(4.0), "previous")
    np.testing.assert_array_equal(default, prev)
    # frame 2 is nearer the later stop: only the offline reading would say "stopped" there
    np.testing.assert_array_equal(default.argmax(axis=1), [2, 2, 2, 0])


def test_ego_context_bad_input():
    with pytest.raises(ValueError, match="unknown label 'flying' in frame 1"):
        ego_context(["stopped", "flying"], [1.0, 2.0])
    with pytest.raises(ValueError, match="2 ego labels but 3 depths"):
        ego_context(["stopped", "stopped"], [1.0, 2.0, 3.0])
    _, vel = ego_context(["accelerating"] * 3, [1.0, 2.0, 3.0])
    assert not vel.any()


def test_static_context_encoding():
    traffic = {"ped_crossing": [1, 0, 1], "ped_sign": [0, 1, 0], "stop_sign": [0, 0, 1],
               "traffic_light": ["red", "n/a", 2]}
    out = static_context(traffic)
    np.testing.assert_array_equal(out, [[1, 0, 0, 1, 0, 0],
                                        [0, 1, 0, 0, 0, 0],
                                        [1, 0, 1, 0, 0, 1]])
    as_floats = {**traffic, "traffic_light": [1.0, np.nan, 2.0]}  # codes in a float column
    np.testing.assert_array_equal(static_context(as_floats), out)
    with pytest.raises(ValueError, match=r"missing field\(s\) \['stop_sign'\]"):
        static_context({k: v for k, v in traffic.items() if k != "stop_sign"})
    with pytest.raises(ValueError, match="traffic_light 'blue'"):
        static_context({**traffic, "traffic_light": ["red", "blue", "red"]})
    with pytest.raises(ValueError, match="expected 4"):
        static_context(traffic, 4)


def test_previous_imputation_reads_only_earlier_frames():
    labels = ["decelerating", "moving_fast", "decelerating", "decelerating", "decelerating",
              "stopped", "accelerating", "moving_slow"]
    prev = impute_ego_velocity(labels, "previous")
    # frame 0 has no earlier speed label; 2-4 keep moving_fast although 4 is nearer stopped
    assert prev == [None, "moving_fast", "moving_fast", "moving_fast", "moving_fast",
                    "stopped", "stopped", "moving_slow"]
    assert impute_ego_velocity(labels)[4] == "stopped"  # the nearest rule reads frame 5
    # online-valid: no prefix's labels change when later frames are relabelled
    rng = np.random.default_rng(0)
    for _ in range(50):
        seq = list(rng.choice(["stopped", "moving_slow", "moving_fast", "decelerating",
                               "accelerating"], 12))
        for k in range(1, 12):
            assert impute_ego_velocity(seq[:k], "previous") == \
                impute_ego_velocity(seq, "previous")[:k]
    with pytest.raises(ValueError, match="direction"):
        impute_ego_velocity(labels, "later")


def test_ego_context_encodings():
    labels = ["decelerating", "moving_fast", "decelerating", "stopped", 4, None]
    dep, prev = ego_context(labels, np.arange(6.0), "previous")
    np.testing.assert_array_equal(dep, np.arange(6.0))
    assert prev.shape == (6, 3)
    assert not prev[0].any()                                   # nothing before frame 0
    np.testing.assert_array_equal(prev[1:].argmax(axis=1), [2, 2, 0, 0, 0])
    _, act = ego_context(labels, np.arange(6.0), "actions")
    assert act.shape == (6, len(EGO_ACTIONS))
    expected = ["decelerating", "moving_fast", "decelerating", "stopped", "accelerating"]
    np.testing.assert_array_equal(act[:5].argmax(axis=1),
                                  [EGO_ACTIONS.index(a) for a in expected])
    assert not act[5].any()                                    # unlabelled: all zero
    np.testing.assert_array_equal(ego_actions_one_hot(labels), act)
    with pytest.raises(ValueError, match="ego_encoding must be one of"):
        ego_context(labels, np.arange(6.0), "speeds")
    with pytest.raises(ValueError, match="unknown label 'reversing' in frame 1"):
        ego_actions_one_hot(["stopped", "reversing"])


def test_track_features_ego_encodings_and_veh_columns():
    boxes = np.column_stack([np.linspace(100, 160, 30), np.full(30, 300.0),
                             np.linspace(140, 200, 30), np.full(30, 420.0)])
    ego = ["moving_fast"] + ["decelerating"] * 28 + ["stopped"]
    tabs = {enc: track_features(boxes, image_size=(1920, 1080), ego_labels=ego,
                                ego_encoding=enc) for enc in EGO_ENCODINGS}
    assert set(EGO_ACTION_COLUMNS) <= set(tabs["actions"].columns)
    assert not {c for c in EGO_ACTION_COLUMNS[1:]} & set(tabs["velocity"].columns)
    assert feature_columns("veh", tabs["actions"].columns) == EGO_ACTION_COLUMNS
    assert feature_columns("veh", tabs["previous"].columns) == EGO_COLUMNS
    # the decelerating frames nearer the final stop read it under "velocity" only
    assert tabs["velocity"]["ego_vel_stopped"].iloc[20] == 1.0
    assert tabs["previous"]["ego_vel_stopped"].iloc[:29].sum() == 0.0
    assert tabs["actions"]["ego_act_decelerating"].iloc[1:29].eq(1.0).all()
