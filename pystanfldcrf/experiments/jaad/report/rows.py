"""Markdown rows of the JAAD report's tables, each a list of lines (header included where
the table has one): window tables with the paper's rows, the goal, track ages, the named
sequences, paired comparisons, run times."""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation.compare import paired_bootstrap
from pystanfldcrf.evaluation.metrics import (
    WINDOWS,
    ScoredSequences,
    aligned_table,
    balanced_accuracy,
    window_table,
)

from .. import rules
from .analysis import AGE_BINS, AGE_MIN_FRAMES, age_spread, comparison_pairs
from .paper import PAPER_NUMBERS, paper_row


def pct(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.1f}"


def diff(ours, paper) -> str:
    if ours is None or paper is None:
        return "n/a"
    return f"{ours - paper:+.1f}"


def window_rows(systems: dict, group: str, references: dict | None = None) -> list[str]:
    head = "| system | " + " | ".join(f"{w} s" for w in WINDOWS) + " |"
    rows = [head, "|" + "---|" * (len(WINDOWS) + 1)]
    for name, entry in systems.items():
        w = entry["windows"].get(group, {})
        rows.append(f"| {name} (ours) | " + " | ".join(pct(w.get(k)) for k in WINDOWS) + " |")
        paper = paper_row(name, group)
        rows.append(f"| {name} (paper) | " + " | ".join(
            pct(paper.get(k)) if paper else "n/a" for k in WINDOWS) + " |")
        rows.append(f"| *{name}: ours - paper (points)* | " + " | ".join(
            diff(w.get(k), paper.get(k) if paper else None) for k in WINDOWS) + " |")
    for name, paper in PAPER_NUMBERS.items():
        if name not in systems and group in paper and "spa" in name:
            rows.append(f"| {name} (paper; not run here: needs JAAD's videos) | " + " | ".join(
                pct(paper[group].get(k)) for k in WINDOWS) + " |")
    for name, entry in (references or {}).items():
        w = entry["windows"].get(group, {})
        rows.append(f"| *{name} (reference)* | " + " | ".join(pct(w.get(k)) for k in WINDOWS)
                    + " |")
    return rows


def goal_status(systems: dict, references: dict, name: str = "FLDCRF-mtn+veh") -> list[str]:
    """The issue's goal for ``name``, stated per window: at or above the paper's table in
    every window of both groups, and above both constant predictors on balanced accuracy."""
    e = systems.get(name)
    if e is None:
        return [f"- {name} has not been run: goal not assessed."]
    out = []
    for group, label in (("stand_start", "standing & starting"),
                         ("cross_stop", "crossing & stopping")):
        paper = paper_row(name, group) or {}
        below = [f"{k} s {e['windows'][group].get(k) or 0:.1f} vs {paper[k]:.1f}"
                 for k in WINDOWS if k in paper
                 and (e["windows"][group].get(k) is None
                      or e["windows"][group][k] < paper[k])]
        out.append(f"- {label}: " + ("at or above the paper in every window." if not below
                                     else f"below the paper in {len(below)} of {len(WINDOWS)} "
                                          "windows (" + "; ".join(below) + ")."))
    bal = {k: balanced_accuracy(e["windows_per_type"], k) for k in WINDOWS}
    refs = {n: {k: balanced_accuracy(r["windows_per_type"], k) for k in WINDOWS}
            for n, r in references.items()}
    fails = [k for k in WINDOWS if bal[k] is None
             or any(r[k] is not None and bal[k] <= r[k] for r in refs.values())]
    out.append("- balanced accuracy above both constant predictors (50 %): "
               + ("in every window (" if not fails else f"not in {', '.join(fails)} (")
               + ", ".join(f"{k} s {pct(bal[k])}" for k in WINDOWS) + ").")
    return out


def age_rows(name: str, ages: dict[str, dict[str, dict]],
             intervals: dict[str, tuple[float, float]] | None = None) -> list[str]:
    """Markdown rows (system, type, accuracy (frames) per bin, spread, its interval over
    resampled sequences) of one system."""
    rows = []
    for typ, bins in ages.items():
        cells = [f"{bins[b]['accuracy']:.0f} ({bins[b]['n']})" if b in bins else "-"
                 for b in AGE_BINS]
        ci = (intervals or {}).get(typ)
        rows.append(f"| {name} | {typ} | " + " | ".join(cells) + f" | {pct(age_spread(bins))}"
                    + (f" | {ci[0]:.1f} .. {ci[1]:.1f} |" if ci else " | |"))
    return rows


AGE_HEADER = ["| system | type | " + " | ".join(AGE_BINS) + " | spread (bins >= "
              f"{AGE_MIN_FRAMES} frames) | spread, 95 % interval over resampled sequences |",
              "|" + "---|" * (len(AGE_BINS) + 4)]


def named_rows(prep, scored: dict) -> list[str]:
    """The paper's named sequences (rules.PAPER_NAMED) with our outcome per system."""
    by_key = {(s.video, s.track, s.type): s for s in prep.sequences}
    rows = ["| paper id | JAAD 2.0 track | type | our sequence | history / future (s) | "
            "the paper says | ours: 2-0 s / 0-(-1) s accuracy (%) |",
            "|---|---|---|---|---|---|---|"]
    for pid, (video, track, typ, says) in rules.PAPER_NAMED.items():
        seq = by_key.get((video, track, typ))
        if seq is None:
            rows.append(f"| {pid} | {video}/{track} | {typ} | not in this draw | - | {says} "
                        "| - |")
            continue
        pre = seq.event / rules.TARGET_FPS
        post = (seq.n_frames - 1 - seq.event) / rules.TARGET_FPS
        outcome = []
        for name, sc in scored.items():
            if seq.id not in sc.ids:
                continue
            k = sc.ids.index(seq.id)
            one = ScoredSequences([sc.proba[k]], sc.classes, [sc.types[k]], [sc.events[k]],
                                  [seq.id], sc.fps)
            w = window_table(aligned_table(one), {"x": [typ]})["x"]
            outcome.append(f"{name} {pct(w['2-0'])} / {pct(w['0-(-1)'])}")
        rows.append(f"| {pid} | {video}/{track} | {typ} | `{seq.id}` | {pre:.1f} / {post:.1f} "
                    f"| {says} | {'; '.join(outcome) or 'n/a'} |")
    return rows


def comparison_rows(scored: dict, seed: int = 0) -> list[str]:
    rows = ["| a - b | tests | pooled 2-0 s | balanced 2-0 s | pooled 0-(-1) s | "
            "balanced 0-(-1) s |", "|---|---|---|---|---|---|"]
    for a, b, what in comparison_pairs(scored):
        early = paired_bootstrap(scored[a], scored[b], "2-0", seed=seed)
        late = paired_bootstrap(scored[a], scored[b], "0-(-1)", seed=seed)
        rows.append(f"| {a} - {b} | {what} | {early['pooled']} | {early['balanced']} | "
                    f"{late['pooled']} | {late['balanced']} |")
    return rows if len(rows) > 2 else []


def runtime_rows(systems: dict) -> list[str]:
    """The training / inference time comparison (FLDCRF vs other families)."""
    rows = ["| system | train s per outer fold (refit, mean) | inner fits: total train s | "
            "inference us/frame | train time vs FLDCRF, same features |",
            "|---|---|---|---|---|"]
    for name, e in systems.items():
        fs = name.split("-", 1)[1]
        ref = systems.get(f"FLDCRF-{fs}")
        ratio = (f"{e['train_seconds'] / ref['train_seconds']:.1f}x"
                 if ref and not name.startswith("FLDCRF") and ref["train_seconds"] > 0
                 else "-")
        total = sum(t["total"] for t in e.get("inner_train_seconds", {}).values())
        rows.append(f"| {name} | {e['train_seconds']:.1f} | {total:.0f} | "
                    f"{e['infer_us_per_frame']:.1f} | {ratio} |")
    return rows


__all__ = ["AGE_HEADER", "age_rows", "comparison_rows", "diff", "goal_status", "named_rows",
           "pct", "runtime_rows", "window_rows"]
