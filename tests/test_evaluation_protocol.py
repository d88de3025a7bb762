"""Nested CV through the model-family protocol, with a small real model family."""

import json
import time

import numpy as np
import pytest

from pystanfldcrf.evaluation import (
    FAMILIES,
    CVData,
    FitResult,
    ModelFamily,
    get_family,
    run_nested_cv,
    system_entry,
    write_results,
)
from pystanfldcrf.evaluation.families import FLDCRFFamily


class CentroidFamily:
    """Per-frame nearest-centroid classifier on feature 0; setting "sign" flips it, so a
    wrong setting predicts the opposite class and must lose the mt selection. Two
    variants: "plain" and "blurred" (probabilities pulled towards 0.5)."""

    name = "centroid"

    def settings(self, quick):
        return [{"sign": -1}, {"sign": 1}] if quick else [{"sign": -1}, {"sign": 1}, {"sign": 0}]

    def fit_predict(self, setting, X_train, y_train, X_eval, seed):
        t0 = time.perf_counter()
        x = np.concatenate([a[:, 0] for a in X_train])
        y = np.concatenate(y_train)
        mid = 0.5 * (x[y == 0].mean() + x[y == 1].mean())
        t1 = time.perf_counter()
        plain, blurred = [], []
        for a in X_eval:
            p1 = 1 / (1 + np.exp(-4 * setting["sign"] * (a[:, 0] - mid)))
            plain.append(np.column_stack([1 - p1, p1]))
            q1 = 0.5 + 0.2 * (p1 - 0.5)
            blurred.append(np.column_stack([1 - q1, q1]))
        return FitResult({"plain": plain, "blurred": blurred}, t1 - t0, 1e-6, [0, 1],
                         {"train_videos": []})


def _data(n_per_type=6, seed=0):
    rng = np.random.default_rng(seed)
    X, y, types, events, groups, ids = [], [], [], [], [], []
    k = 0
    for typ, label in [("crossing", 1), ("stopping", 0), ("starting", 1), ("standing", 0)]:
        for _ in range(n_per_type):
            T = 40
            lab = np.full(T, label)
            X.append((lab * 2.0 - 1.0)[:, None] + rng.normal(0, 0.5, (T, 2)))
            y.append(lab)
            types.append(typ)
            events.append(25)
            groups.append(f"video_{k // 2:03d}")   # two sequences per video
            ids.append(f"s{k}")
            k += 1
    return CVData(X, y, types, events, groups, ids)


def _assert_outer_predictions_use_no_test_video(res, data):
    seen = []
    for f in res.folds:
        seen.extend(f.test_videos)
    assert sorted(seen) == sorted(set(data.groups))   # every video tested exactly once


@pytest.mark.parametrize("jobs", [1, 2])
def test_nested_cv_selects_the_good_setting(jobs):
    data = _data()
    ticks = []

    class Bar:
        def __init__(self, total):
            ticks.append(("total", total))

        def update(self, n):
            ticks.append(n)

        def close(self):
            ticks.append("closed")

    res = run_nested_cv(CentroidFamily(), data, n_outer=3, n_inner=2, quick=True, jobs=jobs,
                        progress=Bar)
    assert res.n_fits == 3 * (2 * 2 + 1)
    assert ticks[0] == ("total", 15) and sum(t for t in ticks if t == 1) == 15
    assert ticks[-1] == "closed"
    for f in res.folds:
        assert f.selected_setting == {"sign": 1}
        assert f.selected_variant == "plain"
        mts = f.inner_mt
        assert mts['{"sign": 1}']["plain"] > mts['{"sign": -1}']["plain"]
    _assert_outer_predictions_use_no_test_video(res, data)
    assert len(res.scored.proba) == len(data.X)
    entry = system_entry(res)
    assert entry["windows"]["overall"]["2-0"] > 90.0
    # every inner fit's training time is kept per setting (3 outer x 2 inner each)
    assert {k: v["n"] for k, v in entry["inner_train_seconds"].items()} == {
        '{"sign": -1}': 6, '{"sign": 1}': 6}
    assert len(entry["folds"]) == 3


def test_results_json_shape(tmp_path):
    data = _data()
    res = run_nested_cv(CentroidFamily(), data, n_outer=2, n_inner=2, quick=True)
    path = write_results(tmp_path / "results.json", {"outer": 2}, {"crossing": 4},
                         {"CENTROID-x": system_entry(res)})
    doc = json.loads(path.read_text())
    assert set(doc) == {"protocol", "counts", "systems"}
    sysd = doc["systems"]["CENTROID-x"]
    assert set(sysd["windows"]) == {"stand_start", "cross_stop", "overall"}
    assert list(sysd["windows"]["cross_stop"]) == ["2-0", "1.5-0", "1-0", "0.5-0",
                                                    "0-(-0.5)", "0-(-1)"]
    assert {"curves", "train_seconds", "infer_us_per_frame"} <= set(sysd)
    assert not list(tmp_path.glob(".*tmp"))   # no temporary file left behind


def test_failing_setting_is_disqualified_not_fatal():
    class Flaky(CentroidFamily):
        def fit_predict(self, setting, X_train, y_train, X_eval, seed):
            if setting["sign"] == 0:
                raise RuntimeError("diverged")
            return super().fit_predict(setting, X_train, y_train, X_eval, seed)

    res = run_nested_cv(Flaky(), _data(), n_outer=2, n_inner=2, quick=False)
    assert all(f.selected_setting == {"sign": 1} for f in res.folds)
    assert all(f.inner_mt['{"sign": 0}'] == {} for f in res.folds)


def test_registry():
    assert set(FAMILIES) >= {"fldcrf", "lstm"}
    fam = get_family("fldcrf")
    assert isinstance(fam, FLDCRFFamily) and isinstance(fam, ModelFamily)
    grid = fam.settings(quick=False)
    assert [(s["n_layers"], s["n_states"]) for s in grid] == [
        (1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (1, 6), (2, 1), (2, 2), (2, 3)]
    assert len(fam.settings(quick=True)) < len(grid)
    with pytest.raises(ValueError, match="unknown model family"):
        get_family("svm")


def test_refit_of_a_fold_runs_as_soon_as_its_inner_fits_are_done():
    calls = []

    class Recording(CentroidFamily):
        def fit_predict(self, setting, X_train, y_train, X_eval, seed):
            calls.append(len(X_train) + len(X_eval))
            return super().fit_predict(setting, X_train, y_train, X_eval, seed)

    data = _data()
    res = run_nested_cv(Recording(), data, n_outer=3, n_inner=2, quick=True, jobs=1)
    n_total = len(data.X)
    # a refit sees the whole data set (outer train + outer test); inner fits see less
    first_refit = next(i for i, n in enumerate(calls) if n == n_total)
    assert first_refit == 2 * 2          # right after fold 0's 2 inner folds x 2 settings
    assert sum(n == n_total for n in calls) == 3 and len(calls) == res.n_fits


class ConstantOrCentroid(CentroidFamily):
    """Setting "const" always says crossing (probability 1); "centroid" is the noisy
    nearest-centroid classifier of CentroidFamily."""

    def settings(self, quick):
        return [{"kind": "const"}, {"kind": "centroid"}]

    def fit_predict(self, setting, X_train, y_train, X_eval, seed):
        if setting["kind"] == "centroid":
            return super().fit_predict({"sign": 1}, X_train, y_train, X_eval, seed)
        proba = [np.column_stack([np.zeros(len(a)), np.ones(len(a))]) for a in X_eval]
        return FitResult({"plain": proba}, 0.0, 1e-6, [0, 1], {})


def _imbalanced_data(seed=0):
    """Mostly crossing / starting sequences, few stopping / standing, noisy features."""
    rng = np.random.default_rng(seed)
    X, y, types, events, groups, ids = [], [], [], [], [], []
    k = 0
    for typ, label, n in [("crossing", 1, 12), ("starting", 1, 12), ("stopping", 0, 3),
                          ("standing", 0, 3)]:
        for _ in range(n):
            lab = np.full(40, label)
            X.append((lab * 2.0 - 1.0)[:, None] + rng.normal(0, 1.2, (40, 2)))
            y.append(lab)
            types.append(typ)
            events.append(25)
            groups.append(f"video_{k:03d}")
            ids.append(f"s{k}")
            k += 1
    return CVData(X, y, types, events, groups, ids)


def test_selection_score_mt_prefers_the_constant_balanced_the_classifier():
    data = _imbalanced_data()
    by_mt = run_nested_cv(ConstantOrCentroid(), data, n_outer=3, n_inner=2)
    by_bal = run_nested_cv(ConstantOrCentroid(), data, n_outer=3, n_inner=2,
                           selection="balanced")
    for f_mt, f_bal in zip(by_mt.folds, by_bal.folds, strict=True):
        # mt of the constant: pooled accuracy = probability = the crossing share, std 0
        assert f_mt.selected_setting == {"kind": "const"}
        assert f_mt.selection == "mt" and f_mt.inner_score == {}
        assert f_bal.selected_setting == {"kind": "centroid"}
        scores = f_bal.inner_score
        assert scores['{"kind": "const"}']["plain"] == pytest.approx(0.5)
        assert scores['{"kind": "centroid"}']["plain"] > 0.6
        assert f_bal.inner_mt == f_mt.inner_mt      # mt is still reported
    assert system_entry(by_bal)["folds"][0]["selection"] == "balanced"
    with pytest.raises(ValueError, match="selection 'accuracy'"):
        run_nested_cv(ConstantOrCentroid(), data, n_outer=3, n_inner=2, selection="accuracy")
