"""Kalman smoothing and gap filling of pedestrian tracks."""

import numpy as np
import pytest

from pystanfldcrf.features import hold_gaps, interpolate_gaps, smooth_track


def true_track(n=80):
    t = np.arange(n, dtype=float)
    cx, cy = 100 + 3.0 * t, 200 + 0.5 * t
    w, h = 40 + 0.1 * t, 100 + 0.25 * t
    return np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


def test_smoothing_reduces_noise_and_fills_gaps():
    rng = np.random.default_rng(0)
    truth = true_track()
    noisy = truth + rng.normal(0, 3.0, truth.shape)
    observed = np.ones(len(truth), bool)
    observed[20:30] = False
    observed[50:53] = False
    noisy[~observed] = np.nan
    out = smooth_track(noisy, observed, gap_fill="interpolate")
    assert out.shape == truth.shape and np.isfinite(out).all()
    obs = observed.copy()
    obs[:10] = False  # filter burn-in
    raw_rmse = np.sqrt(np.mean((noisy[obs] - truth[obs]) ** 2))
    sm_rmse = np.sqrt(np.mean((out[obs] - truth[obs]) ** 2))
    assert sm_rmse < 0.6 * raw_rmse
    gaps = ~observed
    assert np.abs(out[gaps] - truth[gaps]).max() < 4.0
    # gap frames are the linear interpolation of the filtered boxes around them
    for t in (20, 25, 29):
        w = (t - 19) / (30 - 19)
        np.testing.assert_allclose(out[t], (1 - w) * out[19] + w * out[30])


def test_leading_and_trailing_gaps_hold_the_nearest_box():
    truth = true_track(20)
    observed = np.ones(20, bool)
    observed[:3] = observed[-2:] = False
    out = smooth_track(truth, observed, gap_fill="interpolate")
    np.testing.assert_allclose(out[0], out[3])
    np.testing.assert_allclose(out[-1], out[-3])


def test_smoothing_keeps_a_noise_free_constant_velocity_track():
    truth = true_track(40)
    out = smooth_track(truth)
    assert np.abs(out[15:] - truth[15:]).max() < 0.5


def test_interpolate_gaps_is_linear():
    boxes = np.array([[0, 0, 10, 10], [np.nan] * 4, [np.nan] * 4, [6, 3, 16, 13]], float)
    out = interpolate_gaps(boxes, [True, False, False, True])
    np.testing.assert_allclose(out[1], [2, 1, 12, 11])
    np.testing.assert_allclose(out[2], [4, 2, 14, 12])


def test_bad_tracks_are_rejected():
    good = true_track(10)
    with pytest.raises(ValueError, match="empty"):
        smooth_track(np.zeros((0, 4)))
    with pytest.raises(ValueError, match=r"\(T, 4\)"):
        smooth_track(np.zeros((5, 3)))
    bad = good.copy()
    bad[3, 2] = bad[3, 0] - 5
    with pytest.raises(ValueError, match="x2 <= x1 in frame 3"):
        smooth_track(bad)
    bad = good.copy()
    bad[6, 1] = np.nan
    with pytest.raises(ValueError, match="NaN.*frame 6"):
        smooth_track(bad)
    with pytest.raises(ValueError, match="observed: expected shape"):
        smooth_track(good, np.ones(4, bool))
    with pytest.raises(ValueError, match="no observed frame"):
        smooth_track(good, np.zeros(10, bool))


def gappy_track(n=60, gap=(20, 32)):
    rng = np.random.default_rng(3)
    truth = true_track(n)
    noisy = truth + rng.normal(0, 1.0, truth.shape)
    observed = np.ones(n, bool)
    observed[gap[0]:gap[1]] = False
    noisy[~observed] = np.nan
    return truth, noisy, observed


@pytest.mark.parametrize("fill", ["predict", "hold"])
def test_online_gap_fills_read_no_later_frame(fill):
    """A gap frame's box must not depend on where (or whether) the pedestrian reappears:
    moving the later observations leaves every frame up to the gap's end unchanged."""
    _, noisy, observed = gappy_track()
    base = smooth_track(noisy, observed, gap_fill=fill)
    later = noisy.copy()
    later[32:] += np.array([40.0, -15.0, 40.0, -15.0])  # the pedestrian reappears elsewhere
    moved = smooth_track(later, observed, gap_fill=fill)
    np.testing.assert_array_equal(base[:32], moved[:32])
    interp = (smooth_track(noisy, observed, gap_fill="interpolate"),
              smooth_track(later, observed, gap_fill="interpolate"))
    assert np.abs(interp[0][20:32] - interp[1][20:32]).max() > 5.0  # offline: it does


def test_gap_fills_differ_only_in_the_gap_frames():
    _, noisy, observed = gappy_track()
    fills = {f: smooth_track(noisy, observed, gap_fill=f)
             for f in ("interpolate", "predict", "hold")}
    for f in ("predict", "hold"):
        np.testing.assert_array_equal(fills[f][observed], fills["interpolate"][observed])
        assert np.abs(fills[f][~observed] - fills["interpolate"][~observed]).max() > 1.0


def test_hold_repeats_the_last_filtered_box_and_predict_extrapolates():
    truth = true_track(60)
    observed = np.ones(60, bool)
    observed[30:50] = False
    held = smooth_track(truth, observed, gap_fill="hold")
    np.testing.assert_array_equal(held[30:50], np.repeat(held[29:30], 20, axis=0))
    pred = smooth_track(truth, observed, gap_fill="predict", predict_frames=8)
    # noise-free constant velocity: the filter's prediction follows the true box ...
    assert np.abs(pred[30:38] - truth[30:38]).max() < 0.5
    # ... for predict_frames frames into the gap, then holds that box
    np.testing.assert_array_equal(pred[38:50], np.repeat(pred[37:38], 12, axis=0))
    assert np.abs(held[37] - truth[37]).max() > 10.0


def test_frames_before_the_first_observation_repeat_it_under_every_fill():
    truth = true_track(20)
    observed = np.ones(20, bool)
    observed[:4] = False
    for fill in ("interpolate", "predict", "hold"):
        out = smooth_track(truth, observed, gap_fill=fill)
        np.testing.assert_array_equal(out[:4], np.repeat(out[4:5], 4, axis=0))


def test_hold_gaps_without_smoothing():
    boxes = np.array([[0, 0, 10, 10], [np.nan] * 4, [6, 3, 16, 13], [np.nan] * 4], float)
    out = hold_gaps(boxes, [True, False, True, False])
    np.testing.assert_array_equal(out[1], boxes[0])
    np.testing.assert_array_equal(out[3], boxes[2])
    lead = hold_gaps(boxes[[1, 2]], [False, True])
    np.testing.assert_array_equal(lead[0], boxes[2])


def test_the_default_gap_fill_is_the_online_prediction():
    _, noisy, observed = gappy_track()
    np.testing.assert_array_equal(smooth_track(noisy, observed),
                                  smooth_track(noisy, observed, gap_fill="predict"))


def test_bad_gap_fill_is_rejected():
    with pytest.raises(ValueError, match="gap_fill must be one of"):
        smooth_track(true_track(10), gap_fill="spline")
    with pytest.raises(ValueError, match="predict_frames"):
        smooth_track(true_track(10), gap_fill="predict", predict_frames=-1)
