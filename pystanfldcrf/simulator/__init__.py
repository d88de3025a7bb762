"""Scene simulator: NTU-style crossings seen by two static cameras, deterministic from a seed.

Replaces the paper's private NTU dataset (two static cameras at an unsignalised two-lane
crossing; :data:`NTU_CAMERAS`). See :mod:`.scene` for the scene types, event instants and the
observable outputs, :mod:`.behaviour` for the gap-acceptance rule.
"""

from __future__ import annotations

from .behaviour import GapAcceptance, crossing_margin
from .camera import SceneCamera, cuboid_corners, project_box, road_depth_lines, road_direction
from .render import render_background, road_mask
from .scene import (
    CAMERA_NAMES,
    KINDS,
    NTU_CAMERAS,
    CameraView,
    GroundTruth,
    Scene,
    SimulationConfig,
    simulate_dataset,
    simulate_scene,
)
from .world import RoadLayout, Traffic, TrafficConfig, Vehicle, sample_traffic

__all__ = [
    "CAMERA_NAMES",
    "KINDS",
    "NTU_CAMERAS",
    "CameraView",
    "GapAcceptance",
    "GroundTruth",
    "RoadLayout",
    "Scene",
    "SceneCamera",
    "SimulationConfig",
    "Traffic",
    "TrafficConfig",
    "Vehicle",
    "crossing_margin",
    "cuboid_corners",
    "project_box",
    "render_background",
    "road_depth_lines",
    "road_direction",
    "road_mask",
    "sample_traffic",
    "simulate_dataset",
    "simulate_scene",
]
