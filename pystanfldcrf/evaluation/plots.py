"""Matplotlib (Agg) plots of the curves of :func:`.metrics.curves` and per-sequence curves.

The x axis is seconds before the event, running from left (early) to right (after the
event), as in the paper; a vertical line marks the event (0 s) and a dotted one the
pred_ahead horizon (1.33 s). Figures are written atomically (temporary file + os.replace).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from ..atomic import atomic_path  # noqa: E402
from .labels import FPS, SEQUENCE_TYPES  # noqa: E402
from .metrics import WINDOWS, window_accuracy  # noqa: E402

PRED_AHEAD_S = 20 / FPS


def _save(fig, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # hidden ``.NAME.*.tmp``: the name --resume recognises as left by a killed run
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight",
                        format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def _axes(n: int, title: str):
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.8 * rows), squeeze=False,
                             layout="constrained")
    fig.suptitle(title)
    return fig, [ax for row in axes for ax in row]


def _decorate(ax, typ: str, ylabel: str, xlim: tuple[float, float] | None) -> None:
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axvline(PRED_AHEAD_S, color="k", lw=0.6, ls=":")
    if xlim:
        ax.set_xlim(*xlim)
    else:
        ax.invert_xaxis()
    ax.set_title(typ)
    ax.set_xlabel("time before event (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _kept(curve: dict, keep: list[int], key: str) -> list:
    return [curve[key][i] for i in keep]


def _curve_panels(systems: dict[str, dict], path, types: Sequence[str], title: str,
                  ylabel: str, ylim: tuple[float, float], xlim: tuple[float, float] | None,
                  min_n: int, draw: Callable[..., None]) -> Path:
    """One panel per sequence type, ``draw(ax, system, pick)`` per system with a curve for
    that type, where ``pick(key)`` is the curve's ``key`` values at the points that have
    at least ``min_n`` sequences."""
    types = [t for t in types if any(t in c for c in systems.values())]
    fig, axes = _axes(max(1, len(types)), title)
    for ax, typ in zip(axes, types, strict=False):
        for name, cv in systems.items():
            c = cv.get(typ)
            if not c:
                continue
            keep = [i for i, n in enumerate(c["n"]) if n >= min_n]
            draw(ax, name, partial(_kept, c, keep))
        ax.set_ylim(*ylim)
        _decorate(ax, typ, ylabel, xlim)
        ax.legend(fontsize=7)
    for ax in axes[len(types):]:
        ax.set_visible(False)
    return _save(fig, path)


def plot_accuracy(systems: dict[str, dict], path, types: Sequence[str] = SEQUENCE_TYPES,
                  xlim: tuple[float, float] | None = (3.0, -1.5), min_n: int = 1) -> Path:
    """Accuracy (%) vs time before the event, one panel per type, one line per system.

    systems: {system name: curves dict of :func:`.metrics.curves`}.
    """
    def draw(ax, name, pick):
        ax.plot(pick("time_before_s"), pick("accuracy"), label=name)

    return _curve_panels(systems, path, types, "Accuracy vs time before the event",
                         "accuracy (%)", (-2, 102), xlim, min_n, draw)


def plot_probability(systems: dict[str, dict], path, types: Sequence[str] = SEQUENCE_TYPES,
                     xlim: tuple[float, float] | None = (3.0, -1.5), min_n: int = 1) -> Path:
    """Mean stopping probability P(not-crossing) +- one std vs time, per type and system."""
    def draw(ax, name, pick):
        x, m, s = pick("time_before_s"), pick("p_stop_mean"), pick("p_stop_std")
        (line,) = ax.plot(x, m, label=name)
        ax.fill_between(x, [a - b for a, b in zip(m, s, strict=True)],
                        [a + b for a, b in zip(m, s, strict=True)],
                        color=line.get_color(), alpha=0.15)

    return _curve_panels(systems, path, types, "Stopping probability (mean +- std) vs time",
                         "P(not-crossing)", (-0.05, 1.05), xlim, min_n, draw)


def failed_sequences(table: pd.DataFrame, window: str = "0-(-1)") -> list[str]:
    """Ids of sequences with accuracy below 50 % in ``window`` (default: the second after
    the event): the "failed cases" highlighted in :func:`plot_sequences`."""
    out = []
    for sid, sub in table.groupby("seq", sort=False):
        acc = window_accuracy(sub, list(sub["type"].unique()), WINDOWS[window])
        if acc is not None and acc < 50.0:
            out.append(str(sid))
    return out


def plot_sequences(table: pd.DataFrame, path, title: str,
                   types: Sequence[str] = SEQUENCE_TYPES,
                   xlim: tuple[float, float] | None = (3.0, -1.5)) -> Path:
    """Every sequence's P(not-crossing) vs time, per type; failed cases in red."""
    failed = set(failed_sequences(table))
    types = [t for t in types if (table["type"] == t).any()]
    fig, axes = _axes(max(1, len(types)), title)
    for ax, typ in zip(axes, types, strict=False):
        sub = table[table["type"] == typ]
        n_fail = 0
        for sid, s in sub.groupby("seq", sort=False):
            bad = str(sid) in failed
            n_fail += bad
            ax.plot(s["time_before"], s["p_stop"], color="tab:red" if bad else "tab:blue",
                    alpha=0.9 if bad else 0.3, lw=1.2 if bad else 0.8)
        n = sub["seq"].nunique()
        _decorate(ax, f"{typ}: {n_fail} of {n} failed (red)", "P(not-crossing)", xlim)
        ax.set_ylim(-0.05, 1.05)
    for ax in axes[len(types):]:
        ax.set_visible(False)
    return _save(fig, path)


def plot_binned_accuracy(systems: dict[str, dict[str, dict[str, dict]]], bins: Sequence[str],
                         path, title: str, xlabel: str, min_frames: int = 0) -> Path:
    """One panel per type: accuracy (%) per bin of each system, from
    ``{system: {type: {bin: {"accuracy": pct, "n": frames}}}}``; bins with fewer than
    ``min_frames`` frames are drawn hollow."""
    types = [t for t in SEQUENCE_TYPES if any(t in v for v in systems.values())]
    fig, axes = _axes(max(1, len(types)), title)
    x = list(range(len(bins)))
    for ax, typ in zip(axes, types, strict=False):
        for name, per_type in systems.items():
            cells = per_type.get(typ, {})
            ys = [cells[b]["accuracy"] if b in cells else float("nan") for b in bins]
            (line,) = ax.plot(x, ys, lw=1.4, label=name)
            small = [i for i, b in enumerate(bins) if b in cells and cells[b]["n"] < min_frames]
            big = [i for i, b in enumerate(bins) if b in cells and cells[b]["n"] >= min_frames]
            ax.plot(big, [ys[i] for i in big], "o", color=line.get_color(), ms=4)
            ax.plot(small, [ys[i] for i in small], "o", mfc="none", color=line.get_color(),
                    ms=4)
        ax.set_xticks(x, list(bins))
        ax.set_ylim(-2, 102)
        ax.set_title(typ)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("accuracy (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[len(types):]:
        ax.set_visible(False)
    return _save(fig, path)


def plot_runtime(systems: dict[str, tuple[float, float]], path) -> Path:
    """Training seconds per outer fold and inference microseconds per frame, one bar per
    system (log scales): the paper's runtime comparison. systems: {name: (train_s,
    infer_us)}."""
    names = list(systems)
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.5 * len(names) + 2.0), layout="constrained")
    for ax, idx, label in ((axes[0], 0, "training time per outer fold (s)"),
                           (axes[1], 1, "inference time per frame (us)")):
        vals = [systems[n][idx] for n in names]
        colors = ["tab:blue" if n.startswith("FLDCRF") else "tab:orange" for n in names]
        ax.barh(names, vals, color=colors)
        ax.set_xscale("log")
        ax.invert_yaxis()
        ax.set_xlabel(label)
        ax.grid(alpha=0.3, axis="x")
        for y, v in enumerate(vals):
            ax.text(v, y, f" {v:.3g}", va="center", fontsize=8)
    fig.suptitle("Training and inference time (outer-fold refits)")
    return _save(fig, path)
