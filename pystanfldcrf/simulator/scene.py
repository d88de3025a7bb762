"""One simulated scene: a pedestrian near the kerb, traffic, and what a camera sees of it.

:func:`simulate_scene` draws a scene of a requested type from a seed. The type is the
*outcome* of the behaviour rule (:mod:`.behaviour`), not a label pasted on: a pedestrian
walking towards the kerb decides, ``look_ahead`` seconds before reaching it, whether to
cross or stop from the approaching vehicles; scenes are drawn from the seed's random stream
until the rule produces the requested type (the number of draws is recorded).

Types and their event instants (frame indices, first frame at which the new behaviour holds):

- ``crossing``: walks throughout and crosses; event = first frame with the pedestrian's
  centre on the road (y >= 0), i.e. stepping onto the road.
- ``stopping``: walks, decelerates and stands at the kerb; event = first frame at rest
  (speed exactly 0 from then on). The sequence ends before any restart.
- ``starting``: stands at the kerb while the gap is refused, then starts when the rule
  accepts a gap (after a reaction time); event = first frame with the pedestrian moving.
- ``standing``: stands near the kerb throughout with no intention to cross; event = the
  critical point, defined as the frame at which the approaching vehicle nearest in time
  passes the crossing line (the moment a crossing would be most dangerous), or the middle of
  the admissible range when no vehicle passes.

Observable outputs (what the features may use): pixel boxes of the pedestrian with a
per-frame ``observed`` mask (detection noise, misses, occlusion by nearer vehicles), pixel
boxes of the visible vehicles, the road mask, the depth-line calibration and the camera
intrinsics, and optionally rendered frames. Everything else lives in ``Scene.truth``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .behaviour import GapAcceptance, vehicle_margins
from .camera import SceneCamera, cuboid_corners, project_box, road_depth_lines
from .pedestrian import Gait, integrate, starting, stopping, walking
from .render import (
    draw_object,
    finish_frame,
    noise_bank,
    object_texture,
    render_background,
    road_mask,
)
from .world import RoadLayout, Traffic, TrafficConfig, sample_traffic

logger = logging.getLogger(__name__)

KINDS = ("crossing", "stopping", "starting", "standing")

#: The two static cameras of the NTU-style set-up, both on 7 m poles 7.5 m behind the near
#: kerb, 20 m either side of the crossing (crossing_x = 20), each looking along the road
#: towards the crossing and past it: camera "A" (x = 0, looking towards +x) sees the
#: pedestrian and the far-lane traffic approaching from +x over about 100 m; camera "B"
#: (x = 40, looking towards -x) sees the pedestrian and the near-lane traffic approaching
#: from -x. Traffic in each lane approaches from behind one camera and towards the other.
NTU_CAMERAS: tuple[SceneCamera, ...] = (
    SceneCamera(position=(0.0, -7.5, 7.0), yaw_deg=20.0, pitch_deg=16.0),
    SceneCamera(position=(40.0, -7.5, 7.0), yaw_deg=160.0, pitch_deg=16.0),
)
#: names of the cameras of NTU_CAMERAS in reports
CAMERA_NAMES: tuple[str, ...] = ("A", "B")


@dataclass(frozen=True)
class SimulationConfig:
    """Settings of the simulator (seconds, metres, pixels)."""

    fps: float = 15.0
    # seconds of sequence before the event (walking: when the kerb would be reached) and
    # after it; with these, sequences average the paper's NTU length (9,276 frames for 70
    # sequences, about 132 per sequence at 15 fps)
    pre_event: tuple[float, float] = (6.0, 8.0)
    post_event: tuple[float, float] = (1.5, 2.0)
    walk_speed: tuple[float, float] = (1.1, 1.7)
    look_ahead: tuple[float, float] = (1.6, 2.6)  # decision this long before the kerb
    decel_duration: tuple[float, float] = (0.5, 1.0)
    accel_duration: tuple[float, float] = (0.5, 0.9)
    reaction_time: tuple[float, float] = (0.3, 0.8)
    rest_position: tuple[float, float] = (-0.9, -0.25)  # y where waiting pedestrians stand
    crossing_offset: tuple[float, float] = (-2.0, 2.0)  # pedestrian x around crossing_x
    box_noise: float = 0.02  # detection noise sd, fraction of the box height
    miss_rate: float = 0.01  # per-frame probability that a detection gap starts
    max_miss_length: int = 4
    occlusion_overlap: float = 0.5  # ped hidden when a nearer vehicle covers this fraction
    min_vehicle_visible: float = 0.3  # keep a clipped vehicle box if this fraction is inside
    max_attempts: int = 500
    # Distances (m along the road from the camera's foot) of the calibration lines marked
    # across the road. The paper's 10/20/30 m leave the exponential depth-line model unable
    # to place anything beyond about 30 m with this camera (relevant vehicles are up to
    # ~80 m away), so the simulated surveyor marks 10, 40 and 80 m.
    depth_line_distances: tuple[float, float, float] = (10.0, 40.0, 80.0)
    layout: RoadLayout = field(default_factory=RoadLayout)
    #: the static cameras (see :data:`NTU_CAMERAS`); the first one also gives
    #: ``Scene.camera`` and the other single-camera attributes of a scene
    cameras: tuple[SceneCamera, ...] = field(default_factory=lambda: NTU_CAMERAS)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    rule: GapAcceptance = field(default_factory=GapAcceptance)

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ValueError("SimulationConfig.cameras: at least one camera is needed")

    @property
    def camera(self) -> SceneCamera:
        """The first camera."""
        return self.cameras[0]

    @property
    def substeps(self) -> int:
        return 10


@dataclass
class GroundTruth:
    """What only the simulator knows (never an input of the features)."""

    t: np.ndarray  # (T,) seconds
    ped_xy: np.ndarray  # (T, 2) world position of the pedestrian's centre on the ground
    ped_speed: np.ndarray  # (T,) m/s along +y
    traffic: Traffic
    walk_speed: float
    critical_gap: float
    decision_frame: int | None  # frame of the cross/stop (or start) decision
    margin: float | None  # safety margin at the decision (s)
    critical_vehicle: int | None  # index in traffic.vehicles of the smallest margin
    attempts: int  # draws of the random stream needed for the requested type


@dataclass
class CameraView:
    """What one static camera observes of a scene (the observable outputs)."""

    camera: SceneCamera
    ped_boxes: np.ndarray  # (T, 4) [x1, y1, x2, y2] pixels, NaN where not observed
    ped_observed: np.ndarray  # (T,) bool
    vehicle_boxes: np.ndarray  # (T, V, 4) pixels, NaN where vehicle v is not visible
    road_mask: np.ndarray  # (H, W) bool
    depth_lines: dict[float, tuple[float, float]]  # depth (m) -> (m, c) of y = m x + c
    frames: np.ndarray | None = None  # (T, H, W) uint8 grey frames when rendered

    def vehicles_at(self, frame: int) -> np.ndarray:
        """(n, 4) boxes of the vehicles visible at ``frame``."""
        boxes = self.vehicle_boxes[frame]
        return boxes[~np.isnan(boxes[:, 0])]


def _first_view(name: str) -> property:
    """A read-only attribute of a :class:`Scene`: that of its first camera's view."""
    return property(lambda self: getattr(self.views[0], name),
                    doc=f"``views[0].{name}`` (the first camera's).")


@dataclass
class Scene:
    """A simulated sequence and what each camera observes of it.

    ``views[c]`` is camera ``c`` of :attr:`SimulationConfig.cameras`; the attributes
    ``camera``, ``ped_boxes``, ``ped_observed``, ``vehicle_boxes``, ``road_mask``,
    ``depth_lines``, ``frames`` and :meth:`vehicles_at` are those of the first camera.
    """

    kind: str
    seed: int
    fps: float
    event_frame: int
    views: list[CameraView]
    truth: GroundTruth

    @property
    def view(self) -> CameraView:
        return self.views[0]

    camera = _first_view("camera")
    ped_boxes = _first_view("ped_boxes")
    ped_observed = _first_view("ped_observed")
    vehicle_boxes = _first_view("vehicle_boxes")
    road_mask = _first_view("road_mask")
    depth_lines = _first_view("depth_lines")
    frames = _first_view("frames")

    @property
    def n_frames(self) -> int:
        return int(self.view.ped_boxes.shape[0])

    def vehicles_at(self, frame: int) -> np.ndarray:
        """(n, 4) boxes of the vehicles visible to the first camera at ``frame``."""
        return self.view.vehicles_at(frame)


# --------------------------------------------------------------------------- behaviour

@dataclass
class _Track:
    kind: str
    t_fine: np.ndarray
    y_fine: np.ndarray
    speed_fine: np.ndarray
    event_time: float
    end_time: float
    decision_time: float | None
    margin: float | None
    critical: int | None
    gait: Gait
    critical_gap: float
    traffic: Traffic


def _draw_gait(rng: np.random.Generator, cfg: SimulationConfig) -> Gait:
    return Gait(speed=float(rng.uniform(*cfg.walk_speed)), amp=float(rng.uniform(0.03, 0.08)),
                freq=float(rng.uniform(1.6, 2.1)), phase=float(rng.uniform(0, 2 * math.pi)))


def _fine_grid(cfg: SimulationConfig, t_max: float) -> np.ndarray:
    n = int(math.ceil(t_max * cfg.fps * cfg.substeps)) + 1
    return np.arange(n) / (cfg.fps * cfg.substeps)


def _smallest_margin(traffic: Traffic, cfg: SimulationConfig, t_now: float, t_kerb: float,
                     speed: float) -> tuple[float, int | None]:
    margins = vehicle_margins(traffic, cfg.layout, t_now, t_kerb, speed)
    if not margins:
        return math.inf, None
    critical = min(margins, key=margins.__getitem__)
    return margins[critical], critical


def _walking_candidate(rng: np.random.Generator, cfg: SimulationConfig) -> _Track | None:
    """A pedestrian walking to the kerb who crosses or stops by the gap-acceptance rule."""
    gait = _draw_gait(rng, cfg)
    g_star = cfg.rule.draw_critical_gap(rng)
    t_kerb = float(rng.uniform(*cfg.pre_event))  # when they would reach the kerb walking on
    look = float(rng.uniform(*cfg.look_ahead))
    post = float(rng.uniform(*cfg.post_event))
    t_max = t_kerb + 1.0 + post + 0.5
    t = _fine_grid(cfg, t_max)
    traffic = sample_traffic(rng, -15.0, t_max + 30.0, cfg.traffic)
    v_walk = walking(t, gait)
    y_walk = integrate(t, v_walk)
    y_walk -= np.interp(t_kerb, t, y_walk)
    t_dec = t_kerb - look
    predicted_kerb = t_dec + float(-np.interp(t_dec, t, y_walk)) / gait.speed
    margin, critical = _smallest_margin(traffic, cfg, t_dec, predicted_kerb, gait.speed)
    crosses = cfg.rule.decide(margin, g_star, rng)
    decel = float(rng.uniform(*cfg.decel_duration))
    y_rest = float(rng.uniform(*cfg.rest_position))
    if crosses:
        kind, speed, y = "crossing", v_walk, y_walk
        event_time = float(t[np.argmax(y >= 0.0)])
    else:
        # Start decelerating where the remaining walk (about speed * decel / 2) ends at y_rest.
        t_decel = float(np.interp(y_rest - gait.speed * decel / 2.0, y_walk, t))
        t_decel = max(t_decel, t_dec + 0.3)
        speed = stopping(t, gait, t_decel, decel)
        y = integrate(t, speed) + y_walk[0]
        if y[-1] >= 0.0:
            return None
        kind, event_time = "stopping", t_decel + decel
    end_time = event_time + post
    if end_time > t[-1]:
        return None
    return _Track(kind, t, y, speed, event_time, end_time, t_dec, margin, critical, gait,
                  g_star, traffic)


def _starting_candidate(rng: np.random.Generator, cfg: SimulationConfig) -> _Track | None:
    """A pedestrian waiting at the kerb who starts when the rule accepts a gap."""
    gait = _draw_gait(rng, cfg)
    g_star = cfg.rule.draw_critical_gap(rng)
    y_rest = float(rng.uniform(*cfg.rest_position))
    accel = float(rng.uniform(*cfg.accel_duration))
    reaction = float(rng.uniform(*cfg.reaction_time))
    post = float(rng.uniform(*cfg.post_event))
    noise = float(rng.normal(0.0, cfg.rule.noise_sd))
    lo, hi = cfg.pre_event
    t_max = hi + post + 1.0
    traffic = sample_traffic(rng, -15.0, t_max + 30.0, cfg.traffic)
    decision = None
    margin, critical = None, None
    for k in range(int(hi * cfg.fps) + 1):
        t_now = k / cfg.fps
        kerb = t_now + reaction + accel / 2.0 + (-y_rest) / gait.speed
        margin, critical = _smallest_margin(traffic, cfg, t_now, kerb, gait.speed)
        if margin + noise > g_star:
            decision = t_now
            break
    if decision is None or decision == 0.0:
        return None  # never accepts in time, or would not have been waiting at all
    t_start = decision + reaction
    if not lo <= t_start <= hi:
        return None
    t = _fine_grid(cfg, t_max)
    speed = starting(t, gait, t_start, accel)
    y = integrate(t, speed) + y_rest
    end_time = t_start + post
    return _Track("starting", t, y, speed, t_start, end_time, decision, margin, critical, gait,
                  g_star, traffic)


def _standing_candidate(rng: np.random.Generator, cfg: SimulationConfig) -> _Track | None:
    """A pedestrian standing near the kerb with no intention to cross."""
    gait = _draw_gait(rng, cfg)
    y_rest = float(rng.uniform(-2.0, cfg.rest_position[1]))
    post = float(rng.uniform(*cfg.post_event))
    lo, hi = cfg.pre_event
    t_max = hi + post + 1.0
    traffic = sample_traffic(rng, -15.0, t_max + 30.0, cfg.traffic)
    arrivals = [v.arrival for v in traffic.vehicles if lo <= v.arrival <= hi]
    event_time = min(arrivals) if arrivals else 0.5 * (lo + hi)
    t = _fine_grid(cfg, t_max)
    speed = np.zeros_like(t)
    y = np.full_like(t, y_rest)
    return _Track("standing", t, y, speed, event_time, event_time + post, None, None, None,
                  gait, cfg.rule.draw_critical_gap(rng), traffic)


def _draw_track(kind: str, rng: np.random.Generator, cfg: SimulationConfig) -> tuple[_Track, int]:
    for attempt in range(1, cfg.max_attempts + 1):
        if kind in ("crossing", "stopping"):
            track = _walking_candidate(rng, cfg)
        elif kind == "starting":
            track = _starting_candidate(rng, cfg)
        else:
            track = _standing_candidate(rng, cfg)
        if track is not None and track.kind == kind:
            return track, attempt
    raise RuntimeError(f"no {kind!r} scene after {cfg.max_attempts} draws; the traffic and "
                       "behaviour settings make this type too rare")


# --------------------------------------------------------------------------- observation

def _ped_corners(xy: np.ndarray, height: float, shoulders: float, depth: float) -> np.ndarray:
    # The pedestrian faces +y: shoulders along x, stride along y.
    return cuboid_corners((float(xy[0]), float(xy[1])), shoulders, depth, height)


def _noisy_box(rng: np.random.Generator, box: np.ndarray, sd_frac: float, w: int,
               h: int) -> np.ndarray:
    cx, cy = (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0
    bw, bh = box[2] - box[0], box[3] - box[1]
    sd = sd_frac * bh
    cx, cy = cx + rng.normal(0, sd), cy + rng.normal(0, sd)
    bw = max(bw + rng.normal(0, sd), 2.0)
    bh = max(bh + rng.normal(0, sd), 2.0)
    out = np.array([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2])
    out[[0, 2]] = np.clip(out[[0, 2]], 0.0, w - 1.0)
    out[[1, 3]] = np.clip(out[[1, 3]], 0.0, h - 1.0)
    return out


def _clip_visible(box: np.ndarray | None, w: int, h: int,
                  min_fraction: float) -> np.ndarray | None:
    if box is None:
        return None
    area = (box[2] - box[0]) * (box[3] - box[1])
    c = np.array([max(box[0], 0.0), max(box[1], 0.0), min(box[2], w - 1.0),
                  min(box[3], h - 1.0)])
    if c[2] - c[0] < 3 or c[3] - c[1] < 3:
        return None
    if (c[2] - c[0]) * (c[3] - c[1]) < min_fraction * area:
        return None
    return c


def _overlap_fraction(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of box ``a`` covered by box ``b``."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    return float(iw * ih / ((a[2] - a[0]) * (a[3] - a[1])))


def simulate_scene(kind: str, seed: int, config: SimulationConfig | None = None, *,
                   render: bool = False) -> Scene:
    """Simulate one scene of type ``kind`` (one of :data:`KINDS`), deterministic from ``seed``.

    Every camera of ``config.cameras`` observes the scene (``Scene.views``, in that order)
    with its own detection noise, misses and occlusions. With ``render=True`` the grey
    frames of every camera are drawn too (``CameraView.frames``).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    cfg = config or SimulationConfig()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), KINDS.index(kind)]))
    track, attempts = _draw_track(kind, rng, cfg)
    layout = cfg.layout
    n = int(math.floor(track.end_time * cfg.fps)) + 1
    idx = np.arange(n) * cfg.substeps
    t = track.t_fine[idx]
    y = track.y_fine[idx]
    speed = track.speed_fine[idx]
    moving = np.clip(speed / track.gait.speed, 0.0, 1.5)
    x0 = layout.crossing_x + float(rng.uniform(*cfg.crossing_offset))
    sway = 0.03 * np.sin(math.pi * track.gait.freq * t + track.gait.phase) * moving
    ped_xy = np.stack([x0 + sway, y], axis=1)
    body_h = float(np.clip(rng.normal(1.7, 0.07), 1.5, 1.95))
    shoulders = float(rng.uniform(0.42, 0.55))
    stride = 0.3 + 0.35 * np.abs(np.sin(math.pi * track.gait.freq * t + track.gait.phase)) \
        * moving
    ped_corners = [_ped_corners(ped_xy[k], body_h, shoulders, float(stride[k]))
                   for k in range(n)]

    event_frame = int(np.searchsorted(t, track.event_time - 1e-9))
    if kind == "crossing":
        event_frame = int(np.argmax(y >= 0.0))
    decision_frame = None if track.decision_time is None else \
        int(np.searchsorted(t, track.decision_time - 1e-9))

    views = [_observe(cam, cfg, rng, track.traffic, t, ped_xy, ped_corners, render, int(seed))
             for cam in cfg.cameras]
    truth = GroundTruth(t=t, ped_xy=ped_xy, ped_speed=speed, traffic=track.traffic,
                        walk_speed=track.gait.speed, critical_gap=track.critical_gap,
                        decision_frame=decision_frame, margin=track.margin,
                        critical_vehicle=track.critical, attempts=attempts)
    return Scene(kind=kind, seed=int(seed), fps=cfg.fps, event_frame=event_frame, views=views,
                 truth=truth)


def _observe(cam: SceneCamera, cfg: SimulationConfig, rng: np.random.Generator,
             traffic: Traffic, t: np.ndarray, ped_xy: np.ndarray,
             ped_corners: list[np.ndarray], render: bool, seed: int) -> CameraView:
    """What one camera sees of the scene: noisy boxes, misses, occlusions, frames."""
    layout = cfg.layout
    width, height = cam.width, cam.height
    n = len(t)
    vehicles = traffic.vehicles
    veh_true = np.full((n, len(vehicles), 4), np.nan)
    veh_depth = np.full((n, len(vehicles)), np.nan)
    veh_hull: list[list[np.ndarray | None]] = [[None] * len(vehicles) for _ in range(n)]
    for j, v in enumerate(vehicles):
        xs = v.x(t, layout)
        yc = layout.lane_centre(v.lane)
        corners = cuboid_corners((0.0, yc), v.length, v.width, v.height)
        corners = corners[None, :, :] + np.stack([xs, np.zeros(n), np.zeros(n)], 1)[:, None, :]
        uv, z = cam.project(corners)
        depth = cam.to_camera(np.stack([xs, np.full(n, yc), np.zeros(n)], 1))[:, 2]
        for k in np.flatnonzero(np.all(z > 0.5, axis=1)):
            full = np.array([uv[k, :, 0].min(), uv[k, :, 1].min(), uv[k, :, 0].max(),
                             uv[k, :, 1].max()])
            box = _clip_visible(full, width, height, cfg.min_vehicle_visible)
            if box is None:
                continue
            veh_true[k, j] = box
            veh_depth[k, j] = depth[k]
            if render:
                veh_hull[k][j] = uv[k]

    ped_true = np.empty((n, 4))
    ped_depth = np.empty(n)
    ped_hulls = []
    for k in range(n):
        box = project_box(cam, ped_corners[k])
        if box is None:
            raise RuntimeError("the pedestrian is behind the camera; check the camera pose")
        ped_true[k] = box
        ped_depth[k] = float(cam.to_camera(np.array([*ped_xy[k], 0.0]))[2])
        ped_hulls.append(cam.project(ped_corners[k])[0])

    observed = np.ones(n, bool)
    k = 1
    while k < n:
        if rng.random() < cfg.miss_rate:
            length = int(rng.integers(1, cfg.max_miss_length + 1))
            observed[k:k + length] = False
            k += length
        k += 1
    for k in range(n):
        for j in range(len(vehicles)):
            if not np.isnan(veh_depth[k, j]) and veh_depth[k, j] < ped_depth[k] and \
                    _overlap_fraction(ped_true[k], veh_true[k, j]) > cfg.occlusion_overlap:
                observed[k] = False
    # Random misses start after frame 0 (a scene starts while the detector has the
    # pedestrian), but an occlusion of frame 0 is kept: the features then start the track
    # at the first detection (``experiments.ntu_sim.scenes.SEQUENCE_START``). Frame 0's
    # box is drawn either way, so the random stream does not depend on its occlusion.
    ped_boxes = np.full((n, 4), np.nan)
    for k in np.flatnonzero(observed | (np.arange(n) == 0)):
        box = _noisy_box(rng, ped_true[k], cfg.box_noise, width, height)
        if observed[k]:
            ped_boxes[k] = box
    veh_boxes = np.full_like(veh_true, np.nan)
    for k, j in zip(*np.nonzero(~np.isnan(veh_true[..., 0])), strict=True):
        veh_boxes[k, j] = _noisy_box(rng, veh_true[k, j], cfg.box_noise, width, height)

    frames = None
    if render:
        frames = _render(cam, cfg, rng, traffic, veh_hull, veh_depth, ped_hulls, ped_depth,
                         seed)
    return CameraView(camera=cam, ped_boxes=ped_boxes, ped_observed=observed,
                      vehicle_boxes=veh_boxes, road_mask=road_mask(cam, layout),
                      depth_lines=road_depth_lines(cam, (0.0, layout.road_width),
                                                   cfg.depth_line_distances),
                      frames=frames)


def _render(cam: SceneCamera, cfg: SimulationConfig, rng: np.random.Generator,
            traffic: Traffic, veh_hull: list[list[np.ndarray | None]], veh_depth: np.ndarray,
            ped_hulls: list[np.ndarray], ped_depth: np.ndarray, seed: int) -> np.ndarray:
    background = render_background(cam, cfg.layout, rng)
    textures = [object_texture(v.texture_seed, float(rng.uniform(40, 200)))
                for v in traffic.vehicles]
    ped_tex = object_texture(seed + 7919, float(rng.uniform(30, 90)), 30.0, (64, 24))
    frames = np.empty((len(ped_hulls), cam.height, cam.width), np.uint8)
    noise = noise_bank(rng, (cam.height, cam.width))
    for k in range(len(ped_hulls)):
        img = background.copy()
        objects = [(ped_depth[k], ped_hulls[k], ped_tex)]
        objects += [(veh_depth[k, j], veh_hull[k][j], textures[j])
                    for j in range(len(textures)) if veh_hull[k][j] is not None]
        for _, hull, tex in sorted(objects, key=lambda o: -o[0]):
            draw_object(img, hull, tex)
        frames[k] = finish_frame(img, noise[k % len(noise)])
    return frames


def simulate_dataset(counts: Mapping[str, int], seed: int = 0,
                     config: SimulationConfig | None = None, *, render: bool = False,
                     ) -> list[Scene]:
    """``counts[kind]`` scenes of each kind; scene ``i`` of a kind uses seed
    ``seed * 100003 + i`` so that each scene is reproducible on its own."""
    scenes = []
    for kind, count in counts.items():
        if count < 0:
            raise ValueError(f"counts[{kind!r}] must be >= 0, got {count}")
        for i in range(count):
            scenes.append(simulate_scene(kind, seed * 100003 + i, config, render=render))
    return scenes
