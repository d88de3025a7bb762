"""The JAAD reproduction: sequences -> systems -> nested CV -> reports/jaad/.

Stages (each a function, so the CLI can print between them):
:func:`prepare_sequences` (load, select, count), :func:`run_system` (features + nested CV
of one model family on one feature set), :func:`write_report` (results.json, plots and
README.md). The paper's published JAAD numbers (:data:`PAPER_NUMBERS`) are shown as
"(paper)" rows beside ours.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..evaluation import plots
from ..evaluation.compare import paired_bootstrap
from ..evaluation.families import get_family
from ..evaluation.labels import CROSSING, NOT_CROSSING, SEQUENCE_TYPES
from ..evaluation.metrics import (
    MT_WINDOW,
    WINDOWS,
    ScoredSequences,
    aligned_table,
    balanced_accuracy,
    constant_predictor,
    lead_time,
    window_table,
)
from ..evaluation.protocol import NestedCVResult, run_nested_cv
from ..evaluation.records import fingerprint
from ..evaluation.results import (
    file_mode,
    scored_entry,
    system_entry,
    system_name,
    write_results,
)
from ..machine import machine_description
from . import rules
from .camera import HFOV_DEG
from .features import (
    MOTION_METHOD,
    MOTION_ORIENTATION,
    cv_data,
    sequence_features,
    track_table,
)
from .loader import load_jaad

logger = logging.getLogger(__name__)

#: full protocol (the paper's) and the reduced --quick one (every stage, minutes)
FULL_PROTOCOL = {"n_outer": 5, "n_inner": 4, "per_type": None}
QUICK_PROTOCOL = {"n_outer": 3, "n_inner": 2, "per_type": 10}
#: the paper's published JAAD window accuracies (%), by system and window group
#: (../shared/docs/paper-results.md; "overall" only where its text gives a figure)
_W = ("2-0", "1.5-0", "1-0", "0.5-0", "0-(-0.5)", "0-(-1)")
PAPER_NUMBERS: dict[str, dict[str, dict[str, float]]] = {
    "FLDCRF-mtn+veh": {
        "stand_start": dict(zip(_W, (56.02, 57.98, 61.02, 68.18, 77.17, 82.50), strict=True)),
        "cross_stop": dict(zip(_W, (90.47, 91.39, 91.83, 93.08, 93.68, 95.29), strict=True)),
        "overall": {"1-0": 78.0, "0.5-0": 82.0}},
    "FLDCRF-mtn+spa": {
        "stand_start": dict(zip(_W, (45.84, 48.17, 50.11, 54.32, 72.53, 78.52), strict=True)),
        "cross_stop": dict(zip(_W, (74.85, 75.57, 77.21, 78.85, 78.63, 79.62), strict=True))},
    "FLDCRF-mtn": {
        "stand_start": dict(zip(_W, (46.15, 47.84, 50.45, 55.23, 70.91, 78.18), strict=True)),
        "cross_stop": dict(zip(_W, (75.93, 76.31, 77.88, 80.19, 78.29, 80.67), strict=True))},
    "LSTM-mtn+veh": {
        "stand_start": dict(zip(_W, (51.82, 53.15, 56.48, 60.91, 71.92, 77.95), strict=True)),
        "cross_stop": dict(zip(_W, (86.73, 87.94, 90.10, 93.08, 95.90, 95.38), strict=True)),
        "overall": {"1-0": 75.0, "0.5-0": 78.0}},
    "LSTM-mtn+spa": {
        "stand_start": dict(zip(_W, (35.24, 36.84, 38.07, 40.91, 56.16, 66.82), strict=True)),
        "cross_stop": dict(zip(_W, (73.53, 75.77, 77.12, 80.38, 82.39, 85.87), strict=True))},
    "LSTM-mtn": {
        "stand_start": dict(zip(_W, (33.59, 34.46, 37.05, 42.05, 54.55, 66.36), strict=True)),
        "cross_stop": dict(zip(_W, (75.87, 76.79, 77.40, 78.46, 83.93, 87.50), strict=True))},
}
#: prior variance of the FLDCRF transition weights on JAAD (the other groups keep 1.0) and
#: the weighting of the training sequences (:data:`..evaluation.families.SEQUENCE_WEIGHTS`),
#: chosen on the inner cross-validation only: the features and 0.1 first
#: (reports/jaad/diagnostics.md), then weights x prior (reports/jaad/training_design.md)
JAAD_TRANSITION_SIGMA2 = 0.01
JAAD_SEQUENCE_WEIGHTS = "patterns"
DEFAULT_SYSTEMS = {"fldcrf": ("mtn", "mtn+veh", "mtn+veh+sta"), "lstm": ("mtn", "mtn+veh")}


@dataclass
class PreparedSequences:
    sequences: list
    counts: dict          # used sequences per type
    eligible: dict        # eligible per type
    candidates: dict      # candidates per type
    n_tracks: int
    mode: str
    quick: bool
    root: str
    tables: dict = field(default_factory=dict)


def prepare_sequences(data=None, mode: str = "paper", quick: bool = False, seed: int = 0,
                      cache_dir=None) -> PreparedSequences:
    """Load JAAD, build every eligible sequence, draw the used ones (``--sequences``); in
    quick mode a further seeded draw of at most QUICK_PROTOCOL["per_type"] per type."""
    ann = load_jaad(data, cache_dir=cache_dir)
    seqs, counts = rules.build_sequences(ann)
    used = rules.select_sequences(seqs, mode, seed)
    if quick:
        rng = np.random.default_rng(seed + 7)
        small = []
        for t in SEQUENCE_TYPES:
            pool = [s for s in used if s.type == t]
            k = min(len(pool), QUICK_PROTOCOL["per_type"])
            small.extend(pool[i] for i in sorted(rng.choice(len(pool), k, replace=False)))
        used = small
    if not used:
        raise ValueError(f"no eligible sequence in {ann.root}")
    return PreparedSequences(used, rules.type_counts(used), counts["eligible"],
                             counts["candidates"], counts["tracks"], mode, quick, str(ann.root))


def run_system(prep: PreparedSequences, model: str, feature_set: str, *, jobs: int = 1,
               seed: int = 0, progress=None, family_kwargs: dict | None = None,
               selection: str = "mt", executor=None) -> tuple[NestedCVResult, list[str]]:
    """Features of ``feature_set`` + the nested CV of family ``model``; (result, columns).
    ``executor``: where the fits run (:mod:`..evaluation.executors`; default from jobs)."""
    data, cols = cv_data(prep.sequences, feature_set, prep.tables)
    proto = QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL
    family = get_family(model, **(default_family_kwargs(model) if family_kwargs is None
                                  else family_kwargs))
    res = run_nested_cv(family, data, n_outer=proto["n_outer"], n_inner=proto["n_inner"],
                        quick=prep.quick, jobs=jobs, seed=seed, progress=progress,
                        selection=selection, executor=executor)
    return res, cols


def default_family_kwargs(model: str) -> dict:
    """Constructor arguments of a model family on JAAD: FLDCRF gets the transition prior
    :data:`JAAD_TRANSITION_SIGMA2` and :data:`JAAD_SEQUENCE_WEIGHTS`; other families their
    defaults."""
    if model == "fldcrf":
        return {"sigma2": {"transition": JAAD_TRANSITION_SIGMA2},
                "sequence_weights": JAAD_SEQUENCE_WEIGHTS}
    return {}


def system_fingerprint(prep: PreparedSequences, model: str, feature_set: str, seed: int,
                       selection: str = "mt") -> str:
    """Fingerprint of one system's run (see :mod:`..evaluation.records`): version, sequence ids,
    folds, seed, the family's grid and the feature columns."""
    from .. import __version__

    first = prep.sequences[0]
    if first.id not in prep.tables:
        prep.tables[first.id] = track_table(first)
    _, cols = sequence_features(first, feature_set, prep.tables[first.id])
    proto = dict(QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL, quick=prep.quick, seed=seed,
                 grid=get_family(model).settings(prep.quick),
                 motion=f"{MOTION_METHOD}/{MOTION_ORIENTATION}",
                 family=default_family_kwargs(model),
                 ranges=[[int(s.start), int(s.stop), int(s.event)] for s in prep.sequences])
    if selection != "mt":  # (records of mt runs keep their fingerprint)
        proto["selection"] = selection
    return fingerprint(version=__version__, sequence_ids=[s.id for s in prep.sequences],
                       protocol=proto, model=model, feature_set=feature_set,
                       feature_columns=cols)


def protocol_description(prep: PreparedSequences, models, systems, seed: int, jobs: int,
                         command: str, selection: str = "mt") -> dict:
    proto = QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL
    return {
        "dataset": "JAAD 2.0 annotations", "data": prep.root, "command": command,
        "quick": prep.quick, "sequences": prep.mode, "seed": seed, "jobs": jobs,
        "n_outer": proto["n_outer"], "n_inner": proto["n_inner"],
        "grouped_by": "video", "stratified_by": "sequence type",
        "selection_metric": ("mt (eq. 9)" if selection == "mt" else
                             "balanced (per-type mean accuracy; beyond the paper)")
                            + f" over time_before in [{MT_WINDOW[1]}, {MT_WINDOW[0]:.3f}] s, "
                            "pooled inner validation",
        "selection": selection,
        "fps": rules.TARGET_FPS, "pred_ahead_frames": rules.PRED_AHEAD,
        "windows_s_before_event": {k: list(v) for k, v in WINDOWS.items()},
        "models": list(models), "feature_sets": {m: list(s) for m, s in systems.items()},
        "camera": f"approximate pinhole, principal point at the image centre, hfov "
                  f"{HFOV_DEG:g} deg",
        "motion_features": {"method": MOTION_METHOD, "orientation": MOTION_ORIENTATION},
        "fldcrf_family": default_family_kwargs("fldcrf"),
        "frames": sum(s.n_frames for s in prep.sequences),
        "rules": {"min_run_s": rules.MIN_RUN_S, "min_history": rules.MIN_HISTORY,
                  "feature_window": rules.FEATURE_WINDOW,
                  "critical_ttr_s": rules.CRITICAL_TTR_S,
                  "ego_speed_mps": rules.EGO_SPEED_MPS, "paper_counts": rules.PAPER_COUNTS},
        "eligible": prep.eligible, "candidates": prep.candidates, "tracks": prep.n_tracks,
        "machine": machine_description(),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


#: track-age bins of the drift check (sampled frames since the track's first frame)
AGE_BINS: tuple[str, ...] = ("0-9", "10-19", "20-29", "30-39", "40-49", "50-59", "60+")
#: bins with fewer frames than this are left out of the age spread (they are shown)
AGE_MIN_FRAMES = 30


def track_age_accuracy(scored, starts: dict[str, int]) -> dict[str, dict[str, dict]]:
    """Accuracy (%) and frame count per type and 10-frame bin of track age.

    Track age of frame t of a sequence = ``starts[id] + t``, the sampled frames since its
    track's first frame (``starts``: sequence id -> index of its first frame in the track,
    :attr:`JAADSequence.start`). Returns {type: {bin: {"accuracy": pct, "n": frames}}};
    bins without frames are left out."""
    table = aligned_table(scored)
    if table.empty:
        return {}
    missing = sorted(set(table["seq"]) - set(starts))
    if missing:
        raise ValueError(f"starts: no track start for sequences {missing[:3]}")
    age = table["seq"].map(starts).to_numpy() + table["frame"].to_numpy()
    table = table.assign(bin=np.minimum(age // 10, len(AGE_BINS) - 1))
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


def age_rows(name: str, ages: dict[str, dict[str, dict]]) -> list[str]:
    """Markdown rows (system, type, accuracy (frames) per bin, spread) of one system."""
    rows = []
    for typ, bins in ages.items():
        cells = [f"{bins[b]['accuracy']:.0f} ({bins[b]['n']})" if b in bins else "-"
                 for b in AGE_BINS]
        rows.append(f"| {name} | {typ} | " + " | ".join(cells) + f" | {_pct(age_spread(bins))} |")
    return rows


AGE_HEADER = ["| system | type | " + " | ".join(AGE_BINS) + " | spread (bins >= "
              f"{AGE_MIN_FRAMES} frames) |", "|" + "---|" * (len(AGE_BINS) + 3)]


def _pct(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.1f}"


#: JAAD's ego-velocity labels as the systems see them (after imputation)
EGO_LABELS: tuple[str, ...] = ("stopped", "moving_slow", "moving_fast", "None")

#: constant predictors shown beside the systems (name -> label they always predict)
REFERENCES: dict[str, int] = {"always crossing": CROSSING, "always not-crossing": NOT_CROSSING}


def reference_entries(scored) -> dict[str, dict]:
    """Window tables of the constant predictors of :data:`REFERENCES` on the same
    sequences (any system's ScoredSequences: only types, events and lengths are used)."""
    return {name: scored_entry(constant_predictor(scored, label))
            for name, label in REFERENCES.items()}


def _paper_row(name: str, group: str) -> dict | None:
    return (PAPER_NUMBERS.get(name) or {}).get(group)


def _diff(ours, paper) -> str:
    if ours is None or paper is None:
        return "n/a"
    return f"{ours - paper:+.1f}"


def _window_rows(systems: dict, group: str, references: dict | None = None) -> list[str]:
    head = "| system | " + " | ".join(f"{w} s" for w in WINDOWS) + " |"
    rows = [head, "|" + "---|" * (len(WINDOWS) + 1)]
    for name, entry in systems.items():
        w = entry["windows"].get(group, {})
        rows.append(f"| {name} (ours) | " + " | ".join(_pct(w.get(k)) for k in WINDOWS) + " |")
        paper = _paper_row(name, group)
        rows.append(f"| {name} (paper) | " + " | ".join(
            _pct(paper.get(k)) if paper else "n/a" for k in WINDOWS) + " |")
        rows.append(f"| *{name}: ours - paper (points)* | " + " | ".join(
            _diff(w.get(k), paper.get(k) if paper else None) for k in WINDOWS) + " |")
    for name, paper in PAPER_NUMBERS.items():
        if name not in systems and group in paper and "spa" in name:
            rows.append(f"| {name} (paper; not run here: needs JAAD's videos) | " + " | ".join(
                _pct(paper[group].get(k)) for k in WINDOWS) + " |")
    for name, entry in (references or {}).items():
        w = entry["windows"].get(group, {})
        rows.append(f"| *{name} (reference)* | " + " | ".join(_pct(w.get(k)) for k in WINDOWS)
                    + " |")
    return rows


def goal_status(systems: dict, references: dict, name: str = "FLDCRF-mtn+veh") -> list[str]:
    """The issue's goal for ``name``, stated per window: at or above the paper's table in
    every window of both groups, and above both constant predictors on balanced accuracy."""
    e = systems.get(name)
    if e is None:
        return [f"- {name} has not been run: goal not assessed."]
    out = []
    for group, label in (("stand_start", "standing & starting"),
                         ("cross_stop", "crossing & stopping")):
        paper = _paper_row(name, group) or {}
        below = [f"{k} s {e['windows'][group].get(k) or 0:.1f} vs {paper[k]:.1f}"
                 for k in WINDOWS if k in paper
                 and (e["windows"][group].get(k) is None
                      or e["windows"][group][k] < paper[k])]
        out.append(f"- {label}: " + ("at or above the paper in every window." if not below
                                     else f"below the paper in {len(below)} of {len(WINDOWS)} "
                                          "windows (" + "; ".join(below) + ")."))
    bal = {k: balanced_accuracy(e["windows_per_type"], k) for k in WINDOWS}
    refs = {n: {k: balanced_accuracy(r["windows_per_type"], k) for k in WINDOWS}
            for n, r in references.items()}
    fails = [k for k in WINDOWS if bal[k] is None
             or any(r[k] is not None and bal[k] <= r[k] for r in refs.values())]
    out.append("- balanced accuracy above both constant predictors (50 %): "
               + ("in every window (" if not fails else f"not in {', '.join(fails)} (")
               + ", ".join(f"{k} s {_pct(bal[k])}" for k in WINDOWS) + ").")
    return out


def ego_distribution(sequences) -> dict[str, dict[str, float]]:
    """Per type, the share (%) of the sequences' frames with each ego-velocity label."""
    out: dict[str, dict[str, float]] = {}
    for typ in SEQUENCE_TYPES:
        labels = [str(lab) for s in sequences if s.type == typ
                  for lab in s.track_ego[s.start:s.stop]]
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


def named_rows(prep, scored: dict) -> list[str]:
    """The paper's named sequences (rules.PAPER_NAMED) with our outcome per system."""
    by_key = {(s.video, s.track, s.type): s for s in prep.sequences}
    rows = ["| paper id | JAAD 2.0 track | type | our sequence | history / future (s) | "
            "the paper says | ours: 2-0 s / 0-(-1) s accuracy (%) |",
            "|---|---|---|---|---|---|---|"]
    for pid, (video, track, typ, says) in rules.PAPER_NAMED.items():
        seq = by_key.get((video, track, typ))
        if seq is None:
            rows.append(f"| {pid} | {video}/{track} | {typ} | not in this draw | - | {says} "
                        "| - |")
            continue
        pre = seq.event / rules.TARGET_FPS
        post = (seq.n_frames - 1 - seq.event) / rules.TARGET_FPS
        outcome = []
        for name, sc in scored.items():
            if seq.id not in sc.ids:
                continue
            k = sc.ids.index(seq.id)
            one = ScoredSequences([sc.proba[k]], sc.classes, [sc.types[k]], [sc.events[k]],
                                  [seq.id], sc.fps)
            w = window_table(aligned_table(one), {"x": [typ]})["x"]
            outcome.append(f"{name} {_pct(w['2-0'])} / {_pct(w['0-(-1)'])}")
        rows.append(f"| {pid} | {video}/{track} | {typ} | `{seq.id}` | {pre:.1f} / {post:.1f} "
                    f"| {says} | {'; '.join(outcome) or 'n/a'} |")
    return rows


def comparison_pairs(names) -> list[tuple[str, str, str]]:
    """(a, b, what it tests) for the paper's claims among the systems present."""
    names = list(names)
    pairs = [("FLDCRF-mtn+veh", "FLDCRF-mtn", "vehicle context (the paper's JAAD claim)"),
             ("FLDCRF-mtn+veh+sta", "FLDCRF-mtn+veh", "static context (beyond the paper)")]
    pairs += [(f"FLDCRF-{fs}", f"LSTM-{fs}", "FLDCRF vs LSTM, same features (the paper's "
               "claim)") for fs in ("mtn", "mtn+veh", "mtn+veh+sta")]
    return [p for p in pairs if p[0] in names and p[1] in names]


def _comparison_rows(scored: dict, seed: int = 0) -> list[str]:
    rows = ["| a - b | tests | pooled 2-0 s | balanced 2-0 s | pooled 0-(-1) s | "
            "balanced 0-(-1) s |", "|---|---|---|---|---|---|"]
    for a, b, what in comparison_pairs(scored):
        early = paired_bootstrap(scored[a], scored[b], "2-0", seed=seed)
        late = paired_bootstrap(scored[a], scored[b], "0-(-1)", seed=seed)
        rows.append(f"| {a} - {b} | {what} | {early['pooled']} | {early['balanced']} | "
                    f"{late['pooled']} | {late['balanced']} |")
    return rows if len(rows) > 2 else []


def _runtime_rows(systems: dict) -> list[str]:
    """The training / inference time comparison (FLDCRF vs other families)."""
    rows = ["| system | train s per outer fold (refit, mean) | inner fits: total train s | "
            "inference us/frame | train time vs FLDCRF, same features |",
            "|---|---|---|---|---|"]
    for name, e in systems.items():
        fs = name.split("-", 1)[1]
        ref = systems.get(f"FLDCRF-{fs}")
        ratio = (f"{e['train_seconds'] / ref['train_seconds']:.1f}x"
                 if ref and not name.startswith("FLDCRF") and ref["train_seconds"] > 0
                 else "-")
        total = sum(t["total"] for t in e.get("inner_train_seconds", {}).values())
        rows.append(f"| {name} | {e['train_seconds']:.1f} | {total:.0f} | "
                    f"{e['infer_us_per_frame']:.1f} | {ratio} |")
    return rows


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.chmod(tmp, file_mode())
    os.replace(tmp, path)


def write_report(out: str | os.PathLike, prep: PreparedSequences, protocol: dict,
                 systems: dict[str, dict], scored: dict, wall_seconds: float) -> Path:
    """results.json, plots and README.md under ``out``; returns the README path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    protocol = dict(protocol, wall_seconds=wall_seconds)
    references = reference_entries(next(iter(scored.values()))) if scored else {}
    write_results(out / "results.json", protocol, prep.counts, systems, references)
    curves = {n: e["curves"] for n, e in systems.items()}
    plots.plot_accuracy(curves, out / "accuracy_vs_time.png")
    plots.plot_probability(curves, out / "stopping_probability_vs_time.png")
    plots.plot_runtime({n: (e["train_seconds"], e["infer_us_per_frame"])
                        for n, e in systems.items()}, out / "runtime.png")
    seq_figs = []
    for name, sc in scored.items():
        fname = f"sequences_{name.replace('+', '_')}.png"
        plots.plot_sequences(aligned_table(sc), out / fname, f"{name}: P(not-crossing) per "
                             "sequence (outer test folds)")
        seq_figs.append((name, fname))
    failed = {name: plots.failed_sequences(aligned_table(sc)) for name, sc in scored.items()}
    _write_text(out / "README.md", _markdown(prep, protocol, systems, seq_figs, failed,
                                             wall_seconds, references, scored))
    return out / "README.md"


def _markdown(prep, protocol, systems, seq_figs, failed, wall_seconds, references,
              scored) -> str:
    q = prep.quick
    lines = [f"# JAAD reproduction{' (QUICK run: reduced grid, folds and sequences)' if q else ''}",
             ""]
    if q:
        lines += ["**This is the --quick CI configuration, not the paper's protocol.** "
                  "The full protocol is `pystanfldcrf reproduce jaad --jobs 2` "
                  "(5 outer x 4 inner folds, 9 FLDCRF settings).", ""]
    lines += [
        f"Generated by `{protocol['command']}` on {protocol['date_utc']} UTC.",
        f"Machine: {protocol['machine']}. Wall time of this command: "
        f"{wall_seconds / 60:.1f} min (jobs={protocol['jobs']}); sum of the systems' own run "
        f"times: {sum(e['wall_seconds'] for e in systems.values()) / 60:.1f} min (systems "
        "reused with --resume keep the date and command of their run, listed under "
        "'Selected settings and times').", "",
        "Systems are built from JAAD's annotated boxes, ego-vehicle actions and traffic "
        "annotations only (no video). Feature sets: mtn (27 motion features), mtn+veh "
        "(+ ego depth and ego velocity, the paper's final JAAD system), mtn+veh+sta (beyond "
        "the paper: + static traffic context). Systems in this report: "
        + ", ".join(systems) + ".", "",
        *_pending(protocol, systems),
        "The paper's published JAAD figures (`../shared/docs/paper-results.md`) are the "
        "`(paper)` rows of every table, with our distance from them (ours - paper, "
        "percentage points) per window; they are shown, never tuned to. The paper's "
        "FLDCRF-(mtn+spa) and LSTM-(mtn+spa) need the road mask of JAAD's videos, which are "
        "not available here (annotations only), so mtn+spa on JAAD stays out; its paper "
        "rows are listed for completeness.", "",
        "## Sequences", "",
        f"Data: `{prep.root}`. {prep.n_tracks} behaviour tracks. Selection: "
        f"`--sequences {prep.mode}`" + (" then at most "
        f"{QUICK_PROTOCOL['per_type']} per type (quick)" if q else "") + ".", "",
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
    lines += ["", f"**{total} frames** (instances) in {len(prep.sequences)} sequences at 15 "
              f"fps, {total / max(len(prep.sequences), 1):.0f} per sequence; the paper's table "
              "counts 19,650 for its 120 JAAD sequences (164 per sequence). Our sequences are "
              "as long as the annotated track allows around the event (rule below); the "
              "paper's are longer on average, which the JAAD 2.0 tracks do not allow: JAAD "
              "1.0 annotated longer stretches, or the paper counted frames differently (its "
              "text does not say).", "",
              "Rules (from `pystanfldcrf/jaad/rules.py`, where each is "
              "documented in full):", "",
              "- behaviour pedestrians only; gaps and fully occluded frames are unobserved "
              "(boxes interpolated by the feature code);",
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
              "(numpy default_rng(seed)) draw of the rest of the paper's counts per type.", "",
              "### The sequences the paper names", "",
              "The paper's failed cases, by its JAAD 1.0 ids (mapped to JAAD 2.0 tracks in "
              "`../shared/docs/paper-results.md`); history / future = seconds of the "
              "sequence before / after the event (the track has "
              f"{rules.MIN_HISTORY / rules.TARGET_FPS:.1f} s more before the sequence's first "
              "frame, used by the motion window); ours = outer-test accuracy of that "
              "sequence in the window (filtered probabilities).", "",
              *named_rows(prep, scored), "",
              "### Ego-velocity labels and motion direction per type", "",
              "Share of the frames (%) with each JAAD ego-vehicle label (decelerating / "
              "accelerating imputed from the nearest stopped / moving_slow / moving_fast "
              "frame of the clip), and the sequences per JAAD `motion_direction`:", "",
              "| type | " + " | ".join(EGO_LABELS) + " | motion_direction |",
              "|" + "---|" * (len(EGO_LABELS) + 2)]
    ego = ego_distribution(prep.sequences)
    dirs = direction_counts(prep.sequences)
    for t in SEQUENCE_TYPES:
        d = ego.get(t, {})
        lines.append(f"| {t} | " + " | ".join(f"{d.get(k, 0.0):.0f}" for k in EGO_LABELS)
                     + " | " + ", ".join(f"{k} {v}" for k, v in sorted(dirs.get(t, {}).items()))
                     + " |")
    lines += ["",
              "## Motion features", "",
              f"The JAAD systems use motion features `method=\"{MOTION_METHOD}\", "
              f"orientation=\"{MOTION_ORIENTATION}\"` of `pystanfldcrf.features` ("
              + ("lateral displacement with the depth scale from the box's own height "
                 "change, in body heights" if MOTION_METHOD == "scaled" else
                 f"lateral displacement `{MOTION_METHOD}`")
              + (", oriented along the pedestrian's current heading"
                 if MOTION_ORIENTATION == "heading" else ", signed") + ") and FLDCRF "
              f"with prior variance {JAAD_TRANSITION_SIGMA2:g} on the transition weights "
              "(1.0 on the others), both chosen on the inner cross-validation of the outer "
              "training parts, over the paper's appendix-B construction (`method=\"paper\"`, "
              "kept in the library) and the library's prior, because those follow the age "
              "of the track rather than the pedestrian: see [diagnostics.md](diagnostics.md).",
              "",
              f"Training sequences weighted `{JAAD_SEQUENCE_WEIGHTS}` (beyond the paper, FLDCRF "
              "only; the LSTM keeps the paper's unweighted loss): "
              + ("every group of sequences with the same first and last label (the four "
                 "types) weighs the same in total, each sequence equally within its group, "
                 "so the draw's 40 starting against 20 stopping sequences do not teach the "
                 "filter a drift towards crossing with the track's age"
                 if JAAD_SEQUENCE_WEIGHTS == "patterns" else "see `FLDCRFFamily`")
              + "; chosen with the transition prior on the inner cross-validation: see "
              "[training_design.md](training_design.md).",
              "",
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
              "", "## Standing & starting", ""]
    lines += _window_rows(systems, "stand_start", references)
    lines += ["", "## Crossing & stopping", ""]
    lines += _window_rows(systems, "cross_stop", references)
    lines += ["", "## Overall", "",
              "| system | all frames | " + " | ".join(f"{w} s" for w in WINDOWS)
              + " | balanced 2-0 s | balanced 0-(-1) s | mt (outer test) |",
              "|" + "---|" * (len(WINDOWS) + 5)]
    for name, e in list(systems.items()) + [(f"*{n} (reference)*", r)
                                            for n, r in references.items()]:
        w = e["windows"]["overall"]
        lines.append(f"| {name} | {_pct(e['frame_accuracy'])} | "
                     + " | ".join(_pct(w.get(k)) for k in WINDOWS)
                     + f" | {_pct(balanced_accuracy(e['windows_per_type'], '2-0'))} | "
                     f"{_pct(balanced_accuracy(e['windows_per_type'], '0-(-1)'))} | "
                     f"{e['mt']['mt']:.3f} |")
        paper = _paper_row(name, "overall")
        if paper:
            lines.append(f"| {name} (paper, text) | n/a | " + " | ".join(
                _pct(paper.get(k)) for k in WINDOWS) + " | n/a | n/a | n/a |")
            lines.append(f"| *{name}: ours - paper (points)* | | " + " | ".join(
                _diff(w.get(k), paper.get(k)) for k in WINDOWS) + " | | | |")
    lines += ["", "### The goal", "",
              "FLDCRF-(mtn+veh) at or above the paper's table in every window of both "
              "groups, and above both constant predictors on the balanced accuracy:", "",
              *goal_status(systems, references), ""]
    lines += ["### Accuracy by track age", "",
              "Outer-test accuracy (%) per 10-frame bin of track age (sampled frames since "
              "the track's first frame), frames in parentheses; a prediction that follows "
              "the pedestrian rather than the age of the track is flat for the types without "
              "a change of motion state (crossing, standing). Spread = max - min over the "
              f"bins with at least {AGE_MIN_FRAMES} frames.", "", *AGE_HEADER]
    starts = {x.id: int(x.start) for x in prep.sequences}
    for name, sc in scored.items():
        lines += age_rows(name, track_age_accuracy(sc, starts))
    lines += ["", "### Stopping lead time", "",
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
    lines += ["| FLDCRF, the paper (abstract; NTU and JAAD average) | >= 0.9 | n/a |"]
    comparison = _comparison_rows(scored)
    if comparison:
        lines += ["", "### Differences between systems", "",
                  "Percentage points, a - b, on the same outer-test sequences, with a 95 % "
                  "paired bootstrap interval over sequences (2000 resamples within each "
                  "type; `pystanfldcrf.evaluation.compare`). An interval that contains 0 "
                  "means this data cannot tell the two systems apart. The paper's abstract "
                  "claims a discernible advance from vehicle context and FLDCRF ahead of "
                  "the LSTM on identical features.", "", *comparison]
    lines += ["", "Per type:", "", "| system | type | " + " | ".join(WINDOWS) + " |",
              "|" + "---|" * (len(WINDOWS) + 2)]
    for name, e in systems.items():
        for t, w in e["windows_per_type"].items():
            lines.append(f"| {name} | {t} | " + " | ".join(_pct(w.get(k)) for k in WINDOWS)
                         + " |")
    lines += ["", "## Curves", "", "![accuracy vs time](accuracy_vs_time.png)", "",
              "![stopping probability vs time](stopping_probability_vs_time.png)", "",
              "Per-sequence P(not-crossing) on the outer test folds; red = failed case "
              "(accuracy below 50 % in the second after the event):", ""]
    for name, fname in seq_figs:
        lines += [f"![{name}]({fname})", "",
                  f"{name}: {len(failed[name])} failed: "
                  + (", ".join(f"`{s}`" for s in failed[name][:40]) or "none")
                  + (" ..." if len(failed[name]) > 40 else ""), ""]
    lines += ["## Selected settings and times", "",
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
    lines += ["", "## Training and inference time", "",
              "The paper's runtime comparison, from the same runs (wall times of one "
              "process of one thread; the inner fits of a system ran --jobs at a time):", "",
              *_runtime_rows(systems), "", "![runtime](runtime.png)", ""]
    lines += ["", "Where the time goes (training time of the inner fits, per setting):", "",
              "| system | setting | inner fits | mean train s | total train s |",
              "|---|---|---|---|---|"]
    for name, e in systems.items():
        for key, t in e.get("inner_train_seconds", {}).items():
            mean = "n/a" if t["mean"] is None else f"{t['mean']:.1f}"
            lines.append(f"| {name} | `{key}` | {t['n']} | {mean} | {t['total']:.0f} |")
    lines += ["", "Machine-readable: [results.json](results.json).", ""]
    return "\n".join(lines)


def _pending(protocol: dict, systems: dict) -> list[str]:
    planned = [system_name(m, fs) for m, sets in protocol["feature_sets"].items()
               for fs in sets]
    missing = [n for n in planned if n not in systems]
    if not missing:
        return []
    return [f"**Partial report: {', '.join(missing)} not run yet** (the report is rewritten "
            "after each system).", ""]


def system_result_entry(res: NestedCVResult, cols: list[str]) -> dict:
    entry = system_entry(res)
    entry["n_features"] = len(cols)
    entry["feature_columns"] = cols
    return entry


__all__ = ["DEFAULT_SYSTEMS", "FULL_PROTOCOL", "PAPER_NUMBERS", "QUICK_PROTOCOL",
           "PreparedSequences", "prepare_sequences", "protocol_description", "run_system",
           "system_name", "system_result_entry", "write_report"]
