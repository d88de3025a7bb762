"""JAAD systems: per-frame features of JAAD sequences through pystanfldcrf.features.

Boxes are placed in the world through the approximate camera of :mod:`.camera`.

Features are computed on the whole sampled track (15 fps) and then cut to the sequence,
so the motion window has history at the sequence start:

- ``mtn``: the 27 motion features from the boxes (Kalman-smoothed, gaps interpolated),
  by default with :data:`MOTION_METHOD` and :data:`MOTION_ORIENTATION` (the scale-free,
  heading-oriented construction of :mod:`pystanfldcrf.features.motion`, chosen on the
  inner cross-validation of the outer training parts, see reports/jaad/diagnostics.md;
  ``method="paper", orientation="signed"`` is the paper's appendix-B construction);
- ``veh``: JAAD-style ego context: ego_dep = pedestrian depth from the box height
  (1.7 m tall, the camera above) and the ego velocity label one-hot (stopped /
  moving_slow / moving_fast, acceleration labels imputed from the nearest frame);
- ``sta`` (beyond the paper): ped_crossing, ped_sign, stop_sign, traffic light one-hot.

Systems (:data:`JAAD_SYSTEMS`): "mtn", "mtn+veh" (the paper's final system) and
"mtn+veh+sta".
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..evaluation.protocol import CVData
from .camera import approximate_camera
from .rules import PRED_AHEAD, JAADSequence

#: the JAAD systems' motion features (``track_features(method=..., orientation=...)``)
MOTION_METHOD = "scaled"
MOTION_ORIENTATION = "signed"
JAAD_SYSTEMS: tuple[str, ...] = ("mtn", "mtn+veh", "mtn+veh+sta")


def track_table(seq: JAADSequence, method: str | None = None,
                orientation: str | None = None) -> pd.DataFrame:
    """All feature columns (mtn, ego, sta) of the sequence's whole sampled track; motion
    features by ``method`` / ``orientation`` (default :data:`MOTION_METHOD`,
    :data:`MOTION_ORIENTATION`)."""
    from pystanfldcrf.features import track_features

    traffic = None
    if {"ped_crossing", "ped_sign", "stop_sign", "traffic_light"} <= set(seq.track_traffic):
        tr = seq.track_traffic
        traffic = {"ped_crossing": tr["ped_crossing"].fillna(0).astype(int).tolist(),
                   "ped_sign": tr["ped_sign"].fillna(0).astype(int).tolist(),
                   "stop_sign": tr["stop_sign"].fillna(0).astype(int).tolist(),
                   "traffic_light": tr["traffic_light"].fillna("n/a").tolist()}
    return track_features(seq.track_boxes, seq.track_observed,
                          camera=approximate_camera(*seq.image_size),
                          ego_labels=list(seq.track_ego), traffic=traffic,
                          frame_ids=seq.track_frames,
                          method=MOTION_METHOD if method is None else method,
                          orientation=MOTION_ORIENTATION if orientation is None
                          else orientation)


def sequence_features(seq: JAADSequence, feature_set: str,
                      table: pd.DataFrame | None = None) -> tuple[np.ndarray, list[str]]:
    """(T, D) features of the sequence for a named feature set, and the column names."""
    from pystanfldcrf.features import feature_columns

    table = track_table(seq) if table is None else table
    cols = feature_columns(feature_set, table.columns)
    x = table[cols].to_numpy(dtype=float)[seq.start:seq.stop]
    if not np.isfinite(x).all():
        bad = [c for c, ok in zip(cols, np.isfinite(x).all(axis=0), strict=True) if not ok]
        raise ValueError(f"sequence {seq.id}: non-finite feature values in columns {bad}")
    return x, cols


def cv_data(sequences: list[JAADSequence], feature_set: str,
            tables: dict[str, pd.DataFrame] | None = None,
            pred_ahead: int = PRED_AHEAD) -> tuple[CVData, list[str]]:
    """The protocol's CVData for a system (training labels with pred_ahead)."""
    tables = {} if tables is None else tables
    X, cols = [], []
    for s in sequences:
        if s.id not in tables:
            tables[s.id] = track_table(s)
        x, cols = sequence_features(s, feature_set, tables[s.id])
        X.append(x)
    data = CVData(X, [s.labels(pred_ahead) for s in sequences], [s.type for s in sequences],
                  [s.event for s in sequences], [s.video for s in sequences],
                  [s.id for s in sequences], 15.0)
    return data, cols
