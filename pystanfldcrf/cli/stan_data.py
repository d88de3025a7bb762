"""`pystanfldcrf stan-data`: the Stan program's data file for a per-frame table.

The JSON written is exactly what :meth:`pystanfldcrf.FLDCRF.stan_data` gives (and what
``fit`` passes to Stan), so the compiled program can be run by hand with CmdStan-style
arguments.
"""

from __future__ import annotations

import argparse

from pystanfldcrf import atomic
from pystanfldcrf.cli._table_commands import (
    add_file_arguments,
    add_labelled_table_options,
    columns_from_args,
    model_sequences,
    new_model,
    reports_errors,
    training_sequences,
)
from pystanfldcrf.frame_tables import TableError, check_output_path

HELP = "write the Stan data file (JSON) for a per-frame table"
DESCRIPTION = ("Write the data file the FLDCRF Stan program gets for a table, to run the "
               "compiled program by hand (see `pystanfldcrf toolchain --path fldcrf`).")

EPILOG = """examples:
  pystanfldcrf stan-data tracks.csv --prefix mtn_ --layers 2 --states 3 -o data.json
  pystanfldcrf stan-data test.csv --model model.json -o test-data.json

Run the Stan program by hand on the data file (CmdStan-style arguments):
  EXE=$(pystanfldcrf toolchain --path fldcrf)     # compiles it the first time
  $EXE method=optimize algorithm=bfgs data file=data.json output file=out.csv
  # also e.g.: ... method=optimize algorithm=lbfgs iter=500 random seed=1 ...
out.csv is a Stan CSV file: comment lines (#), a header and one row with lp__ (the
objective: log-likelihood plus log prior) and the parameter vectors emission.*, bias.*,
transition.*, influence.* (column-major matrices; see docs/fldcrf-model.md).

Without --model the features are z-scored with the table's own statistics (as `fit`
does; --no-standardize to keep them raw); with --model the model's training statistics,
classes and settings are used.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_file_arguments(p, table="labelled per-frame table",
                       output=("DATA.json", "data file to write (JSON)"))
    p.add_argument("--model", default=None, metavar="MODEL",
                   help="a model from `pystanfldcrf fit`: use its settings, feature columns, "
                        "classes and standardisation (the model options are then ignored)")
    add_labelled_table_options(p)


@reports_errors
def run(args: argparse.Namespace) -> int:
    out = check_output_path(args.output, "-o/--output", table=False)
    if out.suffix.lower() != ".json":
        raise TableError(f"-o/--output {args.output!r}: the data file must end in .json "
                         "(CmdStan reads JSON data by suffix)")
    if args.model:
        model, data = model_sequences(args, labels="required", events="ignore")
        unseen = sorted(set(data.classes().tolist()) - set(model.classes_.tolist()))
        if unseen:
            raise TableError(f"{args.table}: {data.columns.describe('label')} has labels {unseen} "
                             f"that model {args.model!r} was not trained on (classes "
                             f"{model.classes_.tolist()})")
    else:
        model = new_model(args)
        data = training_sequences(args, columns_from_args(args))
    doc = model.stan_data(data.X, data.y)
    atomic.write_json(out, doc)
    print(f"{args.table}: {doc['n_seq']} sequences, {doc['F']} frames, {doc['D']} features, "
          f"{doc['K']} labels; L={doc['L']}, N={doc['N']}")
    print(f"wrote {out}")
    print("run by hand: $(pystanfldcrf toolchain --path fldcrf) method=optimize "
          f"algorithm=bfgs data file={out} output file=out.csv")
    return 0
