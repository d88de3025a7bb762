"""Models of the benchmark runs: FLDCRF, a logistic-regression reference and constants.

Each model turns a sample (a (T, D) observation) into one crossing probability. A model
family here has ``name``, ``settings(quick)`` and
``fit_predict(setting, X_train, y_train, w_train, X_evals, seed) -> SampleFit``, where
``y_train`` holds one 0/1 label per training sample, ``w_train`` its weight (the
benchmark's class weights) and ``X_evals`` several lists of samples to predict (val and
test), so one fit serves both selection and testing. Families are module-level classes
so that they pickle to worker processes and Dask workers.

- :class:`FLDCRFSamples`: every frame of a sample carries the sample's label and the
  sample's weight enters the conditional log-likelihood (``FLDCRF.fit(sample_weight=)``);
  the prediction is the online (filtered) P(crossing | x_1..T) at the last observed frame.
- :class:`LogisticSamples`: L2-regularised logistic regression on the flattened,
  standardised observation, weighted likewise (Newton's method).
- :class:`LSTMSamples`: the project's LSTM baseline with per-sequence loss weights.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

#: the benchmark's FLDCRF grid (layers, states per label): linear-chain CRF, LDCRF,
#: two-layer FLDCRF (not the nested CV's ``evaluation.FLDCRF_GRID``), and its quick one
BENCHMARK_GRID = [(1, 1), (1, 2), (2, 2)]
BENCHMARK_QUICK_GRID = [(1, 1), (1, 2)]
LOGISTIC_L2 = [0.01, 0.1, 1.0, 10.0, 100.0]


@dataclass
class SampleFit:
    """One fit: crossing probabilities for each evaluation list, and details."""

    proba: list[np.ndarray]
    train_seconds: float
    info: dict = field(default_factory=dict)


class FLDCRFSamples:
    """FLDCRF on samples (see the module docstring); settings {"n_layers", "n_states"}."""

    name = "fldcrf"

    def __init__(self, sigma2: float = 1.0, algorithm: str = "lbfgs") -> None:
        self.sigma2 = sigma2
        self.algorithm = algorithm

    def settings(self, quick: bool) -> list[dict]:
        """:data:`BENCHMARK_GRID` (or its quick one) as settings."""
        keys = ("n_layers", "n_states")
        return [dict(zip(keys, s, strict=True))
                for s in (BENCHMARK_QUICK_GRID if quick else BENCHMARK_GRID)]

    def prepare(self) -> None:
        from pystanfldcrf.evaluation.families import FLDCRFFamily

        FLDCRFFamily().prepare()

    def fit_predict(self, setting, X_train, y_train, w_train, X_evals, seed) -> SampleFit:
        from pystanfldcrf import FLDCRF

        model = FLDCRF(n_layers=int(setting["n_layers"]), n_states=int(setting["n_states"]),
                       partition="full", sigma2=self.sigma2, standardize=True,
                       algorithm=self.algorithm, n_restarts=1, random_state=int(seed))
        labels = [np.full(len(x), int(lab)) for x, lab in zip(X_train, y_train, strict=True)]
        t0 = time.perf_counter()
        model.fit(X_train, labels, sample_weight=np.asarray(w_train, dtype=float))
        seconds = time.perf_counter() - t0
        col = list(model.classes_).index(1)
        proba = [np.array([p[-1, col] for p in model.predict_proba(X, mode="filter")])
                 for X in X_evals]
        return SampleFit(proba, seconds, {"converged": bool(np.all(model.converged_)),
                                          "n_iter": getattr(model, "n_iter_", None)})


def _logistic(X: np.ndarray, y: np.ndarray, w: np.ndarray, lam: float,
              n_iter: int = 100) -> np.ndarray:
    """Weighted L2 logistic regression by Newton's method; X has a leading 1 column
    (not penalised). Minimises sum_i w_i * logloss_i + lam / 2 * |beta[1:]|^2."""
    beta = np.zeros(X.shape[1])
    pen = np.full(X.shape[1], lam)
    pen[0] = 0.0
    for _ in range(n_iter):
        z = np.clip(X @ beta, -35, 35)
        p = 1.0 / (1.0 + np.exp(-z))
        grad = X.T @ (w * (p - y)) + pen * beta
        hess = (X * (w * p * (1 - p))[:, None]).T @ X + np.diag(pen + 1e-9)
        step = np.linalg.solve(hess, grad)
        beta -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return beta


class LogisticSamples:
    """Logistic regression on the flattened observation; settings {"l2": lambda}."""

    name = "logreg"

    def settings(self, quick: bool) -> list[dict]:
        return [{"l2": v} for v in (LOGISTIC_L2[1:4] if quick else LOGISTIC_L2)]

    def fit_predict(self, setting, X_train, y_train, w_train, X_evals, seed) -> SampleFit:
        t0 = time.perf_counter()
        A = np.asarray([np.ravel(x) for x in X_train], dtype=float)
        mu, sd = A.mean(axis=0), A.std(axis=0)
        sd[sd == 0] = 1.0

        def design(M):
            Z = (np.asarray([np.ravel(x) for x in M], dtype=float) - mu) / sd
            return np.column_stack([np.ones(len(Z)), Z])

        w = np.asarray(w_train, dtype=float)
        beta = _logistic(design(X_train), np.asarray(y_train, dtype=float), w / w.mean(),
                         float(setting["l2"]))
        seconds = time.perf_counter() - t0
        proba = [1.0 / (1.0 + np.exp(-np.clip(design(X) @ beta, -35, 35))) for X in X_evals]
        return SampleFit(proba, seconds, {})


class LSTMSamples:
    """The LSTM baseline (:class:`pystanfldcrf.baselines.LSTMClassifier`, PyTorch) on
    samples, class-weighted like FLDCRF; settings {"hidden_size", "epochs"}; the
    prediction is the LSTM's probability at the last observed frame."""

    name = "lstm"

    def settings(self, quick: bool) -> list[dict]:
        if quick:
            return [{"hidden_size": 5, "epochs": 3}]
        return [{"hidden_size": h, "epochs": e} for h in (5, 20) for e in (10, 30)]

    def fit_predict(self, setting, X_train, y_train, w_train, X_evals, seed) -> SampleFit:
        from pystanfldcrf.baselines.lstm import LSTMClassifier

        model = LSTMClassifier(hidden_size=int(setting["hidden_size"]),
                               epochs=int(setting["epochs"]),
                               eval_every=int(setting["epochs"]), random_state=int(seed),
                               keep_checkpoints=False)
        labels = [np.full(len(x), int(lab)) for x, lab in zip(X_train, y_train, strict=True)]
        t0 = time.perf_counter()
        model.fit(X_train, labels, sample_weight=np.asarray(w_train, dtype=float))
        seconds = time.perf_counter() - t0
        col = list(model.classes_).index(1)
        proba = [np.array([p[-1, col] for p in model.predict_proba(X)]) for X in X_evals]
        return SampleFit(proba, seconds, {"final_loss": model.loss_curve_[-1]})


MODELS = {"fldcrf": FLDCRFSamples, "logreg": LogisticSamples, "lstm": LSTMSamples}


def get_model(name: str):
    """A benchmark model family by name (ValueError for an unknown one)."""
    try:
        return MODELS[name]()
    except KeyError:
        raise ValueError(f"unknown benchmark model {name!r}; known: {sorted(MODELS)}") from None


__all__ = ["BENCHMARK_GRID", "BENCHMARK_QUICK_GRID", "MODELS", "FLDCRFSamples", "LSTMSamples",
           "LogisticSamples", "SampleFit", "get_model"]
