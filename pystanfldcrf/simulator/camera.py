"""A static pinhole camera on a pole beside the road: world points to pixels.

Camera frame: X right, Y down, Z forward (optical axis). The pose is the camera centre in
world coordinates plus yaw (heading in the ground plane, from the road's +x axis towards
+y), pitch (downwards) and roll. The intrinsics are those of a
:class:`pystanfldcrf.features.Camera` (fx, fy, cx, cy), exposed by :meth:`SceneCamera.K`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@functools.lru_cache(maxsize=64)
def _rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    yaw, pitch, roll = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    forward = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw),
                        -math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.cross(forward, right)
    c, s = math.cos(roll), math.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    out = np.stack([right, down, forward])
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class SceneCamera:
    """Pinhole camera with pose; angles in degrees."""

    width: int = 384
    height: int = 216
    hfov_deg: float = 72.0
    position: tuple[float, float, float] = (0.0, -7.5, 7.0)
    yaw_deg: float = 20.0
    pitch_deg: float = 16.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 1.0 < self.hfov_deg < 179.0:
            raise ValueError(f"hfov_deg must be in (1, 179), got {self.hfov_deg}")

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx  # square pixels

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def rotation(self) -> np.ndarray:
        """3x3 matrix R with rows the camera axes (X right, Y down, Z forward) in world
        coordinates, so that ``p_cam = R @ (p_world - position)`` (a read-only array)."""
        return _rotation(self.yaw_deg, self.pitch_deg, self.roll_deg)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        p = np.asarray(points, float) - np.asarray(self.position, float)
        return p @ self.rotation().T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) world points -> ((..., 2) pixels, (...,) depth along the optical axis).

        Pixels of points behind the camera (depth <= 0) are NaN.
        """
        pc = self.to_camera(points)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * pc[..., 0] / z + self.cx
            v = self.fy * pc[..., 1] / z + self.cy
        uv = np.stack([u, v], axis=-1)
        uv[z <= 1e-6] = np.nan
        return uv, z

    def ground_point(self, u: float, v: float) -> np.ndarray:
        """World point on the ground plane (z = 0) seen at pixel (u, v)."""
        ray_cam = np.array([(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0])
        ray = self.rotation().T @ ray_cam
        if ray[2] >= -1e-9:
            raise ValueError(f"pixel ({u}, {v}) does not look at the ground")
        s = -self.position[2] / ray[2]
        return np.asarray(self.position, float) + s * ray


def cuboid_corners(centre_xy: tuple[float, float], length: float, width: float,
                   height: float) -> np.ndarray:
    """(8, 3) corners of an axis-aligned box standing on the ground (length along x)."""
    x, y = centre_xy
    dx, dy = length / 2.0, width / 2.0
    return np.array([[x + sx * dx, y + sy * dy, z] for sx in (-1, 1) for sy in (-1, 1)
                     for z in (0.0, height)])


def project_box(camera: SceneCamera, corners: np.ndarray) -> np.ndarray | None:
    """Pixel bounding box [x1, y1, x2, y2] of projected corners, or None when any corner is
    behind the camera (the object is not fully in front of it)."""
    uv, z = camera.project(corners)
    if np.any(z <= 0.5):
        return None
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def road_direction(camera: SceneCamera) -> float:
    """+1 if the camera looks along the road towards +x, -1 towards -x (part of the
    calibration: which way the surveyed depth lines run)."""
    c = math.cos(math.radians(camera.yaw_deg))
    if abs(c) < 1e-6:
        raise ValueError(f"camera yaw {camera.yaw_deg} deg looks straight across the road")
    return 1.0 if c > 0 else -1.0


def road_depth_lines(camera: SceneCamera, layout_road_y: tuple[float, float],
                     depths: tuple[float, ...] = (10.0, 20.0, 30.0)) -> dict[float, tuple[float,
                                                                                       float]]:
    """The depth-line calibration of the scene: for each depth ``d`` (metres along the road
    from the camera's foot, in the direction the camera looks along the road, see
    :func:`road_direction`), the image line ``y = m x + c`` of the ground line across the
    road at ``x = camera_x + direction * d`` - what a surveyor marking lines at 10, 20 and
    30 m would measure. Computed from the camera model only, never from a trajectory."""
    out: dict[float, tuple[float, float]] = {}
    y0, y1 = layout_road_y
    direction = road_direction(camera)
    for d in depths:
        x = camera.position[0] + direction * d
        uv, z = camera.project(np.array([[x, y0, 0.0], [x, y1, 0.0]]))
        if np.any(z <= 0) or np.isclose(uv[0, 0], uv[1, 0]):
            raise ValueError(f"depth line at {d} m is not visible as a non-vertical line")
        m = (uv[1, 1] - uv[0, 1]) / (uv[1, 0] - uv[0, 0])
        out[float(d)] = (float(m), float(uv[0, 1] - m * uv[0, 0]))
    return out
