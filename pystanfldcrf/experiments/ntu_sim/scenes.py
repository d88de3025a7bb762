"""Simulated scenes -> per-frame feature tables, from the cameras' observable outputs only.

:func:`scene_features` builds one table per scene:

- motion (27) and spatial (3) features of the pedestrian from camera A
  (:data:`pystanfldcrf.simulator.NTU_CAMERAS`; both cameras see the pedestrian from about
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

Online (:class:`FeatureConstruction`, the defaults): every feature of frame t reads frames
up to t only. A scene's *sequence* starts at camera A's first detection of the pedestrian
(:data:`SEQUENCE_START`): an online system cannot track a pedestrian it has not detected, so
the frames before belong to no sequence (they are neither trained on nor scored), and the
track's Kalman filter, its first motion window and the vehicle context all start there.
(With the default cameras every scene starts with a detection - the simulator starts
random misses after frame 0 and no vehicle occludes the pedestrian there - so this cuts
nothing in them; it matters for other cameras or views.) Missed boxes are the filter's
prediction, frame 0's vehicle speed proxy is 0 (:mod:`.context`).
:data:`OFFLINE_CONSTRUCTION` (``pystanfldcrf demo --offline-features``) reads later frames:
missed boxes interpolated towards the next detection, frame 0's flow from frame 1,
sequences from frame 0. The systems' features and settings, and the studies that chose
them: reports/simulated/README.md.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pystanfldcrf.features import GAP_FILLS, Camera, track_features
from pystanfldcrf.features.context import APPROACHING_COLUMNS, VEHICLE_COLUMNS
from pystanfldcrf.simulator import CAMERA_NAMES, RoadLayout, Scene, SimulationConfig, simulate_scene
from pystanfldcrf.simulator.behaviour import crossing_margin

from .context import (
    FIRST_FLOW,
    FIRST_FLOWS,
    NTU_GAP_FILL,
    camera_vehicle_offsets,
    merged_vehicle_context,
    time_to_arrival,
)
from .kerb import pedestrian_traffic_features

logger = logging.getLogger(__name__)

#: the camera whose detections give the pedestrian's motion and spatial features
PEDESTRIAN_CAMERA = 0
#: where a scene's sequence starts: "detection", camera A's first detection of the
#: pedestrian (online; frames before it belong to no sequence, and each camera measures
#: the vehicles only from its own first detection), or "scene", the scene's frame 0
#: (frames before the first detection then repeat the first detected box, a later frame's)
SEQUENCE_START = "detection"
SEQUENCE_STARTS = ("detection", "scene")


@dataclass(frozen=True)
class FeatureConstruction:
    """How a scene's observations become its sequence's features (the defaults read no
    later frame; see the module docstring): ``gap_fill`` of the pedestrian's missed boxes
    (``smooth_track``'s), ``track_start`` (:data:`SEQUENCE_STARTS`) and ``first_flow``, frame
    0's vehicle speed proxy (:data:`pystanfldcrf.experiments.ntu_sim.context.FIRST_FLOWS`)."""

    gap_fill: str = NTU_GAP_FILL
    track_start: str = SEQUENCE_START
    first_flow: str = FIRST_FLOW

    def __post_init__(self) -> None:
        for name, value, allowed in (("gap_fill", self.gap_fill, GAP_FILLS),
                                     ("track_start", self.track_start, SEQUENCE_STARTS),
                                     ("first_flow", self.first_flow, FIRST_FLOWS)):
            if value not in allowed:
                raise ValueError(f"FeatureConstruction.{name} must be one of {allowed}, "
                                 f"got {value!r}")

    @property
    def online(self) -> bool:
        """True when no feature of frame t reads a later frame."""
        return (self.gap_fill != "interpolate" and self.track_start == "detection"
                and self.first_flow == "zero")

    def fingerprint_parts(self) -> dict[str, str]:
        """The choices that differ from :data:`OFFLINE_CONSTRUCTION` (added to a system's
        fingerprint; :data:`OFFLINE_CONSTRUCTION` adds none)."""
        return {k: v for k, v in dataclasses.asdict(self).items()
                if v != getattr(OFFLINE_CONSTRUCTION, k)}


#: the construction of ``demo --offline-features``: it reads later frames (the frame of the
#: next detection, frame 1 for frame 0's flow)
OFFLINE_CONSTRUCTION = FeatureConstruction(gap_fill="interpolate", track_start="scene",
                                           first_flow="next")


def sequence_start(scene: Scene, track_start: str | None = None) -> int:
    """The scene frame the sequence of ``scene`` starts at (``track_start``: default
    :data:`SEQUENCE_START`); ValueError when camera A never detects the pedestrian or only at
    or after the event (no frame of the sequence would precede it)."""
    track_start = SEQUENCE_START if track_start is None else track_start
    if track_start not in SEQUENCE_STARTS:
        raise ValueError(f"track_start must be one of {SEQUENCE_STARTS}, got {track_start!r}")
    observed = np.asarray(scene.views[PEDESTRIAN_CAMERA].ped_observed, bool)
    who = f"scene {scene.kind}/{scene.seed}"
    if not observed.any():
        raise ValueError(f"{who}: camera {_names(len(scene.views))[PEDESTRIAN_CAMERA]} never "
                         "detects the pedestrian (ped_observed is all False): no sequence")
    if track_start == "scene":
        return 0
    start = int(np.argmax(observed))
    if start >= scene.event_frame:
        raise ValueError(f"{who}: the pedestrian is first detected at frame {start}, not "
                         f"before the event at frame {scene.event_frame}: no sequence")
    return start


def cut_scene(scene: Scene, start: int) -> Scene:
    """``scene`` from frame ``start`` on (every camera's observations and frames, the
    ground truth's per-frame arrays; event and decision frames counted from ``start``, the
    decision negative when it precedes it)."""
    if start == 0:
        return scene
    if not 0 < start < scene.n_frames:
        raise ValueError(f"start: expected a frame in 0..{scene.n_frames - 1}, got {start}")
    views = [dataclasses.replace(
        v, ped_boxes=v.ped_boxes[start:], ped_observed=v.ped_observed[start:],
        vehicle_boxes=v.vehicle_boxes[start:],
        frames=None if v.frames is None else v.frames[start:]) for v in scene.views]
    truth = scene.truth
    if truth is not None:
        truth = dataclasses.replace(
            truth, t=truth.t[start:], ped_xy=truth.ped_xy[start:],
            ped_speed=truth.ped_speed[start:],
            decision_frame=None if truth.decision_frame is None
            else truth.decision_frame - start)
    return dataclasses.replace(scene, event_frame=scene.event_frame - start, views=views,
                               truth=truth)


def camera_columns(name: str) -> list[str]:
    """The per-camera context columns of camera ``name``: ncl_A, ncr_A (the nearest
    vehicle's distance on each side as that camera alone measures it; its flow is not
    computed, to keep the simulation fast)."""
    return [f"{c}_{name}" for c in VEHICLE_COLUMNS[:2]]


def scene_features(scene: Scene, construction: FeatureConstruction | None = None
                   ) -> pd.DataFrame:
    """Per-frame features of the sequence of a rendered scene (see the module docstring):
    one row per frame from the sequence's first frame (:func:`sequence_start`; ``frame``
    counts from it), built by ``construction`` (default: the online
    :class:`FeatureConstruction`)."""
    how = FeatureConstruction() if construction is None else construction
    if any(v.frames is None for v in scene.views):
        raise ValueError(f"scene {scene.kind}/{scene.seed}: the vehicle context needs rendered "
                         "frames (simulate_scene(..., render=True))")
    scene = cut_scene(scene, sequence_start(scene, how.track_start))
    view = scene.views[PEDESTRIAN_CAMERA]
    cam = view.camera
    table = track_features(view.ped_boxes, view.ped_observed,
                           camera=Camera(cam.fx, cam.fy, cam.cx, cam.cy),
                           road_masks=view.road_mask, gap_fill=how.gap_fill)
    per_camera = [camera_vehicle_offsets(v, scene.fps, gap_fill=how.gap_fill,
                                         start=how.track_start, first_flow=how.first_flow)
                  for v in scene.views]
    merged = merged_vehicle_context(per_camera)
    for j, c in enumerate(VEHICLE_COLUMNS):
        table[c] = merged[:, j]
    approaching = np.column_stack([merged_vehicle_context(per_camera, vehicles="approaching"),
                                   time_to_arrival(per_camera)])
    for j, c in enumerate(APPROACHING_COLUMNS):
        table[c] = approaching[:, j]
    ped = pedestrian_traffic_features(per_camera[PEDESTRIAN_CAMERA].ped, cam, view.road_mask,
                                      scene.fps, per_camera)
    for c in ped.columns:
        table[c] = ped[c].to_numpy()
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
    n_frames: int  # frames of the sequence (from its first frame, ``first_frame``)
    event_frame: int  # frame of the sequence (as every index below)
    table: pd.DataFrame
    attempts: int = 1
    observed_fraction: float = 1.0
    margin: float | None = None
    decision_frame: int | None = None  # negative: before the sequence's first frame
    critical_lane: int | None = None  # lane of the vehicle of smallest margin at the decision
    #: camera name -> was that vehicle in the camera's image at the decision?
    critical_visible: dict[str, bool] = field(default_factory=dict)
    #: (T, 4) the four context numbers computed from the simulator's state for the
    #: *approaching* vehicles only (distance m, speed m/s of the nearest on each side):
    #: a diagnostic ceiling for the probe, never a model input
    true_approaching: np.ndarray | None = None
    #: the scene frame the sequence starts at (camera A's first detection, or 0)
    first_frame: int = 0
    #: (T, 2) the pedestrian's true time to the kerb walking on (s) and the true smallest
    #: safety margin of the behaviour rule if they decided now (s, clipped to [-10, 10]):
    #: diagnostic ceilings (:func:`true_kerb_margin`), never model inputs
    true_kerb_margin: np.ndarray | None = None

    @property
    def sid(self) -> str:
        return f"{self.kind}-{self.seed}"


def simulate_one(kind: str, seed: int, sim: SimulationConfig | None = None,
                 construction: FeatureConstruction | None = None) -> SceneRecord:
    """Simulate, render and featurise one scene."""
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)  # clip warnings
    return scene_record(simulate_scene(kind, seed, sim, render=True), construction)


def scene_record(scene: Scene, construction: FeatureConstruction | None = None
                 ) -> SceneRecord:
    """The :class:`SceneRecord` of a rendered scene: its sequence (from
    :func:`sequence_start`), the sequence's features and the diagnostics."""
    c = FeatureConstruction() if construction is None else construction
    truth = scene.truth
    lane, visible = None, {}
    if truth.critical_vehicle is not None and truth.decision_frame is not None:
        lane = truth.traffic.vehicles[truth.critical_vehicle].lane
        visible = {name: bool(np.isfinite(v.vehicle_boxes[truth.decision_frame,
                                                          truth.critical_vehicle, 0]))
                   for name, v in zip(_names(len(scene.views)), scene.views, strict=True)}
    start = sequence_start(scene, c.track_start)
    if start:
        logger.info("scene %s/%s: the sequence starts at the first detection, frame %d",
                    scene.kind, scene.seed, start)
    seq = cut_scene(scene, start)
    table = scene_features(seq, c)
    truth = seq.truth
    return SceneRecord(scene.kind, scene.seed, seq.n_frames, seq.event_frame, table,
                       truth.attempts, float(seq.views[PEDESTRIAN_CAMERA].ped_observed.mean()),
                       truth.margin, truth.decision_frame, lane, visible,
                       true_approaching_context(seq), start, true_kerb_margin(seq))


def true_kerb_margin(scene: Scene, layout: RoadLayout | None = None) -> np.ndarray:
    """(T, 2) from the simulator's state (diagnostics only): the pedestrian's time to the
    kerb at their walking speed (0 on the road) and the smallest safety margin of
    :func:`pystanfldcrf.simulator.behaviour.crossing_margin` were they to decide at that
    frame (clipped to [-10, 10] s; 10 without a vehicle that counts)."""
    layout = layout or RoadLayout()
    truth = scene.truth
    dist = np.maximum(-truth.ped_xy[:, 1], 0.0)
    ttk = np.clip(dist / truth.walk_speed, 0.0, 10.0)
    margin = np.array([crossing_margin(truth.traffic, layout, float(t), float(t + k),
                                       truth.walk_speed) for t, k in zip(truth.t, ttk,
                                                                         strict=True)])
    return np.column_stack([ttk, np.clip(margin, -10.0, 10.0)])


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
    :func:`pystanfldcrf.simulator.simulate_dataset`)."""
    return [(k, seed * 100003 + i)
            for k, count in (("crossing", n_crossing), ("stopping", n_stopping))
            for i in range(count)]


def simulate_records(todo: list[tuple[str, int]], sim: SimulationConfig | None = None,
                     jobs: int = 1, progress: Callable[[int], Any] | None = None,
                     construction: FeatureConstruction | None = None) -> list[SceneRecord]:
    """Simulate, render and featurise the scenes ``todo`` in order (``jobs`` processes;
    ``construction``: :func:`scene_features`')."""
    bar = progress(len(todo)) if progress else None
    records: list[SceneRecord] = []
    try:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for fut in [pool.submit(simulate_one, k, s, sim, construction)
                            for k, s in todo]:
                    records.append(fut.result())
                    if bar:
                        bar.update(1)
        else:
            for k, s in todo:
                records.append(simulate_one(k, s, sim, construction))
                if bar:
                    bar.update(1)
    finally:
        if bar:
            bar.close()
    cut = [r for r in records if r.first_frame]
    if cut:
        logger.info("%d of %d sequences start after their scene's frame 0 (at camera A's "
                    "first detection), %d frames before them left out", len(cut),
                    len(records), sum(r.first_frame for r in cut))
    return records


__all__ = ["OFFLINE_CONSTRUCTION", "PEDESTRIAN_CAMERA", "SEQUENCE_START", "SEQUENCE_STARTS",
           "FeatureConstruction", "SceneRecord", "camera_columns", "cut_scene",
           "scene_features", "scene_record", "scene_seeds", "sequence_start", "simulate_one",
           "simulate_records"]
