"""CVData.history: evaluated sequences are filtered from their track's start, the history's
predictions dropped, and no fit trains on the history."""

import numpy as np
import pytest

from pystanfldcrf.evaluation import CVData, FitResult, run_nested_cv


class RunningMeanFamily:
    """P(class 1) at frame t = sigmoid(mean of feature 0 over frames 0..t of what it is
    given): a prediction that depends on every earlier frame, like an online filter.
    Records the lengths of the training sequences it was given."""

    name = "running-mean"
    trained_lengths: list[int] = []

    def settings(self, quick):
        return [{"k": 1.0}]

    def fit_predict(self, setting, X_train, y_train, X_eval, seed):
        RunningMeanFamily.trained_lengths += [len(x) for x in X_train]
        out = []
        for a in X_eval:
            m = np.cumsum(a[:, 0]) / np.arange(1, len(a) + 1)
            p1 = 1 / (1 + np.exp(-setting["k"] * m))
            out.append(np.column_stack([1 - p1, p1]))
        return FitResult({"final": out}, 0.0, 1e-6)


def _data(with_history: bool):
    rng = np.random.default_rng(3)
    X, H, y, types, groups, ids = [], [], [], [], [], []
    for k, typ in enumerate(["crossing", "stopping", "starting", "standing"] * 3):
        T, h = 20 + k, 3 + 2 * (k % 4)  # every sequence a different length and history
        X.append(rng.normal(0, 1, (T, 2)))
        H.append(rng.normal(5, 1, (h, 2)))  # history far from the sequence's values
        y.append(np.full(T, k % 2))
        types.append(typ)
        groups.append(f"v{k}")
        ids.append(f"s{k}")
    return CVData(X, y, types, [10] * len(X), groups, ids, 15.0,
                  H if with_history else None), X, H


def _sigmoid_running_mean(a):
    return 1 / (1 + np.exp(-np.cumsum(a[:, 0]) / np.arange(1, len(a) + 1)))


@pytest.mark.parametrize("with_history", [False, True])
def test_scored_frames_are_filtered_from_the_history(with_history):
    data, X, H = _data(with_history)
    RunningMeanFamily.trained_lengths = []
    res = run_nested_cv(RunningMeanFamily(), data, n_outer=3, n_inner=0, jobs=1)
    for i, p in enumerate(res.scored.proba):
        seen = np.vstack([H[i], X[i]]) if with_history else X[i]
        expected = _sigmoid_running_mean(seen)[len(seen) - len(X[i]):]
        assert p.shape == (len(X[i]), 2)   # one row per scored frame, none for the history
        np.testing.assert_allclose(p[:, 1], expected)
    # training saw exactly the sequences' own frames, never a history row
    assert sorted(RunningMeanFamily.trained_lengths) == sorted(
        len(X[i]) for i in range(len(X)) for _ in range(2))
    if with_history:  # the history (mean near 5) moves the first scored predictions up
        cold = _sigmoid_running_mean(X[0])
        assert res.scored.proba[0][0, 1] > cold[0] + 0.1


def test_history_survives_subset():
    data, _, H = _data(True)
    sub = data.subset([4, 1])
    assert [len(h) for h in sub.history] == [len(H[4]), len(H[1])]
    assert sub.history_length(0) == len(H[4])
    np.testing.assert_array_equal(sub.with_history(1)[: len(H[1])], H[1])


@pytest.mark.parametrize("bad, message", [
    (lambda H: H[:-1], "history has length"),
    (lambda H: [h[:, :1] for h in H], "history has shape"),
    (lambda H: [np.full_like(h, np.nan) for h in H], "non-finite"),
])
def test_bad_history_is_refused_naming_the_field(bad, message):
    data, X, H = _data(True)
    with pytest.raises(ValueError, match=message):
        CVData(X, data.y, data.types, data.events, data.groups, data.ids, 15.0, bad(H))
