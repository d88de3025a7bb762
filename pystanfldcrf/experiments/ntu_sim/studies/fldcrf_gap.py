# ruff: noqa: E501  (the plan's markdown tables)
"""Why does FLDCRF trail the LSTM on the simulated NTU set, and which FLDCRF closes the gap?

Run (each part once, in this order; the page and its JSON are rewritten after each):

    python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap --part plan
    python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap --part diagnosis --jobs 2
    python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap --part round --jobs 2

writing reports/simulated/studies/fldcrf_gap.md and fldcrf_gap.json. The scenes are those
of ``pystanfldcrf demo --full`` (35 crossing + 35 stopping, seed 0, online features).
Nothing here reads an outer test part: the diagnosis uses the protocol's inner folds only
(every sequence is predicted by fits that never saw it, inside the outer training parts);
the round's choice reads the inner-validation mt only. :data:`PLAN` is the text of the
plan, written into the page before either part ran.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import (
    NOT_CROSSING,
    CVData,
    aligned_table,
    curves,
    lead_time,
    nested_folds,
)
from pystanfldcrf.evaluation.labels import training_labels
from pystanfldcrf.evaluation.metrics import ScoredSequences, mt_components, window_accuracy
from pystanfldcrf.features import feature_columns

from ..experiment import NTU_MT_WINDOW, ROUND_SYSTEMS, ExperimentConfig, family_of
from ..kerb import interaction_basis
from ..leads import NEVER_PREDICTED_S, stopping_lead_times
from ..scenes import SceneRecord, scene_seeds, simulate_records

logger = logging.getLogger(__name__)

FPS = 15.0
PAGE = Path("reports/simulated/studies/fldcrf_gap.md")
#: FLDCRF settings of the diagnosis (layers / states per label; index in the paper's grid,
#: which gives the protocol's fit seed, so the full protocol's fit cache holds these fits)
FLDCRF_SETTINGS = (({"n_layers": 1, "n_states": 2}, 1), ({"n_layers": 1, "n_states": 5}, 4))
#: the LSTM setting of the diagnosis (the full protocol's largest, index 2 of its grid);
#: its checkpoints (every 10 epochs) are the variants
LSTM_SETTINGS = (({"hidden_size": 20, "epochs": 200, "eval_every": 10}, 2),)
#: the diagnosis' runs: name -> (model, inputs, labels)
DIAGNOSIS_RUNS: dict[str, tuple[str, str, str]] = {
    "FLDCRF, paper inputs (msv)": ("fldcrf", "msv", "pred_ahead"),
    "LSTM, paper inputs (msv)": ("lstm", "msv", "pred_ahead"),
    "FLDCRF, oracle inputs": ("fldcrf", "oracle", "pred_ahead"),
    "LSTM, oracle inputs": ("lstm", "oracle", "pred_ahead"),
    "FLDCRF, oracle inputs + margin x time-to-kerb cells": ("fldcrf", "oracle+int",
                                                            "pred_ahead"),
    "FLDCRF, paper inputs, labels flipped at the decision": ("fldcrf", "msv", "decision"),
}

PLAN = """\
## Plan (written and committed before any part ran)

**Diagnosis** (inner cross-validation only). The protocol's nested folds (5 outer x 4
inner, seed 0); every inner training part is fitted and its inner validation part
predicted online (filtered). Per run and outer fold the inner-validation predictions are
pooled; the run's figures are the mean over the 5 outer folds of mt over [2, -0.5] s and,
over all pooled inner-validation predictions, the mean stopping lead (s before the
stopping instant from which the prediction stays not-crossing; never = -1.5 s), the 70 %
stopping-accuracy time and the 2-0 s accuracies. FLDCRF: settings 1/2 and 1/5 (transition
prior variance 0.1, as the full protocol); LSTM: 20 units, 200 epochs, a checkpoint every
10 epochs; per run the setting (FLDCRF) or checkpoint (LSTM) with the highest mean inner
mt is reported. Runs:

| run | model | inputs | training labels |
|---|---|---|---|
| gap | FLDCRF, LSTM | mtn+spa+veh (the paper's, perceived) | not-crossing from 30 frames (2 s) before the stopping instant (the protocol's) |
| oracle ceiling | FLDCRF, LSTM | mtn+spa + the simulator's *true* approaching vehicles (distance, speed per side), the pedestrian's true time to the kerb, the true smallest safety margin of the behaviour rule were the pedestrian to decide at that frame | the protocol's |
| structure at the ceiling | FLDCRF | the oracle inputs + one-hot cells of (true margin bin x true time-to-kerb bin), 5 x 4 | the protocol's |
| label timing | FLDCRF | mtn+spa+veh | each stopping sequence not-crossing from its pedestrian's decision frame (simulator truth) |
| class balance | FLDCRF, LSTM (every run above) | - | - ; decision rule instead of argmax: P(class) divided by the class's share of the inner training part's frames (the prior correction to balanced classes) |

**Shares.** The gap is the LSTM's minus FLDCRF's inner mean stopping lead on the paper's
inputs; each cause's share is the part of the gap its intervention closes on FLDCRF
(FLDCRF's lead with the intervention minus without, over the gap): perception (oracle
inputs), interaction structure (cells, at the oracle), label timing, class balance; and
what remains between LSTM and FLDCRF at the oracle (the model's own share).

**Round** (one round; its variant list and rule are fixed here before the diagnosis ran
and are not changed by it). Every variant is an FLDCRF system of the full NTU protocol
(nested 5 x 4 CV over the paper's grid 1/1..1/6, 2/1..2/3 selected by mt over [2, -0.5]
s, transition prior 0.1), from the same perception as FLDCRF-mtn+spa+vta (online, no
later frame; formulas in docs/simulated-features.md), all beyond the paper:

| variant | inputs |
|---|---|
| FLDCRF-mtn+spa+vta | (the committed beyond-the-paper row, for reference) |
| FLDCRF-mtn+spa+vta+krb | + the pedestrian's distance, speed and time to the kerb (calibrated camera + road mask) |
| FLDCRF-mtn+spa+vta+krb+mrg | + perceived margins (each side's approaching vehicles' time to arrival minus the pedestrian's time to reach and clear their lane) |
| FLDCRF-mtn+spa+vta+krb+mrg+int | + one-hot cells of (perceived margin bin x time-to-kerb bin), 5 x 4 |
| FLDCRF-BAL-mtn+spa+vta+krb+mrg+int | the same fits, decided with balanced class priors (P(class) over the class's share of the training frames) |
| FLDCRF-PL-mtn+spa+vta+krb+mrg+int | the interaction variant: 2 layers (grid 2/1, 2/2, 2/3), layer 1 reads the pedestrian (mtn, spa, krb), layer 2 the traffic (vta, mrg, int) |

**Selection rule** (the paper's): the variant with the highest mean over the 5 outer folds
of the inner-validation mt of its selected setting (the full protocol's "mean best inner
mt") is the chosen design; ties (to 1e-4) go to the earlier row. Nothing else enters the
choice; the outer-test rows of every variant are reported after it, as computed. The
LSTM then runs on the chosen inputs (LSTM-<chosen feature set>, the protocol's LSTM grid)
beside LSTM-mtn+spa+veh, and the demo's fixed setting becomes the chosen design. The
FLDCRF-mtn+spa row stays the reference of the vehicle-context gain; FLDCRF-mtn+spa+veh
stays the faithful row. The simulator's behaviour rules are not changed.

**Goal** (stated before; reported as measured): the chosen FLDCRF's mean stopping lead
>= the LSTM's on the same inputs; its gain over FLDCRF-mtn+spa >= 0.3 s with the 95 %
interval above 0; 70 % stopping accuracy from >= 0.9 s before the stopping instant.
"""


# ----------------------------------------------------------------------------- data

def labels_of(r: SceneRecord, how: str, pred_ahead: int = 30) -> np.ndarray:
    """Training labels: the protocol's (``pred_ahead``) or flipped at the decision."""
    ahead = pred_ahead
    if how == "decision" and r.kind == "stopping" and r.decision_frame is not None:
        ahead = max(0, r.event_frame - max(0, r.decision_frame))
    return training_labels(r.kind, r.n_frames, r.event_frame, ahead)


def inputs_of(r: SceneRecord, inputs: str) -> np.ndarray:
    """(T, D) model inputs of a diagnosis run (the oracle columns from the truth)."""
    if inputs == "msv":
        return r.table[feature_columns("mtn+spa+veh", r.table.columns)].to_numpy(float)
    base = r.table[feature_columns("mtn+spa", r.table.columns)].to_numpy(float)
    truth = np.column_stack([r.true_approaching, r.true_kerb_margin])
    parts = [base, truth]
    if inputs == "oracle+int":
        parts.append(interaction_basis(r.true_kerb_margin[:, 1], r.true_kerb_margin[:, 0]))
    elif inputs != "oracle":
        raise ValueError(f"unknown inputs {inputs!r}")
    return np.ascontiguousarray(np.column_stack(parts))


def diagnosis_data(records: list[SceneRecord], inputs: str, labels: str) -> CVData:
    return CVData([inputs_of(r, inputs) for r in records],
                  [labels_of(r, labels) for r in records], [r.kind for r in records],
                  [r.event_frame for r in records], [r.sid for r in records],
                  [r.sid for r in records], fps=FPS)


# ----------------------------------------------------------------------------- fits

def _family(model: str):
    from pystanfldcrf.toolchain import cache_dir

    from ..fitcache import CachedFamily

    return CachedFamily(family_of(model, ExperimentConfig.full()), cache_dir() / "fits")


def _fit(task):
    model, setting, X_tr, y_tr, X_va, seed = task
    for name in ("pystanfldcrf", "cmdstanpy"):
        logging.getLogger(name).setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _family(model).fit_predict(setting, X_tr, y_tr, X_va, seed)
    return r.proba, r.classes, r.train_seconds


def _balanced(proba: np.ndarray, classes: list[int], y_train: list[np.ndarray]
              ) -> np.ndarray:
    """P(class) / share of the class among the training frames, renormalised."""
    y = np.concatenate(y_train)
    share = np.array([max(np.mean(y == c), 1e-9) for c in classes])
    q = np.asarray(proba, float) / share
    return q / q.sum(axis=1, keepdims=True)


def summarise(tables: list[pd.DataFrame]) -> dict:
    """The figures of one run from its per-outer-fold pooled inner-validation tables."""
    mts = [float(mt_components(t, NTU_MT_WINDOW)["mt"]) for t in tables]
    both = pd.concat([t.assign(seq=f"{i}:" + t["seq"].astype(str))
                      for i, t in enumerate(tables)], ignore_index=True)
    lead = stopping_lead_times(both)
    stop_curve = curves(both, ("stopping",)).get("stopping")
    return {"mt": float(np.mean(mts)), "mt_per_fold": mts,
            "lead_s": float(lead.fillna(NEVER_PREDICTED_S).mean()),
            "never_predicted": int(lead.isna().sum()), "n_stopping": int(lead.size),
            "acc70_from_s": lead_time(stop_curve, 70.0) if stop_curve else None,
            "stopping_2_0": window_accuracy(both, ("stopping",), "2-0"),
            "crossing_2_0": window_accuracy(both, ("crossing",), "2-0")}


def inner_run(records: list[SceneRecord], model: str, inputs: str, labels: str, jobs: int,
              seed: int = 0) -> dict:
    """Every inner fit of one diagnosis run; the figures of its best setting / variant."""
    data = diagnosis_data(records, inputs, labels)
    plan = nested_folds(data.groups, data.types, 5, 4, seed)
    settings = FLDCRF_SETTINGS if model == "fldcrf" else LSTM_SETTINGS
    tasks, keys = [], []
    for setting, s in settings:
        for fold in plan:
            for i, (tr, va) in enumerate(fold.inner):
                tasks.append((model, setting, [np.ascontiguousarray(data.X[k]) for k in tr],
                              [data.y[k] for k in tr], [data.with_history(k) for k in va],
                              seed * 100003 + fold.index * 101 + i * 11 + s))
                keys.append((s, fold.index, i))
    t0 = time.perf_counter()
    if jobs > 1:
        with ProcessPoolExecutor(jobs) as ex:
            results = list(ex.map(_fit, tasks))
    else:
        results = [_fit(t) for t in tasks]
    wall = time.perf_counter() - t0
    by_key = dict(zip(keys, results, strict=True))
    y_train = {(s, f, i): t[3] for (s, f, i), t in zip(keys, tasks, strict=True)}
    candidates = {}
    for setting, s in settings:
        for variant in by_key[(s, 0, 0)][0]:
            for balance in (False, True):
                tables = []
                for fold in plan:
                    va_all = np.concatenate([va for _, va in fold.inner])
                    proba = []
                    for i in range(len(fold.inner)):
                        ps, classes, _ = by_key[(s, fold.index, i)]
                        proba += [_balanced(p, classes, y_train[(s, fold.index, i)])
                                  if balance else p for p in ps[variant]]
                    sub = data.subset(va_all)
                    tables.append(aligned_table(ScoredSequences(
                        proba, classes, sub.types, sub.events, sub.ids, FPS)))
                key = (json.dumps(setting, sort_keys=True), variant, balance)
                candidates[key] = summarise(tables)
    best = {}
    for balance in (False, True):
        k = max((k for k in candidates if k[2] == balance),
                key=lambda k: candidates[k]["mt"])
        best["balanced" if balance else "argmax"] = dict(
            candidates[k], setting=k[0], variant=k[1])
    return {"model": model, "inputs": inputs, "labels": labels, "wall_seconds": wall,
            "fit_seconds_mean": float(np.mean([r[2] for r in results])), **best}


def not_crossing_share(records: list[SceneRecord]) -> float:
    y = np.concatenate([labels_of(r, "pred_ahead") for r in records])
    return float(np.mean(y == NOT_CROSSING))


def diagnosis(records: list[SceneRecord], jobs: int, log) -> dict:
    runs = {}
    for name, (model, inputs, labels) in DIAGNOSIS_RUNS.items():
        runs[name] = inner_run(records, model, inputs, labels, jobs)
        b = runs[name]["argmax"]
        log(f"{name}: mt {b['mt']:.4f}, lead {b['lead_s']:.2f} s, 70 % from "
            f"{b['acc70_from_s']} s ({runs[name]['wall_seconds']:.0f} s)")
    decision_ahead = [r.event_frame - r.decision_frame for r in records
                      if r.kind == "stopping" and r.decision_frame is not None]
    return {"runs": runs, "shares": shares(runs),
            "not_crossing_frame_share": not_crossing_share(records),
            "decision_frames_before_stop": {"median": float(np.median(decision_ahead)),
                                            "p10": float(np.percentile(decision_ahead, 10)),
                                            "p90": float(np.percentile(decision_ahead, 90))}}


def shares(runs: dict, key: str = "lead_s") -> dict:
    """Gains of each intervention in ``key`` (the inner mean stopping lead, or "mt") and
    their share of the FLDCRF-LSTM gap in it."""
    lead = {k: v["argmax"][key] for k, v in runs.items()}
    f, lstm = lead["FLDCRF, paper inputs (msv)"], lead["LSTM, paper inputs (msv)"]
    gap = lstm - f
    f_or = lead["FLDCRF, oracle inputs"]
    rows = {
        "perception (oracle inputs, FLDCRF)": f_or - f,
        "perception (oracle inputs, LSTM)": lead["LSTM, oracle inputs"] - lstm,
        "interaction cells at the oracle (FLDCRF)":
            lead["FLDCRF, oracle inputs + margin x time-to-kerb cells"] - f_or,
        "label timing (decision labels, FLDCRF)":
            lead["FLDCRF, paper inputs, labels flipped at the decision"] - f,
        "class balance (prior correction, FLDCRF)":
            runs["FLDCRF, paper inputs (msv)"]["balanced"][key] - f,
        "class balance (prior correction, LSTM)":
            runs["LSTM, paper inputs (msv)"]["balanced"][key] - lstm,
        "LSTM minus FLDCRF at the oracle (the model's own)":
            lead["LSTM, oracle inputs"] - f_or,
    }
    return {"gap_s": gap, "gain_s": rows,
            "share_of_gap": {k: (v / gap if abs(gap) > 1e-9 else None)
                             for k, v in rows.items()}}


# ----------------------------------------------------------------------------- page

def _f(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def diagnosis_md(d: dict) -> list[str]:
    out = ["## Diagnosis (inner cross-validation)", "",
           f"Training frames labelled not-crossing: {100 * d['not_crossing_frame_share']:.1f} % "
           "(the protocol's labels). The simulated pedestrians decide a median "
           f"{d['decision_frames_before_stop']['median']:.0f} frames (10-90 %: "
           f"{d['decision_frames_before_stop']['p10']:.0f}-"
           f"{d['decision_frames_before_stop']['p90']:.0f}) before the stopping instant.", "",
           "| run | inner mt | mean stopping lead (s) | 70 % stopping accuracy from (s) | "
           "stopping / crossing acc. 2-0 s (%) | best setting, variant | same, balanced: "
           "lead (s) / mt / 70 % from (s) / stopping / crossing 2-0 (%) |",
           "|---|---|---|---|---|---|---|"]
    for name, r in d["runs"].items():
        a, b = r["argmax"], r["balanced"]
        out.append(f"| {name} | {a['mt']:.4f} | {a['lead_s']:.2f} | {_f(a['acc70_from_s'])} | "
                   f"{a['stopping_2_0']:.1f} / {a['crossing_2_0']:.1f} | {a['setting']} "
                   f"{a['variant']} | {b['lead_s']:.2f} / {b['mt']:.4f} / "
                   f"{_f(b['acc70_from_s'])} / {b['stopping_2_0']:.1f} / "
                   f"{b['crossing_2_0']:.1f} |")
    s, m = d["shares"], shares(d["runs"], "mt")
    out += ["", f"**Shares of the gap.** LSTM minus FLDCRF on the paper's inputs, inner "
            f"validation: mean stopping lead {s['gap_s']:+.2f} s, mt {m['gap_s']:+.4f}. Each "
            "intervention's gain on FLDCRF (on the LSTM where named) and its share of that "
            "gap (a negative gap makes the lead shares meaningless: then read the mt "
            "column).", "",
            "| cause (intervention) | lead gain (s) | share of the lead gap | mt gain | share "
            "of the mt gap |", "|---|---|---|---|---|"]
    for k, v in s["gain_s"].items():
        sh, shm = s["share_of_gap"][k], m["share_of_gap"][k]
        out.append(f"| {k} | {v:+.2f} | {_f(None if sh is None else 100 * sh, '{:.0f} %')} | "
                   f"{m['gain_s'][k]:+.4f} | "
                   f"{_f(None if shm is None else 100 * shm, '{:.0f} %')} |")
    r = {k: v["argmax"] for k, v in d["runs"].items()}
    f, lf = r["FLDCRF, paper inputs (msv)"], r["LSTM, paper inputs (msv)"]
    fo, lo = r["FLDCRF, oracle inputs"], r["LSTM, oracle inputs"]
    out += ["", "**What it finds.** "
            f"(1) Perception: with the oracle inputs FLDCRF's inner mt goes from {f['mt']:.3f} "
            f"to {fo['mt']:.3f} and its mean stopping lead from {f['lead_s']:.2f} to "
            f"{fo['lead_s']:.2f} s (70 % stopping accuracy from {_f(f['acc70_from_s'])} to "
            f"{_f(fo['acc70_from_s'])} s); the LSTM's mt from {lf['mt']:.3f} to "
            f"{lo['mt']:.3f}, lead {lf['lead_s']:.2f} to {lo['lead_s']:.2f} s. "
            f"(2) The model at the ceiling: LSTM minus FLDCRF {lo['lead_s'] - fo['lead_s']:+.2f}"
            f" s lead, {lo['mt'] - fo['mt']:+.4f} mt. "
            f"(3) Label timing: {s['gain_s']['label timing (decision labels, FLDCRF)']:+.2f} s"
            f" lead. (4) Class balance (FLDCRF): "
            f"{s['gain_s']['class balance (prior correction, FLDCRF)']:+.2f} s lead, "
            f"{m['gain_s']['class balance (prior correction, FLDCRF)']:+.4f} mt.", ""]
    return out


def round_md(r: dict) -> list[str]:
    out = ["## Round (full NTU protocol; choice by the inner mt only)", "",
           "| variant | mean best inner mt | selected settings | outer: mean stopping lead (s) "
           "| outer: 70 % from (s) | outer: stopping / crossing 2-0 s (%) |",
           "|---|---|---|---|---|---|"]
    for name, v in r["variants"].items():
        out.append(f"| {name} | {v['inner_mt']:.4f} | {v['selected']} | "
                   f"{_f(v['outer_lead_s'])} | {_f(v['outer_acc70_from_s'])} | "
                   f"{v['outer_stopping_2_0']:.1f} / {v['outer_crossing_2_0']:.1f} |")
    out += ["", f"**Chosen by the rule:** {r['chosen']} (highest mean best inner mt). The "
            "outer-test columns were computed in the same run and did not enter the choice. "
            "Added after the plan, reported only (not a candidate): FLDCRF-mtn+spa+krb, the "
            "kerb variants without any vehicle input, so that the full protocol's report can "
            "split their gain over FLDCRF-mtn+spa into the kerb's part and the vehicles'. The "
            "full-protocol rows of every system beside the LSTM's and the paper's: "
            "[reports/simulated](../README.md).", ""]
    return out


def write_page(state: dict, path: Path = PAGE) -> None:
    parts = ["# Simulated NTU: what keeps FLDCRF behind the LSTM, and one round of FLDCRF "
             "variants", "",
             "Study page of `reports/simulated` (issue 30). Commands (each part once): "
             "`python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap --part diagnosis --jobs 2`, "
             "then `--part round --jobs 2`; every number below is in `fldcrf_gap.json` "
             "beside this page.", ""]
    for part in ("diagnosis", "round"):
        if part in state:
            info = state[part]["run"]
            parts.append(f"- {part}: `{info['command']}`, {info['wall_seconds'] / 60:.1f} min "
                         f"on {info['machine']} ({info['date_utc']} UTC)")
    parts.append("")
    if "diagnosis" in state:
        parts += diagnosis_md(state["diagnosis"])
    if "round" in state:
        parts += round_md(state["round"])
    parts.append(PLAN)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, "\n".join(parts))


# ----------------------------------------------------------------------------- round

ROUND_VARIANTS = ROUND_SYSTEMS


def run_round(records: list[SceneRecord], jobs: int, log) -> dict:
    from pystanfldcrf.evaluation import system_name

    from ..analysis import selection_summary
    from ..experiment import run_system
    from ..report import _setting_text

    cfg = ExperimentConfig.full(0, jobs)
    out = {}
    for model, fs in ROUND_VARIANTS:
        name = system_name(model, fs)
        run = run_system(records, model, fs, cfg, "reports/simulated", resume=True,
                         command="python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap "
                                 f"--part round --jobs {jobs}")
        sel = selection_summary(run.entry)
        table = aligned_table(run.scored)
        lead = stopping_lead_times(table)
        c = curves(table, ("stopping",)).get("stopping")
        out[name] = {"inner_mt": sel["mean_best_inner_mt"], "model": model,
                     "feature_set": fs, "selected_counts": sel["counts"],
                     "selected": "; ".join(f"{_setting_text(k)} x{v}"
                                           for k, v in sel["counts"].items()),
                     "outer_lead_s": float(lead.fillna(NEVER_PREDICTED_S).mean()),
                     "outer_acc70_from_s": lead_time(c, 70.0) if c else None,
                     "outer_stopping_2_0": run.entry["windows"]["stopping"]["2-0"],
                     "outer_crossing_2_0": run.entry["windows"]["crossing"]["2-0"],
                     "reused": run.reused}
        log(f"{name}: inner mt {out[name]['inner_mt']:.4f}")
    names = list(out)
    chosen = names[0]
    for n in names[1:]:
        if out[n]["inner_mt"] > out[chosen]["inner_mt"] + 1e-4:
            chosen = n
    return {"variants": out, "chosen": chosen}


# ----------------------------------------------------------------------------- main

def main(argv=None) -> int:
    from pystanfldcrf.machine import machine_description
    from pystanfldcrf.simulator import SimulationConfig

    ap = argparse.ArgumentParser(prog="python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("plan", "diagnosis", "round"), required=True)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(PAGE))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    page = Path(args.out)
    store = page.with_suffix(".json")
    state = json.loads(store.read_text()) if store.exists() else {}
    if args.part == "plan":
        write_page(state, page)
        return 0
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    cfg = ExperimentConfig.full(0, args.jobs)
    records = simulate_records(scene_seeds(cfg.n_crossing, cfg.n_stopping, cfg.seed),
                               SimulationConfig(), args.jobs, None, cfg.features)
    log(f"{len(records)} scenes simulated")
    result = (diagnosis(records, args.jobs, log) if args.part == "diagnosis"
              else run_round(records, args.jobs, log))
    result["run"] = {"command": "python -m pystanfldcrf.experiments.ntu_sim.studies.fldcrf_gap "
                                f"--part {args.part} --jobs {args.jobs}",
                     "wall_seconds": time.perf_counter() - t0,
                     "machine": machine_description(),
                     "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
                     "load_average": list(os.getloadavg())}
    state[args.part] = result
    atomic.write_text(store, json.dumps(state, indent=1, default=float))
    write_page(state, page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
