"""The estimator core shared by :class:`~pystanfldcrf.FLDCRF` (one label for all layers)
and :class:`~pystanfldcrf.MultiLabelFLDCRF` (one label per layer).

:class:`FLDCRFEstimator` holds what does not depend on how labels sit on the layers:
the settings and their checks, input standardisation, the compiled Stan program, the
restart loop of the optimizer and its termination handling, the sampling entry point
(``fit(..., method="sample")``, :mod:`pystanfldcrf.bayes`), prediction containers, and
the versioned JSON model files. A concrete estimator supplies the label side through
the hooks marked "label hook" below (label validation and encoding, the layout, the Stan
data of its program, per-sequence inference, the streaming filter, the classes in a model
file).
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pystanfldcrf import atomic, bayes, cmdstanpy_compat
from pystanfldcrf.inference import log_prior
from pystanfldcrf.sequences import as_sequences, restore_container
from pystanfldcrf.stan_io import optimum, termination, write_stan_data
from pystanfldcrf.structure import PARAM_GROUPS, Layout

__all__ = [
    "ALGORITHMS",
    "FORMAT_VERSION",
    "FIT_METHODS",
    "PROBA_MODES",
    "SETTINGS",
    "ConvergenceWarning",
    "FLDCRFEstimator",
    "SettingError",
    "check_sample_weight",
    "compiled_program",
    "encode_labels",
    "stan_file",
    "weighted_standardization",
]

log = logging.getLogger(__name__)

ALGORITHMS = ("bfgs", "lbfgs")
PROBA_MODES = ("filter", "smooth")
FIT_METHODS = ("optimize", "sample")
FORMAT_VERSION = 1
#: constructor settings of every estimator, in the order of ``get_params``
SETTINGS = ("n_layers", "n_states", "partition", "sigma2", "standardize", "algorithm",
            "n_restarts", "random_state", "layer_inputs", "init_scale", "max_iter",
            "tol_rel_grad", "tol_rel_obj", "grainsize", "n_threads")

_FORMATS: dict[str, str] = {}      # model file format -> estimator class name


class ConvergenceWarning(UserWarning):
    """The optimizer stopped without its convergence test passing."""


class SettingError(ValueError):
    """A constructor setting is invalid; ``setting`` names it (e.g. ``"n_restarts"``), so a
    caller with other names for the settings (the CLI's options) can say which it means."""

    def __init__(self, setting: str, message: str) -> None:
        super().__init__(message)
        self.setting = setting


# ------------------------------------------------------------------- checks
def check_sample_weight(sample_weight: Any, n_seq: int) -> np.ndarray:
    """Per-sequence weights w_n of the objective sum_n w_n log P(y_n | x_n) - prior.

    None gives all ones (the unweighted objective). Weights must be finite, >= 0, one per
    sequence, and not all zero; a weight of 2 is the same as the sequence given twice.
    """
    if sample_weight is None:
        return np.ones(n_seq)
    try:
        w = np.asarray(sample_weight, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"sample_weight must be numbers, one per sequence, got "
                         f"{type(sample_weight).__name__}") from None
    if w.ndim != 1 or len(w) != n_seq:
        raise ValueError(f"sample_weight must have one weight per sequence ({n_seq}), got "
                         f"shape {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w))
    if len(bad):
        raise ValueError(f"sample_weight[{bad[0]}] is {w[bad[0]]}: weights must be finite")
    bad = np.flatnonzero(w < 0)
    if len(bad):
        raise ValueError(f"sample_weight[{bad[0]}] = {w[bad[0]]}: weights must be >= 0")
    if not np.any(w > 0):
        raise ValueError("sample_weight is all zero: at least one sequence needs weight > 0")
    return w


class FeatureScaleError(ValueError):
    """A feature's values are too large to standardise in float64 (their squares
    overflow); ``feature`` is its column index."""

    def __init__(self, feature: int, largest: float):
        self.feature = int(feature)
        self.largest = float(largest)
        super().__init__(f"feature {self.feature} holds values up to {self.largest:g}: too "
                         "large to standardise in float64 (the variance overflows); rescale "
                         "that feature")


def weighted_standardization(sequences: list[np.ndarray], weights: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the frames, each frame weighted by its sequence's
    weight (so a weight of 2 standardises like a duplicated sequence). Raises
    :class:`FeatureScaleError` for a feature whose spread overflows float64 (finite values
    near +-1e308), which would otherwise be silently zeroed."""
    raw = np.concatenate(sequences)
    fw = np.repeat(weights, [len(s) for s in sequences])
    with np.errstate(over="ignore", invalid="ignore"):
        mean = np.average(raw, axis=0, weights=fw)
        scale = np.sqrt(np.average((raw - mean) ** 2, axis=0, weights=fw))
    bad = np.flatnonzero(~(np.isfinite(mean) & np.isfinite(scale)))
    if bad.size:
        j = int(bad[0])
        raise FeatureScaleError(j, float(np.max(np.abs(raw[:, j]))))
    return mean, np.where(scale > 0, scale, 1.0)


def _is_integral(value: Any) -> bool:
    return (isinstance(value, (int, np.integer)) and not isinstance(value, bool)) or (
        isinstance(value, float) and value.is_integer())


def _check_int(value: Any, name: str, minimum: int = 1) -> None:
    """SettingError naming ``name`` unless ``value`` is an integer >= ``minimum``."""
    if not _is_integral(value) or value < minimum:
        raise SettingError(name, f"{name} must be an integer >= {minimum}, got {value!r}")


def _is_positive_finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value)) and float(value) > 0
    except (TypeError, ValueError):
        return False


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays in settings (e.g. random_state=np.int64(3)) as plain JSON."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in an FLDCRF model file")


# ----------------------------------------------------------------- threads
THREADS_ENV = "PYSTANFLDCRF_THREADS"


def default_threads() -> int:
    """Threads of a fit whose ``n_threads`` is None: $PYSTANFLDCRF_THREADS when set (the
    nested protocol sets it in its workers so that jobs x threads fit the cores), else
    every core this process may use."""
    env = os.environ.get(THREADS_ENV)
    if env:
        try:
            value = int(env)
        except ValueError:
            value = 0
        if value < 1:
            raise ValueError(f"{THREADS_ENV} must be an integer >= 1, got {env!r}")
        return value
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


# ----------------------------------------------------------------- programs
def stan_file(program: str) -> Path:
    """The installed Stan program ``program`` (``fldcrf``, ``fldcrf_reference``,
    ``fldcrf_multilabel``)."""
    from pystanfldcrf.toolchain import stan_dir
    return stan_dir() / f"{program}.stan"


def compiled_program(program: str = "fldcrf") -> Any:
    """The compiled ``CmdStanModel`` of an installed program (built once, then cached)."""
    from pystanfldcrf.toolchain import compile as compile_stan
    return compile_stan(stan_file(program))


@dataclass
class FitInputs:
    """Training data as the Stan program sees it: standardised sequences, label indices,
    the learnt classes and standardisation, the layout and the sequence weights."""

    xs: list[np.ndarray]
    ys: list[np.ndarray]
    classes: Any
    mean: np.ndarray
    scale: np.ndarray
    layout: Layout
    weights: np.ndarray


class FLDCRFEstimator:
    """Base class of the FLDCRF estimators (settings: see :class:`pystanfldcrf.FLDCRF`).

    Not used directly: :class:`~pystanfldcrf.FLDCRF` and
    :class:`~pystanfldcrf.MultiLabelFLDCRF` fill in the label hooks.
    """

    #: the Stan program under stan/ that fit() runs
    _program: ClassVar[str] = "fldcrf"
    #: the ``format`` field of the model files
    _format: ClassVar[str] = ""
    #: the estimator in messages: "this {_kind} is not fitted", "not {_a_kind} model file"
    _kind: ClassVar[str] = "FLDCRF"
    _a_kind: ClassVar[str] = "an FLDCRF"

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("_format"):
            _FORMATS.setdefault(cls._format, cls.__name__)

    def __init__(self, n_layers: int = 2, n_states: int | list[int] = 3,
                 partition: str = "full", sigma2: float | dict[str, float] = 1.0,
                 standardize: bool = True, algorithm: str = "bfgs", n_restarts: int = 1,
                 random_state: int | None = 0, layer_inputs: list[list[int]] | None = None,
                 init_scale: float = 0.1, max_iter: int = 2000,
                 tol_rel_grad: float | None = None, tol_rel_obj: float | None = None,
                 grainsize: int | None = None, n_threads: int | None = None) -> None:
        given = locals()        # every argument is stored as given (scikit-learn convention)
        for name in SETTINGS:
            setattr(self, name, given[name])

    # ================================================================ settings
    def check_settings(self) -> None:
        """Check the constructor settings (:class:`SettingError`, a ValueError naming the
        setting). :meth:`fit`, :meth:`stan_data` and :meth:`load` run it; data-dependent
        checks (layer input columns against the number of features, labels) happen in
        :meth:`fit`."""
        _check_int(self.n_layers, "n_layers")
        self._check_sizes()
        _check_int(self.n_restarts, "n_restarts")
        _check_int(self.max_iter, "max_iter")
        if self.grainsize is not None:
            _check_int(self.grainsize, "grainsize")
        if self.n_threads is not None:
            _check_int(self.n_threads, "n_threads")
        for name in ("tol_rel_grad", "tol_rel_obj"):
            value = getattr(self, name)
            if value is not None and not _is_positive_finite(value):
                raise SettingError(name, f"{name} must be a positive finite number (None: "
                                   f"Stan's default), got {value!r}")
        if not _is_positive_finite(self.init_scale):
            raise SettingError("init_scale", f"init_scale must be a positive finite number, "
                               f"got {self.init_scale!r}")
        if self.algorithm not in ALGORITHMS:
            raise SettingError("algorithm", f"algorithm must be one of {ALGORITHMS}, got "
                               f"{self.algorithm!r}")
        try:
            self._check_partition()
        except ValueError as exc:
            raise SettingError("partition", str(exc)) from None
        self._sigma2()

    def _check_sizes(self) -> None:
        """n_states (one number or one per layer, each >= 1) and the number of
        layer_inputs entries against n_layers."""
        states = self.n_states
        values = [states] if np.ndim(states) == 0 else list(np.ravel(states))
        if not values or not all(_is_integral(v) for v in values):
            raise SettingError("n_states", f"n_states must be an integer >= 1 or a list of "
                               f"them (one per layer), got {states!r}")
        try:
            Layout.build(2, states, int(self.n_layers), 1)
        except ValueError as exc:
            raise SettingError("n_states", str(exc)) from None
        if self.layer_inputs is not None:
            try:
                n = len(self.layer_inputs)
            except TypeError:
                raise SettingError("layer_inputs", "layer_inputs must be a list of column "
                                   "lists, one per layer") from None
            if n != int(self.n_layers):
                raise SettingError("layer_inputs", f"layer_inputs has {n} entries but "
                                   f"n_layers={int(self.n_layers)}")

    def _check_partition(self) -> None:
        """Label hook: ValueError unless ``partition`` is one the model supports."""
        raise NotImplementedError

    def _sigma2(self) -> dict[str, float]:
        """The prior variance of every parameter group (validated)."""
        if isinstance(self.sigma2, dict):
            unknown = set(self.sigma2) - set(PARAM_GROUPS)
            if unknown:
                raise SettingError("sigma2", f"sigma2 has unknown parameter groups "
                                   f"{sorted(unknown)}; known: {list(PARAM_GROUPS)}")
            raw = {g: self.sigma2.get(g, 1.0) for g in PARAM_GROUPS}
        else:
            raw = {g: self.sigma2 for g in PARAM_GROUPS}
        out = {}
        for g, v in raw.items():
            try:
                out[g] = float(v)
            except (TypeError, ValueError):
                raise SettingError("sigma2", f"sigma2[{g!r}] must be a positive finite "
                                   f"number, got {v!r}") from None
        for g, v in out.items():
            if not (math.isfinite(v) and v > 0):
                raise SettingError("sigma2", f"sigma2[{g!r}] must be a positive finite "
                                   f"number, got {v}")
        return out

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor settings (scikit-learn convention)."""
        return {k: getattr(self, k) for k in SETTINGS}

    def set_params(self, **params: Any) -> FLDCRFEstimator:
        for k, v in params.items():
            if k not in SETTINGS:
                raise SettingError(k, f"unknown {type(self).__name__} setting {k!r} (known: "
                                   f"{', '.join(SETTINGS)})")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(n_layers={self.n_layers}, n_states={self.n_states}, "
                f"partition={self.partition!r}, sigma2={self.sigma2!r}, "
                f"algorithm={self.algorithm!r}, n_restarts={self.n_restarts})")

    def _check_fitted(self) -> None:
        if not hasattr(self, "params_"):
            raise RuntimeError(f"this {self._kind} is not fitted yet: call fit(X, y) first")

    # ============================================================ label hooks
    def _label_sequences(self, y: Any, lengths: list[int]) -> list[np.ndarray]:
        """Label hook: validate per-frame labels and split them per sequence."""
        raise NotImplementedError

    def _learn_classes(self, labels: list[np.ndarray]) -> Any:
        """Label hook: the classes of the training labels (ValueError when too few)."""
        raise NotImplementedError

    def _encode(self, labels: list[np.ndarray], classes: Any) -> list[np.ndarray]:
        """Label hook: labels -> indices into ``classes`` (ValueError for unseen ones)."""
        raise NotImplementedError

    def _build_layout(self, classes: Any, n_states: Any, n_layers: int, n_features: int,
                      layer_inputs: Any) -> Layout:
        """Label hook: the layout for ``classes`` and the given sizes."""
        raise NotImplementedError

    def _program_data(self, layout: Layout, n_seq: int) -> dict[str, Any]:
        """Label hook: the Stan data entries of this estimator's program beyond the common
        ones (the label count ``K`` at least)."""
        raise NotImplementedError

    def _proba_one(self, params: dict[str, Any], x: np.ndarray, mode: str) -> Any:
        """Label hook: label probabilities of one standardised sequence at ``params``."""
        raise NotImplementedError

    def _proba_many(self, params: dict[str, Any], xs: list[np.ndarray], mode: str
                    ) -> list[Any]:
        """Label probabilities of many sequences (a hook for batched engines)."""
        return [self._proba_one(params, x, mode) for x in xs]

    def _restore_proba(self, per_seq: list[Any], kind: str) -> Any:
        """Per-sequence probabilities in the caller's container."""
        return restore_container(per_seq, kind)

    def _labels_of(self, proba: Any) -> np.ndarray:
        """Label hook: most probable labels per frame from one sequence's probabilities."""
        raise NotImplementedError

    def _decode_one(self, x: np.ndarray) -> np.ndarray:
        """Label hook: labels of the most probable hidden path of one sequence."""
        raise NotImplementedError

    def _log_likelihoods(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
        """Label hook: log P(y_n | x_n) per sequence at ``params_``."""
        raise NotImplementedError

    def online_filter(self) -> Any:
        """A streaming filter: ``f.update(x_t)`` per raw frame, ``f.reset()``."""
        raise NotImplementedError

    def _classes_doc(self) -> dict[str, Any]:
        """Label hook: ``classes_`` as model-file fields."""
        raise NotImplementedError

    def _classes_from_doc(self, doc: dict[str, Any]) -> Any:
        """Label hook: ``classes_`` from model-file fields (ValueError when damaged)."""
        raise NotImplementedError

    # ==================================================================== data
    def _fit_inputs(self, X: Any, y: Any, lengths: Any, sample_weight: Any) -> FitInputs:
        seqs = as_sequences(X, lengths)
        labels = self._label_sequences(y, seqs.lengths)
        weights = check_sample_weight(sample_weight, len(seqs.sequences))
        classes = self._learn_classes(labels)
        n_features = seqs.sequences[0].shape[1]
        if self.standardize:
            mean, scale = weighted_standardization(seqs.sequences, weights)
        else:
            mean, scale = np.zeros(n_features), np.ones(n_features)
        xs = [(s - mean) / scale for s in seqs.sequences]
        layout = self._build_layout(classes, self.n_states, int(self.n_layers), n_features,
                                    self.layer_inputs)
        return FitInputs(xs, self._encode(labels, classes), classes, mean, scale, layout,
                         weights)

    def _transform(self, X: Any, lengths: Any) -> tuple[list[np.ndarray], str]:
        """Standardised sequences of a fitted model and the input's container kind."""
        self._check_fitted()
        seqs = as_sequences(X, lengths, n_features=self.n_features_in_)
        return [(s - self.mean_) / self.scale_ for s in seqs.sequences], seqs.kind

    def _label_indices(self, y: Any, lengths: list[int]) -> list[np.ndarray]:
        return self._encode(self._label_sequences(y, lengths), self.classes_)

    def _data_dict(self, xs: list[np.ndarray], ys: list[np.ndarray], layout: Layout,
                   weights: np.ndarray) -> dict[str, Any]:
        sig = self._sigma2()
        return {
            "L": layout.n_layers,
            **self._program_data(layout, len(xs)),
            "N": list(layout.n_states),
            "D": layout.n_features,
            "n_seq": len(xs),
            "T": [len(x) for x in xs],
            "F": int(sum(len(x) for x in xs)),
            "X": np.concatenate(xs).tolist(),
            "y": (np.concatenate(ys) + 1).astype(int).tolist(),
            "n_inputs": [len(c) for c in layout.layer_inputs],
            "inputs": [c + 1 for cols in layout.layer_inputs for c in cols],
            "sigma2": [sig[g] for g in PARAM_GROUPS],
            "seq_weight": np.asarray(weights, dtype=float).tolist(),
            "n_threads": self.threads(),
        }

    def threads(self) -> int:
        """Threads one fit's log density and gradient run on: ``n_threads``, or (None)
        the default: :func:`default_threads`."""
        return default_threads() if self.n_threads is None else int(self.n_threads)

    def stan_data(self, X: Any, y: Any, lengths: Any = None,
                  sample_weight: Any = None) -> dict[str, Any]:
        """The exact (JSON-able) data dict the Stan program gets for (X, y).

        A fitted model uses its training classes and standardisation; an unfitted one
        derives them from (X, y) (and ``sample_weight``) exactly as :meth:`fit` does.

        Parameters
        ----------
        X, y, lengths, sample_weight
            As for :meth:`fit`.

        Returns
        -------
        dict
            The Stan data (sizes, standardised inputs, labels, weights, prior variances).

        Raises
        ------
        ValueError
            On a bad setting (:class:`SettingError`) or bad input (naming the field).
        """
        self.check_settings()
        if hasattr(self, "params_"):
            xs, _ = self._transform(X, lengths)
            ys = self._label_indices(y, [len(x) for x in xs])
            return self._data_dict(xs, ys, self.layout_,
                                   check_sample_weight(sample_weight, len(xs)))
        fi = self._fit_inputs(X, y, lengths, sample_weight)
        return self._data_dict(fi.xs, fi.ys, fi.layout, fi.weights)

    # ===================================================================== fit
    @classmethod
    def stan_program(cls) -> Path:
        """The Stan program :meth:`fit` runs."""
        return stan_file(cls._program)

    @classmethod
    def compiled_program(cls) -> Any:
        """The compiled ``CmdStanModel`` of :meth:`stan_program` (cached build)."""
        return compiled_program(cls._program)

    def fit(self, X: Any, y: Any, lengths: Any = None, method: str = "optimize", *,
            sample_weight: Any = None, **sample_options: Any) -> FLDCRFEstimator:
        """Maximise sum_n w_n log P(y_n | x_n) - prior with Stan's optimizer (best of
        ``n_restarts`` random starts).

        Parameters
        ----------
        X : list of (T_i, D) arrays, or one (sum T_i, D) array with ``lengths``, or one
            (n, T, D) array
            The training sequences (see :mod:`pystanfldcrf.sequences`).
        y : labels in the container of ``X``
            One label per frame (FLDCRF), or one column per layer (MultiLabelFLDCRF).
        lengths : sequence of int, optional
            Sequence lengths when ``X`` is one concatenated array.
        method : {"optimize", "sample"}
            ``"sample"`` runs NUTS on the same program instead
            (:func:`pystanfldcrf.bayes.fit_posterior`: chains, iter_warmup, iter_sampling,
            seed, ... as ``sample_options``); predictions are then posterior means.
        sample_weight : array-like of shape (n_sequences,), optional
            One weight w_n >= 0 per sequence (default all 1; a weight of 2 is the same as
            the sequence given twice, standardisation included).
        **sample_options
            Options of ``method="sample"``.

        Returns
        -------
        self
            The fitted estimator (``params_``, ``classes_``, ``objective_``, ...).

        Raises
        ------
        ValueError
            On a bad setting (:class:`SettingError`), bad input (naming the field) or an
            unknown ``method``.
        RuntimeError
            From cmdstanpy, when Stan's optimizer or sampler fails.
        """
        if method not in FIT_METHODS:
            raise ValueError(f"method must be 'optimize' or 'sample', got {method!r}")
        if sample_options and method != "sample":
            raise ValueError(f"options {sorted(sample_options)} are only used with "
                             "method='sample'")
        self.check_settings()
        fi = self._fit_inputs(X, y, lengths, sample_weight)
        data = self._data_dict(fi.xs, fi.ys, fi.layout, fi.weights)
        model = self.compiled_program()
        self.classes_ = fi.classes
        self.n_features_in_ = fi.layout.n_features
        self.layout_ = fi.layout
        self.mean_, self.scale_ = fi.mean, fi.scale
        self.posterior_ = None
        if method == "sample":
            self.restarts_ = []
            bayes.fit_posterior(self, model, data, **sample_options)
            return self
        runs = self._restarts(model, data, fi.layout)
        best = max(runs, key=lambda run: run["objective"])
        self.params_ = fi.layout.unpack(best["vectors"])
        self.fit_ = best["fit"]
        self.objective_ = best["objective"]
        self.converged_ = best["converged"]
        self.termination_ = best["reason"]
        self.n_iter_ = best["n_iter"]
        self.restarts_ = [{k: v for k, v in run.items() if k not in ("fit", "vectors")}
                          for run in runs]
        if not self.converged_:
            warnings.warn(f"{self._kind} optimizer did not converge (best of {len(runs)} "
                          f"start(s)): {self.termination_}", ConvergenceWarning, stacklevel=2)
        return self

    def _restarts(self, model: Any, data: dict[str, Any], layout: Layout
                  ) -> list[dict[str, Any]]:
        """One optimizer run per random start (seeds spawned from ``random_state``)."""
        runs = []
        with tempfile.TemporaryDirectory(prefix="fldcrf-data-") as folder:
            data_file = write_stan_data(data, folder)      # once for every start
            for r, child in enumerate(np.random.SeedSequence(self.random_state)
                                      .spawn(int(self.n_restarts))):
                rng = np.random.default_rng(child)
                init = layout.pack(layout.random_params(rng, float(self.init_scale)))
                seed = int(rng.integers(1, 2**31 - 1))
                run = self._optimize(model, data_file, init, seed, r)
                run["init"] = init
                runs.append(run)
        return runs

    def _optimize(self, model: Any, data: dict[str, Any] | str, init: dict[str, Any],
                  seed: int, restart: int) -> dict[str, Any]:
        """One run of Stan's optimizer from ``init``: its record (objective, termination,
        iterations, seconds, seed) with the ``CmdStanMLE`` and the parameter vectors."""
        kwargs: dict[str, Any] = {}
        if self.tol_rel_grad is not None:
            kwargs["tol_rel_grad"] = float(self.tol_rel_grad)
        if self.tol_rel_obj is not None:
            kwargs["tol_rel_obj"] = float(self.tol_rel_obj)
        t0 = time.perf_counter()
        from pystanfldcrf.toolchain import quiet_cmdstanpy

        with quiet_cmdstanpy():
            fit = model.optimize(data=data, inits=init, seed=seed, algorithm=self.algorithm,
                                 iter=int(self.max_iter), jacobian=False, sig_figs=17,
                                 require_converged=False, **kwargs)
        seconds = time.perf_counter() - t0
        converged, reason, n_iter, n_evals = termination(
            cmdstanpy_compat.stdout_files(fit)[0])
        vectors, objective = optimum(fit)
        log.info("%s start %d: objective %.6g after %s iterations (%s gradient evaluations, "
                 "%.1f s): %s", self._kind, restart, objective, n_iter, n_evals, seconds,
                 reason)
        return {"restart": restart, "objective": objective, "converged": converged,
                "reason": reason, "n_iter": n_iter, "n_evals": n_evals, "seconds": seconds,
                "seed": seed, "fit": fit, "vectors": vectors}

    # =============================================================== inference
    def _proba(self, xs: list[np.ndarray], mode: str, interval: float | None) -> Any:
        """Per-sequence probabilities at ``params_``, or posterior means (and credible
        bounds with ``interval``) after sampling."""
        if mode not in PROBA_MODES:
            raise ValueError(f"mode must be one of {PROBA_MODES}, got {mode!r}")
        if getattr(self, "posterior_", None) is not None:
            mean, lo, hi = self.posterior_.proba(
                lambda p, x: self._proba_one(p, x, mode), xs, interval)
            return mean if interval is None else (mean, lo, hi)
        if interval is not None:
            raise ValueError("credible intervals need a sampled model (fit(..., "
                             "method='sample'))")
        return self._proba_many(self.params_, xs, mode)

    def predict_proba(self, X: Any, lengths: Any = None, mode: str = "filter",
                      interval: float | None = None) -> Any:
        """Label probabilities per frame, per sequence in X's container.

        Parameters
        ----------
        X, lengths
            As for :meth:`fit`.
        mode : {"filter", "smooth"}
            ``"filter"``: P(y_t | x_1..x_t) (online); ``"smooth"``: P(y_t | x_1..x_T).
        interval : float, optional
            After ``fit(..., method="sample")``: the mass of equal-tailed credible bounds
            (e.g. 0.9) to return with the posterior means.

        Returns
        -------
        probabilities
            Per sequence (T_i, K) (FLDCRF) or a list of L arrays (T_i, K_l)
            (MultiLabelFLDCRF), in the container of ``X``; with ``interval`` a tuple
            (mean, lower, upper).

        Raises
        ------
        RuntimeError
            When the model is not fitted.
        ValueError
            On bad input (wrong number of features, non-finite values) or ``mode``.
        """
        xs, kind = self._transform(X, lengths)
        out = self._proba(xs, mode, interval)
        if interval is None:
            return self._restore_proba(out, kind)
        return tuple(self._restore_proba(part, kind) for part in out)

    def predict(self, X: Any, lengths: Any = None, mode: str = "filter") -> Any:
        """Most probable label per frame (argmax of :meth:`predict_proba`).

        Parameters
        ----------
        X, lengths, mode
            As for :meth:`predict_proba`.

        Returns
        -------
        labels
            ``classes_`` values per frame, in the container of ``X``.

        Raises
        ------
        RuntimeError
            When the model is not fitted.
        """
        xs, kind = self._transform(X, lengths)
        return restore_container([self._labels_of(p) for p in self._proba(xs, mode, None)],
                                 kind)

    def decode(self, X: Any, lengths: Any = None) -> Any:
        """Labels of the most probable hidden path (Viterbi at ``params_``; on a sampled
        model ``params_`` is the highest-density draw).

        Parameters
        ----------
        X, lengths
            As for :meth:`fit`.

        Returns
        -------
        labels
            The ``classes_`` value of each frame's state on that path (same container as
            ``X``).

        Raises
        ------
        RuntimeError
            If called before :meth:`fit` or :meth:`load`.
        """
        xs, kind = self._transform(X, lengths)
        return restore_container([self._decode_one(x) for x in xs], kind)

    def score(self, X: Any, y: Any, lengths: Any = None, sample_weight: Any = None) -> float:
        """sum_n w_n log P(y_n | x_n) in nats (no prior).

        Parameters
        ----------
        X, y, lengths, sample_weight
            As for :meth:`fit` (w_n = 1 by default).

        Returns
        -------
        float
            The weighted conditional log-likelihood.

        Raises
        ------
        RuntimeError
            When the model is not fitted.
        ValueError
            On labels not seen in training or bad weights.
        """
        xs, _ = self._transform(X, lengths)
        per_seq = self._log_likelihoods(xs, self._label_indices(y, [len(x) for x in xs]))
        if sample_weight is None:
            return float(per_seq.sum())
        w = check_sample_weight(sample_weight, len(xs))
        return float(per_seq[w > 0] @ w[w > 0])

    def objective(self, X: Any, y: Any, lengths: Any = None, sample_weight: Any = None
                  ) -> float:
        """The training objective at the fitted parameters: score - prior penalty."""
        return self.score(X, y, lengths, sample_weight) + log_prior(self.params_,
                                                                    self._sigma2())

    # ============================================================= persistence
    def save(self, path: str | os.PathLike[str], *,
             metadata: dict[str, Any] | None = None) -> None:
        """Write the fitted model to a versioned JSON file (atomically).

        A model fitted with ``method="sample"`` is saved at its highest-density draw only
        (with a warning).

        Parameters
        ----------
        path : str or path-like
            The file to write.
        metadata : dict, optional
            JSON-able data stored beside the model (e.g. the column names of a table); it
            comes back as ``metadata_`` from :meth:`load`.

        Raises
        ------
        RuntimeError
            When the model is not fitted.
        ValueError
            When ``metadata`` is not a dict.
        TypeError
            When a setting cannot be stored as JSON.
        """
        self._check_fitted()
        if getattr(self, "posterior_", None) is not None:
            warnings.warn(f"saving a sampled {self._kind} keeps only its highest-density "
                          "draw; the posterior draws (idata_) are not written", stacklevel=2)
        if metadata is not None and not isinstance(metadata, dict):
            raise ValueError(f"metadata must be a dict, got {type(metadata).__name__}")
        doc = {
            "format": self._format,
            "version": FORMAT_VERSION,
            "settings": self.get_params(),
            **self._classes_doc(),
            "n_features": int(self.n_features_in_),
            "n_states": list(self.layout_.n_states),
            "layer_inputs": [list(c) for c in self.layout_.layer_inputs],
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "params": dict(self.layout_.pack(self.params_).items()),
            "objective": self.objective_,
            "converged": bool(self.converged_),
            "termination": self.termination_,
            "n_iter": self.n_iter_,
            "metadata": metadata or {},
        }
        atomic.write_json(path, doc, default=_jsonable)

    @classmethod
    def _read_model_file(cls, path: str | os.PathLike[str]) -> dict[str, Any]:
        """The JSON document of a model file of this class (ValueError otherwise)."""
        what = f"{cls._a_kind} model file"
        try:
            doc = json.loads(Path(path).read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not {what} (not UTF-8 JSON text)") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not {what} (truncated or not JSON: {exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != cls._format:
            found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            other = _FORMATS.get(found) if isinstance(found, str) else None
            hint = f"; it is a {other} model: use {other}.load" if other else ""
            raise ValueError(f"{path}: not {what} (format {found!r}, expected "
                             f"{cls._format!r}{hint})")
        version = doc.get("version")
        if isinstance(version, int) and version > FORMAT_VERSION:
            raise ValueError(f"{path}: model file version {version} was written by a newer "
                             f"pystanfldcrf; this library reads version {FORMAT_VERSION} "
                             "(upgrade pystanfldcrf)")
        if version != FORMAT_VERSION:
            raise ValueError(f"{path}: model file version {version!r} is not supported "
                             f"(this library reads version {FORMAT_VERSION})")
        return doc

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Any:
        """Read a model written by :meth:`save` (``fit_`` is None after loading).

        Parameters
        ----------
        path : str or path-like
            A file written by :meth:`save`.

        Returns
        -------
        estimator
            The fitted model, with ``metadata_``.

        Raises
        ------
        ValueError
            When the file is not such a model file or is damaged (naming the field).
        OSError
            When it cannot be read.
        """
        doc = cls._read_model_file(path)
        field = "?"
        try:
            field = "settings"
            settings = dict(doc["settings"])
            if isinstance(settings.get("sigma2"), dict):
                settings["sigma2"] = {k: float(v) for k, v in settings["sigma2"].items()}
            m = cls(**settings)
            m.check_settings()
            field = "classes"
            classes = m._classes_from_doc(doc)
            field = "n_states"
            n_states = tuple(int(n) for n in doc["n_states"])
            layout = m._build_layout(classes, n_states, len(n_states), int(doc["n_features"]),
                                     tuple(tuple(int(c) for c in cols)
                                           for cols in doc["layer_inputs"]))
            m.classes_ = classes
            m.n_features_in_ = layout.n_features
            m.layout_ = layout
            for field in ("mean", "scale"):
                arr = np.asarray(doc[field], dtype=float)
                if arr.shape != (layout.n_features,) or not np.all(np.isfinite(arr)):
                    raise ValueError(f"expected {layout.n_features} finite numbers")
                setattr(m, f"{field}_", arr)
            field = "params"
            m.params_ = layout.unpack(doc["params"])
            if not all(np.all(np.isfinite(np.asarray(v, dtype=float)))
                       for v in doc["params"].values()):
                raise ValueError("non-finite parameter values")
            field = "objective"
            m.objective_ = doc["objective"]
            m.converged_ = bool(doc["converged"])
            m.termination_ = doc["termination"]
            m.n_iter_ = doc["n_iter"]
        except KeyError as exc:
            raise ValueError(f"{path}: damaged {cls._kind} model file: field "
                             f"{exc.args[0]!r} is missing") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: damaged {cls._kind} model file: field {field!r}: "
                             f"{exc}") from None
        m.fit_ = None
        m.restarts_ = []
        m.metadata_ = doc.get("metadata") or {}
        return m


def encode_labels(labels: np.ndarray, classes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(indices of ``labels`` in the sorted ``classes``, mask of labels not in classes)."""
    idx = np.clip(np.searchsorted(classes, labels), 0, len(classes) - 1)
    return idx, classes[idx] != labels

