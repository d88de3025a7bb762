"""Why the JAAD systems score as they do: references and feature ablations on the protocol's
outer folds.

Run:  .venv/bin/python benchmarks/jaad_diagnostics.py [--jaad PATH] [--setting 1/1]
          [--out reports/jaad/diagnostics.md]

Not the protocol: one fixed FLDCRF setting (default 1/1, the one the nested CV selects in
nearly every fold) fitted on each of the 5 outer training parts of the JAAD plan (paper
draw, seed 0, the same folds as `pystanfldcrf reproduce jaad`) and scored on the outer
test parts, for variants of the motion features:

- lateral displacement ``paper`` (appendix B, the systems' default), ``pinhole`` (exact
  removal of depth motion) or ``raw`` (no removal);
- ``signed`` (positive = to the right in the image, the paper's convention as we read it)
  or ``oriented`` (multiplied by -sign(box centre - principal point), so positive = towards
  the image centre, i.e. towards the ego vehicle's path, whichever side the pedestrian is
  on): a linear potential on signed velocities cannot tell walking from standing when
  pedestrians walk both ways;
- with or without the JAAD vehicle context (ego depth, ego velocity).

Beside them, three references on the same sequences: the two constant predictors and the
*training-label oracle* (predicts each frame's training label, i.e. knows the future up to
pred_ahead = 1.33 s): what a perfect fit of the training labels would score in the paper's
windows.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from pystanfldcrf import FLDCRF
from pystanfldcrf.datasets import jaad_report as jr
from pystanfldcrf.datasets.jaad_features import approximate_camera
from pystanfldcrf.evaluation import (
    CROSSING,
    NOT_CROSSING,
    SEQUENCE_TYPES,
    ScoredSequences,
    aligned_table,
    balanced_accuracy,
    constant_predictor,
    mt_components,
    nested_folds,
    window_table,
)
from pystanfldcrf.features import EGO_COLUMNS, MOTION_COLUMNS, track_features
from pystanfldcrf.machine import machine_description

VARIANTS = [  # (lateral method, orientation, vehicle context)
    ("paper", "signed", False), ("pinhole", "signed", False), ("raw", "signed", False),
    ("paper", "oriented", False), ("pinhole", "oriented", False),
    ("paper", "signed", True), ("pinhole", "oriented", True),
]


def variant_features(seq, method: str, orientation: str, veh: bool) -> np.ndarray:
    """(T, D) features of one sequence for a variant (see the module docstring)."""
    cam = approximate_camera(*seq.image_size)
    tab = track_features(seq.track_boxes, seq.track_observed, camera=cam,
                         ego_labels=list(seq.track_ego), frame_ids=seq.track_frames,
                         method=method)
    x = tab[MOTION_COLUMNS].to_numpy(float)
    if orientation == "oriented":
        centre = 0.5 * (tab["x1"] + tab["x2"]).to_numpy() - cam.cx
        x = x * -np.sign(centre)[:, None]
    if veh:
        x = np.column_stack([x, tab[EGO_COLUMNS].to_numpy(float)])
    return x[seq.start:seq.stop]


def scored_of(seqs, proba) -> ScoredSequences:
    return ScoredSequences(proba, [NOT_CROSSING, CROSSING], [s.type for s in seqs],
                           [s.event for s in seqs], [s.id for s in seqs], 15.0)


def summary(sc: ScoredSequences) -> dict:
    table = aligned_table(sc)
    per_type = window_table(table, {t: [t] for t in SEQUENCE_TYPES})
    return {"per_type": per_type, "overall": window_table(table)["overall"],
            "balanced_2": balanced_accuracy(per_type, "2-0"),
            "balanced_post": balanced_accuracy(per_type, "0-(-1)"),
            "mt": mt_components(table)["mt"]}


def cv_predict(seqs, X, plan, layers: int, states: int) -> tuple[list[np.ndarray], float]:
    proba: list[np.ndarray | None] = [None] * len(seqs)
    t0 = time.perf_counter()
    for fold in plan:
        model = FLDCRF(n_layers=layers, n_states=states, standardize=True, random_state=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit([X[i] for i in fold.train], [seqs[i].labels() for i in fold.train])
        for i, p in zip(fold.test, model.predict_proba([X[i] for i in fold.test],
                                                       mode="filter"), strict=True):
            proba[i] = np.asarray(p)
    return proba, time.perf_counter() - t0


def _f(v) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def row(name: str, s: dict) -> str:
    pt = s["per_type"]
    return (f"| {name} | " + " | ".join(_f(pt[t]["2-0"]) for t in SEQUENCE_TYPES) + " | "
            + " | ".join(_f(pt[t]["0-(-1)"]) for t in SEQUENCE_TYPES)
            + f" | {_f(s['overall']['2-0'])} | {_f(s['balanced_2'])} | "
            f"{_f(s['balanced_post'])} | {s['mt']:.3f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jaad", default=None, help="JAAD folder (default: as reproduce jaad)")
    ap.add_argument("--setting", default="1/1", help="FLDCRF layers/states (default 1/1)")
    ap.add_argument("--out", type=Path, default=Path("reports/jaad/diagnostics.md"))
    args = ap.parse_args(argv)
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    layers, states = (int(v) for v in args.setting.split("/"))
    t_start = time.perf_counter()
    prep = jr.prepare_sequences(args.jaad, "paper", False, 0)
    seqs = prep.sequences
    plan = nested_folds([s.video for s in seqs], [s.type for s in seqs], 5, 4, 0)
    any_sc = scored_of(seqs, [np.zeros((s.n_frames, 2)) for s in seqs])
    oracle = scored_of(seqs, [np.eye(2)[s.labels()] for s in seqs])
    refs = [("always crossing", summary(constant_predictor(any_sc, CROSSING))),
            ("always not-crossing", summary(constant_predictor(any_sc, NOT_CROSSING))),
            ("training-label oracle", summary(oracle))]
    results = []
    for method, orientation, veh in VARIANTS:
        X = [variant_features(s, method, orientation, veh) for s in seqs]
        proba, secs = cv_predict(seqs, X, plan, layers, states)
        name = f"{method}, {orientation}" + (", +veh" if veh else "")
        results.append((name, summary(scored_of(seqs, proba))))
        print(f"{name}: balanced 2-0 {results[-1][1]['balanced_2']:.1f} ({secs:.0f} s)",
              file=sys.stderr)
    wall = time.perf_counter() - t_start
    head = ("| features | " + " | ".join(f"{t} 2-0" for t in SEQUENCE_TYPES) + " | "
            + " | ".join(f"{t} 0-(-1)" for t in SEQUENCE_TYPES)
            + " | overall 2-0 | balanced 2-0 | balanced 0-(-1) | mt |")
    sep = "|" + "---|" * 13
    lines = [
        "# JAAD diagnostics: references and motion-feature ablations", "",
        f"Command: `.venv/bin/python benchmarks/jaad_diagnostics.py --setting {args.setting}` "
        f"({wall / 60:.1f} min). Machine: {machine_description()}.", "",
        (__doc__ or "").split("\n\n", 1)[1].strip(), "",
        f"Accuracies in % on the outer test folds (FLDCRF {layers}/{states}, filtered "
        "probabilities); *balanced* = mean of the four types; mt = the paper's selection "
        "metric on the outer test predictions.", "",
        "## References", "", head, sep, *[row(n, s) for n, s in refs], "",
        f"## Feature variants (FLDCRF {layers}/{states})", "", head, sep,
        *[row(n, s) for n, s in results], "",
        "## Reading", "",
        *reading(refs, results, prep.counts), ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(args.out)
    print(f"wrote {args.out} ({wall / 60:.1f} min)", file=sys.stderr)
    return 0


def reading(refs, results, counts: dict[str, int]) -> list[str]:
    """The conclusions, with the numbers they rest on taken from this run."""
    r = dict(results)
    ref = dict(refs)
    base, orient = r["paper, signed"], r["paper, oriented"]
    pt, po = base["per_type"], orient["per_type"]
    return [
        f"- The pooled window accuracies reward the majority class: always predicting "
        f"crossing scores {_f(ref['always crossing']['overall']['2-0'])} % overall in 2-0 s "
        f"(crossing + starting are {counts['crossing'] + counts['starting']} of the "
        f"{sum(counts.values())} sequences), more than every fitted variant below; balanced "
        "accuracy removes that advantage (50 % for both constant predictors).",
        f"- Even a perfect fit of the training labels scores "
        f"{_f(ref['training-label oracle']['per_type']['stopping']['2-0'])} % on stopping "
        f"and {_f(ref['training-label oracle']['per_type']['starting']['2-0'])} % on "
        "starting in 2-0 s: with pred_ahead = 1.33 s the frames from 2 s to 1.33 s before "
        "the event carry the other class.",
        f"- With the systems' signed motion features, stopped pedestrians are called "
        f"crossing: stopping {_f(pt['stopping']['0-(-1)'])} % and standing "
        f"{_f(pt['standing']['0-(-1)'])} % correct in the second after the event. "
        f"Orienting the features towards the vehicle's path lifts these to "
        f"{_f(po['stopping']['0-(-1)'])} % and {_f(po['standing']['0-(-1)'])} % but drops "
        f"starting (2-0 s) from {_f(pt['starting']['2-0'])} % to {_f(po['starting']['2-0'])} "
        "%: before the start the pedestrian stands, so a model that sees standing answers "
        "not-crossing. The balanced accuracy moves from "
        f"{_f(base['balanced_2'])} to {_f(orient['balanced_2'])} % (2-0 s): the variants "
        "trade one type against another rather than predicting better.",
        f"- Oriented features describe the present much better: balanced accuracy in the "
        f"second after the event {_f(base['balanced_post'])} % (signed) vs "
        f"{_f(orient['balanced_post'])} % (oriented). The exact (pinhole) removal of depth "
        f"motion gives the best balanced 2-0 s accuracy of the signed variants "
        f"({_f(r['pinhole, signed']['balanced_2'])} vs {_f(base['balanced_2'])} % for "
        "the paper's construction).",
        "- The motion features alone cannot separate standing-then-starting from "
        "standing-throughout, nor walking-then-stopping from walking-then-crossing, before "
        "the event; that is what the context features are for. Here the JAAD ego context "
        "(depth from box height, ego-velocity label) does not help: balanced 2-0 s "
        f"{_f(base['balanced_2'])} -> {_f(r['paper, signed, +veh']['balanced_2'])} % "
        "(paper, signed) and "
        f"{_f(r['pinhole, oriented']['balanced_2'])} -> "
        f"{_f(r['pinhole, oriented, +veh']['balanced_2'])} % (pinhole, oriented).",
        f"- The selection metric mt (eq. 9 as implemented: pooled accuracy + mean "
        f"appropriate-class probability - mean per-type std) scores the constant 'always "
        f"crossing' predictor {ref['always crossing']['mt']:.3f}, above every fitted "
        f"variant ({max(v['mt'] for _, v in results):.3f} at best): with the paper's type "
        "mix it rewards confident majority-class answers and penalises any "
        "sequence-to-sequence variation, which is consistent with the nested CV choosing "
        "the smallest model (1/1) in nearly every fold.",
    ]


if __name__ == "__main__":
    raise SystemExit(main())
