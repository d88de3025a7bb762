"""What issue 13's track-age bound asks of the JAAD systems' scores, and what the scores allow.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.age_bound [--jaad PATH]
          [--report reports/jaad] [--records .cache/jaad_replication]
          [--out reports/jaad/studies/age_bound.md]

No fitting, nothing chosen: it reads the committed report's records (``--report``/systems),
its replication summary (``--report``/replication.json) and, where present, the
replication's own records (``--records``, written by
``pystanfldcrf.experiments.jaad.studies.replication``).

The bound: crossing and standing accuracy per 10-frame bin of track age may spread by at
most 20 points. Write c and s for the two accuracies of a bin, lean = (c + 100 - s) / 2 (the
share of frames predicted crossing, averaged over the two types) and balanced = (c + s) / 2.
Then c = balanced + lean - 50 and s = balanced - lean + 50, so between any two bins the
changes of c and s add up to twice the change of balanced, and the larger of the two types'
spreads is at least the spread of balanced (``jaad.report.analysis.lean_and_balance``).

1. *Lean and balanced by draw* (replication.json): per replication run and system, the
   spread of each part beside the two spreads.
2. *What re-thresholding could do* (committed records, seed 0): per age bin the AUC of the
   system's P(crossing) for crossing against standing frames, the balanced accuracy it
   has, and the highest balanced accuracy any threshold on P(crossing) reaches in that bin
   (``best_balanced_accuracy``). That last one uses the test frames' labels: an upper bound
   on every system that changes the decision per age bin (an age-dependent prior or
   threshold), not a system. If the best any threshold reaches in the weakest bin is more
   than 20 points below what the system already has in its strongest bin, no such change
   meets the bound without lowering the strongest bin: the bound then needs more evidence
   in the weak bins, not another decision rule.
3. *The same on every replication run* whose records are in ``--records`` (FLDCRF only:
   the replication fits no LSTM).
4. *Within the sequences or between them* (committed records and every replication run's):
   the spread that only the sequences' composition makes (each frame scored at its
   sequence's accuracy), and the spreads of a trend-free null (each sequence's right and
   wrong frames rotated by a random offset), with the share of null draws within the bound
   and the p-value of the observed spread (``jaad.report.analysis.age_trend_null``). It
   says whether a spread is a trend inside the sequences, and how often a system with no
   such trend would meet the bound on the same sequences.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import aligned_table, records
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.report.analysis import (
    AGE_BINS,
    AGE_MIN_FRAMES,
    AGE_SPREAD_BOUND,
    age_bin_index,
    age_trend_null,
    auc,
    best_balanced_accuracy,
    lean_and_balance,
    value_spread,
)
from pystanfldcrf.experiments.jaad.report.replication import load_replication
from pystanfldcrf.experiments.jaad.studies import study_parser
from pystanfldcrf.experiments.reporting import fmt, table_row
from pystanfldcrf.machine import machine_description

#: the committed report's systems: (model, feature set)
_SYSTEMS = (("fldcrf", "mtn"), ("fldcrf", "mtn+veh"), ("fldcrf", "mtn+veh+sta"),
           ("lstm", "mtn"), ("lstm", "mtn+veh"))


def replication_rows(data: dict) -> list[str]:
    """Per replication run and system: the crossing / standing spreads and the spreads of
    the lean and of the balanced accuracy."""
    lines = ["| run | system | spread crossing / standing | lean by age | lean spread | "
             "balanced by age | balanced spread |", "|---|---|---|---|---|---|---|"]
    for key, run in data["runs"].items():
        for name, summary in run["systems"].items():
            parts = lean_and_balance(summary["ages"])
            lean = [parts[b]["lean"] for b in AGE_BINS if b in parts]
            bal = [parts[b]["balanced"] for b in AGE_BINS if b in parts]
            sp = summary["spread"]
            lines.append(
                f"| {key} | {name} | {fmt(sp.get('crossing'))} / {fmt(sp.get('standing'))} | "
                + " ".join(f"{v:.0f}" for v in lean) + f" | {fmt(value_spread(lean))} | "
                + " ".join(f"{v:.0f}" for v in bal) + f" | {fmt(value_spread(bal))} |")
    return lines


def bin_scores(table, starts: dict[str, int]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per age bin with at least AGE_MIN_FRAMES crossing and standing frames: the
    P(crossing) of its crossing frames and of its standing frames."""
    age = table["seq"].map(starts).to_numpy() + table["frame"].to_numpy()
    table = table.assign(bin=age_bin_index(age), p_cross=1.0 - table["p_stop"])
    out = {}
    for b, label in enumerate(AGE_BINS):
        sub = table[table["bin"] == b]
        pos = sub.loc[sub["type"] == "crossing", "p_cross"].to_numpy(float)
        neg = sub.loc[sub["type"] == "standing", "p_cross"].to_numpy(float)
        if min(len(pos), len(neg)) >= AGE_MIN_FRAMES:
            out[label] = (pos, neg)
    return out


def bound_rows(name: str, per_bin: dict) -> tuple[list[str], dict]:
    """Rows of section 2 for one system, and its summary: the best bin's balanced accuracy
    as it is, the weakest bin's best over thresholds, and the gap between them."""
    has, best, area = {}, {}, {}
    for b, (pos, neg) in per_bin.items():
        has[b] = 50.0 * (np.mean(pos >= 0.5) + np.mean(neg < 0.5))
        best[b] = best_balanced_accuracy(pos, neg)
        area[b] = auc(pos, neg)
    rows = []
    for what, vals, digits in (("AUC", area, 2), ("balanced, as it is", has, 0),
                               ("balanced, best threshold", best, 0)):
        rows.append(f"| {name} | {what} | " + " | ".join(
            f"{vals[b]:.{digits}f}" if b in vals else "-" for b in AGE_BINS) + " |")
    strongest = max(has, key=has.get)
    weakest = min(best, key=best.get)
    gap = has[strongest] - best[weakest]
    return rows, {"strongest": strongest, "has": has[strongest], "weakest": weakest,
                  "best": best[weakest], "gap": gap,
                  "spread_best": value_spread(best.values())}


def replication_records(data: dict, cache: Path, jaad) -> tuple[list[tuple], list[str]]:
    """Every replication run's FLDCRF records in ``cache``: ([(run key, system name,
    scored, starts)], the runs / systems without a record)."""
    found, missing = [], []
    for key, run in data["runs"].items():
        prep = jp.prepare_sequences(jaad, run["mode"], False, run["seed"])
        starts = {s.id: int(s.start) for s in prep.sequences}
        for model, fs in _SYSTEMS:
            name = f"{model.upper()}-{fs}"
            if name not in run["systems"]:
                continue
            got = records.load_record(cache / key, name,
                                      jp.system_fingerprint(prep, model, fs, run["seed"]))
            if got is None:
                missing.append(f"{key} {name}")
            else:
                found.append((key, name, got[1], starts))
    return found, missing


def replication_bound_rows(found: list[tuple]) -> list[str]:
    """Section 3: per replication run and FLDCRF system, the AUC by age bin and the gap of
    :func:`bound_rows`."""
    lines = ["| run | system | AUC by age | gap | gap within the bound |",
             "|---|---|---|---|---|"]
    for key, name, scored, starts in found:
        per_bin = bin_scores(aligned_table(scored), starts)
        _, summary = bound_rows(name, per_bin)
        areas = " ".join(f"{auc(*per_bin[b]):.2f}" for b in AGE_BINS if b in per_bin)
        lines.append(f"| {key} | {name} | {areas} | {summary['gap']:.1f} | "
                     f"{'yes' if summary['gap'] <= AGE_SPREAD_BOUND else 'no'} |")
    return lines


#: draws of the trend-free null of section 4
NULL_DRAWS = 2000


def trend_null_rows(run: str, name: str, scored, starts: dict[str, int]) -> list[str]:
    """Section 4's rows of one run and system: per flat type the observed spread, the
    composition's, and the trend-free null's median, share within the bound and p."""
    return [table_row([run, name, typ, int(r["sequences"]), f"{r['observed']:.1f}",
                       f"{r['composition']:.1f}", f"{r['null_median']:.1f}",
                       f"{100 * r['null_within_bound']:.0f} %", f"{r['p_at_least']:.3f}"])
            for typ, r in age_trend_null(scored, starts, n_draws=NULL_DRAWS).items()]


def main(argv: list[str] | None = None) -> int:
    ap = study_parser(__doc__)
    ap.add_argument("--report", type=Path, default=Path("reports/jaad"),
                    help="folder of the committed report (systems/, replication.json)")
    ap.add_argument("--records", type=Path, default=Path(".cache/jaad_replication"),
                    help="the replication's records "
                         "(pystanfldcrf.experiments.jaad.studies.replication --records)")
    ap.add_argument("--out", type=Path, default=Path("reports/jaad/studies/age_bound.md"))
    args = ap.parse_args(argv)
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    data = load_replication(args.report, jp.system_design())
    if data is None:
        print(f"no replication.json under {args.report}: run "
              f"pystanfldcrf.experiments.jaad.studies.replication",
              file=sys.stderr)
        return 2
    prep = jp.prepare_sequences(args.jaad, "paper", False, jp.DESIGN_SEED)
    starts = {s.id: int(s.start) for s in prep.sequences}
    section2, section4, summaries = [], [], {}
    for model, fs in _SYSTEMS:
        name = f"{model.upper()}-{fs}"
        got = records.load_record(args.report, name,
                                  jp.system_fingerprint(prep, model, fs, jp.DESIGN_SEED))
        if got is None:
            print(f"no record of {name} under {args.report}: run `pystanfldcrf reproduce "
                  "jaad` first", file=sys.stderr)
            return 2
        rows, summaries[name] = bound_rows(name, bin_scores(aligned_table(got[1]), starts))
        section2 += rows
        section4 += trend_null_rows("committed (paper-seed0)", name, got[1], starts)
    found, missing = replication_records(data, args.records, args.jaad)
    lines = [
        "# JAAD: what the track-age bound asks of the scores, and what they allow", "",
        f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.age_bound --out "
        f"{args.out}`. "
        f"Machine: {machine_description()}.", "",
        "No fitting, nothing chosen (module docstring of "
        "`pystanfldcrf.experiments.jaad.studies.age_bound`). "
        "Crossing and standing frames only, track-age bins where both types have at least "
        f"{AGE_MIN_FRAMES} frames. With c, s the crossing and standing accuracy of a bin, "
        "*lean* = (c + 100 - s) / 2 (the share of frames predicted crossing, averaged over "
        "the two types) and *balanced* = (c + s) / 2: c = balanced + lean - 50, "
        "s = balanced - lean + 50, so the larger of the two types' age spreads is at least "
        f"the spread of *balanced*. The bound of {AGE_SPREAD_BOUND:g} points thus needs "
        "both parts flat: a flat lean (the prediction does not follow the age of the "
        "track) and a flat balanced accuracy (a frame of a pedestrian just seen, far away, "
        "told apart as well as one of a pedestrian watched for seconds from nearby).", "",
        f"## 1. Lean and balanced accuracy on every replication run ({args.report}/"
        "replication.json)", "",
        "Per age bin with both types present (from the first such bin), rounded; spreads "
        "in points.", "", *replication_rows(data), "",
        "## 2. What changing the decision per age bin could do (committed records, paper "
        "draw, seed 0)", "",
        "Per age bin: the AUC of P(crossing) for crossing against standing frames; the "
        "balanced accuracy the system has (decision at P = 0.5); the highest any threshold "
        "on P(crossing) reaches in that bin. The last uses the test frames' labels: an "
        "upper bound on any age-dependent prior or threshold over these scores, not a "
        "system.", "",
        "| system | per bin | " + " | ".join(AGE_BINS) + " |",
        "|" + "---|" * (len(AGE_BINS) + 2), *section2, "",
        "The gap below: the balanced accuracy the system has in its strongest bin minus the "
        "best any threshold reaches in its weakest. Above "
        f"{AGE_SPREAD_BOUND:g}, no decision rule over these scores meets the bound without "
        "lowering the strongest bin.", "",
        "| system | strongest bin, as it is | weakest bin, best threshold | gap | spread of "
        "the best-threshold row | gap within the bound |", "|---|---|---|---|---|---|"]
    for name, s in summaries.items():
        lines.append(f"| {name} | {s['strongest']}: {s['has']:.1f} | {s['weakest']}: "
                     f"{s['best']:.1f} | {s['gap']:.1f} | {fmt(s['spread_best'])} | "
                     f"{'yes' if s['gap'] <= AGE_SPREAD_BOUND else 'no'} |")
    lines += ["", f"## 3. The same on every replication run ({args.records})", "",
              "Per run, FLDCRF systems (the replication fits no LSTM): the AUC of "
              "P(crossing) for crossing against standing frames per age bin (from the first "
              "bin with both types present) and the gap of section 2.", "",
              *replication_bound_rows(found)]
    if missing:
        lines += ["", f"No record in {args.records} (run "
                  "`python -m pystanfldcrf.experiments.jaad.studies.replication "
                  "--static --all` to make them): " + ", ".join(missing) + "."]
    # the replication's paper-seed0 run refits the committed draw (same records): not twice
    for key, name, scored, run_starts in found:
        if key != f"paper-seed{jp.DESIGN_SEED}":
            section4 += trend_null_rows(key, name, scored, run_starts)
    lines += ["", "## 4. Within the sequences or between them", "",
              "The spread of a type can come from which sequences reach which track ages "
              "(a draw whose easy pedestrians have long tracks rises with age although no "
              "sequence does) or from each sequence growing more accurate as its track "
              "ages (`jaad.report.analysis.age_trend_null`). *Composition*: the spread when "
              "every frame of a sequence is scored at that sequence's own accuracy. "
              "*Trend-free null*: each sequence's run of right and wrong frames rotated by "
              f"a random offset ({NULL_DRAWS} draws), which keeps its accuracy, its frames' "
              "ages and how long its runs are, and breaks any tie between being right and "
              "the track's age: the spreads a system with no trend inside its sequences "
              "would show on these sequences. *Within the bound*: the share of those "
              f"draws with a spread of at most {AGE_SPREAD_BOUND:g}; *p*: the share with "
              "a spread at least the observed one. The replication's "
              f"paper-seed{jp.DESIGN_SEED} run is the committed draw refitted, so its rows "
              "are the committed ones.", "",
              "| run | system | type | sequences | observed spread | composition | "
              "trend-free null, median | trend-free null within the bound | p |",
              "|---|---|---|---|---|---|---|---|---|", *section4,
              "", f"({(time.perf_counter() - t0) / 60:.1f} min)", ""]
    atomic.write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
