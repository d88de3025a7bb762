"""Reference quantities the tests compare the estimators and the Stan programs with: the
training objective written from its definition (docs/fldcrf-model.md) on the numpy
engine, for the single-label and the multi-label model."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pystanfldcrf import inference
from pystanfldcrf.structure import Layout


def objective(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
              ys: Sequence[np.ndarray], partition: str, sigma2: dict[str, float]) -> float:
    """sum_n log P(y_n | x_n) - sum theta^2 / (2 sigma^2): what training maximises."""
    return (inference.total_log_likelihood(params, layout, xs, ys, partition)
            + inference.log_prior(params, sigma2))


def multilabel_total_log_likelihood(params: dict[str, Any], layout: Layout,
                                    xs: Sequence[np.ndarray],
                                    ys: Sequence[np.ndarray]) -> float:
    """sum_n log P(y_n | x_n) of a multi-label model (y_n: (T, L) label indices)."""
    return float(sum(inference.log_likelihood(params, layout, x, y)
                     for x, y in zip(xs, ys, strict=True)))


def multilabel_objective(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
                         ys: Sequence[np.ndarray], sigma2: dict[str, float]) -> float:
    """The multi-label training objective: log-likelihood - sum theta^2 / (2 sigma^2)."""
    return (multilabel_total_log_likelihood(params, layout, xs, ys)
            + inference.log_prior(params, sigma2))
