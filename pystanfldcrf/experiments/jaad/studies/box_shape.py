"""Whether the box's change of shape with the gait joins the JAAD motion columns (six draws).

Run:  .venv/bin/python -m pystanfldcrf.experiments.jaad.studies.box_shape [--seeds 0,1,2,3,4,5]
          [--jobs 2] [--out reports/jaad/studies/shape_pooled.md]

The seventh selection (reports/jaad/NOTES.md). Why, said as it happened: cause 10 and
cause 11 had found that a far pedestrian's frame, early in its track, barely tells walking
from standing through the lateral motion of its box, and that the committed scores could
not meet the track-age bound by any decision rule without more evidence early in a track.
A features-only measurement on every eligible crossing and standing sequence (no fit, no
prediction; section 1 of the page, which includes the committed draw's test sequences, as
evidence_by_size.md does) then found that the *shape* of the observed boxes carries that
evidence: a walking pedestrian's legs open and close, so the box's aspect ratio swings
from frame to frame (``pystanfldcrf.features.box_shape``). This round decides, on the
inner CV only, whether the systems use it.

Variants (fixed before the run), each the systems' mtn+veh columns (the 27 motion columns,
the 9 lateral speeds, ``ego_dep`` and the ego velocity) and the rest of the design as the
systems' (FLDCRF 1/1, sequence weights, transition prior, filtered from the track's start),
on the inner CV of every draw of ``--seeds`` (the paper draws of
``pystanfldcrf.experiments.jaad.studies.replication``, present rules; the outer test parts play no
part):

- the systems' columns as they are (eligible: keeping them is a possible outcome);
- plus ``shp_step`` (the mean frame-to-frame change of the aspect ratio over 10 frames);
- plus ``shp_step`` and ``shp_ratio`` (also the mean aspect ratio over 10 frames).

Rule (fixed before the run): the training-design rule of ``studies.diagnostics`` on the
mean over the draws of each variant's inner summary, as in the sixth round
(``studies.pooled_context``): at least 60 % mean balanced accuracy over the paper's six
windows (if none reaches it, all compared), then the smallest larger-of-the-two age
spreads (crossing, standing), variants within 1 point tied, the tie to the higher
balanced accuracy.
"""

from __future__ import annotations

import sys
from functools import partial

import numpy as np
import pandas as pd

from pystanfldcrf.experiments.jaad.features import system_columns, track_table
from pystanfldcrf.experiments.jaad.loader import load_jaad
from pystanfldcrf.experiments.jaad.report.analysis import auc
from pystanfldcrf.experiments.jaad.rules import build_sequences
from pystanfldcrf.experiments.jaad.studies import pooled_context as jpc
from pystanfldcrf.features import SHAPE_COLUMNS, SPEED_COLUMNS

#: variant name -> the box-shape columns it adds to the systems' mtn+veh columns
SHAPE_VARIANTS: dict[str, list[str]] = {
    "systems' columns": [],
    "+ shp_step": ["shp_step"],
    "+ shp_step + shp_ratio": ["shp_step", "shp_ratio"],
}
#: box-height bins (px) and track-age bins of the evidence section
_HEIGHTS = ((0, 100, "<100"), (100, 200, "100-200"), (200, np.inf, ">=200"))
AGES = ((9, 20, "9-19"), (20, 40, "20-39"), (40, 60, "40-59"), (60, np.inf, "60+"))


def shape_columns(table, shape: list[str]) -> list[str]:
    """The systems' mtn+veh columns of ``table`` with the box-shape columns ``shape``."""
    return system_columns("mtn+veh", table.columns, box_shape=shape)


def _evidence_frames(jaad=None):
    """Crossing and standing frames of every eligible sequence (features only): type, box
    height, track age, the systems' lateral speed (mean of the 9 |a0|) and the two
    box-shape columns."""
    ann = load_jaad(jaad)
    rows = []
    for s in build_sequences(ann)[0]:
        if s.type not in ("crossing", "standing"):
            continue
        tab = track_table(s).iloc[s.start:s.stop]
        rows.append(pd.DataFrame({
            "type": s.type, "height": (tab["y2"] - tab["y1"]).to_numpy(float),
            "age": np.arange(s.start, s.stop),
            "speed": tab[SPEED_COLUMNS].to_numpy(float).mean(axis=1),
            **{c: tab[c].to_numpy(float) for c in SHAPE_COLUMNS}}))
    return pd.concat(rows, ignore_index=True)


def evidence_lines(df) -> list[str]:
    """Section 1: the AUC of each column for crossing against standing frames, per box-height
    bin and per track-age bin (0.5 = no evidence)."""
    cols = ["speed", *SHAPE_COLUMNS]
    lines = ["## 1. The evidence per frame (features only, every eligible sequence)", "",
             "AUC of crossing against standing frames (the probability that a random crossing "
             "frame has the larger value; 0.5 = no evidence), every eligible crossing and "
             "standing sequence (tracks from their first sighting): `speed` is the systems' "
             "lateral speed (mean of the 9 |a0|), `shp_step` and `shp_ratio` the box-shape "
             "columns (`pystanfldcrf.features.box_shape`).", "",
             "| bin | crossing frames | standing frames | " + " | ".join(cols) + " |",
             "|---|---|---|" + "---|" * len(cols)]
    for what, bins in (("height", _HEIGHTS), ("age", AGES)):
        for lo, hi, name in bins:
            d = df[(df[what] >= lo) & (df[what] < hi)]
            c, s = d[d.type == "crossing"], d[d.type == "standing"]
            lines.append(f"| {what} {name} | {len(c)} | {len(s)} | " + " | ".join(
                f"{auc(c[k].to_numpy(), s[k].to_numpy()):.2f}" for k in cols) + " |")
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    variants = {name: partial(shape_columns, shape=cols) for name, cols in SHAPE_VARIANTS.items()}
    return jpc.round_main(argv, __doc__, "pystanfldcrf.experiments.jaad.studies.box_shape",
                          "JAAD: the box's change of shape with the gait, on the inner CV of "
                          "several draws", "reports/jaad/studies/shape_pooled.md", variants, None,
                          preamble=lambda args: evidence_lines(_evidence_frames(args.jaad)))


if __name__ == "__main__":
    sys.exit(main())
