"""What the JAAD report computes from the outer-test predictions and the sequences, beyond
the window tables of :mod:`pystanfldcrf.evaluation.metrics`: accuracy by track age, the
constant predictors' entries, the ego-label and motion-direction mix, the pairs of systems
the paper's claims compare."""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation.labels import CROSSING, NOT_CROSSING, SEQUENCE_TYPES
from pystanfldcrf.evaluation.metrics import aligned_table, constant_predictor
from pystanfldcrf.evaluation.results import scored_entry
from pystanfldcrf.features import EGO_ACTIONS

#: track-age bins of the drift check (sampled frames since the track's first frame)
AGE_BINS: tuple[str, ...] = ("0-9", "10-19", "20-29", "30-39", "40-49", "50-59", "60+")
#: bins with fewer frames than this are left out of the age spread (they are shown)
AGE_MIN_FRAMES = 30


def age_bin_index(age):
    """Index into :data:`AGE_BINS` of a track age (sampled frames since the track's first
    frame; scalar or array): 10-frame bins, the last one open."""
    return np.minimum(age // 10, len(AGE_BINS) - 1)


def _age_binned(scored, starts: dict[str, int]):
    """The aligned frame table of ``scored`` with each frame's track-age bin index
    (``bin``, into :data:`AGE_BINS`); see :func:`track_age_accuracy`."""
    table = aligned_table(scored)
    if table.empty:
        return table
    missing = sorted(set(table["seq"]) - set(starts))
    if missing:
        raise ValueError(f"starts: no track start for sequences {missing[:3]}")
    age = table["seq"].map(starts).to_numpy() + table["frame"].to_numpy()
    return table.assign(bin=age_bin_index(age))


def track_age_accuracy(scored, starts: dict[str, int]) -> dict[str, dict[str, dict]]:
    """Accuracy (%) and frame count per type and 10-frame bin of track age.

    Track age of frame t of a sequence = ``starts[id] + t``, the sampled frames since its
    track's first frame (``starts``: sequence id -> index of its first frame in the track,
    :attr:`JAADSequence.start`). Returns {type: {bin: {"accuracy": pct, "n": frames}}};
    bins without frames are left out."""
    table = _age_binned(scored, starts)
    if table.empty:
        return {}
    out: dict[str, dict[str, dict]] = {}
    for typ in SEQUENCE_TYPES:
        sub = table[table["type"] == typ]
        if sub.empty:
            continue
        g = sub.groupby("bin")["correct"]
        out[typ] = {AGE_BINS[int(b)]: {"accuracy": float(m * 100.0), "n": int(n)}
                    for b, m, n in zip(g.mean().index, g.mean(), g.size(), strict=True)}
    return out


def age_spread(per_bin: dict[str, dict], min_frames: int = AGE_MIN_FRAMES) -> float | None:
    """Largest minus smallest accuracy over the bins of one type with at least
    ``min_frames`` frames (None if fewer than two such bins)."""
    vals = [b["accuracy"] for b in per_bin.values() if b["n"] >= min_frames]
    return float(max(vals) - min(vals)) if len(vals) >= 2 else None


#: the types without a change of motion state, whose accuracy should not depend on age
FLAT_TYPES: tuple[str, ...] = ("crossing", "standing")
#: issue 13's bound on their age spread (points)
AGE_SPREAD_BOUND = 20.0


def lean_and_balance(ages: dict[str, dict[str, dict]], min_frames: int = AGE_MIN_FRAMES
                     ) -> dict[str, dict[str, float]]:
    """The crossing and standing accuracies of each track-age bin split into two parts.

    ``ages``: :func:`track_age_accuracy`'s result. Per bin in which both types have at
    least ``min_frames`` frames: ``lean``, the share (%) of frames predicted crossing,
    averaged over the two types ((c + 100 - s) / 2), and ``balanced``, the mean of the two
    accuracies ((c + s) / 2). A prediction that follows the track's age moves the lean; one
    that tells more as the pedestrian nears raises the balanced accuracy. Since
    c = balanced + lean - 50 and s = balanced - lean + 50, for any two bins the changes of
    c and s add up to twice the change of ``balanced``: the larger of the two types' age
    spreads is at least the spread of ``balanced`` (:func:`value_spread`)."""
    cross, stand = ages.get("crossing", {}), ages.get("standing", {})
    out: dict[str, dict[str, float]] = {}
    for b in AGE_BINS:
        if (b in cross and b in stand and cross[b]["n"] >= min_frames
                and stand[b]["n"] >= min_frames):
            c, s = cross[b]["accuracy"], stand[b]["accuracy"]
            out[b] = {"lean": (c + 100.0 - s) / 2.0, "balanced": (c + s) / 2.0}
    return out


def value_spread(values) -> float | None:
    """Largest minus smallest of ``values`` (None if fewer than two)."""
    vals = [float(v) for v in values]
    return max(vals) - min(vals) if len(vals) >= 2 else None


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a random ``pos`` score > a random ``neg`` one), ties counting one half (the
    Mann-Whitney statistic over n_pos * n_neg); NaN if either is empty."""
    pos, neg = np.asarray(pos, dtype=float), np.asarray(neg, dtype=float)
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    both = np.concatenate([pos, neg])
    _, inverse, counts = np.unique(both, return_inverse=True, return_counts=True)
    midrank = np.cumsum(counts) - (counts - 1) / 2.0  # average rank of each tied group
    u = midrank[inverse[:len(pos)]].sum() - len(pos) * (len(pos) + 1) / 2.0
    return float(u / (len(pos) * len(neg)))


def best_balanced_accuracy(pos: np.ndarray, neg: np.ndarray) -> float:
    """The highest balanced accuracy (%) any threshold on a score reaches, deciding
    "positive" when the score is at or above it: max over thresholds of (TPR + TNR) / 2,
    the all-negative and all-positive decisions (50 %) included. ``pos`` / ``neg``: scores
    of the positive / negative frames (non-empty). It uses the frames' labels, so it is an
    upper bound on what re-thresholding the score could give, not a system."""
    pos, neg = np.asarray(pos, dtype=float), np.asarray(neg, dtype=float)
    if len(pos) == 0 or len(neg) == 0:
        raise ValueError("best_balanced_accuracy: pos and neg need at least one score each")
    cuts = np.unique(np.concatenate([pos, neg]))
    pos_sorted, neg_sorted = np.sort(pos), np.sort(neg)
    # threshold = each distinct score: TPR = share of pos >= it, FPR = share of neg >= it
    tpr = 1.0 - np.searchsorted(pos_sorted, cuts, side="left") / len(pos)
    fpr = 1.0 - np.searchsorted(neg_sorted, cuts, side="left") / len(neg)
    return float(100.0 * max(0.5, float(np.max((1.0 + tpr - fpr) / 2.0))))


def spreads_within_bound(spread: dict[str, float | None]) -> bool:
    """Every type of :data:`FLAT_TYPES` has a measured age spread of at most
    :data:`AGE_SPREAD_BOUND` (``spread``: type -> spread, as :func:`age_spread` gives)."""
    return all(spread.get(t) is not None and spread[t] <= AGE_SPREAD_BOUND for t in FLAT_TYPES)


def age_spread_interval(scored, starts: dict[str, int], n_boot: int = 2000, seed: int = 0,
                        level: float = 0.95, min_frames: int = AGE_MIN_FRAMES
                        ) -> dict[str, tuple[float, float]]:
    """Percentile interval of :func:`age_spread` per type of :data:`FLAT_TYPES` when the
    type's sequences are resampled with replacement (``n_boot`` times): how much of a
    spread the draw of sequences alone can make or hide."""
    table = _age_binned(scored, starts)
    if table.empty:
        return {}
    rng = np.random.default_rng(seed)
    out: dict[str, tuple[float, float]] = {}
    for typ in FLAT_TYPES:
        sub = table[table["type"] == typ]
        if sub.empty:
            continue
        seqs = sorted(set(sub["seq"]))
        pos = {q: i for i, q in enumerate(seqs)}
        correct = np.zeros((len(seqs), len(AGE_BINS)))
        frames = np.zeros((len(seqs), len(AGE_BINS)))
        rows = sub["seq"].map(pos).to_numpy()
        np.add.at(correct, (rows, sub["bin"].to_numpy()), sub["correct"].to_numpy(float))
        np.add.at(frames, (rows, sub["bin"].to_numpy()), 1.0)
        spreads = []
        for _ in range(n_boot):
            pick = rng.integers(0, len(seqs), len(seqs))
            c, n = correct[pick].sum(axis=0), frames[pick].sum(axis=0)
            ok = n >= min_frames
            if ok.sum() >= 2:
                acc = c[ok] / n[ok] * 100.0
                spreads.append(acc.max() - acc.min())
        if spreads:
            tail = (1.0 - level) / 2 * 100.0
            lo, hi = np.percentile(spreads, [tail, 100.0 - tail])
            out[typ] = (float(lo), float(hi))
    return out



def _bin_accuracies(correct: np.ndarray, frames: np.ndarray, min_frames: int) -> np.ndarray:
    """Accuracy (%) of the bins with at least ``min_frames`` frames (sums over sequences)."""
    ok = frames >= min_frames
    return correct[ok] / frames[ok] * 100.0


def age_trend_null(scored, starts: dict[str, int], n_draws: int = 2000, seed: int = 0,
                   min_frames: int = AGE_MIN_FRAMES) -> dict[str, dict[str, float]]:
    """How much age spread a system with no trend *within* its sequences would show on the
    same sequences, per type of :data:`FLAT_TYPES`.

    Two references, both keeping each sequence's frames, track ages and accuracy:

    - ``composition``: every frame of a sequence scored at the sequence's own accuracy;
      the spread that comes only from which sequences reach which ages (between
      sequences);
    - the *trend-free null*: each sequence's run of right and wrong frames rotated by a
      random offset (a circular shift, ``n_draws`` times), which keeps its accuracy and
      how long its runs are but breaks any tie to the track's age. ``null_median``: the
      median spread; ``null_within_bound``: the share of draws with a spread of at most
      :data:`AGE_SPREAD_BOUND`; ``p_at_least``: the share with a spread at least the
      observed one (a one-sided p-value of "no within-sequence trend").

    Returns {type: {"observed", "composition", "null_median", "null_within_bound",
    "p_at_least", "sequences"}}; a type with fewer than two bins of ``min_frames`` is left
    out."""
    table = _age_binned(scored, starts)
    if table.empty:
        return {}
    rng = np.random.default_rng(seed)
    n_bins = len(AGE_BINS)
    out: dict[str, dict[str, float]] = {}
    for typ in FLAT_TYPES:
        sub = table[table["type"] == typ].sort_values(["seq", "frame"])
        runs = [(g["correct"].to_numpy(float), g["bin"].to_numpy())
                for _, g in sub.groupby("seq", sort=True)]
        frames = np.zeros(n_bins)
        observed, composition = np.zeros(n_bins), np.zeros(n_bins)
        for right, bins in runs:
            np.add.at(frames, bins, 1.0)
            np.add.at(observed, bins, right)
            np.add.at(composition, bins, right.mean())
        if (frames >= min_frames).sum() < 2:
            continue
        obs = value_spread(_bin_accuracies(observed, frames, min_frames))
        spreads = np.empty(n_draws)
        for k in range(n_draws):
            shifted = np.zeros(n_bins)
            for right, bins in runs:
                np.add.at(shifted, bins, np.roll(right, int(rng.integers(len(right)))))
            spreads[k] = value_spread(_bin_accuracies(shifted, frames, min_frames))
        out[typ] = {
            "observed": float(obs),
            "composition": float(value_spread(_bin_accuracies(composition, frames,
                                                                min_frames))),
            "null_median": float(np.median(spreads)),
            "null_within_bound": float(np.mean(spreads <= AGE_SPREAD_BOUND)),
            "p_at_least": float(np.mean(spreads >= obs - 1e-9)),
            "sequences": float(len(runs)),
        }
    return out

#: JAAD's ego-velocity labels as the systems see them (after imputation)
EGO_LABELS: tuple[str, ...] = ("stopped", "moving_slow", "moving_fast", "None")
#: JAAD's ego-vehicle actions as annotated
EGO_ACTION_LABELS: tuple[str, ...] = (*EGO_ACTIONS, "None")

#: constant predictors shown beside the systems (name -> label they always predict)
REFERENCES: dict[str, int] = {"always crossing": CROSSING, "always not-crossing": NOT_CROSSING}


def reference_entries(scored) -> dict[str, dict]:
    """Window tables of the constant predictors of :data:`REFERENCES` on the same
    sequences (any system's ScoredSequences: only types, events and lengths are used)."""
    return {name: scored_entry(constant_predictor(scored, label))
            for name, label in REFERENCES.items()}


def ego_distribution(sequences, encoding: str | None = None) -> dict[str, dict[str, float]]:
    """Per type, the share (%) of the sequences' frames with each ego label of ``encoding``
    (default: the systems', ``jaad.features.EGO_ENCODING``; "actions": as annotated)."""
    from ..features import EGO_ENCODING, track_ego_labels

    enc = EGO_ENCODING if encoding is None else encoding
    out: dict[str, dict[str, float]] = {}
    for typ in SEQUENCE_TYPES:
        labels = [str(lab) for s in sequences if s.type == typ
                  for lab in track_ego_labels(s, enc)[s.start:s.stop]]
        if labels:
            vals, counts = np.unique(labels, return_counts=True)
            out[typ] = {str(v): float(c * 100.0 / len(labels))
                        for v, c in zip(vals, counts, strict=True)}
    return out


def direction_counts(sequences) -> dict[str, dict[str, int]]:
    """Per type, the number of sequences per JAAD ``motion_direction`` attribute."""
    out: dict[str, dict[str, int]] = {}
    for s in sequences:
        d = str(s.info.get("motion_direction"))
        out.setdefault(s.type, {}).setdefault(d, 0)
        out[s.type][d] += 1
    return out


def comparison_pairs(names) -> list[tuple[str, str, str]]:
    """(a, b, what it tests) for the paper's claims among the systems present."""
    names = list(names)
    pairs = [("FLDCRF-mtn+veh", "FLDCRF-mtn", "vehicle context (the paper's JAAD claim)"),
             ("FLDCRF-mtn+veh+sta", "FLDCRF-mtn+veh", "static context (beyond the paper)")]
    pairs += [(f"FLDCRF-{fs}", f"LSTM-{fs}", "FLDCRF vs LSTM, same features (the paper's "
               "claim)") for fs in ("mtn", "mtn+veh", "mtn+veh+sta")]
    return [p for p in pairs if p[0] in names and p[1] in names]


__all__ = ["AGE_BINS", "AGE_MIN_FRAMES", "EGO_LABELS", "REFERENCES", "age_bin_index", "age_spread",
           "age_trend_null", "auc", "best_balanced_accuracy", "comparison_pairs",
           "direction_counts", "ego_distribution", "lean_and_balance", "reference_entries",
           "track_age_accuracy", "value_spread"]
