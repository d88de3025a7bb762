"""Time per training epoch of the LSTM baseline on a JAAD-sized problem, and what the
paper's grid and the reduced grid cost in the JAAD nested cross-validation.

Run:  .venv/bin/python benchmarks/lstm_epoch_time.py [--epochs 3] [--threads 1,2]
          [--jaad PATH | --no-jaad] [--out reports/lstm-timing.md]

Problems: 100 synthetic sequences x 150 frames x 29 features (the JAAD-sized problem of
the FLDCRF benchmark), and, when the JAAD annotations are present, the paper's draw of
JAAD sequences with the mtn+veh features. Training as in the paper: one sequence per
batch, Adam defaults; a warm-up fit of one epoch precedes each timed fit. The protocol
cost assumes the JAAD plan (5 outer x 4 inner folds: inner fits train on ~60 % of the
sequences, refits on ~80 %; per-epoch time is about proportional to the training set) and
--jobs 2 worker processes of one thread each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from pystanfldcrf.baselines.lstm import LSTM_GRID, LSTMClassifier, LSTMFamily, import_torch

PAPER_HIDDEN = [2, 5, 10, 20, 50, 150, 300, 500]
PAPER_EPOCHS = 1000
N_SEQ, T, D = 100, 150, 29
N_OUTER, N_INNER, JOBS = 5, 4, 2
JAAD_SEQUENCES = 120
INNER_SHARE = JAAD_SEQUENCES * 0.8 * 0.75 / N_SEQ   # inner training set vs this problem
OUTER_SHARE = JAAD_SEQUENCES * 0.8 / N_SEQ          # outer training set vs this problem


def synthetic_problem(seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    X = [rng.normal(size=(T, D)) for _ in range(N_SEQ)]
    y = [(np.arange(T) >= rng.integers(0, T)).astype(int) for _ in range(N_SEQ)]
    return X, y


def jaad_problem(root: str | None) -> tuple[list[np.ndarray], list[np.ndarray]] | None:
    """The paper's draw of JAAD sequences with the mtn+veh features, or None without data."""
    try:
        from pystanfldcrf.experiments.jaad import protocol as jp
        from pystanfldcrf.experiments.jaad.features import jaad_cv_data

        prep = jp.prepare_sequences(root, "paper", False, 0)
        data, _ = jaad_cv_data(prep.sequences, "mtn+veh", prep.tables)
    except (FileNotFoundError, ValueError, ImportError) as exc:
        print(f"JAAD sequences not available ({exc}); synthetic problem only")
        return None
    return data.X, data.y


def epoch_seconds(X, y, hidden: int, epochs: int, threads: int) -> tuple[float, float, float]:
    """(wall s/epoch, CPU s/epoch of this process, prediction us/frame), after a warm-up.

    CPU time is what an idle machine's wall time would be for one thread; wall time on
    a shared machine also counts the time other jobs held the cores.
    """
    warm = LSTMClassifier(hidden_size=hidden, epochs=1, eval_every=1, n_threads=threads)
    warm.fit(X, y)
    m = LSTMClassifier(hidden_size=hidden, epochs=epochs, eval_every=epochs, n_threads=threads)
    c0 = time.process_time()
    m.fit(X, y)
    cpu = (time.process_time() - c0) / epochs
    t0 = time.perf_counter()
    m.predict_proba(X)
    infer = (time.perf_counter() - t0) / sum(len(x) for x in X) * 1e6
    return m.train_seconds_ / epochs, cpu, infer


def protocol_seconds(per_epoch: dict[int, float], grid: list[dict], inner_share: float,
                     outer_share: float) -> float:
    """Wall seconds of the LSTM nested CV for one feature set with JOBS workers.

    per_epoch: seconds per epoch on the measured problem; the shares scale it to the
    inner / outer training sets (time is about proportional to sequences and frames).
    Inner: every setting on every inner fold; refit: the selected setting, taken as the
    most expensive one of the grid (an upper bound).
    """
    inner = sum(N_OUTER * N_INNER * per_epoch[s["hidden_size"]] * s["epochs"] * inner_share
                for s in grid)
    refit = N_OUTER * max(per_epoch[s["hidden_size"]] * s["epochs"] for s in grid) * outer_share
    return (inner + refit) / JOBS


def measure(name: str, X, y, epochs: int, threads: list[int]) -> dict:
    rows = {}
    for hidden in PAPER_HIDDEN:
        for th in threads:
            sec, cpu, us = epoch_seconds(X, y, hidden, epochs, th)
            rows[(hidden, th)] = (sec, cpu, us)
            print(f"{name}: hidden={hidden:4d} threads={th}: {sec:7.3f} s/epoch wall, "
                  f"{cpu:7.3f} CPU s/epoch, predict {us:6.1f} us/frame", flush=True)
    return rows


def table(rows: dict, threads: list[int]) -> list[str]:
    head = "| hidden | " + " | ".join(f"wall s/epoch ({t} thr)" for t in threads)
    head += " | CPU s/epoch (1 thr) | 1000 epochs, CPU (1 thr) | predict us/frame (1 thr) |"
    out = [head, "| ---: " * (len(threads) + 4) + "|"]
    for h in PAPER_HIDDEN:
        secs = " | ".join(f"{rows[(h, t)][0]:.3f}" for t in threads)
        _, c1, u1 = rows[(h, 1)]
        out.append(f"| {h} | {secs} | {c1:.3f} | {c1 * PAPER_EPOCHS / 60:.1f} min "
                   f"| {u1:.1f} |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=3, help="timed epochs per size (default 3)")
    ap.add_argument("--threads", default="1", help="comma-separated thread counts (default 1)")
    ap.add_argument("--jaad", default=None, help="JAAD folder (default: as reproduce jaad)")
    ap.add_argument("--no-jaad", action="store_true", help="synthetic problem only")
    ap.add_argument("--out", type=Path, default=Path("reports/lstm-timing.md"))
    args = ap.parse_args(argv)
    threads = sorted({1, *(int(t) for t in args.threads.split(","))})
    torch = import_torch()
    t_start = time.perf_counter()
    load = os.getloadavg()[0]
    X, y = synthetic_problem()
    rows = measure("synthetic", X, y, args.epochs, threads)
    jaad = None if args.no_jaad else jaad_problem(args.jaad)
    jrows = measure("jaad", *jaad, args.epochs, threads) if jaad else None

    paper_grid = [{"hidden_size": h, "epochs": PAPER_EPOCHS} for h in PAPER_HIDDEN]
    reduced_grid = LSTMFamily().settings(quick=False)
    if jrows:
        basis = (f"the JAAD figures ({len(jaad[0])} sequences = the whole paper draw; inner "
                 "fits train on ~60 %, refits on ~80 % of it)")
        per_epoch = {h: jrows[(h, 1)][1] for h in PAPER_HIDDEN}
        shares = (0.8 * 0.75, 0.8)
    else:
        basis = (f"the synthetic figures scaled to {JAAD_SEQUENCES} sequences (inner "
                 f"~{INNER_SHARE:.2f}x, refits ~{OUTER_SHARE:.2f}x this problem)")
        per_epoch = {h: rows[(h, 1)][1] for h in PAPER_HIDDEN}
        shares = (INNER_SHARE, OUTER_SHARE)
    paper_s = protocol_seconds(per_epoch, paper_grid, *shares)
    reduced_s = protocol_seconds(per_epoch, reduced_grid, *shares)
    one_paper_fit = sum(per_epoch[h] * PAPER_EPOCHS for h in PAPER_HIDDEN)

    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    cmd = "benchmarks/lstm_epoch_time.py" + "".join(f" {a}" for a in (argv or sys.argv[1:]))
    lines = [
        "# LSTM baseline: training time per epoch",
        "",
        f"Command: `.venv/bin/python {cmd}` ({(time.perf_counter() - t_start) / 60:.1f} min)  ",
        f"Machine: {machine}, Python {sys.version.split()[0]}, torch {torch.__version__} "
        f"(CPU build); load average {load:.1f} at the start (the machine is shared: wall "
        "times include other jobs' use of the cores, CPU times do not).  ",
        "Training: one sequence per batch, Adam defaults (fused CPU kernel); mean of "
        f"{args.epochs} timed epochs after a warm-up fit.",
        "",
        f"## Synthetic JAAD-sized problem: {N_SEQ} sequences x {T} frames x {D} features",
        "",
        *table(rows, threads),
        "",
    ]
    if jrows:
        n_frames = sum(len(x) for x in jaad[0])
        lines += [
            f"## JAAD, paper draw, mtn+veh: {len(jaad[0])} sequences, {n_frames} frames, "
            f"{jaad[0][0].shape[1]} features",
            "",
            *table(jrows, threads),
            "",
        ]
    lines += [
        "## What the JAAD nested cross-validation costs (one feature set)",
        "",
        f"Plan: {N_OUTER} outer x {N_INNER} inner folds, {JOBS} worker processes of 1 thread, "
        f"refit cost bounded by the most expensive setting; estimated from the CPU times of "
        f"{basis}, i.e. for an otherwise idle machine.",
        "",
        f"- One fit of every paper setting (8 sizes x {PAPER_EPOCHS} epochs): "
        f"{one_paper_fit / 3600:.1f} h.",
        f"- Paper grid ({len(PAPER_HIDDEN)} sizes x {PAPER_EPOCHS} epochs, checkpoints every "
        f"100): {paper_s / 3600:.1f} h per feature set, {2 * paper_s / 3600:.1f} h for "
        "LSTM-(mtn) and LSTM-(mtn+veh).",
        "- Reduced grid used by `LSTMFamily().settings(quick=False)` "
        f"({_grid_text(reduced_grid)}): "
        f"{reduced_s / 60:.0f} min per feature set, {2 * reduced_s / 60:.0f} min for both.",
        "",
        "Reduced grid constant: `pystanfldcrf.baselines.lstm.LSTM_GRID` = "
        f"`{json.dumps(LSTM_GRID)}`.",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")
    return 0


def _grid_text(grid: list[dict]) -> str:
    sizes = ", ".join(str(s["hidden_size"]) for s in grid)
    return (f"hidden {sizes}; {grid[0]['epochs']} epochs, checkpoints every "
            f"{grid[0]['eval_every']}")


if __name__ == "__main__":
    sys.exit(main())
