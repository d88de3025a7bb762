"""The scene simulator: reproducibility, event instants, camera, behaviour rule, rendering."""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf.features import DepthLines, flow_speed
from pystanfldcrf.simulator import (
    KINDS,
    NTU_CAMERAS,
    GapAcceptance,
    RoadLayout,
    SceneCamera,
    SimulationConfig,
    Traffic,
    Vehicle,
    crossing_margin,
    simulate_dataset,
    simulate_scene,
)


@pytest.fixture(scope="module")
def scenes():
    return {kind: [simulate_scene(kind, seed) for seed in range(6)] for kind in KINDS}


def test_same_seed_same_scene_and_different_seed_different_scene():
    a = simulate_scene("stopping", 11, render=True)
    b = simulate_scene("stopping", 11, render=True)
    c = simulate_scene("stopping", 12, render=True)
    np.testing.assert_array_equal(a.ped_boxes, b.ped_boxes)
    np.testing.assert_array_equal(a.vehicle_boxes, b.vehicle_boxes)
    np.testing.assert_array_equal(a.frames, b.frames)
    assert a.event_frame == b.event_frame and a.n_frames == b.n_frames
    assert a.n_frames != c.n_frames or not np.allclose(a.ped_boxes, c.ped_boxes,
                                                        equal_nan=True)


def test_dataset_scene_is_the_scene_of_its_seed():
    data = simulate_dataset({"crossing": 2, "stopping": 1}, seed=5)
    assert [s.kind for s in data] == ["crossing", "crossing", "stopping"]
    again = simulate_scene("crossing", 5 * 100003 + 1)
    np.testing.assert_array_equal(data[1].ped_boxes, again.ped_boxes)


def test_crossing_event_is_stepping_onto_the_road(scenes):
    for s in scenes["crossing"]:
        y = s.truth.ped_xy[:, 1]
        k = s.event_frame
        assert y[k] >= 0.0 > y[k - 1]
        assert np.all(s.truth.ped_speed > 0.5)  # walks throughout
        assert s.truth.decision_frame < k
        assert k / s.fps >= 2.0  # at least 2 s before the event (the widest window)
        assert (s.n_frames - 1 - k) / s.fps >= 1.0  # and 1 s after it


def test_stopping_event_is_the_first_frame_at_rest(scenes):
    for s in scenes["stopping"]:
        v, y, k = s.truth.ped_speed, s.truth.ped_xy[:, 1], s.event_frame
        assert np.all(v[k:] == 0.0) and v[k - 1] > 0.0
        assert np.all(y < 0.0)  # never steps onto the road
        np.testing.assert_allclose(y[k:], y[k])
        d = s.truth.decision_frame
        assert d < k and v[d] > 0.8 * s.truth.walk_speed  # decided while still walking
        assert s.truth.margin is not None
        assert k / s.fps >= 2.0 and (s.n_frames - 1 - k) / s.fps >= 1.0


def test_starting_and_standing_events(scenes):
    for s in scenes["starting"]:
        v, k = s.truth.ped_speed, s.event_frame
        assert np.all(v[:k] == 0.0) and v[k] > 0.0
        assert s.truth.decision_frame < k
    for s in scenes["standing"]:
        assert np.all(s.truth.ped_speed == 0.0)
        assert 0 < s.event_frame < s.n_frames - 1


def test_boxes_lie_inside_the_image(scenes):
    for group in scenes.values():
        for s in group:
            w, h = s.camera.width, s.camera.height
            b = s.ped_boxes[s.ped_observed]
            assert not np.isnan(b).any() and np.isnan(s.ped_boxes[~s.ped_observed]).all()
            assert np.all((b[:, 0] >= 0) & (b[:, 2] <= w) & (b[:, 1] >= 0) & (b[:, 3] <= h))
            assert np.all((b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1]))
            vb = s.vehicle_boxes[~np.isnan(s.vehicle_boxes[..., 0])]
            assert np.all((vb[:, 0] >= 0) & (vb[:, 2] <= w) & (vb[:, 1] >= 0) & (vb[:, 3] <= h))
            # the pedestrian's true feet project inside the image, unclipped
            feet = np.column_stack([s.truth.ped_xy, np.zeros(s.n_frames)])
            uv, z = s.camera.project(feet)
            assert np.all(z > 0) and np.all((uv >= 0) & (uv < [w, h]))


def test_detections_follow_the_true_projection(scenes):
    s = scenes["crossing"][0]
    feet = np.column_stack([s.truth.ped_xy, np.zeros(s.n_frames)])
    uv, _ = s.camera.project(feet)
    obs = s.ped_observed
    bottom_centre = np.column_stack([(s.ped_boxes[obs, 0] + s.ped_boxes[obs, 2]) / 2,
                                     s.ped_boxes[obs, 3]])
    height = s.ped_boxes[obs, 3] - s.ped_boxes[obs, 1]
    err = np.linalg.norm(bottom_centre - uv[obs], axis=1)
    assert np.median(err / height) < 0.15


def test_camera_projection_round_trip_and_principal_point():
    cam = SceneCamera()
    centre = np.asarray(cam.position) + 10.0 * cam.rotation()[2]
    uv, z = cam.project(centre)
    np.testing.assert_allclose(uv, [cam.cx, cam.cy], atol=1e-9)
    np.testing.assert_allclose(z, 10.0)
    for u, v in [(10.0, 250.0), (300.0, 120.0)]:
        g = cam.ground_point(u, v)
        assert abs(g[2]) < 1e-9
        np.testing.assert_allclose(cam.project(g)[0], [u, v], atol=1e-6)
    with pytest.raises(ValueError, match="ground"):
        cam.ground_point(cam.cx, 0.0)  # above the horizon


def test_road_mask_and_depth_lines_match_the_world():
    s = simulate_scene("crossing", 3)
    cam, layout = s.camera, RoadLayout()
    road_pt = cam.project(np.array([layout.crossing_x + 5, layout.lane_width, 0.0]))[0]
    side_pt = cam.project(np.array([layout.crossing_x, -3.0, 0.0]))[0]
    assert s.road_mask[int(road_pt[1]), int(road_pt[0])]
    assert not s.road_mask[int(side_pt[1]), int(side_pt[0])]
    lines = DepthLines.fit(s.depth_lines)
    x0 = cam.position[0]
    # the calibration lines are where the simulated camera sees the ground at those distances
    for d in SimulationConfig().depth_line_distances:
        for y in (0.5, 3.5, 6.5):
            uv = cam.project(np.array([x0 + d, y, 0.0]))[0]
            assert lines.depth(*uv) == pytest.approx(d, abs=1e-6)
    # in between, the paper's exponential model is an approximation (within 15%)
    for d in (15.0, 20.0, 30.0, 50.0, 70.0):
        uv = cam.project(np.array([x0 + d, 2.0, 0.0]))[0]
        assert lines.depth(*uv) == pytest.approx(d, rel=0.15)
    # and it locates the pedestrian's feet on the sidewalk too
    feet = np.column_stack([s.truth.ped_xy, np.zeros(s.n_frames)])
    uv, _ = cam.project(feet)
    est = np.array([lines.depth(u, v) for u, v in uv])
    assert np.max(np.abs(est - (s.truth.ped_xy[:, 0] - x0))) < 0.2 * (RoadLayout().crossing_x
                                                                      - x0)


def _one_vehicle(lane: int, distance: float, speed: float) -> Traffic:
    """A vehicle ``distance`` metres before the crossing line at t = 0."""
    return Traffic([Vehicle(lane=lane, speed=speed, arrival=distance / speed)])


def test_margin_is_small_for_near_fast_vehicles_and_ignores_passed_ones():
    layout = RoadLayout()
    # kerb at t = 2 s, walking 1.4 m/s: in lane 0 from 2.0 s to 2 + 3.5 / 1.4 = 4.5 s.
    # A 4.5 m vehicle 40 m away at 14 m/s covers the crossing line (+0.5 m margin) from
    # 40/14 - 2.75/14 = 2.661 s: margin 2.661 - 4.5 = -1.839 s.
    near_fast = crossing_margin(_one_vehicle(0, 40.0, 14.0), layout, 0.0, 2.0, 1.4)
    assert near_fast == pytest.approx(40 / 14 - 2.75 / 14 - 4.5)
    far_slow = crossing_margin(_one_vehicle(0, 80.0, 7.0), layout, 0.0, 2.0, 1.4)
    assert far_slow == pytest.approx(80 / 7 - 2.75 / 7 - 4.5)
    # gone (25/14 + 2.75/14 = 1.98 s) before the pedestrian enters its lane at 2 s
    assert crossing_margin(_one_vehicle(0, 25.0, 14.0), layout, 0.0, 2.0, 1.4) == np.inf
    # the far lane is entered at 2 + 3.5 / 1.4 and left at 2 + 7 / 1.4
    far_lane = crossing_margin(_one_vehicle(1, 70.0, 10.0), layout, 0.0, 2.0, 1.4)
    assert far_lane == pytest.approx(7.0 - 2.75 / 10 - 7.0)


def test_stopping_is_more_likely_when_a_vehicle_is_near_and_fast():
    rule = GapAcceptance()
    layout = RoadLayout()
    rng = np.random.default_rng(0)

    def stop_rate(distance: float, speed: float, n: int = 2000) -> float:
        traffic = _one_vehicle(0, distance, speed)
        margin = crossing_margin(traffic, layout, 0.0, 2.0, 1.4)
        stops = [not rule.decide(margin, rule.draw_critical_gap(rng), rng) for _ in range(n)]
        return float(np.mean(stops))

    near_fast, near_slow, far_fast, far_slow = (stop_rate(40, 14), stop_rate(40, 6),
                                                stop_rate(90, 14), stop_rate(90, 6))
    assert near_fast > 0.9 and far_slow < 0.1
    assert near_fast > near_slow and near_fast > far_fast
    assert rule.accept_probability(-1.0) < rule.accept_probability(1.5) < \
        rule.accept_probability(4.0)


def test_scene_population_stops_more_in_front_of_near_fast_traffic():
    """Over simulated walking pedestrians, the type follows the traffic at the decision."""
    kinds, margins = [], []
    for seed in range(25):
        for kind in ("crossing", "stopping"):
            s = simulate_scene(kind, seed)
            kinds.append(kind)
            margins.append(s.truth.margin)
    margins = np.array(margins)
    stopped = np.array([k == "stopping" for k in kinds])
    assert np.median(margins[stopped]) < np.median(margins[~stopped])


def test_rendered_frames_show_moving_textured_vehicles():
    s = simulate_scene("stopping", 4, render=True)
    assert s.frames.shape == (s.n_frames, s.camera.height, s.camera.width)
    assert s.frames.dtype == np.uint8
    found = 0
    for k in range(1, s.n_frames):
        if found >= 3:
            break
        for j in range(s.vehicle_boxes.shape[1]):
            b, b0 = s.vehicle_boxes[k, j], s.vehicle_boxes[k - 1, j]
            if np.isnan(b[0]) or np.isnan(b0[0]) or b[2] - b[0] < 25 or b[0] < 5 or \
                    b[2] > s.camera.width - 5:
                continue
            moved = abs((b[0] + b[2]) / 2 - (b0[0] + b0[2]) / 2)
            speed = flow_speed(s.frames[k - 1], s.frames[k], b)
            if moved > 2.0:
                assert speed > 0.4 * moved
                found += 1
    assert found, "no large moving vehicle in the test scene"
    # the static sidewalk in the bottom-right corner (no object passes there) has no flow
    w, h = s.camera.width, s.camera.height
    corner = [w - 45, h - 30, w - 5, h - 5]
    assert not s.road_mask[corner[1]:corner[3], corner[0]:corner[2]].any()
    assert flow_speed(s.frames[0], s.frames[1], corner) < 0.3


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="kind"):
        simulate_scene("jumping", 0)
    with pytest.raises(ValueError, match="counts"):
        simulate_dataset({"crossing": -1})
    with pytest.raises(ValueError, match="hfov"):
        SceneCamera(hfov_deg=0.0)
    with pytest.raises(RuntimeError, match="too rare"):
        simulate_scene("crossing", 0, SimulationConfig(max_attempts=1,
                                                       rule=GapAcceptance(critical_gap_mean=99)))


def test_detection_gaps_come_from_occlusion_by_nearer_vehicles():
    """With random misses switched off, a pedestrian is unobserved only when a nearer
    vehicle's box covers it. The default cameras (on the pedestrians' side) never look
    across the road at them, so occlusions need a camera on the far side of the road."""
    assert not any((~v.ped_observed).any()
                   for seed in range(5)
                   for v in simulate_scene("stopping", seed, SimulationConfig(miss_rate=0.0))
                   .views)
    cam = SceneCamera(position=(0.0, 14.0, 7.0), yaw_deg=-38.0, pitch_deg=15.0)
    cfg = SimulationConfig(miss_rate=0.0, cameras=(cam,))
    occluded = 0
    for seed in range(12):
        s = simulate_scene("stopping", seed, cfg)
        for k in np.flatnonzero(~s.ped_observed):
            # the pedestrian's true axis (feet to head) in the image
            (fx, fy), (hx, hy) = cam.project(np.array([[*s.truth.ped_xy[k], 0.0],
                                                       [*s.truth.ped_xy[k], 1.6]]))[0]
            vb = s.vehicles_at(k)
            covers = (vb[:, 0] - 3 <= max(fx, hx)) & (vb[:, 2] + 3 >= min(fx, hx)) & \
                (vb[:, 1] - 3 <= max(fy, hy)) & (vb[:, 3] + 3 >= min(fy, hy))
            assert covers.any(), (seed, k)
            occluded += 1
    assert occluded > 0


def test_two_cameras_see_the_pedestrian_and_each_lanes_approaching_traffic_early():
    """Camera A (looking towards +x) sees far-lane vehicles approaching from +x, camera B
    (looking towards -x) near-lane vehicles approaching from -x, both 60 m before the
    crossing; both see the pedestrian throughout."""
    layout = RoadLayout()
    a, b = NTU_CAMERAS
    far = np.array([layout.crossing_x + 60.0, layout.lane_centre(1), 0.75])
    near = np.array([layout.crossing_x - 60.0, layout.lane_centre(0), 0.75])

    def in_image(cam, p):
        uv, z = cam.project(p)
        return z > 0 and 0 <= uv[0] < cam.width and 0 <= uv[1] < cam.height

    assert in_image(a, far) and not in_image(a, near)
    assert in_image(b, near) and not in_image(b, far)
    s = simulate_scene("crossing", 2)
    assert len(s.views) == 2
    for view in s.views:
        assert view.ped_observed.mean() > 0.9
        assert np.isfinite(view.ped_boxes[view.ped_observed]).all()


def test_second_camera_depth_lines_run_the_other_way():
    s = simulate_scene("stopping", 0)
    cam = s.views[1].camera
    lines = DepthLines.fit(s.views[1].depth_lines)
    for d in SimulationConfig().depth_line_distances:
        uv = cam.project(np.array([cam.position[0] - d, 2.0, 0.0]))[0]
        assert lines.depth(*uv) == pytest.approx(d, abs=1e-6)


def test_sequences_have_the_papers_ntu_length():
    """The paper's NTU set: 9,276 frames for 70 sequences, about 132 per sequence."""
    n = [simulate_scene(k, i).n_frames for k in ("crossing", "stopping") for i in range(10)]
    assert 120 <= np.mean(n) <= 145
