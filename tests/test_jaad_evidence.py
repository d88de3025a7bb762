"""The net lateral speeds of pystanfldcrf.experiments.jaad.studies.evidence against their
definition."""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf.experiments.jaad.studies import evidence
from pystanfldcrf.features import Camera
from pystanfldcrf.features.motion import scaled_lateral_displacement


def test_net_speed_is_the_mean_displacement_over_the_last_frames():
    rng = np.random.default_rng(4)
    T = 40
    x = 300 + np.cumsum(rng.normal(1.0, 2.0, T))
    h = 80 + np.cumsum(rng.uniform(0.0, 1.5, T))
    boxes = np.column_stack([x, 200 - h / 2, x + h / 2.5, 200 + h / 2])
    cam = Camera(800.0, 800.0, 640.0, 360.0)
    got = evidence.net_speeds(boxes, cam, windows=(1, 5, 15))
    disp = scaled_lateral_displacement(boxes, cam).mean(axis=1)  # into frames 1 .. T-1
    for t in range(T):
        for j, w in enumerate((1, 5, 15)):
            n = min(w, t)
            want = abs(disp[t - n:t].sum()) / n if n else 0.0
            assert got[t, j] == pytest.approx(want, abs=1e-12)
    # a pedestrian standing still at any distance: no net speed
    still = np.tile([100.0, 50.0, 130.0, 150.0], (12, 1))
    assert np.allclose(evidence.net_speeds(still, cam), 0.0)
