"""Which vehicle-context columns, on the inner cross-validation of several draws at once.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.pooled_context
          [--seeds 0,1,2,3,4,5] [--jobs 2] [--out reports/jaad/studies/context_pooled.md]

The five earlier selections (reports/jaad/NOTES.md) each ran on the inner CV of one draw
(seed 0), where a track-age spread of 15 standing sequences moves by tens of points from
draw to draw (replication.md). This round measures the vehicle context's columns on the
inner CV of every draw of ``--seeds`` (the paper draws of
``pystanfldcrf.experiments.jaad.studies.replication``,
present rules), the rest of the design as the systems' (FLDCRF 1/1, the systems' motion
columns, sequence weights and transition prior, filtered from the track's start). The outer
test parts play no part.

Variants (fixed before the run): ``ego_dep`` and the three ego-velocity columns (the
systems' mtn+veh); the ego velocity without ``ego_dep``; ``ego_dep`` without the ego
velocity; no vehicle context (mtn; a reference, not eligible: issue 13's bound is on the
context system). Rule (fixed before the run): the training-design rule of
``studies.diagnostics`` on the mean over the draws of each variant's inner summary (at least
60 % mean balanced accuracy over the paper's six windows, then the smallest larger-of-the-two
age spreads, crossing and standing, variants within 1 point tied, the tie to the higher
balanced accuracy).
"""

from __future__ import annotations

import logging
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from pystanfldcrf.evaluation import WINDOWS, nested_folds
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.features import system_columns, track_table
from pystanfldcrf.experiments.jaad.report import analysis as ja
from pystanfldcrf.experiments.jaad.report.sections import lean_table
from pystanfldcrf.experiments.jaad.studies import diagnostics as jd
from pystanfldcrf.experiments.jaad.studies import publish_choice, study_parser
from pystanfldcrf.features import EGO_COLUMNS
from pystanfldcrf.machine import machine_description

#: variant name -> which vehicle-context columns it keeps
CONTEXT_VARIANTS: dict[str, list[str]] = {
    "ego_dep + ego velocity (systems)": EGO_COLUMNS,
    "ego velocity": [c for c in EGO_COLUMNS if c != "ego_dep"],
    "ego_dep": ["ego_dep"],
    "none (mtn, reference)": [],
}
REFERENCE = "none (mtn, reference)"


def variant_columns(table, keep: list[str]) -> list[str]:
    """The systems' mtn+veh columns of ``table`` (as at the round's time: no box shape) with
    only ``keep`` of the ego columns."""
    return [c for c in system_columns("mtn+veh", table.columns, box_shape=())
            if c not in EGO_COLUMNS or c in keep]


def draw_round(seed: int, jobs: int, jaad, variants: dict | None = None) -> dict[str, dict]:
    """Inner summaries (``jd.inner_summary``) of every variant (name -> columns: table ->
    the columns it uses; default :data:`CONTEXT_VARIANTS`) on one draw."""
    prep = jp.prepare_sequences(jaad, "paper", False, seed)
    seqs = prep.sequences
    starts = {s.id: int(s.start) for s in seqs}
    plan = nested_folds([s.video for s in seqs], [s.type for s in seqs], 5, 4, seed)
    tables = {s.id: track_table(s) for s in seqs}
    print(f"seed {seed}:", file=sys.stderr)
    if variants is None:
        variants = {name: partial(variant_columns, keep=keep)
                    for name, keep in CONTEXT_VARIANTS.items()}
    results = jd.design_round(jobs, seqs, plan, 1, 1, starts,
                              {(name,): (tables, cols) for name, cols in variants.items()})
    return {key[0]: r for key, r in results.items()}


def pooled(per_draw: dict[int, dict[str, dict]]) -> dict[str, dict]:
    """Per variant, the mean over the draws of the balanced accuracy, of each spread and of
    each type's accuracy per age bin (bins present on every draw)."""
    out = {}
    for name in next(iter(per_draw.values())):
        rs = [per_draw[s][name] for s in per_draw]
        ages = {t: {b: float(np.mean([r["ages"][t][b] for r in rs]))
                    for b in ja.AGE_BINS if all(b in r["ages"].get(t, {}) for r in rs)}
                for t in ("crossing", "standing")}
        out[name] = {"balanced": float(np.mean([r["balanced"] for r in rs])),
                     "balanced_windows": {w: float(np.mean([r["balanced_windows"][w]
                                                            for r in rs])) for w in WINDOWS},
                     "spread": {t: float(np.mean([r["spread"][t] for r in rs]))
                                for t in ("crossing", "standing")},
                     "ages": ages}
    return out


def round_main(argv: list[str] | None, doc: str, module: str, title: str, default_out: str,
               variants: dict | None, reference: str | None, preamble=None) -> int:
    """A pooled inner-CV round: score ``variants`` (name -> columns: table -> the columns it
    uses; None: :data:`CONTEXT_VARIANTS`) on the draws of ``--seeds``, choose among the ones other
    than ``reference`` by the training-design rule and write the page (``title``; the lines
    of ``preamble(args)``, if given, before its tables)."""
    ap = study_parser(doc)
    ap.add_argument("--seeds", default="0,1,2,3,4,5", help="draws (default 0-5)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel fits (default 1)")
    ap.add_argument("--out", type=Path, default=Path(default_out))
    args = ap.parse_args(argv)
    try:
        seeds = [int(v) for v in args.seeds.split(",")]
    except ValueError:
        ap.error(f"--seeds: comma-separated integers, got {args.seeds!r}")
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    per_draw = {seed: draw_round(seed, args.jobs, args.jaad, variants) for seed in seeds}
    mean = pooled(per_draw)
    eligible = {k: v for k, v in mean.items() if k != reference}
    chosen = jd.choose_training(eligible)
    wall = time.perf_counter() - t0
    lines = [f"# {title}", "",
             f"Command: `.venv/bin/python -m {module} --seeds "
             f"{args.seeds} --jobs {args.jobs} --out {args.out}` ({wall / 60:.1f} min). "
             f"Machine: {machine_description()}.", "",
             f"Module docstring of `{module}`: variants and rule, "
             "fixed before the run; inner validation parts of the 5 outer training parts of "
             f"each draw (seeds {args.seeds}, paper draws, present rules); outer test parts "
             "not used. Balanced = mean of the four per-type accuracies, mean over the six "
             "windows; spreads = crossing / standing track-age spreads (bins >= "
             f"{ja.AGE_MIN_FRAMES} frames), mean over the outer training parts.", "",
             *(preamble(args) if preamble is not None else []),
             "## Mean over the draws", "",
             "Last column: the spreads of the accuracies averaged over the draws' outer "
             "training parts first (bins 10-19 to 60+); a max - min of noisy bins is larger "
             "than that of their means, so the gap between the two shows how much of a "
             "spread on one pool is noise.", "",
             "| variant | balanced | spread crossing | spread standing | larger | spreads of "
             "the mean accuracies |", "|---|---|---|---|---|---|"]
    for name, r in mean.items():
        mark = " **(chosen)**" if name == chosen else (
            " (not eligible)" if name == reference else "")
        of_means = " / ".join(
            f"{ja.value_spread(v for b, v in r['ages'][t].items() if b != ja.AGE_BINS[0]):.1f}"
            for t in ("crossing", "standing"))
        lines.append(f"| {name}{mark} | {r['balanced']:.1f} | {r['spread']['crossing']:.1f} "
                     f"| {r['spread']['standing']:.1f} | {max(r['spread'].values()):.1f} | "
                     f"{of_means} |")
    lines += ["", "Lean and balanced accuracy by track age (mean over the draws of the "
              "inner-validation accuracies; `jaad.report.analysis.lean_and_balance`; bin 0-9 "
              "left out: it holds only each sequence's first frame, age 9):", "",
              *lean_table({name: {t: {b: {"accuracy": v, "n": ja.AGE_MIN_FRAMES}
                                      for b, v in r["ages"][t].items() if b != ja.AGE_BINS[0]}
                                  for t in r["ages"]} for name, r in mean.items()},
                          first="variant")]
    lines += ["", "## Per draw", "", "| seed | variant | balanced | spread crossing | "
              "spread standing |", "|---|---|---|---|---|"]
    for seed, rs in per_draw.items():
        for name, r in rs.items():
            lines.append(f"| {seed} | {name} | {r['balanced']:.1f} | "
                         f"{r['spread']['crossing']:.1f} | {r['spread']['standing']:.1f} |")
    floor = ("" if any(r["balanced"] >= jd.TRAINING_FLOOR for r in eligible.values()) else
             f" No eligible variant reaches the rule's floor of {jd.TRAINING_FLOOR:g} % mean "
             "balanced accuracy, so the rule compares them all (as "
             "`studies.diagnostics.choose_training` does).")
    lines += ["", f"Chosen by the rule: **{chosen}** (mean balanced "
              f"{mean[chosen]['balanced']:.1f} %, larger spread "
              f"{max(mean[chosen]['spread'].values()):.1f}).{floor}", ""]
    return publish_choice(args.out, lines, chosen, wall)


def main(argv: list[str] | None = None) -> int:
    return round_main(argv, __doc__, "pystanfldcrf.experiments.jaad.studies.pooled_context",
                      "JAAD: the vehicle-context columns on the inner CV of several draws",
                      "reports/jaad/studies/context_pooled.md", None, REFERENCE)


if __name__ == "__main__":
    raise SystemExit(main())
