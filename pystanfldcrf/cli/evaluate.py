"""`pystanfldcrf evaluate`: accuracy of a fitted model on a per-frame table.

With sequence-type and event-frame columns: the paper's time-aligned evaluation
(:mod:`pystanfldcrf.evaluation`: accuracy and stopping probability vs time before the
event, window tables, mt, plots). Without them: plain per-frame accuracy against the
label column. Every output is built in a temporary folder next to DIR and moved into DIR
only when complete.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf.cli._table_commands import (
    add_feature_options,
    add_file_arguments,
    add_table_options,
    model_sequences,
    reports_errors,
)
from pystanfldcrf.cli.predict import sequence_proba
from pystanfldcrf.frame_tables import SequenceTable, TableError, write_table

HELP = "accuracy (vs time around events) of a fitted model on a table"
DESCRIPTION = "Evaluate a model written by `pystanfldcrf fit` on a per-frame table."

EPILOG = """examples:
  pystanfldcrf evaluate model.json test.csv -o eval/
  pystanfldcrf evaluate model.json test.parquet --type-col kind --event-col event -o eval/

With type (crossing/stopping/starting/standing) and event-frame columns the evaluation is
time-aligned around each sequence's event, as in the paper: DIR/results.json (windows,
mt, curves), DIR/windows.csv, DIR/frames.csv, DIR/accuracy.png, DIR/probability.png,
DIR/sequences.png. Without them: per-frame accuracy against the label column in
DIR/results.json, DIR/sequences.csv and DIR/frames.csv. Frames are at --fps (default 15).
"""

#: every file this command may write (stale ones from an earlier run are removed)
OUTPUTS = ("results.json", "windows.csv", "frames.csv", "sequences.csv", "accuracy.png",
           "probability.png", "sequences.png")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_file_arguments(p, model=True, output=("DIR", "output folder"))
    p.add_argument("--mode", choices=("filter", "smooth"), default="filter",
                   help="filter (online, the paper's; default) or smooth probabilities")
    p.add_argument("--fps", type=float, default=15.0,
                   help="frame rate of the table (default 15)")
    p.add_argument("--no-events", action="store_true",
                   help="plain per-frame accuracy even when type/event columns exist")
    p.add_argument("--name", default="FLDCRF", help="system name in results and plots")
    add_feature_options(p, from_model=True)
    add_table_options(p, events=True, defaults_from_model=True)


def _check_output_dir(path: str) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise TableError(f"-o/--output {path!r} exists and is not a folder")
    parent = out.absolute().parent
    if not parent.is_dir():
        raise TableError(f"-o/--output {path!r}: folder {str(parent)!r} does not exist")
    return out


def _publish(tmp: Path, out: Path) -> None:
    """Move a complete output folder into place."""
    if not out.exists():
        os.replace(tmp, out)
        return
    written = {f.name for f in tmp.iterdir()}
    for f in tmp.iterdir():
        os.replace(f, out / f.name)
    for name in OUTPUTS:
        if name not in written and (out / name).is_file():
            (out / name).unlink()
    tmp.rmdir()


def _timed(model, data: SequenceTable, proba: list[np.ndarray], args, tmp: Path) -> dict:
    from pystanfldcrf.evaluation import (
        CROSSING,
        NOT_CROSSING,
        ScoredSequences,
        aligned_table,
        scored_entry,
    )
    from pystanfldcrf.evaluation.plots import plot_accuracy, plot_probability, plot_sequences
    from pystanfldcrf.evaluation.results import write_results

    classes = model.classes_.tolist()
    if not {NOT_CROSSING, CROSSING} <= set(classes):
        raise TableError(f"model {args.model!r} has classes {classes}; the time-aligned "
                         f"evaluation needs {NOT_CROSSING} (not crossing) and {CROSSING} "
                         "(crossing); use --no-events for plain accuracy")
    ids = [str(i) for i in data.ids]
    scored = ScoredSequences(proba, classes, data.types, data.events, ids=ids, fps=args.fps)
    entry = scored_entry(scored)
    if data.y is not None:
        entry["label_accuracy"] = _label_accuracy(model, data, proba)
    table = aligned_table(scored)
    plot_sequences(table, tmp / "sequences.png", f"{args.name}: P(not-crossing) per sequence")
    first = dict(zip(ids, (int(f[0]) for f in data.frames), strict=True))
    frame_numbers = table["seq"].map(first) + table["frame"]
    table = table.rename(columns={"frame": "index"})
    table.insert(2, data.columns.frame, frame_numbers)
    table = table.rename(columns={"seq": data.columns.seq})
    counts = {t: data.types.count(t) for t in dict.fromkeys(data.types)}
    protocol = {"command": "pystanfldcrf evaluate", "model": str(args.model),
                "table": str(args.table), "mode": args.mode, "fps": args.fps,
                "features": data.features, "columns": data.columns.as_dict()}
    write_results(tmp / "results.json", protocol, counts, {args.name: entry})
    rows = [{"group": g, **w} for g, w in entry["windows"].items()]
    rows += [{"group": t, **w} for t, w in entry["windows_per_type"].items()]
    write_table(pd.DataFrame(rows), tmp / "windows.csv")
    write_table(table, tmp / "frames.csv")
    plot_accuracy({args.name: entry["curves"]}, tmp / "accuracy.png")
    plot_probability({args.name: entry["curves"]}, tmp / "probability.png")
    return entry


def _label_accuracy(model, data: SequenceTable, proba: list[np.ndarray]) -> float:
    pred = np.concatenate([model.classes_[np.argmax(p, axis=1)] for p in proba])
    return float(np.mean(pred == np.concatenate(data.y)) * 100.0)


def _plain(model, data: SequenceTable, proba: list[np.ndarray], args, tmp: Path) -> dict:
    from pystanfldcrf.evaluation.results import write_json_atomic

    if data.y is None:
        raise TableError(f"{args.table}: nothing to evaluate against: no "
                         f"{data.columns.describe('label')} and no type/event columns "
                         f"({data.columns.describe('type')}, {data.columns.describe('event')})")
    classes = model.classes_
    pred = [classes[np.argmax(p, axis=1)] for p in proba]
    truth = np.concatenate(data.y)
    flat = np.concatenate(pred)
    labels = sorted(set(classes.tolist()) | set(np.unique(truth).tolist()))
    confusion = {str(t): {str(q): int(np.sum((truth == t) & (flat == q))) for q in labels}
                 for t in labels}
    per_class = {str(c): (float(np.mean(flat[truth == c] == c) * 100.0)
                          if np.any(truth == c) else None) for c in labels}
    entry = {"frame_accuracy": float(np.mean(flat == truth) * 100.0),
             "class_accuracy": per_class, "confusion": confusion,
             "n_sequences": len(data.ids), "n_frames": data.n_frames}
    unseen = sorted(set(np.unique(truth).tolist()) - set(classes.tolist()))
    if unseen:  # the model can never predict them: every such frame counts as an error
        entry["unseen_labels"] = {str(c): int(np.sum(truth == c)) for c in unseen}
    protocol = {"command": "pystanfldcrf evaluate", "model": str(args.model),
                "table": str(args.table), "mode": args.mode, "features": data.features,
                "columns": data.columns.as_dict(), "time_aligned": False}
    write_json_atomic(tmp / "results.json", {"protocol": protocol, "systems": {args.name: entry}})
    seq = pd.DataFrame({
        data.columns.seq: data.ids, "frames": [len(f) for f in data.frames],
        "accuracy": [float(np.mean(p == y) * 100.0) for p, y in zip(pred, data.y, strict=True)],
    })
    write_table(seq, tmp / "sequences.csv")
    lengths = [len(f) for f in data.frames]
    frames = pd.DataFrame({
        data.columns.seq: np.repeat(np.asarray(data.ids, dtype=object), lengths),
        data.columns.frame: np.concatenate(data.frames),
        data.columns.label: truth, "predicted": flat, "correct": flat == truth,
    })
    write_table(frames, tmp / "frames.csv")
    return entry


@reports_errors
def run(args: argparse.Namespace) -> int:
    if not args.fps > 0:
        raise TableError(f"--fps must be positive, got {args.fps}")
    out = _check_output_dir(args.output)
    model, data = model_sequences(args, labels="optional",
                                  events="ignore" if args.no_events else "auto")
    proba = sequence_proba(model, data, args.mode)
    parent = out.absolute().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        if data.has_events:
            entry = _timed(model, data, proba, args, tmp)
        else:
            entry = _plain(model, data, proba, args, tmp)
        _publish(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"{args.table}: {len(data.ids)} sequences, {data.n_frames} frames ({args.mode})")
    print(f"per-frame accuracy: {entry['frame_accuracy']:.2f} %")
    if entry.get("unseen_labels"):
        counts = ", ".join(f"{c} ({n} frames)" for c, n in entry["unseen_labels"].items())
        print(f"warning: labels the model never saw in training, counted as errors: {counts}")
    if data.has_events:
        if "label_accuracy" in entry:
            print(f"accuracy against the label column: {entry['label_accuracy']:.2f} %")
        windows = pd.DataFrame(entry["windows"]).T
        print("accuracy (%) in windows of seconds before the event:")
        print(windows.to_string(float_format=lambda v: f"{v:.1f}"))
        mt = entry["mt"]
        print(f"mt = A + P - S = {mt['A']:.3f} + {mt['P']:.3f} - {mt['S']:.3f} = "
              f"{mt['mt']:.3f}")
    print(f"wrote {out}/")
    return 0
