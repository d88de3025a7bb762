"""The demo's animation: two scenes seen by both cameras, beside FLDCRF's online P(stop).

:func:`write_scenes_animation` writes a GIF (Pillow, through matplotlib's writer) of one
stopping and one crossing scene of the run, the first of each kind (not picked by their
results): per scene, both cameras' frames with the detected pedestrian (green) and
vehicle boxes (red), and beside them the online (filtered) P(not-crossing) of two systems
drawn up to the current frame, the stopping instant (or, for the crossing scene, the
instant the kerb is reached) marked, over :data:`SPAN_S` around it.
:func:`write_scenes_still` writes one frame of it as a PNG: the stopping scene 1 s before
its stopping instant, with the full curves.

The probabilities are the run's outer-test predictions (each scene predicted by models
that never saw it); the frames are re-rendered from the scene's seed (the simulator is
deterministic), cut to the sequence's first frame as the features are.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import NOT_CROSSING
from pystanfldcrf.evaluation.plots import plt
from pystanfldcrf.simulator import CAMERA_NAMES, SimulationConfig, simulate_scene

from .figures import boxed_frame
from .scenes import SceneRecord, cut_scene

#: every this many frames of the 15 fps scenes becomes a frame of the animation
FRAME_STEP = 3
#: seconds before the stopping instant of the still
STILL_BEFORE_S = 1.0
#: the animated span (s from the event): the last seconds of the approach and the stop
SPAN_S = (-4.0, 1.5)


def _p_stop(run, sid: str) -> np.ndarray:
    scored = run.scored
    i = list(scored.ids).index(sid)
    k = list(scored.classes).index(NOT_CROSSING)
    return np.asarray(scored.proba[i])[:, k]


def _panel(view, k: int) -> np.ndarray:
    import cv2

    return boxed_frame(view, k, cv2.COLOR_GRAY2RGB, vehicle_colour=(230, 30, 30))


class _Scenes:
    """The two scenes' frames and curves, and a figure that draws frame ``k``."""

    def __init__(self, records: list[SceneRecord], runs: dict, systems: tuple[str, str],
                 sim: SimulationConfig | None, fps: float) -> None:
        self.fps = fps
        self.systems = systems
        self.rows = []
        for kind in ("stopping", "crossing"):
            rec = next(r for r in records if r.kind == kind)
            scene = cut_scene(simulate_scene(rec.kind, rec.seed, sim, render=True),
                              rec.first_frame)
            self.rows.append({"rec": rec, "scene": scene,
                              "p": [_p_stop(runs[s], rec.sid) for s in systems]})
        self.offsets = range(int(round(SPAN_S[0] * fps)), int(round(SPAN_S[1] * fps)) + 1)
        self.fig, axes = plt.subplots(2, 3, figsize=(11.5, 4.6),
                                      gridspec_kw={"width_ratios": [1, 1, 1.15]},
                                      layout="constrained")
        self.axes = axes
        self.images, self.lines, self.cursors, self.titles = [], [], [], []
        for row, r in zip(axes, self.rows, strict=True):
            rec = r["rec"]
            t = (np.arange(rec.n_frames) - rec.event_frame) / fps
            ims = []
            for c, ax in enumerate(row[:2]):
                ims.append(ax.imshow(_panel(r["scene"].views[c], 0)))
                ax.set_axis_off()
                name = CAMERA_NAMES[c] if c < len(CAMERA_NAMES) else str(c)
                ax.set_title(f"{rec.kind} scene, camera {name}", fontsize=9)
            self.images.append(ims)
            ax = row[2]
            lines = [ax.plot([], [], lw=1.6, ls=ls, label=s)[0]
                     for s, ls in zip(systems, ("--", "-"), strict=True)]
            ax.axvline(0.0, color="k", lw=0.9)
            ax.axhline(0.5, color="grey", lw=0.6, ls=":")
            ax.text(0.03, 0.93, "stopping instant" if rec.kind == "stopping" else
                    "kerb reached", transform=ax.get_yaxis_transform(), fontsize=7,
                    va="top")
            ax.set_xlim(*SPAN_S)
            ax.set_ylim(-0.02, 1.02)
            ax.set_ylabel("P(stop), online", fontsize=8)
            ax.set_xlabel("seconds from the event", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6.5, loc="center left")
            self.cursors.append(ax.axvline(t[0], color="tab:red", lw=0.8))
            self.titles.append(ax.set_title("", fontsize=8))
            self.lines.append((lines, t))

    def draw(self, offset: int, full: bool = False) -> None:
        """Draw the frame ``offset`` frames from each scene's event."""
        for r, ims, (lines, t), cursor, title in zip(
                self.rows, self.images, self.lines, self.cursors, self.titles, strict=True):
            kk = int(np.clip(r["rec"].event_frame + offset, 0, r["rec"].n_frames - 1))
            for c, im in enumerate(ims):
                im.set_data(_panel(r["scene"].views[c], kk))
            upto = len(t) if full else kk + 1
            for line, p in zip(lines, r["p"], strict=True):
                line.set_data(t[:upto], p[:upto])
            cursor.set_xdata([t[kk], t[kk]])
            title.set_text(f"t = {t[kk]:+.1f} s; P(stop): " + " / ".join(
                f"{p[kk]:.2f}" for p in r["p"]))


def write_scenes_animation(path, records: list[SceneRecord], runs: dict,
                           systems: tuple[str, str], sim: SimulationConfig | None = None,
                           fps: float = 15.0) -> Path:
    """The GIF (see the module docstring); ``systems``: (without, with vehicle context)."""
    from matplotlib.animation import PillowWriter

    path = Path(path)
    s = _Scenes(records, runs, systems, sim, fps)
    writer = PillowWriter(fps=fps / FRAME_STEP)
    tmp = path.with_name(f".tmp-{path.name}")  # (Pillow picks the format by the suffix)
    with writer.saving(s.fig, str(tmp), dpi=60):
        for offset in s.offsets[::FRAME_STEP]:
            s.draw(offset)
            writer.grab_frame()
    plt.close(s.fig)
    tmp.replace(path)
    return path


def write_scenes_still(path, records: list[SceneRecord], runs: dict,
                       systems: tuple[str, str], sim: SimulationConfig | None = None,
                       fps: float = 15.0) -> Path:
    """One frame of the animation (the stopping scene 1 s before its stopping instant)
    with the whole curves, as a PNG."""
    s = _Scenes(records, runs, systems, sim, fps)
    s.draw(-int(round(STILL_BEFORE_S * fps)), full=True)
    buf = io.BytesIO()
    s.fig.savefig(buf, format="png", dpi=90)
    plt.close(s.fig)
    return atomic.write_bytes(path, buf.getvalue())


__all__ = ["FRAME_STEP", "SPAN_S", "write_scenes_animation", "write_scenes_still"]
