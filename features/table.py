"""One entry point from a track to a per-frame feature table, and the named feature sets."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ._validate import as_boxes, as_observed
from .camera import Camera
from .context import (
    APPROACHING_COLUMNS,
    BASIS_COLUMNS,
    EGO_ACTION_COLUMNS,
    EGO_COLUMNS,
    KERB_COLUMNS,
    MARGIN_COLUMNS,
    STATIC_COLUMNS,
    VEHICLE_COLUMNS,
    ego_context,
    static_context,
    vehicle_context,
)
from .depth import DepthLines, depth_from_height
from .flow import flow_speeds, to_gray
from .motion import MOTION_COLUMNS, SPEED_COLUMNS, lateral_speeds, motion_features
from .shape import SHAPE_COLUMNS, box_shape
from .spatial import SPATIAL_COLUMNS, as_mask, spatial_context
from .tracks import check_gap_fill, hold_gaps, interpolate_gaps, smooth_track

logger = logging.getLogger(__name__)

#: Column groups. "veh" is the paper's vehicle-interaction context, which is NTU-style
#: (ncl, ncr, nclf, ncrf) or JAAD-style (ego_dep, ego_vel_* or ego_act_*) depending on the
#: data;
#: "ntu" and "ego" name one style explicitly.
FEATURE_GROUPS: dict[str, list[str]] = {
    "mtn": MOTION_COLUMNS,
    # beyond the paper: the lateral speeds |a0| of the 9 points (direction-free)
    "spd": SPEED_COLUMNS,
    # beyond the paper: how the observed box changes shape with the gait
    "shp": SHAPE_COLUMNS,
    "spa": SPATIAL_COLUMNS,
    "ntu": VEHICLE_COLUMNS,
    "ego": EGO_COLUMNS,
    "veh": VEHICLE_COLUMNS + EGO_COLUMNS + EGO_ACTION_COLUMNS[1:],
    "sta": STATIC_COLUMNS,
    # beyond the paper: approaching vehicles and their time to arrival (simulated NTU set)
    "vta": APPROACHING_COLUMNS,
    # beyond the paper (simulated NTU set): the pedestrian's distance / speed / time to the
    # kerb, perceived margins against the approaching vehicles, margin x time-to-kerb cells
    "krb": KERB_COLUMNS,
    "mrg": MARGIN_COLUMNS,
    "int": BASIS_COLUMNS,
}

_SET_NAMES = ["mtn", "mtn+spa", "mtn+veh", "mtn+spa+veh", "mtn+sta", "mtn+spa+sta",
              "mtn+veh+sta", "mtn+spa+veh+sta"]

#: Named systems -> every column they may use. A "veh" set lists both vehicle-context
#: styles; :func:`feature_columns` picks the ones a given table has.
FEATURE_SETS: dict[str, list[str]] = {
    name: [c for g in name.split("+") for c in FEATURE_GROUPS[g]] for name in _SET_NAMES
}

DEFAULT_IMAGE_SIZE = (1920, 1080)
DEFAULT_HFOV_DEG = 60.0


def feature_columns(name: str, columns) -> list[str]:
    """The columns of feature set ``name`` (groups joined by "+", e.g. "mtn+spa+veh") that a
    table with ``columns`` provides. Group "veh" resolves to the NTU-style columns, the
    JAAD-style ones, or both, whichever the table has; any other group must be complete.
    A JAAD-style table has ego_dep with either the ego_vel_* or the ego_act_* one-hot
    (``track_features(ego_encoding=...)``). Raises ValueError naming what is missing."""
    have = set(columns)
    out: list[str] = []
    for group in name.split("+"):
        if group not in FEATURE_GROUPS:
            raise ValueError(f"feature set {name!r}: unknown group {group!r} "
                             f"(known: {sorted(FEATURE_GROUPS)})")
        if group == "veh":
            ego = next((cols for cols in (EGO_COLUMNS, EGO_ACTION_COLUMNS)
                        if set(cols) <= have), None)  # one JAAD style: ego_dep once
            styles = [cols for cols in (VEHICLE_COLUMNS, ego)
                      if cols is not None and set(cols) <= have]
            if not styles:
                raise ValueError(f"feature set {name!r}: the table has no vehicle context (needs "
                                 f"{VEHICLE_COLUMNS} from vehicles, or {EGO_COLUMNS} / "
                                 f"{EGO_ACTION_COLUMNS} from ego_labels)")
            out += [c for cols in styles for c in cols]
        else:
            missing = [c for c in FEATURE_GROUPS[group] if c not in have]
            if missing:
                raise ValueError(f"feature set {name!r}: the table lacks {group} columns "
                                 f"{missing}")
            out += FEATURE_GROUPS[group]
    return out


def _per_frame(value, n: int, name: str) -> list:
    if len(value) != n:
        raise ValueError(f"{name}: expected one entry per frame ({n}), got {len(value)}")
    return list(value)


def _resolve_camera(camera, image_size, hfov_deg) -> Camera:
    if camera is not None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera: expected a Camera, got {type(camera).__name__}")
        return camera
    if image_size is not None:
        return Camera.from_fov(image_size[0], image_size[1], hfov_deg)
    logger.warning("no camera or image_size: assuming a %dx%d image with %.0f deg field of view",
                   *DEFAULT_IMAGE_SIZE, hfov_deg)
    return Camera.from_fov(*DEFAULT_IMAGE_SIZE, hfov_deg)


def _infer_size(image_size, frames):
    if image_size is not None:
        return int(image_size[0]), int(image_size[1])
    if frames is not None and len(frames):
        h, w = np.asarray(frames[0]).shape[:2]
        return int(w), int(h)
    return None


def track_features(
    boxes,
    observed=None,
    *,
    camera: Camera | None = None,
    image_size: tuple[int, int] | None = None,
    road_masks=None,
    vehicles: Sequence | None = None,
    vehicle_flows: Sequence | None = None,
    frames: Sequence | None = None,
    depth_lines: DepthLines | None = None,
    ped_depths=None,
    ego_labels: Sequence | None = None,
    ego_encoding: str = "previous",
    traffic=None,
    frame_ids=None,
    tau: int = 10,
    method: str = "paper",
    orientation: str = "signed",
    smooth: bool = True,
    gap_fill: str | None = None,
    person_height: float = 1.7,
    vehicle_height: float = 1.5,
    hfov_deg: float = DEFAULT_HFOV_DEG,
    depth_on_error: str = "clip",
) -> pd.DataFrame:
    """Per-frame features of one pedestrian track: a DataFrame with one row per frame.

    Only ``boxes`` ((T, 4) pixel [x1, y1, x2, y2]) is required; each column group is computed
    when its inputs are given. Always present: ``frame`` (``frame_ids`` or 0..T-1),
    ``observed``, the (smoothed) box ``x1, y1, x2, y2``.

    Inputs by feature group (select a system's columns with
    ``feature_columns(name, table.columns)``, names in FEATURE_SETS):

    * "mtn" (always): motion features ``mtn_a{0,1,2}_{0..8}`` from the boxes (Kalman-smoothed
      and gap-filled with :func:`smooth_track` unless ``smooth=False``; unobserved frames
      by ``gap_fill``: "predict" (the default with smoothing) and "hold" (the default
      without) read only earlier frames, "interpolate" reads the frame where the pedestrian
      reappears, see :mod:`~pystanfldcrf.features.tracks`) and the camera:
      ``camera``, else ``Camera.from_fov(*image_size, hfov_deg)`` (image size from
      ``image_size`` or the frames), else a 1920 x 1080 image with ``hfov_deg`` (warning);
      ``method`` ("paper" by default, "pinhole", "raw" or the scale-free "scaled") and
      ``orientation`` ("signed" by default, or "heading") as in
      :func:`~pystanfldcrf.features.motion_features`; "spd" (always): their lateral
      speeds ``mtn_speed_{0..8}`` = |a0| (:func:`~pystanfldcrf.features.lateral_speeds`);
      "shp" (always): the observed boxes' change of shape with the gait, ``shp_step,
      shp_ratio`` over the last ``tau`` frames (:func:`~pystanfldcrf.features.box_shape`).
    * "spa": ``road_masks`` - one H x W mask / image path for all frames, or a list (or a
      (T, H, W) array) with one per frame -> ``spa_below, spa_left, spa_right``.
    * "veh", NTU style: ``vehicles`` (per frame a (V_t, 4) array of vehicle boxes, V_t may
      be 0; or a (T, V, 4) array; all-NaN rows are vehicles not visible in that frame) plus
      speed proxies, either ``vehicle_flows`` (per frame a (V_t,) array matching the rows of
      ``vehicles``) or ``frames`` (T images; Farneback flow from frame t-1 to t,
      pedestrian box excluded; 0 in frame 0, which has no frame before it: reading frame 1
      there would not be online) -> ``ncl, ncr, nclf, ncrf``.
      Depths from ``depth_lines`` (box bottom centres), else from box heights with
      ``person_height`` / ``vehicle_height`` and the camera.
    * "veh", JAAD style: ``ego_labels`` (one ego-vehicle action label per frame) ->
      ``ego_dep, ego_vel_stopped, ego_vel_moving_slow, ego_vel_moving_fast`` with
      ``ego_encoding="previous"`` (the default: acceleration frames take the last speed
      label at or before the frame, online-valid) or ``"velocity"`` (the nearest speed
      label, which may be a later frame: offline), or ``ego_dep, ego_act_<action>`` for the
      five JAAD actions as annotated with ``ego_encoding="actions"`` (online-valid); the
      pedestrian's depth is ``ped_depths`` if given, else from ``depth_lines``, else from the
      box height.
    * "sta": ``traffic`` (mapping / DataFrame of per-frame ``ped_crossing, ped_sign,
      stop_sign, traffic_light``) -> ``ped_crossing, ped_sign, stop_sign, tl_red,
      tl_yellow, tl_green``.

    Depths outside the calibrated range of ``depth_lines`` are handled by ``depth_on_error``
    ("clip" the pedestrian's to the range with a warning, "nan" - then ego_dep and the NTU
    columns of those frames are NaN - or "raise"; with "clip" or "nan" vehicles outside
    the range are left out of the NTU context).

    Parameters
    ----------
    boxes : array-like of shape (T, 4)
        Pixel boxes [x1, y1, x2, y2] of the track, NaN where not observed.
    observed : array-like of bool of shape (T,), optional
        Frames with a box (default: the rows without NaN).
    camera, image_size, hfov_deg
        The camera of the motion features and the box-height depths (see "mtn" above).
    road_masks
        The spatial context's road masks ("spa").
    vehicles, vehicle_flows, frames, depth_lines, person_height, vehicle_height
        The NTU-style vehicle context ("veh").
    ped_depths, ego_labels, ego_encoding
        The JAAD-style vehicle context ("veh").
    traffic
        The traffic-sign context ("sta").
    frame_ids : array-like of shape (T,), optional
        The ``frame`` column (default 0..T-1).
    tau, method, orientation
        Window and construction of the motion features
        (:func:`~pystanfldcrf.features.motion_features`).
    smooth, gap_fill
        Kalman smoothing and how unobserved frames are filled ("predict", "hold",
        "interpolate").
    depth_on_error : {"clip", "nan", "raise"}
        What a depth outside the calibrated range of ``depth_lines`` does.

    Returns
    -------
    pandas.DataFrame
        One row per frame: ``frame``, ``observed``, the box and every feature column
        whose inputs were given.

    Raises
    ------
    ValueError
        On a bad input, naming it (shapes, per-frame lengths, an unknown ``method``,
        ``gap_fill`` or ``ego_encoding``, ``gap_fill="predict"`` without smoothing, a
        depth outside the range with ``depth_on_error="raise"``).
    """
    n = np.shape(boxes)[0] if np.ndim(boxes) == 2 else 0
    observed = as_observed(observed, n)
    boxes = as_boxes(boxes, observed=observed)
    gap_fill = check_gap_fill(("predict" if smooth else "hold") if gap_fill is None
                              else gap_fill)
    if smooth:
        sm = smooth_track(boxes, observed, gap_fill=gap_fill)
    elif gap_fill == "predict":
        raise ValueError("gap_fill='predict' needs smooth=True (the prediction is the "
                         "Kalman filter's); use 'hold' or 'interpolate' without smoothing")
    else:
        sm = (hold_gaps if gap_fill == "hold" else interpolate_gaps)(boxes, observed)
    size = _infer_size(image_size, frames)
    cam = _resolve_camera(camera, size, hfov_deg)
    if frames is not None:
        frames = _per_frame(frames, n, "frames")
    ids = np.arange(n) if frame_ids is None else np.asarray(frame_ids)
    if ids.shape != (n,):
        raise ValueError(f"frame_ids: expected {n} ids, got shape {ids.shape}")
    if n > 1 and np.issubdtype(ids.dtype, np.number) and not np.all(np.diff(ids) > 0):
        k = int(np.flatnonzero(np.diff(ids) <= 0)[0])
        raise ValueError(f"frame_ids: must increase frame by frame (one row per frame, in "
                         f"order); row {k + 1} has {ids[k + 1]} after {ids[k]}")

    table: dict[str, np.ndarray] = {"frame": ids, "observed": observed,
                                    "x1": sm[:, 0], "y1": sm[:, 1], "x2": sm[:, 2],
                                    "y2": sm[:, 3]}
    mtn = motion_features(sm, cam, tau=tau, method=method, orientation=orientation)
    table.update(zip(MOTION_COLUMNS, mtn.T, strict=True))
    table.update(zip(SPEED_COLUMNS, lateral_speeds(mtn).T, strict=True))
    table.update(zip(SHAPE_COLUMNS, box_shape(boxes, observed, window=tau).T, strict=True))

    if road_masks is not None:
        per_frame = isinstance(road_masks, list | tuple) or (
            isinstance(road_masks, np.ndarray) and road_masks.ndim == 3
            and road_masks.shape[2] not in (1, 3))
        if per_frame:
            masks = [as_mask(m, size, f"road_masks[{t}]")
                     for t, m in enumerate(_per_frame(road_masks, n, "road_masks"))]
        else:
            masks = [as_mask(road_masks, size)] * n
        spa = np.array([spatial_context(masks[t], sm[t]) for t in range(n)])
        table.update(zip(SPATIAL_COLUMNS, spa.T, strict=True))

    def ped_depth() -> np.ndarray:
        if ped_depths is not None:
            d = np.asarray(ped_depths, dtype=float)
            if d.shape != (n,):
                raise ValueError(f"ped_depths: expected shape ({n},), got {d.shape}")
            return d
        if depth_lines is not None:
            return _lines_depth(depth_lines, sm, "pedestrian", depth_on_error)
        return np.asarray(depth_from_height(sm, cam, person_height))

    if vehicles is not None:
        table.update(_ntu_context(sm, _per_frame(vehicles, n, "vehicles"), vehicle_flows,
                                  frames, depth_lines, cam, ped_depth(), vehicle_height,
                                  depth_on_error))

    if ego_labels is not None:
        dep, hot = ego_context(_per_frame(ego_labels, n, "ego_labels"), ped_depth(),
                               ego_encoding)
        cols = EGO_ACTION_COLUMNS if ego_encoding == "actions" else EGO_COLUMNS
        table[cols[0]] = dep
        table.update(zip(cols[1:], hot.T, strict=True))

    if traffic is not None:
        sta = static_context(traffic, n)
        table.update(zip(STATIC_COLUMNS, sta.T, strict=True))
    return pd.DataFrame(table)


def _lines_depth(lines: DepthLines, boxes: np.ndarray, what: str, on_error: str) -> np.ndarray:
    if not isinstance(lines, DepthLines):
        raise TypeError(f"depth_lines: expected DepthLines, got {type(lines).__name__}")
    raw = lines.box_depth(boxes, on_error="nan" if on_error != "raise" else "raise")
    raw = np.atleast_1d(raw)
    bad = np.isnan(raw)
    if bad.any() and on_error == "clip":
        logger.warning("%d %s depth(s) outside the calibrated range %s: clipped", int(bad.sum()),
                       what, lines.depth_range)
        raw = np.atleast_1d(lines.box_depth(boxes, on_error="clip"))
    return raw


def _ntu_context(ped: np.ndarray, vehicles: list, vehicle_flows, frames, depth_lines, cam,
                 ped_dep: np.ndarray, vehicle_height: float, on_error: str) -> dict:
    n = len(ped)
    vboxes, present = [], []
    for t, v in enumerate(vehicles):
        arr = np.asarray(v, dtype=float).reshape(-1, 4)
        keep = ~np.isnan(arr).all(axis=1)  # all-NaN rows: vehicle not visible
        if keep.any():
            as_boxes(arr[keep], f"vehicles[{t}]")
        vboxes.append(arr[keep])
        present.append(keep)
    if vehicle_flows is not None:
        flows = []
        for t, f in enumerate(_per_frame(vehicle_flows, n, "vehicle_flows")):
            f = np.asarray(f, dtype=float).reshape(-1)
            if len(f) != len(present[t]):
                raise ValueError(f"vehicle_flows[{t}]: {len(f)} values for "
                                 f"{len(present[t])} vehicles")
            flows.append(f[present[t]])
    elif frames is not None:
        grays = [to_gray(f, f"frames[{t}]") for t, f in enumerate(frames)]
        flows = [np.zeros(len(vboxes[0]))]  # frame 0: no earlier frame, no motion measured
        for t in range(1, n):
            flows.append(flow_speeds(grays[t - 1], grays[t], vboxes[t], [ped[t]]))
    else:
        raise ValueError("vehicles given without vehicle_flows or frames: nclf / ncrf need the "
                         "vehicles' speed proxies")
    out = np.zeros((n, 4))
    for t in range(n):
        if not np.isfinite(ped_dep[t]):
            out[t] = np.nan  # pedestrian depth unknown (depth_on_error="nan")
            continue
        if len(vboxes[t]) == 0:
            out[t] = (-1.0, -1.0, 0.0, 0.0)
            continue
        if depth_lines is not None:
            vd = _lines_depth(depth_lines, vboxes[t], "vehicle",
                              "nan" if on_error == "clip" else on_error)
        else:
            vd = np.atleast_1d(depth_from_height(vboxes[t], cam, vehicle_height))
        out[t] = vehicle_context(ped[t], vboxes[t], float(ped_dep[t]), vd, flows[t])
    return dict(zip(VEHICLE_COLUMNS, out.T, strict=True))
