"""results.json and README.md of a benchmark run, with the published rows beside ours.

Published rows: Kotseruba, Rasouli & Tsotsos, *Benchmark for Evaluating Pedestrian Action
Prediction*, WACV 2021, Table 2 (baselines and state of the art; JAAD_beh and JAAD_all
columns: Acc, AUC, F1, P, R) and Table 3 (the proposed PCPA with temporal + modality
attention; Acc, AUC, F1). Their "AUC" is computed on thresholded predictions (see
:mod:`.metrics`). The paper's track counts per split (Section 3, "Data sampling") are
kept too, to check our sample generation against them.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import sys
from pathlib import Path

from pystanfldcrf import atomic
from pystanfldcrf.evaluation.results import write_json_atomic

from .samples import (
    MIN_TRACK_SIZE,
    OBS_LENGTH,
    OVERLAP,
    SPLIT_SET,
    STEP,
    TIME_TO_EVENT,
)

PAPER = ("Kotseruba, Rasouli & Tsotsos, Benchmark for Evaluating Pedestrian Action "
         "Prediction, WACV 2021")
#: Table 2 (JAAD columns): model, variant, inputs -> {subset: (Acc, AUC, F1, P, R)}
PUBLISHED_TABLE2: list[tuple[str, str, str, dict[str, tuple]]] = [
    ("Static", "VGG16", "last frame (RGB)",
     {"beh": (0.59, 0.52, 0.71, 0.63, 0.82), "all": (0.82, 0.75, 0.55, 0.49, 0.63)}),
    ("Static", "ResNet50", "last frame (RGB)",
     {"beh": (0.46, 0.45, 0.54, 0.58, 0.51), "all": (0.81, 0.72, 0.52, 0.47, 0.56)}),
    ("ATGC", "AlexNet", "RGB",
     {"beh": (0.48, 0.41, 0.62, 0.58, 0.66), "all": (0.67, 0.62, 0.76, 0.72, 0.80)}),
    ("ConvLSTM", "VGG16", "RGB",
     {"beh": (0.53, 0.49, 0.64, 0.64, 0.64), "all": (0.63, 0.57, 0.32, 0.24, 0.48)}),
    ("ConvLSTM", "ResNet50", "RGB",
     {"beh": (0.59, 0.55, 0.69, 0.68, 0.70), "all": (0.63, 0.58, 0.33, 0.25, 0.49)}),
    ("SingleRNN", "GRU", "visual + pose + box + speed",
     {"beh": (0.58, 0.54, 0.67, 0.67, 0.68), "all": (0.65, 0.59, 0.34, 0.26, 0.49)}),
    ("SingleRNN", "LSTM", "visual + pose + box + speed",
     {"beh": (0.51, 0.48, 0.61, 0.63, 0.59), "all": (0.78, 0.75, 0.54, 0.44, 0.70)}),
    ("MultiRNN", "GRU", "visual + pose + box + speed",
     {"beh": (0.61, 0.50, 0.74, 0.64, 0.86), "all": (0.79, 0.79, 0.58, 0.45, 0.79)}),
    ("StackedRNN", "GRU", "visual + pose + box + speed",
     {"beh": (0.60, 0.60, 0.66, 0.73, 0.61), "all": (0.79, 0.79, 0.58, 0.46, 0.79)}),
    ("HierarchicalRNN", "GRU", "visual + pose + box + speed",
     {"beh": (0.53, 0.50, 0.63, 0.64, 0.61), "all": (0.80, 0.79, 0.59, 0.47, 0.79)}),
    ("SF-GRU (SFRNN)", "GRU", "visual + pose + box + speed",
     {"beh": (0.51, 0.45, 0.63, 0.61, 0.64), "all": (0.84, 0.84, 0.65, 0.54, 0.84)}),
    ("C3D", "RGB", "RGB",
     {"beh": (0.61, 0.51, 0.75, 0.63, 0.91), "all": (0.84, 0.81, 0.65, 0.57, 0.75)}),
    ("I3D", "RGB", "RGB",
     {"beh": (0.62, 0.56, 0.73, 0.68, 0.79), "all": (0.81, 0.74, 0.63, 0.66, 0.61)}),
    ("I3D", "optical flow", "optical flow",
     {"beh": (0.62, 0.51, 0.75, 0.65, 0.88), "all": (0.84, 0.80, 0.63, 0.55, 0.73)}),
    ("TwoStream", "VGG16", "RGB + optical flow",
     {"beh": (0.56, 0.52, 0.66, 0.66, 0.66), "all": (0.60, 0.69, 0.43, 0.29, 0.83)}),
]
#: Table 3, final PCPA (temporal + modality attention): {subset: (Acc, AUC, F1)}
PUBLISHED_PCPA = {"beh": (0.58, 0.50, 0.71), "all": (0.84, 0.86, 0.68)}
#: Section 3: pedestrian tracks in train / val / test before the length filter
PAPER_TRACKS = {"beh": {"train": 324, "val": 48, "test": 276},
                "all": {"train": 1355, "val": 202, "test": 1023}}
SUBSET_NAMES = {"beh": "JAAD_beh", "all": "JAAD_all"}


def _f(v, nd: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}f}"


def protocol_text() -> list[str]:
    return [
        f"Samples as the benchmark's code generates them (`{SPLIT_SET}` video split, "
        f"sequence type crossing, observation {OBS_LENGTH} frames, time to event "
        f"{TIME_TO_EVENT[0]}-{TIME_TO_EVENT[1]} frames, overlap {OVERLAP} = a window every "
        f"{STEP} frames, tracks shorter than {MIN_TRACK_SIZE} boxes up to the event "
        "dropped, bystanders only in JAAD_all; rules in "
        "`pystanfldcrf/experiments/crossing_benchmark/samples.py`). Training uses the "
        "benchmark's class "
        "weights (negative n_pos/n, positive n_neg/n) as per-sample weights in the "
        "conditional log-likelihood. Each setting of a system's grid is trained on the "
        "train split and the one of highest ROC AUC on the val split is reported on test; "
        "nothing is chosen on test. FLDCRF: grid (layers, states per label) 1/1 "
        "(linear-chain CRF), 1/2 (LDCRF), 2/2, sigma2 = 1, standardised inputs, L-BFGS; "
        "the sample's probability is the online P(crossing | x_1..T) at its last frame. "
        "Logistic regression: the flattened standardised observation, L2 penalty 0.01 ... "
        "100. Published rows are copied from the paper, not rerun (they use images, poses "
        "and optical flow, which this project does not have).",
    ]


def write_benchmark_report(out: str | os.PathLike, doc: dict, command: str, machine: str) -> Path:
    """Write results.json and README.md under ``out``; returns the README path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(doc, command=command, machine=machine, paper=PAPER,
               date_utc=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"))
    write_json_atomic(out / "results.json", doc)
    plot_glance(doc, out / "metrics.png")
    text = "\n".join(_markdown(doc)) + "\n"
    atomic.write_text(out / "README.md", text)
    return out / "README.md"


def _published(subset: str) -> list[tuple[str, tuple]]:
    """(name, (Acc, AUC, F1)) of every published row of ``subset`` (Table 2, then PCPA)."""
    rows = [(f"{m} ({v})", vals[subset][:3]) for m, v, _, vals in PUBLISHED_TABLE2
            if subset in vals]
    if subset in PUBLISHED_PCPA:
        rows.append(("PCPA", PUBLISHED_PCPA[subset]))
    return rows


def at_a_glance(doc: dict) -> list[str]:
    """The headline table (ours, the constant, the published best and PCPA), the figure
    and what it shows, per subset."""
    lines = ["## At a glance", "",
             "Test split, at the benchmark's threshold 0.5 (AUC of the 0/1 predictions, as "
             "the benchmark computes it); published rows from "
             "[docs/paper-results.md](../../docs/paper-results.md).", "",
             "| subset | system | Acc | AUC | F1 |", "|---|---|---|---|---|"]
    said = []
    for subset, res in doc["subsets"].items():
        name = SUBSET_NAMES.get(subset, subset)
        ours = {n: s["test"] for n, s in res["systems"].items() if not s.get("failed")}
        for n, t in ours.items():
            lines.append(f"| {name} | {n} (ours) | {_f(t['acc'])} | {_f(t['auc'])} | "
                         f"{_f(t['f1'])} |")
        ref = res.get("references", {}).get("always crossing")
        if ref:
            lines.append(f"| {name} | *always crossing* | {_f(ref['acc'])} | "
                         f"{_f(ref['auc'])} | {_f(ref['f1'])} |")
        pub = _published(subset)
        for i, metric in enumerate(("Acc", "AUC", "F1")):
            top = max(pub, key=lambda r, i=i: r[1][i])
            lines.append(f"| {name} | best published {metric}: {top[0]} | "
                         + " | ".join(_f(v) for v in top[1]) + " |")
        fl = {n: t for n, t in ours.items() if n.startswith("FLDCRF")}
        if fl:
            n, t = max(fl.items(), key=lambda kv: kv[1]["auc"])
            best_auc = max(r[1][1] for r in pub)
            said.append(f"On {name} our best FLDCRF by AUC ({n}) has AUC {_f(t['auc'])} "
                        f"against the best published {_f(best_auc)}.")
        if ref:
            beat = sum(r[1][0] > ref["acc"] for r in pub)
            said.append(f"Always predicting crossing has Acc {_f(ref['acc'])} and F1 "
                        f"{_f(ref['f1'])} on {name}'s test split; {beat} of the {len(pub)} "
                        "published models have a higher accuracy.")
    lines += ["", "![test accuracy, AUC and F1](metrics.png)", "",
              " ".join(said) + " What the rows say in full: [NOTES.md](NOTES.md).", ""]
    return lines


def plot_glance(doc: dict, path: Path) -> None:
    """Bar chart of Acc / AUC / F1 per subset: ours, always crossing, best published."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    subsets = list(doc["subsets"])
    fig, axes = plt.subplots(1, len(subsets), figsize=(5.5 * len(subsets), 3.6), squeeze=False)
    for ax, subset in zip(axes[0], subsets, strict=True):
        res = doc["subsets"][subset]
        bars = [(n, (s["test"]["acc"], s["test"]["auc"], s["test"]["f1"]))
                for n, s in res["systems"].items() if not s.get("failed")]
        ref = res.get("references", {}).get("always crossing")
        if ref:
            bars.append(("always crossing", (ref["acc"], ref["auc"], ref["f1"])))
        pub = _published(subset)
        bars.append(("best published", tuple(max(r[1][i] for r in pub) for i in range(3))))
        width = 0.8 / len(bars)
        for k, (n, vals) in enumerate(bars):
            ax.bar([i + k * width for i in range(3)], vals, width, label=n)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(3)], ["Acc", "AUC", "F1"])
        ax.set_ylim(0, 1)
        ax.set_title(SUBSET_NAMES.get(subset, subset))
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _markdown(doc: dict) -> list[str]:
    q = doc.get("quick")
    title = "# JAAD crossing benchmark (Kotseruba et al., WACV 2021)"
    lines = [title + (" - QUICK run" if q else ""), "", *at_a_glance(doc)]
    if q:
        lines += ["**--quick: the first few videos of each split and reduced grids; not the "
                  "benchmark.**", ""]
    lines += [f"Command: `{doc['command']}`  ", f"Machine: {doc['machine']}  ",
              f"Run: {doc['date_utc']} UTC, {doc['wall_seconds'] / 60:.1f} min wall.", ""]
    lines += protocol_text() + [""]
    for subset, res in doc["subsets"].items():
        name = SUBSET_NAMES.get(subset, subset)
        lines += [f"## {name}", ""]
        if res.get("run"):
            r = res["run"]
            lines += [f"Run: `{r['command']}` on {r['executor']}, {r['date_utc']} UTC, "
                      f"{r['wall_seconds'] / 60:.1f} min.", ""]
        lines += ["### Samples per split", "",
                  "| split | samples | crossing | not crossing | tracks used | tracks too "
                  "short | tracks (paper, Sec. 3) |", "|---|---|---|---|---|---|---|"]
        for split, c in res["counts"].items():
            paper = PAPER_TRACKS.get(subset, {}).get(split, "-")
            lines.append(f"| {split} | {c['samples']} | {c['crossing']} | "
                         f"{c['not_crossing']} | {c['tracks']} | {c['tracks_dropped_short']} "
                         f"| {paper} |")
        cw = res["class_weights"]
        lines += ["", f"Class weights (train): not crossing {float(cw['0']):.3f}, crossing "
                  f"{float(cw['1']):.3f}.", "", "### Test results", "",
                  "Acc, AUC (of the 0/1 predictions, as the benchmark computes it), F1, "
                  "precision, recall at the benchmark's threshold 0.5; ROC AUC from the "
                  "probabilities (ours only).", "",
                  "| system | inputs | Acc | AUC | F1 | P | R | ROC AUC | selected (val ROC AUC) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for sname, s in res["systems"].items():
            if s.get("failed"):
                lines.append(f"| **{sname}** | - | every setting failed | | | | | | |")
                continue
            t = s["test"]
            sel = ", ".join(f"{k}={v}" for k, v in s["selected"].items())
            val = next((r.get("val_roc_auc") for r in s["settings"]
                        if r["setting"] == s["selected"] and not r["failed"]), None)
            lines.append(f"| **{sname}** (ours) | {s['inputs']} | {_f(t['acc'])} | "
                         f"{_f(t['auc'])} | {_f(t['f1'])} | {_f(t['precision'])} | "
                         f"{_f(t['recall'])} | {_f(t['roc_auc'])} | {sel} ({_f(val, 3)}) |")
        for rname, t in res["references"].items():
            lines.append(f"| *{rname}* (reference) | - | {_f(t['acc'])} | {_f(t['auc'])} | "
                         f"{_f(t['f1'])} | {_f(t['precision'])} | {_f(t['recall'])} | "
                         f"{_f(t['roc_auc'])} | - |")
        for model, variant, inputs, vals in PUBLISHED_TABLE2:
            a = vals[subset] if subset in vals else None
            if a:
                lines.append(f"| {model} ({variant}) [Table 2] | {inputs} | " +
                             " | ".join(_f(v) for v in a) + " | - | - |")
        if subset in PUBLISHED_PCPA:
            a = PUBLISHED_PCPA[subset]
            lines.append("| PCPA (temp. + mod. attention) [Table 3] | RGB (C3D) + pose + box | "
                         + " | ".join(_f(v) for v in a) + " | - | - | - | - |")
        lines += ["", "### Settings (val split)", "",
                  "| system | setting | val ROC AUC | val Acc | train s | converged |",
                  "|---|---|---|---|---|---|"]
        for sname, s in res["systems"].items():
            for r in s["settings"]:
                sel = ", ".join(f"{k}={v}" for k, v in r["setting"].items())
                if r["failed"]:
                    lines.append(f"| {sname} | {sel} | failed | | | |")
                    continue
                conv = r.get("info", {}).get("converged", "-")
                lines.append(f"| {sname} | {sel} | {_f(r['val_roc_auc'], 3)} | "
                             f"{_f(r['val']['acc'], 3)} | {r['train_seconds']:.1f} | {conv} |")
        lines.append("")
    lines += [f"Published rows: {PAPER}, Table 2 (JAAD_beh / JAAD_all columns) and Table 3 "
              "(PCPA, temporal + modality attention).", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    """``python -m pystanfldcrf.experiments.crossing_benchmark.report DIR [--add
    OTHER/results.json ...]``:
    rewrite DIR/README.md from DIR/results.json (the numbers are kept); ``--add`` first
    copies the subsets of other runs' results (same seed and quick) into DIR/results.json,
    for a report whose subsets were run as separate commands (each keeps its run line)."""
    import argparse
    import json

    from pystanfldcrf.evaluation.results import write_json_atomic

    ap = argparse.ArgumentParser(prog="python -m "
                                      "pystanfldcrf.experiments.crossing_benchmark.report")
    ap.add_argument("dir")
    ap.add_argument("--add", action="append", default=[], metavar="RESULTS_JSON")
    args = ap.parse_args(argv)
    out = Path(args.dir)
    try:
        doc = json.loads((out / "results.json").read_text())
        for other in args.add:
            part = json.loads(Path(other).read_text())
            if (part.get("seed"), part.get("quick")) != (doc.get("seed"), doc.get("quick")):
                print(f"error: {other}: seed/quick {part.get('seed')}/{part.get('quick')} "
                      f"differ from {doc.get('seed')}/{doc.get('quick')}", file=sys.stderr)
                return 1
            for name, sub in part["subsets"].items():
                sub.setdefault("run", {"command": part.get("command", "?"),
                                       "executor": part.get("executor", "?"),
                                       "date_utc": part.get("date_utc", "?"),
                                       "wall_seconds": part.get("wall_seconds", 0.0)})
                doc["subsets"][name] = sub
            doc["wall_seconds"] = doc.get("wall_seconds", 0.0) + part.get("wall_seconds", 0)
    except (OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.add:
        write_json_atomic(out / "results.json", doc)
    plot_glance(doc, out / "metrics.png")
    text = "\n".join(_markdown(doc)) + "\n"
    atomic.write_text(out / "README.md", text)
    print(out / "README.md")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["PAPER", "PAPER_TRACKS", "PUBLISHED_PCPA", "PUBLISHED_TABLE2", "write_benchmark_report"]
