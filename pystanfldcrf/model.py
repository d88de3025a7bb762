"""The FLDCRF estimator: Stan (BFGS through cmdstanpy) for training, numpy for inference.

    from pystanfldcrf import FLDCRF
    m = FLDCRF(n_layers=2, n_states=3, partition="full", sigma2=1.0, standardize=True,
               algorithm="bfgs", n_restarts=1, random_state=0).fit(X, y)
    m.predict_proba(X, mode="filter")      # P(y_t | x_1..x_t) per sequence, (T_i, K)

Definitions: docs/fldcrf-model.md. The Stan program is ``stan/fldcrf.stan`` (its
likelihood and analytic gradient in the user header ``stan/fldcrf_likelihood.hpp``;
``stan/fldcrf_reference.stan`` is the same density in plain Stan);
:meth:`FLDCRF.stan_data` gives the exact data dict it receives.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf import atomic, inference
from pystanfldcrf.sequences import as_label_sequences, as_sequences, restore_container
from pystanfldcrf.structure import PARAM_GROUPS, Layout

__all__ = ["FLDCRF", "ConvergenceWarning", "FORMAT", "FORMAT_VERSION"]

log = logging.getLogger(__name__)

FORMAT = "pystanfldcrf.FLDCRF"
FORMAT_VERSION = 1
ALGORITHMS = ("bfgs", "lbfgs")
MODES = ("filter", "smooth")


def _jsonable(value: Any) -> Any:
    """numpy scalars/arrays in settings (e.g. random_state=np.int64(3)) as plain JSON."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in an FLDCRF model file")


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


def weighted_standardization(sequences: list[np.ndarray], weights: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the frames, each frame weighted by its sequence's
    weight (so a weight of 2 standardises like a duplicated sequence)."""
    raw = np.concatenate(sequences)
    fw = np.repeat(weights, [len(s) for s in sequences])
    mean = np.average(raw, axis=0, weights=fw)
    scale = np.sqrt(np.average((raw - mean) ** 2, axis=0, weights=fw))
    return mean, np.where(scale > 0, scale, 1.0)


def _check_int(value: Any, name: str, minimum: int = 1) -> None:
    """ValueError naming ``name`` unless ``value`` is an integer >= ``minimum``."""
    integral = (isinstance(value, (int, np.integer)) and not isinstance(value, bool)) or (
        isinstance(value, float) and value.is_integer())
    if not integral or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def check_common_settings(model: Any) -> None:
    """Checks shared by the single- and multi-label estimators: integer counts, positive
    tolerances and grain size, a positive starting scale."""
    _check_int(model.n_layers, "n_layers")
    _check_int(model.n_restarts, "n_restarts")
    _check_int(model.max_iter, "max_iter")
    if model.grainsize is not None:
        _check_int(model.grainsize, "grainsize")
    for name in ("tol_rel_grad", "tol_rel_obj"):
        value = getattr(model, name)
        if value is None:
            continue
        try:
            ok = math.isfinite(float(value)) and float(value) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"{name} must be a positive finite number (None: Stan's "
                             f"default), got {value!r}")
    try:
        scale_ok = math.isfinite(float(model.init_scale)) and float(model.init_scale) > 0
    except (TypeError, ValueError):
        scale_ok = False
    if not scale_ok:
        raise ValueError(f"init_scale must be a positive finite number, got "
                         f"{model.init_scale!r}")


def write_stan_data(data: dict[str, Any], folder: str | os.PathLike[str]) -> str:
    """Write a Stan data dict as JSON into ``folder``; returns the file's path.

    cmdstanpy accepts a data file in place of a dict; its own writer (stanio) encodes
    nested lists number by number in Python, which took most of a small fit's wall time
    (about 2 s for 15,000 x 29 frames), while the standard library's C encoder takes a
    fraction of that. Floats are written with repr, so values round-trip exactly.
    """
    doc = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in data.items()}
    path = os.path.join(os.fspath(folder), "data.json")
    with open(path, "w") as fh:
        fh.write(json.dumps(doc))
    return path


class ConvergenceWarning(UserWarning):
    """The optimizer stopped without its convergence test passing."""


def _stan_file(program: str = "fldcrf") -> Path:
    from pystanfldcrf.toolchain import stan_dir
    return stan_dir() / f"{program}.stan"


def _compiled_model(program: str = "fldcrf") -> Any:
    """The compiled single-label program: ``fldcrf`` (the C++ likelihood with its
    analytic gradient) or ``fldcrf_reference`` (the forward algorithm in Stan)."""
    from pystanfldcrf.toolchain import compile as compile_stan
    return compile_stan(_stan_file(program))


def _termination(stdout_file: str | None) -> tuple[bool, str, int | None, int | None]:
    """(converged, reason, iterations, gradient evaluations) from CmdStan's console."""
    if not stdout_file or not os.path.exists(stdout_file):
        return False, "no optimizer output", None, None
    text = Path(stdout_file).read_text(errors="replace")
    reason = "optimizer output has no termination message"
    m = re.search(r"Optimization terminated (normally|with error):\s*\n\s*(.+)", text)
    if m:
        reason = m.group(2).strip()
    converged = reason.startswith("Convergence detected")
    n_iter = n_evals = None
    for line in text.splitlines():
        tok = line.split()
        if len(tok) >= 7 and tok[0].isdigit():
            try:
                float(tok[1])
                n_iter, n_evals = int(tok[0]), int(tok[6])
            except ValueError:
                continue
    return converged, reason, n_iter, n_evals


class FLDCRF:
    """Factored Latent-Dynamic CRF (Neogi et al.), single-label model.

    Parameters
    ----------
    n_layers : number of hidden layers L (>= 1).
    n_states : hidden states per label, one int for every layer or a list (one per layer).
        ``n_layers=1, n_states=1`` is a linear-chain CRF, ``n_layers=1, n_states>1`` an
        LDCRF.
    partition : ``"full"`` (the paper's Z over every joint state; deficient, label
        probabilities are normalised over labels) or ``"consistent"`` (Z over the
        label-consistent joint states only).
    sigma2 : prior variance of the Gaussian prior, one float or a dict per parameter group
        (``"emission"``, ``"bias"``, ``"transition"``, ``"influence"``; missing groups 1.0).
    standardize : z-score inputs with training means/standard deviations (stored in the
        model; ``params_`` then refer to standardised inputs).
    algorithm : ``"bfgs"`` (the paper's) or ``"lbfgs"`` (Stan's optimizers).
    n_restarts : random starts; the one with the best objective is kept.
    random_state : seed of the random starts and of Stan.
    layer_inputs : optional list (one per layer) of feature column indices seen by that
        layer (the paper's interaction variant); default all columns for every layer.
    init_scale : standard deviation of the random starting parameters (all-zero starts
        leave the hidden states of a label symmetric).
    max_iter : optimizer iteration limit.
    tol_rel_grad, tol_rel_obj : Stan's relative convergence tolerances (None = Stan's
        defaults, 1e7 and 1e4, in units of machine epsilon).
    grainsize : reduce_sum grain in sequences (None: all sequences in one task; the
        default build runs reduce_sum serially, see reports/performance.md).

    Attributes (after fit)
    ----------------------
    classes_ : sorted labels; state s of layer l has label ``classes_[s // N_l]``.
    params_ : {"emission": [W_l], "bias": [b_l], "transition": [A_l],
        "influence": {(l, m): B_lm}} (see :mod:`pystanfldcrf.structure`).
    mean_, scale_ : input standardisation (zeros/ones with ``standardize=False``).
    fit_ : the cmdstanpy ``CmdStanMLE`` of the best start (None after :meth:`load`).
    objective_ : its objective (Stan's lp__: log-likelihood minus the prior penalty).
    converged_, termination_, n_iter_ : whether Stan's convergence test passed, its
        termination message and the iteration count (a :class:`ConvergenceWarning` is
        issued when the kept start did not converge).
    restarts_ : one record per start (objective, convergence, seed, initial values).
    layout_ : the :class:`~pystanfldcrf.structure.Layout` (sizes, input columns).
    """

    #: the Stan program fit() runs (a subclass may use "fldcrf_reference", the same log
    #: density computed by a forward algorithm written in Stan: benchmarks and tests)
    _program = "fldcrf"

    def __new__(cls, *args: Any, multilabel: bool = False, **kwargs: Any) -> FLDCRF:
        """``FLDCRF(..., multilabel=True)`` builds the multi-label model (one label per
        layer), :class:`pystanfldcrf.multilabel.MultiLabelFLDCRF`."""
        if multilabel and cls is FLDCRF:
            from pystanfldcrf.multilabel import MultiLabelFLDCRF
            return super().__new__(MultiLabelFLDCRF)
        return super().__new__(cls)

    def __init__(self, n_layers: int = 2, n_states: int | list[int] = 3,
                 partition: str = "full", sigma2: float | dict[str, float] = 1.0,
                 standardize: bool = True, algorithm: str = "bfgs", n_restarts: int = 1,
                 random_state: int | None = 0, layer_inputs: list[list[int]] | None = None,
                 init_scale: float = 0.1, max_iter: int = 2000,
                 tol_rel_grad: float | None = None, tol_rel_obj: float | None = None,
                 grainsize: int | None = None, multilabel: bool = False) -> None:
        self.n_layers = n_layers
        self.n_states = n_states
        self.partition = partition
        self.sigma2 = sigma2
        self.standardize = standardize
        self.algorithm = algorithm
        self.n_restarts = n_restarts
        self.random_state = random_state
        self.layer_inputs = layer_inputs
        self.init_scale = init_scale
        self.max_iter = max_iter
        self.tol_rel_grad = tol_rel_grad
        self.tol_rel_obj = tol_rel_obj
        self.grainsize = grainsize

    # --------------------------------------------------------------- settings
    def _check_settings(self) -> None:
        check_common_settings(self)
        if self.partition not in inference.PARTITIONS:
            raise ValueError(f"partition must be one of {inference.PARTITIONS}, got "
                             f"{self.partition!r}")
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if int(self.n_restarts) < 1:
            raise ValueError(f"n_restarts must be >= 1, got {self.n_restarts}")
        if not (float(self.init_scale) > 0):
            raise ValueError(f"init_scale must be > 0, got {self.init_scale}")
        if int(self.max_iter) < 1:
            raise ValueError(f"max_iter must be >= 1, got {self.max_iter}")
        self._sigma2()

    def _sigma2(self) -> dict[str, float]:
        if isinstance(self.sigma2, dict):
            unknown = set(self.sigma2) - set(PARAM_GROUPS)
            if unknown:
                raise ValueError(f"sigma2 has unknown parameter groups {sorted(unknown)}; "
                                 f"known: {list(PARAM_GROUPS)}")
            raw = {g: self.sigma2.get(g, 1.0) for g in PARAM_GROUPS}
        else:
            raw = {g: self.sigma2 for g in PARAM_GROUPS}
        out = {}
        for g, v in raw.items():
            try:
                out[g] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"sigma2[{g!r}] must be a positive finite number, got "
                                 f"{v!r}") from None
        for g, v in out.items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"sigma2[{g!r}] must be a positive finite number, got {v}")
        return out

    def _check_fitted(self) -> None:
        if not hasattr(self, "params_"):
            raise RuntimeError("this FLDCRF is not fitted yet: call fit(X, y) first")

    # ----------------------------------------------------------------- data
    def _prepare_fit_data(self, X: Any, y: Any, lengths: Any, sample_weight: Any = None
                          ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray,
                                     np.ndarray, Layout]:
        seqs = as_sequences(X, lengths)
        labels = as_label_sequences(y, seqs.lengths)
        weights = check_sample_weight(sample_weight, len(seqs.sequences))
        classes = np.unique(np.concatenate(labels))
        if len(classes) < 2:
            raise ValueError(f"y has {len(classes)} distinct label(s) ({classes.tolist()}); "
                             "an FLDCRF needs at least 2")
        raw = np.concatenate(seqs.sequences)
        if self.standardize:
            mean, scale = weighted_standardization(seqs.sequences, weights)
        else:
            mean, scale = np.zeros(raw.shape[1]), np.ones(raw.shape[1])
        xs = [(s - mean) / scale for s in seqs.sequences]
        ys = [np.searchsorted(classes, v) for v in labels]
        layout = Layout.build(len(classes), self.n_states, int(self.n_layers), raw.shape[1],
                              self.layer_inputs)
        return xs, ys, classes, mean, scale, layout

    def _transform(self, X: Any, lengths: Any) -> tuple[list[np.ndarray], str]:
        self._check_fitted()
        seqs = as_sequences(X, lengths, n_features=self.n_features_in_)
        return [(s - self.mean_) / self.scale_ for s in seqs.sequences], seqs.kind

    def _label_indices(self, y: Any, lengths: list[int]) -> list[np.ndarray]:
        labels = as_label_sequences(y, lengths)
        out = []
        for i, v in enumerate(labels):
            idx = np.searchsorted(self.classes_, v)
            idx = np.clip(idx, 0, len(self.classes_) - 1)
            bad = self.classes_[idx] != v
            if np.any(bad):
                raise ValueError(f"y[{i}] has labels not seen in training: "
                                 f"{np.unique(v[bad]).tolist()} (known: "
                                 f"{self.classes_.tolist()})")
            out.append(idx)
        return out

    def _data_dict(self, xs: list[np.ndarray], ys: list[np.ndarray], layout: Layout,
                   sample_weight: Any = None) -> dict[str, Any]:
        inputs = [c + 1 for cols in layout.layer_inputs for c in cols]
        sig = self._sigma2()
        n_seq = len(xs)
        grain = n_seq if self.grainsize is None else max(1, int(self.grainsize))
        return {
            "L": layout.n_layers,
            "K": layout.n_labels,
            "N": list(layout.n_states),
            "D": layout.n_features,
            "n_seq": n_seq,
            "T": [len(x) for x in xs],
            "F": int(sum(len(x) for x in xs)),
            "X": np.concatenate(xs).tolist(),
            "y": (np.concatenate(ys) + 1).astype(int).tolist(),
            "n_inputs": [len(c) for c in layout.layer_inputs],
            "inputs": inputs,
            "partition": 1 if self.partition == "full" else 2,
            "sigma2": [sig[g] for g in PARAM_GROUPS],
            "grainsize": grain,
            "seq_weight": check_sample_weight(sample_weight, n_seq).tolist(),
        }

    def stan_data(self, X: Any, y: Any, lengths: Any = None,
                  sample_weight: Any = None) -> dict[str, Any]:
        """The exact (JSON-able) data dict the Stan program gets for (X, y).

        A fitted model uses its training classes and standardisation; an unfitted one
        derives them from (X, y) (and ``sample_weight``) exactly as :meth:`fit` does.
        """
        self._check_settings()
        if hasattr(self, "params_"):
            xs, _ = self._transform(X, lengths)
            ys = self._label_indices(y, [len(x) for x in xs])
            return self._data_dict(xs, ys, self.layout_, sample_weight)
        xs, ys, _, _, _, layout = self._prepare_fit_data(X, y, lengths, sample_weight)
        return self._data_dict(xs, ys, layout, sample_weight)

    # ------------------------------------------------------------------ fit
    def fit(self, X: Any, y: Any, lengths: Any = None, method: str = "optimize", *,
            sample_weight: Any = None, **sample_options: Any) -> FLDCRF:
        """Maximise sum_n w_n log P(y_n | x_n) - prior with Stan's optimizer.

        ``sample_weight``: one weight w_n >= 0 per sequence (default all 1; a weight of 2
        is the same as the sequence given twice, standardisation included).
        ``method="sample"`` runs NUTS instead (:func:`pystanfldcrf.bayes.fit_posterior`:
        chains, iter_warmup, iter_sampling, seed, ... as ``sample_options``).
        """
        if method == "sample":
            from pystanfldcrf import bayes
            return bayes.sample_fldcrf(self, X, y, lengths, sample_weight=sample_weight,
                                       **sample_options)
        if method != "optimize" or sample_options:
            raise ValueError(f"method must be 'optimize' or 'sample' (sample options only "
                             f"with 'sample'), got {method!r} {sorted(sample_options)}")
        self.posterior_ = None
        self._check_settings()
        xs, ys, classes, mean, scale, layout = self._prepare_fit_data(X, y, lengths,
                                                                      sample_weight)
        data = self._data_dict(xs, ys, layout, sample_weight)
        model = _compiled_model(self._program)
        seq = np.random.SeedSequence(self.random_state)
        runs = []
        with tempfile.TemporaryDirectory(prefix="fldcrf-data-") as folder:
            data_file = write_stan_data(data, folder)      # once for every start
            for r, child in enumerate(seq.spawn(int(self.n_restarts))):
                rng = np.random.default_rng(child)
                init = layout.pack(layout.random_params(rng, float(self.init_scale)))
                seed = int(rng.integers(1, 2**31 - 1))
                run = self._optimize(model, data_file, init, seed, r)
                run["init"] = init
                runs.append(run)
        best = max(runs, key=lambda run: run["objective"])
        self.classes_ = classes
        self.n_features_in_ = layout.n_features
        self.layout_ = layout
        self.mean_, self.scale_ = mean, scale
        self.params_ = layout.unpack(best["vectors"])
        self.fit_ = best["fit"]
        self.objective_ = best["objective"]
        self.converged_ = best["converged"]
        self.termination_ = best["reason"]
        self.n_iter_ = best["n_iter"]
        self.restarts_ = [{k: v for k, v in run.items() if k not in ("fit", "vectors")}
                          for run in runs]
        if not self.converged_:
            warnings.warn(f"FLDCRF optimizer did not converge (best of {len(runs)} "
                          f"start(s)): {self.termination_}", ConvergenceWarning, stacklevel=2)
        return self

    def _optimize(self, model: Any, data: dict[str, Any] | str, init: dict[str, Any],
                  seed: int, restart: int) -> dict[str, Any]:
        kwargs: dict[str, Any] = {}
        if self.tol_rel_grad is not None:
            kwargs["tol_rel_grad"] = float(self.tol_rel_grad)
        if self.tol_rel_obj is not None:
            kwargs["tol_rel_obj"] = float(self.tol_rel_obj)
        t0 = time.perf_counter()
        fit = model.optimize(data=data, inits=init, seed=seed, algorithm=self.algorithm,
                             iter=int(self.max_iter), jacobian=False, sig_figs=17,
                             require_converged=False, **kwargs)
        seconds = time.perf_counter() - t0
        converged, reason, n_iter, n_evals = _termination(fit.runset.stdout_files[0])
        values = fit.stan_variables()
        vectors = {g: np.atleast_1d(np.asarray(values.get(g, []), dtype=float)).ravel()
                   for g in PARAM_GROUPS}  # zero-size vectors (L = 1: no influence) are absent
        objective = float(fit.optimized_params_dict["lp__"])
        log.info("FLDCRF start %d: objective %.6g after %s iterations (%s gradient "
                 "evaluations, %.1f s): %s", restart, objective, n_iter, n_evals, seconds,
                 reason)
        return {"restart": restart, "objective": objective, "converged": converged,
                "reason": reason, "n_iter": n_iter, "n_evals": n_evals, "seconds": seconds,
                "seed": seed, "fit": fit, "vectors": vectors}

    # ------------------------------------------------------------ inference
    def predict_proba(self, X: Any, lengths: Any = None, mode: str = "filter",
                      interval: float | None = None) -> Any:
        """Label probabilities per frame, (T_i, K) per sequence in X's container.

        ``mode="filter"``: P(y_t | x_1..x_t) (online); ``"smooth"``: P(y_t | x_1..x_T).
        After ``fit(..., method="sample")``: posterior means; ``interval=0.9`` returns
        (mean, lower, upper) credible bounds per frame (:mod:`pystanfldcrf.bayes`).
        """
        if getattr(self, "posterior_", None) is not None or interval is not None:
            from pystanfldcrf import bayes
            return bayes.predict_proba(self, X, lengths, mode=mode, interval=interval)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        xs, kind = self._transform(X, lengths)
        out = inference.batch_proba(self.params_, self.layout_, xs, self.partition, mode)
        return restore_container(out, kind)

    def predict(self, X: Any, lengths: Any = None, mode: str = "filter"
                ) -> list[np.ndarray] | np.ndarray:
        """Most probable label per frame (argmax of :meth:`predict_proba`)."""
        proba = self.predict_proba(X, lengths, mode=mode)
        if isinstance(proba, list):
            return [self.classes_[np.argmax(p, axis=-1)] for p in proba]
        return self.classes_[np.argmax(proba, axis=-1)]

    def decode(self, X: Any, lengths: Any = None) -> list[np.ndarray] | np.ndarray:
        """Labels of the most probable label-consistent hidden path (Viterbi)."""
        xs, kind = self._transform(X, lengths)
        out = [self.classes_[inference.viterbi(self.params_, self.layout_, x)[0]] for x in xs]
        return restore_container(out, kind)

    def score(self, X: Any, y: Any, lengths: Any = None, sample_weight: Any = None) -> float:
        """sum_n w_n log P(y_n | x_n) in nats (no prior; w_n = 1 by default)."""
        xs, _ = self._transform(X, lengths)
        ys = self._label_indices(y, [len(x) for x in xs])
        per_seq = inference.batch_log_likelihood(self.params_, self.layout_, xs, ys,
                                                 self.partition)
        if sample_weight is None:
            return float(per_seq.sum())
        w = check_sample_weight(sample_weight, len(xs))
        return float(per_seq[w > 0] @ w[w > 0])

    def objective(self, X: Any, y: Any, lengths: Any = None, sample_weight: Any = None
                  ) -> float:
        """The training objective at the fitted parameters: score - prior penalty."""
        return (self.score(X, y, lengths, sample_weight)
                + inference.log_prior(self.params_, self._sigma2()))

    def online_filter(self) -> inference.StreamingFilter:
        """A streaming filter: ``f.update(x_t) -> (K,)`` per raw frame, ``f.reset()``."""
        self._check_fitted()
        return inference.StreamingFilter(self.params_, self.layout_, self.partition,
                                         mean=self.mean_, scale=self.scale_)

    # ---------------------------------------------------------- persistence
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        keys = ["n_layers", "n_states", "partition", "sigma2", "standardize", "algorithm",
                "n_restarts", "random_state", "layer_inputs", "init_scale", "max_iter",
                "tol_rel_grad", "tol_rel_obj", "grainsize"]
        return {k: getattr(self, k) for k in keys}

    def set_params(self, **params: Any) -> FLDCRF:
        valid = self.get_params()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(f"unknown FLDCRF setting {k!r}")
            setattr(self, k, v)
        return self

    def save(self, path: str | os.PathLike[str], *,
             metadata: dict[str, Any] | None = None) -> None:
        """Write the fitted model to a versioned JSON file (atomically).

        ``metadata`` (JSON-able, e.g. the column names of a table) is stored beside the
        model and comes back as ``metadata_`` from :meth:`load`. A model fitted with
        ``method="sample"`` is saved at its highest-density draw only (with a warning).
        """
        self._check_fitted()
        if getattr(self, "posterior_", None) is not None:
            warnings.warn("saving a sampled FLDCRF keeps only its highest-density draw; "
                          "the posterior draws (idata_) are not written", stacklevel=2)
        if metadata is not None and not isinstance(metadata, dict):
            raise ValueError(f"metadata must be a dict, got {type(metadata).__name__}")
        classes = self.classes_
        doc = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "settings": self.get_params(),
            "classes": classes.tolist(),
            "classes_dtype": classes.dtype.str,
            "n_features": int(self.n_features_in_),
            "n_states": list(self.layout_.n_states),
            "layer_inputs": [list(c) for c in self.layout_.layer_inputs],
            "mean": self.mean_.tolist(),
            "scale": self.scale_.tolist(),
            "params": {g: v for g, v in self.layout_.pack(self.params_).items()},
            "objective": self.objective_,
            "converged": bool(self.converged_),
            "termination": self.termination_,
            "n_iter": self.n_iter_,
            "metadata": metadata or {},
        }
        atomic.write_json(path, doc, default=_jsonable)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> FLDCRF:
        """Read a model written by :meth:`save` (``fit_`` is None after loading)."""
        try:
            doc = json.loads(Path(path).read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not an FLDCRF model file (not UTF-8 JSON text)") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not an FLDCRF model file (truncated or not JSON: "
                             f"{exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            raise ValueError(f"{path}: not an FLDCRF model file (format {found!r}, expected "
                             f"{FORMAT!r})")
        version = doc.get("version")
        if isinstance(version, int) and version > FORMAT_VERSION:
            raise ValueError(f"{path}: model file version {version} was written by a newer "
                             f"pystanfldcrf; this library reads version {FORMAT_VERSION} "
                             "(upgrade pystanfldcrf)")
        if version != FORMAT_VERSION:
            raise ValueError(f"{path}: model file version {version!r} is not supported "
                             f"(this library reads version {FORMAT_VERSION})")
        field = "?"
        try:
            field = "settings"
            settings = dict(doc["settings"])
            if isinstance(settings.get("sigma2"), dict):
                settings["sigma2"] = {k: float(v) for k, v in settings["sigma2"].items()}
            m = cls(**settings)
            m._check_settings()
            field = "classes"
            classes = np.asarray(doc["classes"], dtype=np.dtype(doc["classes_dtype"]))
            if classes.ndim != 1 or len(classes) < 2 or len(np.unique(classes)) != len(classes):
                raise ValueError("expected at least 2 distinct labels")
            field = "n_states"
            layout = Layout(len(classes), tuple(int(n) for n in doc["n_states"]),
                            int(doc["n_features"]),
                            tuple(tuple(int(c) for c in cols) for cols in doc["layer_inputs"]))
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
            raise ValueError(f"{path}: damaged FLDCRF model file: field {exc.args[0]!r} is "
                             "missing") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: damaged FLDCRF model file: field {field!r}: {exc}"
                             ) from None
        m.fit_ = None
        m.restarts_ = []
        m.metadata_ = doc.get("metadata") or {}
        return m

    def __repr__(self) -> str:
        return (f"FLDCRF(n_layers={self.n_layers}, n_states={self.n_states}, "
                f"partition={self.partition!r}, sigma2={self.sigma2!r}, "
                f"algorithm={self.algorithm!r}, n_restarts={self.n_restarts})")
