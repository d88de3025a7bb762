"""How much a frame tells: JAAD's walking / standing evidence by pedestrian size and track age.

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.evidence [--jaad PATH]
          [--report reports/jaad] [--out reports/jaad/studies/evidence_by_size.md]

No fitting, nothing chosen. The committed report's FLDCRF systems grow more accurate on
crossing and standing pedestrians as a track ages. Two explanations are confounded,
because JAAD's car approaches every pedestrian it records, so a track's box grows with its
age: the filter gaining confidence from the frames it has watched, or each frame telling
more because the pedestrian is nearer (a box of 50 px carries the same annotation jitter
in body heights as 4 px on one of 200 px). This script separates them as far as the draw
allows, on the sequences of ``pystanfldcrf reproduce jaad`` (paper draw, seed 0, the
systems' rules and features):

1. *Per-frame evidence* (features only): the systems' lateral speed (mean of the 9 |a0|,
   body heights per frame) of crossing against standing frames, per bin of filtered box
   height and per bin of track age: medians and the AUC (the probability that a random
   crossing frame moves faster than a random standing one; 0.5 = no evidence).
2. *Outer-test accuracy by size within age* (the committed records of
   ``--report``/systems, read only): crossing and standing accuracy per track-age bin and
   box-height bin, for FLDCRF-(mtn) and FLDCRF-(mtn+veh); and (2b) per box-height bin the
   AUC of the systems' P(crossing) beside the AUC of the lateral speed and of ``shp_step``
   on the same frames: whether the far pedestrians' frames hold evidence the systems leave
   unused.
3. *Does a longer window tell more?* (features only): the AUC of the systems' lateral
   speed against a net lateral speed over the last N frames, |sum of the box's scaled
   lateral displacements (``features.motion.scaled_lateral_displacement``, mean of the 9
   points)| / N, N = 5 ... 45 (fewer at a track's start), per height and age bin; on the
   paper draw and pooled over the paper draws of seeds 0-2. If far pedestrians' frames
   told little because of the boxes' jitter, a longer window would tell more: the jitter
   of a net displacement does not grow with N while the walk does.
4. *What else the annotations say early in a track* (features only, the same draws):
   per track-age bin, JAAD's ``look`` tag and the pedestrian's lateral position from the
   camera's axis (box centre offset / box height x 1.7 m), crossing against standing.
   Evidence a system would add only if it were there early: one that tells most late in
   a track widens the age spread.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import aligned_table, records
from pystanfldcrf.experiments.jaad import protocol as jp
from pystanfldcrf.experiments.jaad.camera import approximate_camera
from pystanfldcrf.experiments.jaad.features import track_table
from pystanfldcrf.experiments.jaad.report.analysis import (
    AGE_BINS,
    AGE_MIN_FRAMES,
    age_bin_index,
    auc,
    best_balanced_accuracy,
)
from pystanfldcrf.experiments.jaad.studies import study_parser
from pystanfldcrf.features import SPEED_COLUMNS
from pystanfldcrf.features.motion import scaled_lateral_displacement
from pystanfldcrf.machine import machine_description

#: filtered box height bins (px)
_HEIGHTS = [0, 100, 200, np.inf]
_HEIGHT_LABELS = ["<100", "100-200", ">=200"]
TYPES = ("crossing", "standing")
_SYSTEMS = ("mtn", "mtn+veh")


def _evidence_frames(seqs, tables: dict) -> pd.DataFrame:
    """One row per sequence frame: seq, frame (index in the sequence), type, age bin,
    height bin, filtered box height (px), lateral speed (mean of the 9 |a0|) and the box
    shape's change with the gait (``shp_step``)."""
    rows = []
    for s in seqs:
        tab = tables[s.id].iloc[s.start:s.stop]
        h = (tab["y2"] - tab["y1"]).to_numpy(float)
        age = np.arange(s.start, s.stop)
        rows.append(pd.DataFrame({
            "seq": s.id, "frame": np.arange(s.n_frames), "type": s.type,
            "age_bin": age_bin_index(age),
            "height": h, "speed": tab[SPEED_COLUMNS].to_numpy(float).mean(axis=1),
            "shape": tab["shp_step"].to_numpy(float)}))
    df = pd.concat(rows, ignore_index=True)
    df["height_bin"] = pd.cut(df["height"], _HEIGHTS, labels=False, right=False)
    return df


#: windows (frames) of the net lateral speeds of section 3, and the draws it pools
NET_WINDOWS = (5, 10, 15, 30, 45)
WINDOW_SEEDS = (0, 1, 2)
#: track-age bins of section 3 (20 frames each, the last open)
WIDE_AGE_BINS = ("0-19", "20-39", "40-59", "60+")


def net_speeds(boxes: np.ndarray, camera, windows=NET_WINDOWS) -> np.ndarray:
    """(T, len(windows)) net lateral speeds of a (T, 4) track: per frame t and window N,
    |sum of the scaled lateral displacements (mean of the 9 points) into frames
    t-n+1 .. t| / n with n = min(N, t) (body heights per frame; 0 at t = 0)."""
    disp = np.r_[0.0, scaled_lateral_displacement(boxes, camera).mean(axis=1)]
    total = np.cumsum(disp)
    t = np.arange(len(disp))
    out = np.zeros((len(disp), len(windows)))
    for j, w in enumerate(windows):
        n = np.minimum(w, t)
        out[:, j] = np.where(n > 0, np.abs(total - total[t - n]) / np.maximum(n, 1), 0.0)
    return out


def window_frames(seeds, jaad) -> pd.DataFrame:
    """Crossing and standing sequence frames of the paper draws of ``seeds``: seed, height
    bin, wide age bin, the systems' lateral speed and the net speeds of :data:`NET_WINDOWS`."""
    rows = []
    for seed in seeds:
        prep = jp.prepare_sequences(jaad, "paper", False, seed)
        for s in prep.sequences:
            if s.type not in TYPES:
                continue
            tab = track_table(s)
            boxes = tab[["x1", "y1", "x2", "y2"]].to_numpy(float)
            net = net_speeds(boxes, approximate_camera(*s.image_size))
            h = boxes[:, 3] - boxes[:, 1]
            frame = pd.DataFrame({"seed": seed, "type": s.type, "height": h,
                                  "age_bin": np.minimum(np.arange(len(h)) // 20, 3),
                                  "speed": tab[SPEED_COLUMNS].to_numpy(float).mean(axis=1)})
            for j, w in enumerate(NET_WINDOWS):
                frame[f"net{w}"] = net[:, j]
            rows.append(frame.iloc[s.start:s.stop])
    df = pd.concat(rows, ignore_index=True)
    df["height_bin"] = pd.cut(df["height"], _HEIGHTS, labels=False, right=False)
    return df


def bin_pairs(df: pd.DataFrame, key: str, labels):
    """(label, crossing frames, standing frames) per bin of ``key`` that has both."""
    for b, label in enumerate(labels):
        sub = df[df[key] == b]
        c, s = (sub[sub["type"] == t] for t in TYPES)
        if min(len(c), len(s)) > 0:
            yield label, c, s


def _window_rows(df: pd.DataFrame, key: str, labels, what: str) -> list[str]:
    """Per bin of ``key``: frames and the AUC of the lateral speed and of each net speed."""
    lines = []
    for label, c, s in bin_pairs(df, key, labels):
        cells = [f"{auc(c[k].to_numpy(), s[k].to_numpy()):.2f}"
                 for k in ["speed"] + [f"net{w}" for w in NET_WINDOWS]]
        lines.append(f"| {what} | {label} | {len(c)} / {len(s)} | " + " | ".join(cells) + " |")
    return lines


def evidence_rows(df: pd.DataFrame, key: str, labels) -> list[str]:
    """Per bin of ``key``: frames, median height and speed of crossing / standing frames,
    and the AUC of the speed."""
    lines = []
    for b, label in enumerate(labels):
        sub = df[df[key] == b]
        c, s = (sub[sub["type"] == t] for t in TYPES)
        if c.empty and s.empty:
            continue
        area = auc(c["speed"].to_numpy(), s["speed"].to_numpy())
        lines.append(
            f"| {label} | {len(c)} / {len(s)} | {c['height'].median():.0f} / "
            f"{s['height'].median():.0f} | {c['speed'].median():.3f} / "
            f"{s['speed'].median():.3f} | {area:.2f} |")
    return lines


def accuracy_rows(df: pd.DataFrame, name: str) -> list[str]:
    """Accuracy (%) of crossing and standing frames per height bin (rows) and age bin
    (columns), frames in parentheses; cells under 30 frames in italics."""
    lines = []
    for typ in TYPES:
        for b, label in enumerate(_HEIGHT_LABELS):
            sub = df[(df["type"] == typ) & (df["height_bin"] == b)]
            if sub.empty:
                continue
            cells = []
            for a in range(len(AGE_BINS)):
                cell = sub[sub["age_bin"] == a]
                if cell.empty:
                    cells.append("-")
                    continue
                text = f"{100 * cell['correct'].mean():.0f} ({len(cell)})"
                cells.append(text if len(cell) >= AGE_MIN_FRAMES else f"*{text}*")
            lines.append(f"| {name} | {typ} | {label} | " + " | ".join(cells)
                         + f" | {100 * sub['correct'].mean():.0f} ({len(sub)}) |")
    return lines


def score_rows(df: pd.DataFrame, name: str) -> list[str]:
    """Per height bin: frames, the AUC of the system's P(crossing) for crossing against
    standing frames, the best balanced accuracy (%) any threshold on it reaches, and the AUC
    of the two features that tell walking from standing on the same frames."""
    lines = []
    for label, c, s in bin_pairs(df, "height_bin", _HEIGHT_LABELS):
        pc, ps = 1.0 - c["p_stop"].to_numpy(), 1.0 - s["p_stop"].to_numpy()
        lines.append(
            f"| {name} | {label} | {len(c)} / {len(s)} | {auc(pc, ps):.2f} | "
            f"{best_balanced_accuracy(pc, ps):.0f} | "
            f"{auc(c['speed'].to_numpy(), s['speed'].to_numpy()):.2f} | "
            f"{auc(c['shape'].to_numpy(), s['shape'].to_numpy()):.2f} |")
    return lines


#: assumed pedestrian height (m) of the lateral position of section 4 (as ego_dep's)
PEDESTRIAN_HEIGHT_M = 1.7


def other_frames(seeds, jaad) -> pd.DataFrame:
    """Crossing and standing sequence frames of the paper draws of ``seeds``: seed, type,
    track-age bin, JAAD's ``look`` tag as annotated (1 = looking, NaN where untagged) and
    the pedestrian's lateral position |X| (m) from the camera's axis, the observed box
    centre's offset from the image centre scaled by the box height (pinhole, a pedestrian
    of :data:`PEDESTRIAN_HEIGHT_M`; held over unobserved frames)."""
    rows = []
    for seed in seeds:
        prep = jp.prepare_sequences(jaad, "paper", False, seed)
        boxes = prep.annotations.boxes
        tagged = boxes[boxes["look"].notna()].set_index(["video", "track", "frame"])["look"]
        for s in prep.sequences:
            if s.type not in TYPES:
                continue
            frames = s.track_frames[s.start:s.stop]
            look = tagged.reindex(pd.MultiIndex.from_arrays(
                [[s.video] * len(frames), [s.track] * len(frames), frames])).to_numpy()
            b = s.track_boxes[s.start:s.stop]
            x = ((b[:, 0] + b[:, 2]) / 2.0 - s.image_size[0] / 2.0) / (b[:, 3] - b[:, 1])
            rows.append(pd.DataFrame({
                "seed": seed, "type": s.type,
                "age_bin": age_bin_index(np.arange(s.start, s.stop)),
                "looking": np.where(pd.isna(look), np.nan, look == "looking"),
                "lateral_m": np.abs(pd.Series(x * PEDESTRIAN_HEIGHT_M).ffill().to_numpy())}))
    return pd.concat(rows, ignore_index=True)


def other_rows(df: pd.DataFrame, what: str) -> list[str]:
    """Per track-age bin: frames, the share of crossing / standing frames tagged looking,
    the AUC of the tag (standing against crossing: standing pedestrians look more) and of
    the lateral position |X| (crossing against standing)."""
    lines = []
    for label, c, s in bin_pairs(df, "age_bin", AGE_BINS):
        lc, ls = c["looking"].dropna().to_numpy(), s["looking"].dropna().to_numpy()
        xc, xs = c["lateral_m"].dropna().to_numpy(), s["lateral_m"].dropna().to_numpy()
        lines.append(f"| {what} | {label} | {len(c)} / {len(s)} | {100 * lc.mean():.0f} / "
                     f"{100 * ls.mean():.0f} | {auc(ls, lc):.2f} | {np.median(xc):.1f} / "
                     f"{np.median(xs):.1f} | {auc(xc, xs):.2f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = study_parser(__doc__)
    ap.add_argument("--report", type=Path, default=Path("reports/jaad"),
                    help="folder of the committed report's systems/ records")
    ap.add_argument("--out", type=Path, default=Path("reports/jaad/studies/evidence_by_size.md"))
    args = ap.parse_args(argv)
    logging.getLogger("pystanfldcrf.features").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    prep = jp.prepare_sequences(args.jaad, "paper", False, jp.DESIGN_SEED)
    tables = {s.id: track_table(s) for s in prep.sequences}
    df = _evidence_frames(prep.sequences, tables)
    head = ("| bin | frames crossing / standing | median box height (px) | median lateral "
            "speed (body heights / frame) | AUC speed, crossing vs standing |")
    lines = ["# JAAD: how much a frame tells, by pedestrian size and track age", "",
             f"Command: `.venv/bin/python -m pystanfldcrf.experiments.jaad.studies.evidence "
             f"--out {args.out}`. "
             f"Machine: {machine_description()}.", "",
             "No fitting, nothing chosen (module docstring of "
             "`pystanfldcrf.experiments.jaad.studies.evidence`). "
             "Sequences of `pystanfldcrf reproduce jaad` (paper draw, seed 0), the systems' "
             "features; crossing and standing frames only (no change of motion state).", "",
             "## 1. Per-frame evidence: lateral speed of crossing against standing frames", "",
             "By track age (sampled frames since the track's first frame):", "", head,
             "|---|---|---|---|---|", *evidence_rows(df, "age_bin", AGE_BINS), "",
             "By filtered box height:", "", head, "|---|---|---|---|---|",
             *evidence_rows(df, "height_bin", _HEIGHT_LABELS), "",
             "Within one height bin, by track age (AUC only; frames crossing / standing):", "",
             "| box height | " + " | ".join(AGE_BINS) + " |",
             "|" + "---|" * (len(AGE_BINS) + 1)]
    for b, label in enumerate(_HEIGHT_LABELS):
        cells = []
        for a in range(len(AGE_BINS)):
            sub = df[(df["height_bin"] == b) & (df["age_bin"] == a)]
            c, s = (sub.loc[sub["type"] == t, "speed"].to_numpy() for t in TYPES)
            cells.append("-" if min(len(c), len(s)) == 0 else
                         f"{auc(c, s):.2f} ({len(c)} / {len(s)})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "## 2. Outer-test accuracy by box height within track age", "",
              f"The committed records of {args.report}/systems (read only). Accuracy (%) "
              "per cell, frames in parentheses, cells under "
              f"{AGE_MIN_FRAMES} frames in italics; last column: the height bin over all "
              "ages.", "",
              "| system | type | box height | " + " | ".join(AGE_BINS) + " | all ages |",
              "|" + "---|" * (len(AGE_BINS) + 4)]
    section2b: list[str] = []
    for fs in _SYSTEMS:
        name = f"FLDCRF-{fs}"
        got = records.load_record(args.report, name,
                                  jp.system_fingerprint(prep, "fldcrf", fs, jp.DESIGN_SEED))
        if got is None:
            print(f"no record of {name} under {args.report}: run `pystanfldcrf reproduce "
                  "jaad` first", file=sys.stderr)
            return 2
        table = aligned_table(got[1])[["seq", "frame", "correct", "p_stop"]]
        scored = df.merge(table, on=["seq", "frame"], how="inner")
        lines += accuracy_rows(scored, name)
        section2b += score_rows(scored, name)
    lines += ["", "## 2b. The systems' scores against the features, by box height", "",
              "Same frames as section 2. AUC of the system's P(crossing) for crossing "
              "against standing frames, the best balanced accuracy any threshold on it "
              "reaches (it uses the frames' labels: an upper bound on re-thresholding, not a "
              "system), and the AUC of the lateral speed and of `shp_step` alone. A system "
              "that uses the evidence a frame holds has a score AUC at least the features'; "
              "where both are near 0.5 the frames hold little to use.", "",
              "| system | box height | frames crossing / standing | AUC P(crossing) | "
              "best balanced, any threshold | AUC lateral speed | AUC `shp_step` |",
              "|---|---|---|---|---|---|---|", *section2b]
    head3 = ("| draws | bin | frames crossing / standing | AUC lateral speed (10-frame fit) | "
             + " | ".join(f"AUC net {w} frames" for w in NET_WINDOWS) + " |")
    pooled = window_frames(WINDOW_SEEDS, args.jaad)  # (DESIGN_SEED is one of them)
    own = pooled[pooled["seed"] == jp.DESIGN_SEED]
    seeds_text = ", ".join(map(str, WINDOW_SEEDS))
    lines += ["", "## 3. Does a longer window tell more?", "",
              "AUC crossing vs standing frames of the systems' lateral speed (mean of the 9 "
              "|a0|, the degree-2 fit's end point over 10 frames) and of the net lateral "
              "speed over the last N frames (module docstring, section 3); the paper draw "
              f"(seed {jp.DESIGN_SEED}) and the paper draws of seeds {seeds_text} pooled.", "",
              "By filtered box height:", "", head3, "|" + "---|" * (len(NET_WINDOWS) + 4),
              *_window_rows(own, "height_bin", _HEIGHT_LABELS, f"seed {jp.DESIGN_SEED}"),
              *_window_rows(pooled, "height_bin", _HEIGHT_LABELS, f"seeds {seeds_text}"), "",
              "By track age (20-frame bins):", "", head3,
              "|" + "---|" * (len(NET_WINDOWS) + 4),
              *_window_rows(own, "age_bin", WIDE_AGE_BINS, f"seed {jp.DESIGN_SEED}"),
              *_window_rows(pooled, "age_bin", WIDE_AGE_BINS, f"seeds {seeds_text}")]
    others = other_frames(WINDOW_SEEDS, args.jaad)
    lines += ["", "## 4. What else the annotations say early in a track", "",
              "Two candidates the systems do not use, features only (module docstring, "
              "section 4): JAAD's `look` tag (the annotators' reading of whether the "
              "pedestrian looks at the car: a head orientation a system would have to "
              "estimate from the video) and the pedestrian's lateral position |X| from the "
              "camera's axis (m; where on the road the pedestrian is, the nearest the "
              "annotations come to the paper's location context). Per track-age bin: the "
              "share of frames tagged looking, crossing / standing; the AUC of the tag, "
              "standing against crossing; the median |X|, crossing / standing; its AUC, "
              "crossing against standing (0.5 = no evidence either way).", "",
              "| draws | track age | frames crossing / standing | looking (%) | AUC looking "
              "| median lateral position (m) | AUC lateral position |",
              "|---|---|---|---|---|---|---|",
              *other_rows(others[others["seed"] == jp.DESIGN_SEED], f"seed {jp.DESIGN_SEED}"),
              *other_rows(others, f"seeds {seeds_text}")]
    lines += ["", f"({(time.perf_counter() - t0) / 60:.1f} min)", ""]
    atomic.write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
