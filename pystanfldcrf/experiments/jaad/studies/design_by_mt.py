"""JAAD design re-chosen by the paper's criterion: the inner-CV mt of the measured variants.

The JAAD systems' fixed design (motion features, lateral speeds, filter start, sequence
weights, transition prior, ego labels, gap fill, vehicle-context columns, box shape) was
chosen in rounds whose rule minimised the track-age accuracy spread. That bound is
withdrawn; the paper chooses its settings by its own metric, mt (eq. 9). This study
re-chooses the design among the variants those rounds already measured (no new variant),
by mt alone. Variants and rule, fixed before the run:

- FLDCRF 1/1 on mtn+veh (the rounds' probe), the present rules (tracks from their first
  observed frame), the paper draw (seed 0) and the folds of ``pystanfldcrf reproduce jaad``;
  fitted on every inner training part, filtered (from the track's first frame or cold, as
  the variant says) on its inner validation part; mt on the pooled inner-validation
  predictions of each of the 5 outer training parts, then averaged. The outer test parts
  are not used.
- Rounds, in the order they were first made; each starts from the choices of the rounds
  before it and the present design for what is still to come:
  1. motion features: paper / pinhole / scaled, signed / heading (the five of round 1);
  2. training: lateral speeds (no / yes) x filter start (sequence / track) x sequence
     weights (frames / sequences / patterns) x transition prior (1, 0.1, 0.01);
  3. ego labels: previous / actions (the online-valid readings; "velocity" reads later
     frames and is not eligible);
  4. gap fill: predict / hold ("interpolate" reads later frames, not eligible);
  5. vehicle-context columns: ego_dep + ego velocity / ego velocity / ego_dep;
  6. box shape: none / shp_step / shp_step + shp_ratio.
- Rule: the variant of highest mean inner mt; a tie (within 0.001) goes to the present
  design's value.

Run: ``python -m pystanfldcrf.experiments.jaad.studies.design_by_mt --jobs 2`` (writes
reports/jaad/studies/design_by_mt.md and design_by_mt.json).
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import WINDOWS, aligned_table, mt_components, nested_folds
from pystanfldcrf.experiments.jaad import features as jf
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.studies import diagnostics as jd
from pystanfldcrf.features import SHAPE_COLUMNS
from pystanfldcrf.machine import machine_description

PRESENT = {"method": jf.MOTION_METHOD, "orientation": jf.MOTION_ORIENTATION,
           "speeds": jf.LATERAL_SPEEDS, "start": jf.FILTER_FROM,
           "weights": jp.JAAD_SEQUENCE_WEIGHTS, "prior": jp.JAAD_TRANSITION_SIGMA2,
           "ego": jf.EGO_ENCODING, "gap": jf.GAP_FILL, "context": "ego_dep + velocity",
           "shape": tuple(jf.BOX_SHAPE)}
CONTEXTS = ("ego_dep + velocity", "velocity", "ego_dep")
ROUNDS: list[tuple[str, tuple[str, ...], list[tuple]]] = [
    ("motion features", ("method", "orientation"),
     [("paper", "signed"), ("pinhole", "signed"), ("scaled", "signed"),
      ("paper", "heading"), ("scaled", "heading")]),
    ("training", ("speeds", "start", "weights", "prior"),
     list(itertools.product((False, True), ("sequence", "track"),
                            ("frames", "sequences", "patterns"), (1.0, 0.1, 0.01)))),
    ("ego labels", ("ego",), [("previous",), ("actions",)]),
    ("gap fill", ("gap",), [("predict",), ("hold",)]),
    ("vehicle context", ("context",), [(c,) for c in CONTEXTS]),
    ("box shape", ("shape",), [((),), (("shp_step",),), (("shp_step", "shp_ratio"),)]),
]
TIE = 1e-3


def columns(tab, design: dict) -> list[str]:
    shape = [c for c in design["shape"] if c in SHAPE_COLUMNS]
    cols = jf.system_columns("mtn+veh", tab.columns, lateral_speeds=design["speeds"],
                             box_shape=shape)
    if design["context"] == "velocity":
        cols = [c for c in cols if c != "ego_dep"]
    elif design["context"] == "ego_dep":
        cols = [c for c in cols if not c.startswith(("ego_vel_", "ego_act_"))]
    return cols


def score(seqs, plan, design: dict, tables: dict, jobs: int) -> dict:
    key = (design["method"], design["orientation"], design["ego"], design["gap"])
    if key not in tables:
        tables[key] = {s.id: jf.track_table(s, method=design["method"],
                                            orientation=design["orientation"],
                                            ego_encoding=design["ego"], gap_fill=design["gap"])
                       for s in seqs}
    tabs = tables[key]
    X, H = [], []
    for s in seqs:
        x = tabs[s.id][columns(tabs[s.id], design)].to_numpy(float)
        X.append(x[s.start:s.stop])
        H.append(x[:s.start])
    inner_parts = [(tr, va) for fold in plan for tr, va in fold.inner]
    preds = jd.predict_parts(seqs, X, inner_parts, 1, 1, jobs, design["prior"],
                             design["weights"], H if design["start"] == "track" else None)
    mts, bal = [], []
    for o, fold in enumerate(plan):
        idx = [i for _, va in fold.inner for i in va]
        proba = [p for k in range(len(fold.inner)) for p in preds[o * len(fold.inner) + k]]
        sc = jd.scored_of([seqs[i] for i in idx], proba)
        mts.append(mt_components(aligned_table(sc))["mt"])
        s = jd.summary(sc, {x.id: int(x.start) for x in seqs})
        bal.append(np.mean([s["balanced"][w] for w in WINDOWS]))
    return {"mt": float(np.mean(mts)), "mt_per_outer": [float(m) for m in mts],
            "balanced": float(np.mean(bal)), "n_features": len(X[0][0])}


def constant_references(seqs, plan) -> dict[str, float]:
    """Mean inner mt of the constant predictors on the same inner-validation pools (no fit:
    what the metric gives a predictor that ignores the frames)."""
    from pystanfldcrf.evaluation import CROSSING, NOT_CROSSING, constant_predictor

    out = {}
    for name, cls in (("always crossing", CROSSING), ("always not-crossing", NOT_CROSSING)):
        mts = []
        for fold in plan:
            idx = [i for _, va in fold.inner for i in va]
            zeros = jd.scored_of([seqs[i] for i in idx],
                                 [np.zeros((seqs[i].n_frames, 2)) for i in idx])
            mts.append(mt_components(aligned_table(constant_predictor(zeros, cls)))["mt"])
        out[name] = float(np.mean(mts))
    return out


def _cell(v) -> str:
    if isinstance(v, tuple):
        return " + ".join(v) if v else "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jaad", default=None, help="JAAD folder (default: as reproduce jaad)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel fits (default 1)")
    ap.add_argument("--out", type=Path, default=Path("reports/jaad/studies/design_by_mt.md"))
    ap.add_argument("--page-only", action="store_true",
                    help="no fitting: rewrite the page from its .json (with the constant "
                         "predictors' references)")
    args = ap.parse_args(argv)
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    t_start = time.perf_counter()
    prep = jp.prepare_sequences(args.jaad, "paper", False, 0)
    seqs = prep.sequences
    plan = nested_folds([s.video for s in seqs], [s.type for s in seqs], 5, 4, 0)
    if args.page_only:
        doc = json.loads(args.out.with_suffix(".json").read_text())
        doc["references"] = constant_references(seqs, plan)
        atomic.write_text(args.out.with_suffix(".json"), json.dumps(doc, indent=1))
        atomic.write_text(args.out, "\n".join(page(doc)) + "\n")
        return 0
    design = dict(PRESENT)
    tables: dict = {}
    rounds = []
    for name, fields, values in ROUNDS:
        rows = []
        for vals in values:
            variant = dict(design, **dict(zip(fields, vals, strict=True)))
            t0 = time.perf_counter()
            r = score(seqs, plan, variant, tables, args.jobs)
            rows.append({"values": [_cell(v) for v in vals], "raw": list(vals), **r})
            print(f"{name} {vals}: inner mt {r['mt']:.4f}, balanced {r['balanced']:.1f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
        present = tuple(design[f] for f in fields)
        best = max(r["mt"] for r in rows)
        tied = [r for r in rows if r["mt"] >= best - TIE]
        chosen = next((r for r in tied if tuple(r["raw"]) == present), tied[0])
        design.update(dict(zip(fields, chosen["raw"], strict=True)))
        rounds.append({"round": name, "fields": list(fields), "rows": rows,
                       "chosen": chosen["values"],
                       "present": [_cell(v) for v in present]})
    wall = time.perf_counter() - t_start
    doc = {"command": "python -m pystanfldcrf.experiments.jaad.studies.design_by_mt --jobs 2",
           "machine": machine_description(), "minutes": round(wall / 60, 1),
           "present": {k: _cell(v) for k, v in PRESENT.items()},
           "chosen": {k: _cell(v) for k, v in design.items()}, "rounds": rounds,
           "references": constant_references(seqs, plan)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for r in doc["rounds"]:
        for row in r["rows"]:
            row.pop("raw")
    atomic.write_text(args.out.with_suffix(".json"), json.dumps(doc, indent=1))
    atomic.write_text(args.out, "\n".join(page(doc)) + "\n")
    print(f"wrote {args.out} ({wall / 60:.1f} min); chosen: {doc['chosen']}", file=sys.stderr)
    return 0


def page(doc: dict) -> list[str]:
    lines = ["# The JAAD design chosen by the inner-CV mt", "",
             "Question: which of the design variants already measured does the paper's own "
             "criterion, the mean inner-validation mt, choose? Answer: "
             + ", ".join(f"{k} {v}" for k, v in doc["chosen"].items()) + ".", "",
             f"Command: `{doc['command']}` ({doc['minutes']} min). Machine: {doc['machine']}.",
             "", __doc__.split("\n\n", 1)[1].split("Run:")[0].strip(), ""]
    for r in doc["rounds"]:
        lines += [f"## {r['round']}", "",
                  "| " + " | ".join(r["fields"]) + " | inner mt | balanced accuracy % |",
                  "|" + "---|" * (len(r["fields"]) + 2)]
        for row in r["rows"]:
            mark = (" **(chosen)**" if row["values"] == r["chosen"] else "") + (
                " (present design)" if row["values"] == r["present"] else "")
            lines.append("| " + " | ".join(row["values"]) + f"{mark} | {row['mt']:.4f} | "
                         f"{row['balanced']:.1f} |")
        lines.append("")
    refs = doc.get("references", {})
    if refs:
        lines += ["References (no fit, the same inner-validation pools): "
                  + "; ".join(f"{k}: mt {v:.4f}" for k, v in refs.items())
                  + ". mt = accuracy + mean probability of the appropriate class - its "
                  "spread, over 1.33 s before to 1 s after the event; on these sequences "
                  "most frames of that window are crossing frames, so a predictor that "
                  "always says crossing scores high. Choosing by mt, as the paper does, "
                  "favours designs that lean towards crossing; the report's balanced "
                  "accuracy and per-type tables show the cost.", ""]
    lines += ["The paper's mean inner-validation mt on JAAD: FLDCRF 1.3640, LDCRF 1.3627 "
              "([paper-results.md](../../../docs/paper-results.md)); ours above is FLDCRF 1/1's "
              "(the rounds' probe), not the selected setting's."]
    return lines


if __name__ == "__main__":
    sys.exit(main())
