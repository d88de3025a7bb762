"""How the LSTM's held-out mt and accuracy move with the training epoch on JAAD.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.lstm_checkpoints [--jaad PATH]
          [--epochs 400] [--out reports/lstm-checkpoints.md]

One split, not the protocol: outer fold 0 of the JAAD plan (paper draw, mtn+veh,
5 outer folds, seed 0), trained on its training part, scored on its test part at every
checkpoint (every 50 epochs) for the hidden sizes of the reduced grid. It shows whether
the epochs dropped from the paper's 1000-epoch schedule would have been selected.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

from pystanfldcrf.baselines.lstm import LSTM_GRID, LSTMClassifier
from pystanfldcrf.evaluation import (
    ScoredSequences,
    aligned_table,
    mt_components,
    nested_folds,
    window_table,
)
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.features import jaad_cv_data
from pystanfldcrf.experiments.jaad.studies import study_parser
from pystanfldcrf.experiments.reporting import publish


def main(argv: list[str] | None = None) -> int:
    ap = study_parser(__doc__)
    ap.add_argument("--epochs", type=int, default=400)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("reports/lstm-checkpoints.md"))
    args = ap.parse_args(argv)
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    t_start = time.perf_counter()
    prep = jp.prepare_sequences(args.jaad, "paper", False, 0)
    data, _ = jaad_cv_data(prep.sequences, "mtn+veh", prep.tables)
    fold = nested_folds(data.groups, data.types, 5, 4, 0)[0]
    tr, te = data.subset(fold.train), data.subset(fold.test)
    lines = [
        "# LSTM: held-out mt and accuracy per checkpoint (JAAD, one split)",
        "",
        "Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.lstm_checkpoints "
        f"--epochs {args.epochs} --every {args.every}`  ",
        f"Split: outer fold 0 of the JAAD plan (paper draw, mtn+veh, seed 0): {len(tr.X)} "
        f"training and {len(te.X)} test sequences. Not the protocol (no inner selection); "
        "it shows where along the epochs the held-out scores lie.",
        "",
        "| hidden | epoch | training loss | test mt | test A | overall 2-0 s (%) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for h in sorted({s["hidden_size"] for s in LSTM_GRID}):
        m = LSTMClassifier(hidden_size=h, epochs=args.epochs, eval_every=args.every,
                           random_state=0).fit(tr.X, tr.y)
        for e, proba in m.iter_checkpoints(te.X):
            table = aligned_table(ScoredSequences(proba, [0, 1], te.types, te.events))
            c = mt_components(table)
            w = window_table(table)["overall"]["2-0"]
            lines.append(f"| {h} | {e} | {m.loss_curve_[e - 1]:.3f} | {c['mt']:.3f} "
                         f"| {c['A']:.3f} | {w:.1f} |")
            print(lines[-1], flush=True)
    lines += ["", f"Run time: {(time.perf_counter() - t_start) / 60:.1f} min.", ""]
    publish(args.out, lines)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
