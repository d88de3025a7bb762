"""Figures of the simulated NTU report: the cameras, the curves and the sequences.

All written atomically through :mod:`pystanfldcrf.evaluation.plots` (matplotlib, Agg).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import aligned_table
from pystanfldcrf.evaluation.plots import PRED_AHEAD_S, _save, plot_sequences, plt
from pystanfldcrf.simulator import CAMERA_NAMES, SimulationConfig, simulate_scene

from .scenes import SceneRecord

XLIM = (3.0, -1.5)


def _decorate(ax, title: str, ylabel: str) -> None:
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axvline(PRED_AHEAD_S, color="k", lw=0.6, ls=":")
    ax.axvline(2.0, color="grey", lw=0.6, ls="--")
    ax.set_xlim(*XLIM)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("time before the event (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _line(ax, c: dict, key: str, name: str, band: str | None = None, min_n: int = 3) -> None:
    keep = [i for i, n in enumerate(c["n"]) if n >= min_n]
    x = [c["time_before_s"][i] for i in keep]
    y = [c[key][i] for i in keep]
    ls = "--" if name.startswith("LSTM") else "-"
    (line,) = ax.plot(x, y, ls, label=name, lw=1.3)
    if band:
        s = [c[band][i] for i in keep]
        ax.fill_between(x, np.subtract(y, s), np.add(y, s), color=line.get_color(), alpha=0.08)


def plot_stopping(systems: dict[str, dict], analysis: dict, path, n_all: int, n_pos: int
                  ) -> Path:
    """2 x 2: mean stopping probability and accuracy vs time, all stopping sequences and
    those with positive vehicle context."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.6), layout="constrained")
    for col, (label, n, get) in enumerate((
            ("all stopping sequences", n_all, lambda name: systems[name]["curves"]
             .get("stopping")),
            ("stopping, positive vehicle context", n_pos, lambda name: analysis["systems"]
             [name]["curves_positive_context"].get("stopping")))):
        for name in systems:
            c = get(name)
            if c:
                _line(axes[0, col], c, "p_stop_mean", name, "p_stop_std")
                _line(axes[1, col], c, "accuracy", name)
        axes[0, col].axhline(0.6, color="grey", lw=0.6)
        axes[1, col].axhline(70.0, color="grey", lw=0.6)
        axes[0, col].set_ylim(-0.05, 1.05)
        axes[1, col].set_ylim(-2, 102)
        _decorate(axes[0, col], f"P(stopping), {label} (n = {n})", "mean P(not-crossing)")
        _decorate(axes[1, col], f"accuracy, {label} (n = {n})", "accuracy (%)")
        axes[0, col].legend(fontsize=7)
    return _save(fig, path)


def plot_crossing_overall(systems: dict[str, dict], analysis: dict, path) -> Path:
    """Crossing accuracy and P(crossing) vs time, and the overall accuracy vs time."""
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2), layout="constrained")
    for name, e in systems.items():
        c = e["curves"].get("crossing")
        if c:
            _line(axes[0], c, "accuracy", name)
            _line(axes[1], c, "p_appropriate_mean", name, "p_appropriate_std")
        _line(axes[2], analysis["systems"][name]["overall_curve"], "accuracy", name)
    _decorate(axes[0], "crossing: accuracy", "accuracy (%)")
    _decorate(axes[1], "crossing: P(crossing)", "mean P(crossing)")
    _decorate(axes[2], "overall (crossing + stopping): accuracy", "accuracy (%)")
    axes[0].set_ylim(-2, 102)
    axes[1].set_ylim(-0.05, 1.05)
    axes[2].set_ylim(-2, 102)
    axes[2].legend(fontsize=7)
    return _save(fig, path)


def plot_lead_times(analysis: dict, path, base: str, other: str) -> Path | None:
    """Per stopping sequence: lead time of ``other`` against ``base`` (points above the
    diagonal: ``other`` predicts stopping earlier)."""
    s = analysis["systems"]
    if base not in s or other not in s:
        return None
    a = s[base]["stopping_lead"]["per_sequence"]
    b = s[other]["stopping_lead"]["per_sequence"]
    ids = list(a)
    x = np.array([-1.5 if a[i] is None else a[i] for i in ids])
    y = np.array([-1.5 if b.get(i) is None else b[i] for i in ids])
    fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
    ax.scatter(x, y, s=14)
    lo, hi = min(x.min(), y.min()) - 0.1, max(x.max(), y.max()) + 0.1
    ax.plot([lo, hi], [lo, hi], "k", lw=0.7)
    ax.set_xlabel(f"{base}: lead time (s)")
    ax.set_ylabel(f"{other}: lead time (s)")
    ax.set_title("stopping lead time per sequence (-1.5 = never)", fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_sequence_panels(runs: dict, path_of) -> dict[str, str]:
    """Per system, every sequence's P(not-crossing) vs time with failed cases in red."""
    out = {}
    for name, run in runs.items():
        path = Path(path_of(name))
        plot_sequences(aligned_table(run.scored), path, f"{name}: per-sequence outputs",
                       types=("crossing", "stopping"))
        out[name] = path.name
    return out


def plot_camera_plan(sim: SimulationConfig, path) -> Path:
    """Top-down plan of the crossing: lanes and their directions, the pedestrians' path,
    each camera's position and horizontal field of view, the depth lines."""
    lay = sim.layout
    fig, ax = plt.subplots(figsize=(12, 3.6), layout="constrained")
    x0, x1 = lay.crossing_x - 90, lay.crossing_x + 90
    ax.fill_between([x0, x1], 0, lay.road_width, color="0.55")
    ax.plot([x0, x1], [lay.lane_width] * 2, "w--", lw=1)
    ax.annotate("", (lay.crossing_x + 45, lay.lane_width / 2),
                (lay.crossing_x - 45, lay.lane_width / 2),
                arrowprops={"arrowstyle": "->", "color": "w"})
    ax.text(lay.crossing_x - 80, lay.lane_width / 2, "near lane ->", color="w", va="center")
    ax.annotate("", (lay.crossing_x - 45, 1.5 * lay.lane_width),
                (lay.crossing_x + 45, 1.5 * lay.lane_width),
                arrowprops={"arrowstyle": "->", "color": "w"})
    ax.text(lay.crossing_x + 58, 1.5 * lay.lane_width, "<- far lane", color="w", va="center")
    ax.fill_between([lay.crossing_x - 1.5, lay.crossing_x + 1.5], 0, lay.road_width,
                    color="w", alpha=0.5)
    ax.annotate("pedestrian", (lay.crossing_x, 0), (lay.crossing_x, -11),
                arrowprops={"arrowstyle": "->", "color": "tab:green"}, color="tab:green",
                ha="center")
    colors = ("tab:blue", "tab:red", "tab:purple", "tab:orange")
    for i, cam in enumerate(sim.cameras):
        name = CAMERA_NAMES[i] if i < len(CAMERA_NAMES) else str(i)
        cx, cy = cam.position[0], cam.position[1]
        half = math.radians(cam.hfov_deg / 2)
        yaw = math.radians(cam.yaw_deg)
        r = 120.0
        for a in (yaw - half, yaw + half):
            ax.plot([cx, cx + r * math.cos(a)], [cy, cy + r * math.sin(a)], color=colors[i],
                    lw=0.8)
        ax.plot(cx, cy, "o", color=colors[i])
        ax.text(cx, cy - 2.2, f"camera {name} ({cam.position[2]:g} m pole)", color=colors[i],
                ha="center", va="top", fontsize=8)
        sign = 1.0 if math.cos(yaw) > 0 else -1.0
        for d in sim.depth_line_distances:
            ax.plot([cx + sign * d] * 2, [0, lay.road_width], color=colors[i], lw=0.6, ls=":")
    ax.set_xlim(x0, x1)
    ax.set_ylim(-14, 12)
    ax.set_aspect("equal")
    ax.set_xlabel("x along the road (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("plan: cameras, fields of view (solid) and depth lines (dotted)", fontsize=10)
    return _save(fig, path)


def boxed_frame(view, k: int, conversion: int, vehicle_colour: tuple[int, int, int]
                ) -> np.ndarray:
    """Frame k of a camera view in colour (conversion: an OpenCV GRAY2RGB/BGR
    code), its vehicle boxes in vehicle_colour and the observed pedestrian's box green."""
    import cv2

    img = cv2.cvtColor(view.frames[k], conversion)
    for b in view.vehicles_at(k):
        cv2.rectangle(img, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), vehicle_colour, 1)
    if view.ped_observed[k]:
        b = view.ped_boxes[k]
        cv2.rectangle(img, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 200, 0), 1)
    return img


def write_camera_views(path, records: list[SceneRecord], sim: SimulationConfig | None
                       ) -> Path:
    """One frame of each camera side by side: the first stopping scene at the pedestrian's
    decision, detected pedestrian box green, vehicle boxes red."""
    import cv2

    rec = next((r for r in records if r.kind == "stopping"), records[0])
    scene = simulate_scene(rec.kind, rec.seed, sim, render=True)
    k = scene.truth.decision_frame if scene.truth.decision_frame is not None else \
        scene.event_frame
    panels = []
    for i, view in enumerate(scene.views):
        img = boxed_frame(view, k, cv2.COLOR_GRAY2BGR, vehicle_colour=(0, 0, 255))
        name = CAMERA_NAMES[i] if i < len(CAMERA_NAMES) else str(i)
        cv2.putText(img, f"camera {name}", (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 0), 1)
        panels.append(img)
        panels.append(np.full((img.shape[0], 4, 3), 255, np.uint8))
    img = cv2.resize(np.hstack(panels[:-1]), None, fx=2, fy=2,
                     interpolation=cv2.INTER_NEAREST)
    ok, encoded = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"could not encode {path}")
    return atomic.write_bytes(path, encoded.tobytes())


__all__ = ["plot_camera_plan", "plot_crossing_overall", "plot_lead_times",
           "plot_sequence_panels", "plot_stopping", "write_camera_views"]
