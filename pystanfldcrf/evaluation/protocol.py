"""The model-family protocol and the nested cross-validation every family runs through.

A *model family* is anything with this shape (see :class:`ModelFamily`)::

    class MyFamily:
        name = "mine"
        def settings(self, quick: bool) -> list[dict]: ...      # the hyper-parameter grid
        def fit_predict(self, setting, X_train, y_train, X_eval, seed) -> FitResult: ...

``fit_predict`` trains one model with ``setting`` on ``X_train`` (list of (T_i, D) float
arrays) and ``y_train`` (list of (T_i,) int label arrays, :mod:`.labels`), and returns the
*filtered* (causal) class probabilities for every sequence of ``X_eval`` as
``FitResult.proba[variant] = [ (T_j, K) arrays ]`` with columns ordered by
``FitResult.classes``. A family with one model per fit returns one variant (e.g.
"final"); a family with checkpoints returns one variant per checkpoint (e.g. "epoch=100"),
and the variant is part of the selected setting. Families must be picklable (plain
module-level classes) because fits run in worker processes.

Nested CV (:func:`run_nested_cv`): for each outer fold, every setting is fitted on each
inner training part and predicted on the inner validation part; the inner validation
predictions of all inner folds are pooled and scored with mt (:func:`.metrics.mt_score`);
the (setting, variant) of highest mt (ties: first in grid order) is refitted on the whole
outer training part and evaluated on the outer test part. Every outer test sequence is
predicted exactly once, by a model that never saw its video.

History (``CVData.history``, optional): frames of a sequence's track *before* its first
scored frame. An online predictor has been filtering since the track began, so every
evaluated sequence is predicted as history + sequence and the history's predictions are
dropped: the scored frames get P(y_t | x_1..t) from the track's first frame x_1, not from a
cold start at the sequence's first frame. Training never sees the history (it has no
labels in the protocol).

Single-setting mode (``n_inner=0`` with a one-setting grid): nothing to select, so no
inner fits; the setting is fitted on each outer training part and evaluated on its test
part (plain grouped, stratified k-fold CV through the same code).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .executors import FitExecutor, make_executor, run_tasks
from .folds import OuterFold, nested_folds, stratified_group_kfold
from .labels import SEQUENCE_TYPES
from .metrics import (
    MT_WINDOW,
    SELECTION_SCORES,
    ScoredSequences,
    aligned_table,
    mt_components,
)

logger = logging.getLogger(__name__)


@dataclass
class FitResult:
    """What one fit returns.

    proba: {variant_key: list of (T_j, K) filtered probabilities for X_eval}.
    train_seconds: wall time of training.
    infer_seconds_per_frame: wall time of prediction / number of frames predicted.
    classes: label of each probability column (default [NOT_CROSSING, CROSSING]).
    info: free-form JSON-able details (convergence, iterations, ...).
    """

    proba: dict[str, list[np.ndarray]]
    train_seconds: float
    infer_seconds_per_frame: float
    classes: list[int] = field(default_factory=lambda: [0, 1])
    info: dict = field(default_factory=dict)


@runtime_checkable
class ModelFamily(Protocol):
    """A family of models run through the same nested CV (see the module docstring)."""

    name: str

    def settings(self, quick: bool) -> list[dict]:
        """The grid of settings (JSON-able dicts); a reduced grid when ``quick``."""
        ...

    def fit_predict(self, setting: dict, X_train: list[np.ndarray], y_train: list[np.ndarray],
                    X_eval: list[np.ndarray], seed: int) -> FitResult:
        """Fit with ``setting`` and return filtered probabilities for ``X_eval``."""
        ...


@dataclass
class CVData:
    """Sequences for the protocol: features, training labels, types, events, videos, ids."""

    X: list[np.ndarray]
    y: list[np.ndarray]
    types: list[str]
    events: list[int]
    groups: list[str]
    ids: list[str]
    fps: float = 15.0
    #: per sequence, (H_i, D) features of its track before the first scored frame (H_i may
    #: be 0), filtered through but neither scored nor trained on; None = no history
    history: list[np.ndarray] | None = None

    def __post_init__(self) -> None:
        n = len(self.X)
        for name in ("y", "types", "events", "groups", "ids"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"CVData.{name} has length {len(getattr(self, name))}, "
                                 f"expected {n} (one per sequence)")
        for i, (x, y) in enumerate(zip(self.X, self.y, strict=True)):
            if np.asarray(x).ndim != 2 or len(x) != len(y):
                raise ValueError(f"sequence {self.ids[i]}: X has shape {np.shape(x)} but "
                                 f"y has length {len(y)}")
        if self.history is not None:
            if len(self.history) != n:
                raise ValueError(f"CVData.history has length {len(self.history)}, expected "
                                 f"{n} (one per sequence)")
            for i, (h, x) in enumerate(zip(self.history, self.X, strict=True)):
                h = np.asarray(h)
                if h.ndim != 2 or h.shape[1] != np.shape(x)[1]:
                    raise ValueError(f"sequence {self.ids[i]}: history has shape {h.shape}, "
                                     f"expected (H, {np.shape(x)[1]}) like X")
                if not np.isfinite(h).all():
                    raise ValueError(f"sequence {self.ids[i]}: history has non-finite values")

    def subset(self, idx: Sequence[int]) -> CVData:
        idx = list(idx)
        return CVData([self.X[i] for i in idx], [self.y[i] for i in idx],
                      [self.types[i] for i in idx], [self.events[i] for i in idx],
                      [self.groups[i] for i in idx], [self.ids[i] for i in idx], self.fps,
                      None if self.history is None else [self.history[i] for i in idx])

    def with_history(self, i: int) -> np.ndarray:
        """Sequence i's features as an online predictor sees them: history, then X."""
        if self.history is None or len(self.history[i]) == 0:
            return np.ascontiguousarray(self.X[i])
        return np.ascontiguousarray(np.vstack([self.history[i], self.X[i]]))

    def history_length(self, i: int) -> int:
        return 0 if self.history is None else len(self.history[i])


@dataclass
class FoldOutcome:
    """Selection and timing of one outer fold."""

    index: int
    selected_setting: dict
    selected_variant: str
    inner_mt: dict[str, dict[str, float]]   # setting key -> variant -> mt
    train_seconds: float
    infer_seconds_per_frame: float
    n_train: int
    n_test: int
    test_videos: list[str]
    info: dict = field(default_factory=dict)
    #: the selection score ("mt" or "balanced") and its inner values when it is not mt
    selection: str = "mt"
    inner_score: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass
class NestedCVResult:
    """Outer-test predictions of every sequence plus the per-fold outcomes."""

    family: str
    scored: ScoredSequences
    folds: list[FoldOutcome]
    n_fits: int
    wall_seconds: float
    #: setting key -> training seconds of every inner fit of that setting (where time goes)
    inner_train_seconds: dict[str, list[float]] = field(default_factory=dict)


def setting_key(setting: dict) -> str:
    """Canonical text of a setting (JSON with sorted keys)."""
    return json.dumps(setting, sort_keys=True)


def _run_fit(family: ModelFamily, setting: dict, X_train, y_train, X_eval, seed: int,
             skip: list[int] | None = None) -> FitResult:
    """One fit; ``skip[j]``: leading (history) frames of X_eval[j] whose predictions are
    dropped (see the module docstring)."""
    result = family.fit_predict(setting, X_train, y_train, X_eval, seed)
    if skip is not None and any(skip):
        result.proba = {v: [np.asarray(p)[k:] for p, k in zip(ps, skip, strict=True)]
                        for v, ps in result.proba.items()}
    return result


def _scored(data: CVData, classes: list[int], proba: list[np.ndarray]) -> ScoredSequences:
    return ScoredSequences(proba, classes, data.types, data.events, data.ids, data.fps)


def run_nested_cv(family: ModelFamily, data: CVData, *, n_outer: int = 5, n_inner: int = 4,
                  quick: bool = False, jobs: int = 1, seed: int = 0,
                  settings: list[dict] | None = None,
                  progress: Callable[[int], Any] | None = None,
                  plan: list[OuterFold] | None = None, selection: str = "mt",
                  executor: FitExecutor | None = None,
                  score_window: tuple[float, float] | None = None) -> NestedCVResult:
    """Run the nested CV of ``family`` on ``data`` (see the module docstring).

    Parameters
    ----------
    family : ModelFamily
        The model family (settings grid, fit and predict), e.g.
        :func:`.families.get_family` ``("fldcrf")``.
    data : CVData
        Sequences, labels, types, event frames and groups.
    n_outer, n_inner : int, default 5 and 4
        Outer and inner folds (``n_inner=0``: no inner CV, the grid must have one
        setting).
    quick : bool, default False
        The family's reduced grid.
    jobs : int, default 1
        Worker processes for independent fits (1 = run in this process).
    seed : int, default 0
        Seed of the folds and the fits.
    settings : list of dict, optional
        The grid (default ``family.settings(quick)``).
    progress : callable, optional
        Factory ``progress(total) -> tqdm-like`` with ``update(n)`` and ``close()``; the
        CLI passes tqdm.
    plan : list of OuterFold, optional
        Precomputed :func:`.folds.nested_folds` (default: from groups / types).
    selection : {"mt", "balanced"}, default "mt"
        The inner-validation score that picks the setting: the paper's mt, or
        :func:`.metrics.balanced_window_score`.
    executor : FitExecutor, optional
        Where the fits run (:mod:`.executors`, e.g. a Dask cluster); default
        :func:`.executors.make_executor` of ``jobs``. A given executor is not closed. The
        results do not depend on it (every fit has its own seed).
    score_window : (float, float), optional
        (start, end) seconds before the event over which the selection score (and the
        reported inner mt) is computed; default :data:`.metrics.MT_WINDOW` (the paper's
        JAAD window, 1.33 .. -1 s; its NTU protocol uses (2.0, -0.5)).

    Returns
    -------
    NestedCVResult
        The outer-test predictions of every sequence (``scored``), per outer fold the
        chosen setting and its inner scores (``folds``), the number of fits and the run's
        timings.

    Raises
    ------
    ValueError
        On an unknown ``selection``, an empty grid or folds that cannot be made.
    RuntimeError
        When a refit fails; a failing inner fit only disqualifies its setting (logged as
        a warning).
    """
    if selection not in SELECTION_SCORES:
        raise ValueError(f"selection {selection!r}: expected one of {list(SELECTION_SCORES)}")
    t_start = time.perf_counter()
    grid = list(settings) if settings is not None else list(family.settings(quick))
    if not grid:
        raise ValueError(f"model family {family.name!r} has an empty settings grid")
    if plan is None and n_inner == 0:
        plan = [OuterFold(o, tr, te, []) for o, (tr, te) in
                enumerate(stratified_group_kfold(data.groups, data.types, n_outer, seed))]
    elif plan is None:
        plan = nested_folds(data.groups, data.types, n_outer, n_inner, seed)
    n_fits = len(plan) * (len(plan[0].inner) * len(grid) + 1)
    bar = progress(n_fits) if progress else None
    folds = {fold.index: fold for fold in plan}
    # work queue: inner fits in fold order; a fold's refit jumps the queue as soon as its
    # inner fits are done (so refits overlap the remaining inner fits, no long tail)
    todo: deque = deque()
    for fold in plan:
        for i, (tr, va) in enumerate(fold.inner):
            for s, setting in enumerate(grid):
                fit_seed = seed * 100003 + fold.index * 101 + i * 11 + s
                todo.append((("inner", (fold.index, i, s)), setting, tr, va, fit_seed))
    remaining = {fold.index: len(fold.inner) * len(grid) for fold in plan}
    inner_results: dict[tuple[int, int, int], FitResult | None] = {}
    outer_results: dict[int, FitResult] = {}
    chosen: dict[int, tuple] = {}
    for fold in plan:
        if not fold.inner:  # single-setting mode: refit straight away, variant from it
            if len(grid) != 1:
                raise ValueError(f"without inner folds (n_inner=0) the grid of "
                                 f"{family.name!r} must hold one setting, not {len(grid)}")
            chosen[fold.index] = (0, None, {}, {})
            todo.append((("outer", fold.index), grid[0], fold.train, fold.test,
                         seed * 100003 + fold.index * 101 + 97))

    def args_of(setting, tr, ev, fit_seed):
        # C-contiguous copies: every executor then hands a fit the same memory layout
        # (pickling and Dask make C arrays of the Fortran-ordered feature-table views, and
        # the fits' floating-point results depend on the layout)
        return (family, setting, [np.ascontiguousarray(data.X[i]) for i in tr],
                [data.y[i] for i in tr], [data.with_history(i) for i in ev], fit_seed,
                [data.history_length(i) for i in ev])

    def handle(tag, get_result):
        kind, key = tag
        if kind == "inner":
            try:
                inner_results[key] = get_result()
            except Exception as exc:  # a failed inner fit disqualifies its setting
                logger.warning("inner fit %s of %s failed: %s", key, family.name, exc)
                inner_results[key] = None
            o = key[0]
            remaining[o] -= 1
            if remaining[o] == 0:
                chosen[o] = _select(folds[o], grid, inner_results, data, family.name,
                                    selection, score_window or MT_WINDOW)
                fit_seed = seed * 100003 + o * 101 + 97
                todo.appendleft((("outer", o), grid[chosen[o][0]], folds[o].train,
                                 folds[o].test, fit_seed))
        else:
            try:
                outer_results[key] = get_result()
            except Exception as exc:
                raise RuntimeError(f"refit of outer fold {key} ({family.name}) failed: {exc}"
                                   ) from exc

    def start(item):
        tag, setting, tr, ev, fit_seed = item
        return _run_fit, args_of(setting, tr, ev, fit_seed), tag

    own = executor is None
    executor = make_executor(None, jobs) if own else executor
    try:
        executor.prepare(getattr(family, "prepare", None))
        run_tasks(executor, todo, start, handle, bar)
    finally:
        if own:
            executor.close()
        if bar:
            bar.close()

    # assemble the outer-test predictions in the order of data
    proba_all: list[np.ndarray | None] = [None] * len(data.X)
    classes = None
    outcomes = []
    for fold in plan:
        s, v, mts, scores = chosen[fold.index]
        r = outer_results[fold.index]
        if v is None:  # single-setting mode: the refit's only variant
            if len(r.proba) != 1:
                raise RuntimeError(f"single-setting mode: the fit of {family.name!r} returned "
                                   f"{len(r.proba)} variants; give inner folds to select one")
            v = next(iter(r.proba))
        if classes is None:
            classes = list(r.classes)
        elif list(r.classes) != classes:
            raise RuntimeError(f"outer fold {fold.index}: classes {r.classes} differ from "
                               f"{classes}")
        for i, p in zip(fold.test, r.proba[v], strict=True):
            proba_all[i] = np.asarray(p)
        outcomes.append(FoldOutcome(
            fold.index, grid[s], v, mts, float(r.train_seconds),
            float(r.infer_seconds_per_frame), len(fold.train), len(fold.test),
            sorted({data.groups[i] for i in fold.test}), dict(r.info), selection,
            scores if selection != "mt" else {}))
    missing = [data.ids[i] for i, p in enumerate(proba_all) if p is None]
    if missing:
        raise RuntimeError(f"sequences never in an outer test fold: {missing[:5]}")
    scored = _scored(data, classes, proba_all)
    inner_seconds: dict[str, list[float]] = {setting_key(g): [] for g in grid}
    for (_, _, s), r in sorted(inner_results.items()):
        if r is not None:
            inner_seconds[setting_key(grid[s])].append(float(r.train_seconds))
    return NestedCVResult(family.name, scored, outcomes, n_fits,
                          time.perf_counter() - t_start, inner_seconds)


def _select(fold: OuterFold, grid: list[dict], inner_results: dict, data: CVData,
            family_name: str, selection: str = "mt",
            window: tuple[float, float] = MT_WINDOW
            ) -> tuple[int, str, dict[str, dict[str, float]], dict[str, dict[str, float]]]:
    """(setting index, variant, mt table, selection-score table) of the highest pooled
    inner-validation selection score (mt unless ``selection`` says otherwise) over the
    frames of ``window`` (seconds before the event)."""
    score_of = SELECTION_SCORES[selection]
    mts: dict[str, dict[str, float]] = {}
    scores: dict[str, dict[str, float]] = {}
    best = None
    va_all = np.concatenate([va for _, va in fold.inner])
    for s, setting in enumerate(grid):
        results = [inner_results[(fold.index, i, s)] for i in range(len(fold.inner))]
        k = setting_key(setting)
        mts[k], scores[k] = {}, {}
        if any(r is None for r in results):
            continue
        for v in results[0].proba:
            proba = [p for r in results for p in r.proba[v]]
            table = aligned_table(_scored(data.subset(va_all), results[0].classes, proba))
            mts[k][v] = float(mt_components(table, window)["mt"])
            score = mts[k][v] if selection == "mt" else float(score_of(table, window))
            scores[k][v] = score
            if np.isfinite(score) and (best is None or score > best[0]):
                best = (score, s, v)
    if best is None:
        raise RuntimeError(f"outer fold {fold.index}: every setting of {family_name!r} "
                           f"failed or had no frames in the {selection} window")
    logger.info("outer fold %d: selected %s / %s (%s=%.4f)", fold.index,
                setting_key(grid[best[1]]), best[2], selection, best[0])
    return best[1], best[2], mts, scores


def default_jobs() -> int:
    """A sensible --jobs default: the number of CPUs available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


__all__ = ["CVData", "FitResult", "FoldOutcome", "ModelFamily", "NestedCVResult",
           "SEQUENCE_TYPES", "default_jobs", "run_nested_cv", "setting_key"]
