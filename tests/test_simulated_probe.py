"""The single-frame probe's cross-validated ridge logistic accuracy."""

from __future__ import annotations

import numpy as np

from pystanfldcrf.evaluation import stratified_group_kfold
from pystanfldcrf.experiments.ntu_sim.probe import fold_accuracy


def _folds(n: int, y: np.ndarray):
    return stratified_group_kfold([f"s{i}" for i in range(n)],
                                  ["stop" if v else "cross" for v in y], 5, 0)


def test_separable_columns_are_found_and_noise_is_not():
    rng = np.random.default_rng(0)
    y = np.repeat([0.0, 1.0], 60)
    informative = np.column_stack([y * 4 + rng.normal(size=y.size), rng.normal(size=y.size)])
    noise = rng.normal(size=(y.size, 2))
    folds = _folds(y.size, y)
    assert fold_accuracy(informative, y, folds) > 95.0
    assert 30.0 < fold_accuracy(noise, y, folds) < 70.0
