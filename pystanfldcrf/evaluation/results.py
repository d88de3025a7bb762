"""results.json: one machine-readable summary per report, the same shape for every dataset.

Shape::

    {"protocol": {...free-form description of the run...},
     "counts": {sequence type: number of sequences},
     "systems": {"<MODEL>-<feature set>": {
         "windows": {"stand_start": {"2-0": pct, "1.5-0": pct, "1-0": pct, "0.5-0": pct,
                                     "0-(-0.5)": pct, "0-(-1)": pct},
                     "cross_stop": {...}, "overall": {...}},
         "windows_per_type": {type: {window: pct}},
         "frame_accuracy": pct, "mt": {"A":, "P":, "S":, "mt":},
         "curves": {type: {"time_before_s": [...], "accuracy": [...], "p_stop_mean": [...],
                           "p_stop_std": [...], ...}},
         "train_seconds": mean refit time per outer fold,
         "train_seconds_per_fold": [...], "infer_us_per_frame": mean per-frame inference,
         "folds": [{"fold", "selected", "variant", "inner_mt", "n_train", "n_test", ...}],
         "n_fits": ..., "wall_seconds": ...}}}

Percentages are 0-100; missing values (no frame in a window) are null. A dataset with
other groups (e.g. the simulator's "crossing", "stopping", "overall") passes its own
``groups`` to :func:`system_entry`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import atomic
from ..atomic import file_mode  # noqa: F401  (re-exported: used by report writers)
from .metrics import (
    ScoredSequences,
    aligned_table,
    curves,
    frame_accuracy,
    mt_components,
    window_table,
)
from .protocol import NestedCVResult, setting_key


def system_name(model: str, feature_set: str) -> str:
    """'<MODEL>-<feature set>', e.g. system_name("fldcrf", "mtn+veh") -> 'FLDCRF-mtn+veh'."""
    return f"{model.upper()}-{feature_set}"


def scored_entry(scored: ScoredSequences, groups: dict[str, Sequence[str]] | None = None
                 ) -> dict:
    """The accuracy part of a system entry (windows, per-type windows, curves, mt)."""
    table = aligned_table(scored)
    present = [t for t in dict.fromkeys(scored.types)]
    return {
        "windows": window_table(table, groups),
        "windows_per_type": window_table(table, {t: [t] for t in present}),
        "frame_accuracy": frame_accuracy(table),
        "mt": mt_components(table),
        "curves": curves(table),
    }


def system_entry(result: NestedCVResult, groups: dict[str, Sequence[str]] | None = None
                 ) -> dict:
    """A full system entry of results.json from a nested-CV result."""
    entry = scored_entry(result.scored, groups)
    train = [f.train_seconds for f in result.folds]
    infer = [f.infer_seconds_per_frame for f in result.folds]
    entry.update({
        "train_seconds": float(np.mean(train)),
        "train_seconds_per_fold": train,
        "infer_us_per_frame": float(np.mean(infer) * 1e6),
        "folds": [{
            "fold": f.index, "selected": f.selected_setting, "variant": f.selected_variant,
            "selected_key": setting_key(f.selected_setting),
            "inner_mt": f.inner_mt, "n_train": f.n_train, "n_test": f.n_test,
            "train_seconds": f.train_seconds,
            "infer_us_per_frame": f.infer_seconds_per_frame * 1e6,
            "test_videos": f.test_videos, "info": f.info,
            **({"selection": f.selection, "inner_score": f.inner_score}
               if f.selection != "mt" else {}),
        } for f in result.folds],
        "n_fits": result.n_fits,
        "wall_seconds": result.wall_seconds,
        "inner_train_seconds": {k: {"n": len(v), "mean": float(np.mean(v)) if v else None,
                                    "total": float(np.sum(v))}
                                for k, v in result.inner_train_seconds.items()},
    })
    return entry


def results_payload(protocol: dict, counts: dict[str, int], systems: dict[str, dict],
                    references: dict[str, dict] | None = None) -> dict:
    """Assemble the results.json document (``references``: optional constant-predictor
    entries, kept apart from the systems)."""
    doc = {"protocol": protocol, "counts": dict(counts), "systems": systems}
    if references:
        doc["references"] = references
    return doc


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj


def write_json_atomic(path: str | os.PathLike, payload: dict) -> Path:
    """Write JSON (NaN/inf as null) to ``path`` atomically (temporary file + os.replace)."""
    path = Path(path)
    return atomic.write_json(path, _clean(payload), indent=1, trailing_newline=True,
                             make_parents=True, before_replace=f"write {path.name}")


def write_results(path: str | os.PathLike, protocol: dict, counts: dict[str, int],
                  systems: dict[str, dict], references: dict[str, dict] | None = None
                  ) -> Path:
    """Write results.json (see the module docstring)."""
    return write_json_atomic(path, results_payload(protocol, counts, systems, references))
