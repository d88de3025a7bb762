"""How much of the JAAD report is the draw: the committed design rerun on other seeds.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.replication
          [--seeds 0,1,2,3,4,5] [--all] [--static] [--jobs 2]
          [--out reports/jaad/studies/replication.md]

The committed report (``pystanfldcrf reproduce jaad``, seed 0) is one draw of the paper's
120 sequences (the five sequences the paper names always in it, the rest drawn by the
seed) and one draw of the 5 outer x 4 inner folds. Its FLDCRF-(mtn+veh) track-age spread
of the standing type rests on 15 sequences. This script reruns the full protocol of the
committed design - nothing changed, nothing chosen - for FLDCRF-(mtn) and FLDCRF-(mtn+veh)
with other seeds (``--seed`` of ``reproduce jaad``: the draw, the folds and the fits), and
with ``--all`` once on every eligible sequence (seed 0), and tabulates per run what the
issue's criteria look at: the track-age spread of crossing and standing (bins >= 30
frames), the window accuracies beside the paper's, the balanced accuracy and the vehicle
context's gain.

Fixed before any of these runs: the seeds (0-5; seed 0 recomputes the committed report's
two systems, a check that a rerun gives the same numbers), the systems, the all-sequences
run, and that every run is reported. No setting, feature or sequence is chosen from it;
the committed report stays the issue's measurement.

``--static`` adds the report's third FLDCRF system, FLDCRF-(mtn+veh+sta) (beyond the
paper), on the paper draws; it was added after the two systems above had been run and seen,
so that every FLDCRF system of the report is replicated, and is reported in a section of
its own.

Each system's record (outer-test predictions) is kept under ``--records`` (default
``.cache/jaad_replication``, not committed), so an interrupted run resumes where it
stopped; ``replication.json`` beside the report keeps the per-run figures the report is
made from, each with the design it was made with: runs of an earlier design are dropped when
the script next writes it (and the JAAD README's notice ignores them), so a report never
mixes two designs.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import records
from pystanfldcrf.evaluation.metrics import WINDOWS, balanced_accuracy
from pystanfldcrf.evaluation.plots import plot_binned_accuracy
from pystanfldcrf.evaluation.results import system_name
from pystanfldcrf.experiments.jaad import protocol
from pystanfldcrf.experiments.jaad.protocol import DESIGN_SEED
from pystanfldcrf.experiments.jaad.report.analysis import (
    AGE_BINS,
    AGE_MIN_FRAMES,
    AGE_SPREAD_BOUND,
    FLAT_TYPES,
    age_spread,
    age_spread_interval,
    spreads_within_bound,
    track_age_accuracy,
)
from pystanfldcrf.experiments.jaad.report.paper import paper_row
from pystanfldcrf.experiments.jaad.report.replication import current_runs
from pystanfldcrf.experiments.jaad.studies import study_parser
from pystanfldcrf.experiments.reporting import fmt, table_head
from pystanfldcrf.machine import machine_description

logger = logging.getLogger("jaad_replication")
MODULE = "pystanfldcrf.experiments.jaad.studies.replication"  # run as python -m MODULE

_SYSTEMS = ("mtn", "mtn+veh")
#: with --static, on the paper draws: the report's third FLDCRF system (beyond the paper)
STATIC = "mtn+veh+sta"
MAIN = "FLDCRF-mtn+veh"
STATIC_NAME = "FLDCRF-mtn+veh+sta"
PLOT_NAME = "replication_ages.png"
_GROUPS = (("stand_start", "standing & starting"), ("cross_stop", "crossing & stopping"))


def run_key(mode: str, seed: int) -> str:
    return f"{mode}-seed{seed}"


def setting_label(setting: dict) -> str:
    """'layers/states' of an FLDCRF setting, e.g. {"n_layers": 1, "n_states": 2} -> '1/2'."""
    return f"{setting.get('n_layers', '?')}/{setting.get('n_states', '?')}"


def system_summary(entry: dict, scored, starts: dict[str, int]) -> dict:
    """What the report tabulates of one system's outer-test predictions."""
    ages = track_age_accuracy(scored, starts)
    return {
        "spread": {t: age_spread(ages.get(t, {})) for t in FLAT_TYPES},
        "spread_interval": {t: list(v) for t, v in age_spread_interval(scored, starts).items()},
        "ages": ages,
        "windows": {g: entry["windows"][g] for g, _ in _GROUPS},
        "balanced": {w: balanced_accuracy(entry["windows_per_type"], w) for w in WINDOWS},
        "selected": [setting_label(f["selected"]) for f in entry["folds"]],
        "wall_seconds": entry["wall_seconds"],
    }


def run_one(mode: str, seed: int, jobs: int, cache: Path, data, progress,
            quick: bool = False, systems: tuple[str, ...] = _SYSTEMS) -> dict:
    """The systems (feature sets) of one (draw, seed): fitted, or taken from their records
    in ``cache``. ``quick``: the reduced protocol of ``reproduce jaad --quick``."""
    prep = protocol.prepare_sequences(data, mode=mode, seed=seed, quick=quick)
    out = cache / (run_key(mode, seed) + ("-quick" if quick else ""))
    starts = {s.id: int(s.start) for s in prep.sequences}
    run = {"mode": mode, "seed": seed, "design": protocol.system_design(),
           "counts": prep.counts,
           "frames": int(sum(s.n_frames for s in prep.sequences)),
           "ids": sorted(s.id for s in prep.sequences), "systems": {}}
    for fs in systems:
        name = system_name("fldcrf", fs)
        key = protocol.system_fingerprint(prep, "fldcrf", fs, seed)
        cached = records.load_record(out, name, key)
        if cached is None:
            logger.info("%s %s: fitting", run_key(mode, seed), name)
            res, cols = protocol.run_jaad_system(prep, "fldcrf", fs, jobs=jobs, seed=seed,
                                                 progress=progress(f"{run_key(mode, seed)} {name}"))
            entry, scored = protocol.system_result_entry(res, cols), res.scored
            records.save_record(out, name, key, entry, scored,
                                {"command": "python -m " + MODULE, "jobs": jobs,
                                 "date_utc": time.strftime("%Y-%m-%d %H:%M:%S",
                                                           time.gmtime())})
        else:
            logger.info("%s %s: from its record", run_key(mode, seed), name)
            entry, scored, _ = cached
        run["systems"][name] = system_summary(entry, scored, starts)
    run["context_gain"] = context_gain(run)
    return run


def _f(v, nd: int = 1) -> str:
    return fmt(v, nd, missing="n/a")


def context_gain(run: dict, window: str = "2-0") -> dict[str, float | None]:
    """FLDCRF-(mtn+veh) minus FLDCRF-(mtn), pooled per window group and balanced."""
    a, b = run["systems"][MAIN], run["systems"]["FLDCRF-mtn"]
    out = {g: (None if a["windows"][g][window] is None or b["windows"][g][window] is None
               else a["windows"][g][window] - b["windows"][g][window]) for g, _ in _GROUPS}
    out["balanced"] = (None if a["balanced"][window] is None or b["balanced"][window] is None
                       else a["balanced"][window] - b["balanced"][window])
    return out


def paper_gaps(summary: dict, group: str) -> list[float]:
    """Ours - paper per window of ``group`` (points), FLDCRF-(mtn+veh)."""
    paper = paper_row(MAIN, group) or {}
    return [summary["windows"][group][w] - paper[w] for w in WINDOWS
            if w in paper and summary["windows"][group][w] is not None]


def committed_check(runs: dict, committed: Path) -> list[str]:
    """Seed 0's paper draw against the committed report's results.json."""
    run = runs.get(run_key("paper", 0))
    if run is None or not committed.exists():
        return []
    systems = json.loads(committed.read_text())["systems"]
    lines = []
    for name, s in run["systems"].items():
        if name not in systems:
            continue
        ref = systems[name]["windows"]
        diffs = [abs(s["windows"][g][w] - ref[g][w]) for g, _ in _GROUPS for w in WINDOWS
                 if s["windows"][g][w] is not None and ref[g].get(w) is not None]
        lines.append(f"- {name}: largest difference from the committed report over the 12 "
                     f"window accuracies: {max(diffs):.2g} points.")
    return lines


def spread_section(runs: dict) -> list[str]:
    """The issue's criterion per run, and over the paper draws."""
    paper_runs = [r for r in runs.values() if r["mode"] == "paper"]
    lines = ["## Track-age spread (FLDCRF-(mtn+veh), outer test; the issue's bound: "
             f"<= {AGE_SPREAD_BOUND:g} points)", "",
             f"![accuracy by track age per run]({PLOT_NAME})", "",
             *table_head(["run", "sequences (cross/stop/start/stand)", "frames", "crossing",
                          "standing", "standing, 95 % interval over resampled sequences",
                          "both within the bound", "fit minutes (its systems)"])]
    for key, r in runs.items():
        s = r["systems"][MAIN]
        c = r["counts"]
        iv = s["spread_interval"].get("standing")
        lines.append(f"| {key} | {c.get('crossing', 0)}/{c.get('stopping', 0)}/"
                     f"{c.get('starting', 0)}/{c.get('standing', 0)} | {r['frames']} | "
                     f"{_f(s['spread']['crossing'])} | {_f(s['spread']['standing'])} | "
                     + (f"{iv[0]:.1f} .. {iv[1]:.1f}" if iv else "n/a")
                     + f" | {'yes' if spreads_within_bound(s['spread']) else 'no'} | "
                     f"{r.get('run_minutes', 0.0):.1f} |")
    if paper_runs:
        lines.append("")
        for t in FLAT_TYPES:
            v = [r["systems"][MAIN]["spread"][t] for r in paper_runs
                 if r["systems"][MAIN]["spread"][t] is not None]
            lines.append(f"- {t}, paper draws ({len(v)} seeds): mean {np.mean(v):.1f}, "
                         f"median {np.median(v):.1f}, range {min(v):.1f} .. {max(v):.1f}; "
                         f"within {AGE_SPREAD_BOUND:g} in "
                         f"{sum(x <= AGE_SPREAD_BOUND for x in v)} of {len(v)}.")
        both = sum(spreads_within_bound(r["systems"][MAIN]["spread"]) for r in paper_runs)
        lines.append(f"- both types within the bound: {both} of {len(paper_runs)} paper draws.")
    return lines + [""]


def windows_section(runs: dict) -> list[str]:
    """FLDCRF-(mtn+veh)'s window accuracies per run, each with ours - paper."""
    lines = ["## Windows beside the paper (FLDCRF-(mtn+veh), ours - paper, points)", "",
             "| run | " + " | ".join(f"{lab} {w} s" for _, lab in _GROUPS for w in WINDOWS)
             + " |", "|---|" + "---|" * (2 * len(WINDOWS))]
    for key, r in runs.items():
        s = r["systems"][MAIN]
        lines.append(f"| {key} | " + " | ".join(
            f"{s['windows'][g][w]:.1f} ({s['windows'][g][w] - (paper_row(MAIN, g) or {})[w]:+.1f})"
            if s["windows"][g][w] is not None else "n/a"
            for g, _ in _GROUPS for w in WINDOWS) + " |")
    return lines + ["", "Windows at or above the paper, per run: " + "; ".join(
        f"{k} {sum(x >= 0 for g, _ in _GROUPS for x in paper_gaps(r['systems'][MAIN], g))}/12"
        for k, r in runs.items()) + ".", ""]


def balanced_section(runs: dict, design_ids: list[str] | None = None) -> list[str]:
    """The balanced accuracy and context-gain table (``design_ids``: the draw whose inner
    CV chose the design, when the rules have changed it since, for the overlap)."""
    """Balanced accuracy, the vehicle context's gain and the selected settings per run."""
    paper_runs = [r for r in runs.values() if r["mode"] == "paper"]
    lines = ["## Balanced accuracy and the vehicle context", "",
             "FLDCRF-(mtn+veh) unless named; context gain = FLDCRF-(mtn+veh) - FLDCRF-(mtn), "
             "points.", "",
             *table_head(["run", "balanced 2-0 s", "balanced 0-(-1) s",
                          "lowest over the six windows", "FLDCRF-(mtn) balanced 2-0 s",
                          "context gain 2-0 s: stand & start", "cross & stop", "balanced",
                          "selected settings (outer folds)"])]
    for key, r in runs.items():
        s = r["systems"][MAIN]
        g = r["context_gain"]
        low = min(v for v in s["balanced"].values() if v is not None)
        lines.append(f"| {key} | {_f(s['balanced']['2-0'])} | {_f(s['balanced']['0-(-1)'])} | "
                     f"{low:.1f} | {_f(r['systems']['FLDCRF-mtn']['balanced']['2-0'])} | "
                     f"{g['stand_start']:+.1f} | {g['cross_stop']:+.1f} | "
                     f"{g['balanced']:+.1f} | {', '.join(s['selected'])} |")
    if paper_runs:
        gains = [r["context_gain"]["balanced"] for r in paper_runs]
        bal = {r["seed"]: r["systems"][MAIN]["balanced"]["2-0"] for r in paper_runs}
        other = [v for k, v in bal.items() if k != DESIGN_SEED]
        if DESIGN_SEED in bal and other:
            own = next((r for r in paper_runs if r["seed"] == DESIGN_SEED), None)
            if design_ids is None or own is None:
                whose = "whose inner CV chose the design"
            else:
                shared = len(set(own["ids"]) & set(design_ids))
                whose = (f"{shared} of whose {len(own['ids'])} sequences were in the draw "
                         "whose inner CV chose the design, under the rules of that time")
            lines += ["", f"- seed {DESIGN_SEED} (the committed report's draw, {whose}) is "
                          f"above {sum(bal[DESIGN_SEED] > v for v in other)}"
                          f" of the {len(other)} other draws on balanced 2-0 s; the others "
                          f"average {np.mean(other):.1f} %, {sum(v <= 50.0 for v in other)} of "
                          "them at or below the constant predictors' 50 %."]
        lines += ["", "- vehicle context, balanced 2-0 s over the paper draws: mean "
                      f"{np.mean(gains):+.1f}, range {min(gains):+.1f} .. {max(gains):+.1f}, "
                      f"positive in {sum(x > 0 for x in gains)} of {len(gains)}."]
    return lines + [""]


def static_section(runs: dict) -> list[str]:
    """FLDCRF-(mtn+veh+sta) per run that has it: the criterion, the balanced accuracy and
    the static context's gain over FLDCRF-(mtn+veh)."""
    have = {k: r for k, r in runs.items() if STATIC_NAME in r["systems"]}
    if not have:
        return []
    lines = ["## Static traffic context (FLDCRF-(mtn+veh+sta), beyond the paper)", "",
             "Added to the replication after the runs above had been seen (`--static`), so "
             "that every FLDCRF system of the report is replicated; nothing chosen from it.",
             "", "| run | crossing spread | standing spread | both within the bound | "
             "balanced 2-0 s | gain over FLDCRF-(mtn+veh), balanced 2-0 s |",
             "|---|---|---|---|---|---|"]
    gains, within = [], 0
    for key, r in have.items():
        s, m = r["systems"][STATIC_NAME], r["systems"][MAIN]
        gain = (None if s["balanced"]["2-0"] is None or m["balanced"]["2-0"] is None
                else s["balanced"]["2-0"] - m["balanced"]["2-0"])
        if gain is not None:
            gains.append(gain)
        ok = spreads_within_bound(s["spread"])
        within += ok
        lines.append(f"| {key} | {_f(s['spread']['crossing'])} | {_f(s['spread']['standing'])} "
                     f"| {'yes' if ok else 'no'} | {_f(s['balanced']['2-0'])} | "
                     + ("n/a" if gain is None else f"{gain:+.1f}") + " |")
    lines += ["", f"- both spreads within {AGE_SPREAD_BOUND:g}: {within} of {len(have)} runs; "
                  "static context's balanced gain " + (
                      f"{_range(gains)} (positive on {sum(g > 0 for g in gains)} of "
                      f"{len(gains)})." if gains else "n/a.")]
    return lines + [""]


def _range(values: list[float]) -> str:
    return f"{min(values):+.1f} .. {max(values):+.1f}"


def design_text(design: dict) -> str:
    motion = design["motion_features"]
    family = design["fldcrf_family"]
    return (f"motion {motion['method']}/{motion['orientation']}"
            f"{' + lateral speeds' if motion['lateral_speeds'] else ''}, filter from the "
            f"{design['filter_from']}, ego labels `{design['ego_encoding']}`, gap fill "
            f"`{design['gap_fill']}`, FLDCRF transition prior "
            f"{family['sigma2']['transition']:g}, sequence weights "
            f"`{family['sequence_weights']}`")


def _report(runs: dict, command: str, committed: Path, quick: bool = False,
           design_ids: list[str] | None = None) -> list[str]:
    lines = ["# JAAD: the committed design on other draws and folds", "",
             *(["**Quick smoke run (reduced protocol and sequences): not the report.**", ""]
               if quick else []),
             f"Command: `{command}`", "",
             f"Machine: {machine_description()}. Date (UTC): "
             f"{time.strftime('%Y-%m-%d %H:%M', time.gmtime())}.", "",
             "Every run is the full protocol of `pystanfldcrf reproduce jaad` (5 outer x 4 inner "
             "folds grouped by video, stratified by type, selection by mt) with the committed "
             "design (reports/jaad/README.md), for FLDCRF-(mtn) and FLDCRF-(mtn+veh); only "
             "`--seed` (the draw of the sequences beside the five the paper names, the folds "
             "and the fits) or the sequences (`all`: every eligible one) differ. The seeds "
             "and runs were fixed before any of them ran; every run is listed; nothing was "
             "chosen from them. The committed report (seed 0) stays the issue's measurement.",
             "", "Design of every run "
             "(`pystanfldcrf.experiments.jaad.protocol.system_design()`; runs of an earlier "
             "design are left out): " + design_text(protocol.system_design()) + ".",
             "", *spread_section(runs), *windows_section(runs),
             *balanced_section(runs, design_ids),
             *static_section(runs)]
    check = committed_check(runs, committed)
    if check:
        lines += ["## Seed 0 against the committed report", "", *check, ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = study_parser(__doc__)
    ap.add_argument("--seeds", default="0,1,2,3,4,5", help="paper draws (default 0-5)")
    ap.add_argument("--all", action="store_true", help="also every eligible sequence, seed 0")
    ap.add_argument("--jobs", type=int, default=1, help="parallel fits (default 1)")
    ap.add_argument("--records", type=Path, default=Path(".cache/jaad_replication"))
    ap.add_argument("--out", type=Path, default=Path("reports/jaad/studies/replication.md"))
    ap.add_argument("--static", action="store_true",
                    help="also FLDCRF-(mtn+veh+sta) on the paper draws (beyond the paper)")
    ap.add_argument("--quick", action="store_true",
                    help="reduced protocol and sequences (a smoke run; not the report)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(message)s")
    logger.setLevel(logging.INFO)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds: comma-separated integers expected, got {args.seeds!r}")
    from tqdm import tqdm

    def progress(label):
        return lambda total: tqdm(total=total, desc=label, unit="fit", leave=False)

    plan = [("paper", s) for s in seeds] + ([("all", 0)] if args.all else [])
    store = args.out.with_suffix(".json")
    # runs of an earlier design are dropped, so the report never mixes two designs
    runs = (current_runs(json.loads(store.read_text())["runs"], protocol.system_design())
            if store.exists() else {})
    given = argv if argv is not None else sys.argv[1:]
    command = " ".join([".venv/bin/python -m pystanfldcrf.experiments.jaad.studies.replication",
                        *given])
    t0 = time.perf_counter()
    design_ids = (None if args.quick else protocol.design_draw_ids(
        protocol.prepare_sequences(args.jaad, "paper", False, DESIGN_SEED)))
    for mode, seed in plan:
        systems = _SYSTEMS + ((STATIC,) if args.static and mode == "paper" else ())
        run = run_one(mode, seed, args.jobs, args.records, args.jaad, progress, args.quick,
                      systems)
        # the systems' own nested-CV wall times (kept in their records, so a rebuild from
        # the records reports the run that fitted them)
        run["run_minutes"] = sum(v["wall_seconds"] for v in run["systems"].values()) / 60.0
        runs[run_key(mode, seed)] = run
        ordered = dict(sorted(runs.items(), key=lambda kv: (kv[1]["mode"] != "paper",
                                                           kv[1]["seed"])))
        atomic.write_text(store, json.dumps({"command": command, "runs": ordered}, indent=1))
        lines = _report(ordered, command, args.out.parent / "results.json", args.quick,
                       design_ids)
        plot_binned_accuracy({k: r["systems"][MAIN]["ages"] for k, r in ordered.items()},
                             AGE_BINS, args.out.with_name(PLOT_NAME),
                             f"{MAIN}, outer-test accuracy by track age, one line per run "
                             f"(hollow: under {AGE_MIN_FRAMES} frames)",
                             "track age (sampled frames since the track's first frame)",
                             min_frames=AGE_MIN_FRAMES)
        atomic.write_text(args.out, "\n".join(lines))
    print(f"{len(plan)} runs in {(time.perf_counter() - t0) / 60:.1f} min (fits: "
          f"{sum(r['run_minutes'] for r in runs.values()):.1f} min) -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
