"""What the report states, computed from the systems' outer-test predictions.

Everything here is a function of the predictions (and of the feature tables for the
"positive vehicle context" subset); the simulator's ground truth enters only the
diagnostic split by the critical vehicle's visibility.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from pystanfldcrf.evaluation import aligned_table, curves, lead_time
from pystanfldcrf.evaluation.compare import paired_bootstrap
from pystanfldcrf.evaluation.plots import failed_sequences

from .experiment import SystemRun
from .leads import curve_crossing_time, lead_summary, paired_advance, stopping_lead_times
from .scenes import SceneRecord

#: the paper's stopping claim: 70 % accuracy from about 0.9 s before the stopping instant
ACCURACY_LEVEL = 70.0
#: a stopping sequence has positive vehicle context when ncl >= 0 or ncr >= 0 (a vehicle in
#: the merged context) in at least this fraction of its frames from 2 s before the stopping
#: instant up to it
POSITIVE_CONTEXT_FRACTION = 0.5
#: the paired comparisons of lead time: (base, other) -> "other vs base"
LEAD_COMPARISONS = (("FLDCRF-mtn", "FLDCRF-mtn+spa"), ("FLDCRF-mtn+spa", "FLDCRF-mtn+spa+veh"),
                    ("FLDCRF-mtn", "FLDCRF-mtn+spa+veh"),
                    ("LSTM-mtn+spa+veh", "FLDCRF-mtn+spa+veh"),
                    ("FLDCRF-mtn+spa", "FLDCRF-mtn+spa+vta"),
                    ("FLDCRF-mtn+spa+veh", "FLDCRF-mtn+spa+vta"),
                    ("LSTM-mtn+spa+veh", "FLDCRF-mtn+spa+vta"))
#: the claim of the issue / the paper: vehicle context advances the prediction of stopping
KEY_COMPARISON = "FLDCRF-mtn+spa+veh vs FLDCRF-mtn+spa"
#: the same claim for the context beyond the paper (approaching vehicles, time to arrival)
BEYOND_COMPARISON = "FLDCRF-mtn+spa+vta vs FLDCRF-mtn+spa"


def lead_comparisons(names: list[str]) -> list[tuple[str, str]]:
    """(base, other) pairs compared for the systems ``names``: LEAD_COMPARISONS, then every
    further FLDCRF system against FLDCRF-mtn+spa, and every LSTM-X against FLDCRF-X (and
    against LSTM-mtn+spa+veh)."""
    pairs = [p for p in LEAD_COMPARISONS if p[0] in names and p[1] in names]
    base = "FLDCRF-mtn+spa"
    for n in names:
        if n.startswith("FLDCRF") and n != base and (base, n) not in pairs and base in names \
                and n not in ("FLDCRF-mtn",):
            pairs.append((base, n))
    kerb_only = "FLDCRF-mtn+spa+krb"
    if kerb_only in names:  # the vehicles' part of a kerb variant's gain
        pairs += [(kerb_only, n) for n in names if n.startswith("FLDCRF") and "+krb" in n
                  and n != kerb_only
                  and (kerb_only, n) not in pairs]
    for n in names:
        if n.startswith("LSTM-") and n != "LSTM-mtn+spa+veh":
            twin = "FLDCRF-" + n[len("LSTM-"):]
            for b, o in ((n, twin), ("LSTM-mtn+spa+veh", n)):
                if b in names and o in names and (b, o) not in pairs:
                    pairs.append((b, o))
    return pairs


def positive_context_ids(records: list[SceneRecord], fps: float = 15.0) -> list[str]:
    """Stopping sequences with positive vehicle context (see POSITIVE_CONTEXT_FRACTION)."""
    out = []
    for r in records:
        if r.kind != "stopping":
            continue
        t = r.table
        before = (r.event_frame - t["frame"]) / fps
        sel = (before >= -1e-9) & (before <= 2.0 + 1e-9)
        seen = ((t["ncl"] >= 0) | (t["ncr"] >= 0))[sel]
        if len(seen) and seen.mean() >= POSITIVE_CONTEXT_FRACTION:
            out.append(r.sid)
    return out


def pooled_curve(table: pd.DataFrame) -> dict:
    """Accuracy (%) vs time pooled over every sequence of the table (the overall curve)."""
    g = table.groupby("offset", sort=True)
    agg = pd.DataFrame({"time_before_s": g["time_before"].first(), "n": g.size(),
                        "accuracy": g["correct"].mean() * 100.0}).sort_index(ascending=False)
    return {"offset": [int(o) for o in agg.index],
            "time_before_s": [float(v) for v in agg["time_before_s"]],
            "n": [int(v) for v in agg["n"]], "accuracy": [float(v) for v in agg["accuracy"]]}


def selection_summary(entry: dict) -> dict:
    """Selected settings per outer fold and the mean inner-validation mt of the selected
    setting, of the best one-layer and of the best two-layer setting (the paper's NTU
    numbers: FLDCRF-1 layer 1.4358, 2 layers 1.4366, overall 1.4374, LSTM 1.3508)."""
    folds = entry.get("folds", [])
    selected = [f["selected_key"] + ("" if f["variant"] == "final" else f" {f['variant']}")
                for f in folds]
    best, by_layers = [], {1: [], 2: []}
    for f in folds:
        mts = f.get("inner_mt") or {}
        vals = [v for per in mts.values() for v in per.values() if v is not None]
        if vals:
            best.append(max(vals))
        for key, per in mts.items():
            layers = _layers(key)
            if layers in by_layers and per:
                by_layers[layers].append((f["fold"], max(per.values())))
    out = {"selected": selected,
           "counts": {s: selected.count(s) for s in dict.fromkeys(selected)},
           "mean_best_inner_mt": float(np.mean(best)) if best else None}
    for layers, pairs in by_layers.items():
        per_fold: dict[int, float] = {}
        for fold, v in pairs:
            per_fold[fold] = max(v, per_fold.get(fold, -np.inf))
        out[f"mean_best_inner_mt_{layers}_layer"] = (float(np.mean(list(per_fold.values())))
                                                     if per_fold else None)
    return out


def _layers(key: str) -> int | None:
    import json

    try:
        return int(json.loads(key).get("n_layers"))
    except (ValueError, TypeError, AttributeError):
        return None


def analyse(records: list[SceneRecord], runs: dict[str, SystemRun], seed: int = 0,
            chosen: str | None = None) -> dict:
    """Per-system statistics, paired comparisons and subsets (see the report); ``chosen``:
    the system whose window differences are bootstrapped beside the paper's."""
    positive = positive_context_ids(records)
    tables = {name: aligned_table(run.scored) for name, run in runs.items()}
    systems, leads = {}, {}
    for name, table in tables.items():
        leads[name] = stopping_lead_times(table)
        stop_all = curves(table, ("stopping",)).get("stopping")
        sub = table[table["seq"].isin(positive)]
        stop_pos = curves(sub, ("stopping",)).get("stopping") if len(sub) else None
        s = {"stopping_lead": lead_summary(leads[name]),
             "curves_positive_context": {"stopping": stop_pos} if stop_pos else {},
             "overall_curve": pooled_curve(table),
             "failed": {t: [sid for sid in failed_sequences(table[table["type"] == t])]
                        for t in ("crossing", "stopping")},
             "selection": selection_summary(runs[name].entry)}
        for label, c in (("all", stop_all), ("positive_context", stop_pos)):
            s[f"accuracy_{int(ACCURACY_LEVEL)}_from_s_{label}"] = (
                lead_time(c, ACCURACY_LEVEL) if c else None)
            s[f"p_stop_06_from_s_{label}"] = curve_crossing_time(c, "p_stop_mean", 0.6) \
                if c else None
            s[f"p_stop_05_from_s_{label}"] = curve_crossing_time(c, "p_stop_mean", 0.5) \
                if c else None
        systems[name] = s
    comparisons, comparisons_pos, by_visibility = {}, {}, {}
    lanes = {r.sid: r.critical_lane for r in records if r.kind == "stopping"}
    for base, other in lead_comparisons(list(runs)):
        key = f"{other} vs {base}"
        comparisons[key] = paired_advance(leads[base], leads[other], seed)
        comparisons_pos[key] = paired_advance(leads[base].reindex(positive),
                                              leads[other].reindex(positive), seed)
        by_visibility[key] = {
            label: paired_advance(leads[base].reindex(ids), leads[other].reindex(ids), seed)
            for label, ids in (
                ("stopped for a near-lane vehicle (camera B's side)",
                 [k for k, v in lanes.items() if v == 0]),
                ("stopped for a far-lane vehicle (camera A's side)",
                 [k for k, v in lanes.items() if v == 1]))}
    windows = {}
    window_pairs = [("LSTM-mtn+spa+veh", "FLDCRF-mtn+spa+veh"),
                    ("FLDCRF-mtn+spa", "FLDCRF-mtn+spa+veh")]
    window_pairs += [(b, o) for b, o in lead_comparisons(list(runs))
                     if o == chosen or b == chosen] if chosen else []
    for base, other in dict.fromkeys(window_pairs):
        if base in runs and other in runs:
            windows[f"{other} vs {base}"] = {
                w: {k: vars(d) for k, d in paired_bootstrap(runs[other].scored,
                                                            runs[base].scored, w,
                                                            seed=seed).items()}
                for w in ("2-0", "1-0", "0-(-1)")}
    return {"systems": systems, "positive_context_ids": positive,
            "comparisons_stopping_lead": comparisons,
            "comparisons_stopping_lead_positive_context": comparisons_pos,
            "comparisons_stopping_lead_by_lane": by_visibility,
            "window_differences": windows}


__all__ = ["ACCURACY_LEVEL", "BEYOND_COMPARISON", "KEY_COMPARISON", "LEAD_COMPARISONS",
           "lead_comparisons",
           "POSITIVE_CONTEXT_FRACTION", "analyse", "pooled_curve", "positive_context_ids",
           "selection_summary"]
