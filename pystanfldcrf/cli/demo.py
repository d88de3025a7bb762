"""``pystanfldcrf demo``: the README's main job - simulated two-camera scenes to FLDCRF
predictions; ``--full`` runs the paper's NTU protocol on them."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

HELP = "simulate NTU-style scenes, train FLDCRF, evaluate (no data needed)"
DESCRIPTION = ("Simulate 35 crossing + 35 stopping scenes at 15 fps seen by two static "
               "cameras, extract motion / spatial / vehicle-context features from the "
               "rendered frames, noisy detections and calibration, cross-validate "
               "FLDCRF-(mtn), -(mtn+spa) and -(mtn+spa+veh) with one fixed setting "
               "(5-fold CV), print the accuracy per prediction window and write "
               "results.json, plots and a README.md report. --full runs the paper's NTU "
               "protocol instead (nested 5x4 CV over the paper's grid, selection by mt, "
               "plus LSTM-(mtn+spa+veh) and, beyond the paper, FLDCRF-(mtn+spa+vta): "
               "approaching vehicles and their times to arrival).")

EPILOG = """examples:
  pystanfldcrf demo                          # a few minutes -> ./demo-output/
  pystanfldcrf demo --out reports/demo       # regenerate the committed demo report
  pystanfldcrf demo --quick --out /tmp/dq    # reduced size, every stage (tests / CI)
  pystanfldcrf demo --full --jobs 2          # the paper's NTU protocol -> reports/simulated/
  pystanfldcrf demo --full --jobs 2 --resume # finish a full run made in pieces
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of scenes, folds and fits")
    p.add_argument("--out", default=None,
                   help="output folder (default demo-output, with --full reports/simulated)")
    p.add_argument("--quick", action="store_true",
                   help="reduced size (6 + 6 scenes, 2 folds, FLDCRF 1/1): every stage runs")
    p.add_argument("--full", action="store_true",
                   help="the paper's NTU protocol: nested 5x4 CV over the grid 1/1..1/6, "
                        "2/1..2/3 by mt, the paper's FLDCRF systems, the round's variants "
                        "and two LSTMs (about an hour; the fit cache makes reruns quick)")
    p.add_argument("--models", default=None,
                   help="with --full: comma-separated model families (fldcrf, lstm) or "
                        "system names (e.g. LSTM-mtn+spa+veh); default every system")
    p.add_argument("--resume", action="store_true",
                   help="reuse systems already run into OUT/systems/ with the same data and "
                        "protocol")
    p.add_argument("--offline-features", action="store_true",
                   help="the feature construction of the simulator reports made before the "
                        "online rules (missed boxes interpolated towards the next detection, "
                        "frame 0's flow from frame 1, sequences from frame 0), to repeat them; "
                        "its features read later frames")
    p.add_argument("--no-fit-cache", action="store_true",
                   help="--full: fit everything afresh and keep no fit in the build cache's "
                        "fits/ (by default every fit is kept there and read back when the same "
                        "fit comes again; the report then says how many were read)")
    p.add_argument("--jobs", type=int, default=2,
                   help="parallel processes for simulation and fits (default 2)")


def _describe(cfg) -> str:
    from ..evaluation import system_name

    names = ", ".join(system_name(m, f) for m, f in cfg.systems)
    if cfg.n_inner:
        how = (f"nested {cfg.n_outer}x{cfg.n_inner} CV, settings selected by mt from the "
               "paper's grid")
    else:
        s = cfg.grid("fldcrf")[0]
        how = (f"{cfg.n_outer}-fold CV with one fixed FLDCRF setting {s['n_layers']} layer(s) "
               f"/ {s['n_states']} state(s) per label (no grid search; `--full` runs the "
               "paper's protocol)")
    reading = ("online features" if cfg.features.online else
               "offline features (--offline-features: they read later frames)")
    return (f"{cfg.n_crossing} crossing + {cfg.n_stopping} stopping simulated scenes, two "
            f"cameras, {reading}, pred_ahead {cfg.pred_ahead}; {how}; systems {names}")


def run(args) -> int:
    from tqdm import tqdm

    from pystanfldcrf.experiments.ntu_sim import ExperimentConfig, run_experiment
    from pystanfldcrf.experiments.ntu_sim.experiment import NTU_SYSTEMS
    from pystanfldcrf.experiments.ntu_sim.report import window_lines

    if args.jobs < 1:
        print("error: --jobs must be at least 1", file=sys.stderr)
        return 2
    if args.full and args.quick:
        cfg = ExperimentConfig.quick_config(args.seed, args.jobs, mode="full")
        grid = [{"n_layers": 1, "n_states": 1}, {"n_layers": 1, "n_states": 2}]
        cfg.n_inner, cfg.settings = 2, {"fldcrf": grid, "fldcrf-bal": grid,
                                        "fldcrf-pl": [{"n_layers": 2, "n_states": 1}]}
    elif args.full:
        cfg = ExperimentConfig.full(args.seed, args.jobs)
    elif args.quick:
        cfg = ExperimentConfig.quick_config(args.seed, args.jobs)
    else:
        cfg = ExperimentConfig.demo(args.seed, args.jobs)
    if args.models:
        if not args.full:
            print("error: --models needs --full", file=sys.stderr)
            return 2
        from ..evaluation import system_name

        models = [m.strip() for m in args.models.split(",") if m.strip()]
        cfg.systems = tuple(s for s in NTU_SYSTEMS if s[0].split("-")[0] in models
                            or system_name(*s) in models)
        if not cfg.systems:
            print(f"error: --models {args.models!r} names none of fldcrf, lstm",
                  file=sys.stderr)
            return 2
    if args.no_fit_cache:
        cfg.cache_fits = False
    if args.offline_features:
        from pystanfldcrf.experiments.ntu_sim import OFFLINE_CONSTRUCTION
        cfg.features = OFFLINE_CONSTRUCTION
    out = args.out or ("reports/simulated" if args.full else "demo-output")
    if Path(out).exists() and not Path(out).is_dir():
        print(f"error: --out {out!r} exists and is not a folder", file=sys.stderr)
        return 1
    command = "pystanfldcrf demo " + " ".join(shlex.quote(a) for a in sys.argv[
        sys.argv.index("demo") + 1:]) if "demo" in sys.argv else "pystanfldcrf demo"
    print(f"{'full NTU protocol' if args.full else 'demo'}: {_describe(cfg)}")

    def progress(total: int, desc: str):
        return tqdm(total=total, desc=desc, unit="scene" if desc.startswith("simulate")
                    else "fit", file=sys.stderr, dynamic_ncols=True)

    def on_system(run):
        w = run.entry["windows"]
        how = "reused" if run.reused else f"{run.entry['wall_seconds'] / 60:.1f} min"
        print(f"{run.name}: stopping {w['stopping']['2-0']:.1f} %, crossing "
              f"{w['crossing']['2-0']:.1f} % (2-0 s) [{how}]", flush=True)

    if args.resume:
        from ..evaluation.records import remove_stale_temporaries
        for stale in remove_stale_temporaries(out):
            print(f"removed {stale} (left by an interrupted run)")
    try:
        payload = run_experiment(cfg, out, resume=args.resume, command=command,
                                 progress=progress, on_system=on_system)
    except (ImportError, ValueError) as exc:  # the LSTM family without PyTorch; a record
        print(f"error: {exc}", file=sys.stderr)  # of other settings or a damaged one
        return 1
    print()
    print("accuracy (%) per prediction window (seconds before the event):")
    print("\n".join(window_lines(payload["systems"])))
    print()
    analysis = payload["analysis"]
    for name, s in analysis["systems"].items():
        lead = s["stopping_lead"]
        mean = "-" if lead["mean_s"] is None else f"{lead['mean_s']:.2f} s"
        acc = s["accuracy_70_from_s_all"]
        print(f"{name}: stopping predicted in {lead['predicted']}/{lead['n']} sequences, mean "
              f"lead {mean}; 70 % stopping accuracy from "
              f"{'-' if acc is None else f'{acc:.2f} s'} before the stopping instant")
    for key, c in analysis["comparisons_stopping_lead"].items():
        if c["mean_s"] is not None:
            print(f"{key}: stopping predicted {c['mean_s']:+.2f} s earlier on average "
                  f"(95% CI {c['ci95_s'][0]:+.2f} .. {c['ci95_s'][1]:+.2f} s)")
    head = payload["protocol"].get("headline", {})
    gain = analysis["comparisons_stopping_lead"].get(f"{head.get('chosen')} vs "
                                                     f"{head.get('base')}")
    if gain and gain["mean_s"] is not None:
        lo, hi = gain["ci95_s"]
        print(f"\nvehicle-context gain of {head['chosen']} over {head['base']}: "
              f"{gain['mean_s']:+.2f} s (95% CI {lo:+.2f} .. {hi:+.2f} s, "
              f"{'above 0' if lo > 0 else 'includes 0' if hi >= 0 else 'below 0'})")
    anim = payload["protocol"].get("animation")
    if anim:
        print(f"animation: {out}/{anim['file']} (still: {out}/{anim['still']})")
    wall = payload["protocol"]["wall_seconds"]
    print(f"\nreport: {out}/README.md (with results.json and figures; {wall / 60:.1f} min)")
    return 0
