"""The JAAD crossing benchmark end to end: samples, inputs, fits, selection, metrics.

For each subset (beh, all) and each system (model family x input set) every setting of
the family's grid is fitted once on the *train* split (with the benchmark's class
weights) and predicts the *val* and *test* samples. The setting of highest val ROC AUC
(ties, or a val split with one class: val accuracy, then grid order) is the system's;
its test predictions are scored with the benchmark's metrics (:mod:`.metrics`). Nothing
is chosen on test. The benchmark itself trains on train and tests on test (its val split
is unused by default), so the reported model is trained on exactly the benchmark's
training data.

All fits of a run are independent and go through one executor
(:mod:`..evaluation.executors`: inline, local processes or Dask); each fit has its own
seed, so the results do not depend on where they ran.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pystanfldcrf.evaluation.executors import FitExecutor, InlineExecutor, run_tasks
from pystanfldcrf.experiments.jaad.loader import load_jaad

from .inputs import INPUT_SETS, our_features, select_inputs
from .metrics import benchmark_metrics, roc_auc
from .models import get_model
from .samples import SPLITS, BenchmarkSamples, build_samples, class_weights

logger = logging.getLogger(__name__)

#: the default systems: FLDCRF on the benchmark's inputs and on our richest feature set
#: (each FLDCRF fit on JAAD_all takes minutes), the cheap references on all three
BENCHMARK_SYSTEMS = {"fldcrf": ("box+speed", "mtn+veh"),
                   "logreg": ("box+speed", "mtn", "mtn+veh"),
                   "lstm": ("box+speed", "mtn+veh")}
#: --quick: this many videos of each split (in sorted order) and the reduced grids
QUICK_VIDEOS = 12


@dataclass
class SubsetData:
    """Samples of the three splits of one subset and our features of each."""

    subset: str
    samples: dict[str, BenchmarkSamples]
    ours: dict[str, np.ndarray | None] = field(default_factory=dict)
    cols: list[str] = field(default_factory=list)


def _run_fit(family, setting, X_train, y_train, w_train, X_evals, seed):
    return family.fit_predict(setting, X_train, y_train, w_train, X_evals, seed)


def prepare_subset(ann, subset: str, *, quick: bool, need_ours: bool,
                   executor: FitExecutor | None = None, cache_dir=None,
                   progress: Callable[[int], Any] | None = None) -> SubsetData:
    """Samples of every split (the first QUICK_VIDEOS videos of each when ``quick``)."""
    if quick:
        ann = _first_videos(ann, QUICK_VIDEOS)
    data = SubsetData(subset, {s: build_samples(ann, s, subset) for s in SPLITS})
    for split, smp in data.samples.items():
        if len(smp) == 0:
            raise ValueError(f"JAAD {subset}/{split}: no sample (no track of "
                             f"{smp.counts['tracks_dropped_short']} long enough)")
        if need_ours:
            bar = (lambda n, _s=split: progress(n, f"features {subset}/{_s}")) \
                if progress else None
            data.ours[split], data.cols = our_features(ann, smp, executor, cache_dir, bar)
        else:
            data.ours[split] = None
    return data


def _first_videos(ann, k: int):
    from dataclasses import replace

    splits = {name: dict(parts) for name, parts in ann.splits.items()}
    from .samples import SPLIT_SET
    splits[SPLIT_SET] = {s: sorted(v)[:k] for s, v in ann.splits[SPLIT_SET].items()}
    return replace(ann, splits=splits)


def run_benchmark(data_root=None, *, subsets=("beh", "all"), systems=None,
                  quick: bool = False, seed: int = 0, executor: FitExecutor | None = None,
                  cache_dir=None, progress: Callable[..., Any] | None = None,
                  grids: dict[str, list[dict]] | None = None) -> dict:
    """Run the benchmark; returns the results document (see :mod:`.report`).
    ``grids``: {model: settings} replacing a family's grid."""
    systems = systems or BENCHMARK_SYSTEMS
    for model, sets in systems.items():
        get_model(model)
        for s in sets:
            if s not in INPUT_SETS:
                raise ValueError(f"input set {s!r}: expected one of {INPUT_SETS}")
    t_start = time.perf_counter()
    ann = load_jaad(data_root, cache_dir=cache_dir)
    ex = executor or InlineExecutor()
    need_ours = any(s != "box+speed" for sets in systems.values() for s in sets)
    doc: dict = {"subsets": {}, "quick": quick, "seed": seed, "data": str(ann.root)}
    for subset in subsets:
        data = prepare_subset(ann, subset, quick=quick, need_ours=need_ours, executor=ex,
                              cache_dir=cache_dir, progress=progress)
        doc["subsets"][subset] = _run_subset(data, systems, quick, seed, ex, progress,
                                             grids or {})
    doc["wall_seconds"] = time.perf_counter() - t_start
    return doc


def _run_subset(data: SubsetData, systems, quick, seed, ex: FitExecutor, progress,
                grids: dict) -> dict:
    tr, va, te = (data.samples[s] for s in SPLITS)
    weights = class_weights(tr.label)
    w_train = np.array([weights[int(v)] for v in tr.label])
    tasks, dims = [], {}
    for model, sets in systems.items():
        family = get_model(model)
        for input_set in sets:
            X = {s: select_inputs(input_set, data.samples[s], data.ours[s], data.cols)
                 for s in SPLITS}
            dims[(model, input_set)] = list(np.shape(X["train"][0]))
            for k, setting in enumerate(grids.get(model) or family.settings(quick)):
                fit_seed = seed * 100003 + k * 11 + len(tasks)
                tasks.append(((model, input_set, k), family, setting,
                              (X["train"], tr.label, w_train, [X["val"], X["test"]],
                               fit_seed)))
    prepared = set()
    for _, family, _, _ in tasks:
        if family.name not in prepared:
            ex.prepare(getattr(family, "prepare", None))
            prepared.add(family.name)
    results: dict = {}

    def start(task):
        key, family, setting, args = task
        return _run_fit, (family, setting, *args), (key, setting)

    def finish(tag, result):
        key, setting = tag
        try:
            results[key] = (setting, result())
        except Exception as exc:   # a failed setting is not selected
            logger.warning("fit %s %s failed: %s", key, setting, exc)
            results[key] = (setting, None)

    run_tasks(ex, deque(tasks), start, finish,
              progress(len(tasks), f"fits {data.subset}") if progress else None)
    out = {"counts": {s: data.samples[s].counts for s in SPLITS},
           "class_weights": {str(k): v for k, v in weights.items()},
           "systems": {}, "references": _references(tr, te)}
    for model, sets in systems.items():
        for input_set in sets:
            keys = sorted(k for k in results if k[:2] == (model, input_set))
            table, best = [], None
            for key in keys:
                setting, fit = results[key]
                row = {"setting": setting, "failed": fit is None}
                if fit is not None:
                    row["val_roc_auc"] = roc_auc(va.label, fit.proba[0])
                    row["val"] = benchmark_metrics(va.label, fit.proba[0])
                    row["train_seconds"] = fit.train_seconds
                    row["info"] = fit.info
                    # val ROC AUC; undefined (one class in val) ranks by val accuracy
                    auc = row["val_roc_auc"]
                    score = (auc if np.isfinite(auc) else -1.0, row["val"]["acc"])
                    if best is None or score > best[0]:
                        best = (score, key)
                table.append(row)
            name = f"{model.upper()}-{input_set}"
            if best is None:
                out["systems"][name] = {"failed": True, "settings": table}
                continue
            setting, fit = results[best[1]]
            out["systems"][name] = {
                "model": model, "inputs": input_set, "selected": setting,
                "test": benchmark_metrics(te.label, fit.proba[1]),
                "train_seconds": fit.train_seconds, "settings": table,
                "frames_x_features": dims[(model, input_set)],
            }
    return out


def _references(tr: BenchmarkSamples, te: BenchmarkSamples) -> dict:
    """Constant predictors on the test samples (a train-prior constant thresholds to
    one of them)."""
    return {"always crossing": benchmark_metrics(te.label, np.ones(len(te))),
            "never crossing": benchmark_metrics(te.label, np.zeros(len(te)))}


__all__ = ["BENCHMARK_SYSTEMS", "run_benchmark"]
