"""Why does the vehicle context not advance the FLDCRF's prediction of stopping on the
simulated NTU set? Perception against the simulator's truth, and an inner-CV choice.

Run:  .venv/bin/python -m pystanfldcrf.experiments.ntu_sim.studies.diagnostics [--jobs N]
          [--seed 0] [--out reports/simulated/studies/diagnostics.md]

The scenes are those of `pystanfldcrf demo --full` (35 crossing + 35 stopping, seed 0).
Not the protocol; three measurements:

1. *Perception against truth* (no fitting; the simulator's state serves diagnosis only,
   never a model input). Every vehicle detection of each camera is matched to the vehicle
   the simulator drew it from: the error of its distance along the road from the
   pedestrian (depth lines) by true distance, and of its velocity along the road (the
   detections linked into tracks by box overlap, slope of the depth-line positions over
   the last 8 frames, :mod:`pystanfldcrf.experiments.ntu_sim.context`); how often the vehicle that
   ncl / ncr describe is approaching the pedestrian at all, for the paper's "nearest on
   the side" and for "nearest approaching"; how the flow proxy relates to the speed.
2. *How much does one frame tell* (the report's probe, for the candidate
   representations): cross-validated single-frame accuracy of stopping vs crossing.
3. *Selection on the inner cross-validation only* (outer test parts play no part; the
   rule was fixed before any of these numbers was seen). One FLDCRF setting, 1 layer /
   2 states per label (the setting the full protocol's inner folds selected most often for
   FLDCRF-mtn+spa+veh together with 1/6, and the cheaper one), fitted on every inner
   training part of the protocol's 5 outer training parts (the protocol's nested folds and
   fit seeds) and scored on the inner validation parts by mt over [2, -0.5] s (the paper's
   selection metric), pooled per outer fold and averaged over the 5 outer folds:

   - prior variance of the transition weights, 1.0 (the library's default) or 0.1 (the
     JAAD systems' choice): the value with the higher mean of FLDCRF-mtn+spa's and
     FLDCRF-mtn+spa+veh's (paper context) inner mt becomes the simulated FLDCRF systems'
     transition prior (all of them, so the systems compared differ in features only);
   - context, at that transition prior: ``paper`` (ncl, ncr, nclf, ncrf of the nearest
     vehicle on each side, approaching or past), ``approaching`` (the same four numbers
     of the nearest *approaching* vehicle of each side) or ``approaching+tta`` (those and
     each side's time to arrival, distance / approach speed: beyond the paper): the one
     with the highest FLDCRF-mtn+spa+veh inner mt becomes the full protocol's context.
     The paper's four numbers stay reported as their own system when the choice goes
     beyond them.

   The inner-validation stopping lead times are shown beside mt for diagnosis; they do
   not enter the choice.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf.evaluation import CVData, aligned_table, get_family, nested_folds
from pystanfldcrf.evaluation.labels import FPS, training_labels
from pystanfldcrf.evaluation.metrics import ScoredSequences, mt_components
from pystanfldcrf.experiments.ntu_sim.context import camera_vehicle_offsets, depth_lines
from pystanfldcrf.experiments.ntu_sim.experiment import NTU_MT_WINDOW
from pystanfldcrf.experiments.ntu_sim.leads import NEVER_PREDICTED_S, stopping_lead_times
from pystanfldcrf.experiments.ntu_sim.probe import fold_accuracy
from pystanfldcrf.experiments.ntu_sim.scenes import (
    scene_features,
    scene_seeds,
    true_approaching_context,
)
from pystanfldcrf.experiments.reporting import publish
from pystanfldcrf.features import feature_columns
from pystanfldcrf.features.context import APPROACHING_COLUMNS
from pystanfldcrf.machine import machine_description
from pystanfldcrf.simulator import RoadLayout, SimulationConfig, road_direction, simulate_scene

SETTING = {"n_layers": 1, "n_states": 2}
#: index of SETTING in the paper's grid (1/1, 1/2, ...): the protocol's fit seeds
SETTING_INDEX = 1
_TRANSITION_SIGMA2 = (1.0, 0.1)
_CONTEXTS = ("paper", "approaching", "approaching+tta")
DIST_BINS = [0, 10, 20, 40, 60, 80, 200]
PROBE_OFFSETS = (30, 20, 10, 0)


# ----------------------------------------------------------------------------- scenes

def scene_diagnostics(args) -> dict:
    """Features of every candidate context and the perception-vs-truth rows of a scene."""
    kind, seed = args
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    sim = SimulationConfig()
    layout = sim.layout
    scene = simulate_scene(kind, seed, sim, render=True)
    table = scene_features(scene)
    per_camera = [camera_vehicle_offsets(v, sim.fps) for v in scene.views]
    app = table[APPROACHING_COLUMNS[:4]].to_numpy(float)
    tta = table[APPROACHING_COLUMNS[4:]].to_numpy(float)
    truth = scene.truth
    vehicles = truth.traffic.vehicles
    vx = np.array([[v.x(tt, layout) for v in vehicles] for tt in truth.t]).reshape(
        len(truth.t), len(vehicles))
    vel = np.array([RoadLayout.lane_direction(v.lane) * v.speed for v in vehicles])
    half = np.array([v.length / 2.0 for v in vehicles])
    ped_x = truth.ped_xy[:, 0]
    rows = []
    for c, (view, cam) in enumerate(zip(scene.views, per_camera, strict=True)):
        lines = depth_lines(view.depth_lines)
        paper_lines = depth_lines(view.depth_lines, "exponential")
        direction = road_direction(view.camera)
        ped_paper = np.atleast_1d(paper_lines.box_depth(cam.ped, on_error="clip"))
        for t in range(scene.n_frames):
            # the kept detections are the visible ones with a depth, in index order
            visible = np.flatnonzero(~np.isnan(view.vehicle_boxes[t, :, 0]))
            d = (np.atleast_1d(lines.box_depth(view.vehicle_boxes[t, visible],
                                               on_error="nan")) if len(visible)
                 else np.zeros(0))
            kept = visible[np.isfinite(d)]
            d_paper = (np.atleast_1d(paper_lines.box_depth(view.vehicle_boxes[t, kept],
                                                           on_error="nan")) if len(kept)
                       else np.zeros(0))
            for i, j in enumerate(kept):
                off = vx[t, j] - ped_x[t]
                approaching = off * vel[j] < 0
                # what the box's bottom edge shows: the vehicle's end nearer the camera
                target = off - direction * half[j]
                rows.append((c, t, int(j), float(cam.offsets[t][i]),
                             float(direction * (d_paper[i] - ped_paper[t])), float(off),
                             float(target), float(cam.velocity[t][i]), float(vel[j]),
                             bool(approaching)))
    det = pd.DataFrame(rows, columns=["camera", "frame", "vehicle", "est_offset",
                                      "paper_offset", "true_offset", "target_offset",
                                      "est_velocity", "true_velocity", "approaching"])
    # which vehicle do ncl / ncr describe?
    choice = []
    for mode in ("nearest", "approaching"):
        for t in range(scene.n_frames):
            for side in (0, 1):
                best = None
                for c, cam in enumerate(per_camera):
                    o = cam.offsets[t]
                    sel = o < 0 if side == 0 else o >= 0
                    if mode == "approaching":
                        v = cam.velocity[t]
                        sel = sel & np.isfinite(v) & ((v > 1.0) if side == 0 else (v < -1.0))
                    idx = np.flatnonzero(sel)
                    if idx.size:
                        i = int(idx[np.argmin(np.abs(o[idx]))])
                        if best is None or abs(o[i]) < best[0]:
                            best = (abs(float(o[i])), c, i)
                if best is None:
                    choice.append((mode, t, side, -1, False))
                    continue
                row = det[(det["camera"] == best[1]) & (det["frame"] == t)].iloc[best[2]]
                choice.append((mode, t, side, int(row["vehicle"]), bool(row["approaching"])))
    choice_df = pd.DataFrame(choice, columns=["mode", "frame", "side", "vehicle",
                                              "approaching"])
    true_app = true_approaching_context(scene)
    true_tta = np.where(true_app[:, :2] >= 0,
                        np.minimum(true_app[:, :2] / np.maximum(true_app[:, 2:], 1e-9),
                                   10.0), 10.0)
    return {"kind": kind, "seed": seed, "sid": f"{kind}-{seed}", "n_frames": scene.n_frames,
            "event": scene.event_frame, "table": table, "approaching": app, "tta": tta,
            "true_approaching": true_app, "true_tta": true_tta, "margin": truth.margin,
            "det": det.assign(seq=f"{kind}-{seed}", time_before=lambda d: (
                scene.event_frame - d["frame"]) / FPS),
            "choice": choice_df.assign(seq=f"{kind}-{seed}", kind=kind,
                                       time_before=lambda d: (scene.event_frame - d["frame"])
                                       / FPS)}


def columns_of(feature_set: str, context: str, table: pd.DataFrame) -> list[str]:
    """The feature columns of a candidate context: ``paper`` the table's ncl .. ncrf,
    ``approaching`` the approaching vehicles' four numbers in their place,
    ``approaching+tta`` those and the times to arrival (the full protocol's
    FLDCRF-mtn+spa+vta, same columns in the same order)."""
    cols = feature_columns(feature_set, table.columns)
    if "veh" in feature_set and context != "paper":
        cols = [c for c in cols if c not in ("ncl", "ncr", "nclf", "ncrf")]
        cols += APPROACHING_COLUMNS if context == "approaching+tta" else APPROACHING_COLUMNS[:4]
    return cols


# ----------------------------------------------------------------------------- 1. perception

def perception_tables(recs: list[dict]) -> dict:
    det = pd.concat([r["det"] for r in recs], ignore_index=True)
    for c in ("est_offset", "paper_offset", "true_offset", "target_offset", "est_velocity",
              "true_velocity"):
        det[c] = det[c].astype(float)
    det["camera"] = det["camera"].astype(int)
    det["approaching"] = det["approaching"].astype(bool)
    det["dist"] = det["true_offset"].abs()
    det["bin"] = pd.cut(det["dist"], DIST_BINS, right=False)
    det["err"] = det["est_offset"] - det["target_offset"]
    det["paper_err"] = det["paper_offset"] - det["target_offset"]
    det["known"] = det["est_velocity"].notna()
    det["dir_ok"] = np.sign(det["est_velocity"]) == np.sign(det["true_velocity"])
    det["vel_err"] = det["est_velocity"] - det["true_velocity"]
    depth_rows = []
    for (c, b), g in det.groupby(["camera", "bin"], observed=True):
        k = g[g["known"]]
        depth_rows.append({
            "camera": "AB"[c], "true distance (m)": f"{b.left:g}-{b.right:g}",
            "detections": len(g),
            "offset error, exponential lines: median (m)": g["paper_err"].median(),
            "10-90 % (m)": f"{g['paper_err'].quantile(0.1):+.1f} .. "
                           f"{g['paper_err'].quantile(0.9):+.1f}",
            "without a depth (%)": 100 * g["paper_err"].isna().mean(),
            "offset error, projective lines: median (m)": g["err"].median(),
            "10-90 % (m) ": f"{g['err'].quantile(0.1):+.1f} .. {g['err'].quantile(0.9):+.1f}",
            "velocity known (%)": 100 * g["known"].mean(),
            "direction right (%)": 100 * k["dir_ok"].mean() if len(k) else np.nan,
            "speed error, median (m/s)": (k["est_velocity"].abs()
                                          - k["true_velocity"].abs()).median(),
            "speed error, 10-90 % (m/s)": (
                f"{(k['est_velocity'].abs() - k['true_velocity'].abs()).quantile(0.1):+.1f} "
                f".. {(k['est_velocity'].abs() - k['true_velocity'].abs()).quantile(0.9):+.1f}"
            ) if len(k) else "-"})
    ch = pd.concat([r["choice"] for r in recs], ignore_index=True)
    ch = ch[(ch["time_before"] <= 2.0) & (ch["time_before"] >= 0.0)]
    choice_rows = []
    for (mode, side), g in ch.groupby(["mode", "side"]):
        has = g["vehicle"] >= 0
        choice_rows.append({"nearest taken over": mode, "side": ("left (ncl)", "right (ncr)")[side],
                            "frames with a vehicle (%)": 100 * has.mean(),
                            "of which approaching (%)": 100 * g.loc[has, "approaching"].mean()})
    # flow proxy vs speed and distance (paper context, chosen vehicles)
    rows = []
    for r in recs:
        tab = r["table"]
        ev = r["event"]
        lo = max(ev - 30, 0)
        for d, f in (("ncl", "nclf"), ("ncr", "ncrf")):
            sel = tab[d].to_numpy()[lo:ev + 1] >= 0
            rows.append(pd.DataFrame({"dist": tab[d].to_numpy()[lo:ev + 1][sel],
                                      "flow": tab[f].to_numpy()[lo:ev + 1][sel]}))
    fl = pd.concat(rows, ignore_index=True)
    flow_corr = float(fl["flow"].rank().corr(fl["dist"].rank()))
    return {"depth": depth_rows, "choice": choice_rows, "flow_distance_spearman": flow_corr}


# ----------------------------------------------------------------------------- 2. probe

def probe(recs: list[dict], seed: int) -> dict:
    from pystanfldcrf.evaluation import stratified_group_kfold

    y = np.array([r["kind"] == "stopping" for r in recs], float)
    folds = stratified_group_kfold([r["sid"] for r in recs], [r["kind"] for r in recs], 5, seed)

    def acc(X: np.ndarray) -> float:
        return fold_accuracy(X, y, folds)

    groups = {
        "paper (ncl, ncr, nclf, ncrf)": lambda r: r["table"][["ncl", "ncr", "nclf", "ncrf"]]
        .to_numpy(float),
        "approaching (same 4)": lambda r: r["approaching"],
        "approaching + time to arrival (6)": lambda r: np.column_stack([r["approaching"],
                                                                        r["tta"]]),
        "time to arrival (2)": lambda r: r["tta"],
        "truth: approaching 4 numbers": lambda r: r["true_approaching"],
        "truth: time to arrival (2)": lambda r: r["true_tta"],
    }
    out = {}
    for off in PROBE_OFFSETS:
        row = {}
        for name, get in groups.items():
            X = np.array([get(r)[min(max(r["event"] - off, 0), r["n_frames"] - 1)]
                          for r in recs])
            row[name] = acc(X)
        m = np.clip(np.array([np.inf if r["margin"] is None else r["margin"] for r in recs]),
                    -10, 30)[:, None]
        row["truth: safety margin at the decision"] = acc(m)
        out[f"{off / FPS:.2f}"] = row
    return out


# ----------------------------------------------------------------------------- 3. selection

def _fit(args):
    transition, X_tr, y_tr, X_va, fit_seed = args
    from pystanfldcrf.experiments.ntu_sim.fitcache import CachedFamily
    from pystanfldcrf.toolchain import cache_dir

    # the full protocol's fit cache: its inner fits of the same setting, seed and data
    # are these very fits, so they are not repeated there
    family = CachedFamily(get_family("fldcrf", sigma2={"transition": transition}),
                          cache_dir() / "fits")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = family.fit_predict(SETTING, X_tr, y_tr, X_va, fit_seed)
    return r.proba["final"], r.classes, r.train_seconds


def _cv_data(recs: list[dict], feature_set: str, context: str) -> CVData:
    X, y = [], []
    for r in recs:
        tab = r["table"]
        X.append(np.ascontiguousarray(tab[columns_of(feature_set, context, tab)]
                                      .to_numpy(float)))
        y.append(training_labels(r["kind"], r["n_frames"], r["event"], 30))
    return CVData(X, y, [r["kind"] for r in recs], [r["event"] for r in recs],
                  [r["sid"] for r in recs], [r["sid"] for r in recs], fps=FPS)


def inner_cv(recs: list[dict], feature_set: str, context: str, transition: float, seed: int,
             jobs: int) -> dict:
    """Mean inner-validation mt (and inner stopping lead) over the 5 outer training parts."""
    data = _cv_data(recs, feature_set, context)
    plan = nested_folds(data.groups, data.types, 5, 4, seed)
    tasks, keys = [], []
    for fold in plan:
        for i, (tr, va) in enumerate(fold.inner):
            fit_seed = seed * 100003 + fold.index * 101 + i * 11 + SETTING_INDEX
            tasks.append((transition, [data.X[k] for k in tr], [data.y[k] for k in tr],
                          [data.X[k] for k in va], fit_seed))
            keys.append((fold.index, i))
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            results = list(ex.map(_fit, tasks))
    else:
        results = [_fit(t) for t in tasks]
    by_key = dict(zip(keys, results, strict=True))
    mts, leads, secs = [], [], []
    for fold in plan:
        va_all = np.concatenate([va for _, va in fold.inner])
        proba = [p for i in range(len(fold.inner)) for p in by_key[(fold.index, i)][0]]
        classes = by_key[(fold.index, 0)][1]
        sub = data.subset(va_all)
        table = aligned_table(ScoredSequences(proba, classes, sub.types, sub.events, sub.ids,
                                              FPS))
        mts.append(float(mt_components(table, NTU_MT_WINDOW)["mt"]))
        leads.append(stopping_lead_times(table).fillna(NEVER_PREDICTED_S).mean())
        secs += [by_key[(fold.index, i)][2] for i in range(len(fold.inner))]
    return {"mt": float(np.mean(mts)), "mt_per_fold": mts, "lead_s": float(np.mean(leads)),
            "fit_seconds": float(np.mean(secs))}


def selection(recs: list[dict], seed: int, jobs: int, log) -> dict:
    runs: dict[str, dict] = {}
    for s2 in _TRANSITION_SIGMA2:
        for fs, ctx in (("mtn+spa", "paper"), ("mtn+spa+veh", "paper")):
            t0 = time.perf_counter()
            runs[f"{fs} | {ctx} | {s2:g}"] = inner_cv(recs, fs, ctx, s2, seed, jobs)
            log(f"  {fs} {ctx} transition {s2:g}: {runs[f'{fs} | {ctx} | {s2:g}']} "
                f"({time.perf_counter() - t0:.0f} s)")
    score = {s2: np.mean([runs[f"{fs} | paper | {s2:g}"]["mt"]
                          for fs in ("mtn+spa", "mtn+spa+veh")]) for s2 in _TRANSITION_SIGMA2}
    chosen_s2 = max(_TRANSITION_SIGMA2, key=lambda s: score[s])
    for ctx in _CONTEXTS[1:]:
        t0 = time.perf_counter()
        key = f"mtn+spa+veh | {ctx} | {chosen_s2:g}"
        runs[key] = inner_cv(recs, "mtn+spa+veh", ctx, chosen_s2, seed, jobs)
        log(f"  mtn+spa+veh {ctx} transition {chosen_s2:g}: {runs[key]} "
            f"({time.perf_counter() - t0:.0f} s)")
    chosen_ctx = max(_CONTEXTS, key=lambda c: runs[f"mtn+spa+veh | {c} | {chosen_s2:g}"]["mt"])
    return {"runs": runs, "transition_score": {f"{k:g}": float(v) for k, v in score.items()},
            "transition_sigma2": chosen_s2, "context": chosen_ctx}


# ----------------------------------------------------------------------------- report

def md_table(rows: list[dict], fmt: str = "{:.1f}") -> str:
    if not rows:
        return "(none)"
    cols = list(rows[0])
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(fmt.format(v) if isinstance(v, float) else str(v)
                                     for v in r.values()) + " |")
    return "\n".join(out)


def summary_lines(per: dict, pr: dict, sel: dict | None) -> list[str]:
    """What the three measurements say, in numbers taken from them."""
    rows = {(r["camera"], r["true distance (m)"]): r for r in per["depth"]}
    mid = [rows[k] for k in rows if k[1] in ("20-40", "40-60")]
    exp_mid = max(abs(r["offset error, exponential lines: median (m)"]) for r in mid)
    proj_all = max(abs(r["offset error, projective lines: median (m)"]) for r in per["depth"])
    far = [r for r in per["depth"] if r["true distance (m)"].startswith("80")]
    near = {r["side"]: r["of which approaching (%)"] for r in per["choice"]
            if r["nearest taken over"] == "nearest"}
    out = ["## Summary", "",
           f"- **Depth lines (a defect of our perception, fixed):** the paper's exponential "
           f"model through the lines at 10 / 40 / 80 m placed vehicles up to "
           f"{exp_mid:.1f} m off (median) at 20-60 m from the pedestrian and "
           + ("could place none of those beyond 80 m" if far and all(
               r["without a depth (%)"] > 99 for r in far) else "few beyond 80 m")
           + f"; the projective model of the same lines is within {proj_all:.1f} m (median) "
           "at every distance, so the simulated context now uses it.",
           f"- **Which vehicle is nearest (the paper's definition, kept):** the nearest "
           f"vehicle on a side is moving towards the pedestrian in only "
           f"{near.get('left (ncl)', float('nan')):.0f} % (left) / "
           f"{near.get('right (ncr)', float('nan')):.0f} % (right) of the frames of the 2 s "
           "before the event; the others have already passed. Its flow (pixels / frame) "
           f"has rank correlation {per['flow_distance_spearman']:+.2f} with its distance: "
           "it says how near, hardly how fast.",
           "- **One frame** (part 2): the approaching vehicles' four numbers with the times "
           "to arrival tell stopping from crossing about as well as the same numbers from "
           "the simulator's state; the paper's four numbers less well."]
    if sel is not None:
        runs = sel["runs"]
        s2 = sel["transition_sigma2"]
        out.append(
            f"- **Dynamics:** with transition prior variance 1.0 the inner-validation mt is "
            f"{runs['mtn+spa | paper | 1']['mt']:.3f} (mtn+spa) / "
            f"{runs['mtn+spa+veh | paper | 1']['mt']:.3f} (mtn+spa+veh), with 0.1 "
            f"{runs['mtn+spa | paper | 0.1']['mt']:.3f} / "
            f"{runs['mtn+spa+veh | paper | 0.1']['mt']:.3f}; the inner stopping lead of "
            f"mtn+spa+veh goes from {runs['mtn+spa+veh | paper | 1']['lead_s']:.2f} to "
            f"{runs['mtn+spa+veh | paper | 0.1']['lead_s']:.2f} s: the sticky transitions "
            "of the default prior delay the turn to not-crossing. Chosen: "
            f"{s2:g} for every simulated FLDCRF system.")
        out.append(
            f"- **Context** (at {s2:g}): inner mt paper "
            f"{runs[f'mtn+spa+veh | paper | {s2:g}']['mt']:.3f}, approaching "
            f"{runs[f'mtn+spa+veh | approaching | {s2:g}']['mt']:.3f}, approaching + times "
            f"to arrival {runs[f'mtn+spa+veh | approaching+tta | {s2:g}']['mt']:.3f}; chosen "
            f"`{sel['context']}`"
            + (", run in the full protocol as FLDCRF-mtn+spa+vta (beyond the paper) beside "
               "the paper's FLDCRF-mtn+spa+veh." if sel["context"] != "paper" else "."))
    return out + [""]


def _report(per: dict, pr: dict, sel: dict | None, command: str, wall: float,
           load: tuple) -> str:
    parts = ["# Simulated NTU: why the vehicle context does (not) advance the FLDCRF's "
             "prediction of stopping", "",
             f"Generated by `{command}` in {wall / 60:.1f} min on {machine_description()} "
             f"(load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}: a "
             "shared machine). The scenes of `pystanfldcrf demo --full` (35 crossing + 35 "
             "stopping, seed 0). What each part measures, and the selection rule fixed "
             "before it ran: `pystanfldcrf.experiments.ntu_sim.studies.diagnostics`'s "
             "docstring.", "",
             *summary_lines(per, pr, sel),
             "## 1. Perception against the simulator's truth", "",
             "Every vehicle detection of each camera (all frames), matched to the vehicle it "
             "was drawn from, binned by its true distance from the pedestrian along the "
             "road. Offset error: the estimated signed offset from the pedestrian along "
             "the road (depth of the box's bottom centre minus the pedestrian's) against "
             "the true offset of the vehicle's end nearer the camera (what a box's bottom "
             "edge shows), with the paper's exponential depth-line model and with the "
             "projective one, both fitted to the same three calibrated lines (10 / 40 / 80 "
             "m); detections are those the projective model places in 5-800 m. Velocity "
             "(projective lines): the tracks' slope of positions over the last 8 frames "
             "(unknown in a track's first 3 frames).", "",
             md_table(per["depth"]), "",
             "Which vehicle do ncl / ncr describe? Frames of the 2 s before the event, all "
             "sequences, truth = is that vehicle moving towards the pedestrian:", "",
             md_table(per["choice"]), "",
             f"The flow proxy (nclf / ncrf, pixels per frame) of the chosen vehicle against "
             f"its distance, same frames: Spearman rank correlation "
             f"{per['flow_distance_spearman']:+.2f} (the flow mostly says how near, not how "
             "fast).", "",
             "## 2. How much does one frame tell?", "",
             "Cross-validated accuracy (%) of a ridge logistic regression telling stopping "
             "from crossing from one frame (chance 50 %); truth rows are ceilings for "
             "diagnosis, never model inputs.", ""]
    cols = list(next(iter(pr.values())))
    rows = [{"representation": c, **{f"{k} s": v[c] for k, v in pr.items()}} for c in cols]
    parts += [md_table(rows), ""]
    if sel is not None:
        parts += ["## 3. Choice on the inner cross-validation (outer test parts unused)", "",
                  "FLDCRF 1/2, the protocol's nested folds (5 outer x 4 inner) and fit seeds; "
                  "mean over the 5 outer training parts of the pooled inner-validation mt over "
                  "[2, -0.5] s, and (diagnosis only, not part of the rule) the mean "
                  "inner-validation stopping lead time (never predicted = -1.5 s). Every fit "
                  "is kept in the build's fit cache "
                  "(`pystanfldcrf.experiments.ntu_sim.fitcache`, keyed "
                  "by its exact inputs and code), so a rerun takes the fits from there, and "
                  "the full protocol reuses those of its own inner folds; s / fit is the "
                  "fits' own training time.", ""]
        rows = [{"features, context, transition sigma2": k.replace(" | ", ", "),
                 "inner mt": v["mt"],
                 "inner stopping lead (s)": v["lead_s"], "s / fit": v["fit_seconds"]}
                for k, v in sel["runs"].items()]
        parts += [md_table(rows, "{:.4f}"), "",
                  "Transition prior score (mean inner mt of mtn+spa and mtn+spa+veh, paper "
                  "context): " + ", ".join(f"{k}: {v:.4f}"
                                           for k, v in sel["transition_score"].items()),
                  "",
                  f"**Chosen by the rule:** transition prior variance "
                  f"{sel['transition_sigma2']:g}, context `{sel['context']}`.", ""]
    return "\n".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-selection", action="store_true",
                    help="parts 1 and 2 only (no fitting)")
    ap.add_argument("--out", default="reports/simulated/studies/diagnostics.md")
    ap.add_argument("--scenes-cache", default=None,
                    help="pickle of the simulated scenes' diagnostics, reused when present "
                         "(development runs)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    todo = scene_seeds(35, 35, args.seed)
    cache = Path(args.scenes_cache) if args.scenes_cache else None
    if cache is not None and cache.exists():
        recs = pd.read_pickle(cache)
    elif args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            recs = list(ex.map(scene_diagnostics, todo))
    else:
        recs = [scene_diagnostics(t) for t in todo]
    if cache is not None and not cache.exists():
        pd.to_pickle(recs, cache)
    log(f"{len(recs)} scenes")
    per = perception_tables(recs)
    pr = probe(recs, args.seed)
    log("perception and probe done")
    sel = None if args.no_selection else selection(recs, args.seed, args.jobs, log)
    command = "python -m pystanfldcrf.experiments.ntu_sim.studies.diagnostics " + " ".join(
        argv if argv is not None else sys.argv[1:])
    text = _report(per, pr, sel, command.strip(), time.perf_counter() - t0, os.getloadavg())
    publish(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
