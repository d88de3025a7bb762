"""When is stopping predicted? Per-sequence lead times, curve thresholds, paired intervals.

- :func:`stopping_lead_times`: per stopping sequence, how long before the stopping instant
  the online prediction became not-crossing for good.
- :func:`curve_crossing_time`: from when a curve (mean stopping probability, accuracy)
  stays above a level up to its last point.
- :func:`paired_advance`: lead time of one system minus another's over the same stopping
  sequences, with a bootstrap 95 % interval over sequences.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from pystanfldcrf.evaluation import NOT_CROSSING

#: lead time given to a stopping sequence that is never predicted (later than any frame)
NEVER_PREDICTED_S = -1.5


def stopping_lead_times(table: pd.DataFrame) -> pd.Series:
    """Per stopping sequence of an aligned table, the earliest ``time_before`` from which
    every later frame is predicted not-crossing; NaN when the last frame is not (never
    predicted). Negative values: predicted only after the event."""
    out = {}
    for sid, g in table[table["type"] == "stopping"].groupby("seq", sort=False):
        g = g.sort_values("frame")
        stop = (g["predicted"] == NOT_CROSSING).to_numpy()
        if not stop[-1]:
            out[sid] = math.nan
            continue
        wrong = np.flatnonzero(~stop)
        first = 0 if wrong.size == 0 else int(wrong[-1]) + 1
        out[sid] = float(g["time_before"].iloc[first])
    return pd.Series(out, name="lead_s", dtype=float)


def curve_crossing_time(curve: dict, key: str = "p_stop_mean", level: float = 0.5,
                        min_n: int = 3) -> float | None:
    """Earliest time before the event from which ``curve[key]`` stays above ``level`` up to
    the curve's last point (points with at least ``min_n`` sequences); None if the last
    point is not above it."""
    pts = [(t, v) for t, v, n in zip(curve["time_before_s"], curve[key], curve["n"],
                                     strict=True) if n >= min_n]
    if not pts or pts[-1][1] <= level:
        return None
    t_first = pts[-1][0]
    for t, v in reversed(pts):
        if v <= level:
            break
        t_first = t
    return float(t_first)


def paired_advance(base: pd.Series, other: pd.Series, seed: int = 0,
                   n_boot: int = 2000) -> dict:
    """Lead time of ``other`` minus ``base`` over the sequences of ``base`` (never predicted
    counts as :data:`NEVER_PREDICTED_S`), with a percentile bootstrap 95 % interval over
    sequences; positive = ``other`` predicts stopping earlier."""
    a = base.fillna(NEVER_PREDICTED_S)
    b = other.reindex(a.index).fillna(NEVER_PREDICTED_S)
    d = (b - a).to_numpy()
    if d.size == 0:
        return {"n": 0, "mean_s": None, "median_s": None, "ci95_s": [None, None],
                "earlier": 0, "later": 0, "same": 0}
    rng = np.random.default_rng(seed)
    boots = rng.choice(d, size=(n_boot, d.size), replace=True).mean(axis=1)
    return {"n": int(d.size), "mean_s": float(d.mean()), "median_s": float(np.median(d)),
            "ci95_s": [float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))],
            "earlier": int((d > 1e-9).sum()), "later": int((d < -1e-9).sum()),
            "same": int((np.abs(d) <= 1e-9).sum())}


def lead_summary(lead: pd.Series) -> dict:
    """Count, predicted count, mean / median lead and the per-sequence values."""
    ok = lead.dropna()
    return {"n": int(lead.size), "predicted": int(ok.size),
            "mean_s": float(ok.mean()) if ok.size else None,
            "median_s": float(ok.median()) if ok.size else None,
            "per_sequence": {k: (None if math.isnan(v) else float(v)) for k, v in lead.items()}}


__all__ = ["NEVER_PREDICTED_S", "curve_crossing_time", "lead_summary", "paired_advance",
           "stopping_lead_times"]
