"""Registry of model families that run through :func:`.protocol.run_nested_cv`.

``FAMILIES`` maps a family name to ``"module:ClassName"``; :func:`get_family` imports the
class only when asked, so optional dependencies (PyTorch for "lstm") are needed only by
the families actually used. A family class is constructed without arguments (or with the
keyword arguments given to :func:`get_family`) and follows
:class:`.protocol.ModelFamily`.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

from .. import faults
from .protocol import FitResult

FAMILIES: dict[str, str] = {
    "fldcrf": "pystanfldcrf.evaluation.families:FLDCRFFamily",
    "lstm": "pystanfldcrf.baselines.lstm:LSTMFamily",
}

#: the paper's FLDCRF grid: (layers, states per label) = 1/1 ... 1/6, 2/1, 2/2, 2/3
FLDCRF_GRID: list[tuple[int, int]] = [(1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (1, 6),
                                      (2, 1), (2, 2), (2, 3)]
#: the reduced grid of --quick runs
FLDCRF_QUICK_GRID: list[tuple[int, int]] = [(1, 1), (1, 2)]


#: the ways FLDCRFFamily can weight its training sequences
SEQUENCE_WEIGHTS = ("frames", "sequences", "patterns")


def equal_sequence_weights(lengths) -> np.ndarray:
    """Per-sequence weights mean(T) / T_n: each sequence's frames together weigh mean(T),
    the weights' frame total stays sum(T_n) (so the prior keeps its relative strength)."""
    t = np.asarray(lengths, dtype=float)
    if t.ndim != 1 or t.size == 0 or np.any(t <= 0):
        raise ValueError(f"lengths must be positive sequence lengths, got {lengths!r}")
    return t.mean() / t


def label_pattern_weights(labels) -> np.ndarray:
    """Per-sequence weights that give every label pattern (first label, last label) the same
    total: equal_sequence_weights, times n / (number of patterns x sequences of n's pattern).

    On JAAD the patterns are the four sequence types (crossing, stopping, starting,
    standing), so label changes in both directions weigh the same and the filter's
    dynamics learn no net drift from a draw with more starting than stopping sequences."""
    patterns = [(int(np.asarray(y)[0]), int(np.asarray(y)[-1])) for y in labels]
    if not patterns:
        raise ValueError("labels: no sequences")
    counts = {p: patterns.count(p) for p in set(patterns)}
    share = np.array([len(patterns) / (len(counts) * counts[p]) for p in patterns])
    return equal_sequence_weights([len(y) for y in labels]) * share


def training_weights(scheme: str, labels) -> np.ndarray | None:
    """The per-sequence weights of ``scheme`` (one of SEQUENCE_WEIGHTS; None = all 1)."""
    if scheme == "frames":
        return None
    if scheme == "sequences":
        return equal_sequence_weights([len(y) for y in labels])
    if scheme == "patterns":
        return label_pattern_weights(labels)
    raise ValueError(f"sequence_weights must be one of {SEQUENCE_WEIGHTS}, got {scheme!r}")


class FLDCRFFamily:
    """FLDCRF (pystanfldcrf.FLDCRF) as a model family: one variant ("final") per fit.

    Settings are {"n_layers": L, "n_states": N}; the other estimator options are fixed by
    the constructor (defaults: the paper's full partition space, sigma2=1, standardised
    inputs, BFGS, one restart).

    ``sequence_weights``: "frames" (the paper's conditional log-likelihood: every frame
    counts once), "sequences" (beyond the paper: sequence n of T_n frames gets the weight
    mean(T) / T_n, so every sequence counts as much as any other and the total weight is
    still the number of frames; see :func:`equal_sequence_weights`) or "patterns" (beyond
    the paper: the same, then every group of sequences with the same first and last label
    weighs the same in total; see :func:`label_pattern_weights`).
    """

    name = "fldcrf"

    def __init__(self, partition: str = "full", sigma2: float = 1.0, n_restarts: int = 1,
                 algorithm: str = "bfgs", sequence_weights: str = "frames",
                 **estimator_kwargs) -> None:
        if sequence_weights not in SEQUENCE_WEIGHTS:
            raise ValueError(f"sequence_weights must be one of {SEQUENCE_WEIGHTS}, got "
                             f"{sequence_weights!r}")
        self.sequence_weights = sequence_weights
        self.partition = partition
        self.sigma2 = sigma2
        self.n_restarts = n_restarts
        self.algorithm = algorithm
        self.estimator_kwargs = estimator_kwargs

    def settings(self, quick: bool) -> list[dict]:
        grid = FLDCRF_QUICK_GRID if quick else FLDCRF_GRID
        return [{"n_layers": layers, "n_states": states} for layers, states in grid]

    def prepare(self) -> None:
        """Compile (or fetch from the build cache) the Stan program, once per place the
        fits run (:meth:`.executors.FitExecutor.prepare`), so no fit times a compile."""
        from pystanfldcrf.toolchain import compile as compile_stan
        from pystanfldcrf.toolchain import stan_dir

        compile_stan(stan_dir() / "fldcrf.stan")

    def fit_predict(self, setting: dict, X_train, y_train, X_eval, seed: int) -> FitResult:
        from pystanfldcrf import FLDCRF  # imported here: the estimator is a separate module

        model = FLDCRF(n_layers=int(setting["n_layers"]), n_states=int(setting["n_states"]),
                       partition=self.partition, sigma2=self.sigma2, standardize=True,
                       algorithm=self.algorithm, n_restarts=self.n_restarts,
                       random_state=int(seed), **self.estimator_kwargs)
        weights = training_weights(self.sequence_weights, y_train)
        t0 = time.perf_counter()
        model.fit(X_train, y_train, sample_weight=weights)
        faults.point("fit")
        t1 = time.perf_counter()
        proba = model.predict_proba(X_eval, mode="filter")
        t2 = time.perf_counter()
        n_frames = max(1, sum(len(x) for x in X_eval))
        n_iter = getattr(model, "n_iter_", None)
        info = {"converged": bool(np.all(getattr(model, "converged_", True))),
                "n_iter": int(n_iter) if n_iter is not None else None}
        return FitResult({"final": [np.asarray(p) for p in proba]}, t1 - t0,
                         (t2 - t1) / n_frames, [int(c) for c in model.classes_], info)


def get_family(name: str, **kwargs):
    """Instantiate the family registered as ``name`` (ValueError for an unknown name;
    ImportError with install instructions when its optional dependency is missing)."""
    try:
        target = FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown model family {name!r}; known: {sorted(FAMILIES)}") from None
    module_name, cls_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        hint = ' (install it with: pip install -e ".[lstm]")' if name == "lstm" else ""
        raise ImportError(f"model family {name!r} ({target}) is not available: {exc}{hint}"
                          ) from exc
    return getattr(module, cls_name)(**kwargs)
