"""The README's notice of how the report's draw compares with other draws of the same design.

``pystanfldcrf.experiments.jaad.studies.replication`` reruns the committed design on other seeds
and writes
``replication.json`` beside the report (schema: ``{"command": str, "runs": {key: {"mode":
"paper" | "all", "seed": int, "design": dict, "context_gain": {"balanced": float, ...},
"systems": {name: {"spread": {type: float | None}, "balanced": {window: float |
None}}}}}}``). When that file
is in the report's folder, :func:`replication_section` summarises it at the top of the
README, so a reader sees at once how far the report's own numbers are typical. Only runs of
the report's own design (``design``, ``jaad.protocol.system_design()``) count.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from .analysis import AGE_SPREAD_BOUND, FLAT_TYPES, spreads_within_bound

logger = logging.getLogger(__name__)

REPLICATION_FILE = "studies/replication.json"
#: the system and window the notice summarises
SYSTEM = "FLDCRF-mtn+veh"
WINDOW = "2-0"


def current_runs(runs: dict, design: dict) -> dict:
    """The runs made with ``design``; the others (an earlier design's, or without one) are
    dropped and logged, so one summary never mixes two designs."""
    keep = {k: r for k, r in runs.items() if r.get("design") == design}
    for k in sorted(runs.keys() - keep.keys()):
        logger.info("replication run %s: made with another design; left out", k)
    return keep


def load_replication(out: str | os.PathLike, design: dict | None = None) -> dict | None:
    """``out/replication.json`` as a dict, with only the runs of ``design`` when given
    (:func:`current_runs`); None when absent, or (with a warning naming the file) when it
    cannot be read or lacks the runs."""
    path = Path(out) / REPLICATION_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        for key, run in data["runs"].items():
            summary = run["systems"][SYSTEM]
            if (not isinstance(summary["spread"], dict) or WINDOW not in summary["balanced"]
                    or "mode" not in run or "seed" not in run):
                raise KeyError(f"run {key}: spread, balanced[{WINDOW!r}], mode or seed")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        logger.warning("%s: not a replication record (%s: %s); the README leaves it out",
                       path, type(exc).__name__, exc)
        return None
    if design is not None:
        data = dict(data, runs=current_runs(data["runs"], design))
    return data


def _range(values: list[float], fmt: str = "{:.1f}") -> str:
    return f"{fmt.format(min(values))} .. {fmt.format(max(values))}"


def replication_section(data: dict | None, seed: int, ids: list[str] | None = None,
                        design_seed: int | None = None,
                        design_ids: list[str] | None = None) -> list[str]:
    """The notice (empty without paper-draw runs): this draw's figures against the other
    paper draws' ranges, for the track-age spreads, the balanced accuracy and the vehicle
    context's gain. ``ids``: the report's sequence ids; a replication whose run of this
    seed holds other sequences is left out (with a warning). ``design_seed``: the seed of
    the draw the design was chosen on (said when it is this report's); ``design_ids``: that
    draw's sequence ids when they differ from this seed's present draw (a rule changed
    since), so the notice says how many of this draw's sequences took part."""
    if data is None:
        return []
    runs = [r for r in data["runs"].values() if r["mode"] == "paper"]
    own = [r for r in runs if r["seed"] == seed]
    others = [r for r in runs if r["seed"] != seed]
    if not own or not others:
        return []
    if ids is not None and "ids" in own[0] and sorted(own[0]["ids"]) != sorted(ids):
        logger.warning("%s: its seed-%d run holds other sequences than this report; the "
                       "README leaves it out", REPLICATION_FILE, seed)
        return []
    own_s = own[0]["systems"][SYSTEM]

    def spread(r, t):
        return r["systems"][SYSTEM]["spread"].get(t)

    def bal(r):
        return r["systems"][SYSTEM]["balanced"][WINDOW]

    lines = ["## This draw among other draws", "",
             f"The same design rerun on {len(others)} other seeds (the draw of the sequences "
             "beside the five the paper names, the folds and the fits; "
             f"[replication.md](studies/replication.md), `{data.get('command', '')}`). {SYSTEM}, "
             f"outer test, this report's draw (seed {seed}) against the range of the others:",
             ""]
    for t in FLAT_TYPES:
        vals = [v for v in (spread(r, t) for r in others) if v is not None]
        if vals and own_s["spread"].get(t) is not None:
            lines.append(f"- track-age spread, {t}: {own_s['spread'][t]:.1f} here, "
                         f"{_range(vals)} on the others (within {AGE_SPREAD_BOUND:g} on "
                         f"{sum(v <= AGE_SPREAD_BOUND for v in vals)} of {len(vals)}).")
    both = sum(spreads_within_bound(r["systems"][SYSTEM]["spread"]) for r in runs)
    lines.append(f"- both spreads within {AGE_SPREAD_BOUND:g}: {both} of {len(runs)} draws "
                 "(this one included).")
    vals = [bal(r) for r in others if bal(r) is not None]
    if vals and bal(own[0]) is not None:
        above = sum(bal(own[0]) > v for v in vals)
        lines.append(f"- balanced accuracy {WINDOW} s: {bal(own[0]):.1f} % here, "
                     f"{_range(vals)} % on the others ({sum(v <= 50.0 for v in vals)} at or "
                     f"below the constant predictors' 50 %); this draw is above {above} of "
                     f"{len(vals)}.")
    gains = [r.get("context_gain", {}).get("balanced") for r in others]
    gains = [g for g in gains if g is not None]
    own_gain = own[0].get("context_gain", {}).get("balanced")
    if gains and own_gain is not None:
        lines.append(f"- vehicle context (FLDCRF-mtn+veh - FLDCRF-mtn), balanced {WINDOW} s: "
                     f"{own_gain:+.1f} points here, {_range(gains, '{:+.1f}')} on the others "
                     f"(positive on {sum(g > 0 for g in gains)} of {len(gains)}).")
    pages = ("([training_design.md](studies/training_design.md), [context_design.md]"
             "(studies/context_design.md), [gaps_design.md](studies/gaps_design.md))")
    here = ids if ids is not None else own[0].get("ids")
    if design_seed is not None and seed == design_seed and design_ids is not None and here:
        shared = len(set(here) & set(design_ids))
        lines.append(f"- this draw (seed {seed}) shares {shared} of its {len(here)} sequences "
                     "with the draw on whose inner cross-validation the design was chosen "
                     f"(seed {seed} under the sequence rules of that time) {pages}, so its "
                     "outer test is only in part a fresh draw's; the other draws' ranges "
                     "are the fairer reading.")
    elif design_seed is not None and seed == design_seed:
        lines.append(f"- this draw (seed {seed}) is the one on whose inner cross-validation "
                     f"the design was chosen {pages}, so its outer test is not a "
                     "fresh draw's; the other draws' ranges are the fairer reading.")
    return lines + [""]


__all__ = ["REPLICATION_FILE", "load_replication", "replication_section"]
