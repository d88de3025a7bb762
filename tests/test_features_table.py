"""track_features: the per-frame table and the named feature sets."""

import logging

import numpy as np
import pytest

from pystanfldcrf.features import (
    FEATURE_SETS,
    MOTION_COLUMNS,
    Camera,
    DepthLines,
    feature_columns,
    motion_features,
    smooth_track,
    track_features,
)

CAM = Camera(500.0, 500.0, 160.0, 120.0)
T = 20
# a level camera 1.4 m high: the ground at depth d is the row cy + f * 1.4 / d
LINES = DepthLines.fit({d: (0.0, 120.0 + 500 * 1.4 / d) for d in (10, 20, 30)})


def ped_boxes(z=14.0):
    t = np.arange(T, dtype=float)
    x = -1.0 + 0.05 * t  # walking right at 1.5 m/s (30 fps)
    top = CAM.project(np.column_stack([x, np.full(T, -0.3), np.full(T, z)]))
    feet = CAM.project(np.column_stack([x, np.full(T, 1.4), np.full(T, z)]))
    half = 0.25 * 500 / z
    return np.column_stack([top[:, 0] - half, top[:, 1], top[:, 0] + half, feet[:, 1]])


def test_motion_only_needs_just_boxes(caplog):
    boxes = ped_boxes()
    # the handler on the module's own logger: another test in the same worker (the suite
    # runs in parallel, files in any order) may have stopped "pystanfldcrf" propagating
    module_logger = logging.getLogger(track_features.__module__)
    module_logger.addHandler(caplog.handler)
    try:
        with caplog.at_level(logging.WARNING, logger=track_features.__module__):
            table = track_features(boxes)
    finally:
        module_logger.removeHandler(caplog.handler)
    assert "assuming a 1920x1080" in caplog.text
    assert list(table.columns[:6]) == ["frame", "observed", "x1", "y1", "x2", "y2"]
    assert feature_columns("mtn", table.columns) == MOTION_COLUMNS
    with pytest.raises(ValueError, match="no vehicle context"):
        feature_columns("mtn+veh", table.columns)
    with pytest.raises(ValueError, match="lacks spa columns"):
        feature_columns("mtn+spa", table.columns)
    with pytest.raises(ValueError, match="unknown group 'xyz'"):
        feature_columns("mtn+xyz", table.columns)


def test_motion_columns_are_the_smoothed_track_features():
    boxes = ped_boxes()
    table = track_features(boxes, camera=CAM, method="pinhole")
    expected = motion_features(smooth_track(boxes), CAM, method="pinhole")
    np.testing.assert_allclose(table[MOTION_COLUMNS].to_numpy(), expected)
    # the pedestrian walks 0.05 m per frame at 14 m: 500 * 0.05 / 14 px
    assert table["mtn_a0_4"].iloc[-1] == pytest.approx(500 * 0.05 / 14, rel=0.05)


def test_simulator_style_inputs_give_ntu_context():
    # depths at the calibrated 10, 20 and 30 m (the exponential model is exact there)
    boxes = ped_boxes(10.0)
    road = np.zeros((240, 320), bool)
    road[150:, :] = True  # feet row of a 10 m pedestrian is 190
    car_l = CAM.project([[-6.0, 1.4, 20.0]])[0]  # ground contact of a car at 20 m, left
    car_r = CAM.project([[5.0, 1.4, 30.0]])[0]  # at 30 m, right
    vehicles = [np.array([[car_l[0] - 30, car_l[1] - 25, car_l[0] + 30, car_l[1]],
                          [car_r[0] - 30, car_r[1] - 35, car_r[0] + 30, car_r[1]]])] * T
    flows = [np.array([2.5, 0.5])] * T
    table = track_features(boxes, camera=CAM, image_size=(320, 240), road_masks=road,
                           vehicles=vehicles, vehicle_flows=flows, depth_lines=LINES)
    cols = feature_columns("mtn+spa+veh", table.columns)
    assert cols == FEATURE_SETS["mtn+spa"] + ["ncl", "ncr", "nclf", "ncrf"]
    np.testing.assert_allclose(table["ncl"], 10.0, atol=0.05)
    np.testing.assert_allclose(table["ncr"], 20.0, atol=0.05)
    np.testing.assert_array_equal(table["nclf"], 2.5)
    np.testing.assert_array_equal(table["ncrf"], 0.5)
    assert (table[["spa_below", "spa_left", "spa_right"]] == 1).all().all()
    with pytest.raises(ValueError, match="does not match the image size"):
        track_features(boxes, camera=CAM, image_size=(320, 240), road_masks=road[:200])
    with pytest.raises(ValueError, match="vehicle_flows or frames"):
        track_features(boxes, camera=CAM, vehicles=vehicles)
    with pytest.raises(ValueError, match=r"vehicles: expected one entry per frame \(20\)"):
        track_features(boxes, camera=CAM, vehicles=vehicles[:3], vehicle_flows=flows)


def test_vehicle_speeds_from_rendered_frames():
    rng = np.random.default_rng(5)
    bg = rng.integers(0, 256, (240, 320)).astype(np.uint8)
    import cv2

    bg = cv2.GaussianBlur(bg, (5, 5), 1.0)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (40, 70)).astype(np.uint8), (5, 5), 1.0)
    n = 6
    frames, vehicles = [], []
    for t in range(n):
        img = bg.copy()
        x = 200 + 2 * t
        img[140:180, x:x + 70] = tex
        frames.append(img)
        vehicles.append(np.array([[x + 5, 145, x + 65, 175]]))
    boxes = ped_boxes()[:n]
    table = track_features(boxes, camera=CAM, vehicles=vehicles, frames=frames,
                           depth_lines=LINES)
    np.testing.assert_allclose(table["ncrf"][1:], 2.0, rtol=0.15)
    assert table["ncrf"][0] == 0.0  # frame 0 has no earlier frame: no motion measured yet
    np.testing.assert_array_equal(table["ncl"], -1.0)
    np.testing.assert_array_equal(table["nclf"], 0.0)
    # online: frame t's context does not change when the later frames do
    later = [f if t < 3 else np.roll(f, 7, axis=1) for t, f in enumerate(frames)]
    other = track_features(boxes, camera=CAM, vehicles=vehicles, frames=later,
                           depth_lines=LINES)
    np.testing.assert_array_equal(other["ncrf"][:3], table["ncrf"][:3])
    assert not np.allclose(other["ncrf"][3:], table["ncrf"][3:])


def test_jaad_style_inputs_give_ego_and_static_context():
    boxes = ped_boxes()
    observed = np.ones(T, bool)
    observed[5:8] = False
    boxes[5:8] = np.nan
    ego = ["moving_fast"] * 6 + ["decelerating"] * 6 + ["stopped"] * 8
    traffic = {"ped_crossing": [1] * T, "ped_sign": [0] * T, "stop_sign": [0] * T,
               "traffic_light": ["n/a"] * 10 + ["green"] * 10}
    cam = Camera.from_fov(320, 240, 60)
    table = track_features(boxes, observed, camera=cam, ego_labels=ego, traffic=traffic,
                           frame_ids=np.arange(100, 100 + T))
    assert table["frame"].tolist() == list(range(100, 120))
    assert table["observed"].tolist() == observed.tolist()
    cols = feature_columns("mtn+veh+sta", table.columns)
    assert cols == MOTION_COLUMNS + ["ego_dep", "ego_vel_stopped", "ego_vel_moving_slow",
                                     "ego_vel_moving_fast", "ped_crossing", "ped_sign",
                                     "stop_sign", "tl_red", "tl_yellow", "tl_green"]
    assert table[cols].notna().all().all()
    # depth from box height with the assumed camera: fy * 1.7 / h
    h = table["y2"] - table["y1"]
    np.testing.assert_allclose(table["ego_dep"], cam.fy * 1.7 / h)
    # the default reads the last speed label at or before each frame (online) ...
    assert table["ego_vel_moving_fast"].iloc[:12].all() and table["ego_vel_stopped"].iloc[12:].all()
    # ... the offline "velocity" the nearest one, which for frames 9-11 is the later stop
    nearest = track_features(boxes, observed, camera=cam, ego_labels=ego,
                             ego_encoding="velocity")
    assert nearest["ego_vel_moving_fast"].iloc[:9].all()
    assert nearest["ego_vel_stopped"].iloc[9:].all()
    assert table["tl_green"].tolist() == [0] * 10 + [1] * 10
    with pytest.raises(ValueError, match="ego_labels"):
        track_features(boxes, observed, ego_labels=ego[:-1])


def test_feature_set_names():
    for name in ("mtn", "mtn+spa", "mtn+veh", "mtn+spa+veh", "mtn+veh+sta"):
        assert name in FEATURE_SETS
        assert FEATURE_SETS[name][:27] == MOTION_COLUMNS
    assert "ncl" in FEATURE_SETS["mtn+veh"] and "ego_dep" in FEATURE_SETS["mtn+veh"]
    assert "spa_below" not in FEATURE_SETS["mtn+veh"]


def test_vehicle_array_with_invisible_rows():
    boxes = ped_boxes(10.0)
    car_l = CAM.project([[-6.0, 1.4, 20.0]])[0]
    veh = np.full((T, 2, 4), np.nan)
    veh[:, 0] = [car_l[0] - 30, car_l[1] - 25, car_l[0] + 30, car_l[1]]
    veh[10:, 1] = [250, 150, 300, 191]  # a second vehicle appears on the right at frame 10
    flows = np.tile([1.0, 7.0], (T, 1))
    table = track_features(boxes, camera=CAM, vehicles=veh, vehicle_flows=flows,
                           depth_lines=LINES)
    np.testing.assert_allclose(table["ncl"], 10.0, atol=0.05)
    assert (table["ncr"].iloc[:10] == -1).all() and (table["ncrf"].iloc[:10] == 0).all()
    assert (table["ncr"].iloc[10:] >= 0).all() and (table["ncrf"].iloc[10:] == 7.0).all()
    veh[3, 0, 1] = np.nan  # a partly NaN box is an error, not an invisible vehicle
    with pytest.raises(ValueError, match=r"vehicles\[3\]"):
        track_features(boxes, camera=CAM, vehicles=veh, vehicle_flows=flows, depth_lines=LINES)


def test_unsmoothed_gaps_per_frame_mask_array_and_nan_depths():
    boxes = ped_boxes(10.0)
    observed = np.ones(T, bool)
    observed[4:6] = False
    boxes[4:6] = np.nan
    masks = np.zeros((T, 240, 320), bool)
    masks[10:, 150:, :] = True
    table = track_features(boxes, observed, camera=CAM, smooth=False, road_masks=masks,
                           gap_fill="interpolate")
    np.testing.assert_allclose(table.loc[4, ["x1", "y1", "x2", "y2"]].to_numpy(float),
                               (2 * boxes[3] + boxes[6]) / 3)
    held = track_features(boxes, observed, camera=CAM, smooth=False)  # default: online
    np.testing.assert_array_equal(held.loc[[4, 5], ["x1", "y1", "x2", "y2"]].to_numpy(float),
                                  boxes[[3, 3]])
    assert table["spa_below"].tolist() == [0] * 10 + [1] * 10
    far = ped_boxes(10.0)
    far[:, 3] = 121.0  # feet just under the horizon: beyond the calibrated range
    car = np.array([[0.0, 150.0, 40.0, 190.0]])
    table = track_features(far, camera=CAM, vehicles=[car] * T, vehicle_flows=[[1.0]] * T,
                           ego_labels=["stopped"] * T, depth_lines=LINES,
                           depth_on_error="nan")
    assert table["ego_dep"].isna().all() and table["ncl"].isna().all()
    with pytest.raises(ValueError, match="outside the calibrated depth range"):
        track_features(far, camera=CAM, ego_labels=["stopped"] * T, depth_lines=LINES,
                       depth_on_error="raise")
    clipped = track_features(far, camera=CAM, ego_labels=["stopped"] * T, depth_lines=LINES)
    np.testing.assert_array_equal(clipped["ego_dep"], LINES.depth_range[1])


@pytest.mark.parametrize("fill", ["predict", "hold"])
def test_online_gap_fill_keeps_every_feature_causal(fill):
    """Under an online gap fill no column of frame t reads a frame after t: moving the
    pedestrian after an occlusion leaves the motion and ego columns of every frame up to
    the gap's end as they were; the offline "interpolate" fill changes them."""
    boxes = ped_boxes(10.0)
    observed = np.ones(T, bool)
    observed[8:14] = False
    boxes[8:14] = np.nan
    later = boxes.copy()
    later[14:] += np.array([30.0, 10.0, 30.0, 10.0])
    cols = MOTION_COLUMNS + ["ego_dep"]
    kw = dict(camera=CAM, ego_labels=["moving_slow"] * T)
    for smooth in (True, False) if fill == "hold" else (True,):
        a, b = (track_features(x, observed, gap_fill=fill, smooth=smooth, **kw)[cols]
                for x in (boxes, later))
        np.testing.assert_array_equal(a.iloc[:14].to_numpy(), b.iloc[:14].to_numpy())
    a, b = (track_features(x, observed, gap_fill="interpolate", **kw)[cols]
            for x in (boxes, later))
    assert not np.allclose(a.iloc[8:14].to_numpy(), b.iloc[8:14].to_numpy())


def test_gap_fill_errors_name_the_option():
    with pytest.raises(ValueError, match="gap_fill must be one of"):
        track_features(ped_boxes(), camera=CAM, gap_fill="nearest")
    with pytest.raises(ValueError, match="needs smooth=True"):
        track_features(ped_boxes(), camera=CAM, gap_fill="predict", smooth=False)
