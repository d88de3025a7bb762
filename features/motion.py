r"""Lateral motion of a pedestrian in the image and the 27 motion features.

Notation
--------
Pixel coordinates (x, y) have x to the right and y downwards. A point's offsets from the
principal point are u = x - cx and v = y - cy; the camera frame is X right, Y down, Z
forward, so u = fx X / Z and v = fy Y / Z. *Lateral* motion is motion along X (across the
road as seen by the camera), *longitudinal* motion is along Z (towards / away from the
camera; the ego vehicle driving forward is longitudinal motion of everything it sees).
Points of a pedestrian keep their height Y (flat ground; the gait's bobbing is ignored).

Both methods return, for each point, the image-plane equivalent of the real-world lateral
displacement between two consecutive frames, in pixels (positive = to the right).

Pinhole decomposition (``method="pinhole"``, exact)
---------------------------------------------------
With Y constant, a depth change Z -> Z' multiplies u and v by the same factor
k = Z / Z' = v' / v, and lateral motion adds fx dX / Z' to u':

    u' = k u + fx dX / Z',   v' = k v.

So the lateral part of the observed motion (du, dv) = (u' - u, v' - v) is

    S_xx = u' - u v' / v = du - u dv / v  (= fx dX / Z', the lateral step at the new depth).

It is exactly zero for pure longitudinal motion and exactly du for pure lateral motion.

Dividing by v amplifies detection noise badly for points near the horizon's height
(|v| small - e.g. a pedestrian's middle seen from a car). The points of one box share one
depth, hence one scale k, so by default (``shared_depth=True``) the scale change is
estimated once per call by least squares over all points, k - 1 = sum(v dv) / sum(v^2),
which weights the points far from the horizon most, and S_xx = du - u (k - 1). For points at
different depths pass ``shared_depth=False``: then each point uses its own dv / v, and
points with |v| < ``min_offset`` pixels (no depth information) take the median scale of
the others (0 if none).

The paper's construction (``method="paper"``, appendix B of Neogi et al.)
------------------------------------------------------------------------
Rays are measured by angles at the camera centre. A point at horizontal offset p_x = u
lies at distance r_x = sqrt(f^2 + p_x^2) from the centre in the horizontal direction, a
point at vertical offset p_z = v at r_z = sqrt(f^2 + p_z^2) (f = fx resp. fy). A small
rotation theta of the ray moves the image point by the arc r theta. Lateral motion turns the
ray horizontally by theta_x; longitudinal motion moves the point radially, i.e. turns it
vertically by theta_y and, in the paper's approximation, horizontally by the same angle:

    S_ix = +- r_x theta_x +- r_x theta_y   (observed horizontal motion),
    S_iz = +- r_z theta_y                  (observed vertical motion; lateral motion of a
                                            point at constant height does not move it
                                            vertically),
    S_xx = +- r_x theta_x                  (the lateral part, the feature).

The signs (the paper's figure for them is not available, so they are derived here):
theta_x, theta_y >= 0 are magnitudes, theta_y = |S_iz| / r_z.

* The sign of r_x theta_x is the direction of the lateral motion (+ to the right).
* Longitudinal motion moves a point radially: *away* from the principal point when the
  pedestrian approaches (depth decreases), towards it when it recedes. The vertical motion
  tells which: approaching iff sign(dv) = sign(v). The horizontal part then points away
  from the centre, i.e. has sign(u), when approaching and -sign(u) when receding.
  Hence the sign of r_x theta_y in S_ix is s = sign(u) sign(v) sign(dv), by quadrant:

      ===========================  ========================  =========
      quadrant (image)             approaching (depth down)  receding
      ===========================  ========================  =========
      upper right (u > 0, v < 0)   +  (dv < 0)               -
      upper left  (u < 0, v < 0)   -  (dv < 0)               +
      lower left  (u < 0, v > 0)   -  (dv > 0)               +
      lower right (u > 0, v > 0)   +  (dv > 0)               -
      ===========================  ========================  =========

  On the axes (u = 0 or v = 0) s = 0: no horizontal longitudinal part is removed.

So  S_xx = S_ix - s r_x theta_y = du - sign(u) sign(v) (r_x / r_z) dv.

This equals the pinhole result where |u| = |v| (r_x = r_z and u / v = sign(u) sign(v)), and
removes a wrong amount elsewhere: the true horizontal longitudinal part is (u / v) dv, the
paper's (r_x / r_z) dv sign(u) sign(v). It is kept as the default for fidelity to the paper;
``method="pinhole"`` is the exact alternative. For pure lateral motion (dv = 0) both return
du exactly. ``method="raw"`` (no correction, S_xx = du) is a baseline for ablations.

Both corrections assume a level camera (the optical axis parallel to the ground, so that
walking at constant height keeps Y); with a pitched camera part of the lateral and
longitudinal motion also moves points vertically and the decomposition is approximate.

Scale-free motion (``method="scaled"``, beyond the paper)
---------------------------------------------------------
The points of one box share one depth, and the box's own height gives the scale change
exactly: k = h' / h (h, h' the box heights in the two frames), so the lateral part of each
point's motion is du - (k - 1) u, the pinhole decomposition without dividing by v (no
horizon or pitch assumption). It is then divided by the box height h', so it is in body
heights per frame instead of pixels: a pedestrian's walking speed then reads the same near
and far, where pixel speeds grow as the vehicle approaches (at 15 m a 1.7 m pedestrian is
about 190 px tall at f = 1660 px; at 5 m, 560 px). It needs boxes (not free points), so it
is an option of :func:`motion_features` only.

Orientation (``orientation``)
-----------------------------
``"signed"`` (default, the paper's): positive = to the right in the image. With
``"heading"`` (beyond the paper) the 27 features of a frame are multiplied by the sign of
the mean of its 9 a0 values (the pedestrian's current lateral heading; +1 when it is 0):
a0 becomes the speed along the heading (>= 0 on average over the points), a1 the
acceleration along it (negative = slowing down). A linear potential on signed velocities
cannot tell walking from standing when pedestrians walk both ways; on heading-oriented
ones it can. The sign uses only the current frame's fit, so the features stay causal.

Motion features
---------------
Nine points on a 3 x 3 grid inside the box (cell centres at 1/6, 1/2 and 5/6 of the width
and height, row by row from the top left) are followed over a sliding window of the last
``tau`` frames (fewer at the start of a sequence). The window's w frames give n = w - 1
lateral displacements per point, at window-relative times t = -(n - 1), ..., -1, 0 (t = 0 is
the displacement into the current frame). A least-squares fit v(t) = a0 + a1 t + a2 t^2 per
point gives a0 (the current lateral velocity), a1 and a2. With tau >= 4 the fit is of degree
2 from the fourth frame on; for the first frames (n < 3) the degree drops to n - 1 (a2, and
for n = 1 also a1, are 0) and the first frame's features are 0, so the features stay causal.
Columns: a0 of the 9 points, then a1 (9), then a2 (9).

Lateral speeds (beyond the paper)
---------------------------------
:func:`lateral_speeds` gives |a0| of the 9 points (:data:`SPEED_COLUMNS`, feature group
"spd" of :mod:`.table`): how fast each point moves sideways now, whichever way. A linear
potential on the signed a0 sees a pedestrian walking left and one walking right as
opposite evidence; on |a0| both read as walking, while the signed columns keep the
direction.
"""

from __future__ import annotations

import logging

import numpy as np

from ._validate import as_box, as_boxes
from .camera import Camera

logger = logging.getLogger(__name__)

GRID_FRACTIONS = (1.0 / 6.0, 0.5, 5.0 / 6.0)
MOTION_COLUMNS: list[str] = [f"mtn_a{k}_{i}" for k in range(3) for i in range(9)]
METHODS = ("paper", "pinhole", "raw")
#: methods of :func:`motion_features`: those of :func:`lateral_displacement` and "scaled"
MOTION_METHODS = METHODS + ("scaled",)
ORIENTATIONS = ("signed", "heading")
#: |a0| of the 9 points (:func:`lateral_speeds`)
SPEED_COLUMNS: list[str] = [f"mtn_speed_{i}" for i in range(9)]


def box_points(box) -> np.ndarray:
    """The 9 grid points of a box, (9, 2) pixels, row by row from the top left."""
    x1, y1, x2, y2 = as_box(box)
    fr = np.asarray(GRID_FRACTIONS)
    xs = x1 + fr * (x2 - x1)
    ys = y1 + fr * (y2 - y1)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def _all_box_points(boxes: np.ndarray) -> np.ndarray:
    fr = np.asarray(GRID_FRACTIONS)
    xs = boxes[:, [0]] + fr[None, :] * (boxes[:, [2]] - boxes[:, [0]])  # (T, 3)
    ys = boxes[:, [1]] + fr[None, :] * (boxes[:, [3]] - boxes[:, [1]])
    px = np.broadcast_to(xs[:, None, :], (len(boxes), 3, 3)).reshape(len(boxes), 9)
    py = np.broadcast_to(ys[:, :, None], (len(boxes), 3, 3)).reshape(len(boxes), 9)
    return np.stack([px, py], axis=-1)  # (T, 9, 2)


def _as_points(points, name: str) -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected a (P, 2) array of pixel points, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: NaN or infinite coordinate")
    return arr


def lateral_displacement(points_prev, points_next, camera: Camera, method: str = "paper",
                         *, shared_depth: bool = True, min_offset: float = 1.0) -> np.ndarray:
    """Image-plane equivalent of each point's lateral displacement between two frames.

    ``points_prev`` and ``points_next`` are (P, 2) pixel positions of the same points in
    consecutive frames; returns (P,) pixels (positive to the right). ``method`` is
    ``"paper"`` (appendix B's angles), ``"pinhole"`` (exact decomposition; with
    ``shared_depth`` one least-squares scale for all points) or ``"raw"`` (du); see the
    module docstring for the derivations and sign rules.
    """
    p0 = _as_points(points_prev, "points_prev")
    p1 = _as_points(points_next, "points_next")
    if p0.shape != p1.shape:
        raise ValueError(f"points_prev {p0.shape} and points_next {p1.shape} differ in shape")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected a Camera, got {type(camera).__name__}")
    u = p0[:, 0] - camera.cx
    v = p0[:, 1] - camera.cy
    du = p1[:, 0] - p0[:, 0]
    dv = p1[:, 1] - p0[:, 1]
    if method == "paper":
        r_x = np.hypot(camera.fx, u)
        r_z = np.hypot(camera.fy, v)
        theta_y = np.abs(dv) / r_z
        s = np.sign(u) * np.sign(v) * np.sign(dv)
        return du - s * r_x * theta_y
    if method == "raw":
        return du
    if method == "pinhole" and shared_depth:
        denom = float(np.sum(v * v))
        return du - u * (float(np.sum(v * dv)) / denom if denom > 0 else 0.0)
    if method == "pinhole":
        ok = np.abs(v) >= min_offset
        scale = np.zeros_like(v)
        scale[ok] = dv[ok] / v[ok]
        if (~ok).any():
            scale[~ok] = float(np.median(scale[ok])) if ok.any() else 0.0
        return du - u * scale
    raise ValueError(f"method: expected one of {METHODS}, got {method!r}")


def _fit_windows(disp: np.ndarray, tau: int) -> np.ndarray:
    """Per-frame degree-2 (or lower at the start) fits of (T-1, P) displacements."""
    n_frames = disp.shape[0] + 1
    p = disp.shape[1]
    coef = np.zeros((n_frames, 3, p))
    for t in range(1, n_frames):
        n = min(tau - 1, t)  # displacements into frames t-n+1 .. t
        y = disp[t - n:t]  # (n, P)
        deg = min(2, n - 1)
        times = np.arange(-(n - 1), 1, dtype=float)
        design = np.vander(times, deg + 1, increasing=True)  # columns 1, t, t^2
        sol, *_ = np.linalg.lstsq(design, y, rcond=None)
        coef[t, : deg + 1] = sol
    return coef.reshape(n_frames, 3 * p)


def scaled_lateral_displacement(boxes, camera: Camera) -> np.ndarray:
    """Lateral displacement of the 9 grid points between consecutive boxes, in body
    heights per frame (``method="scaled"``, see the module docstring): (T-1, 9)."""
    boxes = as_boxes(boxes)
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected a Camera, got {type(camera).__name__}")
    h = boxes[:, 3] - boxes[:, 1]  # > 0 (as_boxes checks y2 > y1)
    pts = _all_box_points(boxes)  # (T, 9, 2)
    u = pts[:-1, :, 0] - camera.cx
    du = np.diff(pts[:, :, 0], axis=0)
    k = h[1:] / h[:-1]
    return (du - (k - 1.0)[:, None] * u) / h[1:, None]


def orient_by_heading(features: np.ndarray) -> np.ndarray:
    """(T, 27) motion features multiplied per frame by the sign of the mean of their 9 a0
    values (+1 where that mean is 0): ``orientation="heading"``."""
    f = np.asarray(features, dtype=float)
    if f.ndim != 2 or f.shape[1] != 27:
        raise ValueError(f"features: expected a (T, 27) motion-feature array, got {f.shape}")
    sign = np.where(f[:, :9].mean(axis=1) < 0, -1.0, 1.0)
    return f * sign[:, None]


def motion_features(boxes, camera: Camera, tau: int = 10, method: str = "paper",
                    orientation: str = "signed") -> np.ndarray:
    """The 27 motion features per frame: (T, 27) = a0 (9 points), a1 (9), a2 (9).

    ``boxes`` is a (T, 4) track (smooth it first with :func:`smooth_track`); ``method`` one
    of :data:`MOTION_METHODS` and ``orientation`` one of :data:`ORIENTATIONS`; see the module
    docstring for the window, the fit and the options.
    """
    boxes = as_boxes(boxes)
    if int(tau) != tau or tau < 2:
        raise ValueError(f"tau: expected an integer >= 2 (the paper uses 10), got {tau}")
    if method not in MOTION_METHODS:
        raise ValueError(f"method: expected one of {MOTION_METHODS}, got {method!r}")
    if orientation not in ORIENTATIONS:
        raise ValueError(f"orientation: expected one of {ORIENTATIONS}, got {orientation!r}")
    if tau < 4:
        logger.warning("tau=%d < 4: the degree-2 fit is never fully determined", tau)
    if len(boxes) == 1:
        return np.zeros((1, 27))
    if method == "scaled":
        disp = scaled_lateral_displacement(boxes, camera)
    else:
        pts = _all_box_points(boxes)  # (T, 9, 2)
        disp = np.stack([lateral_displacement(pts[t - 1], pts[t], camera, method)
                         for t in range(1, len(boxes))])  # (T-1, 9)
    feats = _fit_windows(disp, int(tau))
    return orient_by_heading(feats) if orientation == "heading" else feats


def lateral_speeds(features: np.ndarray) -> np.ndarray:
    """(T, 9) lateral speeds |a0| of the 9 points from (T, 27) motion features (see the
    module docstring, "Lateral speeds")."""
    f = np.asarray(features, dtype=float)
    if f.ndim != 2 or f.shape[1] != 27:
        raise ValueError(f"features: expected a (T, 27) motion-feature array, got {f.shape}")
    return np.abs(f[:, :9])
