"""``pystanfldcrf reproduce jaad``: the paper's JAAD protocol end to end, report included."""

from __future__ import annotations

import argparse
import shlex
import sys
import time

from ..evaluation import records

EPILOG = """examples:
  pystanfldcrf reproduce jaad --jobs 2                 # full protocol -> reports/jaad/
  pystanfldcrf reproduce jaad --quick --out /tmp/jq    # CI-sized run of every stage
  pystanfldcrf reproduce jaad --sequences all --out reports/jaad/all --jobs 2
  pystanfldcrf reproduce jaad --models fldcrf,lstm --systems mtn,mtn+veh
  pystanfldcrf reproduce jaad --models fldcrf,lstm --jobs 2 --resume   # finish a report
  pystanfldcrf reproduce jaad --scheduler tcp://HOST:8786   # fits on a Dask cluster
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce", help="reproduce the paper's experiments (JAAD)",
        description="Reproduce the paper's JAAD experiment: sequence selection, nested "
                    "cross-validation of FLDCRF (and other model families), report.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="dataset", metavar="DATASET")
    j = sub.add_parser("jaad", help="the JAAD benchmark", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    j.add_argument("--data", default=None,
                   help="JAAD folder (default: $JAAD_ROOT, else ../shared/data/JAAD)")
    j.add_argument("--sequences", choices=("paper", "all"), default="paper",
                   help="paper: seeded draw of the paper's counts (default); all: every "
                        "eligible sequence")
    j.add_argument("--jobs", type=int, default=1, help="parallel fit processes (default 1)")
    j.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="run the fits on a Dask cluster: a scheduler address "
                        "(tcp://HOST:8786) or 'local' for a LocalCluster of --jobs workers "
                        "(default: local processes)")
    j.add_argument("--quick", action="store_true",
                   help="reduced grid, folds and sequences (CI); every stage still runs")
    j.add_argument("--out", default=None,
                   help="output folder (default reports/jaad, or reports/jaad/quick with "
                        "--quick)")
    j.add_argument("--models", default="fldcrf",
                   help="comma-separated model families (default fldcrf; e.g. fldcrf,lstm)")
    j.add_argument("--systems", default=None,
                   help="comma-separated feature sets (default: mtn,mtn+veh,mtn+veh+sta for "
                        "fldcrf, mtn,mtn+veh for lstm)")
    j.add_argument("--seed", type=int, default=0, help="seed of draws, folds and fits")
    j.add_argument("--cache-dir", default=None, help="cache of the parsed annotations")
    j.add_argument("--selection", choices=("mt", "balanced"), default="mt",
                   help="inner-validation score that selects the setting: mt (the paper's "
                        "eq. 9, default) or balanced (per-type mean accuracy, beyond the "
                        "paper)")
    j.add_argument("--resume", action="store_true",
                   help="reuse the systems already run into OUT/systems/ with the same "
                        "sequences, protocol and version (a long run in pieces)")
    j.set_defaults(func=with_executor(run_jaad))
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def with_executor(run):
    """``run(args)`` with ``args.executor`` made from --scheduler / --jobs (closed after)."""
    def wrapped(args) -> int:
        from ..evaluation.executors import make_executor

        try:
            args.executor = make_executor(args.scheduler, max(1, args.jobs))
        except (ImportError, OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        if args.scheduler:
            print(f"fits on {args.executor.name} (dashboard: {args.executor.dashboard_link})")
        with args.executor:
            return run(args)
    return wrapped


def run_jaad(args) -> int:
    from tqdm import tqdm

    from ..jaad import protocol, runs

    if args.jobs < 1:
        print("error: --jobs must be at least 1", file=sys.stderr)
        return 2
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    if not models:
        print("error: --models names no model family", file=sys.stderr)
        return 2
    feature_sets = (None if args.systems is None else
                    [s.strip() for s in args.systems.split(",") if s.strip()])
    settings = runs.RunSettings(
        out=args.out or runs.default_out(args.quick), models=tuple(models),
        systems=protocol.systems_of(models, feature_sets), seed=args.seed, jobs=args.jobs,
        selection=args.selection, resume=args.resume, command=_command())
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


def _command() -> str:
    """The command line as the report quotes it."""
    if "jaad" not in sys.argv:
        return "pystanfldcrf reproduce jaad"
    return "pystanfldcrf reproduce jaad " + " ".join(
        shlex.quote(a) for a in sys.argv[sys.argv.index("jaad") + 1:])


def _print_counts(prep) -> None:
    print(f"JAAD: {prep.n_tracks} behaviour tracks in {prep.root}")
    print(f"{'type':10s} {'candidates':>10s} {'eligible':>9s} {'used':>5s}")
    for t in prep.counts:
        print(f"{t:10s} {prep.candidates[t]:10d} {prep.eligible[t]:9d} {prep.counts[t]:5d}")
