"""Box-shape features: how a pedestrian's box changes shape with the gait.

A walking pedestrian's legs open and close about twice a second, so the width of the box
around them swings against its height from frame to frame; a standing pedestrian's box
keeps its shape. The aspect ratio r_t = w_t / h_t of the *observed* boxes (the Kalman
filter of :mod:`.tracks` smooths that swing away, so the raw boxes are read) gives two
scale-free columns per frame t (beyond the paper), both over the last ``window`` frames
t - window + 1 .. t (frame t's value reads no later frame):

- ``shp_step``: the mean |r_s - r_(s-1)| over the consecutive frame pairs (s - 1, s) of
  the window in which both boxes are observed;
- ``shp_ratio``: the mean r_s over the window's observed frames (legs apart widen the box).

A frame whose window has no observed pair (a gap longer than the window) holds the last
value of the column, so the value stays online; a frame before the track's first observed
pair has ``shp_step`` 0 (nothing has been seen to change shape yet). ``shp_ratio`` of
frames before the first observed box repeats that box's ratio, as the boxes of those
frames repeat it (:mod:`.tracks`): a later frame's, so start a track at its first
observation to be online.
"""

from __future__ import annotations

import numpy as np

from ._validate import as_boxes, as_observed

#: the box-shape columns, in the order of :func:`box_shape`
SHAPE_COLUMNS: list[str] = ["shp_step", "shp_ratio"]


def _window_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the finite entries of ``values`` over each trailing window (NaN where none)."""
    ok = np.isfinite(values)
    s = np.concatenate([[0.0], np.cumsum(np.where(ok, values, 0.0))])
    c = np.concatenate([[0], np.cumsum(ok)])
    hi = np.arange(1, len(values) + 1)
    lo = np.maximum(hi - window, 0)
    n = c[hi] - c[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (s[hi] - s[lo]) / np.maximum(n, 1), np.nan)


def _hold(values: np.ndarray, before_first: float) -> np.ndarray:
    """NaN entries take the last finite value before them, or ``before_first``."""
    out = values.copy()
    last = before_first
    for t, v in enumerate(out):
        if np.isfinite(v):
            last = v
        else:
            out[t] = last
    return out


def box_shape(boxes, observed=None, window: int = 10) -> np.ndarray:
    """(T, 2) box-shape features [shp_step, shp_ratio] of a track of (T, 4) pixel boxes
    [x1, y1, x2, y2] (module docstring); unobserved rows of ``boxes`` may be NaN."""
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 2:
        raise ValueError(f"window: expected an integer >= 2 (frames), got {window!r}")
    n = np.shape(boxes)[0] if np.ndim(boxes) == 2 else 0
    observed = as_observed(observed, n)
    boxes = as_boxes(boxes, observed=observed)
    if not observed.any():
        raise ValueError("observed: no observed frame in the track")
    ratio = np.full(n, np.nan)
    ratio[observed] = ((boxes[observed, 2] - boxes[observed, 0])
                       / (boxes[observed, 3] - boxes[observed, 1]))
    step = np.full(n, np.nan)
    step[1:] = np.abs(np.diff(ratio))  # NaN unless both frames of the pair are observed
    # pairs ending at s = t - window + 2 .. t lie inside the window t - window + 1 .. t
    step_mean = _hold(_window_mean(step, window - 1), 0.0)
    ratio_mean = _hold(_window_mean(ratio, window), float(ratio[np.argmax(observed)]))
    return np.column_stack([step_mean, ratio_mean])
