"""Depth-line calibration and depth from box height."""

import numpy as np
import pytest

from pystanfldcrf.features import Camera, DepthLines, depth_from_height

M = (0.02, 0.05, 0.09)  # k_m, p_m, l_m
C = (250.0, -300.0, 0.07)  # k_c, p_c, l_c


def model(params, d):
    k, p, l_ = params
    return k - p * np.exp(-d * l_)


def lines_at(ds):
    return {d: (model(M, d), model(C, d)) for d in ds}


@pytest.mark.parametrize("ds", [(10, 20, 30), (8, 15, 35)])
def test_parameters_are_recovered_exactly(ds):
    dl = DepthLines.fit(lines_at(ds))
    np.testing.assert_allclose([dl.k_m, dl.p_m, dl.l_m], M, rtol=1e-8)
    np.testing.assert_allclose([dl.k_c, dl.p_c, dl.l_c], C, rtol=1e-8)


def test_depth_of_points_and_boxes():
    dl = DepthLines.fit(lines_at((10, 20, 30)))
    xs = np.array([50.0, 300.0, 600.0, 120.0])
    ds = np.array([10.0, 17.3, 26.0, 60.0])
    ys = model(M, ds) * xs + model(C, ds)
    np.testing.assert_allclose(dl.depth(xs, ys), ds, rtol=1e-9)
    assert dl.depth(float(xs[1]), float(ys[1])) == pytest.approx(17.3, rel=1e-9)
    box = [280.0, ys[1] - 120, 320.0, ys[1]]  # bottom centre (300, y)
    assert dl.box_depth(box) == pytest.approx(17.3, rel=1e-9)
    np.testing.assert_allclose(dl.box_depth(np.array([box, box])), [17.3, 17.3], rtol=1e-9)


def test_horizontal_lines_of_a_level_camera():
    dl = DepthLines.fit({10: (0.0, 400.0), 20: (0.0, 330.0), 30: (0.0, 305.0)})
    assert dl.p_m == 0.0
    assert dl.depth(123.0, 330.0) == pytest.approx(20.0)


def test_points_outside_the_range():
    dl = DepthLines.fit(lines_at((10, 20, 30)), depth_range=(5, 90))
    far_y = model(M, 500.0) * 100 + model(C, 500.0)
    near_y = model(M, 2.0) * 100 + model(C, 2.0)
    with pytest.raises(ValueError, match="outside the calibrated depth range"):
        dl.depth(100.0, far_y)
    with pytest.raises(ValueError, match="outside"):
        dl.depth(100.0, near_y)
    assert np.isnan(dl.depth(100.0, far_y, on_error="nan"))
    assert dl.depth(100.0, far_y, on_error="clip") == 90.0
    assert dl.depth(100.0, near_y, on_error="clip") == 5.0


def test_bad_calibrations():
    with pytest.raises(ValueError, match="three calibration lines"):
        DepthLines.fit({10: (0, 400), 20: (0, 330)})
    with pytest.raises(ValueError, match="c is not monotone"):
        DepthLines.fit({10: (0, 400), 20: (0, 330), 30: (0, 350)})
    with pytest.raises(ValueError, match="m is not monotone"):
        DepthLines.fit({10: (0.1, 400), 20: (0.2, 330), 30: (0.1, 300)})
    with pytest.raises(ValueError, match="linear"):
        DepthLines.fit({10: (0, 400), 20: (0, 350), 30: (0, 300)})
    with pytest.raises(ValueError, match=r"\(m, c\)"):
        DepthLines.fit({10: (0, 400), 20: (0,), 30: (0, 300)})
    with pytest.raises(ValueError, match="depth_range"):
        DepthLines.fit(lines_at((10, 20, 30)), depth_range=(40, 20))


def test_depth_from_height_of_a_projected_person():
    cam = Camera(900.0, 900.0, 640.0, 360.0)
    for z in (6.0, 12.0, 31.0):
        top = cam.project([[1.0, -0.3, z]])[0]
        feet = cam.project([[1.0, 1.4, z]])[0]
        box = [top[0] - 20, top[1], top[0] + 20, feet[1]]
        assert depth_from_height(box, cam, 1.7) == pytest.approx(z)
    with pytest.raises(ValueError, match="height"):
        depth_from_height([0, 10, 5, 10], cam)


def _pinhole_lines_and_points():
    """Lines at 10 / 40 / 80 m of a pitched, yawed pinhole camera over a flat road, and the
    pixels of ground points at known distances along the road (between, beyond and off
    the calibrated span, on the road and beside it)."""
    from pystanfldcrf.simulator import SceneCamera, road_depth_lines

    cam = SceneCamera(position=(0.0, -7.5, 7.0), yaw_deg=20.0, pitch_deg=16.0)
    lines = road_depth_lines(cam, (0.0, 7.0), (10.0, 40.0, 80.0))
    ds = np.array([12.0, 25.0, 40.0, 55.0, 70.0, 95.0, 150.0, 250.0])
    ys = np.array([-3.0, 1.0, 3.5, 6.5])
    pts = np.array([[d, y, 0.0] for d in ds for y in ys])
    uv, _ = cam.project(pts)
    return lines, uv, pts[:, 0]


def test_projective_depth_lines_are_exact_for_a_pinhole_camera():
    from pystanfldcrf.features import ProjectiveDepthLines

    lines, uv, d = _pinhole_lines_and_points()
    proj = ProjectiveDepthLines.fit(lines)
    np.testing.assert_allclose(proj.depth(uv[:, 0], uv[:, 1]), d, rtol=1e-6)
    # the lines it reproduces are the calibrated ones
    for depth, (m, c) in lines.items():
        np.testing.assert_allclose(proj.line_y(depth, [0.0, 300.0]), [c, m * 300.0 + c],
                                   atol=1e-6)
    # the paper's exponential model through the same three lines drifts between and
    # beyond them (the reason the simulated context uses the projective model)
    expo = DepthLines.fit(lines, depth_range=(5.0, 800.0))
    err = np.abs(expo.depth(uv[:, 0], uv[:, 1], on_error="nan") - d)
    assert np.nanmax(err[(d > 40) & (d < 80)]) > 2.0
    box = [uv[5, 0] - 10, uv[5, 1] - 30, uv[5, 0] + 10, uv[5, 1]]
    assert proj.box_depth(box) == pytest.approx(d[5], rel=1e-6)


def test_projective_depth_lines_outside_the_range():
    from pystanfldcrf.features import ProjectiveDepthLines

    lines, uv, d = _pinhole_lines_and_points()
    proj = ProjectiveDepthLines.fit(lines, depth_range=(5.0, 100.0))
    far = int(np.flatnonzero(d == 150.0)[0])
    with pytest.raises(ValueError, match="outside the calibrated depth range"):
        proj.depth(uv[far, 0], uv[far, 1])
    assert np.isnan(proj.depth(uv[far, 0], uv[far, 1], on_error="nan"))
    assert proj.depth(uv[far, 0], uv[far, 1], on_error="clip") == 100.0
    # above the horizon: no ground point at all
    assert np.isnan(proj.depth(190.0, 0.0, on_error="nan"))
    with pytest.raises(ValueError, match="at least three"):
        ProjectiveDepthLines.fit({10.0: lines[10.0]})
