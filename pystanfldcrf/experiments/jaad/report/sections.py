"""The sections of the JAAD report's README.md, in the order :func:`markdown` joins them.

Every section is a function returning its lines, heading first and the blank line that
separates it from the next section last, so the README is their concatenation.
"""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation.labels import SEQUENCE_TYPES
from pystanfldcrf.evaluation.metrics import WINDOWS, balanced_accuracy, lead_time
from pystanfldcrf.evaluation.results import system_name

from .. import features as jf
from .. import rules
from ..protocol import (
    DESIGN_SEED,
    JAAD_SEQUENCE_WEIGHTS,
    JAAD_TRANSITION_SIGMA2,
    QUICK_PROTOCOL,
    PreparedSequences,
)
from .analysis import (
    AGE_BINS,
    AGE_MIN_FRAMES,
    EGO_ACTION_LABELS,
    EGO_LABELS,
    age_spread_interval,
    direction_counts,
    ego_distribution,
    lean_and_balance,
    track_age_accuracy,
    value_spread,
)
from .paper import paper_row
from .replication import replication_section
from .rows import (
    AGE_HEADER,
    age_rows,
    comparison_rows,
    diff,
    goal_status,
    named_rows,
    pct,
    runtime_rows,
    window_rows,
)


def markdown(prep: PreparedSequences, protocol: dict, systems: dict, seq_figs: list,
             failed: dict, wall_seconds: float, references: dict, scored: dict,
             replication: dict | None = None, design_ids: list[str] | None = None) -> str:
    """The README.md text: every section below, in order (``replication``: the contents of
    replication.json, see :mod:`.replication`; ``design_ids``: the draw the design was
    chosen on, when the rules have changed it since, ``protocol.design_draw_ids``)."""
    notice = replication_section(replication, int(protocol["seed"]),
                                 [x.id for x in prep.sequences], DESIGN_SEED, design_ids)
    lines = (title(prep, protocol, systems, wall_seconds, references) + notice
             + sequence_counts(prep)
             + sequence_rules() + named_sequences_text(prep, scored) + ego_labels(prep)
             + motion_features(prep) + protocol_text(protocol)
             + window_groups(systems, references) + overall(systems, references)
             + goal(systems, references) + track_age(prep, scored) + stopping_lead(systems)
             + differences(scored) + per_type(systems) + curves_text(seq_figs, failed)
             + settings_and_times(systems) + runtime(systems))
    return "\n".join(lines)


def mean_inner_mt(entry: dict) -> float | None:
    """Mean over the outer folds of the selected setting's inner-validation mt (the
    figure the paper reports as its mean validation mt)."""
    vals = [f["inner_mt"][f["selected_key"]][f["variant"]] for f in entry.get("folds", [])
            if f.get("selected_key") in f.get("inner_mt", {})]
    return float(np.mean(vals)) if vals else None


#: the paper's mean inner-validation mt of FLDCRF on JAAD (docs/paper-results.md)
PAPER_INNER_MT = {"FLDCRF-mtn+veh": 1.3640}
GLANCE_SYSTEMS = ("FLDCRF-mtn+veh", "LSTM-mtn+veh", "FLDCRF-mtn", "LSTM-mtn")


def at_a_glance(systems: dict, references: dict) -> list[str]:
    """The headline table beside the paper's figures, one figure, what it shows."""
    cols = [("stand_start", "2-0"), ("cross_stop", "2-0"), ("overall", "1-0"),
            ("overall", "0.5-0")]
    lines = ["## At a glance", "",
             "Outer-test accuracy (%) of the paper's final JAAD systems beside the paper's "
             "published figures ([docs/paper-results.md](../../docs/paper-results.md)); "
             "mt = mean inner-validation mt of the selected settings.", "",
             "| system | standing & starting 2-0 s | crossing & stopping 2-0 s | all 1-0 s "
             "| all 0.5-0 s | mt |", "|---|---|---|---|---|---|"]
    for name in [n for n in GLANCE_SYSTEMS if n in systems]:
        e = systems[name]
        mt = mean_inner_mt(e)
        lines.append(f"| {name} | " + " | ".join(pct(e["windows"][g].get(w)) for g, w in cols)
                     + f" | {'-' if mt is None else f'{mt:.3f}'} |")
        paper = {g: paper_row(name, g) or {} for g in ("stand_start", "cross_stop", "overall")}
        if any(paper.values()):
            pm = PAPER_INNER_MT.get(name)
            lines.append(f"| {name} (paper) | " + " | ".join(
                pct(paper[g].get(w)) for g, w in cols)
                + f" | {'n/a' if pm is None else f'{pm:.3f}'} |")
    for name, r in references.items():
        lines.append(f"| *{name}* | " + " | ".join(pct(r["windows"][g].get(w))
                                                 for g, w in cols) + " | |")
    lines += ["", "![accuracy vs time](accuracy_vs_time.png)", ""]
    fl, ls = systems.get("FLDCRF-mtn+veh"), systems.get("LSTM-mtn+veh")
    said = []
    pf = paper_row("FLDCRF-mtn+veh", "overall") or {}
    if fl and pf.get("1-0") is not None:
        v = fl["windows"]["overall"]["1-0"]
        said.append(f"FLDCRF-(mtn+veh) is {abs(v - pf['1-0']):.1f} points "
                    f"{'below' if v < pf['1-0'] else 'above'} the paper on all frames 1-0 s "
                    f"before the event ({v:.1f} against {pf['1-0']:g} %).")
    if fl and ls:
        a, b = fl["windows"]["overall"]["1-0"], ls["windows"]["overall"]["1-0"]
        pl = paper_row("LSTM-mtn+veh", "overall") or {}
        ahead = ("" if pf.get("1-0") is None or pl.get("1-0") is None else
                 f" (the paper has FLDCRF {pf['1-0'] - pl['1-0']:g} points ahead)")
        said.append(f"The LSTM-(mtn+veh) is {abs(b - a):.1f} points "
                    f"{'above' if b > a else 'below'} it in that window{ahead}.")
    if fl:
        bal = balanced_accuracy(fl["windows_per_type"], "2-0")
        said.append(f"Its balanced accuracy 2-0 s before the event is {bal:.1f} % (a "
                    "constant predictor's is 50 %).")
    always = references.get("always crossing")
    if always and systems:
        best = max(systems.values(), key=lambda e: e["mt"]["mt"])
        if always["mt"]["mt"] > best["mt"]["mt"]:
            said.append(f"On the outer test, always predicting crossing has a higher mt "
                        f"({always['mt']['mt']:.3f}) than every system (best "
                        f"{best['mt']['mt']:.3f}): on these sequences the paper's metric "
                        "rewards the majority class of its window.")
    said.append("The design was chosen by the inner-CV mt, as the paper chooses "
                "([studies/design_by_mt.md](studies/design_by_mt.md)); what still differs "
                "from the paper and why: [NOTES.md](NOTES.md); every study: "
                "[studies/](studies/README.md).")
    return lines + [" ".join(said), ""]


def title(prep, protocol: dict, systems: dict, wall_seconds: float,
          references: dict | None = None) -> list[str]:
    """Title, At a glance, quick-run warning, command, machine, systems, the paper's rows."""
    q = prep.quick
    lines = [f"# JAAD reproduction{' (QUICK run: reduced grid, folds and sequences)' if q else ''}",
             "", *at_a_glance(systems, references or {})]
    if q:
        lines += ["**This is the --quick CI configuration, not the paper's protocol.** "
                  "The full protocol is `pystanfldcrf reproduce jaad --jobs 2` "
                  "(5 outer x 4 inner folds, 9 FLDCRF settings).", ""]
    return lines + [
        f"Generated by `{protocol['command']}` on {protocol['date_utc']} UTC.",
        f"Machine: {protocol['machine']}. Wall time of this command: "
        f"{wall_seconds / 60:.1f} min (jobs={protocol['jobs']}); sum of the systems' own run "
        f"times: {sum(e['wall_seconds'] for e in systems.values()) / 60:.1f} min (systems "
        "reused with --resume keep the date and command of their run, listed under "
        "'Selected settings and times').", "",
        "Systems are built from JAAD's annotated boxes, ego-vehicle actions and traffic "
        "annotations only (no video). Feature sets: mtn (27 motion features"
        + (" + 9 lateral speeds" if jf.LATERAL_SPEEDS else "")
        + (f" + box shape {', '.join(jf.BOX_SHAPE)}" if jf.BOX_SHAPE else "") + "), mtn+veh "
        + ("(+ ego depth and ego velocity" if jf.EGO_DEPTH else "(+ ego velocity")
        + ", the paper's final JAAD system), mtn+veh+sta (beyond "
        "the paper: + static traffic context). Systems in this report: "
        + ", ".join(systems) + ".", "",
        *pending(protocol, systems),
        "The paper's published JAAD figures ([docs/paper-results.md]"
        "(../../docs/paper-results.md)) are the "
        "`(paper)` rows of every table, with our distance from them (ours - paper, "
        "percentage points) per window; they are shown, never tuned to. The paper's "
        "FLDCRF-(mtn+spa) and LSTM-(mtn+spa) need the road mask of JAAD's videos, which are "
        "not available here (annotations only), so mtn+spa on JAAD stays out; its paper "
        "rows are listed for completeness.", ""]


def pending(protocol: dict, systems: dict) -> list[str]:
    """The partial-report notice when planned systems have not been run yet."""
    planned = [system_name(m, fs) for m, sets in protocol["feature_sets"].items()
               for fs in sets]
    missing = [n for n in planned if n not in systems]
    if not missing:
        return []
    return [f"**Partial report: {', '.join(missing)} not run yet** (the report is rewritten "
            "after each system).", ""]


def sequence_counts(prep) -> list[str]:
    """Sequences per type (candidates, eligible, used, the paper's) and the frame total."""
    lines = [
        "## Sequences", "",
        f"Data: `{prep.root}`. {prep.n_tracks} behaviour tracks. Selection: "
        f"`--sequences {prep.mode}`" + (" then at most "
        f"{QUICK_PROTOCOL['per_type']} per type (quick)" if prep.quick else "") + ".", "",
        "| type | candidates | eligible | used | paper | frames used | median length "
        "(frames) | shortest history before the event (s) |", "|---|---|---|---|---|---|---|---|"]
    for t in SEQUENCE_TYPES:
        used = [x for x in prep.sequences if x.type == t]
        n = [x.n_frames for x in used]
        hist = min((x.event for x in used), default=0) / rules.TARGET_FPS
        lines.append(f"| {t} | {prep.candidates[t]} | {prep.eligible[t]} | {prep.counts[t]} | "
                     f"{rules.PAPER_COUNTS[t]} | {sum(n)} | "
                     f"{int(np.median(n)) if n else 0} | {hist:.1f} |")
    total = sum(x.n_frames for x in prep.sequences)
    return lines + [
        "", f"**{total} frames** (instances) in {len(prep.sequences)} sequences at 15 "
        f"fps, {total / max(len(prep.sequences), 1):.0f} per sequence; the paper's table "
        "counts 19,650 for its 120 JAAD sequences (164 per sequence). Our sequences are "
        "as long as the annotated track allows around the event (rule below); the "
        "paper's are longer on average, which the JAAD 2.0 tracks do not allow: JAAD "
        "1.0 annotated longer stretches, or the paper counted frames differently (its "
        "text does not say).", ""]


def sequence_rules() -> list[str]:
    """The selection rules in brief (:mod:`..rules` documents them in full)."""
    return [
        "Rules (from `pystanfldcrf/experiments/jaad/rules.py`, where each is documented in "
        "full):", "",
        "- behaviour pedestrians only; "
        + ("a track starts at its first observed frame (box not fully occluded) and ends "
           "at its last annotated one; " if rules.TRACK_START == "observed" else "")
        + "gaps and fully occluded frames are unobserved "
        f"(their boxes filled by the feature code: `GAP_FILL = \"{jf.GAP_FILL}\"`, below);",
        f"- flicker smoothing: tag runs shorter than {rules.MIN_RUN_S} s are absorbed "
        "into the preceding run;",
        "- types by the lateral motion states (JAAD's `action` walking / standing runs) "
        "and the `cross` tags: crossing: walking run with a not-crossing -> crossing "
        "onset (event = onset); stopping: walking run then standing run, not-crossing "
        "throughout (event = first standing frame); starting: not-crossing standing run "
        "then a walking run that crosses (event = first walking frame); standing: a "
        "single standing run, not-crossing throughout (event = critical point). A stop "
        "followed by a start is a stopping *and* a starting sequence;",
        f"- critical point: first frame whose time to reach (depth from box height, "
        f"1.7 m person, / nominal ego speed {rules.EGO_SPEED_MPS}) is at most "
        f"{rules.CRITICAL_TTR_S} s, else the frame of smallest depth;",
        "- 15 fps (every 2nd frame, every 4th of the 59.94 fps clips, in phase with "
        "the event). A sequence is its whole segment (the runs that define its type; "
        "the whole track for standing) except the track's first "
        f"{rules.MIN_HISTORY} sampled frames, so that every frame has the full "
        f"{rules.FEATURE_WINDOW}-frame motion window (features are computed on the "
        "whole track, then cut). That is the only minimum: no fixed history before or "
        "future after the event, and a window accuracy pools the frames each sequence "
        "has in the window;",
        f"- training labels with pred_ahead = {rules.PRED_AHEAD} frames (1.33 s); "
        "evaluation label = the type's appropriate class (crossing/starting -> "
        "crossing, stopping/standing -> not-crossing);",
        "- `paper` draw: the five sequences the paper names, then a seeded "
        "(numpy default_rng(seed)) draw of the rest of the paper's counts per type.", ""]


def named_sequences_text(prep, scored: dict) -> list[str]:
    """The paper's named (failed) sequences and how each system does on them."""
    return [
        "### The sequences the paper names", "",
        "The paper's failed cases, by its JAAD 1.0 ids (mapped to JAAD 2.0 tracks in "
        "[docs/paper-results.md](../../docs/paper-results.md)); history / future = seconds "
        "of the "
        "sequence before / after the event (the track has at least "
        f"{rules.MIN_HISTORY / rules.TARGET_FPS:.1f} s more before the sequence's first "
        "frame, used by the motion window"
        + (" and filtered through by the online predictors" if jf.FILTER_FROM == "track"
           else "") + "); ours = outer-test accuracy of that "
        "sequence in the window (filtered probabilities).", "",
        *named_rows(prep, scored), ""]


def ego_labels(prep) -> list[str]:
    """Share of the ego-velocity labels and the motion directions, per type."""
    lines = ["### Ego-vehicle labels and motion direction per type", "",
             "Share of the frames (%) with each JAAD ego-vehicle action as annotated, then "
             f"with each speed label as the systems see it (`{jf.EGO_ENCODING}`: "
             + {"previous": "decelerating / accelerating take the clip's last stopped / "
                            "moving_slow / moving_fast label at or before the frame, None "
                            "before the clip's first",
                "velocity": "decelerating / accelerating take the clip's nearest stopped / "
                            "moving_slow / moving_fast label, which may be a later frame",
                "actions": "the actions themselves"}.get(jf.EGO_ENCODING, jf.EGO_ENCODING)
             + "; [context_design.md](studies/context_design.md)), and the sequences per "
             "JAAD `motion_direction`:", "",
             "| type | " + " | ".join(f"{k} (annotated)" for k in EGO_ACTION_LABELS) + " | "
             + " | ".join(EGO_LABELS) + " | motion_direction |",
             "|" + "---|" * (len(EGO_ACTION_LABELS) + len(EGO_LABELS) + 2)]
    actions = ego_distribution(prep.sequences, "actions")
    ego = ego_distribution(prep.sequences)
    dirs = direction_counts(prep.sequences)
    for t in SEQUENCE_TYPES:
        a, d = actions.get(t, {}), ego.get(t, {})
        lines.append(f"| {t} | "
                     + " | ".join(f"{a.get(k, 0.0):.0f}" for k in EGO_ACTION_LABELS) + " | "
                     + " | ".join(f"{d.get(k, 0.0):.0f}" for k in EGO_LABELS)
                     + " | " + ", ".join(f"{k} {v}" for k, v in sorted(dirs.get(t, {}).items()))
                     + " |")
    return lines + [""]


def motion_features(prep) -> list[str]:
    """The systems' motion features, FLDCRF prior and sequence weights, and why."""
    frames = sum(s.n_frames for s in prep.sequences)
    hidden = sum(int((~s.track_observed[s.start:s.stop]).sum()) for s in prep.sequences)
    return [
        "## Motion features", "",
        f"The JAAD systems use motion features `method=\"{jf.MOTION_METHOD}\", "
        f"orientation=\"{jf.MOTION_ORIENTATION}\"` of `pystanfldcrf.features` ("
        + {"scaled": "lateral displacement with the depth scale from the box's own height "
                     "change, in body heights",
           "paper": "the paper's appendix-B construction: lateral pixel displacement of 9 "
                    "box points, degree-2 fit over 10 frames",
           "pinhole": "lateral displacement through the approximate pinhole camera"
           }.get(jf.MOTION_METHOD, f"lateral displacement `{jf.MOTION_METHOD}`")
        + (", oriented along the pedestrian's current heading"
           if jf.MOTION_ORIENTATION == "heading" else ", signed") + ") and FLDCRF "
        f"with prior variance {JAAD_TRANSITION_SIGMA2:g} on the transition weights "
        "(1.0 on the others). This design, and every choice below, was chosen by the "
        "paper's criterion, the mean inner-validation mt, among the variants the "
        "selection studies measured (outer test parts not used): "
        "[studies/design_by_mt.md](studies/design_by_mt.md).",
        "",
        *([("Lateral speeds (beyond the paper): every system with mtn also gets the 9 "
             "|a0| (`mtn_speed_*`, feature group `spd`): a linear potential on the signed "
             "a0 reads walking left and walking right as opposite evidence, on |a0| both "
             "read as walking."), ""] if jf.LATERAL_SPEEDS else []),
        *([("Box shape (beyond the paper): every system with mtn also gets "
            + ", ".join(f"`{c}`" for c in jf.BOX_SHAPE) + " (feature group `shp`, "
            "`pystanfldcrf.features.box_shape`): the mean frame-to-frame change of the "
            "observed box's aspect ratio over the last 10 frames. A walking pedestrian's "
            "legs open and close, so its box changes shape even where it barely moves "
            "sideways in the image (far away, or early in its track); the evidence: "
            "[shape_pooled.md](studies/shape_pooled.md)."), ""] if jf.BOX_SHAPE else []),
        *([("Online from the track's start: every system (FLDCRF and LSTM) filters from "
             "the track's first sampled frame. The frames before a sequence are its "
             "history (`CVData.history`): filtered through, neither scored nor trained "
             "on, so a scored frame gets P(y_t | x_1..t) with x_1 the track's first frame, "
             "as an online system that has followed the pedestrian since it appeared, not "
             "a cold start at the sequence's first frame."), ""]
          if jf.FILTER_FROM == "track" else []),
        ("FLDCRF training sequences weighted `frames`: the paper's likelihood, in which "
         "every frame counts once." if JAAD_SEQUENCE_WEIGHTS == "frames" else
         f"FLDCRF training sequences weighted `{JAAD_SEQUENCE_WEIGHTS}` (beyond the paper's "
         "likelihood, in which every frame counts once; the LSTM takes one Adam step per "
         "sequence on that sequence's mean frame loss, so its updates already weigh every "
         "sequence the same): "
         + {"patterns": "every group of sequences with the same first and last label (the "
                        "four types) weighs the same in total, each sequence equally within "
                        "its group",
            "sequences": "every sequence weighs the same in total (sequence n's frames weigh "
                         "mean(T) / T_n each), so long crossing segments do not outweigh "
                         "short standing ones"}.get(JAAD_SEQUENCE_WEIGHTS,
                                                    "see `FLDCRFFamily`") + "."),
        "",
        *([("Vehicle context read online: JAAD labels most frames of the tracks "
            "`decelerating` or `accelerating`, and the paper's ego velocity is one of "
            "stopped / moving_slow / moving_fast. The systems give such a frame the clip's "
            "last speed label at or before it (`EGO_ENCODING = \"previous\"`); the design "
            "before took the nearest one, which for 10 % of the frames (25-28 % at track "
            "ages 40-59) was a later frame's: the context read where the car would be. "
            "The vehicle context by track age: "
            "[context_by_age.md](studies/context_by_age.md)."), ""]
          if jf.EGO_ENCODING == "previous" else []),
        *([("Occluded frames read online: JAAD marks a pedestrian fully occluded (or gives "
            f"no box) in {100 * hidden / max(frames, 1):.1f} % of this draw's sequence frames. "
            "The systems give such a "
            "frame the Kalman filter's own constant-velocity prediction, for at most 1 s "
            "into the gap, then that box held (`GAP_FILL = \"predict\"`); the design "
            "before interpolated between the boxes around the gap, which reads the frame "
            "where the pedestrian reappears: the motion and depth columns of a gap frame "
            "said where the pedestrian would be."), ""]
          if jf.GAP_FILL == "predict" else []),
        *([(f"Tracks start at the first sighting: {prep.late_tracks} of the {prep.n_tracks} "
            "behaviour tracks begin with annotated frames marked fully occluded. "
            "The rule before started a track at its first annotated frame, and the boxes "
            "of those frames repeated the first observed one, a later frame's (motion "
            "windows reaching into them read a pedestrian standing still); now the track, "
            "its track age and its first feature window start at the first observed frame "
            "(`jaad.rules.TRACK_START = \"observed\"`). A rule of what is online, not a "
            "choice among alternatives: no selection was run for it."), ""]
          if rules.TRACK_START == "observed" and prep.late_tracks else []),
        ]


def protocol_text(protocol: dict) -> list[str]:
    """The nested cross-validation, the windows and how to read the tables."""
    return [
        "## Protocol", "",
        *(["**Selection by the balanced score (per-type mean accuracy over the mt "
           "frames; beyond the paper), not by mt.** Everything else as below.", ""]
          if protocol.get("selection", "mt") != "mt" else []),
        f"Nested cross-validation, {protocol['n_outer']} outer x {protocol['n_inner']} "
        "inner folds, grouped by video (no video in both training and test) and "
        "stratified by sequence type. Settings (layers/states) are chosen per outer "
        "fold by mt (eq. 9: accuracy + mean appropriate-class probability - mean "
        "per-type std, over the frames from 1.33 s before to 1 s after the event) on "
        "the pooled inner-validation predictions, refitted on the outer training part "
        "and scored on the outer test part; every sequence is predicted once, with "
        f"the filtered (online) probabilities. Camera: {protocol['camera']}.", "",
        "Window `a-b` = frames from a s to b s before the event, both ends included "
        "(e.g. `0-(-1)` = the event frame and the 15 frames after it); window "
        "accuracy = correct frames / frames, pooled over the sequences of the group.",
        "",
        "How to read the tables: each window table pools two types whose "
        "appropriate classes differ, and the pooled accuracies reward the majority "
        "class. The *reference* rows are constant predictors on the same sequences "
        "(always crossing / always not-crossing): a system is informative only where "
        "it beats both. *Balanced* (Overall table) is the mean of the four per-type "
        "accuracies, on which both constant predictors score 50 %.",
        ""]


def window_groups(systems: dict, references: dict) -> list[str]:
    """The paper's two window tables, with its rows and the constant predictors."""
    return (["## Standing & starting", ""] + window_rows(systems, "stand_start", references)
            + ["", "## Crossing & stopping", ""]
            + window_rows(systems, "cross_stop", references) + [""])


def overall(systems: dict, references: dict) -> list[str]:
    """All frames, every window pooled over the four types, balanced accuracy and mt."""
    lines = ["## Overall", "",
             "| system | all frames | " + " | ".join(f"{w} s" for w in WINDOWS)
             + " | balanced 2-0 s | balanced 0-(-1) s | mt (outer test) |",
             "|" + "---|" * (len(WINDOWS) + 5)]
    for name, e in list(systems.items()) + [(f"*{n} (reference)*", r)
                                            for n, r in references.items()]:
        w = e["windows"]["overall"]
        lines.append(f"| {name} | {pct(e['frame_accuracy'])} | "
                     + " | ".join(pct(w.get(k)) for k in WINDOWS)
                     + f" | {pct(balanced_accuracy(e['windows_per_type'], '2-0'))} | "
                     f"{pct(balanced_accuracy(e['windows_per_type'], '0-(-1)'))} | "
                     f"{e['mt']['mt']:.3f} |")
        paper = paper_row(name, "overall")
        if paper:
            lines.append(f"| {name} (paper, text) | n/a | " + " | ".join(
                pct(paper.get(k)) for k in WINDOWS) + " | n/a | n/a | n/a |")
            lines.append(f"| *{name}: ours - paper (points)* | | " + " | ".join(
                diff(w.get(k), paper.get(k)) for k in WINDOWS) + " | | | |")
    return lines + [""]


def goal(systems: dict, references: dict) -> list[str]:
    """The issue's goal for FLDCRF-(mtn+veh), window by window."""
    return ["### The goal", "",
            "FLDCRF-(mtn+veh) at or above the paper's table in every window of both "
            "groups, and above both constant predictors on the balanced accuracy:", "",
            *goal_status(systems, references), ""]


def track_age(prep, scored: dict) -> list[str]:
    """Outer-test accuracy per bin of track age, per system and type."""
    lines = ["### Accuracy by track age", "",
             "Outer-test accuracy (%) per 10-frame bin of track age (sampled frames since "
             "the track's first frame), frames in parentheses; a prediction that follows "
             "the pedestrian rather than the age of the track is flat for the types without "
             "a change of motion state (crossing, standing). Spread = max - min over the "
             f"bins with at least {AGE_MIN_FRAMES} frames; its interval: 2.5 and 97.5 "
             "percentiles of the spread over 2000 draws of the type's sequences with "
             "replacement (how much the draw of sequences alone moves it). The same design "
             "on other draws of sequences and folds: [replication.md](studies/replication.md); the "
             "vehicle context by track age: [context_by_age.md](studies/context_by_age.md).", "",
             "![accuracy by track age](accuracy_by_track_age.png)", "", *AGE_HEADER]
    starts = {x.id: int(x.start) for x in prep.sequences}
    ages = {name: track_age_accuracy(sc, starts) for name, sc in scored.items()}
    for name, sc in scored.items():
        lines += age_rows(name, ages[name], age_spread_interval(sc, starts))
    return lines + ["", *lean_rows(ages), ""]


def lean_rows(ages: dict[str, dict]) -> list[str]:
    """The crossing and standing accuracy by track age split into the lean and the
    balanced accuracy (:func:`.analysis.lean_and_balance`), per system."""
    lines = ["Lean and evidence, crossing and standing frames, bins where both have at "
             f"least {AGE_MIN_FRAMES} frames: *lean* = the share (%) of frames predicted "
             "crossing, averaged over the two types; *balanced* = the mean of their two "
             "accuracies. Crossing accuracy = balanced + lean - 50 and standing accuracy = "
             "balanced - lean + 50, so the larger of the two spreads above is at least the "
             "spread of *balanced*. A lean that moves with age is a prediction that follows "
             "the age of the track, whatever the pedestrian does; a balanced accuracy that "
             "rises with age is the frames telling more (a nearer pedestrian, a longer "
             "history, the context of a car that has come close). The bound of 20 points "
             "needs both flat. What re-thresholding each age bin could do at best: "
             "[age_bound.md](studies/age_bound.md).", ""]
    return lines + lean_table(ages)


def lean_table(ages: dict[str, dict], first: str = "system") -> list[str]:
    """Markdown table of the lean and the balanced accuracy per track-age bin, two rows per
    entry of ``ages`` (name -> :func:`.analysis.track_age_accuracy`'s result); ``first``:
    the first column's heading."""
    lines = [f"| {first} | part | " + " | ".join(AGE_BINS) + " | spread |",
             "|" + "---|" * (len(AGE_BINS) + 3)]
    for name, per_type in ages.items():
        parts = lean_and_balance(per_type)
        for part in ("lean", "balanced"):
            vals = {b: v[part] for b, v in parts.items()}
            spread = value_spread(vals.values())
            lines.append(f"| {name} | {part} | " + " | ".join(
                f"{vals[b]:.0f}" if b in vals else "-" for b in AGE_BINS)
                + f" | {'-' if spread is None else f'{spread:.1f}'} |")
    return lines


def stopping_lead(systems: dict) -> list[str]:
    """The paper's headline: how early stopping is predicted with 70 % accuracy."""
    lines = ["### Stopping lead time", "",
             "The paper's headline (its abstract, arXiv 1907.11881): FLDCRF predicts "
             "stopping with 70 % accuracy at least 0.9 s before the event on average across "
             "its two datasets (NTU and JAAD), where the previous best system did so 0.38 s "
             "before. Ours: the largest time before the event from which the stopping "
             "accuracy curve stays at or above the threshold up to the event "
             "(`pystanfldcrf.evaluation.lead_time`); 'not reached' = below it at the event.",
             "", "| system | 70 % lead time (s) | 50 % lead time (s) |", "|---|---|---|"]
    for name, e in systems.items():
        c = e["curves"].get("stopping")
        vals = [lead_time(c, th) if c else None for th in (70.0, 50.0)]
        lines.append(f"| {name} | " + " | ".join(
            "not reached" if v is None else f"{v:.2f}" for v in vals) + " |")
    return lines + ["| FLDCRF, the paper (abstract; NTU and JAAD average) | >= 0.9 | n/a |", ""]


def differences(scored: dict) -> list[str]:
    """Paired bootstrap differences for the paper's claims (empty if no pair was run)."""
    comparison = comparison_rows(scored)
    if not comparison:
        return []
    return ["### Differences between systems", "",
            "Percentage points, a - b, on the same outer-test sequences, with a 95 % "
            "paired bootstrap interval over sequences (2000 resamples within each "
            "type; `pystanfldcrf.evaluation.compare`). An interval that contains 0 "
            "means this data cannot tell the two systems apart. The paper's abstract "
            "claims a discernible advance from vehicle context and FLDCRF ahead of "
            "the LSTM on identical features.", "", *comparison, ""]


def per_type(systems: dict) -> list[str]:
    """Window accuracies of every system per sequence type."""
    lines = ["Per type:", "", "| system | type | " + " | ".join(WINDOWS) + " |",
             "|" + "---|" * (len(WINDOWS) + 2)]
    for name, e in systems.items():
        for t, w in e["windows_per_type"].items():
            lines.append(f"| {name} | {t} | " + " | ".join(pct(w.get(k)) for k in WINDOWS)
                         + " |")
    return lines + [""]


def curves_text(seq_figs: list, failed: dict) -> list[str]:
    """The figures, with the failed sequences of each system."""
    lines = ["## Curves", "", "![accuracy vs time](accuracy_vs_time.png)", "",
             "![stopping probability vs time](stopping_probability_vs_time.png)", "",
             "Per-sequence P(not-crossing) on the outer test folds; red = failed case "
             "(accuracy below 50 % in the second after the event):", ""]
    for name, fname in seq_figs:
        lines += [f"![{name}]({fname})", "",
                  f"{name}: {len(failed[name])} failed: "
                  + (", ".join(f"`{s}`" for s in failed[name][:40]) or "none")
                  + (" ..." if len(failed[name]) > 40 else ""), ""]
    return lines


def settings_and_times(systems: dict) -> list[str]:
    """The setting selected per outer fold, and each system's run."""
    lines = ["## Selected settings and times", "",
             "| system | fold | selected | inner mt | train s (refit) | inference us/frame "
             "| train / test seqs |", "|---|---|---|---|---|---|---|"]
    for name, e in systems.items():
        for f in e["folds"]:
            sel = ", ".join(f"{k}={v}" for k, v in f["selected"].items())
            if f["variant"] not in ("final",):
                sel += f", {f['variant']}"
            mt = f["inner_mt"][f["selected_key"]][f["variant"]]
            lines.append(f"| {name} | {f['fold']} | {sel} | {mt:.3f} | "
                         f"{f['train_seconds']:.1f} | {f['infer_us_per_frame']:.1f} | "
                         f"{f['n_train']} / {f['n_test']} |")
    lines += ["", "| system | fits | wall time (min) | mean refit train s | inference us/frame "
              "| run (UTC) | command |", "|---|---|---|---|---|---|---|"]
    for name, e in systems.items():
        run = e.get("run", {})
        lines.append(f"| {name} | {e['n_fits']} | {e['wall_seconds'] / 60:.1f} | "
                     f"{e['train_seconds']:.1f} | {e['infer_us_per_frame']:.1f} | "
                     f"{run.get('date_utc', 'n/a')} | `{run.get('command', 'n/a')}` |")
    return lines + [""]


def runtime(systems: dict) -> list[str]:
    """The paper's runtime comparison and where the training time goes; the last section."""
    lines = ["## Training and inference time", "",
             "The paper's runtime comparison, from the same runs (wall times of one "
             "process of one thread; the inner fits of a system ran --jobs at a time):", "",
             *runtime_rows(systems), "", "![runtime](runtime.png)", "",
             "", "Where the time goes (training time of the inner fits, per setting):", "",
             "| system | setting | inner fits | mean train s | total train s |",
             "|---|---|---|---|---|"]
    for name, e in systems.items():
        for key, t in e.get("inner_train_seconds", {}).items():
            mean = "n/a" if t["mean"] is None else f"{t['mean']:.1f}"
            lines.append(f"| {name} | `{key}` | {t['n']} | {mean} | {t['total']:.0f} |")
    return lines + ["", "Machine-readable: [results.json](results.json).", ""]
