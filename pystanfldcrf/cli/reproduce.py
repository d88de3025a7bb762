"""``pystanfldcrf reproduce jaad``: the paper's JAAD protocol end to end, report included."""

from __future__ import annotations

import argparse
import sys
import time

from ..evaluation import records
from . import _experiments as ex
from ._parsers import add_command

HELP = "reproduce the paper's experiments (JAAD)"
DESCRIPTION = ("Reproduce the paper's JAAD experiment: sequence selection, nested "
               "cross-validation of FLDCRF (and other model families), report.")

EPILOG = """examples:
  pystanfldcrf reproduce jaad --jobs 2                 # full protocol -> reports/jaad/
  pystanfldcrf reproduce jaad --quick --out /tmp/jq    # CI-sized run of every stage
  pystanfldcrf reproduce jaad --sequences all --out reports/jaad/all --jobs 2
  pystanfldcrf reproduce jaad --models fldcrf,lstm --systems mtn,mtn+veh
  pystanfldcrf reproduce jaad --models fldcrf,lstm --jobs 2 --resume   # finish a report
  pystanfldcrf reproduce jaad --scheduler tcp://HOST:8786   # fits on a Dask cluster
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="dataset", metavar="DATASET")
    j = add_command(sub, "jaad", help="the JAAD benchmark", epilog=EPILOG)
    ex.add_experiment_options(
        j, out="reports/jaad", models="fldcrf",
        quick="reduced grid, folds and sequences (CI); every stage still runs",
        models_help="comma-separated model families (default fldcrf; e.g. fldcrf,lstm)",
        seed_help="seed of draws, folds and fits", cache_help="cache of the parsed annotations")
    j.add_argument("--sequences", choices=("paper", "all"), default="paper",
                   help="paper: seeded draw of the paper's counts (default); all: every "
                        "eligible sequence")
    j.add_argument("--systems", default=None,
                   help="comma-separated feature sets (default: mtn,mtn+veh,mtn+veh+sta for "
                        "fldcrf, mtn,mtn+veh for lstm)")
    j.add_argument("--selection", choices=("mt", "balanced"), default="mt",
                   help="inner-validation score that selects the setting: mt (the paper's "
                        "eq. 9, default) or balanced (per-type mean accuracy, beyond the "
                        "paper)")
    j.add_argument("--resume", action="store_true",
                   help="reuse the systems already run into OUT/systems/ with the same "
                        "sequences, protocol, feature values and model code (a long run "
                        "in pieces)")
    j.set_defaults(func=ex.with_executor(run_jaad))


def run_jaad(args) -> int:
    from tqdm import tqdm

    from pystanfldcrf.experiments.jaad import protocol, runs

    models = ex.comma_list(args.models)
    if not models:
        print("error: --models names no model family", file=sys.stderr)
        return 2
    feature_sets = None if args.systems is None else ex.comma_list(args.systems)
    settings = runs.RunSettings(
        out=args.out or runs.default_out(args.quick), models=tuple(models),
        systems=protocol.systems_of(models, feature_sets), seed=args.seed, jobs=args.jobs,
        selection=args.selection, resume=args.resume,
        command=ex.command_line("pystanfldcrf reproduce jaad"))
    t0 = time.perf_counter()
    try:
        prep = protocol.prepare_sequences(args.data, args.sequences, args.quick, args.seed,
                                          args.cache_dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    _print_counts(prep)
    if args.resume:
        for stale in records.remove_stale_temporaries(settings.out):
            print(f"removed {stale} (left by an interrupted run)")

    def bar(name, total):
        return tqdm(total=total, desc=name, unit="fit", dynamic_ncols=True)

    done = None
    try:
        for done in runs.run_systems(prep, settings, args.executor, progress=bar, started=t0):
            if done.reused:
                print(f"{done.name}: reused {done.record} (run "
                      f"{done.run.get('date_utc', '?')} UTC, "
                      f"{done.entry['wall_seconds'] / 60:.1f} min)")
            w = done.entry["windows"]
            print(f"{done.name}: overall {w['overall']['2-0']:.1f} % (2-0 s), "
                  f"{done.entry['frame_accuracy']:.1f} % all frames, "
                  f"{done.entry['wall_seconds'] / 60:.1f} min")
    except (ImportError, ValueError) as exc:  # family missing / damaged or foreign record
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if done is not None:
        print(f"report: {done.readme} ({done.wall_seconds / 60:.1f} min)")
    return 0


def _print_counts(prep) -> None:
    print(f"JAAD: {prep.n_tracks} behaviour tracks in {prep.root}")
    print(f"{'type':10s} {'candidates':>10s} {'eligible':>9s} {'used':>5s}")
    for t in prep.counts:
        print(f"{t:10s} {prep.candidates[t]:10d} {prep.eligible[t]:9d} {prep.counts[t]:5d}")
