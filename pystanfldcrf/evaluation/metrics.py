"""Time alignment around events, accuracy / probability curves, window accuracies and mt.

Conventions (the paper's, fixed here for every model family and dataset):

- Each evaluated sequence has filtered class probabilities ``proba`` of shape (T, K) whose
  columns follow ``classes``, a sequence type (see :mod:`.labels`) and an ``event`` index
  (0-based frame of the event *within the sequence*), at ``fps`` frames per second (15).
- Frame t of a sequence sits ``offset = event - t`` frames and
  ``time_before = offset / fps`` seconds *before* the event: positive before the event,
  0 at the event, negative after it. Curves are plotted against ``time_before`` with the
  axis running from large to small, as in the paper.
- The predicted label at a frame is the class of largest probability (ties go to the
  first class in ``classes``). A frame is *correct* when the predicted label equals the
  appropriate class of the sequence's type (the evaluation label; training labels with
  pred_ahead are a different thing).
- The *stopping probability* is P(NOT_CROSSING); the *appropriate-class probability* is
  the probability of the type's appropriate class.

Windows (:data:`WINDOWS`): window ``"a-b"`` is the closed interval of seconds before the
event [b, a] (a > b); it covers the frames with ``b <= time_before <= a`` (a tolerance
of 1e-9 s), i.e. at 15 fps: "2-0" = offsets 0..30 (31 frames), "1.5-0" = 0..22,
"1-0" = 0..15, "0.5-0" = 0..7, "0-(-0.5)" = -7..0, "0-(-1)" = -15..0. The accuracy in
a window for a group of types is pooled: correct (sequence, frame) pairs / all
(sequence, frame) pairs of sequences of those types whose frames fall in the window,
in percent. A sequence not covering the whole window contributes the frames it has.

mt (the paper's eq. 9, the model-selection metric) over the frames with
``-1 <= time_before <= 20/15`` (from 1.33 s before to 1 s after the event):

    mt = A + P - S

with A the pooled fraction of correct (sequence, frame) pairs, P the mean
appropriate-class probability over the same pairs, and S the mean over (type, offset)
cells with at least one sequence of the standard deviation (population, ddof=0) of the
appropriate-class probability across the sequences of that type at that offset. A, P and
S are fractions in [0, 1], so mt lies in [-1, 2]; higher is better.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .labels import APPROPRIATE_CLASS, FPS, NOT_CROSSING, SEQUENCE_TYPES, WINDOW_GROUPS

#: window name -> (start, end) in seconds before the event, start > end
WINDOWS: dict[str, tuple[float, float]] = {
    "2-0": (2.0, 0.0),
    "1.5-0": (1.5, 0.0),
    "1-0": (1.0, 0.0),
    "0.5-0": (0.5, 0.0),
    "0-(-0.5)": (0.0, -0.5),
    "0-(-1)": (0.0, -1.0),
}

#: the frames mt is averaged over: from pred_ahead = 20 frames (1.33 s) before to 1 s after
MT_WINDOW: tuple[float, float] = (20 / FPS, -1.0)

_EPS = 1e-9


@dataclass
class ScoredSequences:
    """Filtered probabilities of evaluated sequences with their types and event indices.

    proba: list of (T_i, K) arrays, columns ordered by ``classes``.
    classes: the K labels (ints, e.g. a model's ``classes_``).
    types: one sequence type per sequence (see :data:`.labels.SEQUENCE_TYPES`).
    events: event index of each sequence (0-based, within the sequence; may lie outside
        [0, T_i) only if the caller wants frames all before/after the event).
    ids: optional sequence identifiers (default "0", "1", ...).
    fps: frame rate (default 15).
    """

    proba: list[np.ndarray]
    classes: Sequence[int]
    types: list[str]
    events: list[int]
    ids: list[str] | None = None
    fps: float = FPS
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.proba)
        if not (len(self.types) == len(self.events) == n):
            raise ValueError(
                f"proba, types and events must have the same length, got {n}, "
                f"{len(self.types)}, {len(self.events)}"
            )
        if self.ids is None:
            self.ids = [str(i) for i in range(n)]
        elif len(self.ids) != n:
            raise ValueError(f"ids has length {len(self.ids)}, expected {n}")
        k = len(self.classes)
        for i, (p, t) in enumerate(zip(self.proba, self.types, strict=True)):
            p = np.asarray(p)
            if p.ndim != 2 or p.shape[1] != k:
                raise ValueError(f"proba[{i}] has shape {p.shape}, expected (T, {k})")
            if t not in APPROPRIATE_CLASS:
                raise ValueError(f"types[{i}] = {t!r} is not one of {SEQUENCE_TYPES}")
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")


def aligned_table(scored: ScoredSequences) -> pd.DataFrame:
    """One row per (sequence, frame): the long table every other metric is computed from.

    Columns: seq (id), type, frame (index in the sequence), offset (event - frame),
    time_before (offset / fps, seconds), p_stop (P(NOT_CROSSING)), p_appropriate,
    predicted, appropriate, correct (bool).
    """
    classes = np.asarray(list(scored.classes))
    parts = []
    for sid, p, typ, ev in zip(scored.ids, scored.proba, scored.types, scored.events,
                               strict=True):
        p = np.asarray(p, dtype=float)
        t = np.arange(p.shape[0])
        appr = APPROPRIATE_CLASS[typ]
        appr_col = np.flatnonzero(classes == appr)
        stop_col = np.flatnonzero(classes == NOT_CROSSING)
        p_appr = p[:, appr_col[0]] if appr_col.size else np.zeros(len(t))
        p_stop = p[:, stop_col[0]] if stop_col.size else np.zeros(len(t))
        pred = classes[np.argmax(p, axis=1)] if len(t) else np.zeros(0, dtype=int)
        offset = int(ev) - t
        parts.append(pd.DataFrame({
            "seq": sid, "type": typ, "frame": t, "offset": offset,
            "time_before": offset / scored.fps, "p_stop": p_stop, "p_appropriate": p_appr,
            "predicted": pred, "appropriate": appr, "correct": pred == appr,
        }))
    if not parts:
        return pd.DataFrame(columns=["seq", "type", "frame", "offset", "time_before", "p_stop",
                                     "p_appropriate", "predicted", "appropriate", "correct"])
    return pd.concat(parts, ignore_index=True)


def _in_window(table: pd.DataFrame, start: float, end: float) -> pd.Series:
    tb = table["time_before"]
    return (tb >= end - _EPS) & (tb <= start + _EPS)


def curves(table: pd.DataFrame, types: Sequence[str] = SEQUENCE_TYPES) -> dict[str, dict]:
    """Accuracy and probabilities vs time per type.

    Returns {type: {"time_before_s": [...], "offset": [...], "n": [...], "accuracy": [%],
    "p_stop_mean", "p_stop_std", "p_appropriate_mean", "p_appropriate_std"}}, each list
    ordered by decreasing time_before (from early before the event to after it); std is the
    population std across the sequences present at that offset. Types without sequences
    are omitted.
    """
    out: dict[str, dict] = {}
    for typ in types:
        sub = table[table["type"] == typ]
        if sub.empty:
            continue
        g = sub.groupby("offset", sort=True)
        agg = pd.DataFrame({
            "time_before_s": g["time_before"].first(),
            "n": g.size(),
            "accuracy": g["correct"].mean() * 100.0,
            "p_stop_mean": g["p_stop"].mean(),
            "p_stop_std": g["p_stop"].std(ddof=0),
            "p_appropriate_mean": g["p_appropriate"].mean(),
            "p_appropriate_std": g["p_appropriate"].std(ddof=0),
        }).sort_index(ascending=False)
        out[typ] = {"offset": [int(o) for o in agg.index]}
        for c in agg.columns:
            out[typ][c] = [int(v) for v in agg[c]] if c == "n" else [float(v) for v in agg[c]]
    return out


def window_accuracy(table: pd.DataFrame, types: Sequence[str], window: str | tuple[float, float]
                    ) -> float | None:
    """Pooled accuracy (%) of the given types in a window; None when no frame falls in it."""
    start, end = WINDOWS[window] if isinstance(window, str) else window
    sel = table["type"].isin(list(types)) & _in_window(table, start, end)
    if not sel.any():
        return None
    return float(table.loc[sel, "correct"].mean() * 100.0)


def window_table(table: pd.DataFrame, groups: dict[str, Sequence[str]] | None = None
                 ) -> dict[str, dict[str, float | None]]:
    """{group: {window: accuracy %}} for every window of :data:`WINDOWS`.

    groups defaults to :data:`.labels.WINDOW_GROUPS` ("stand_start", "cross_stop",
    "overall"); pass e.g. {"crossing": ["crossing"], ...} for per-type tables.
    """
    groups = WINDOW_GROUPS if groups is None else groups
    return {name: {w: window_accuracy(table, types, w) for w in WINDOWS}
            for name, types in groups.items()}


def frame_accuracy(table: pd.DataFrame) -> float | None:
    """Accuracy (%) over every frame of every sequence (no window)."""
    if table.empty:
        return None
    return float(table["correct"].mean() * 100.0)


def mt_components(table: pd.DataFrame, window: tuple[float, float] = MT_WINDOW
                  ) -> dict[str, float]:
    """A, P, S and mt = A + P - S (see the module docstring); NaN when the window is empty."""
    sub = table[_in_window(table, *window)]
    if sub.empty:
        return {"A": float("nan"), "P": float("nan"), "S": float("nan"), "mt": float("nan")}
    a = float(sub["correct"].mean())
    p = float(sub["p_appropriate"].mean())
    s = float(sub.groupby(["type", "offset"])["p_appropriate"].std(ddof=0).mean())
    return {"A": a, "P": p, "S": s, "mt": a + p - s}


def mt_score(table: pd.DataFrame, window: tuple[float, float] = MT_WINDOW) -> float:
    """The paper's selection metric mt (eq. 9); higher is better."""
    return mt_components(table, window)["mt"]


def evaluate(scored: ScoredSequences) -> dict:
    """Everything a report needs for one system: windows, per-type windows, curves, mt."""
    table = aligned_table(scored)
    per_type = {t: [t] for t in SEQUENCE_TYPES if (table["type"] == t).any()}
    return {
        "windows": window_table(table),
        "windows_per_type": window_table(table, per_type),
        "frame_accuracy": frame_accuracy(table),
        "mt": mt_components(table),
        "curves": curves(table),
    }


def constant_predictor(scored: ScoredSequences, label: int) -> ScoredSequences:
    """The same sequences predicted by a constant classifier that always says ``label``
    (probability 1): the reference a window table should be read against, since the
    pooled accuracies reward the majority class (e.g. crossing + starting in JAAD)."""
    classes = [int(c) for c in scored.classes]
    if label not in classes:
        raise ValueError(f"label {label} is not one of the classes {classes}")
    col = classes.index(label)
    proba = []
    for p in scored.proba:
        q = np.zeros(np.shape(p))
        q[:, col] = 1.0
        proba.append(q)
    return ScoredSequences(proba, classes, list(scored.types), list(scored.events),
                           list(scored.ids), scored.fps)


def balanced_accuracy(windows_per_type: dict[str, dict[str, float | None]], window: str
                      ) -> float | None:
    """Mean over the sequence types of their accuracy in ``window`` (types without frames in
    it are left out): every type counts the same, whatever its number of frames."""
    vals = [w.get(window) for w in windows_per_type.values()]
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def lead_time(curve: dict, threshold: float = 70.0) -> float | None:
    """How early a type's accuracy reaches ``threshold`` % and stays there until the event:
    the largest time_before >= 0 such that the accuracy curve (:func:`curves`, one type) is
    >= threshold at every offset from it down to the event (0 s). None when the accuracy
    at the event is below the threshold (or the curve has no frame at the event). The
    paper's abstract states its stopping result this way (70 % accuracy at least 0.9 s
    before the event, vs 0.38 s for the previous best system)."""
    pairs = sorted(((t, a) for t, a in zip(curve["time_before_s"], curve["accuracy"],
                                           strict=True) if t >= -_EPS), key=lambda p: p[0])
    if not pairs or abs(pairs[0][0]) > _EPS or pairs[0][1] < threshold:
        return None
    lead = 0.0
    for t, a in pairs:
        if a < threshold:
            break
        lead = t
    return float(lead)


def balanced_window_score(table: pd.DataFrame, window: tuple[float, float] = MT_WINDOW
                          ) -> float:
    """Mean over the sequence types of their accuracy (fraction) in ``window`` (default the
    mt window): a selection score on which every constant predictor gets 1 / (number of
    classes among the types), i.e. 0.5; NaN when the window is empty."""
    sub = table[_in_window(table, *window)]
    if sub.empty:
        return float("nan")
    return float(sub.groupby("type")["correct"].mean().mean())


#: model-selection scores of the nested CV: "mt" (the paper's eq. 9, the default) or
#: "balanced" (beyond the paper: per-type mean accuracy over the same frames)
SELECTION_SCORES = {"mt": mt_score, "balanced": balanced_window_score}
