"""The FLDCRF estimator: Stan (BFGS through cmdstanpy) for training, numpy for inference.

    from pystanfldcrf import FLDCRF
    m = FLDCRF(n_layers=2, n_states=3, partition="full", sigma2=1.0, standardize=True,
               algorithm="bfgs", n_restarts=1, random_state=0).fit(X, y)
    m.predict_proba(X, mode="filter")      # P(y_t | x_1..x_t) per sequence, (T_i, K)

Definitions: docs/fldcrf-model.md. The Stan program is ``stan/fldcrf.stan`` (its
likelihood and analytic gradient in the user header ``stan/fldcrf_likelihood.hpp``;
``stan/fldcrf_reference.stan`` is the same density in plain Stan);
:meth:`FLDCRF.stan_data` gives the exact data dict it receives. Settings, training,
sampling and model files are those of :class:`pystanfldcrf.estimator.FLDCRFEstimator`;
this module holds what is particular to one label shared by all layers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pystanfldcrf import inference
from pystanfldcrf.estimator import (
    FORMAT_VERSION,
    ConvergenceWarning,
    FLDCRFEstimator,
    encode_labels,
)
from pystanfldcrf.sequences import as_label_sequences
from pystanfldcrf.structure import Layout

__all__ = ["FLDCRF", "ConvergenceWarning", "FORMAT", "FORMAT_VERSION"]

FORMAT = "pystanfldcrf.FLDCRF"


class FLDCRF(FLDCRFEstimator):
    """Factored Latent-Dynamic CRF (Neogi et al.), single-label model.

    Parameters
    ----------
    n_layers : int, default 2
        Number of hidden layers L (>= 1).
    n_states : int or list of int, default 3
        Hidden states per label, one int for every layer or a list (one per layer).
        ``n_layers=1, n_states=1`` is a linear-chain CRF, ``n_layers=1, n_states>1`` an
        LDCRF.
    partition : {"full", "consistent"}, default "full"
        ``"full"``: the paper's Z over every joint state (deficient; label probabilities
        are normalised over labels); ``"consistent"``: Z over the label-consistent joint
        states only.
    sigma2 : float or dict, default 1.0
        Prior variance of the Gaussian prior, one float or a dict per parameter group
        (``"emission"``, ``"bias"``, ``"transition"``, ``"influence"``; missing groups 1.0).
    standardize : bool, default True
        z-score inputs with training means/standard deviations (stored in the model;
        ``params_`` then refer to standardised inputs).
    algorithm : {"bfgs", "lbfgs"}, default "bfgs"
        Stan's optimizer (BFGS is the paper's).
    n_restarts : int, default 1
        Random starts; the one with the best objective is kept.
    random_state : int or None, default 0
        Seed of the random starts and of Stan.
    layer_inputs : list of list of int, optional
        Per layer the feature column indices it sees (the paper's interaction variant);
        default all columns for every layer.
    init_scale : float, default 0.1
        Standard deviation of the random starting parameters (all-zero starts leave the
        hidden states of a label symmetric).
    max_iter : int, default 2000
        Optimizer iteration limit.
    tol_rel_grad, tol_rel_obj : float, optional
        Stan's relative convergence tolerances (None: Stan's defaults, 1e7 and 1e4, in
        units of machine epsilon).
    grainsize : int, optional
        reduce_sum grain in sequences (None: all sequences in one task; the default build
        runs reduce_sum serially, see reports/performance.md).
    n_threads : int, optional
        Threads one fit's log density and gradient run on (the sequences are shared by
        the threads; the result is the same to the last bit for any number). None:
        $PYSTANFLDCRF_THREADS, else every core this process may use; the nested
        protocol's workers divide the cores between them.

    Attributes
    ----------
    classes_ : ndarray
        Sorted labels; state s of layer l has label ``classes_[s // N_l]``.
    params_ : dict
        ``{"emission": [W_l], "bias": [b_l], "transition": [A_l], "influence": {(l, m):
        B_lm}}`` (see :mod:`pystanfldcrf.structure`).
    mean_, scale_ : ndarray
        Input standardisation (zeros/ones with ``standardize=False``).
    fit_ : cmdstanpy.CmdStanMLE or None
        The fit of the best start (None after :meth:`load`).
    objective_ : float
        Its objective (Stan's lp__: log-likelihood minus the prior penalty).
    converged_, termination_, n_iter_ : bool, str, int
        Whether Stan's convergence test passed, its termination message and the iteration
        count (a :class:`ConvergenceWarning` is issued when the kept start did not
        converge).
    restarts_ : list of dict
        One record per start (objective, convergence, seed, initial values).
    layout_ : Layout
        The :class:`~pystanfldcrf.structure.Layout` (sizes, input columns).

    Raises
    ------
    SettingError
        (A ValueError naming the setting) from :meth:`fit`, :meth:`stan_data` and
        :meth:`check_settings` when a setting is out of range.

    One label per layer is :class:`pystanfldcrf.MultiLabelFLDCRF`, a sibling class with
    the same settings and methods.
    """

    #: the Stan program fit() runs (a subclass may use "fldcrf_reference", the same log
    #: density computed by a forward algorithm written in Stan: benchmarks and tests)
    _program = "fldcrf"
    _format = FORMAT
    _kind = "FLDCRF"
    _a_kind = "an FLDCRF"

    # ----------------------------------------------------------- label hooks
    def _check_partition(self) -> None:
        if self.partition not in inference.PARTITIONS:
            raise ValueError(f"partition must be one of {inference.PARTITIONS}, got "
                             f"{self.partition!r}")

    def _label_sequences(self, y: Any, lengths: list[int]) -> list[np.ndarray]:
        return as_label_sequences(y, lengths)

    def _learn_classes(self, labels: list[np.ndarray]) -> np.ndarray:
        classes = np.unique(np.concatenate(labels))
        if len(classes) < 2:
            raise ValueError(f"y has {len(classes)} distinct label(s) ({classes.tolist()}); "
                             "an FLDCRF needs at least 2")
        return classes

    def _encode(self, labels: list[np.ndarray], classes: np.ndarray) -> list[np.ndarray]:
        out = []
        for i, v in enumerate(labels):
            idx, bad = encode_labels(v, classes)
            if np.any(bad):
                raise ValueError(f"y[{i}] has labels not seen in training: "
                                 f"{np.unique(v[bad]).tolist()} (known: {classes.tolist()})")
            out.append(idx)
        return out

    def _build_layout(self, classes: np.ndarray, n_states: Any, n_layers: int,
                      n_features: int, layer_inputs: Any) -> Layout:
        return Layout.build(len(classes), n_states, n_layers, n_features, layer_inputs)

    def _program_data(self, layout: Layout, n_seq: int) -> dict[str, Any]:
        return {"K": layout.n_labels,
                "partition": 1 if self.partition == "full" else 2,
                "grainsize": n_seq if self.grainsize is None else max(1, int(self.grainsize))}

    def _proba_one(self, params: dict[str, Any], x: np.ndarray, mode: str) -> np.ndarray:
        fn = inference.filter_proba if mode == "filter" else inference.smooth_proba
        return fn(params, self.layout_, x, self.partition)

    def _proba_many(self, params: dict[str, Any], xs: list[np.ndarray], mode: str
                    ) -> list[np.ndarray]:
        return inference.batch_proba(params, self.layout_, xs, self.partition, mode)

    def _labels_of(self, proba: np.ndarray) -> np.ndarray:
        return self.classes_[np.argmax(proba, axis=-1)]

    def _decode_one(self, x: np.ndarray) -> np.ndarray:
        return self.classes_[inference.viterbi(self.params_, self.layout_, x)[0]]

    def _log_likelihoods(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
        return inference.batch_log_likelihood(self.params_, self.layout_, xs, ys,
                                              self.partition)

    def online_filter(self) -> inference.StreamingFilter:
        """A streaming filter: ``f.update(x_t) -> (K,)`` per raw frame, ``f.reset()``."""
        self._check_fitted()
        return inference.StreamingFilter(self.params_, self.layout_, self.partition,
                                         mean=self.mean_, scale=self.scale_)

    def _classes_doc(self) -> dict[str, Any]:
        return {"classes": self.classes_.tolist(), "classes_dtype": self.classes_.dtype.str}

    def _classes_from_doc(self, doc: dict[str, Any]) -> np.ndarray:
        classes = np.asarray(doc["classes"], dtype=np.dtype(doc["classes_dtype"]))
        if classes.ndim != 1 or len(classes) < 2 or len(np.unique(classes)) != len(classes):
            raise ValueError("expected at least 2 distinct labels")
        return classes
