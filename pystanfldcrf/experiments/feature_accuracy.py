"""Synthetic accuracy study of the feature extractors; writes reports/features.md.

Run: ``.venv/bin/python -m pystanfldcrf.experiments.feature_accuracy -o reports/features.md``
(deterministic: fixed seeds; a few seconds on one core).

Studies, all against known answers:

1. lateral motion: pedestrians (3 x 3 grid of body points) at random positions in front
   of a level 1920 x 1080 camera (60 deg field of view) move laterally and longitudinally
   for one frame at 30 fps; each method's estimate is compared with the true image-plane
   lateral step fx dX / Z' (pinhole definition);
2. the motion feature a0 on clean and noisy boxes (Kalman-smoothed) against the true
   lateral pixel speed of a pedestrian walking across while the ego vehicle approaches;
3. depth lines of a level pinhole camera over flat ground (rows cy + f h / d, not exactly
   the paper's exponential model): depth error between and beyond the 10 / 20 / 30 m lines;
4. Kalman smoothing on noisy constant-velocity tracks with gaps;
5. Farneback speed proxy on rendered frames with a textured rectangle moving k px/frame.
"""

from __future__ import annotations

import argparse
import logging
import platform

import cv2
import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.features.camera import Camera
from pystanfldcrf.features.depth import DepthLines
from pystanfldcrf.features.flow import flow_speeds
from pystanfldcrf.features.motion import lateral_displacement, motion_features
from pystanfldcrf.features.tracks import GAP_FILLS, smooth_track

logger = logging.getLogger(__name__)

#: frame rate of the synthetic tracks this check generates (a 30 fps camera)
SYNTHETIC_FPS = 30.0
CAM = Camera.from_fov(1920, 1080, 60.0)
CAM_HEIGHT = 1.4  # metres above the ground


def _person(x: float, z: float) -> np.ndarray:
    xs = x + np.array([-0.25, 0.0, 0.25])
    ys = CAM_HEIGHT - np.array([1.6, 0.9, 0.1])
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(9, z)])


def lateral_study(n: int = 2000, seed: int = 0) -> list[tuple[str, dict]]:
    """RMSE (px) of raw du, the paper's and the pinhole estimate, by kind of motion."""
    rng = np.random.default_rng(seed)
    rows = []
    for label, vx_max, vz_rng in (("lateral only", 2.0, (0.0, 0.0)),
                                  ("longitudinal only (ego 0-15 m/s)", 0.0, (-15.0, 0.0)),
                                  ("both", 2.0, (-15.0, 0.0))):
        err = {"raw du": [], "paper": [], "pinhole": []}
        truth_all = []
        for _ in range(n):
            x, z = rng.uniform(-6, 6), rng.uniform(6, 30)
            vx = rng.uniform(-vx_max, vx_max)
            vz = rng.uniform(*vz_rng)
            dx, dz = vx / SYNTHETIC_FPS, vz / SYNTHETIC_FPS
            p0 = CAM.project(_person(x, z))
            p1 = CAM.project(_person(x + dx, z + dz))
            truth = np.full(9, CAM.fx * dx / (z + dz))
            truth_all.append(truth)
            err["raw du"].append(p1[:, 0] - p0[:, 0] - truth)
            for m in ("paper", "pinhole"):
                err[m].append(lateral_displacement(p0, p1, CAM, m) - truth)
        t_rms = float(np.sqrt(np.mean(np.concatenate(truth_all) ** 2)))
        res = {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in err.items()}
        res["true rms"] = t_rms
        rows.append((label, res))
    return rows


def motion_study(noise: float, n_tracks: int = 100, seed: int = 1) -> dict:
    """RMSE (px/frame) of a0 over the 9 points against the true lateral pixel speed, per
    method (frames 15+)."""
    rng = np.random.default_rng(seed)
    out: dict[str, list[np.ndarray]] = {m: [] for m in ("raw", "paper", "pinhole")}
    truth_all = []
    for _ in range(n_tracks):
        T = 60
        x0, z0 = rng.uniform(-5, 5), rng.uniform(25, 40)
        vx = rng.uniform(-1.8, 1.8)
        vz = -rng.uniform(0, 10)
        t = np.arange(T) / SYNTHETIC_FPS
        x, z = x0 + vx * t, z0 + vz * t
        boxes = np.array([[*CAM.project([[xi - 0.25, CAM_HEIGHT - 1.7, zi]])[0],
                           *CAM.project([[xi + 0.25, CAM_HEIGHT, zi]])[0]]
                          for xi, zi in zip(x, z, strict=True)])
        h = boxes[:, 3] - boxes[:, 1]
        noisy = boxes + rng.normal(0, 1, boxes.shape) * (noise * h)[:, None]
        sm = smooth_track(noisy) if noise > 0 else boxes
        truth = CAM.fx * (vx / SYNTHETIC_FPS) / z
        truth_all.append(np.repeat(truth[15:], 9))
        for m in out:
            a0 = motion_features(sm, CAM, method=m)[15:, :9]
            out[m].append((a0 - truth[15:, None]).ravel())
    res = {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in out.items()}
    res["true rms"] = float(np.sqrt(np.mean(np.concatenate(truth_all) ** 2)))
    return res


def depth_study() -> list[tuple[float, float]]:
    """(true depth, estimated depth) on a level camera's ground rows."""
    lines = {d: (0.0, CAM.cy + CAM.fy * CAM_HEIGHT / d) for d in (10.0, 20.0, 30.0)}
    dl = DepthLines.fit(lines, depth_range=(2.0, 200.0))
    out = []
    for d in (6.0, 8.0, 10.0, 12.5, 15.0, 17.5, 20.0, 25.0, 30.0, 35.0, 40.0):
        est = dl.depth(960.0, CAM.cy + CAM.fy * CAM_HEIGHT / d, on_error="nan")
        out.append((d, float(est)))
    return out


def kalman_study(n_tracks: int = 200, seed: int = 2) -> dict:
    """RMSE (fractions of the box height) of noisy and smoothed boxes against the truth;
    gap-frame error of each gap fill (``smooth_track(gap_fill=...)``)."""
    rng = np.random.default_rng(seed)
    raw, sm_err = [], []
    gap: dict[str, list] = {f: [] for f in GAP_FILLS}
    for _ in range(n_tracks):
        T = 90
        t = np.arange(T, dtype=float)
        h0 = rng.uniform(60, 200)
        cx = rng.uniform(200, 1700) + rng.uniform(-3, 3) * t
        cy = 540 + 0.02 * h0 * t * rng.uniform(-1, 1)
        h = h0 * (1 + rng.uniform(-0.003, 0.003) * t)
        w = 0.4 * h
        truth = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
        noisy = truth + rng.normal(0, 1, truth.shape) * (0.03 * h)[:, None]
        obs = np.ones(T, bool)
        start = int(rng.integers(20, 70))
        obs[start:start + int(rng.integers(3, 15))] = False
        out = {f: smooth_track(noisy, obs, gap_fill=f) for f in GAP_FILLS}
        keep = obs.copy()
        keep[:10] = False
        raw.append(((noisy - truth)[keep] / h[keep, None]).ravel())
        sm_err.append(((out["interpolate"] - truth)[keep] / h[keep, None]).ravel())
        for f in GAP_FILLS:
            gap[f].append(((out[f] - truth)[~obs] / h[~obs, None]).ravel())
    rows = [("noisy", raw), ("smoothed", sm_err)] + [(f"gap frames, {f}", gap[f])
                                                     for f in GAP_FILLS]
    return {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in rows}


def flow_study(seed: int = 3) -> list[tuple[int, float]]:
    """(true speed, measured mean flow magnitude) for a textured rectangle."""
    rng = np.random.default_rng(seed)
    bg = cv2.GaussianBlur(rng.integers(0, 256, (288, 512)).astype(np.uint8), (5, 5), 1.0)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (50, 110)).astype(np.uint8), (5, 5), 1.0)
    out = []
    for k in (1, 2, 4, 6, 8, 12):
        f0, f1 = bg.copy(), bg.copy()
        f0[150:200, 200:310] = tex
        f1[150:200, 200 + k:310 + k] = tex
        box = np.array([[200 + k + 5, 155, 310 + k - 5, 195]], float)
        out.append((k, float(flow_speeds(f0, f1, box)[0])))
    return out


def _report() -> str:
    """The report text (markdown)."""
    lines = ["# Feature extraction: synthetic accuracy", "",
             "Generated by `.venv/bin/python -m pystanfldcrf.experiments.feature_accuracy -o "
             "reports/features.md` (fixed seeds; numpy "
             f"{np.__version__}, OpenCV {cv2.__version__}, Python {platform.python_version()}, "
             f"{platform.machine()}). Method details: docstrings of "
             "`pystanfldcrf.features.motion` (sign rules), `.depth` (depth-line fit), "
             "`.tracks`, `.spatial`, `.flow`, `.context`.", "",
             "## 1. Lateral displacement between two frames (pixels, 30 fps)", "",
             "Level 1920x1080 camera, 60 deg hfov, pedestrians at X in [-6, 6] m, Z in [6, 30] m, "
             "lateral speed up to 2 m/s, closing speed (ego) 0-15 m/s; 9 body points, "
             "2000 pedestrians per row. RMSE of the estimate against fx dX / Z'.", "",
             "| motion | true RMS | raw du | paper | pinhole |", "|---|---|---|---|---|"]
    for label, r in lateral_study():
        lines.append(f"| {label} | {r['true rms']:.3f} | {r['raw du']:.3f} | {r['paper']:.3f} | "
                     f"{r['pinhole']:.3f} |")
    lines += ["", "The paper's construction removes the longitudinal part only where |u| = |v| "
              "(it uses r_x / r_z instead of u / v); the pinhole decomposition is exact.", "",
              "## 2. Motion feature a0 (9 points) on tracks", "",
              "100 tracks of 60 frames, pedestrian walking across at up to 1.8 m/s from 25-40 m "
              "while the ego vehicle closes at 0-10 m/s; box noise as a fraction of the box "
              "height per coordinate, Kalman-smoothed when noisy; frames 15-59. RMSE "
              "(px/frame) of a0 against the true lateral pixel speed (method raw = no "
              "longitudinal correction):", "",
              "| box noise | true RMS | raw | paper | pinhole |", "|---|---|---|---|---|"]
    for noise in (0.0, 0.01, 0.03):
        m = motion_study(noise)
        lines.append(f"| {noise:.0%} | {m['true rms']:.3f} | {m['raw']:.3f} | "
                     f"{m['paper']:.3f} | {m['pinhole']:.3f} |")
    lines += ["", "`track_features` and `motion_features` default to `method=\"paper\"` for "
              "fidelity to the paper; `method=\"pinhole\"` (one least-squares scale per box) "
              "is the more accurate choice unless boxes are very noisy.", "",
              "## 3. Depth lines on a level pinhole camera", "",
              "Lines y = cy + fy h / d (h = 1.4 m) at 10, 20, 30 m fitted with the exponential "
              "model; depth of ground points at the image centre column:", "",
              "| true depth (m) | estimate (m) | error |", "|---|---|---|"]
    for d, est in depth_study():
        err = "outside model" if np.isnan(est) else f"{100 * (est - d) / d:+.1f}%"
        est_s = "-" if np.isnan(est) else f"{est:.2f}"
        lines.append(f"| {d:g} | {est_s} | {err} |")
    k = kalman_study()
    lines += ["", "Exact at the three calibrated depths, a few percent between them; beyond the "
              "farthest line the exponential saturates at its asymptote k_c (the fitted "
              "horizon), so far points have no depth (an error, NaN or the range end, by "
              "`on_error`). Calibrate lines spanning the depths that matter.", "",
              "## 4. Kalman smoothing and gap filling", "",
              "200 tracks of 90 frames, box noise 3% of the height, one gap of 3-14 frames; "
              "RMSE in fractions of the box height (frames 10+):", "",
              "| noisy | smoothed | " + " | ".join(f"gap frames ({f})" for f in GAP_FILLS)
              + " |", "|---|---|" + "---|" * len(GAP_FILLS),
              f"| {k['noisy']:.4f} | {k['smoothed']:.4f} | " + " | ".join(
                  f"{k[f'gap frames, {f}']:.4f}" for f in GAP_FILLS) + " |", "",
              "`interpolate` reads the frame after the gap (offline); `predict` (the "
              "filter's constant-velocity prediction) and `hold` (the last filtered box) read "
              "only earlier frames (online).", "",
              "## 5. Optical-flow speed proxy", "",
              "512x288 frames, textured 110x50 rectangle on a static textured background; mean "
              "Farneback flow magnitude inside the (shrunk) rectangle box:", "",
              "| true px/frame | measured |", "|---|---|"]
    for true, meas in flow_study():
        lines.append(f"| {true} | {meas:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", required=True, help="markdown report to write")
    args = parser.parse_args(argv)
    text = _report()
    path = atomic.write_text(args.output, text, make_parents=True)
    logger.info("wrote %s", path)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
