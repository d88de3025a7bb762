"""The README's "Results at a glance" table, generated from the committed results.json files.

Run from the repository root after a report is rerun::

    python -m pystanfldcrf.cli.readme          # rewrite the block between the markers
    python -m pystanfldcrf.cli.readme --check  # exit 1 if README.md differs from it

(``make readme`` runs the first.) Each row puts the paper's figure (docs/paper-results.md)
beside ours, read from reports/jaad/results.json, reports/simulated/results.json and
reports/benchmark/results.json; nothing in the table is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

BEGIN = "<!-- results-at-a-glance:begin (python -m pystanfldcrf.cli.readme) -->"
END = "<!-- results-at-a-glance:end -->"

#: the paper's figures the rows quote (docs/paper-results.md)
PAPER_JAAD_INNER_MT = 1.3640
PAPER_NTU_MT = {"FLDCRF": 1.4374, "LSTM": 1.3508}
SIM_KEY = "FLDCRF-mtn+spa+veh vs FLDCRF-mtn+spa"
# the design chosen by the round of reports/simulated/studies/fldcrf_gap.md, and the LSTM
# on its inputs
SIM_CHOSEN = "FLDCRF-BAL-mtn+spa+vta+krb+mrg+int"
SIM_CHOSEN_LSTM = "LSTM-mtn+spa+vta+krb+mrg+int"


def _load(root: Path, rel: str) -> dict | None:
    path = root / rel
    return json.loads(path.read_text()) if path.is_file() else None


def _num(v, digits: int = 1, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}{unit}"


def inner_mt(system: dict) -> float | None:
    """Mean over the outer folds of the selected setting's inner-validation mt."""
    vals = [f["inner_mt"][f["selected_key"]][f["variant"]] for f in system.get("folds", [])
            if f.get("selected_key") in f.get("inner_mt", {})]
    return sum(vals) / len(vals) if vals else None


def jaad_rows(doc: dict | None) -> list[tuple[str, str, str, str]]:
    from pystanfldcrf.experiments.jaad.report.paper import PAPER_NUMBERS

    link = "[jaad](reports/jaad/README.md)"
    if doc is None:
        return [("JAAD", "-", "not run", link)]
    sy = doc["systems"]
    fl, ls = sy.get("FLDCRF-mtn+veh"), sy.get("LSTM-mtn+veh")
    pf, pl = PAPER_NUMBERS["FLDCRF-mtn+veh"], PAPER_NUMBERS["LSTM-mtn+veh"]

    def win(s, group, w):
        return None if s is None else s["windows"][group][w]

    def cell(s, group, w, paper):
        v = win(s, group, w)
        return "-" if v is None else f"{v:.1f} % ({v - paper:+.1f})"

    rows = []
    for w in ("1-0", "0.5-0"):
        rows.append((f"JAAD, FLDCRF-(mtn+veh), all sequences, {w} s",
                     f"{pf['overall'][w]:g} %", cell(fl, "overall", w, pf["overall"][w]), link))
    for group, name in (("stand_start", "standing & starting"),
                        ("cross_stop", "crossing & stopping")):
        rows.append((f"JAAD, FLDCRF-(mtn+veh), {name}, 2-0 s", f"{pf[group]['2-0']:.1f} %",
                     cell(fl, group, "2-0", pf[group]["2-0"]), link))
    fv, lv = win(fl, "overall", "1-0"), win(ls, "overall", "1-0")
    rows.append(("JAAD, FLDCRF - LSTM (mtn+veh), all sequences, 1-0 s",
                 f"{pf['overall']['1-0'] - pl['overall']['1-0']:+g} points "
                 f"({pf['overall']['1-0']:g} vs {pl['overall']['1-0']:g})",
                 "-" if fv is None or lv is None else
                 f"{fv - lv:+.1f} points ({fv:.1f} vs {lv:.1f})", link))
    rows.append(("JAAD, FLDCRF-(mtn+veh), mean inner-validation mt",
                 f"{PAPER_JAAD_INNER_MT:.4f}", _num(inner_mt(fl) if fl else None, 4), link))
    return rows


def sim_rows(doc: dict | None) -> list[tuple[str, str, str, str]]:
    link = "[simulated](reports/simulated/README.md)"
    a = (doc or {}).get("analysis") or {}
    systems = a.get("systems", {})
    key = a.get("comparisons_stopping_lead", {}).get(SIM_KEY)
    gain = "-" if not key else (f"{key['mean_s']:+.2f} s (95 % CI {key['ci95_s'][0]:+.2f} .. "
                                f"{key['ci95_s'][1]:+.2f})" if "ci95_s" in key
                                else f"{key['mean_s']:+.2f} s")

    def lead(name: str) -> str:
        v = systems.get(name, {}).get("accuracy_70_from_s_positive_context")
        return "-" if v is None else f"{v:.2f} s before"

    def lead_all(name: str) -> str:
        v = systems.get(name, {}).get("accuracy_70_from_s_all")
        return "-" if v is None else f"{v:.2f} s before"

    chosen = a.get("comparisons_stopping_lead", {}).get(f"{SIM_CHOSEN} vs FLDCRF-mtn+spa")
    chosen_gain = "-" if not chosen or "ci95_s" not in chosen else (
        f"{chosen['mean_s']:+.2f} s (95 % CI {chosen['ci95_s'][0]:+.2f} .. "
        f"{chosen['ci95_s'][1]:+.2f})")

    def mt(name: str) -> str:
        return _num(systems.get(name, {}).get("selection", {}).get("mean_best_inner_mt"), 4)

    return [
        ("Simulated NTU, vehicle context's stopping lead (FLDCRF msv - ms)", "about +0.5 s",
         gain, link),
        ("Simulated NTU, FLDCRF-msv keeps 70 % stopping accuracy from", "about 0.9 s before",
         lead("FLDCRF-mtn+spa+veh"), link),
        ("Simulated NTU, LSTM-msv keeps 70 % stopping accuracy from", "later than FLDCRF",
         lead("LSTM-mtn+spa+veh"), link),
        ("Simulated NTU, mean validation mt, FLDCRF vs LSTM (msv)",
         f"{PAPER_NTU_MT['FLDCRF']:.4f} vs {PAPER_NTU_MT['LSTM']:.4f}",
         f"{mt('FLDCRF-mtn+spa+veh')} vs {mt('LSTM-mtn+spa+veh')}", link),
        ("Simulated NTU, beyond the paper: chosen design's stopping lead over FLDCRF-ms",
         "about +0.5 s (msv)", chosen_gain, link),
        ("Simulated NTU, beyond the paper: 70 % stopping accuracy from, chosen FLDCRF vs "
         "LSTM on the same inputs", "about 0.9 s before (FLDCRF-msv)",
         f"{lead_all(SIM_CHOSEN)} vs {lead_all(SIM_CHOSEN_LSTM)}", link),
    ]


def benchmark_rows(doc: dict | None) -> list[tuple[str, str, str, str]]:
    from pystanfldcrf.experiments.crossing_benchmark.report import (
        PUBLISHED_PCPA,
        PUBLISHED_TABLE2,
        SUBSET_NAMES,
    )

    link = "[benchmark](reports/benchmark/README.md)"
    if doc is None:
        return [("WACV 2021 crossing benchmark", "-", "not run", link)]
    rows = []
    for subset, res in doc["subsets"].items():
        best = [max(v[subset][i] for *_, v in PUBLISHED_TABLE2) for i in range(3)]
        pcpa = PUBLISHED_PCPA[subset]
        paper = (f"PCPA {pcpa[0]:.2f} / {pcpa[1]:.2f} / {pcpa[2]:.2f}; best of Table 2 "
                 f"{best[0]:.2f} / {best[1]:.2f} / {best[2]:.2f}")
        ours = []
        for name, s in res["systems"].items():
            if not name.startswith(("FLDCRF", "LSTM")):
                continue
            t = s["test"]
            ours.append(f"{name} {t['acc']:.2f} / {t['auc']:.2f} / {t['f1']:.2f}")
        ref = res.get("references", {}).get("always crossing")
        if ref:
            ours.append(f"always crossing {ref['acc']:.2f} / {ref['auc']:.2f} / {ref['f1']:.2f}")
        rows.append((f"WACV 2021 benchmark, {SUBSET_NAMES.get(subset, subset)}, "
                     "acc / AUC / F1 (test)", paper, "; ".join(ours) or "-", link))
    return rows


def results_block(root: Path) -> list[str]:
    rows = (jaad_rows(_load(root, "reports/jaad/results.json"))
            + sim_rows(_load(root, "reports/simulated/results.json"))
            + benchmark_rows(_load(root, "reports/benchmark/results.json")))
    lines = [BEGIN, "", "| experiment | the paper | ours | report |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return lines + ["", END]


def render(readme_text: str, root: Path) -> str:
    """``readme_text`` with the block between the markers regenerated."""
    if BEGIN not in readme_text or END not in readme_text:
        raise ValueError(f"README.md has no results block (markers {BEGIN!r} ... {END!r})")
    head, rest = readme_text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + "\n".join(results_block(root)) + tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("."), help="repository root (default .)")
    ap.add_argument("--check", action="store_true",
                    help="do not write; exit 1 if README.md's block is not what it would be")
    args = ap.parse_args(argv)
    path = args.root / "README.md"
    text = path.read_text()
    new = render(text, args.root)
    if args.check:
        if new != text:
            print("README.md's results table differs from the results.json files: run "
                  "`python -m pystanfldcrf.cli.readme`", file=sys.stderr)
            return 1
        return 0
    if new != text:
        path.write_text(new)
        print(f"updated {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
