"""Small grey-level frames of a scene, so that optical flow runs on real pixels.

The static background is drawn once per scene by casting every pixel's ray onto the ground
plane: textured asphalt on the road, lighter paving on the sidewalks, lane and kerb lines and
a zebra crossing, a flat sky above the horizon. Vehicles and the pedestrian are drawn from
far to near as the convex hull of their projected cuboids, filled with a texture of their
own (resized with the object, so the texture moves with it and the flow inside a vehicle box
measures the vehicle's image motion). Each frame gets a little sensor noise.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .camera import SceneCamera
from .world import RoadLayout


def _noise_texture(rng: np.random.Generator, size: tuple[int, int], blur: float) -> np.ndarray:
    """Smoothed white noise in [-1, 1], shape ``size`` (rows, cols)."""
    tex = rng.standard_normal(size).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), blur)
    return tex / max(float(np.abs(tex).max()), 1e-6)


@functools.lru_cache(maxsize=8)
def ground_coordinates(camera: SceneCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (x, y) on the ground plane of every pixel centre, and a mask of the pixels whose
    ray meets the ground in front of the camera (cached per camera; read-only arrays)."""
    u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    rays_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                         np.ones_like(u)], axis=-1)
    rays = rays_cam @ camera.rotation()  # rows of R are camera axes: world = R^T cam
    hits = rays[..., 2] < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(hits, -camera.position[2] / rays[..., 2], np.nan)
    gx = camera.position[0] + s * rays[..., 0]
    gy = camera.position[1] + s * rays[..., 1]
    hits &= s < 400.0
    for a in (gx, gy, hits):
        a.flags.writeable = False
    return gx, gy, hits


def road_mask(camera: SceneCamera, layout: RoadLayout) -> np.ndarray:
    """(H, W) boolean mask of the road surface (what a road segmenter would output)."""
    gx, gy, hits = ground_coordinates(camera)
    half = layout.road_length / 2.0
    with np.errstate(invalid="ignore"):
        return hits & (gy >= 0.0) & (gy <= layout.road_width) & \
            (np.abs(gx - layout.crossing_x) <= half)


def render_background(camera: SceneCamera, layout: RoadLayout,
                      rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 grey levels of the static scene."""
    gx, gy, hits = ground_coordinates(camera)
    gx = np.where(hits, gx, 0.0)
    gy = np.where(hits, gy, 0.0)
    # Procedural ground texture looked up by world coordinates (10 cm cells, tiled).
    tex = _noise_texture(rng, (256, 256), 1.5)
    ix = np.mod(np.floor(gx * 10.0).astype(np.int64), 256)
    iy = np.mod(np.floor(gy * 10.0).astype(np.int64), 256)
    grain = tex[iy, ix]
    road = (gy >= 0.0) & (gy <= layout.road_width)
    img = np.where(road, 95.0 + 18.0 * grain, 150.0 + 25.0 * grain).astype(np.float32)
    lw = layout.lane_width
    kerb = (np.abs(gy) < 0.12) | (np.abs(gy - layout.road_width) < 0.12)
    centre = (np.abs(gy - lw) < 0.08) & (np.mod(gx, 6.0) < 3.0)
    zebra = road & (np.abs(gx - layout.crossing_x) < 1.5) & (np.mod(gy, 1.0) < 0.5)
    img[kerb | centre | zebra] = 210.0
    sky = 185.0 + 10.0 * np.linspace(-1.0, 1.0, camera.height, dtype=np.float32)[:, None]
    img = np.where(hits, img, np.broadcast_to(sky, img.shape))
    return img.astype(np.float32)


def object_texture(seed: int, base: float, contrast: float = 45.0,
                   size: tuple[int, int] = (48, 96)) -> np.ndarray:
    """A float32 texture (rows, cols) for a vehicle or pedestrian."""
    rng = np.random.default_rng(seed)
    tex = base + contrast * _noise_texture(rng, size, 2.0)
    tex[: size[0] // 4] += 25.0  # lighter roof band: structure for the flow
    return tex.astype(np.float32)


def draw_object(img: np.ndarray, hull: np.ndarray, texture: np.ndarray) -> None:
    """Fill the convex hull ``hull`` ((N, 2) pixels) of an object with ``texture`` resized to
    the hull's bounding box, in place, clipped to the image."""
    h, w = img.shape
    x1, y1 = np.floor(hull.min(axis=0)).astype(int)
    x2, y2 = np.ceil(hull.max(axis=0)).astype(int)
    bw, bh = x2 - x1 + 1, y2 - y1 + 1
    if bw < 2 or bh < 2 or x2 < 0 or y2 < 0 or x1 >= w or y1 >= h or bw > 8 * w or bh > 8 * h:
        return
    patch = cv2.resize(texture, (bw, bh), interpolation=cv2.INTER_LINEAR)
    mask = np.zeros((bh, bw), np.uint8)
    pts = np.round(hull - [x1, y1]).astype(np.int32)
    cv2.fillConvexPoly(mask, cv2.convexHull(pts), 1)
    cx1, cy1, cx2, cy2 = max(x1, 0), max(y1, 0), min(x2 + 1, w), min(y2 + 1, h)
    sub_mask = mask[cy1 - y1: cy2 - y1, cx1 - x1: cx2 - x1].astype(bool)
    region = img[cy1:cy2, cx1:cx2]
    region[sub_mask] = patch[cy1 - y1: cy2 - y1, cx1 - x1: cx2 - x1][sub_mask]


def noise_bank(rng: np.random.Generator, shape: tuple[int, int], size: int = 5,
               noise_sd: float = 1.5) -> np.ndarray:
    """``size`` sensor-noise fields; frame k uses field k % size, so consecutive frames never
    share their noise (drawing a fresh field per frame costs more than the rest of the
    rendering)."""
    return noise_sd * rng.standard_normal((size, *shape), dtype=np.float32)


def finish_frame(img: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Add a sensor-noise field and convert to uint8."""
    return np.clip(img + noise, 0, 255).astype(np.uint8)
