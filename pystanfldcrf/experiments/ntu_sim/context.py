"""Vehicle context (ncl, ncr, nclf, ncrf) merged from several calibrated static cameras.

Per camera, from its observable outputs only: the pedestrian's detected boxes (smoothed
and gap-filled as for the motion features, :data:`NTU_GAP_FILL`), the vehicles' detected boxes,
the depth-line calibration and the rendered frames. Every number of frame t reads frames
up to t only: a missed pedestrian box is the Kalman filter's prediction (not an
interpolation towards the next detection), a camera places no vehicle before its own
first detection of the pedestrian (it has no pedestrian to measure from; the other camera
still may), and the speed proxy of a sequence's first frame, which has no earlier frame,
is 0 (:data:`FIRST_FLOW`). Depth lines are surveyed across the road at known
distances along it, so the depth of a box's bottom centre is its distance along the road
from the camera's foot; the calibration also says which way the camera looks along the
road (``road_direction``). A vehicle's *signed offset* from the pedestrian is therefore

    offset = direction * (d_vehicle - d_pedestrian)    (metres along the road, +x)

in the world frame, whichever camera measured it. The depth lines are fitted by the exact
projective model of a pinhole camera over a flat road
(:class:`pystanfldcrf.features.ProjectiveDepthLines`, :data:`DEPTH_MODEL`) rather than the
paper's exponential model, which misplaces the far vehicles that matter here. Its speed
proxy is the mean Farneback flow magnitude inside its box from frame t-1 to t (pixels /
frame, pedestrian box excluded), as in the paper.

Merging: per frame, the vehicles of every camera are pooled; those with offset < 0 are on
the pedestrian's left (a pedestrian facing the road, +y, has -x on the left), the others
on the right. ncl (ncr) is |offset| of the nearest vehicle on the left (right), nclf
(ncrf) its flow; with none on a side, -1 and 0 (the convention of
:func:`pystanfldcrf.features.vehicle_context`). A vehicle seen by both cameras appears
twice with two estimates; the nearer estimate wins. Flows are computed only for the
vehicles that enter the context (at most one per side and frame).

This replaces the paper's image-left / image-right split, which has no common meaning
across two cameras looking in opposite directions; with one camera looking along the road
past the pedestrian, "left / right of the pedestrian in the world" is what the image split
measures too.

Which vehicle is "nearest" (``vehicles``): ``"nearest"`` takes every vehicle of a side,
approaching or already past the pedestrian; ``"approaching"`` only those moving towards
the pedestrian. The direction of travel comes from the same observations: each camera's
detections are linked into tracks frame to frame (greedy, by box overlap), and a track's
velocity along the road is the least-squares slope of its depth-line positions over its
last :data:`VELOCITY_FRAMES` frames (causal: frames up to t only; unknown for tracks
younger than :data:`MIN_TRACK_FRAMES` frames, which then do not count as approaching).
:func:`time_to_arrival` turns the same tracks into the time (s) until the nearest
approaching vehicle of each side reaches the pedestrian (distance / approach speed; a
representation beyond the paper's four numbers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pystanfldcrf.features import DepthLines, ProjectiveDepthLines, flow_speeds, smooth_track
from pystanfldcrf.features.context import VEHICLE_COLUMNS
from pystanfldcrf.simulator import CameraView, road_direction

#: depth-line model of the vehicle context: "projective" (exact for a pinhole camera over
#: a flat road, from the same three calibrated lines; beyond the paper) or "exponential"
#: (the paper's model, which places vehicles 10-20 % too near between the lines at 40 and
#: 80 m and beyond 80 m hardly at all: reports/simulated/studies/diagnostics.md)
DEPTH_MODEL = "projective"
#: how the pedestrian's missed / occluded boxes are filled (``smooth_track(gap_fill=)``):
#: "predict" (online: the Kalman filter's constant-velocity prediction for at most 15
#: frames, then held; the library's default). "interpolate", the fill of the simulator
#: reports before, reads the frame where the pedestrian is detected again.
NTU_GAP_FILL = "predict"
#: the vehicles' speed proxy in a sequence's first frame, which has no frame before it:
#: "zero" (online: no motion measured yet) or "next" (the flow from frame 0 to frame 1,
#: the simulator reports' before: it reads frame 1)
FIRST_FLOW = "zero"
FIRST_FLOWS = ("zero", "next")
#: what a camera measures before its own first detection of the pedestrian: "detection"
#: (nothing: no vehicle offsets; online) or "scene" (offsets from the pedestrian's first
#: detected box, a later frame's, repeated back to frame 0: the reports' before)
CAMERA_STARTS = ("detection", "scene")
#: frames of a track's history whose positions give its velocity (least-squares slope)
VELOCITY_FRAMES = 8
#: a track needs this many frames before its velocity (and direction) counts
MIN_TRACK_FRAMES = 4
#: a vehicle approaches when it moves towards the pedestrian faster than this (m/s)
MIN_APPROACH_SPEED = 1.0
#: box overlap (intersection over union) that links a detection to the previous frame's
MIN_TRACK_IOU = 0.2
#: time to arrival (s) when no vehicle approaches on a side, and its upper bound
MAX_TIME_TO_ARRIVAL = 10.0
#: which vehicles of a side the context's "nearest" is taken over (see the docstring)
VEHICLE_CHOICES = ("nearest", "approaching")

#: pixels of context around a box for its flow field (flow_speeds' default is 48; on these
#: 384 x 216 frames 24 gives the same speeds to 0.01 px / frame at a third of the cost)
FLOW_MARGIN = 24


@dataclass
class CameraOffsets:
    """What one camera measures of the vehicles, per frame t: ``offsets[t]`` (V_t,) signed
    offsets (m along +x from the pedestrian) and ``boxes[t]`` (V_t, 4) their boxes
    (vehicles without a depth in the calibrated range are left out)."""

    view: CameraView
    offsets: list[np.ndarray]
    boxes: list[np.ndarray]
    #: (T, 4) smoothed pedestrian boxes (excluded from the vehicles' flow); NaN before the
    #: camera's first detection of the pedestrian (with ``start="detection"``)
    ped: np.ndarray
    #: per frame (V_t,) velocity along +x (m/s) of each vehicle from its track, NaN while
    #: the track is younger than MIN_TRACK_FRAMES
    velocity: list[np.ndarray] | None = None
    #: speed proxy of frame 0 (:data:`FIRST_FLOWS`)
    first_flow: str = FIRST_FLOW

    def flow(self, t: int, i: int) -> float:
        """Speed proxy of vehicle ``i`` of frame ``t``: mean Farneback flow magnitude in its
        box from frame t-1 to t, pedestrian excluded; frame 0: 0 (``first_flow="zero"``)
        or the flow from frame 0 to 1 (``"next"``)."""
        if t == 0 and self.first_flow == "zero":
            return 0.0
        a, b = (0, 1) if t == 0 else (t - 1, t)
        return float(flow_speeds(self.view.frames[a], self.view.frames[b],
                                 self.boxes[t][i:i + 1], [self.ped[t]], margin=FLOW_MARGIN)[0])


def camera_vehicle_offsets(view: CameraView, fps: float = 15.0, *,
                           gap_fill: str | None = None, start: str = "detection",
                           first_flow: str | None = None) -> CameraOffsets:
    """Offsets of the vehicles one camera sees (see :class:`CameraOffsets`), from its
    detections and depth lines only (``fps``: frame rate, for the tracks' velocities).
    Needs the rendered frames (for the flow). ``gap_fill`` (default :data:`NTU_GAP_FILL`) fills
    the pedestrian's missed boxes; ``start`` (:data:`CAMERA_STARTS`) says what the camera
    measures before its first detection of the pedestrian (a camera that never detects
    the pedestrian measures no offsets with "detection"); ``first_flow``: frame 0's speed
    proxy (default :data:`FIRST_FLOW`)."""
    if view.frames is None:
        raise ValueError("camera view without rendered frames: the vehicles' speed proxies "
                         "need them (simulate_scene(..., render=True))")
    if start not in CAMERA_STARTS:
        raise ValueError(f"start must be one of {CAMERA_STARTS}, got {start!r}")
    first_flow = FIRST_FLOW if first_flow is None else first_flow
    if first_flow not in FIRST_FLOWS:
        raise ValueError(f"first_flow must be one of {FIRST_FLOWS}, got {first_flow!r}")
    lines = depth_lines(view.depth_lines)
    direction = road_direction(view.camera)
    n = len(view.ped_observed)
    observed = np.asarray(view.ped_observed, bool)
    if observed.any() or start == "scene":  # (smooth_track raises without a detection)
        ped = smooth_track(view.ped_boxes, observed,
                           gap_fill=NTU_GAP_FILL if gap_fill is None else gap_fill)
    else:
        ped = np.full((n, 4), np.nan)
    first = int(np.argmax(observed)) if observed.any() else n
    seen = np.arange(n) >= (first if start == "detection" else 0)
    ped[~seen] = np.nan
    ped_depth = np.full(n, np.nan)
    if seen.any():
        ped_depth[seen] = np.atleast_1d(lines.box_depth(ped[seen], on_error="clip"))
    per_frame = [view.vehicles_at(t) for t in range(n)]
    stacked = np.concatenate([b.reshape(-1, 4) for b in per_frame])
    depth = (np.atleast_1d(lines.box_depth(stacked, on_error="nan")) if len(stacked)
             else np.zeros(0))
    offsets, boxes, positions, k = [], [], [], 0
    for t, b in enumerate(per_frame):
        d = depth[k:k + len(b)]
        k += len(b)
        keep = np.isfinite(d)
        offsets.append(direction * (d[keep] - ped_depth[t]))
        boxes.append(b[keep])
        positions.append(direction * d[keep])  # metres along +x from the camera's foot
    # the vehicles' tracks need no pedestrian: linked over every frame (causally), then the
    # frames before the camera's first detection of the pedestrian keep no vehicle
    velocity = track_velocities(boxes, positions, fps)
    for t in np.flatnonzero(~seen):
        offsets[t], boxes[t], velocity[t] = np.zeros(0), np.zeros((0, 4)), np.zeros(0)
    return CameraOffsets(view, offsets, boxes, ped, velocity, first_flow)


def depth_lines(lines: dict, model: str | None = None):
    """The depth-line calibration ``{depth: (m, c)}`` as a fitted model (``model``:
    :data:`DEPTH_MODEL` by default)."""
    model = DEPTH_MODEL if model is None else model
    if model == "projective":
        return ProjectiveDepthLines.fit(lines)
    if model == "exponential":
        return DepthLines.fit(lines)
    raise ValueError(f"depth model must be 'projective' or 'exponential', got {model!r}")


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) intersection over union of two sets of boxes."""
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / (area_a[:, None] + area_b[None, :] - inter)


def link_tracks(boxes: list[np.ndarray]) -> list[np.ndarray]:
    """Track id of every detection (per frame an int array matching ``boxes[t]``): greedy
    matching by descending box overlap with the previous frame's detections (IoU at least
    :data:`MIN_TRACK_IOU`); unmatched detections start new tracks."""
    ids: list[np.ndarray] = []
    next_id = 0
    for t, b in enumerate(boxes):
        cur = np.full(len(b), -1, int)
        if t > 0 and len(b) and len(boxes[t - 1]):
            iou = _iou(boxes[t - 1], b)
            for flat in np.argsort(-iou, axis=None):
                i, j = np.unravel_index(flat, iou.shape)
                if iou[i, j] < MIN_TRACK_IOU:
                    break
                if cur[j] < 0 and ids[t - 1][i] >= 0 and ids[t - 1][i] not in cur:
                    cur[j] = ids[t - 1][i]
        for j in np.flatnonzero(cur < 0):
            cur[j] = next_id
            next_id += 1
        ids.append(cur)
    return ids


def track_velocities(boxes: list[np.ndarray], positions: list[np.ndarray], fps: float
                     ) -> list[np.ndarray]:
    """Per frame (V_t,) velocity (m/s along +x) of each detection from its track's last
    :data:`VELOCITY_FRAMES` positions (least-squares slope; NaN for tracks younger than
    :data:`MIN_TRACK_FRAMES` frames). Causal: frame t uses frames <= t only."""
    ids = link_tracks(boxes)
    history: dict[int, list[tuple[int, float]]] = {}
    out = []
    for t, (tid, pos) in enumerate(zip(ids, positions, strict=True)):
        vel = np.full(len(tid), np.nan)
        for j, (i, p) in enumerate(zip(tid, pos, strict=True)):
            h = history.setdefault(int(i), [])
            h.append((t, float(p)))
            del h[:-VELOCITY_FRAMES]
            if len(h) >= MIN_TRACK_FRAMES:
                ts = np.array([f for f, _ in h], float) / fps
                xs = np.array([x for _, x in h])
                ts -= ts.mean()
                vel[j] = float(ts @ (xs - xs.mean()) / (ts @ ts))
        out.append(vel)
    return out


def _candidates(cam: CameraOffsets, t: int, side: int, vehicles: str) -> np.ndarray:
    """Indices of the vehicles of frame ``t`` on ``side`` (0 left, 1 right) that count."""
    o = cam.offsets[t]
    sel = o < 0 if side == 0 else o >= 0
    if vehicles == "approaching":
        if cam.velocity is None:
            raise ValueError("vehicles='approaching' needs the tracks' velocities")
        v = cam.velocity[t]
        towards = (v > MIN_APPROACH_SPEED) if side == 0 else (v < -MIN_APPROACH_SPEED)
        sel &= np.isfinite(v) & towards
    return np.flatnonzero(sel)


def _nearest(per_camera: list[CameraOffsets], t: int, side: int, vehicles: str
             ) -> tuple[float, int, int] | None:
    """(distance, camera, index) of the nearest counting vehicle of a side, or None."""
    best = None
    for c, cam in enumerate(per_camera):
        sel = _candidates(cam, t, side, vehicles)
        if sel.size:
            o = cam.offsets[t]
            i = int(sel[np.argmin(np.abs(o[sel]))])
            if best is None or abs(o[i]) < best[0]:
                best = (abs(float(o[i])), c, i)
    return best


def _check_cameras(per_camera: list[CameraOffsets], vehicles: str, who: str) -> int:
    if not per_camera:
        raise ValueError(f"{who}: no camera given")
    if vehicles not in VEHICLE_CHOICES:
        raise ValueError(f"{who}: vehicles must be one of {VEHICLE_CHOICES}, got {vehicles!r}")
    n = len(per_camera[0].offsets)
    if any(len(c.offsets) != n for c in per_camera):
        raise ValueError(f"{who}: the cameras cover different frame counts")
    return n


def merged_vehicle_context(per_camera: list[CameraOffsets], with_flow: bool = True,
                           vehicles: str = "nearest") -> np.ndarray:
    """(T, 4) ncl, ncr, nclf, ncrf from one or more cameras (see the module docstring);
    the flow is computed for the chosen vehicles only (0 with ``with_flow=False``);
    ``vehicles`` says which vehicles "nearest" is taken over (:data:`VEHICLE_CHOICES`)."""
    n = _check_cameras(per_camera, vehicles, "merged_vehicle_context")
    out = np.empty((n, 4))
    for t in range(n):
        row = [-1.0, -1.0, 0.0, 0.0]
        for side in (0, 1):
            best = _nearest(per_camera, t, side, vehicles)
            if best is not None:
                row[side] = best[0]
                row[2 + side] = per_camera[best[1]].flow(t, best[2]) if with_flow else 0.0
        out[t] = row
    return out


def time_to_arrival(per_camera: list[CameraOffsets]) -> np.ndarray:
    """(T, 2) seconds until the nearest approaching vehicle on the left / right reaches
    the pedestrian (its distance over its approach speed, both from its track), clipped to
    [0, MAX_TIME_TO_ARRIVAL]; MAX_TIME_TO_ARRIVAL without one."""
    n = _check_cameras(per_camera, "approaching", "time_to_arrival")
    out = np.full((n, 2), MAX_TIME_TO_ARRIVAL)
    for t in range(n):
        for side in (0, 1):
            best = _nearest(per_camera, t, side, "approaching")
            if best is not None:
                speed = abs(float(per_camera[best[1]].velocity[t][best[2]]))
                out[t, side] = min(best[0] / speed, MAX_TIME_TO_ARRIVAL)
    return out


__all__ = ["CAMERA_STARTS", "DEPTH_MODEL", "FIRST_FLOW", "FIRST_FLOWS", "NTU_GAP_FILL",
           "MAX_TIME_TO_ARRIVAL", "VEHICLE_CHOICES", "VEHICLE_COLUMNS",
           "CameraOffsets", "camera_vehicle_offsets", "depth_lines", "link_tracks",
           "merged_vehicle_context", "time_to_arrival", "track_velocities"]
