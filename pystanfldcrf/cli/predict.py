"""`pystanfldcrf predict`: per-frame class probabilities and labels for a per-frame table."""

from __future__ import annotations

import argparse

import numpy as np

from pystanfldcrf.cli._table_commands import (
    add_feature_options,
    add_file_arguments,
    add_table_options,
    model_sequences,
    reports_errors,
)
from pystanfldcrf.frame_tables import check_output_path, predictions_frame, write_table

PREDICT_MODES = ("filter", "smooth", "viterbi")

HELP = "per-frame probabilities of a fitted model on a table"
DESCRIPTION = ("Apply a model written by `pystanfldcrf fit` to a per-frame table and write "
               "per-frame class probabilities and predicted labels.")

EPILOG = """examples:
  pystanfldcrf predict model.json tracks.csv -o predictions.csv
  pystanfldcrf predict model.json tracks.parquet --mode smooth -o predictions.parquet

Output: one row per frame with the sequence id and frame columns, p_<class> for every
class and the predicted label. Modes: filter = P(label_t | frames 1..t) (online, the
paper's); smooth = P(label_t | all frames); viterbi = the labels of the most probable
hidden path, written with the smoothed probabilities.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_file_arguments(p, model=True,
                       output=("OUT", "predictions table to write (.csv, .parquet)"))
    p.add_argument("--mode", choices=PREDICT_MODES, default="filter",
                   help="filter (default), smooth or viterbi")
    add_feature_options(p, from_model=True)
    add_table_options(p, defaults_from_model=True)


def sequence_proba(model, data, mode: str) -> list[np.ndarray]:
    """Filtered or smoothed probabilities per sequence, with a progress bar on a terminal."""
    from tqdm import tqdm
    bar = tqdm(data.X, desc=f"{mode} probabilities", unit="seq", disable=None, leave=False)
    return [model.predict_proba([x], mode=mode)[0] for x in bar]


def predict_table(model, data, mode: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(probabilities, predicted labels) per sequence."""
    if mode == "viterbi":
        return sequence_proba(model, data, "smooth"), list(model.decode(data.X))
    proba = sequence_proba(model, data, mode)
    return proba, [model.classes_[np.argmax(p, axis=1)] for p in proba]


@reports_errors
def run(args: argparse.Namespace) -> int:
    out = check_output_path(args.output, "-o/--output")
    model, data = model_sequences(args, labels="ignore", events="ignore")
    proba, predicted = predict_table(model, data, args.mode)
    frame = predictions_frame(data, proba, model.classes_.tolist(), predicted)
    write_table(frame, out)
    print(f"{args.table}: {len(data.ids)} sequences, {data.n_frames} frames ({args.mode})")
    print(f"wrote {out}")
    return 0
