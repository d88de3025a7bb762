"""Simulated scenes -> per-frame feature tables, from the cameras' observable outputs only.

:func:`scene_features` builds one table per scene:

- motion (27) and spatial (3) features of the pedestrian from camera A
  (:data:`pystanfldcrf.simulate.NTU_CAMERAS`; both cameras see the pedestrian from about
  20 m, one fixed camera keeps the image direction of a crossing the same in every
  sequence): its noisy detections with missed frames, Kalman smoothing, its intrinsics
  and road mask;
- the NTU vehicle context ``ncl, ncr, nclf, ncrf`` merged from both cameras
  (:mod:`.context`), and each camera's own nearest distances as ``ncl_A, ncr_A, ncl_B,
  ncr_B`` (for the single-frame probe; no system uses them);
- beyond the paper (:data:`pystanfldcrf.features.context.APPROACHING_COLUMNS`, group
  "vta"): the same four numbers of the nearest *approaching* vehicle of each side
  (``ncl_app, ncr_app, nclf_app, ncrf_app``) and each side's time to arrival ``tal, tar``
  (s), from the same detections, depth lines and flow, the direction of travel from the
  vehicles' tracks.

Ground truth of the simulator (world positions, decisions, traffic) never enters a table;
it only defines the sequence type and event frame, as annotations do for real data, and
a few diagnostics kept beside the table (:class:`SceneRecord`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..features import Camera, track_features
from ..features.context import APPROACHING_COLUMNS, VEHICLE_COLUMNS
from ..simulate import CAMERA_NAMES, RoadLayout, Scene, SimulationConfig, simulate_scene
from .context import GAP_FILL, camera_vehicle_offsets, merged_vehicle_context, time_to_arrival

#: the camera whose detections give the pedestrian's motion and spatial features
PEDESTRIAN_CAMERA = 0


def camera_columns(name: str) -> list[str]:
    """The per-camera context columns of camera ``name``: ncl_A, ncr_A (the nearest
    vehicle's distance on each side as that camera alone measures it; its flow is not
    computed, to keep the simulation fast)."""
    return [f"{c}_{name}" for c in VEHICLE_COLUMNS[:2]]


def scene_features(scene: Scene) -> pd.DataFrame:
    """Per-frame features of a rendered scene (see the module docstring)."""
    if any(v.frames is None for v in scene.views):
        raise ValueError(f"scene {scene.kind}/{scene.seed}: the vehicle context needs rendered "
                         "frames (simulate_scene(..., render=True))")
    view = scene.views[PEDESTRIAN_CAMERA]
    cam = view.camera
    table = track_features(view.ped_boxes, view.ped_observed,
                           camera=Camera(cam.fx, cam.fy, cam.cx, cam.cy),
                           road_masks=view.road_mask, gap_fill=GAP_FILL)
    per_camera = [camera_vehicle_offsets(v, scene.fps) for v in scene.views]
    merged = merged_vehicle_context(per_camera)
    for j, c in enumerate(VEHICLE_COLUMNS):
        table[c] = merged[:, j]
    approaching = np.column_stack([merged_vehicle_context(per_camera, vehicles="approaching"),
                                   time_to_arrival(per_camera)])
    for j, c in enumerate(APPROACHING_COLUMNS):
        table[c] = approaching[:, j]
    for name, obs in zip(_names(len(scene.views)), per_camera, strict=True):
        single = merged_vehicle_context([obs], with_flow=False)
        for j, c in enumerate(camera_columns(name)):
            table[c] = single[:, j]
    return table


def _names(n: int) -> list[str]:
    return list(CAMERA_NAMES[:n]) + [str(i) for i in range(len(CAMERA_NAMES), n)]


@dataclass
class SceneRecord:
    """What the experiment keeps of one simulated scene (frames are dropped after the
    features). Fields after ``table`` come from the simulator's ground truth and serve
    diagnostics only."""

    kind: str
    seed: int
    n_frames: int
    event_frame: int
    table: pd.DataFrame
    attempts: int = 1
    observed_fraction: float = 1.0
    margin: float | None = None
    decision_frame: int | None = None
    critical_lane: int | None = None  # lane of the vehicle of smallest margin at the decision
    #: camera name -> was that vehicle in the camera's image at the decision?
    critical_visible: dict[str, bool] = field(default_factory=dict)
    #: (T, 4) the four context numbers computed from the simulator's state for the
    #: *approaching* vehicles only (distance m, speed m/s of the nearest on each side):
    #: a diagnostic ceiling for the probe, never a model input
    true_approaching: np.ndarray | None = None

    @property
    def sid(self) -> str:
        return f"{self.kind}-{self.seed}"


def simulate_one(kind: str, seed: int, sim: SimulationConfig | None = None) -> SceneRecord:
    """Simulate, render and featurise one scene."""
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)  # clip warnings
    scene = simulate_scene(kind, seed, sim, render=True)
    table = scene_features(scene)
    truth = scene.truth
    lane, visible = None, {}
    if truth.critical_vehicle is not None and truth.decision_frame is not None:
        lane = truth.traffic.vehicles[truth.critical_vehicle].lane
        visible = {name: bool(np.isfinite(v.vehicle_boxes[truth.decision_frame,
                                                          truth.critical_vehicle, 0]))
                   for name, v in zip(_names(len(scene.views)), scene.views, strict=True)}
    return SceneRecord(kind, seed, scene.n_frames, scene.event_frame, table, truth.attempts,
                       float(scene.views[PEDESTRIAN_CAMERA].ped_observed.mean()),
                       truth.margin, truth.decision_frame, lane, visible,
                       true_approaching_context(scene))


def true_approaching_context(scene: Scene, layout: RoadLayout | None = None) -> np.ndarray:
    """(T, 4) from the simulator's state (diagnostics only): distance along the road and
    speed of the nearest vehicle approaching the pedestrian from the left (near lane,
    x < pedestrian) and from the right (far lane, x > pedestrian); -1 and 0 without one."""
    layout = layout or RoadLayout()
    truth = scene.truth
    out = np.tile([-1.0, -1.0, 0.0, 0.0], (len(truth.t), 1))
    for v in truth.traffic.vehicles:
        gap = (truth.ped_xy[:, 0] - v.x(truth.t, layout)) * RoadLayout.lane_direction(v.lane)
        side = 0 if v.lane == 0 else 1  # near lane comes from the left (-x), far from the right
        ok = gap > 0
        better = ok & ((out[:, side] < 0) | (gap < out[:, side]))
        out[better, side] = gap[better]
        out[better, 2 + side] = v.speed
    return out


def scene_seeds(n_crossing: int, n_stopping: int, seed: int = 0) -> list[tuple[str, int]]:
    """(kind, seed) of every scene; scene i of a kind has seed ``seed * 100003 + i`` (as
    :func:`pystanfldcrf.simulate.simulate_dataset`)."""
    return [(k, seed * 100003 + i)
            for k, count in (("crossing", n_crossing), ("stopping", n_stopping))
            for i in range(count)]


def simulate_records(todo: list[tuple[str, int]], sim: SimulationConfig | None = None,
                     jobs: int = 1, progress: Callable[[int], Any] | None = None
                     ) -> list[SceneRecord]:
    """Simulate, render and featurise the scenes ``todo`` in order (``jobs`` processes)."""
    bar = progress(len(todo)) if progress else None
    records: list[SceneRecord] = []
    try:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for fut in [pool.submit(simulate_one, k, s, sim) for k, s in todo]:
                    records.append(fut.result())
                    if bar:
                        bar.update(1)
        else:
            for k, s in todo:
                records.append(simulate_one(k, s, sim))
                if bar:
                    bar.update(1)
    finally:
        if bar:
            bar.close()
    return records


__all__ = ["PEDESTRIAN_CAMERA", "SceneRecord", "camera_columns", "scene_features",
           "scene_seeds", "simulate_one", "simulate_records"]
