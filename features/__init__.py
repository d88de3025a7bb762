"""Feature extraction for pedestrian intention prediction (installed as pystanfldcrf.features).

Per-frame features of Neogi et al.'s FLDCRF system from tracked pedestrian boxes: motion
(lateral displacement of 9 box points, fitted over a sliding window), location context
from a road mask, vehicle-interaction context (NTU-style nearest vehicles left / right, or
JAAD-style ego-vehicle depth and velocity) and static scene context. ``track_features``
builds the per-frame table; ``FEATURE_SETS`` / ``feature_columns`` name the systems.
"""

from .camera import Camera
from .context import (
    EGO_ACTION_COLUMNS,
    EGO_ACTIONS,
    EGO_COLUMNS,
    EGO_ENCODINGS,
    STATIC_COLUMNS,
    VEHICLE_COLUMNS,
    ego_actions_one_hot,
    ego_context,
    impute_ego_velocity,
    static_context,
    vehicle_context,
)
from .depth import DepthLines, ProjectiveDepthLines, depth_from_height
from .flow import dense_flow, flow_speed, flow_speeds
from .motion import (
    MOTION_COLUMNS,
    MOTION_METHODS,
    ORIENTATIONS,
    SPEED_COLUMNS,
    box_points,
    lateral_displacement,
    lateral_speeds,
    motion_features,
    orient_by_heading,
    scaled_lateral_displacement,
)
from .shape import SHAPE_COLUMNS, box_shape
from .spatial import SPATIAL_COLUMNS, load_mask, spatial_context
from .table import FEATURE_GROUPS, FEATURE_SETS, feature_columns, track_features
from .tracks import GAP_FILLS, hold_gaps, interpolate_gaps, smooth_track

__all__ = [
    "Camera",
    "DepthLines",
    "ProjectiveDepthLines",
    "EGO_ACTION_COLUMNS",
    "EGO_ACTIONS",
    "EGO_COLUMNS",
    "EGO_ENCODINGS",
    "FEATURE_GROUPS",
    "FEATURE_SETS",
    "GAP_FILLS",
    "MOTION_COLUMNS",
    "MOTION_METHODS",
    "ORIENTATIONS",
    "SHAPE_COLUMNS",
    "SPATIAL_COLUMNS",
    "SPEED_COLUMNS",
    "STATIC_COLUMNS",
    "VEHICLE_COLUMNS",
    "box_points",
    "box_shape",
    "dense_flow",
    "depth_from_height",
    "ego_actions_one_hot",
    "ego_context",
    "feature_columns",
    "flow_speed",
    "flow_speeds",
    "hold_gaps",
    "impute_ego_velocity",
    "interpolate_gaps",
    "lateral_displacement",
    "lateral_speeds",
    "load_mask",
    "motion_features",
    "orient_by_heading",
    "scaled_lateral_displacement",
    "smooth_track",
    "spatial_context",
    "static_context",
    "track_features",
    "vehicle_context",
]
