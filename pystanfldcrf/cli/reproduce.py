"""``pystanfldcrf reproduce jaad``: the paper's JAAD protocol end to end, report included."""

from __future__ import annotations

import argparse
import shlex
import sys
import time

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

    from ..evaluation import records as jr_runs
    from ..jaad import report as jr

    if args.jobs < 1:
        print("error: --jobs must be at least 1", file=sys.stderr)
        return 2
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    if not models:
        print("error: --models names no model family", file=sys.stderr)
        return 2
    out = args.out or ("reports/jaad/quick" if args.quick else "reports/jaad")
    systems = {m: (tuple(s.strip() for s in args.systems.split(",") if s.strip())
                   if args.systems else jr.DEFAULT_SYSTEMS.get(m, ("mtn", "mtn+veh")))
               for m in models}
    command = "pystanfldcrf reproduce jaad " + " ".join(
        shlex.quote(a) for a in sys.argv[sys.argv.index("jaad") + 1:]
    ) if "jaad" in sys.argv else "pystanfldcrf reproduce jaad"
    t0 = time.perf_counter()
    try:
        prep = jr.prepare_sequences(args.data, args.sequences, args.quick, args.seed,
                                    args.cache_dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"JAAD: {prep.n_tracks} behaviour tracks in {prep.root}")
    print(f"{'type':10s} {'candidates':>10s} {'eligible':>9s} {'used':>5s}")
    for t in prep.counts:
        print(f"{t:10s} {prep.candidates[t]:10d} {prep.eligible[t]:9d} {prep.counts[t]:5d}")
    results, scored = {}, {}
    readme = None
    if args.resume:
        for stale in jr_runs.remove_stale_temporaries(out):
            print(f"removed {stale} (left by an interrupted run)")
    for model in models:
        for fs in systems[model]:
            name = jr.system_name(model, fs)
            try:
                key = jr.system_fingerprint(prep, model, fs, args.seed, args.selection)
                cached = jr_runs.load_record(out, name, key) if args.resume else None
            except (ImportError, ValueError) as exc:  # family missing / damaged record
                print(f"error: {exc}", file=sys.stderr)
                return 1
            if cached is not None:
                results[name], scored[name], run = cached
                print(f"{name}: reused {jr_runs.record_path(out, name)} (run "
                      f"{run.get('date_utc', '?')} UTC, {results[name]['wall_seconds'] / 60:.1f}"
                      " min)")
            else:
                def bar(total, _name=name):
                    return tqdm(total=total, desc=_name, unit="fit", dynamic_ncols=True)

                try:
                    res, cols = jr.run_system(prep, model, fs, jobs=args.jobs, seed=args.seed,
                                              progress=bar, selection=args.selection,
                                              executor=args.executor)
                except ImportError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 1
                results[name] = jr.system_result_entry(res, cols)
                scored[name] = res.scored
                run = {"command": command, "jobs": args.jobs, "executor": args.executor.name,
                       "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
                jr_runs.save_record(out, name, key, results[name], scored[name], run)
            results[name]["run"] = run
            w = results[name]["windows"]
            print(f"{name}: overall {w['overall']['2-0']:.1f} % (2-0 s), "
                  f"{results[name]['frame_accuracy']:.1f} % all frames, "
                  f"{results[name]['wall_seconds'] / 60:.1f} min")
            # the report is rewritten after every system, so a long run keeps what it has
            wall = time.perf_counter() - t0
            protocol = jr.protocol_description(prep, models, systems, args.seed, args.jobs,
                                               command, args.selection)
            readme = jr.write_report(out, prep, protocol, results, scored, wall)
    print(f"report: {readme} ({wall / 60:.1f} min)")
    return 0
