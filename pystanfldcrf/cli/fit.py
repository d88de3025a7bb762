"""`pystanfldcrf fit`: train an FLDCRF on a per-frame table and save it."""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from pystanfldcrf.cli._table_commands import (
    add_file_arguments,
    add_labelled_table_options,
    add_training_options,
    columns_from_args,
    new_model,
    reports_errors,
    save_model,
    training_sequences,
)
from pystanfldcrf.frame_tables import check_output_path

HELP = "train an FLDCRF on a per-frame table (CSV or Parquet)"
DESCRIPTION = ("Train an FLDCRF with Stan's optimizer on a per-frame table and save it (a "
               "versioned JSON file that also records the table's column names).")

EPILOG = """examples:
  pystanfldcrf fit tracks.csv --prefix mtn_ --layers 2 --states 3 -o model.json
  pystanfldcrf fit tracks.parquet --feature-set mtn+veh --restarts 3 --sigma2 0.5 -o m.json
  pystanfldcrf fit tracks.csv --features speed,dist --layers 1 --states 1 -o lccrf.json

The table has one row per frame: a sequence id (--id-col, default seq), a frame number
(--frame-col, default frame), a label (--label-col, default label: integers, e.g. 0 = not
crossing, 1 = crossing, or class names such as cross / wait, which the model file keeps
and predict writes back) and feature columns (default: every other column).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_file_arguments(p, table="training table", output=("MODEL", "model file to write (JSON)"))
    add_labelled_table_options(p)
    add_training_options(p)


@reports_errors
def run(args: argparse.Namespace) -> int:
    from pystanfldcrf.model import ConvergenceWarning

    out = check_output_path(args.output, "-o/--output", table=False)
    model = new_model(args)
    columns = columns_from_args(args)
    data = training_sequences(args, columns)
    classes = data.classes()
    print(f"{args.table}: {len(data.ids)} sequences, {data.n_frames} frames, "
          f"{len(data.features)} features, classes {classes.tolist()}")
    print(f"training {model!r} (the first run compiles the Stan program, about a minute)",
          flush=True)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        model.fit(data.X, data.y)
    seconds = time.perf_counter() - t0
    for w in caught:
        if not issubclass(w.category, ConvergenceWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for run_ in model.restarts_:
        state = "converged" if run_["converged"] else "NOT converged"
        print(f"  start {run_['restart'] + 1}/{len(model.restarts_)}: objective "
              f"{run_['objective']:.6f}, {run_['n_iter']} iterations, {state} "
              f"({run_['reason']}), {run_['seconds']:.2f} s")
    print(f"objective {model.objective_:.6f} (log posterior, nats), iterations "
          f"{model.n_iter_}, converged: {'yes' if model.converged_ else 'no'}, "
          f"time {seconds:.2f} s")
    if not model.converged_:
        print(f"warning: the optimizer did not converge: {model.termination_} (raise "
              "--max-iter, or try --restarts)", file=sys.stderr)
        if args.require_converged:
            print(f"error: --require-converged: {out} not written", file=sys.stderr)
            return 1
    save_model(model, out, {"features": data.features, "columns": columns.as_dict(),
                            "source": str(args.table)})
    print(f"wrote {out}")
    return 0
