"""The pedestrian's approach to the kerb and a perceived safety margin (beyond the paper).

Every number of frame t reads frames up to t only, from the pedestrian camera's smoothed
boxes, its calibration (intrinsics and pose: the pixel -> ground-plane projection of
:meth:`pystanfldcrf.simulator.SceneCamera.ground_point`) and its road mask; no ground
truth. Formulas (docs/simulated-features.md):

- kerb line: the lowest road pixel of every image column of the road mask (the road edge
  nearest the camera, the near kerb) projected to the ground; a least-squares line
  ``y = a + b x`` through those points. Road width ``W``: the 98th percentile of the
  ground ``y`` of every road pixel minus the kerb's ``y`` at the crossing; lane width
  ``W / 2``.
- ``dk`` (m): distance of the pedestrian's foot point (bottom centre of the smoothed box,
  projected to the ground) from the kerb line, positive on the sidewalk;
- ``vk`` (m/s): speed towards the kerb, minus the least-squares slope of ``dk`` over the
  last :data:`SPEED_FRAMES` frames (0 before there are :data:`MIN_SPEED_FRAMES`);
- ``ttk`` (s): time to the kerb if walking on at the pedestrian's own walking speed so far
  ``v_walk`` (the median of ``vk`` over the frames up to t where ``vk`` exceeds
  :data:`WALKING_SPEED`, :data:`NOMINAL_SPEED` before any): ``clip(dk / v_walk, 0,
  MAX_TIME)``;
- ``mgl``, ``mgr`` (s): perceived margin of each side's lane (the near lane's traffic
  comes from the left, the far lane's from the right): over every tracked vehicle of
  either camera approaching on that side (:mod:`.context`: distance ``d`` along the road
  from the depth lines, approach speed ``s`` from its track), its time to arrival
  ``tau = d / s`` minus the time at which the pedestrian walking on would have left the
  lane, ``t_leave = ttk + (k + 1) w / v_walk`` (``k`` = 0 near lane, 1 far lane, lane
  width ``w = W / 2``); vehicles gone before the pedestrian enters the lane
  (``tau + L / s <= ttk + k w / v_walk``, ``L`` = :data:`VEHICLE_LENGTH`) do not count;
  the smallest such value, :data:`MAX_TIME` without one, clipped to [-MAX_TIME,
  MAX_TIME]; ``mg = min(mgl, mgr)``. This is the behaviour rule's quantity
  (:mod:`pystanfldcrf.simulator.behaviour`) computed from perception instead of truth;
- interaction basis: one-hot cells of ``mg`` (bins :data:`MARGIN_BINS`) times ``ttk``
  (bins :data:`TTK_BINS`), 5 x 4 = 20 columns ``mg{i}_tk{j}``: a potential linear in
  them is any function of the pair (margin, time to kerb) constant on the cells, which a
  potential linear in ``mg`` and ``ttk`` separately cannot form.

The bins are round numbers fixed before any run (seconds), not fitted.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pystanfldcrf.features.context import BASIS_COLUMNS, KERB_COLUMNS, MARGIN_COLUMNS
from pystanfldcrf.simulator import SceneCamera

from .context import MIN_APPROACH_SPEED, CameraOffsets

#: frames whose distances give the speed towards the kerb (least-squares slope)
SPEED_FRAMES = 8
MIN_SPEED_FRAMES = 4
#: a frame counts as walking (for the walking speed) above this speed towards the kerb
WALKING_SPEED = 0.5
#: walking speed assumed before the track has shown one (m/s)
NOMINAL_SPEED = 1.4
#: length (m) a vehicle takes to clear the crossing line after its front reaches it
#: (a nominal car plus margins; a detected box gives no length along the road)
VEHICLE_LENGTH = 5.5
#: upper bound of times (s)
MAX_TIME = 10.0
#: bin edges (s) of the interaction basis: margin < 0, 0-1, 1-2, 2-3, >= 3 and time to
#: kerb < 1, 1-2, 2-3, >= 3
MARGIN_BINS = (0.0, 1.0, 2.0, 3.0)
TTK_BINS = (1.0, 2.0, 3.0)


def kerb_geometry(camera: SceneCamera, road_mask: np.ndarray) -> tuple[float, float, float]:
    """(a, b, road_width) of the near kerb line ``y = a + b x`` on the ground and the road's
    width, from the road mask and the camera's calibration (module docstring)."""
    mask = np.asarray(road_mask, bool)
    if mask.ndim != 2 or not mask.any():
        raise ValueError("road_mask: expected a 2-D boolean mask with road pixels")
    pts = []
    for u in np.flatnonzero(mask.any(axis=0)):
        v = int(np.flatnonzero(mask[:, u])[-1])
        if v >= mask.shape[0] - 1:
            continue  # the road leaves the image at its bottom edge: not the kerb
        try:
            pts.append(camera.ground_point(u + 0.5, v + 1.0))
        except ValueError:
            continue
    if len(pts) < 2:
        raise ValueError("road_mask: the near kerb is not visible in the image")
    pts = np.asarray(pts)
    b, a = np.polyfit(pts[:, 0], pts[:, 1], 1)
    vs, us = np.nonzero(mask)
    sample = slice(None, None, max(1, len(us) // 4000))
    ys = []
    for u, v in zip(us[sample], vs[sample], strict=True):
        try:
            g = camera.ground_point(u + 0.5, v + 0.5)
        except ValueError:
            continue
        ys.append(g[1] - (a + b * g[0]))
    width = float(np.percentile(ys, 98)) if ys else float("nan")
    return float(a), float(b), width


def kerb_features(ped_boxes: np.ndarray, camera: SceneCamera, road_mask: np.ndarray,
                  fps: float) -> pd.DataFrame:
    """(T, 3) ``dk, vk, ttk`` and the walking speed so far (attribute ``v_walk`` of the
    returned frame's ``attrs``) from smoothed pedestrian boxes (NaN rows: no box yet)."""
    a, b, width = kerb_geometry(camera, road_mask)
    boxes = np.asarray(ped_boxes, float)
    n = len(boxes)
    dk = np.full(n, np.nan)
    for t, (x1, _, x2, y2) in enumerate(boxes):
        if np.isfinite([x1, x2, y2]).all():
            try:
                g = camera.ground_point(0.5 * (x1 + x2), y2)
            except ValueError:
                continue
            dk[t] = (a + b * g[0]) - g[1]
    # hold the last known distance over frames without one (online)
    known = np.isfinite(dk)
    if known.any():
        idx = np.where(known, np.arange(n), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(known))
        dk = np.where(np.arange(n) >= first, dk[idx], dk[first])
    else:
        dk = np.full(n, MAX_TIME)
    vk = np.zeros(n)
    ts = np.arange(n) / fps
    for t in range(n):
        lo = max(0, t - SPEED_FRAMES + 1)
        if t - lo + 1 >= MIN_SPEED_FRAMES:
            tt = ts[lo:t + 1] - ts[lo:t + 1].mean()
            vk[t] = -float(tt @ (dk[lo:t + 1] - dk[lo:t + 1].mean()) / (tt @ tt))
    v_walk = np.empty(n)
    walking: list[float] = []
    for t in range(n):
        if vk[t] > WALKING_SPEED:
            walking.append(vk[t])
        v_walk[t] = float(np.median(walking)) if walking else NOMINAL_SPEED
    ttk = np.clip(np.maximum(dk, 0.0) / v_walk, 0.0, MAX_TIME)
    out = pd.DataFrame(np.column_stack([dk, vk, ttk]), columns=KERB_COLUMNS)
    out.attrs["v_walk"] = v_walk
    out.attrs["lane_width"] = width / 2.0
    return out


def margin_features(per_camera: list[CameraOffsets], ttk: np.ndarray, v_walk: np.ndarray,
                    lane_width: float) -> np.ndarray:
    """(T, 3) ``mgl, mgr, mg`` from every camera's tracked vehicles (module docstring)."""
    ttk, v_walk = np.asarray(ttk, float), np.asarray(v_walk, float)
    n = len(ttk)
    out = np.full((n, 2), MAX_TIME)
    for t in range(n):
        for cam in per_camera:
            o, vel = cam.offsets[t], cam.velocity[t]
            for side in (0, 1):
                towards = vel > MIN_APPROACH_SPEED if side == 0 else vel < -MIN_APPROACH_SPEED
                sel = (o < 0 if side == 0 else o >= 0) & np.isfinite(vel) & towards
                if not sel.any():
                    continue
                speed = np.abs(vel[sel])
                tta = np.abs(o[sel]) / speed
                enter = ttk[t] + side * lane_width / v_walk[t]
                leave = enter + lane_width / v_walk[t]
                counts = tta + VEHICLE_LENGTH / speed > enter  # not gone before the entry
                if counts.any():
                    out[t, side] = min(out[t, side], float((tta[counts] - leave).min()))
    out = np.clip(out, -MAX_TIME, MAX_TIME)
    return np.column_stack([out, out.min(axis=1)])


def interaction_basis(mg: np.ndarray, ttk: np.ndarray) -> np.ndarray:
    """(T, 20) one-hot cells of (margin bin, time-to-kerb bin) (module docstring)."""
    i = np.digitize(np.asarray(mg, float), MARGIN_BINS)
    j = np.digitize(np.asarray(ttk, float), TTK_BINS)
    n_j = len(TTK_BINS) + 1
    out = np.zeros((len(i), (len(MARGIN_BINS) + 1) * n_j))
    out[np.arange(len(i)), i * n_j + j] = 1.0
    return out


def pedestrian_traffic_features(ped_boxes: np.ndarray, camera: SceneCamera,
                                road_mask: np.ndarray, fps: float,
                                per_camera: list[CameraOffsets]) -> pd.DataFrame:
    """The kerb, margin and basis columns of a sequence, as one frame."""
    kerb = kerb_features(ped_boxes, camera, road_mask, fps)
    mg = margin_features(per_camera, kerb["ttk"].to_numpy(), kerb.attrs["v_walk"],
                         kerb.attrs["lane_width"])
    basis = interaction_basis(mg[:, 2], kerb["ttk"].to_numpy())
    return pd.concat([kerb.reset_index(drop=True),
                      pd.DataFrame(mg, columns=MARGIN_COLUMNS),
                      pd.DataFrame(basis, columns=BASIS_COLUMNS)], axis=1)


__all__ = ["MARGIN_BINS", "MAX_TIME", "TTK_BINS", "interaction_basis", "kerb_features",
           "kerb_geometry", "margin_features", "pedestrian_traffic_features"]
