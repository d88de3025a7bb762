"""The simulated set's kerb, perceived-margin and cell features, and the round's FLDCRF
variants (pystanfldcrf.experiments.ntu_sim.kerb, .experiment)."""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf.evaluation.protocol import FitResult
from pystanfldcrf.experiments.ntu_sim.context import CameraOffsets
from pystanfldcrf.experiments.ntu_sim.experiment import (
    PriorCorrectedFamily,
    pedestrian_traffic_split,
)
from pystanfldcrf.experiments.ntu_sim.kerb import (
    MAX_TIME,
    interaction_basis,
    kerb_features,
    kerb_geometry,
    margin_features,
)
from pystanfldcrf.features.context import BASIS_COLUMNS, KERB_COLUMNS
from pystanfldcrf.simulator import SimulationConfig
from pystanfldcrf.simulator.render import road_mask

SIM = SimulationConfig()
CAM = SIM.cameras[0]
MASK = road_mask(CAM, SIM.layout)


def _walking_boxes(y0: float, speed: float, n: int, fps: float = 15.0, x: float = 20.0):
    """Boxes of a pedestrian walking towards the kerb (y = 0) along +y: the foot point is
    the ground point projected by the camera, the box 1.7 m tall."""
    boxes = []
    for k in range(n):
        y = y0 + speed * k / fps
        (u, v), _ = CAM.project(np.array([x, y, 0.0]))
        (_, v_top), _ = CAM.project(np.array([x, y, 1.7]))
        h = v - v_top
        boxes.append([u - 0.2 * h, v_top, u + 0.2 * h, v])
    return np.array(boxes)


def test_kerb_geometry_finds_the_near_kerb_and_the_road_width_from_the_mask():
    a, b, width = kerb_geometry(CAM, MASK)
    # the simulated road: near kerb y = 0, width 2 lanes of 3.5 m
    assert abs(a) < 0.1 and abs(b) < 0.01
    assert width == pytest.approx(SIM.layout.road_width, abs=0.5)
    with pytest.raises(ValueError, match="road_mask"):
        kerb_geometry(CAM, np.zeros_like(MASK))


def test_kerb_features_measure_distance_speed_and_time_to_the_kerb():
    boxes = _walking_boxes(-6.0, 1.2, 60)
    f = kerb_features(boxes, CAM, MASK, 15.0)
    assert list(f.columns) == KERB_COLUMNS
    true_d = 6.0 - 1.2 * np.arange(60) / 15.0
    assert np.allclose(f["dk"], true_d, atol=0.15)
    assert np.allclose(f["vk"].iloc[10:], 1.2, atol=0.05)
    assert f["vk"].iloc[0] == 0.0  # no speed before there are enough frames
    # walking speed so far = the measured 1.2 m/s, so ttk = distance / 1.2
    assert np.allclose(f["ttk"].iloc[10:], true_d[10:] / 1.2, atol=0.2)


def test_kerb_features_read_no_later_frame():
    boxes = _walking_boxes(-6.0, 1.2, 60)
    changed = boxes.copy()
    changed[40:] = _walking_boxes(-2.0, 0.1, 20)  # the future differs
    a = kerb_features(boxes, CAM, MASK, 15.0)
    b = kerb_features(changed, CAM, MASK, 15.0)
    assert np.array_equal(a.iloc[:40].to_numpy(), b.iloc[:40].to_numpy())
    assert not np.array_equal(a.iloc[40:].to_numpy(), b.iloc[40:].to_numpy())


def _camera(offsets, velocities):
    return CameraOffsets(view=None, offsets=[np.asarray(o, float) for o in offsets],
                         boxes=[np.zeros((len(o), 4)) for o in offsets],
                         ped=np.zeros((len(offsets), 4)),
                         velocity=[np.asarray(v, float) for v in velocities])


def test_perceived_margin_is_arrival_minus_leaving_the_lane_and_skips_gone_vehicles():
    # frame 0: a vehicle 20 m to the left approaching at 10 m/s (tau = 2 s); one 5 m to the
    # right approaching at 10 m/s (tau = 0.5 s: gone before the pedestrian enters the far
    # lane); frame 1: nothing approaching (a vehicle on the left moving away)
    cam = _camera([[-20.0, 5.0], [-8.0]], [[10.0, -10.0], [-10.0]])
    ttk, v_walk, w = np.array([1.0, 1.0]), np.array([1.25, 1.25]), 3.5
    m = margin_features([cam], ttk, v_walk, w)
    leave_near = 1.0 + w / 1.25
    assert m[0, 0] == pytest.approx(2.0 - leave_near)
    assert m[0, 1] == MAX_TIME and m[0, 2] == pytest.approx(2.0 - leave_near)
    assert np.all(m[1] == MAX_TIME)
    # the same right-hand vehicle further away counts against the far lane
    cam2 = _camera([[60.0]], [[-10.0]])
    m2 = margin_features([cam2], ttk[:1], v_walk[:1], w)
    assert m2[0, 1] == pytest.approx(6.0 - (1.0 + 2 * w / 1.25))


def test_interaction_basis_is_one_hot_in_the_margin_and_time_to_kerb_cell():
    mg = np.array([-3.0, 0.5, 2.5, 9.0])
    ttk = np.array([0.2, 1.5, 2.5, 8.0])
    b = interaction_basis(mg, ttk)
    assert b.shape == (4, len(BASIS_COLUMNS))
    assert np.all(b.sum(axis=1) == 1.0)
    hot = [BASIS_COLUMNS[i] for i in np.argmax(b, axis=1)]
    assert hot == ["mg0_tk0", "mg1_tk1", "mg3_tk2", "mg4_tk3"]


def test_prior_correction_divides_by_the_training_frame_shares():
    class Fixed:
        name = "fixed"

        def settings(self, quick):
            return [{}]

        def fit_predict(self, setting, X_train, y_train, X_eval, seed):
            p = np.array([[0.7, 0.3], [0.9, 0.1]])
            return FitResult({"final": [p]}, 1.0, 0.0, [0, 1], {})

    y = [np.array([0, 0, 0, 1])]  # 75 % class 0, 25 % class 1
    r = PriorCorrectedFamily(Fixed()).fit_predict({}, None, y, None, 0)
    q = r.proba["final"][0]
    expect = np.array([[0.7 / 0.75, 0.3 / 0.25], [0.9 / 0.75, 0.1 / 0.25]])
    expect /= expect.sum(axis=1, keepdims=True)
    assert np.allclose(q, expect)
    assert q[0].argmax() == 1 and q[1].argmax() == 0  # the first frame's decision flips


def test_per_layer_split_puts_the_pedestrian_and_the_traffic_on_their_own_layers():
    from pystanfldcrf.features import feature_columns

    cols = feature_columns("mtn+spa+vta+krb+mrg", _all_columns())
    ped, traffic = pedestrian_traffic_split("mtn+spa+vta+krb+mrg", cols)
    assert sorted(ped + traffic) == list(range(len(cols)))
    assert {cols[i] for i in ped} >= set(KERB_COLUMNS)
    assert {"tal", "tar", "mg"} <= {cols[i] for i in traffic}
    with pytest.raises(ValueError, match="per-layer"):
        pedestrian_traffic_split("mtn+spa", feature_columns("mtn+spa", _all_columns()))


def _all_columns():
    from pystanfldcrf.features.table import FEATURE_GROUPS

    return [c for g in ("mtn", "spa", "vta", "krb", "mrg", "int") for c in FEATURE_GROUPS[g]]
