"""Why the JAAD systems score as they do, and which motion features the systems use.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics [--jaad PATH]
          [--setting 1/1] [--jobs N] [--out reports/jaad/studies/diagnostics.md]

Not the protocol: one fixed FLDCRF setting (default 1/1, the one the nested CV selects in
nearly every fold) on the sequences and folds of `pystanfldcrf reproduce jaad` (paper
draw, seed 0) as they were when the rounds were run: ``--track-start annotated`` (the
default here) keeps JAAD rule 1 as it was then, tracks from their first annotated frame;
the systems now start them at the first observed one, which changes the draw (``rules``),
for variants of the motion features (all with the JAAD vehicle context,
the paper's final system mtn+veh):

- lateral displacement ``paper`` (appendix B), ``pinhole`` (exact removal of depth motion
  with one scale per box from the points' vertical motion) or ``scaled`` (the scale from
  the box's own height change, then divided by the box height: body heights per frame);
- ``signed`` (positive = to the right in the image, the paper's convention) or
  ``heading`` (every feature multiplied by the sign of the current mean a0: speed and
  acceleration along the pedestrian's own lateral heading);
- the prior variance of the FLDCRF transition weights, 1.0 (the library's default) or 0.1:
  with long sequences and one label change at most, maximum likelihood makes the
  transitions so sticky that the online filter answers by the time since the sequence's
  start (= the track's age) rather than by the present frames.

Three measurements:

1. *Feature drift* (no fitting): for standing pedestrians, the lateral feature (median over
   frames of |mean a0 of the 9 points|) per bin of box height and per bin of track age,
   relative to its median over all standing frames, and the ratio of the crossing
   pedestrians' median to the standing pedestrians' (how well the feature tells walking
   from standing). A feature that describes the pedestrian is flat in box height and age.
2. *Selection* (inner cross-validation only): each variant (features x transition prior)
   fitted on every inner training
   part of the 5 outer training parts and scored on the inner validation parts; the
   variant with the highest mean balanced accuracy (mean of the four types) over the
   paper's six windows becomes the systems' default. The outer test parts play no part.
3. *Outer test, for the report* (the choice is already made): per-type accuracy by track
   age (10-frame bins of sampled frames since the track's first frame) and per-type window
   accuracies of the paper's construction and of the chosen one, beside the constant
   predictors and the training-label oracle.

``--training`` (report: reports/jaad/studies/training_design.md) is a later, separate selection on
the inner CV only, for the systems' chosen features, over four choices: the motion columns
(the 27 signed ones, or with the 9 lateral speeds |a0| added, ``spd``); where the online
filter starts (``sequence``: cold, at the sequence's first frame; ``track``: at the track's
first sampled frame, the frames before the sequence filtered through as history and not
scored); how the training sequences are weighted (``frames``: every frame once, the
paper's likelihood; ``sequences``: sequence n weighs mean(T) / T_n per frame, so long
crossing segments no longer outweigh short standing ones and the label mix of first frames
and of all frames agree; ``patterns``: the same, then the groups of sequences with the same
first and last label, i.e. the four types, weigh the same in total); and the transition
prior variance (0.1, 0.01). Rule: the issue's criterion first - the variant with the
smallest larger-of-the-two inner track-age spreads (crossing, standing) among those with a
mean inner balanced accuracy of at least 60 % (10 points above the constant predictors, so
a constant cannot win by being flat); variants within 1 point of that smallest spread tie,
and the tie goes to the higher balanced accuracy. History of this selection, said as it
happened: its first round (signed columns, cold start) used the rule "smallest mean spread
within 2 points of the best balanced accuracy" and chose patterns / 0.01, whose outer-test
age table then showed the remaining drift in a track's first frames; the lateral speeds and
the track start were added and the rule above set after inner-CV probe runs of this grid
had been seen (the report also names what the first rule would choose on it).

``--context`` (report: reports/jaad/studies/context_design.md) is the fourth selection, inner CV
only: how the ``veh`` columns read JAAD's ego labels (``velocity``: an acceleration frame
takes the clip's nearest speed label, which may be a later frame - the reference, not
eligible; ``actions``: the five actions one-hot; ``previous``: the clip's last speed label
at or before the frame), with and without ``ego_dep``, by the ``--training`` rule.
``--context-drift`` (reports/jaad/studies/context_by_age.md) measures the context columns by track
age without fitting. The first three selections' reports were made with ``velocity``.

``--gaps`` (report: reports/jaad/studies/gaps_design.md) is the fifth selection, inner CV only: how
the boxes of fully occluded or missing frames are filled (``interpolate`` between the boxes
around the gap - it reads the frame where the pedestrian reappears: the reference, not
eligible; ``predict``: the Kalman filter's constant-velocity prediction; ``hold``: the last
filtered box), with and without ``ego_dep``, by the ``--training`` rule. The first four
selections' reports were made with ``interpolate``.
"""

from __future__ import annotations

import logging
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf import FLDCRF
from pystanfldcrf.evaluation import (
    CROSSING,
    NOT_CROSSING,
    SEQUENCE_TYPES,
    WINDOWS,
    CVData,
    ScoredSequences,
    aligned_table,
    balanced_accuracy,
    constant_predictor,
    mt_components,
    nested_folds,
    window_table,
)
from pystanfldcrf.evaluation.families import training_weights
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.camera import approximate_camera
from pystanfldcrf.experiments.jaad.features import (
    LATERAL_SPEEDS,
    MOTION_METHOD,
    MOTION_ORIENTATION,
    system_columns,
    track_table,
)
from pystanfldcrf.experiments.jaad.protocol import JAAD_SEQUENCE_WEIGHTS, JAAD_TRANSITION_SIGMA2
from pystanfldcrf.experiments.jaad.report import analysis as ja
from pystanfldcrf.experiments.jaad.report import rows as jt
from pystanfldcrf.experiments.jaad.rules import TRACK_STARTS
from pystanfldcrf.experiments.jaad.studies import publish_choice, study_parser
from pystanfldcrf.experiments.reporting import fmt, publish
from pystanfldcrf.features import (
    EGO_COLUMNS,
    GAP_FILLS,
    MOTION_COLUMNS,
    SPEED_COLUMNS,
    track_features,
)
from pystanfldcrf.machine import machine_description

#: the gap fills of round 5 that read no later frame (the eligible ones)
ONLINE_GAP_FILLS = ("predict", "hold")
FEATURES = [("paper", "signed"), ("pinhole", "signed"), ("scaled", "signed"),
            ("paper", "heading"), ("scaled", "heading")]
#: prior variances of the FLDCRF transition weights tried (1.0 = the library default)
_TRANSITION_SIGMA2 = (1.0, 0.1)
HEIGHT_BINS = [0, 60, 100, 150, 200, 300, np.inf]
_HEIGHT_LABELS = ["<60", "60-100", "100-150", "150-200", "200-300", ">=300"]


def vname(method: str, orientation: str, transition: float | None = None) -> str:
    return f"{method}, {orientation}" + ("" if transition is None else
                                          f", transition sigma2 {transition:g}")


def track_tables(seq, method: str, orientation: str, smooth: bool = True) -> pd.DataFrame:
    """The motion-feature variants of the first three rounds, with their ego labels and gap
    fill (``velocity``, ``interpolate``: those rounds' design, so their reports repeat as
    committed)."""
    cam = approximate_camera(*seq.image_size)
    return track_features(seq.track_boxes, seq.track_observed, camera=cam,
                          ego_labels=list(seq.track_ego), frame_ids=seq.track_frames,
                          method=method, orientation=orientation, smooth=smooth,
                          ego_encoding="velocity", gap_fill="interpolate")


def variant_features(tab: pd.DataFrame, seq, inputs: str = "mtn+veh",
                     speeds: bool = False, history: bool = False):
    """The variant's (T, D) features of ``seq`` (with ``history``: also the (start, D)
    features of its track before it)."""
    cols = (MOTION_COLUMNS + (SPEED_COLUMNS if speeds else [])
            + (EGO_COLUMNS if inputs == "mtn+veh" else []))
    x = tab[cols].to_numpy(float)
    return (x[seq.start:seq.stop], x[:seq.start]) if history else x[seq.start:seq.stop]


def scored_of(seqs, proba) -> ScoredSequences:
    return ScoredSequences(proba, [NOT_CROSSING, CROSSING], [s.type for s in seqs],
                           [s.event for s in seqs], [s.id for s in seqs], 15.0)


def summary(sc: ScoredSequences, starts: dict[str, int]) -> dict:
    table = aligned_table(sc)
    per_type = window_table(table, {t: [t] for t in SEQUENCE_TYPES
                                    if (table["type"] == t).any()})
    return {"per_type": per_type, "overall": window_table(table)["overall"],
            "balanced": {w: balanced_accuracy(per_type, w) for w in WINDOWS},
            "mt": mt_components(table)["mt"],
            "ages": ja.track_age_accuracy(sc, starts)}


def _fit(x_train, y_train, layers, states, transition, weighting="frames") -> FLDCRF:
    model = FLDCRF(n_layers=layers, n_states=states, standardize=True, random_state=0,
                   sigma2={"transition": transition})
    weights = training_weights(weighting, y_train)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(x_train, y_train, sample_weight=weights)
    return model


def _fit_predict(args):
    logging.getLogger("cmdstanpy").setLevel(logging.WARNING)  # one INFO line per fit
    x_train, y_train, x_test, layers, states, transition, weighting, skip = args
    model = _fit(x_train, y_train, layers, states, transition, weighting)
    return [np.asarray(p)[k:] for p, k in
            zip(model.predict_proba(x_test, mode="filter"), skip, strict=True)]


def predict_parts(seqs, X, parts, layers, states, jobs, transition: float = 1.0,
                  weighting: str = "frames", history=None) -> list[list[np.ndarray]]:
    """Fit on each (train, test) index pair and predict its test part (each test sequence
    after its ``history`` frames, which are filtered through and dropped, when given)."""
    data = CVData(X, [s.labels() for s in seqs], [s.type for s in seqs],
                  [s.event for s in seqs], [s.video for s in seqs], [s.id for s in seqs],
                  15.0, history)  # what the online filter sees: CVData.with_history
    tasks = [([X[i] for i in tr], [data.y[i] for i in tr],
              [data.with_history(i) for i in te], layers, states, transition, weighting,
              [data.history_length(i) for i in te]) for tr, te in parts]
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            return list(ex.map(_fit_predict, tasks))
    return [_fit_predict(t) for t in tasks]


def inner_summary(seqs, plan, preds, starts) -> dict:
    """Scores of the inner-validation predictions ``preds`` (one list per inner part, in
    the order of ``plan``'s outer folds and their inner parts): mean over the outer training
    parts of the pooled balanced accuracy (six-window mean and per window) and of the
    crossing / standing track-age spreads."""
    per_outer = []
    for o in range(len(plan)):
        idx = [i for _, va in plan[o].inner for i in va]
        proba = [p for k in range(len(plan[o].inner))
                 for p in preds[o * len(plan[o].inner) + k]]
        per_outer.append(summary(scored_of([seqs[i] for i in idx], proba), starts))
    return {
        "balanced": float(np.mean([np.mean([s["balanced"][w] for w in WINDOWS])
                                   for s in per_outer])),
        "balanced_windows": {w: float(np.mean([s["balanced"][w] for s in per_outer]))
                             for w in WINDOWS},
        "spread": {t: float(np.nanmean([ja.age_spread(s["ages"].get(t, {})) or np.nan
                                        for s in per_outer]))
                   for t in ("crossing", "standing")},
        "ages": {t: {b: float(np.mean([s["ages"][t][b]["accuracy"] for s in per_outer
                                       if b in s["ages"].get(t, {})]))
                     for b in ja.AGE_BINS
                     if any(b in s["ages"].get(t, {}) for s in per_outer)}
                 for t in SEQUENCE_TYPES}}


def drift_stats(seqs, tables: dict) -> dict:
    """Measurement 1 for one variant (see the module docstring)."""
    rows = []
    for s in seqs:
        tab = tables[s.id]
        a0 = np.abs(tab[MOTION_COLUMNS[:9]].to_numpy(float).mean(axis=1))[s.start:s.stop]
        h = (tab["y2"] - tab["y1"]).to_numpy(float)[s.start:s.stop]
        age = np.arange(s.start, s.stop)
        rows.append(pd.DataFrame({"type": s.type, "a0": a0, "h": h, "age": age}))
    df = pd.concat(rows, ignore_index=True)
    st = df[df["type"] == "standing"]
    ref = float(st["a0"].median())
    hbin = pd.cut(st["h"], HEIGHT_BINS, labels=_HEIGHT_LABELS, right=False)
    by_h = st.groupby(hbin, observed=False)["a0"].median() / ref
    abin = ja.age_bin_index(st["age"])
    by_age = st.groupby(abin)["a0"].median() / ref
    walk = float(df.loc[df["type"] == "crossing", "a0"].median())
    rho = float(st["a0"].rank().corr(st["h"].rank()))
    age_all = ja.age_bin_index(df["age"])
    per_type_age = {t: {ja.AGE_BINS[int(k)]: float(v) for k, v in
                        (df[df["type"] == t].groupby(age_all[df["type"] == t])["a0"].median()
                         / ref).items()} for t in SEQUENCE_TYPES}
    return {"per_type_age": per_type_age, "ref": ref,
            "by_height": {k: float(v) for k, v in by_h.items()},
            "by_age": {ja.AGE_BINS[int(k)]: float(v) for k, v in by_age.items()},
            "crossing_over_standing": walk / ref, "rho_height": rho,
            "n_height": {k: int(v) for k, v in st.groupby(hbin, observed=False).size().items()}}


def shared_motion_stats(ann, seqs) -> dict:
    """Camera motion shared by the other annotated pedestrians of a clip (measurement 1b).

    Per sampled frame of each sequence: the target's lateral step (box centre, depth scale
    from its box height, pixels: the ``scaled`` construction before dividing by the height)
    and the median of the same step over every other annotated pedestrian box of the clip
    (labels pedestrian / ped / people, not fully occluded) present in both frames."""
    from pystanfldcrf.features import smooth_track

    boxes = ann.boxes[ann.boxes["occlusion"] != "full"]
    by_video = {v: g for v, g in boxes.groupby("video")}
    rows = []
    for s in seqs:
        cam = approximate_camera(*s.image_size)
        sm = smooth_track(s.track_boxes, s.track_observed)
        h = sm[:, 3] - sm[:, 1]
        cx = 0.5 * (sm[:, 0] + sm[:, 2])
        own = np.diff(cx) - (h[1:] / h[:-1] - 1.0) * (cx[:-1] - cam.cx)
        g = by_video[s.video]
        g = g[g["track"] != s.track]
        ocx = (0.5 * (g["x1"] + g["x2"])).groupby([g["frame"], g["track"]]).first().unstack()
        oh = (g["y2"] - g["y1"]).groupby([g["frame"], g["track"]]).first().unstack()
        for t in range(max(s.start, 1), s.stop):
            a, b = s.track_frames[t - 1], s.track_frames[t]
            shared = np.nan
            if a in ocx.index and b in ocx.index:
                c0, c1, h0, h1 = ocx.loc[a], ocx.loc[b], oh.loc[a], oh.loc[b]
                ok = c0.notna() & c1.notna()
                if ok.any():
                    step = (c1[ok] - c0[ok]) - (h1[ok] / h0[ok] - 1.0) * (c0[ok] - cam.cx)
                    shared = float(np.median(step))
            rows.append((s.type, own[t - 1], shared, h[t]))
    df = pd.DataFrame(rows, columns=["type", "own", "shared", "h"])
    has = df[df["shared"].notna()]
    out = {"share": float(df["shared"].notna().mean()), "types": {}}
    for typ in SEQUENCE_TYPES:
        d = has[has["type"] == typ]
        if d.empty:
            continue
        out["types"][typ] = {
            "corr": float(np.corrcoef(d["own"], d["shared"])[0, 1]),
            "before": float((d["own"].abs() / d["h"]).median()),
            "after": float(((d["own"] - d["shared"]).abs() / d["h"]).median())}
    return out


def _f(v) -> str:
    return fmt(v, missing="n/a")


#: the report each single-measurement mode writes without --out
MODE_REPORTS = {"training": "training_design.md", "dynamics": "dynamics.md",
                "drift_only": "drift_by_age.md", "context_drift": "context_by_age.md",
                "context": "context_design.md", "gaps": "gaps_design.md"}


#: what each single-measurement mode (option --MODE) measures
MODE_HELP = {
    "dynamics": "the FLDCRF dynamics check (one fit, no fold scoring)",
    "training": "the training-design selection (sequence weights x transition prior, inner "
                "CV) and its dynamics check",
    "drift_only": "measurement 1 (no fitting), every type by track age",
    "context_drift": "the vehicle-context columns by track age (no fitting), paper draw and "
                     "every eligible sequence",
    "context": "the vehicle-context selection (ego-label encoding x depth, inner CV)",
    "gaps": "the gap-fill selection (occluded frames' boxes x depth, inner CV)",
}


def main(argv: list[str] | None = None) -> int:
    ap = study_parser(__doc__)
    ap.add_argument("--setting", default="1/1", help="FLDCRF layers/states (default 1/1)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel fits (default 1)")
    ap.add_argument("--out", type=Path, default=None,
                    help="report file (default: reports/jaad/studies/ + diagnostics.md, or "
                         "the mode's own: training_design.md, dynamics.md, drift_by_age.md, "
                         "context_design.md, "
                         "context_by_age.md)")
    for mode, text in MODE_HELP.items():
        ap.add_argument("--" + mode.replace("_", "-"), action="store_true",
                        help=f"only {text}, to --out")
    ap.add_argument("--inputs", choices=("mtn+veh", "mtn"), default="mtn+veh",
                    help="feature set of --training (default mtn+veh, the systems' final)")
    ap.add_argument("--track-start", choices=TRACK_STARTS, default=jp.DESIGN_TRACK_START,
                    help="rule 1's start of a track (default 'annotated': the rule every "
                         "committed page of this script was made with, before the systems' "
                         "'observed'; see reports/jaad/NOTES.md)")
    args = ap.parse_args(argv)
    if args.out is None:   # each mode its own report, so none overwrites diagnostics.md
        mode = next((m for m in MODE_REPORTS if getattr(args, m)), None)
        args.out = Path("reports/jaad/studies") / MODE_REPORTS.get(mode, "diagnostics.md")
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    layers, states = (int(v) for v in args.setting.split("/"))
    t_start = time.perf_counter()
    prep = jp.prepare_sequences(args.jaad, "paper", False, jp.DESIGN_SEED,
                                track_start=args.track_start)
    seqs = prep.sequences
    starts = {s.id: int(s.start) for s in seqs}
    plan = nested_folds([s.video for s in seqs], [s.type for s in seqs], 5, 4, jp.DESIGN_SEED)
    inner_parts = [(tr, va) for fold in plan for tr, va in fold.inner]
    outer_parts = [(fold.train, fold.test) for fold in plan]

    from pystanfldcrf.experiments.jaad.loader import load_jaad

    if args.drift_only:
        return drift_only(args, seqs, t_start)
    if args.context_drift:
        return context_drift(args, seqs, t_start)
    if args.dynamics:
        return dynamics(args, seqs, plan, layers, states)
    if args.training:
        return training_design(args, seqs, plan, layers, states, starts, t_start)
    if args.context:
        return context_design(args, seqs, plan, layers, states, starts, t_start)
    if args.gaps:
        return gaps_design(args, seqs, plan, layers, states, starts, t_start)
    shared = shared_motion_stats(load_jaad(args.jaad), seqs)
    drift, inner, outer = {}, {}, {}
    features = {}
    for method, orientation in FEATURES:
        tables = {s.id: track_tables(s, method, orientation) for s in seqs}
        drift[vname(method, orientation)] = drift_stats(seqs, tables)
        features[(method, orientation)] = [variant_features(tables[s.id], s) for s in seqs]
    for transition in _TRANSITION_SIGMA2:
        for method, orientation in FEATURES:
            name = vname(method, orientation, transition)
            X = features[(method, orientation)]
            t0 = time.perf_counter()
            preds = predict_parts(seqs, X, inner_parts, layers, states, args.jobs, transition)
            inner[name] = dict(inner_summary(seqs, plan, preds, starts),
                               key=(method, orientation, transition))
            print(f"{name}: inner balanced {inner[name]['balanced']:.1f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    chosen = max(inner, key=lambda n: inner[n]["balanced"])
    paper = vname("paper", "signed", 1.0)
    for name in dict.fromkeys([paper, chosen]):
        method, orientation, transition = inner[name]["key"]
        outer_pred = predict_parts(seqs, features[(method, orientation)], outer_parts, layers,
                                   states, args.jobs, transition)
        proba: list = [None] * len(seqs)
        for (_, te), ps in zip(outer_parts, outer_pred, strict=True):
            for i, p in zip(te, ps, strict=True):
                proba[i] = p
        outer[name] = summary(scored_of(seqs, proba), starts)
    chosen_features = vname(*inner[chosen]["key"][:2])
    # the Kalman filter's start: the chosen features from the unfiltered (interpolated) boxes
    raw_tables = {s.id: track_tables(s, *inner[chosen]["key"][:2], smooth=False)
                  for s in seqs}
    drift[f"{chosen_features}, boxes not Kalman-filtered"] = drift_stats(seqs, raw_tables)
    zeros = scored_of(seqs, [np.zeros((s.n_frames, 2)) for s in seqs])
    refs = [("always crossing", summary(constant_predictor(zeros, CROSSING), starts)),
            ("always not-crossing", summary(constant_predictor(zeros, NOT_CROSSING), starts)),
            ("training-label oracle", summary(scored_of(seqs, [np.eye(2)[s.labels()]
                                                             for s in seqs]), starts))]
    wall = time.perf_counter() - t_start
    lines = _report(args, layers, states, wall, prep, drift, inner, outer, chosen, refs,
                   shared)
    return publish_choice(args.out, lines, chosen, wall)


TRAINING_SPEEDS = (False, True)
TRAINING_STARTS = ("sequence", "track")
TRAINING_WEIGHTS = ("frames", "sequences", "patterns")
TRAINING_TRANSITIONS = (0.1, 0.01)
#: the rule's floor on the mean inner balanced accuracy and its spread tie (points)
TRAINING_FLOOR = 60.0
TRAINING_TIE = 1.0
#: the first round's rule (kept to report what it would choose): balanced tolerance
FIRST_RULE_TOLERANCE = 2.0
CONSTANT_FRAMES = [0, 1, 2, 5, 10, 20, 30, 45, 60, 90]


def constant_input_curve(model: FLDCRF) -> np.ndarray:
    """P(crossing) at CONSTANT_FRAMES when every frame is the training mean."""
    crossing = list(model.classes_).index(CROSSING)
    p = model.predict_proba([np.tile(model.mean_, (max(CONSTANT_FRAMES) + 1, 1))],
                            mode="filter")[0]
    return p[CONSTANT_FRAMES, crossing]


def choose_training(results: dict) -> tuple:
    """The --training rule (module docstring) on {key: inner summary}."""
    ok = [k for k, r in results.items() if r["balanced"] >= TRAINING_FLOOR] or list(results)
    worst = {k: max(results[k]["spread"].values()) for k in ok}
    best = min(worst.values())
    tied = [k for k in ok if worst[k] <= best + TRAINING_TIE]
    return max(tied, key=lambda k: results[k]["balanced"])


def first_rule(results: dict) -> tuple:
    """The first round's rule: smallest mean spread within 2 points of the best balanced."""
    best = max(r["balanced"] for r in results.values())
    eligible = [k for k, r in results.items()
                if r["balanced"] >= best - FIRST_RULE_TOLERANCE]
    return min(eligible, key=lambda k: np.mean(list(results[k]["spread"].values())))


def _key_text(key) -> str:
    speeds, start, weighting, transition = key
    return (f"{'signed + speeds' if speeds else 'signed'} | {start} | {weighting} | "
            f"{transition:g}")


def training_design(args, seqs, plan, layers, states, starts, t_start) -> int:
    """``--training``: columns x filter start x sequence weights x transition prior on the
    inner CV (module doc)."""
    inner_parts = [(tr, va) for fold in plan for tr, va in fold.inner]
    tables = {s.id: track_tables(s, MOTION_METHOD, MOTION_ORIENTATION) for s in seqs}
    results, curves = {}, {}
    tr0 = plan[0].train
    for speeds in TRAINING_SPEEDS:
        feats = [variant_features(tables[s.id], s, args.inputs, speeds, history=True)
                 for s in seqs]
        X = [x for x, _ in feats]
        H = [h for _, h in feats]
        for start in TRAINING_STARTS:
            for weighting in TRAINING_WEIGHTS:
                for transition in TRAINING_TRANSITIONS:
                    key = (speeds, start, weighting, transition)
                    t0 = time.perf_counter()
                    preds = predict_parts(seqs, X, inner_parts, layers, states, args.jobs,
                                          transition, weighting,
                                          H if start == "track" else None)
                    results[key] = inner_summary(seqs, plan, preds, starts)
                    if start == "sequence":
                        curves[(speeds, weighting, transition)] = constant_input_curve(_fit(
                            [X[i] for i in tr0], [seqs[i].labels() for i in tr0], layers,
                            states, transition, weighting))
                    print(f"{_key_text(key)}: inner balanced {results[key]['balanced']:.1f}, "
                          f"spread {results[key]['spread']} ({time.perf_counter() - t0:.0f} s)",
                          file=sys.stderr)
    chosen = choose_training(results)
    first = first_rule(results)
    wall = time.perf_counter() - t_start
    y0 = [seqs[i].labels() for i in tr0]
    first_share = float(np.mean([lab[0] == CROSSING for lab in y0]) * 100)
    share = float(np.mean(np.concatenate(y0) == CROSSING) * 100)
    lines = ["# JAAD: how the FLDCRF is trained and filtered (inner-CV selection)", "",
             f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             f"--training --setting "
             f"{args.setting} --inputs {args.inputs} --jobs {args.jobs} --out {args.out}` "
             f"({wall / 60:.1f} min). "
             f"Machine: {machine_description()}.", "",
             "``--training`` " + " ".join(
                 (__doc__ or "").split("``--training``", 1)[1].split("\n\n")[0].split()),
             "",
             f"FLDCRF {layers}/{states}, features {MOTION_METHOD}/{MOTION_ORIENTATION} "
             f"({args.inputs}), the paper draw and folds of `pystanfldcrf reproduce jaad`; "
             "balanced accuracy = mean of the four types' accuracies, pooled over each outer "
             "training part's inner validation parts, then averaged over the 5 outer training "
             "parts; age spread = max - min accuracy over the track-age bins with >= 30 "
             "frames (per outer training part, then averaged). Outer test parts are not "
             "used.", "",
             "| motion columns | filter start | sequence weights | transition prior | "
             + " | ".join(WINDOWS) + " | mean | age spread crossing | age spread standing |",
             "|" + "---|" * (len(WINDOWS) + 7)]
    for key, r in results.items():
        mark = (" **(chosen)**" if key == chosen else "") + (
            " (first rule)" if key == first else "")
        lines.append(f"| {_key_text(key)}{mark} | " + " | ".join(
            f"{r['balanced_windows'][w]:.1f}" for w in WINDOWS) + f" | {r['balanced']:.1f} | "
            f"{r['spread']['crossing']:.1f} | {r['spread']['standing']:.1f} |")
    lines += ["", "Inner-validation accuracy (%) per 10-frame bin of track age (mean over the "
              "outer training parts; all bins, also those with < 30 frames):", "",
              "| motion columns | filter start | sequence weights | transition prior | type | "
              + " | ".join(ja.AGE_BINS) + " |", "|" + "---|" * (len(ja.AGE_BINS) + 5)]
    for key, r in results.items():
        for typ, bins in r["ages"].items():
            lines.append(f"| {_key_text(key)} | {typ} | " + " | ".join(
                f"{bins[b]:.0f}" if b in bins else "-" for b in ja.AGE_BINS) + " |")
    lines += ["", "P(crossing) of one fit on the first outer training part "
              f"({len(tr0)} sequences; crossing: {first_share:.0f} % of first frames, "
              f"{share:.0f} % of all frames) when every frame is the training mean (cold "
              "start), at frames " + ", ".join(str(f) for f in CONSTANT_FRAMES) + ":", "",
              "| motion columns | sequence weights | transition prior | P(crossing) |",
              "|---|---|---|---|"]
    for (speeds, weighting, transition), curve in curves.items():
        lines.append(f"| {'signed + speeds' if speeds else 'signed'} | {weighting} | "
                     f"{transition:g} | " + " ".join(f"{v:.2f}" for v in curve) + " |")
    ok = [k for k, r in results.items() if r["balanced"] >= TRAINING_FLOOR]
    lines += ["", f"{len(ok)} of {len(results)} variants reach the {TRAINING_FLOOR:g} % "
              f"floor. Chosen: **{_key_text(chosen).replace(' | ', ', ')}** (larger spread "
              f"{max(results[chosen]['spread'].values()):.1f}, balanced "
              f"{results[chosen]['balanced']:.1f} %). The first round's rule would choose "
              f"{_key_text(first).replace(' | ', ', ')} (larger spread "
              f"{max(results[first]['spread'].values()):.1f}, balanced "
              f"{results[first]['balanced']:.1f} %).", ""]
    return publish_choice(args.out, lines, chosen, wall)


def dynamics(args, seqs, plan, layers, states) -> int:
    """``--dynamics``: what the fitted FLDCRF does with an input that never changes.

    Fits the systems' configuration (default features, transition prior, mtn+veh) on the
    first outer training part and filters a sequence whose every frame is the training mean
    (standardised input 0): any change of P(crossing) over its frames comes from the model's
    dynamics alone, i.e. from the time since the sequence's start."""
    tr = plan[0].train
    tables = {seqs[i].id: track_tables(seqs[i], MOTION_METHOD, MOTION_ORIENTATION) for i in tr}
    X = [variant_features(tables[seqs[i].id], seqs[i], speeds=LATERAL_SPEEDS) for i in tr]
    y = [seqs[i].labels() for i in tr]
    model = _fit(X, y, layers, states, JAAD_TRANSITION_SIGMA2, JAAD_SEQUENCE_WEIGHTS)
    crossing = list(model.classes_).index(CROSSING)
    frames = [0, 1, 2, 5, 10, 20, 30, 45, 60, 90]
    p = model.predict_proba([np.tile(model.mean_, (max(frames) + 1, 1))], mode="filter")[0]
    first = float(np.mean([lab[0] == CROSSING for lab in y]) * 100)
    share = float(np.mean(np.concatenate(y) == CROSSING) * 100)
    lines = ["# JAAD: the FLDCRF's own dynamics (one fit)", "",
             "Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             "--dynamics --setting "
             f"{args.setting} --out {args.out}`. Machine: {machine_description()}.", "",
             " ".join((dynamics.__doc__ or "").split("\n\n", 1)[1].split()), "",
             f"FLDCRF {layers}/{states}, features {MOTION_METHOD}/{MOTION_ORIENTATION}"
             + (" + lateral speeds" if LATERAL_SPEEDS else "") + " + veh, "
             f"transition prior variance {JAAD_TRANSITION_SIGMA2:g}, sequence weights "
             f"{JAAD_SEQUENCE_WEIGHTS}; training part: "
             f"{len(tr)} sequences, {sum(len(v) for v in y)} frames. Training labels "
             f"crossing: {first:.0f} % of the sequences' first frames, {share:.0f} % of all "
             "frames.", ""]
    if layers == 1 and states == 1:
        b = model.params_["bias"][0]
        a = model.params_["transition"][0]
        lines += [f"Bias b (not-crossing, crossing): {b[0]:+.2f}, {b[1]:+.2f}. Transitions A "
                  f"[from, to]: not-crossing -> (not-crossing {a[0, 0]:+.2f}, crossing "
                  f"{a[0, 1]:+.2f}), crossing -> (not-crossing {a[1, 0]:+.2f}, crossing "
                  f"{a[1, 1]:+.2f}).", ""]
    lines += ["| frame of the sequence | " + " | ".join(str(f) for f in frames) + " |",
              "|" + "---|" * (len(frames) + 1),
              "| P(crossing), constant average input | "
              + " | ".join(f"{p[f, crossing]:.2f}" for f in frames) + " |", "",
              "The model has no start potential (docs/fldcrf-model.md: b acts at every "
              "frame, A from the second on), so the first frame's label mix and the "
              "frames' label mix are both carried by b and A: when they differ, the "
              "filtered probability drifts with the time since the sequence's start whatever "
              "the input, and on JAAD every sequence starts near its track's start. Here "
              f"P(crossing) changes by {p[90, crossing] - p[0, crossing]:+.2f} over the "
              "first 90 frames of a cold start (with the paper's frame weights and prior 0.1: "
              "0.34 -> 0.79, reports/jaad/studies/training_design.md). The systems filter from the "
              "track's first frame (`jaad.features.FILTER_FROM`), so a sequence's first "
              "scored frame is not the filter's first frame.", ""]
    publish(args.out, lines)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def drift_only(args, seqs, t_start) -> int:
    """``--drift-only``: the lateral feature by track age for every type (no fitting)."""
    lines = ["# JAAD motion features by track age (no fitting)", "",
             "Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             "--drift-only --out "
             f"{args.out}`. Machine: {machine_description()}.", "",
             "Median |mean a0 of the 9 points| per type and 10-frame bin of track age (sampled "
             "frames since the track's first frame), relative to the median over all standing "
             "frames of the same features (so 1.00 = a typical standing pedestrian), on the "
             "sequences of `pystanfldcrf reproduce jaad` (paper draw, seed 0). A feature that "
             "describes the pedestrian is flat in age for crossing and standing.", "",
             "| features | type | " + " | ".join(ja.AGE_BINS) + " |",
             "|" + "---|" * (len(ja.AGE_BINS) + 2)]
    for method, orientation in [("paper", "signed"), ("scaled", "signed")]:
        for smooth in (True, False):
            tables = {s.id: track_tables(s, method, orientation, smooth) for s in seqs}
            d = drift_stats(seqs, tables)
            name = vname(method, orientation) + ("" if smooth else ", not Kalman-filtered")
            for typ, bins in d["per_type_age"].items():
                lines.append(f"| {name} | {typ} | " + " | ".join(
                    f"{bins[b]:.2f}" if b in bins else "-" for b in ja.AGE_BINS) + " |")
    lines += ["", f"({(time.perf_counter() - t_start) / 60:.1f} min)", ""]
    publish(args.out, lines)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def context_frames(seqs, encoding: str) -> pd.DataFrame:
    """Every sequence frame's vehicle-context columns (``veh``: ego depth and the
    ego-velocity one-hot of ``encoding``, "velocity" or "previous") with its type, training
    label and track-age bin."""
    rows = []
    for s in seqs:
        tab = track_table(s, ego_encoding=encoding)
        veh = tab[EGO_COLUMNS].to_numpy(dtype=float)[s.start:s.stop]
        age = np.arange(s.start, s.stop)
        rows.append(pd.DataFrame(veh, columns=EGO_COLUMNS).assign(
            type=s.type, crossing=np.asarray(s.labels(0)) == CROSSING, age=age,
            bin=ja.age_bin_index(age)))
    return pd.concat(rows, ignore_index=True)


def action_rows(seqs) -> list[str]:
    """Markdown rows: per track-age bin, the shares (%) of JAAD's five ego actions as
    annotated, and of frames whose ``velocity`` label (nearest speed-labelled frame of the
    clip) differs from the ``previous`` one (last speed label at or before the frame): the
    frames whose context reads a later frame's label."""
    from pystanfldcrf.features import EGO_ACTIONS

    rows = []
    for s in seqs:
        for t in range(s.start, s.stop):
            rows.append({"bin": int(ja.age_bin_index(t)),
                         "action": s.track_ego_actions[t],
                         "later": s.track_ego[t] != s.track_ego_previous[t]})
    df = pd.DataFrame(rows)
    lines = ["| frames | " + " | ".join(ja.AGE_BINS) + " | all |",
             "|" + "---|" * (len(ja.AGE_BINS) + 2)]
    groups = [(b, df[df["bin"] == b]) for b in range(len(ja.AGE_BINS))] + [("all", df)]
    for a in EGO_ACTIONS:
        lines.append(f"| `{a}` | " + " | ".join(
            f"{(g['action'] == a).mean() * 100:.0f}" if len(g) else "-" for _, g in groups)
            + " |")
    lines.append("| `velocity` label read from a later frame | " + " | ".join(
        f"{g['later'].mean() * 100:.0f}" if len(g) else "-" for _, g in groups) + " |")
    return lines


def within_bin_gaps(df: pd.DataFrame) -> list[str]:
    """Per track-age bin: `stopped` share (points) and depth (m) of the crossing frames
    minus those of the not-crossing frames (what the label adds once the age is known)."""
    out = []
    for b, sub in df.groupby("bin"):
        c, n = sub[sub["crossing"]], sub[~sub["crossing"]]
        if len(c) and len(n):
            out.append(f"{ja.AGE_BINS[int(b)]}: "
                       f"{(c['ego_vel_stopped'].mean() - n['ego_vel_stopped'].mean()) * 100:+.0f}"
                       f" points / {c['ego_dep'].mean() - n['ego_dep'].mean():+.1f} m")
    return out


def context_rows(df: pd.DataFrame, key: str, values) -> list[str]:
    """Markdown rows: per ``key`` value, mean ego depth (m) / share of ego "stopped" (%) per
    track-age bin, and the Spearman correlation of each with the track age."""
    lines = []
    for v in values:
        sub = df[df[key] == v]
        if sub.empty:
            continue
        g = sub.groupby("bin")
        dep, stop, n = g["ego_dep"].mean(), g["ego_vel_stopped"].mean() * 100.0, g.size()
        cells = [f"{dep[b]:.1f} / {stop[b]:.0f} ({n[b]})" if b in dep.index else "-"
                 for b in range(len(ja.AGE_BINS))]
        rho_d = sub["ego_dep"].rank().corr(sub["age"].rank())
        rho_s = sub["ego_vel_stopped"].rank().corr(sub["age"].rank())
        label = {True: "crossing frames", False: "not-crossing frames"}.get(v, v)
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {rho_d:+.2f} | {rho_s:+.2f} |")
    return lines


def context_drift(args, seqs, t_start) -> int:
    """``--context-drift``: the vehicle-context columns by track age (no fitting)."""
    prep_all = jp.prepare_sequences(args.jaad, "all", False, 0, track_start=args.track_start)
    header = ["| frames | " + " | ".join(ja.AGE_BINS) + " | rho depth-age | rho stopped-age |",
              "|" + "---|" * (len(ja.AGE_BINS) + 3)]
    lines = ["# JAAD vehicle context by track age (no fitting)", "",
             "Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             "--context-drift --out "
             f"{args.out}`. Machine: {machine_description()}.", "",
             "The vehicle-context columns (`veh`: `ego_dep`, the depth of the "
             "pedestrian's feet from the calibrated depth lines, m; and JAAD's ego-velocity "
             "label one-hot, for the two ways of giving JAAD's decelerating / accelerating "
             "frames a speed label) per 10-frame bin of track age (sampled frames since the "
             "track's first frame), over the frames of the sequences: mean depth (m) / share "
             "of frames whose ego label is `stopped` (%) (frames in parentheses), and the Spearman "
             "correlation of each with the track age. The motion features of the systems are "
             "flat in track age (drift_by_age.md); a context column that moves with the "
             "track age for every type, and is more often `stopped` on crossing frames, "
             "makes a filter that reads it answer later frames of every track with "
             "`crossing` more often.", ""]
    for title, sq in (("Paper draw (seed 0, the report's sequences)", seqs),
                      (f"Every eligible sequence ({len(prep_all.sequences)})",
                       prep_all.sequences)):
        lines += [f"## {title}", "",
                  "JAAD's ego actions as annotated (% of the frames per track-age bin), and "
                  "the frames whose `velocity` one-hot (the systems' encoding before round 4, "
                  "context_design.md) takes its label from a later frame of the clip:", "",
                  *action_rows(sq), ""]
        for encoding, what in CONTEXT_DRIFT_ENCODINGS.items():
            df = context_frames(sq, encoding)
            lines += [f"### Ego labels `{encoding}` ({what})", "", "Per sequence type:", "",
                      *header, *context_rows(df, "type", SEQUENCE_TYPES), "",
                      "Per training label (the label the systems learn for the frame):", "",
                      *header, *context_rows(df, "crossing", (True, False)), "",
                      *context_summary(df), ""]
    lines += [f"({(time.perf_counter() - t_start) / 60:.1f} min)", ""]
    publish(args.out, lines)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


#: the encodings --context-drift measures, and what they are
CONTEXT_DRIFT_ENCODINGS = {
    "velocity": "the nearest speed label of the clip, earlier or later: the systems' before "
                "round 4",
    "previous": "the clip's last speed label at or before the frame: the systems' since "
                "round 4"}


def context_summary(df: pd.DataFrame) -> list[str]:
    """One paragraph: `stopped` share and depth early and late in the tracks, and the
    crossing minus not-crossing gaps within each age bin."""
    early = df[df["bin"] <= 1]
    late = df[df["bin"] >= len(ja.AGE_BINS) - 1]
    return [f"In track ages 0-19, {early['ego_vel_stopped'].mean() * 100:.0f} % of the "
                  f"frames have the ego label `stopped` and the mean depth is "
                  f"{early['ego_dep'].mean():.1f} m; at 60+, "
                  f"{late['ego_vel_stopped'].mean() * 100:.0f} % and "
                  f"{late['ego_dep'].mean():.1f} m. `stopped` on crossing / not-crossing "
                  f"frames: {df.loc[df['crossing'], 'ego_vel_stopped'].mean() * 100:.0f} % / "
                  f"{df.loc[~df['crossing'], 'ego_vel_stopped'].mean() * 100:.0f} % over all "
                  "ages; within each age bin, crossing minus not-crossing frames: "
                  + ", ".join(within_bin_gaps(df)) + "."]


def _report(args, layers, states, wall, prep, drift, inner, outer, chosen, refs, shared
           ) -> list[str]:
    seqs = prep.sequences
    current = vname(MOTION_METHOD, MOTION_ORIENTATION, JAAD_TRANSITION_SIGMA2)
    paper = vname("paper", "signed", 1.0)
    lines = [
        "# JAAD diagnostics: motion features that describe the pedestrian", "",
        f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
        f"--setting {args.setting} "
        f"--jobs {args.jobs}` ({wall / 60:.1f} min). Machine: {machine_description()}.", "",
        (__doc__ or "").split("\n\n", 1)[1].strip(), "",
        f"Sequences: {len(seqs)} ({', '.join(f'{n} {t}' for t, n in prep.counts.items())}), "
        f"{sum(s.n_frames for s in seqs)} frames at 15 fps.", "",
        "## 1. Feature drift (standing pedestrians, no fitting)", "",
        "Median |mean a0| of standing frames per box-height bin (px), relative to the median "
        "over all standing frames (1.00 = no drift); rho = Spearman correlation of |a0| with "
        "the box height; crossing / standing = ratio of the crossing to the standing median "
        "(above 1: walking reads as more lateral motion than standing).", "",
        "| features | median (units) | " + " | ".join(f"h {h}" for h in _HEIGHT_LABELS)
        + " | rho (height) | crossing / standing |", "|" + "---|" * (len(_HEIGHT_LABELS) + 4)]
    for name, d in drift.items():
        unit = "body heights/frame" if name.startswith("scaled") else "px/frame"
        lines.append(f"| {name} | {d['ref']:.3g} {unit} | "
                     + " | ".join(f"{d['by_height'][h]:.2f}" for h in _HEIGHT_LABELS)
                     + f" | {d['rho_height']:+.2f} | {d['crossing_over_standing']:.2f} |")
    lines += ["", "Standing frames per height bin: " + ", ".join(
        f"{h}: {n}" for h, n in next(iter(drift.values()))["n_height"].items()) + ".", "",
        "The same, per bin of track age (sampled frames since the track's first frame):", "",
        "| features | " + " | ".join(ja.AGE_BINS) + " |", "|" + "---|" * (len(ja.AGE_BINS) + 1)]
    for name, d in drift.items():
        lines.append(f"| {name} | " + " | ".join(
            f"{d['by_age'][b]:.2f}" if b in d["by_age"] else "-" for b in ja.AGE_BINS) + " |")
    st = shared["types"]
    ratio_before = st["crossing"]["before"] / st["standing"]["before"]
    ratio_after = st["crossing"]["after"] / st["standing"]["after"]
    lines += ["", "### 1b. Camera motion shared with the other annotated pedestrians", "",
              f"{shared['share'] * 100:.0f} % of the sequence frames have at least one other "
              "annotated pedestrian box in both frames of a step. Per type: correlation of the "
              "target's lateral step (box centre, depth scale from the box height, px) with "
              "the median step of the others, and the median |step| / box height (body "
              "heights per frame) before and after subtracting the others' median:", "",
              "| type | correlation | median before | median after |", "|---|---|---|---|"]
    for typ, v in st.items():
        lines.append(f"| {typ} | {v['corr']:+.2f} | {v['before']:.4f} | {v['after']:.4f} |")
    lines += ["", f"Crossing / standing median: {ratio_before:.2f} before, {ratio_after:.2f} "
              "after. " + ("Subtracting the others' motion separates walking from standing "
                           "better." if ratio_after > ratio_before else
                           "Subtracting the others' motion does not help: for standing "
                           "pedestrians the others' motion is nearly uncorrelated with the "
                           "target's once the depth scale is removed, while for walking "
                           "ones it is largely the target's own group walking with it, so "
                           "the compensation removes pedestrian motion, not camera motion. "
                           "It is not used.")]
    lines += ["", f"## 2. Selection on the inner cross-validation (FLDCRF {layers}/{states}, "
              "mtn+veh)", "",
              "Mean over the 5 outer training parts of the pooled inner-validation balanced "
              "accuracy (%), per window and averaged over the six; age spread = max - min "
              f"accuracy over the track-age bins with >= {ja.AGE_MIN_FRAMES} frames (mean "
              "over the outer training parts). The highest mean balanced accuracy is chosen.",
              "", "| features | " + " | ".join(f"{w} s" for w in WINDOWS)
              + " | mean | age spread crossing | age spread standing |",
              "|" + "---|" * (len(WINDOWS) + 4)]
    for name, r in inner.items():
        mark = " **(chosen)**" if name == chosen else ""
        lines.append(f"| {name}{mark} | " + " | ".join(
            _f(r["balanced_windows"][w]) for w in WINDOWS) + f" | {_f(r['balanced'])} | "
            f"{_f(r['spread']['crossing'])} | {_f(r['spread']['standing'])} |")
    lines += ["", f"Chosen: **{chosen}**. The systems' default "
              "(`pystanfldcrf.experiments.jaad.features.MOTION_METHOD` / `MOTION_ORIENTATION`) "
              f"is **{current}**" + ("." if current == chosen else
                                    " - NOT the chosen one: update the default."), "",
              f"## 3. Outer test (FLDCRF {layers}/{states}, mtn+veh; for the report only)", "",
              "Accuracy (%) by track age, frames in parentheses:", "", *jt.AGE_HEADER]
    for name in (paper, chosen):
        lines += jt.age_rows(name, outer[name]["ages"])
    for name, s in refs[:2]:
        lines += jt.age_rows(f"*{name}*", s["ages"])
    head = ("| features | " + " | ".join(SEQUENCE_TYPES) + " | overall | balanced |")
    lines += ["", "Per-type window accuracies (%), 2-0 s:", "", head,
              "|" + "---|" * (len(SEQUENCE_TYPES) + 3)]
    rows_all = [(f"*{n}*", s) for n, s in refs] + list(outer.items())
    for w in ("2-0", "0-(-1)"):
        if w != "2-0":
            lines += ["", f"{w} s:", "", head, "|" + "---|" * (len(SEQUENCE_TYPES) + 3)]
        for name, s in rows_all:
            pt = s["per_type"]
            lines.append(f"| {name} | " + " | ".join(_f(pt.get(t, {}).get(w))
                                                      for t in SEQUENCE_TYPES)
                         + f" | {_f(s['overall'][w])} | {_f(s['balanced'][w])} |")
    lines += ["", "## Reading", "", *reading(drift, inner, outer, chosen, refs), ""]
    return lines


def reading(drift, inner, outer, chosen, refs) -> list[str]:
    paper = vname("paper", "signed", 1.0)
    dp, dc = drift[vname("paper", "signed")], drift[vname(*inner[chosen]["key"][:2])]
    sp = {t: ja.age_spread(outer[paper]["ages"].get(t, {})) for t in SEQUENCE_TYPES}
    sc = {t: ja.age_spread(outer[chosen]["ages"].get(t, {})) for t in SEQUENCE_TYPES}
    oracle = dict(refs)["training-label oracle"]["per_type"]
    return [
        f"- The paper's lateral displacement grows with the box height for standing "
        f"pedestrians (rho {dp['rho_height']:+.2f}; {dp['by_height']['>=300']:.2f} x the "
        f"median at >= 300 px against {dp['by_height']['<60']:.2f} x below 60 px) and reads "
        f"walking as only {dp['crossing_over_standing']:.2f} x the motion of standing: the "
        "vehicle's approach and turning leak into it, and pixels scale with distance. "
        f"{vname(*inner[chosen]['key'][:2])}: rho {dc['rho_height']:+.2f}, crossing / standing "
        f"{dc['crossing_over_standing']:.2f}.",
        f"- Chosen on the inner CV: {chosen} (mean balanced {inner[chosen]['balanced']:.1f} "
        f"% against {inner[paper]['balanced']:.1f} % for the paper's construction).",
        f"- Outer test, age spread (points, bins >= {ja.AGE_MIN_FRAMES} frames) paper -> "
        f"chosen: " + "; ".join(f"{t} {_f(sp[t])} -> {_f(sc[t])}" for t in SEQUENCE_TYPES)
        + ".",
        f"- Even a perfect fit of the training labels scores "
        f"{_f(oracle['stopping']['2-0'])} % on stopping and {_f(oracle['starting']['2-0'])} % "
        "on starting in 2-0 s: with pred_ahead = 1.33 s the frames from 2 s to 1.33 s before "
        "the event carry the other class.",
    ]


#: --context: the ego-label encodings and whether ego_dep is kept; "velocity" is measured
#: for reference but not eligible (its imputation reads later frames' labels)
CONTEXT_ENCODINGS = ("velocity", "actions", "previous")
CONTEXT_ONLINE = ("actions", "previous")
CONTEXT_DEPTH = (True, False)


def context_columns(tab: pd.DataFrame, depth: bool) -> list[str]:
    """The mtn+veh columns of a table (the systems' motion columns of the round's time, no
    box shape), without ego_dep when not ``depth``."""
    cols = system_columns("mtn+veh", tab.columns, box_shape=())
    return cols if depth else [c for c in cols if c != "ego_dep"]


def _choice_depth_text(key) -> str:
    """Table cells of a (choice, ego depth kept) variant key."""
    choice, depth = key
    return f"{choice} | {'ego_dep' if depth else 'none'}"


def design_round(jobs: int, seqs, plan, layers, states, starts, variants) -> dict:
    """Score each variant (key -> (tables by sequence id, columns: table -> the columns it
    uses)) on the inner CV: FLDCRF fitted with the systems' training design on every inner
    training part, filtered on the inner validation parts; :func:`inner_summary` per key."""
    inner_parts = [(tr, va) for fold in plan for tr, va in fold.inner]
    results = {}
    for key, (tables, columns) in variants.items():
        X, H = [], []
        for s in seqs:
            x = tables[s.id][columns(tables[s.id])].to_numpy(float)
            X.append(x[s.start:s.stop])
            H.append(x[:s.start])
        t0 = time.perf_counter()
        preds = predict_parts(seqs, X, inner_parts, layers, states, jobs,
                              JAAD_TRANSITION_SIGMA2, JAAD_SEQUENCE_WEIGHTS,
                              H if jp.FILTER_FROM == "track" else None)
        results[key] = inner_summary(seqs, plan, preds, starts)
        print(f"{' | '.join(map(str, key))}: inner balanced {results[key]['balanced']:.1f}, "
              f"spread {results[key]['spread']} ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)
    return results


def design_tables(results: dict, chosen, eligible, text, heads: str) -> list[str]:
    """The round's two tables: inner balanced accuracy per window and spreads, then the
    accuracy per track-age bin; ``text(key)`` gives a row's first cells (``heads``)."""
    n = heads.count("|") + 1
    lines = [f"| {heads} | " + " | ".join(WINDOWS)
             + " | mean | age spread crossing | age spread standing |",
             "|" + "---|" * (len(WINDOWS) + n + 3)]
    for key, r in results.items():
        mark = " **(chosen)**" if key == chosen else (
            " (reference, not eligible)" if key not in eligible else "")
        lines.append(f"| {text(key)}{mark} | " + " | ".join(
            f"{r['balanced_windows'][w]:.1f}" for w in WINDOWS) + f" | {r['balanced']:.1f} | "
            f"{r['spread']['crossing']:.1f} | {r['spread']['standing']:.1f} |")
    lines += ["", "Inner-validation accuracy (%) per 10-frame bin of track age (mean over the "
              "outer training parts; all bins):", "",
              f"| {heads} | type | " + " | ".join(ja.AGE_BINS) + " |",
              "|" + "---|" * (len(ja.AGE_BINS) + n + 1)]
    for key, r in results.items():
        for typ, bins in r["ages"].items():
            lines.append(f"| {text(key)} | {typ} | " + " | ".join(
                f"{bins[b]:.0f}" if b in bins else "-" for b in ja.AGE_BINS) + " |")
    return lines


def finish_round(args, lines: list[str], results: dict, chosen, eligible, heads: str,
                 wall: float) -> int:
    """Append a (choice, depth) round's tables and choice to ``lines``; write the report."""
    lines = lines + design_tables(results, chosen, eligible, _choice_depth_text, heads)
    lines += ["", f"Chosen: **{_choice_depth_text(chosen).replace(' | ', ', ')}** (larger "
              f"spread {max(results[chosen]['spread'].values()):.1f}, balanced "
              f"{results[chosen]['balanced']:.1f} %).", ""]
    return publish_choice(args.out, lines, chosen, wall)


def _design_setup(args, layers, states) -> str:
    return (f"FLDCRF {layers}/{states}, mtn+veh, the paper draw (seed {jp.DESIGN_SEED}) and "
            "folds of `pystanfldcrf reproduce jaad`"
            + (" with tracks from their first annotated frame (rule 1 as it was then)"
               if args.track_start == "annotated" else "")
            + "; balanced accuracy and spreads as in training_design.md (inner validation "
            "parts of the 5 outer training parts; outer test parts not used).")


def _rule_text() -> str:
    return (f"the training-design rule (training_design.md: at least {TRAINING_FLOOR:g} % "
            "mean inner balanced accuracy, then the smallest larger-of-the-two age spreads, "
            f"crossing and standing, variants within {TRAINING_TIE:g} point tied, the tie "
            "to the higher balanced accuracy)")


def context_design(args, seqs, plan, layers, states, starts, t_start) -> int:
    """``--context``: the ego-label encoding x ego depth on the inner CV, the rest of the
    design as the systems' (round 4; module doc of context_design.md)."""
    tables = {encoding: {s.id: track_table(s, ego_encoding=encoding, gap_fill="interpolate")
                         for s in seqs} for encoding in CONTEXT_ENCODINGS}
    results, eligible, chosen, wall = _depth_round(args, seqs, plan, layers, states, starts,
                                                   tables, CONTEXT_ONLINE, t_start)
    lines = ["# JAAD: the vehicle-context columns (inner-CV selection, round 4)", "",
             f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             f"--context --setting "
             f"{args.setting} --jobs {args.jobs} --out {args.out}` ({wall / 60:.1f} min). "
             f"Machine: {machine_description()}.", "",
             "Why this round: JAAD's vehicle annotation gives most frames of the tracks an "
             "acceleration label (`decelerating`, `accelerating`), and the `velocity` "
             "encoding (the three speeds of the paper's ego velocity) imputes those from "
             "the clip's nearest speed-labelled frame - often a later one, so the context "
             "of frame t reads where the car will be, and moves with the track's age "
             "(context_by_age.md). Two online-valid encodings: `actions` one-hots JAAD's "
             "five actions as annotated; `previous` keeps the three speeds, imputed from the "
             "clip's last speed label at or before the frame (it was added after the "
             "`velocity` and `actions` rows had been seen, inner CV only, said as it "
             "happened). Variants: encoding x with / without `ego_dep`; the "
             f"rest is the systems' design of that round (motion {MOTION_METHOD}/"
             f"{MOTION_ORIENTATION}{' + lateral speeds' if LATERAL_SPEEDS else ''}, gaps "
             f"interpolated, filter from the {jp.FILTER_FROM}, sequence weights "
             f"{JAAD_SEQUENCE_WEIGHTS}, transition prior {JAAD_TRANSITION_SIGMA2:g}). Rule, "
             f"fixed before the run: {_rule_text()} over the online-valid variants only; the "
             "`velocity` rows are the design before this round, for reference, and cannot "
             "be chosen.", "", _design_setup(args, layers, states), ""]
    return finish_round(args, lines, results, chosen, eligible, "ego labels | depth", wall)


def _depth_round(args, seqs, plan, layers, states, starts, tables: dict, online, t_start):
    """A round over (key, with / without ego depth): ``tables`` maps each key to its
    feature tables by sequence id; chosen among the keys in ``online``. Returns (results,
    eligible, chosen, wall seconds)."""
    variants = {}
    for key, by_id in tables.items():
        variants.update({(key, depth): (by_id, partial(context_columns, depth=depth))
                         for depth in CONTEXT_DEPTH})
    results = design_round(args.jobs, seqs, plan, layers, states, starts, variants)
    eligible = [k for k in results if k[0] in online]
    chosen = choose_training({k: results[k] for k in eligible})
    return results, eligible, chosen, time.perf_counter() - t_start


def gaps_design(args, seqs, plan, layers, states, starts, t_start) -> int:
    """``--gaps``: how fully occluded / missing frames are filled x ego depth on the inner
    CV (round 5; the ego labels as the systems read them)."""
    tables = {fill: {s.id: track_table(s, gap_fill=fill) for s in seqs} for fill in GAP_FILLS}
    results, eligible, chosen, wall = _depth_round(args, seqs, plan, layers, states, starts,
                                                   tables, ONLINE_GAP_FILLS, t_start)
    unobserved = sum(int((~s.track_observed[s.start:s.stop]).sum()) for s in seqs)
    frames = sum(s.n_frames for s in seqs)
    by_type = {t: sum(int((~s.track_observed[s.start:s.stop]).sum()) for s in seqs
                      if s.type == t) for t in SEQUENCE_TYPES}
    typ_frames = {t: sum(s.n_frames for s in seqs if s.type == t) for t in SEQUENCE_TYPES}
    lines = ["# JAAD: the boxes of occluded frames (inner-CV selection, round 5)", "",
             f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.diagnostics "
             f"--gaps --setting "
             f"{args.setting} --jobs {args.jobs} --out {args.out}` ({wall / 60:.1f} min). "
             f"Machine: {machine_description()}.", "",
             f"Why this round: {unobserved} of the draw's {frames} sequence frames "
             f"({100 * unobserved / frames:.1f} %) are unobserved (JAAD occlusion `full`, or "
             "no box inside the track); per type " + ", ".join(
                 f"{t} {100 * by_type[t] / max(typ_frames[t], 1):.1f} %"
                 for t in SEQUENCE_TYPES) + ". The design until this round filled them by "
             "linear interpolation between the filtered boxes around the gap "
             "(`gap_fill=\"interpolate\"`), which reads the frame where the pedestrian "
             "reappears: the motion and depth columns of a gap frame then say where the "
             "pedestrian will be, which an online system cannot know. Two online fills "
             "(`pystanfldcrf.features.smooth_track`): `predict`, the Kalman filter's own "
             "constant-velocity prediction for at most 15 frames (1 s) into the gap, then "
             "held; `hold`, the last filtered box. Variants: fill x with / without `ego_dep`;"
             f" the rest is the systems' design (motion {MOTION_METHOD}/{MOTION_ORIENTATION}"
             f"{' + lateral speeds' if LATERAL_SPEEDS else ''}, ego labels "
             f"`{jp.EGO_ENCODING}`, filter from the {jp.FILTER_FROM}, sequence weights "
             f"{JAAD_SEQUENCE_WEIGHTS}, transition prior {JAAD_TRANSITION_SIGMA2:g}). Rule, "
             f"fixed before the run: {_rule_text()} over the online fills only; the "
             "`interpolate` rows are the design before this round (round 4's chosen row and "
             "its no-depth twin), for reference, and cannot be chosen.", "",
             _design_setup(args, layers, states), ""]
    return finish_round(args, lines, results, chosen, eligible, "gap fill | depth", wall)


if __name__ == "__main__":
    raise SystemExit(main())
