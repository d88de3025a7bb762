"""The approximate JAAD camera, shared by the sequence rules (rule 5's depth) and the
features.

JAAD gives no camera matrix. As the paper did, an approximate pinhole camera is used:
principal point at the image centre, square pixels, horizontal field of view
:data:`HFOV_DEG` = 60 degrees (typical of the dashboard cameras JAAD was recorded with):
fx = fy = (width / 2) / tan(30 deg) = 1662.8 px at 1920x1080, 1108.5 px at 1280x720.
"""

from __future__ import annotations

import math

HFOV_DEG = 60.0


def approximate_camera(width: int, height: int):
    """The approximate JAAD camera as a pystanfldcrf.features.Camera."""
    from pystanfldcrf.features import Camera

    f = (width / 2.0) / math.tan(math.radians(HFOV_DEG) / 2.0)
    return Camera(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0)
