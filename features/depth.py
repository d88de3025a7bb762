r"""Depth (distance along the optical axis, metres) of pedestrians and vehicles.

Pre-calibrated depth lines
--------------------------
For a camera over a flat road, the image points at one depth d lie on a line
y = m(d) x + c(d) (pixels). The calibration gives the lines at three depths (10, 20 and
30 m in the paper); the paper's model for how they move with depth is

    m(d) = k_m - p_m exp(-d l_m),    c(d) = k_c - p_c exp(-d l_c),

(k = the horizon line's slope / intercept, approached as d grows). Each is fitted exactly
through its three values y_1, y_2, y_3 at d_1 < d_2 < d_3 as follows. The ratio of
successive differences does not depend on k and p:

    R = (y_3 - y_2) / (y_2 - y_1)
      = exp(-l (d_2 - d_1)) * expm1(-l (d_3 - d_2)) / expm1(-l (d_2 - d_1)) =: g(l),

g is strictly decreasing in l, from +inf (l -> -inf) through (d_3 - d_2) / (d_2 - d_1) at
l = 0 to 0 (l -> +inf). For equally spaced depths (step D) g(l) = exp(-l D), so
l = -ln(R) / D in closed form; in general the 1-D equation g(l) = R is solved by bisection
(to machine precision). Then p = (y_2 - y_1) / (exp(-l d_1) - exp(-l d_2)) and
k = y_1 + p exp(-l d_1). A real solution needs the three values strictly monotone
(R > 0); three equal values (e.g. m = 0 for a level camera's horizontal lines) give the
constant p = 0. Non-monotone values, or values lying on a straight line (l = 0: no
exponential through them), are rejected with an error naming the coefficient.

The depth of an image point (x, y) solves y = m(d) x + c(d) for d in the accepted range
``depth_range`` (default from half the nearest to three times the farthest calibrated
depth): the first sign change of m(d) x + c(d) - y on a geometric grid over the range is
refined by bisection. Points without a solution in the range raise an error (or give NaN /
the nearest range end, see ``on_error``). A box's depth is the depth of its bottom-centre
pixel (the feet, or a vehicle's ground contact).

Limits of the model: for a level pinhole camera at height h the ground row at depth d is
cy + fy h / d, which the exponential matches exactly only at the three calibrated depths
(a few percent off between them) and, beyond the farthest line, flattens to its asymptote
k_c well before the true horizon, so far points soon have no solution; see
reports/features.md. Calibrate lines that span the depths of interest.

Projective depth lines (beyond the paper)
-----------------------------------------
For a pinhole camera over a flat road the lines across the road are exactly the images of
the ground lines x = x_0 + d: in homogeneous line coordinates l(d) = (m(d), -1, c(d)) is
proportional to P - d Q for two fixed 3-vectors P, Q (the ground-to-image homography
maps a pencil of parallel lines linearly in d). Three calibrated lines determine P and Q
(up to a common scale: the null vector of the 9 x 9 system lambda_i l_i - P + d_i Q = 0,
least squares when the three lines are not quite concurrent), and the depth of an image
point x = (u, v, 1) is then in closed form d = (P . x) / (Q . x) - exact between and
beyond the lines, up to the horizon. :class:`ProjectiveDepthLines` has the interface of
:class:`DepthLines`.

Depth from box height
---------------------
For footage without calibration: a pedestrian of real height H metres whose box is h pixels
tall stands at depth d = fy H / h.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera

logger = logging.getLogger(__name__)

ON_ERROR = ("raise", "nan", "clip")


def _g(l_: float, d1: float, d2: float, d3: float) -> float:
    if l_ == 0.0:
        return (d3 - d2) / (d2 - d1)
    return math.exp(-l_ * (d2 - d1)) * math.expm1(-l_ * (d3 - d2)) / math.expm1(-l_ * (d2 - d1))


def fit_exponential(ds, ys, name: str = "value") -> tuple[float, float, float]:
    """Exact fit of y = k - p exp(-d l) through three points: returns (k, p, l)."""
    order = np.argsort(ds)
    d1, d2, d3 = (float(ds[i]) for i in order)
    y1, y2, y3 = (float(ys[i]) for i in order)
    scale = 1.0 + max(abs(y1), abs(y2), abs(y3))
    if max(y1, y2, y3) - min(y1, y2, y3) <= 1e-12 * scale:
        return y1, 0.0, 0.0
    a, b = y2 - y1, y3 - y2
    if a * b <= 0:
        raise ValueError(f"depth lines: {name} is not monotone in depth: {name}({d1:g})={y1:g}, "
                         f"{name}({d2:g})={y2:g}, {name}({d3:g})={y3:g}")
    ratio = b / a
    lin = (d3 - d2) / (d2 - d1)
    if abs(ratio - lin) <= 1e-9 * lin:
        raise ValueError(f"depth lines: {name} values {y1:g}, {y2:g}, {y3:g} are linear in depth; "
                         "the exponential model needs curvature")
    lim = 700.0 / (d3 - d1)
    lo, hi = -lim, lim  # g decreasing: g(lo) > ratio > g(hi) needed
    try:
        ok = _g(hi, d1, d2, d3) < ratio < _g(lo, d1, d2, d3)
    except OverflowError:
        ok = False
    if not ok:
        raise ValueError(f"depth lines: {name} values {y1:g}, {y2:g}, {y3:g} are too sharply "
                         "curved for the exponential model")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _g(mid, d1, d2, d3) > ratio:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * max(1.0, abs(mid)):
            break
    l_ = 0.5 * (lo + hi)
    p = a / (math.exp(-l_ * d1) - math.exp(-l_ * d2))
    k = y1 + p * math.exp(-l_ * d1)
    return k, p, l_


def image_points(x, y, on_error: str) -> tuple[np.ndarray, np.ndarray]:
    """The checked arguments of a ``depth`` call: equal-shape finite float arrays, and
    ``on_error`` one of ON_ERROR (ValueError otherwise)."""
    if on_error not in ON_ERROR:
        raise ValueError(f"on_error: expected one of {ON_ERROR}, got {on_error!r}")
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    if xs.shape != ys.shape:
        raise ValueError(f"depth: x {xs.shape} and y {ys.shape} differ in shape")
    if not (np.isfinite(xs).all() and np.isfinite(ys).all()):
        raise ValueError("depth: NaN or infinite point coordinate")
    return xs, ys


def calibration_lines(lines: dict) -> list[tuple[float, float, float]]:
    """``{depth_m: (m, c)}`` calibration lines as checked (depth, m, c) numbers
    (ValueError naming the bad line: depth > 0, m and c finite)."""
    out = []
    for d, line in lines.items():
        try:
            d = float(d)
            m, c = (float(v) for v in line)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"depth lines: line at {d!r} must be (m, c) numbers, got "
                             f"{line!r}") from exc
        if not (math.isfinite(d) and d > 0 and math.isfinite(m) and math.isfinite(c)):
            raise ValueError(f"depth lines: depth must be > 0 and m, c finite, got "
                             f"{d}: ({m}, {c})")
        out.append((d, m, c))
    return out


@dataclass(frozen=True)
class DepthLines:
    """Depth-line calibration m(d) = k_m - p_m exp(-d l_m), c(d) = k_c - p_c exp(-d l_c).

    Build it with :meth:`fit`; ``depth_range`` = (near, far) metres is where depths are
    accepted.
    """

    k_m: float
    p_m: float
    l_m: float
    k_c: float
    p_c: float
    l_c: float
    depth_range: tuple[float, float]

    @classmethod
    def fit(cls, lines: dict, depth_range: tuple[float, float] | None = None) -> DepthLines:
        """Fit from ``{depth_m: (m, c)}`` lines at three distinct depths (the paper: 10, 20
        and 30 m); ``depth_range`` defaults to (min depth / 2, 3 * max depth)."""
        if not isinstance(lines, dict):
            raise ValueError(f"depth lines: expected a dict {{depth: (m, c)}}, got "
                             f"{type(lines).__name__}")
        if len(lines) != 3:
            raise ValueError(f"depth lines: need exactly three calibration lines (e.g. at 10, "
                             f"20 and 30 m), got {len(lines)}: depths {sorted(lines)}")
        checked = calibration_lines(lines)
        ds = [d for d, _, _ in checked]
        ms = [m for _, m, _ in checked]
        cs = [c for _, _, c in checked]
        if len(set(ds)) != 3:
            raise ValueError(f"depth lines: depths must be distinct, got {ds}")
        k_m, p_m, l_m = fit_exponential(ds, ms, "m")
        k_c, p_c, l_c = fit_exponential(ds, cs, "c")
        if depth_range is None:
            depth_range = (min(ds) / 2.0, 3.0 * max(ds))
        near, far = (float(v) for v in depth_range)
        if not 0 < near < far:
            raise ValueError(f"depth_range: expected 0 < near < far, got {depth_range}")
        return cls(k_m, p_m, l_m, k_c, p_c, l_c, (near, far))

    def m(self, d):
        """Slope of the line at depth ``d``."""
        return self.k_m - self.p_m * np.exp(-np.asarray(d, dtype=float) * self.l_m)

    def c(self, d):
        """Intercept of the line at depth ``d``."""
        return self.k_c - self.p_c * np.exp(-np.asarray(d, dtype=float) * self.l_c)

    def line_y(self, d, x):
        """Image row of the depth-``d`` line at column ``x``."""
        return self.m(d) * np.asarray(x, dtype=float) + self.c(d)

    def depth(self, x, y, *, on_error: str = "raise"):
        """Depth (metres) of image point(s) (x, y); scalars or equal-shape arrays.

        ``on_error``: "raise" (ValueError for points without a depth in ``depth_range``),
        "nan" or "clip" (the nearer end of the range).
        """
        xs, ys = image_points(x, y, on_error)
        shape = xs.shape
        xs, ys = xs.ravel(), ys.ravel()
        near, far = self.depth_range
        grid = np.geomspace(near, far, 257)
        f = self.line_y(grid[None, :], xs[:, None]) - ys[:, None]  # (N, G)
        sign_change = np.signbit(f[:, :-1]) != np.signbit(f[:, 1:])
        sign_change |= f[:, :-1] == 0
        has = sign_change.any(axis=1)
        idx = np.argmax(sign_change, axis=1)
        out = np.full(xs.shape, np.nan)
        if has.any():
            lo, hi = grid[idx[has]], grid[idx[has] + 1]
            xh, yh = xs[has], ys[has]
            flo = self.line_y(lo, xh) - yh
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                fm = self.line_y(mid, xh) - yh
                left = np.signbit(fm) == np.signbit(flo)
                left &= fm != 0
                lo = np.where(left, mid, lo)
                flo = np.where(left, fm, flo)
                hi = np.where(left, hi, mid)
            out[has] = 0.5 * (lo + hi)
        if not has.all():
            bad = np.flatnonzero(~has)
            if on_error == "raise":
                i = int(bad[0])
                raise ValueError(f"depth: point ({xs[i]:g}, {ys[i]:g}) is outside the calibrated "
                                 f"depth range [{near:g}, {far:g}] m ({len(bad)} such point(s))")
            if on_error == "clip":
                f_near = np.abs(f[bad, 0])
                f_far = np.abs(f[bad, -1])
                out[bad] = np.where(f_near <= f_far, near, far)
        return float(out[0]) if shape == () else out.reshape(shape)

    def box_depth(self, box, *, on_error: str = "raise"):
        """Depth of a box's (or (N, 4) boxes') bottom-centre pixel."""
        b = np.asarray(box, dtype=float)
        if b.shape[-1:] != (4,) or b.ndim > 2:
            raise ValueError(f"box_depth: expected [x1, y1, x2, y2] or (N, 4), got {b.shape}")
        return self.depth((b[..., 0] + b[..., 2]) / 2.0, b[..., 3], on_error=on_error)


@dataclass(frozen=True)
class ProjectiveDepthLines:
    """Depth lines of a pinhole camera over a flat road, l(d) ~ P - d Q (see the module
    docstring); build with :meth:`fit`, same interface as :class:`DepthLines`."""

    P: tuple[float, float, float]
    Q: tuple[float, float, float]
    depth_range: tuple[float, float]

    @classmethod
    def fit(cls, lines: dict, depth_range: tuple[float, float] | None = None
            ) -> ProjectiveDepthLines:
        """Fit from ``{depth_m: (m, c)}`` lines at three (or more) distinct depths;
        ``depth_range`` defaults to (min depth / 2, 10 * max depth)."""
        if not isinstance(lines, dict) or len(lines) < 3:
            raise ValueError("projective depth lines: need a dict {depth: (m, c)} of at least "
                             f"three lines, got {lines!r}")
        checked = calibration_lines(lines)
        ds = [d for d, _, _ in checked]
        ls = [(m, -1.0, c) for _, m, c in checked]
        if len(set(ds)) != len(ds):
            raise ValueError(f"depth lines: depths must be distinct, got {ds}")
        n = len(ds)
        scale = max(abs(v) for line in ls for v in line)
        A = np.zeros((3 * n, n + 6))
        for i, (d, line) in enumerate(zip(ds, ls, strict=True)):
            for k in range(3):
                A[3 * i + k, i] = line[k] / scale
                A[3 * i + k, n + k] = -1.0
                A[3 * i + k, n + 3 + k] = d / max(ds)
        sv = np.linalg.svd(A)
        z = sv[2][-1]
        if sv[1][-2] <= 1e-9 * sv[1][0]:
            raise ValueError("projective depth lines: the lines do not determine the model "
                             "(two of them coincide?)")
        P, Q = z[n:n + 3], z[n + 3:] / max(ds)
        if depth_range is None:
            depth_range = (min(ds) / 2.0, 10.0 * max(ds))
        near, far = (float(v) for v in depth_range)
        if not 0 < near < far:
            raise ValueError(f"depth_range: expected 0 < near < far, got {depth_range}")
        return cls(tuple(map(float, P)), tuple(map(float, Q)), (near, far))

    def line_y(self, d, x):
        """Image row of the depth-``d`` line at column ``x``."""
        d = np.asarray(d, dtype=float)
        a = self.P[0] - d * self.Q[0]
        b = self.P[1] - d * self.Q[1]
        c = self.P[2] - d * self.Q[2]
        return -(a * np.asarray(x, dtype=float) + c) / b

    def depth(self, x, y, *, on_error: str = "raise"):
        """Depth (metres) of image point(s) (x, y); ``on_error`` as :meth:`DepthLines.depth`
        (points beyond the horizon or outside ``depth_range``)."""
        xs, ys = image_points(x, y, on_error)
        num = self.P[0] * xs + self.P[1] * ys + self.P[2]
        den = self.Q[0] * xs + self.Q[1] * ys + self.Q[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            d = num / den
        near, far = self.depth_range
        bad = ~(np.isfinite(d) & (d >= near) & (d <= far))
        if bad.any():
            if on_error == "raise":
                i = int(np.flatnonzero(bad.ravel())[0])
                raise ValueError(f"depth: point ({xs.ravel()[i]:g}, {ys.ravel()[i]:g}) is outside "
                                 f"the calibrated depth range [{near:g}, {far:g}] m "
                                 f"({int(bad.sum())} such point(s))")
            if on_error == "nan":
                d = np.where(bad, np.nan, d)
            else:  # clip: beyond the horizon (or negative) counts as far
                d = np.where(bad & (d > 0) & (d < near), near, np.where(bad, far, d))
        return float(d) if np.ndim(d) == 0 else d

    def box_depth(self, box, *, on_error: str = "raise"):
        """Depth of a box's (or (N, 4) boxes') bottom-centre pixel."""
        b = np.asarray(box, dtype=float)
        if b.shape[-1:] != (4,) or b.ndim > 2:
            raise ValueError(f"box_depth: expected [x1, y1, x2, y2] or (N, 4), got {b.shape}")
        return self.depth((b[..., 0] + b[..., 2]) / 2.0, b[..., 3], on_error=on_error)


def depth_from_height(box, camera: Camera, person_height: float = 1.7):
    """Depth (metres) fy * person_height / box height, for a box or (N, 4) boxes."""
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected a Camera, got {type(camera).__name__}")
    if not person_height > 0:
        raise ValueError(f"person_height must be positive, got {person_height}")
    b = np.asarray(box, dtype=float)
    if b.shape[-1:] != (4,) or b.ndim > 2:
        raise ValueError(f"depth_from_height: expected [x1, y1, x2, y2] or (N, 4), got {b.shape}")
    h = b[..., 3] - b[..., 1]
    if not np.isfinite(h).all() or (h <= 0).any():
        raise ValueError("depth_from_height: box height must be positive and finite (y2 > y1)")
    d = camera.fy * person_height / h
    return float(d) if np.ndim(d) == 0 else d
