"""The benchmark's metrics on pooled test samples, and a proper ROC AUC.

The benchmark's ``test`` thresholds the predicted crossing probability with numpy's
``round`` (0.5 rounds to 0: half to even) and computes accuracy, F1, precision, recall
*and AUC* on those 0/1 predictions; its "AUC" is therefore the ROC AUC of a hard
classifier, (TPR + TNR) / 2, i.e. the balanced accuracy. :func:`benchmark_metrics`
reproduces that; :func:`roc_auc` is the threshold-free AUC from the probabilities
(Mann-Whitney, ties count one half), reported beside it as ``roc_auc``. Precision, recall
or F1 with an empty denominator are 0 (scikit-learn's default).
"""

from __future__ import annotations

import numpy as np


def _check(y, p) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y).reshape(-1)
    p = np.asarray(p, dtype=float).reshape(-1)
    if len(y) != len(p):
        raise ValueError(f"{len(y)} labels but {len(p)} predictions")
    if len(y) == 0:
        raise ValueError("no samples to score")
    if not np.isin(y, (0, 1)).all():
        raise ValueError("labels must be 0 (not crossing) or 1 (crossing)")
    if not np.isfinite(p).all():
        raise ValueError("predictions must be finite")
    return y.astype(int), p


def roc_auc(y, p) -> float:
    """Area under the ROC curve of scores ``p`` for labels ``y`` (NaN with one class)."""
    y, p = _check(y, p)
    pos, neg = int(y.sum()), int(len(y) - y.sum())
    if pos == 0 or neg == 0:
        return float("nan")
    order = np.argsort(p, kind="mergesort")
    ranks = np.empty(len(p))
    sp = p[order]
    i = 0
    while i < len(sp):                       # average ranks over ties
        j = i
        while j + 1 < len(sp) and sp[j + 1] == sp[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return float((ranks[y == 1].sum() - pos * (pos + 1) / 2.0) / (pos * neg))


def benchmark_metrics(y, p) -> dict[str, float]:
    """acc, auc (of the thresholded predictions), f1, precision, recall as the benchmark
    computes them, plus roc_auc from the probabilities and the counts."""
    y, p = _check(y, p)
    hard = np.round(p).astype(int)
    tp = int(np.sum((hard == 1) & (y == 1)))
    tn = int(np.sum((hard == 0) & (y == 0)))
    fp = int(np.sum((hard == 1) & (y == 0)))
    fn = int(np.sum((hard == 0) & (y == 1)))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"acc": (tp + tn) / len(y), "auc": roc_auc(y, hard), "f1": f1,
            "precision": precision, "recall": recall, "roc_auc": roc_auc(y, p),
            "n": len(y), "n_crossing": int(y.sum()), "tp": tp, "tn": tn, "fp": fp, "fn": fn}


__all__ = ["benchmark_metrics", "roc_auc"]
