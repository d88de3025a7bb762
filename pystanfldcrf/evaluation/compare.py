"""Paired comparison of two systems scored on the same sequences (bootstrap over sequences).

A difference of a few points between two systems' window accuracies on ~100 sequences may
be noise. :func:`paired_bootstrap` resamples *sequences* (with replacement, within each
sequence type so the type mix stays that of the data), recomputes both systems' pooled and
balanced accuracies in a window on each resample, and returns the observed difference
(a - b) with a percentile confidence interval. Frames of one sequence are never split,
because they are strongly dependent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .labels import SEQUENCE_TYPES
from .metrics import WINDOWS, ScoredSequences, _in_window, aligned_table


@dataclass
class Difference:
    """Observed a - b (percentage points) and its bootstrap percentile interval."""

    observed: float
    low: float
    high: float
    level: float

    def __str__(self) -> str:
        return (f"{self.observed:+.1f} ({self.level:.0%} CI {self.low:+.1f} .. "
                f"{self.high:+.1f})")


def _per_sequence_counts(scored: ScoredSequences, window: str) -> tuple[list, np.ndarray,
                                                                         np.ndarray]:
    """Sequence ids, frames in the window and correct frames in it, per sequence."""
    table = aligned_table(scored)
    start, end = WINDOWS[window]
    sub = table[_in_window(table, start, end)]
    g = sub.groupby("seq", sort=False)["correct"]
    n = g.size().reindex(scored.ids, fill_value=0).to_numpy(float)
    k = g.sum().reindex(scored.ids, fill_value=0).to_numpy(float)
    return list(scored.ids), n, k


def _accuracies(n: np.ndarray, k: np.ndarray, type_idx: dict[str, np.ndarray],
                sample: np.ndarray) -> tuple[float, float]:
    """(pooled %, balanced %) of the resampled sequences ``sample`` (indices)."""
    pooled = 100.0 * k[sample].sum() / max(n[sample].sum(), 1.0)
    per_type = []
    for idx in type_idx.values():
        s = sample[np.isin(sample, idx)]
        if n[s].sum() > 0:
            per_type.append(100.0 * k[s].sum() / n[s].sum())
    return float(pooled), float(np.mean(per_type)) if per_type else float("nan")


def paired_bootstrap(a: ScoredSequences, b: ScoredSequences, window: str = "2-0",
                     n_boot: int = 2000, level: float = 0.95, seed: int = 0
                     ) -> dict[str, Difference]:
    """{"pooled": Difference, "balanced": Difference} of a - b in ``window`` (see the
    module docstring). Both must score the same sequences (same ids, in any order)."""
    if sorted(a.ids) != sorted(b.ids):
        raise ValueError("the two systems were not scored on the same sequences (ids differ)")
    if window not in WINDOWS:
        raise ValueError(f"window {window!r} is not one of {list(WINDOWS)}")
    ids, na, ka = _per_sequence_counts(a, window)
    order = {sid: i for i, sid in enumerate(b.ids)}
    ids_b, nb, kb = _per_sequence_counts(b, window)
    perm = np.array([order[sid] for sid in ids])
    nb, kb = nb[perm], kb[perm]
    types = np.asarray(a.types, dtype=object)
    type_idx = {t: np.flatnonzero(types == t) for t in SEQUENCE_TYPES if (types == t).any()}
    everything = np.arange(len(ids))
    obs_a, obs_b = _accuracies(na, ka, type_idx, everything), _accuracies(nb, kb, type_idx,
                                                                           everything)
    rng = np.random.default_rng(seed)
    diffs = np.empty((n_boot, 2))
    for r in range(n_boot):
        sample = np.concatenate([rng.choice(idx, len(idx), replace=True)
                                 for idx in type_idx.values()])
        pa, ba = _accuracies(na, ka, type_idx, sample)
        pb, bb = _accuracies(nb, kb, type_idx, sample)
        diffs[r] = (pa - pb, ba - bb)
    lo, hi = (1 - level) / 2 * 100, (1 + level) / 2 * 100
    return {name: Difference(obs_a[j] - obs_b[j], float(np.percentile(diffs[:, j], lo)),
                             float(np.percentile(diffs[:, j], hi)), level)
            for j, name in enumerate(("pooled", "balanced"))}


__all__ = ["Difference", "paired_bootstrap"]
