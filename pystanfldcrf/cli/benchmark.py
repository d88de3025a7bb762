"""``pystanfldcrf benchmark jaad-crossing``: the field's JAAD crossing benchmark."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import _experiments as ex
from ._parsers import add_command

HELP = "the JAAD crossing benchmark of Kotseruba et al. (WACV 2021)"
DESCRIPTION = ("Crossing prediction 1-2 s ahead on JAAD_beh / JAAD_all with the samples, "
               "class weights and metrics of the PedestrianActionBenchmark; FLDCRF and "
               "reference rows beside the published ones.")

EPILOG = """examples:
  pystanfldcrf benchmark jaad-crossing --jobs 2                  # -> reports/benchmark/
  pystanfldcrf benchmark jaad-crossing --subset beh --quick --out /tmp/bq
  pystanfldcrf benchmark jaad-crossing --models fldcrf --inputs box+speed,mtn+veh
  pystanfldcrf benchmark jaad-crossing --scheduler tcp://HOST:8786   # fits on Dask
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="task", metavar="TASK")
    j = add_command(sub, "jaad-crossing", help="JAAD crossing prediction (beh and all)",
                       epilog=EPILOG)
    j.add_argument("--subset", choices=("beh", "all", "both"), default="both",
                   help="JAAD_beh, JAAD_all or both (default)")
    ex.add_experiment_options(
        j, out="reports/benchmark", models="fldcrf,logreg",
        quick="the first videos of each split and reduced grids (CI)",
        models_help="comma-separated: fldcrf, logreg (default both)",
        seed_help="seed of the fits", cache_help="cache of the parsed annotations and of our "
                                                 "features")
    j.add_argument("--inputs", default=None,
                   help="comma-separated input sets for every model: box+speed (the "
                        "benchmark's), mtn, mtn+veh (ours, from the same 16 frames); default "
                        "fldcrf: box+speed,mtn+veh; logreg: all three")
    j.add_argument("--fldcrf-grid", default=None, metavar="L/N,...",
                   help="FLDCRF settings as layers/states per label (default 1/1,1/2,2/2)")
    j.add_argument("--merge", action="store_true",
                   help="keep the other subsets of an existing OUT/results.json (a report "
                        "made in pieces: --subset beh, then --subset all --merge)")
    j.set_defaults(func=ex.with_executor(run_crossing))


def _previous(out: str, args) -> dict | None:
    """The existing results document of ``out`` to merge into (None after an error)."""
    path = Path(out) / "results.json"
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
        same = doc.get("quick") == args.quick and doc.get("seed") == args.seed
    except (OSError, json.JSONDecodeError, AttributeError) as exc:
        print(f"error: {path}: not a readable results file ({exc})", file=sys.stderr)
        return None
    if not same:
        print(f"error: --merge: {path} was made with quick={doc.get('quick')}, "
              f"seed={doc.get('seed')}; this run has quick={args.quick}, seed={args.seed}",
              file=sys.stderr)
        return None
    for key in ("command", "machine", "paper", "date_utc"):
        doc.pop(key, None)
    return doc


def run_crossing(args) -> int:
    from tqdm import tqdm

    from pystanfldcrf.experiments.crossing_benchmark.report import write_benchmark_report
    from pystanfldcrf.experiments.crossing_benchmark.run import BENCHMARK_SYSTEMS, run_benchmark

    from ..machine import machine_description

    models = ex.comma_list(args.models)
    inputs = tuple(ex.comma_list(args.inputs))
    if not models or (args.inputs is not None and not inputs):
        print("error: --models and --inputs must name at least one each", file=sys.stderr)
        return 2
    subsets = ("beh", "all") if args.subset == "both" else (args.subset,)
    out = args.out or ("reports/benchmark/quick" if args.quick else "reports/benchmark")
    command = ex.command_line("pystanfldcrf benchmark jaad-crossing")

    def progress(total, desc):
        return tqdm(total=total, desc=desc, unit="task", dynamic_ncols=True)

    systems = {m: inputs or BENCHMARK_SYSTEMS.get(m, ("box+speed",)) for m in models}
    grids = {}
    if args.fldcrf_grid:
        try:
            grids["fldcrf"] = [{"n_layers": int(a), "n_states": int(b)} for a, b in
                               (item.split("/") for item in args.fldcrf_grid.split(","))]
        except ValueError:
            print(f"error: --fldcrf-grid {args.fldcrf_grid!r}: expected layers/states "
                  "pairs such as 1/1,1/2,2/2", file=sys.stderr)
            return 2
    doc: dict = {}
    if args.merge:
        doc = _previous(out, args)
        if doc is None:
            return 1
    for subset in subsets:      # the report is rewritten after each subset
        try:
            part = run_benchmark(args.data, subsets=(subset,), systems=systems,
                                 quick=args.quick, seed=args.seed, executor=args.executor,
                                 cache_dir=args.cache_dir, progress=progress, grids=grids)
        except (FileNotFoundError, ValueError, ImportError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        part["subsets"][subset]["run"] = {
            "command": command, "executor": args.executor.name,
            "wall_seconds": part["wall_seconds"],
            "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
        if not doc:
            doc = part
        else:
            doc["subsets"].update(part["subsets"])
            doc["wall_seconds"] = doc.get("wall_seconds", 0.0) + part["wall_seconds"]
        doc["executor"] = args.executor.name
        readme = write_benchmark_report(out, doc, command, machine_description())
    for subset, res in doc["subsets"].items():
        print(f"JAAD_{subset}: " + ", ".join(f"{k} {v['samples']} samples"
                                             for k, v in res["counts"].items()))
        for name, s in res["systems"].items():
            if not s.get("failed"):
                t = s["test"]
                print(f"  {name}: acc {t['acc']:.2f} auc {t['auc']:.2f} f1 {t['f1']:.2f} "
                      f"roc_auc {t['roc_auc']:.2f} ({s['selected']})")
    print(f"report: {readme} ({doc['wall_seconds'] / 60:.1f} min)")
    return 0
