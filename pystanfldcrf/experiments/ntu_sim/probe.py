"""How much does one frame of features tell? A single-frame probe of the information that
reaches the model.

Cross-validated accuracy of a ridge logistic regression telling the stopping from the
crossing pedestrians from the features of one frame, some time before the event, for the
merged vehicle context, each camera's own context, the motion features and - as ceilings
for diagnosis, never model inputs - the same four numbers computed from the simulator's
state for the approaching vehicles only, and the true safety margin at the decision.
"""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation import stratified_group_kfold
from pystanfldcrf.features import feature_columns
from pystanfldcrf.features.context import APPROACHING_COLUMNS

from .scenes import SceneRecord, camera_columns


def fold_accuracy(X: np.ndarray, y: np.ndarray, folds) -> float:
    """Cross-validated accuracy (%) of ridge logistic regression on the standardised
    columns of X (standardised with each training part's statistics), pooled over folds."""
    correct = 0
    for tr, te in folds:
        mu, sd = X[tr].mean(0), X[tr].std(0) + 1e-9
        w = ridge_logistic((X[tr] - mu) / sd, y[tr])
        z = np.column_stack([(X[te] - mu) / sd, np.ones(len(te))]) @ w
        correct += int(((z > 0) == (y[te] > 0.5)).sum())
    return 100.0 * correct / len(y)


def ridge_logistic(X: np.ndarray, y: np.ndarray, lam: float = 1.0, n_iter: int = 50
                   ) -> np.ndarray:
    """Weights (last = bias) of an L2-penalised logistic regression by Newton's method."""
    A = np.column_stack([X, np.ones(len(X))])
    w = np.zeros(A.shape[1])
    pen = np.full(A.shape[1], lam)
    pen[-1] = 0.0
    for _ in range(n_iter):
        p = 1.0 / (1.0 + np.exp(-A @ w))
        grad = A.T @ (p - y) + pen * w
        hess = (A * (p * (1 - p))[:, None]).T @ A + np.diag(pen + 1e-9)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w


def probe_columns(records: list[SceneRecord]) -> dict[str, list[str]]:
    """Feature groups of the probe: merged context, each camera's context, the approaching
    vehicles' context with times to arrival (beyond the paper), motion."""
    cols = records[0].table.columns
    groups = {"ntu": feature_columns("ntu", cols)}
    for name in ("A", "B"):
        if all(c in cols for c in camera_columns(name)):
            groups[f"camera {name}"] = camera_columns(name)
    if all(c in cols for c in APPROACHING_COLUMNS):
        groups["vta"] = list(APPROACHING_COLUMNS)
    groups["mtn"] = feature_columns("mtn", cols)
    return groups


def outcome_probe(records: list[SceneRecord], offsets: tuple[int, ...] = (30, 20, 10, 0),
                  n_folds: int = 5, seed: int = 0, fps: float = 15.0
                  ) -> dict[str, dict[str, float]]:
    """{seconds before the event: {group: accuracy %}} (see the module docstring)."""
    y = np.array([r.kind == "stopping" for r in records], float)
    folds = stratified_group_kfold([r.sid for r in records], [r.kind for r in records],
                                   n_folds, seed)
    margin = np.clip(np.array([np.inf if r.margin is None else r.margin for r in records]),
                     -10.0, 30.0)[:, None]

    def cv_accuracy(X: np.ndarray) -> float:
        return fold_accuracy(X, y, folds)

    out: dict[str, dict[str, float]] = {}
    for off in offsets:
        row = {}
        for group, cols in probe_columns(records).items():
            X = np.array([r.table[cols].iloc[min(max(r.event_frame - off, 0), r.n_frames - 1)]
                          .to_numpy(float) for r in records])
            row[group] = cv_accuracy(X)
        if all(r.true_approaching is not None for r in records):
            X = np.array([r.true_approaching[min(max(r.event_frame - off, 0), r.n_frames - 1)]
                          for r in records])
            row["true approaching"] = cv_accuracy(X)
        row["true_margin"] = cv_accuracy(margin)
        out[f"{off / fps:.2f}"] = row
    return out


def critical_vehicle_summary(records: list[SceneRecord]) -> dict:
    """For the stopping pedestrians: the lane of the vehicle that made them stop and which
    cameras saw it at the decision instant."""
    stops = [r for r in records if r.kind == "stopping" and r.critical_lane is not None]
    out: dict = {"n": len(stops)}
    for lane, name in ((0, "near_lane"), (1, "far_lane")):
        sel = [r for r in stops if r.critical_lane == lane]
        seen = {cam: sum(bool(r.critical_visible.get(cam)) for r in sel) for cam in ("A", "B")}
        seen["any"] = sum(any(r.critical_visible.values()) for r in sel)
        out[name] = {"n": len(sel), "visible_at_decision": seen}
    return out


__all__ = ["critical_vehicle_summary", "outcome_probe", "probe_columns", "ridge_logistic"]
