"""Track pre-processing: constant-velocity Kalman filtering and gap filling.

The filter (OpenCV's :class:`cv2.KalmanFilter`) runs forward in time (causal, so it can be
used online) over the state [cx, cy, w, h, vcx, vcy, vw, vh]: the box centre and size and
their velocities in pixels per frame, with the measurement [cx, cy, w, h]. Every frame is a
prediction step; only observed frames are correction steps. The noise levels scale with
the track's median observed box height h_med, so one setting suits near and far
pedestrians: measurement standard deviation ``measurement_std * h_med`` pixels and white
acceleration noise of standard deviation ``process_std * h_med`` pixels per frame^2.
The defaults (3 % and 0.2 %) suit detector boxes a few percent of the height off and a
pedestrian who changes speed over about a second: a pedestrian 110 px tall (about 15 m
away at f = 1000 px) accelerating from standing to 1.4 m/s in 1 s at 30 fps changes image
speed by about 0.1 px/frame^2, 0.1 % of the height.

Frames where the pedestrian is missing or fully occluded (``observed`` False) are filled
by ``gap_fill`` (:data:`GAP_FILLS`):

- "predict" (the default, online): the filter's own constant-velocity prediction, for at
  most ``predict_frames`` frames into the gap, then that box held.
- "interpolate": linear interpolation between the filtered boxes of the observed frames
  around the gap. It reads the frame where the pedestrian reappears, so a gap frame's box
  depends on later frames: an offline fill (the only one before gap fills existed).
- "hold" (online): the last filtered box, held through the gap.

The filter itself is the same for every fill (gap frames are prediction steps), so the
fills differ only in the gap frames. Frames before the first observation repeat the first
filtered box under every fill (there is nothing earlier to hold, and that box is a later
frame's: start a track at its first observation to be online, as the JAAD rules and the
simulator do, ``pystanfldcrf.experiments.jaad.rules.TRACK_START``,
``pystanfldcrf.experiments.ntu_sim.scenes.SEQUENCE_START``); frames after the last
observation repeat the last filtered box ("interpolate") or are filled like a gap.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ._validate import as_boxes, as_observed

logger = logging.getLogger(__name__)

#: how :func:`smooth_track` fills unobserved frames; "predict" and "hold" read no later frame
GAP_FILLS = ("interpolate", "predict", "hold")


def interpolate_gaps(boxes, observed) -> np.ndarray:
    """Fill unobserved rows of a (T, 4) box array by linear interpolation between the
    surrounding observed rows (constant before the first and after the last one)."""
    observed = as_observed(observed, len(boxes))
    boxes = as_boxes(boxes, observed=observed)
    if not observed.any():
        raise ValueError("observed: no observed frame in the track")
    t = np.arange(len(boxes))
    out = boxes.copy()
    for k in range(4):
        out[:, k] = np.interp(t, t[observed], boxes[observed, k])
    return out


def _kalman(n_state: int, n_meas: int, dt: float = 1.0) -> cv2.KalmanFilter:
    kf = cv2.KalmanFilter(n_state, n_meas, 0, cv2.CV_64F)
    trans = np.eye(n_state)
    trans[:n_meas, n_meas:] = dt * np.eye(n_meas)
    kf.transitionMatrix = trans
    kf.measurementMatrix = np.hstack([np.eye(n_meas), np.zeros((n_meas, n_state - n_meas))])
    return kf


def check_gap_fill(gap_fill: str) -> str:
    if gap_fill not in GAP_FILLS:
        raise ValueError(f"gap_fill must be one of {GAP_FILLS}, got {gap_fill!r}")
    return gap_fill


def hold_gaps(boxes, observed) -> np.ndarray:
    """Fill unobserved rows of a (T, 4) box array with the last observed row before them
    (the first observed row before the first observation): an online gap fill."""
    observed = as_observed(observed, len(boxes))
    boxes = as_boxes(boxes, observed=observed)
    if not observed.any():
        raise ValueError("observed: no observed frame in the track")
    last = np.maximum.accumulate(np.where(observed, np.arange(len(boxes)), -1))
    last[last < 0] = int(np.argmax(observed))
    return boxes[last].copy()


def smooth_track(boxes, observed=None, *, measurement_std: float = 0.03,
                 process_std: float = 0.002, gap_fill: str = "predict",
                 predict_frames: int = 15) -> np.ndarray:
    """Kalman-filter a pedestrian track and fill its gaps.

    Parameters
    ----------
    boxes : (T, 4) array of [x1, y1, x2, y2] pixel boxes (rows of unobserved frames may be NaN).
    observed : (T,) booleans, True where the pedestrian was seen; default all True.
    measurement_std, process_std : noise levels as fractions of the median box height
        (see the module docstring; scaling every noise level by the same factor leaves the
        filter's gains, hence its output, unchanged).
    gap_fill : "predict" (default), "hold" or "interpolate" (module docstring).
    predict_frames : with "predict", how many frames into a gap the prediction runs.

    Returns
    -------
    (T, 4) array of smoothed boxes, finite in every frame.
    """
    observed = as_observed(observed, np.shape(boxes)[0] if np.ndim(boxes) == 2 else 0)
    boxes = as_boxes(boxes, observed=observed)
    if not observed.any():
        raise ValueError("observed: no observed frame in the track")
    if measurement_std <= 0 or process_std <= 0:
        raise ValueError("measurement_std and process_std must be positive")
    check_gap_fill(gap_fill)
    if int(predict_frames) != predict_frames or predict_frames < 0:
        raise ValueError(f"predict_frames: expected an integer >= 0, got {predict_frames}")
    meas = np.column_stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2,
                            boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]])
    h_med = float(np.median(meas[observed, 3]))
    r = (measurement_std * h_med) ** 2
    q = (process_std * h_med) ** 2
    kf = _kalman(8, 4)
    # Discrete white-acceleration noise for a constant-velocity model with dt = 1.
    g = np.array([[0.25, 0.5], [0.5, 1.0]]) * q
    kf.processNoiseCov = np.kron(g, np.eye(4))
    kf.measurementNoiseCov = r * np.eye(4)
    first = int(np.argmax(observed))
    kf.statePost = np.concatenate([meas[first], np.zeros(4)]).reshape(8, 1)
    kf.errorCovPost = np.diag([r] * 4 + [100.0 * q + r] * 4)
    filtered = np.full((len(boxes), 4), np.nan)
    filtered[first] = meas[first]
    last_seen = first
    for t in range(first + 1, len(boxes)):
        pred = kf.predict()  # OpenCV: the prediction becomes the posterior until corrected
        if observed[t]:
            state = kf.correct(meas[t].reshape(4, 1).astype(np.float64))
            filtered[t] = state[:4, 0]
            last_seen = t
        elif gap_fill == "predict" and t - last_seen <= predict_frames:
            filtered[t] = pred[:4, 0]
        elif gap_fill != "interpolate":
            filtered[t] = filtered[t - 1]
    filtered[:first] = filtered[first]
    w = np.maximum(filtered[:, 2], 1e-6)
    h = np.maximum(filtered[:, 3], 1e-6)
    out = np.column_stack([filtered[:, 0] - w / 2, filtered[:, 1] - h / 2,
                           filtered[:, 0] + w / 2, filtered[:, 1] + h / 2])
    logger.debug("smoothed track of %d frames (%d observed)", len(boxes), int(observed.sum()))
    return interpolate_gaps(out, observed) if gap_fill == "interpolate" else out
