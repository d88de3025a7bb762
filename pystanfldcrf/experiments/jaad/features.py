"""JAAD systems: per-frame features of JAAD sequences through pystanfldcrf.features.

Boxes are placed in the world through the approximate camera of :mod:`.camera`.
Features are computed on the whole sampled track (15 fps) and then cut to the sequence,
so the motion window has history at the sequence start. The constants below are the
systems' design, chosen by the mean inner-CV mt among the variants the selection studies
measured (reports/jaad/studies/design_by_mt.md; every study: reports/jaad/studies/README.md):

- ``mtn``: the 27 motion features from the Kalman-filtered boxes, built by
  :data:`MOTION_METHOD` / :data:`MOTION_ORIENTATION` (the paper's appendix-B construction,
  :mod:`pystanfldcrf.features.motion`), with :data:`LATERAL_SPEEDS` also the 9 lateral
  speeds |a0| (group ``spd``, beyond the paper), then the :data:`BOX_SHAPE` columns, the
  box's change of shape with the gait (group ``shp``, beyond the paper);
- ``veh``: JAAD-style ego context: the ego velocity label one-hot (stopped / moving_slow /
  moving_fast), read as :data:`EGO_ENCODING` says ("previous": the frames JAAD labels
  decelerating / accelerating take the clip's last speed label at or before the frame, so
  frame t reads frames <= t), and ego_dep (pedestrian depth from the box height) only with
  :data:`EGO_DEPTH`;
- boxes of fully occluded or missing frames: :data:`GAP_FILL` (``smooth_track``'s
  ``gap_fill``; "predict" and "hold" read no later frame, "interpolate" reads the frame
  where the pedestrian reappears);
- ``sta`` (beyond the paper): ped_crossing, ped_sign, stop_sign, traffic light one-hot.

History (:data:`FILTER_FROM` = "track"): the online predictors filter from the track's
first sampled frame, so :func:`jaad_cv_data` gives every sequence the features of its
track before its first frame as ``CVData.history`` (see :mod:`..evaluation.protocol`);
"sequence" starts them cold at the sequence's first frame.

Systems (:data:`JAAD_SYSTEMS`): "mtn", "mtn+veh" (the paper's final system) and
"mtn+veh+sta".
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pystanfldcrf.evaluation.protocol import CVData
from pystanfldcrf.features import EGO_ENCODINGS

from .camera import approximate_camera
from .rules import PRED_AHEAD, JAADSequence

#: the JAAD systems' motion features (``track_features(method=..., orientation=...)``),
#: chosen by the inner-CV mt (reports/jaad/studies/design_by_mt.md)
MOTION_METHOD = "paper"
MOTION_ORIENTATION = "signed"
#: the JAAD systems' motion columns include the lateral speeds |a0| (group "spd")
LATERAL_SPEEDS = True
#: the box-shape columns (``pystanfldcrf.features.SHAPE_COLUMNS``, group "shp") a JAAD
#: system with ``mtn`` gets after its motion columns (beyond the paper); () for none
#: (measured in reports/jaad/studies/shape_pooled.md, chosen in design_by_mt.md)
BOX_SHAPE: tuple[str, ...] = ("shp_step", "shp_ratio")
#: whether the ``veh`` columns of a JAAD system keep ego_dep (the pedestrian's depth from
#: its box height) beside the ego velocity one-hot (reports/jaad/studies/design_by_mt.md)
EGO_DEPTH = False
#: where the online predictors start filtering: "track" (its first sampled frame; the
#: frames before a sequence are its history) or "sequence" (a cold start at its first frame)
FILTER_FROM = "track"
FILTER_STARTS = ("track", "sequence")
JAAD_SYSTEMS: tuple[str, ...] = ("mtn", "mtn+veh", "mtn+veh+sta")
#: the ego labels of the ``veh`` columns: "velocity" (the three speeds, JAAD's acceleration
#: frames imputed from the nearest speed-labelled frame of the clip, which may be a later
#: one), "previous" (the three speeds, imputed from the clip's last speed label at or before
#: the frame: online-valid) or "actions" (JAAD's five actions as annotated, online-valid;
#: see ``pystanfldcrf.features.ego_context``); "previous" was chosen on the inner CV among
#: the online-valid ones (reports/jaad/studies/context_design.md)
EGO_ENCODING = "previous"
#: how the boxes of fully occluded / missing frames are filled (``smooth_track(gap_fill=)``):
#: "interpolate" reads the frame where the pedestrian reappears, "predict" / "hold" read
#: only earlier frames; "predict" was chosen on the inner CV among the online fills
#: (reports/jaad/studies/gaps_design.md)
GAP_FILL = "predict"


def track_ego_labels(seq: JAADSequence, encoding: str) -> list:
    """The ego labels of ``seq``'s sampled track that ``encoding`` (one of
    ``pystanfldcrf.features.EGO_ENCODINGS``) one-hots: the nearest-imputed or
    previous-imputed speed labels, or JAAD's actions as annotated."""
    if encoding not in EGO_ENCODINGS:
        raise ValueError(f"ego_encoding must be one of {EGO_ENCODINGS}, got {encoding!r}")
    field = {"velocity": "track_ego", "previous": "track_ego_previous",
             "actions": "track_ego_actions"}[encoding]
    if getattr(seq, field) is None:
        raise ValueError(f"sequence {seq.id}: ego_encoding {encoding!r} needs {field} "
                         "(from JAAD's vehicle annotation)")
    return list(getattr(seq, field))


def track_table(seq: JAADSequence, method: str | None = None,
                orientation: str | None = None, ego_encoding: str | None = None,
                gap_fill: str | None = None) -> pd.DataFrame:
    """All feature columns (mtn, ego, sta) of the sequence's whole sampled track; motion
    features by ``method`` / ``orientation`` (default :data:`MOTION_METHOD`,
    :data:`MOTION_ORIENTATION`), ego labels by ``ego_encoding`` (default
    :data:`EGO_ENCODING`), unobserved frames by ``gap_fill`` (default :data:`GAP_FILL`)."""
    from pystanfldcrf.features import track_features

    encoding = EGO_ENCODING if ego_encoding is None else ego_encoding
    ego = track_ego_labels(seq, encoding)

    traffic = None
    if {"ped_crossing", "ped_sign", "stop_sign", "traffic_light"} <= set(seq.track_traffic):
        tr = seq.track_traffic
        traffic = {"ped_crossing": tr["ped_crossing"].fillna(0).astype(int).tolist(),
                   "ped_sign": tr["ped_sign"].fillna(0).astype(int).tolist(),
                   "stop_sign": tr["stop_sign"].fillna(0).astype(int).tolist(),
                   "traffic_light": tr["traffic_light"].fillna("n/a").tolist()}
    return track_features(seq.track_boxes, seq.track_observed,
                          camera=approximate_camera(*seq.image_size),
                          ego_labels=ego, ego_encoding=encoding, traffic=traffic,
                          frame_ids=seq.track_frames,
                          method=MOTION_METHOD if method is None else method,
                          orientation=MOTION_ORIENTATION if orientation is None
                          else orientation,
                          gap_fill=GAP_FILL if gap_fill is None else gap_fill)


def system_columns(feature_set: str, columns, lateral_speeds: bool | None = None,
                   box_shape=None) -> list[str]:
    """The columns of a JAAD system: ``feature_columns(feature_set)``, with the lateral
    speeds after the motion columns when ``lateral_speeds`` (default
    :data:`LATERAL_SPEEDS`) and the set has ``mtn``, then the box-shape columns
    ``box_shape`` (default :data:`BOX_SHAPE`)."""
    from pystanfldcrf.features import MOTION_COLUMNS, SHAPE_COLUMNS, SPEED_COLUMNS, feature_columns

    cols = feature_columns(feature_set, columns)
    groups = feature_set.split("+")
    if "mtn" not in groups:
        return cols
    speeds = LATERAL_SPEEDS if lateral_speeds is None else lateral_speeds
    shape = list(BOX_SHAPE if box_shape is None else box_shape)
    unknown = [c for c in shape if c not in SHAPE_COLUMNS]
    if unknown:
        raise ValueError(f"box_shape: unknown columns {unknown} (known: {SHAPE_COLUMNS})")
    extra = (SPEED_COLUMNS if speeds and "spd" not in groups else []) + (
        [c for c in shape if c not in cols])
    missing = [c for c in extra if c not in set(columns)]
    if missing:
        raise ValueError(f"feature set {feature_set!r}: the table lacks columns {missing}")
    k = 1 + max(cols.index(c) for c in MOTION_COLUMNS + SPEED_COLUMNS if c in cols)
    return cols[:k] + extra + cols[k:]


def sequence_features(seq: JAADSequence, feature_set: str,
                      table: pd.DataFrame | None = None, *, lateral_speeds: bool | None = None,
                      history: bool = False):
    """(T, D) features of the sequence for a named feature set, and the column names
    (:func:`system_columns`, without ego_dep unless :data:`EGO_DEPTH`); with ``history``,
    also the (start, D) features of the track before the sequence: (x, columns, history)."""
    table = track_table(seq) if table is None else table
    cols = system_columns(feature_set, table.columns, lateral_speeds)
    if not EGO_DEPTH:
        cols = [c for c in cols if c != "ego_dep"]
    values = table[cols].to_numpy(dtype=float)[:seq.stop]
    if not np.isfinite(values).all():
        bad = [c for c, ok in zip(cols, np.isfinite(values).all(axis=0), strict=True)
               if not ok]
        raise ValueError(f"sequence {seq.id}: non-finite feature values in columns {bad}")
    x = values[seq.start:]
    return (x, cols, values[:seq.start]) if history else (x, cols)


def jaad_cv_data(sequences: list[JAADSequence], feature_set: str,
            tables: dict[str, pd.DataFrame] | None = None,
            pred_ahead: int = PRED_AHEAD, *, filter_from: str | None = None,
            lateral_speeds: bool | None = None) -> tuple[CVData, list[str]]:
    """The protocol's CVData for a system (training labels with pred_ahead); with
    ``filter_from="track"`` (default :data:`FILTER_FROM`) each sequence's history is its
    track before its first frame."""
    start = FILTER_FROM if filter_from is None else filter_from
    if start not in FILTER_STARTS:
        raise ValueError(f"filter_from: expected one of {FILTER_STARTS}, got {start!r}")
    tables = {} if tables is None else tables
    X, H, cols = [], [], []
    for s in sequences:
        if s.id not in tables:
            tables[s.id] = track_table(s)
        x, cols, h = sequence_features(s, feature_set, tables[s.id],
                                       lateral_speeds=lateral_speeds, history=True)
        X.append(x)
        H.append(h)
    data = CVData(X, [s.labels(pred_ahead) for s in sequences], [s.type for s in sequences],
                  [s.event for s in sequences], [s.video for s in sequences],
                  [s.id for s in sequences], 15.0, H if start == "track" else None)
    return data, cols
