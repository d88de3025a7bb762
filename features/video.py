"""Features of every pedestrian track in a video, from per-frame detections.

Detections are MOT-challenge CSV rows ``frame, id, x, y, w, h, score, class`` (no header;
frames numbered from 1; boxes as top-left corner and size in pixels; further columns are
ignored). Rows whose class is in ``ped_classes`` are pedestrians (class -1, used by MOT
detection files that hold only people, counts as a pedestrian), rows in
``vehicle_classes`` vehicles (MOT16: 3 car, 4 bicycle, 5 motorbike, 6 non-motorized
vehicle); tracks are grouped by ``id``.

The calibration file is JSON with optional keys::

    {"camera": {"fx": ..., "fy": ..., "cx": ..., "cy": ...}   # or {"K": [[...]]}
               # or {"hfov_deg": 60} (principal point at the image centre),
     "depth_lines": {"10": [m, c], "20": [m, c], "30": [m, c]},
     "depth_range": [near, far],
     "road_mask": "road.png",          # relative to the calibration file
     "person_height": 1.7, "vehicle_height": 1.5}

The vehicles' speed proxies come from one Farneback flow field per frame (from the
previous frame; 0 in the video's first frame, which has none) over the vehicles' boxes
(:func:`~pystanfldcrf.features.flow.flow_speeds`), with all pedestrian boxes of the frame
excluded.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from pystanfldcrf.atomic import atomic_path

from .camera import Camera
from .depth import DepthLines
from .flow import flow_speeds
from .spatial import as_mask
from .table import track_features

logger = logging.getLogger(__name__)

MOT_COLUMNS = ["frame", "id", "x", "y", "w", "h", "score", "class"]
DEFAULT_PED_CLASSES = (1, -1)
DEFAULT_VEHICLE_CLASSES = (3, 4, 5, 6)


def read_detections(path: str | os.PathLike) -> pd.DataFrame:
    """Read a MOT-challenge detection CSV into columns frame, id, x, y, w, h, score, class."""
    path = Path(path)
    try:
        raw = pd.read_csv(path, header=None, comment="#", skipinitialspace=True)
    except (OSError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"detections {path}: cannot read ({exc})") from exc
    if raw.shape[1] < 6:
        raise ValueError(f"detections {path}: expected columns {MOT_COLUMNS}, got "
                         f"{raw.shape[1]} column(s)")
    raw = raw.iloc[:, :8].copy()
    for k in range(raw.shape[1], 8):
        raw[k] = 1.0 if k == 6 else -1
    raw.columns = MOT_COLUMNS
    num = raw.apply(pd.to_numeric, errors="coerce")
    bad = num.isna().any(axis=1)
    if bad.any():
        row = int(np.argmax(bad.to_numpy()))
        raise ValueError(f"detections {path}: non-numeric value in row {row + 1}: "
                         f"{raw.iloc[row].tolist()}")
    if ((num["w"] <= 0) | (num["h"] <= 0)).any():
        row = int(np.argmax(((num["w"] <= 0) | (num["h"] <= 0)).to_numpy()))
        raise ValueError(f"detections {path}: row {row + 1} has w or h <= 0")
    if (num["frame"] < 1).any():
        raise ValueError(f"detections {path}: frame numbers start at 1")
    for k in ("frame", "id", "class"):
        num[k] = num[k].astype(int)
    return num


def read_calibration(path: str | os.PathLike | None, width: int, height: int,
                     hfov_deg: float = 60.0) -> dict:
    """Camera, depth lines, road mask and heights from a calibration JSON (see the module
    docstring); without a file a camera with ``hfov_deg`` and nothing else."""
    out: dict = {"camera": Camera.from_fov(width, height, hfov_deg), "depth_lines": None,
                 "road_mask": None, "person_height": 1.7, "vehicle_height": 1.5}
    if path is None:
        return out
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"calibration {path}: cannot read JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"calibration {path}: expected a JSON object")
    unknown = set(data) - {"camera", "depth_lines", "depth_range", "road_mask", "person_height",
                           "vehicle_height"}
    if unknown:
        raise ValueError(f"calibration {path}: unknown key(s) {sorted(unknown)}")
    cam = data.get("camera")
    if cam is not None:
        if "K" in cam:
            out["camera"] = Camera.from_matrix(cam["K"])
        elif "hfov_deg" in cam:
            out["camera"] = Camera.from_fov(width, height, float(cam["hfov_deg"]))
        else:
            try:
                out["camera"] = Camera(cam["fx"], cam["fy"], cam["cx"], cam["cy"])
            except KeyError as exc:
                raise ValueError(f"calibration {path}: camera needs fx, fy, cx, cy (or K or "
                                 f"hfov_deg); missing {exc}") from exc
    if data.get("depth_lines") is not None:
        try:
            lines = {float(k): tuple(v) for k, v in data["depth_lines"].items()}
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"calibration {path}: depth_lines must map depths to [m, c]") from exc
        out["depth_lines"] = DepthLines.fit(lines, data.get("depth_range"))
    if data.get("road_mask") is not None:
        mask_path = path.parent / data["road_mask"]
        out["road_mask"] = as_mask(mask_path, (width, height), f"calibration road_mask {mask_path}")
    for k in ("person_height", "vehicle_height"):
        if k in data:
            out[k] = float(data[k])
    return out


def _boxes(df: pd.DataFrame) -> np.ndarray:
    x, y, w, h = (df[k].to_numpy(float) for k in ("x", "y", "w", "h"))
    return np.column_stack([x, y, x + w, y + h])


def video_features(
    video: str | os.PathLike,
    detections: pd.DataFrame,
    calibration: str | os.PathLike | None = None,
    *,
    ped_classes=DEFAULT_PED_CLASSES,
    vehicle_classes=DEFAULT_VEHICLE_CLASSES,
    min_score: float = -np.inf,
    road_mask: str | os.PathLike | None = None,
    mask_pattern: str | None = None,
    hfov_deg: float = 60.0,
    tau: int = 10,
    method: str = "paper",
    min_track_length: int = 1,
    on_frame: Callable[[int], None] | None = None,
) -> pd.DataFrame:
    """Per-frame features of every pedestrian track: one row per (track_id, frame).

    ``mask_pattern`` (e.g. "masks/%06d.png", formatted with the MOT frame number) gives one
    road mask per frame, ``road_mask`` one for the whole video (overriding the
    calibration's). ``on_frame(1)`` is called after each decoded frame (progress bars).
    """
    video = Path(video)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ValueError(f"video {video}: cannot open")
    try:
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        calib = read_calibration(calibration, width, height, hfov_deg)
        dets = detections[detections["score"] >= min_score]
        peds = dets[dets["class"].isin(list(ped_classes))]
        vehs = dets[dets["class"].isin(list(vehicle_classes))]
        ped_by_frame = {f: _boxes(g) for f, g in peds.groupby("frame")}
        veh_by_frame = {f: _boxes(g) for f, g in vehs.groupby("frame")}
        veh_flow: dict[int, np.ndarray] = {}
        last = int(dets["frame"].max()) if len(dets) else 0
        prev = None
        frame_no = 0
        while frame_no < last:
            ok, img = cap.read()
            if not ok:
                break
            frame_no += 1
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            if gray.shape != (height, width):
                raise ValueError(f"video {video}: frame {frame_no} has size {gray.shape[::-1]}")
            if prev is not None and frame_no in veh_by_frame:
                veh_flow[frame_no] = flow_speeds(prev, gray, veh_by_frame[frame_no],
                                                 ped_by_frame.get(frame_no, np.zeros((0, 4))))
            prev = gray
            if on_frame is not None:
                on_frame(1)
    finally:
        cap.release()
    if frame_no < last:
        raise ValueError(f"video {video}: detections reach frame {last} but the video has "
                         f"{frame_no} frame(s)")
    for f in veh_by_frame:  # the video's first frame: no earlier frame, no motion measured
        veh_flow.setdefault(f, np.zeros(len(veh_by_frame[f])))

    static_mask = as_mask(road_mask, (width, height)) if road_mask is not None \
        else calib["road_mask"]
    tables = []
    for track_id, g in peds.groupby("id"):
        g = g.sort_values("frame")
        if g["frame"].duplicated().any():
            raise ValueError(f"detections: track {track_id} has two boxes in frame "
                             f"{int(g['frame'][g['frame'].duplicated()].iloc[0])}")
        frames = np.arange(int(g["frame"].min()), int(g["frame"].max()) + 1)
        if len(frames) < min_track_length:
            continue
        boxes = np.full((len(frames), 4), np.nan)
        idx = g["frame"].to_numpy() - frames[0]
        boxes[idx] = _boxes(g)
        observed = np.zeros(len(frames), bool)
        observed[idx] = True
        vehicles = [veh_by_frame.get(f, np.zeros((0, 4))) for f in frames]
        flows = [veh_flow.get(f, np.zeros(0)) for f in frames]
        if mask_pattern is not None:
            masks = [as_mask(mask_pattern % f, (width, height)) for f in frames]
        else:
            masks = static_mask
        table = track_features(
            boxes, observed, camera=calib["camera"], image_size=(width, height),
            road_masks=masks, vehicles=vehicles, vehicle_flows=flows,
            depth_lines=calib["depth_lines"], frame_ids=frames, tau=tau, method=method,
            person_height=calib["person_height"], vehicle_height=calib["vehicle_height"])
        table.insert(0, "track_id", int(track_id))
        tables.append(table)
    logger.info("video %s: %d frames, %d pedestrian tracks", video, frame_no, len(tables))
    if not tables:
        raise ValueError(f"detections: no pedestrian track (classes {list(ped_classes)}, "
                         f"min score {min_score})")
    return pd.concat(tables, ignore_index=True)


def write_csv_atomic(table: pd.DataFrame, path: str | os.PathLike) -> None:
    """Write ``table`` to ``path`` through a temporary file in the same folder."""
    with atomic_path(path, make_parents=True) as tmp:
        table.to_csv(tmp, index=False)
