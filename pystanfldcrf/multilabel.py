"""Multi-label FLDCRF: layer l carries its own label y_{l,t} from its own alphabet.

Definitions: docs/fldcrf-model.md. Layer l has K_l labels with N_l hidden states each
(S_l = K_l N_l states, label-major blocks: state s has label ``s // N_l``). The partition
function sums over every joint state, which in the multi-label model is exactly the set
of all label tuples, so sum_y P(y | x) = 1; the clamped numerator fixes every layer's
label at every frame (prod_l N_l joint states per frame).

The numpy engine reuses the single-label engine's potentials and factored forward /
backward recursions (:mod:`pystanfldcrf.inference`) on a :class:`MultiLabelLayout`;
only the clamping, the per-layer label marginals and Viterbi differ. The Stan program
is ``stan/fldcrf_multilabel.stan``.

    m = MultiLabelFLDCRF(n_layers=2, n_states=2)
    m.fit(X, Y)                         # Y: list of (T_i, L) labels, one column per layer
    m.classes_                          # list of L arrays (each layer's own classes)
    m.predict_proba(X, mode="smooth")   # per sequence a list of L arrays (T_i, K_l)
    m.predict(X) ; m.decode(X)          # (T_i, L) labels per sequence
    f = m.online_filter()               # f.update(x_t) -> list of L arrays (K_l,)
    m.save("m.json") ; MultiLabelFLDCRF.load("m.json")
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pystanfldcrf import inference
from pystanfldcrf.estimator import FLDCRFEstimator, encode_labels
from pystanfldcrf.sequences import as_multilabel_sequences, restore_container
from pystanfldcrf.structure import Layout

__all__ = [
    "MultiLabelLayout",
    "MultiLabelFLDCRF",
    "MultiLabelStreamingFilter",
    "log_likelihood",
    "total_log_likelihood",
    "filter_proba",
    "smooth_proba",
    "viterbi",
    "as_multilabel_sequences",
]

FORMAT = "pystanfldcrf.MultiLabelFLDCRF"


# ===================================================================== layout
@dataclass(frozen=True)
class MultiLabelLayout(Layout):
    """A :class:`Layout` whose layers have their own label counts ``n_labels[l]``.

    Parameter shapes, packing and random starts are those of the single-label layout
    with S_l = K_l N_l, so the Stan vectors are packed the same way.
    """

    n_labels: tuple[int, ...]  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if len(self.n_labels) != len(self.n_states):
            raise ValueError(f"n_labels has {len(self.n_labels)} entries for "
                             f"{len(self.n_states)} layers")
        for li, k in enumerate(self.n_labels):
            if int(k) < 2:
                raise ValueError(f"layer {li} has {k} label(s); each layer needs at least 2")
        Layout(2, self.n_states, self.n_features, self.layer_inputs)  # the shared checks

    @classmethod
    def build_multi(cls, n_labels: list[int] | tuple[int, ...],
                    n_states: int | list[int] | tuple[int, ...], n_features: int,
                    layer_inputs: Any = None) -> MultiLabelLayout:
        """Layout from estimator settings (``n_states`` scalar or one per layer)."""
        base = Layout.build(2, n_states, len(n_labels), n_features, layer_inputs)
        return cls(tuple(int(k) for k in n_labels), base.n_states, base.n_features,
                   base.layer_inputs)

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(k * n for k, n in zip(self.n_labels, self.n_states, strict=True))

    def state_labels(self, layer: int) -> np.ndarray:
        return np.arange(self.sizes[layer]) // self.n_states[layer]

    def joint_labels(self) -> np.ndarray:
        raise TypeError("a multi-label layout has one label per layer; use layer_labels()")

    def consistent_mask(self) -> np.ndarray:
        raise TypeError("the consistent partition is a single-label notion")

    def layer_labels(self, layer: int) -> np.ndarray:
        """Label of ``layer`` in every joint state, broadcastable to (S_1, ..., S_L)."""
        shape = [1] * self.n_layers
        shape[layer] = self.sizes[layer]
        return self.state_labels(layer).reshape(shape)


# ===================================================================== engine
def _clamp(node: np.ndarray, layout: MultiLabelLayout, y: np.ndarray) -> np.ndarray:
    """Keep at frame t only the joint states whose layer l has label y[t, l], every l."""
    y = np.asarray(y)
    keep = np.ones(node.shape, dtype=bool)
    extra = (1,) * layout.n_layers
    for li in range(layout.n_layers):
        keep &= layout.layer_labels(li)[None] == y[:, li].reshape((-1,) + extra)
    return np.where(keep, node, -np.inf)


def _log_total(log_alpha_last: np.ndarray, layout: MultiLabelLayout) -> float:
    return float(inference.log_sum_exp(log_alpha_last, axis=tuple(range(-layout.n_layers, 0))))


def log_likelihood(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray,
                   y: np.ndarray) -> float:
    """log P(y | x) of one sequence; y is (T, L) label indices (nats)."""
    node = inference.node_potentials(params, layout, x)
    A = params["transition"]
    num = inference.forward(_clamp(node, layout, y), A)[-1]
    logz = inference.forward(node, A)[-1]
    return _log_total(num, layout) - _log_total(logz, layout)


def total_log_likelihood(params: dict[str, Any], layout: MultiLabelLayout,
                         xs: list[np.ndarray], ys: list[np.ndarray]) -> float:
    """sum_n log P(y_n | x_n)."""
    return float(sum(log_likelihood(params, layout, x, y) for x, y in zip(xs, ys,
                                                                           strict=True)))


def objective(params: dict[str, Any], layout: MultiLabelLayout, xs: list[np.ndarray],
              ys: list[np.ndarray], sigma2: dict[str, float]) -> float:
    """What training maximises: log-likelihood - sum theta^2 / (2 sigma^2)."""
    return total_log_likelihood(params, layout, xs, ys) + inference.log_prior(params, sigma2)


def layer_marginals(log_q: np.ndarray, layout: MultiLabelLayout) -> list[np.ndarray]:
    """Per-layer label probabilities from log joint-state weights (T, S_1..S_L).

    P(y_{l,t} = k) = sum of q_t over joint states with label(h_l) = k (q_t normalised).
    """
    axes = tuple(range(1, layout.n_layers + 1))
    log_q = log_q - inference.log_sum_exp(log_q, axis=axes).reshape((-1,) + (1,) * layout.n_layers)
    q = np.exp(log_q)
    out = []
    for li in range(layout.n_layers):
        other = tuple(a for a in axes if a != li + 1)
        per_state = q.sum(axis=other) if other else q               # (T, S_l)
        K, N = layout.n_labels[li], layout.n_states[li]
        out.append(per_state.reshape(len(q), K, N).sum(axis=-1))
    return out


def filter_proba(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
                 ) -> list[np.ndarray]:
    """P(y_{l,t} = k | x_1..x_t): a list of L arrays (T, K_l)."""
    node = inference.node_potentials(params, layout, x)
    return layer_marginals(inference.forward(node, params["transition"]), layout)


def smooth_proba(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
                 ) -> list[np.ndarray]:
    """P(y_{l,t} = k | x_1..x_T): a list of L arrays (T, K_l)."""
    node = inference.node_potentials(params, layout, x)
    A = params["transition"]
    return layer_marginals(inference.forward(node, A) + inference.backward(node, A), layout)


def _joint_transition(transitions: list[np.ndarray], layout: MultiLabelLayout) -> np.ndarray:
    """(J, J) matrix sum_l A_l(i_l, j_l) over joint states flattened in C order."""
    digits = np.unravel_index(np.arange(int(np.prod(layout.sizes))), layout.sizes)
    out = np.zeros((len(digits[0]), len(digits[0])))
    for A, d in zip(transitions, digits, strict=True):
        out += np.asarray(A)[d[:, None], d[None, :]]
    return out


def viterbi(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Most probable joint hidden path; returns (labels (T, L), states (T, L)).

    Max-product over the flattened joint states (J^2 per frame; J = prod S_l is small
    for the layer counts this model is used with).
    """
    node = inference.node_potentials(params, layout, x).reshape(len(x), -1)
    trans = _joint_transition(params["transition"], layout)
    T = len(node)
    score = node[0]
    back = np.empty((T, node.shape[1]), dtype=np.int64)
    for t in range(1, T):
        cand = score[:, None] + trans
        back[t] = np.argmax(cand, axis=0)
        score = node[t] + cand[back[t], np.arange(cand.shape[1])]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmax(score))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    states = np.stack(np.unravel_index(path, layout.sizes), axis=-1).astype(np.int64)
    labels = states // np.asarray(layout.n_states)[None, :]
    return labels, states


def _restore_layers(per_seq: list[list[np.ndarray]], kind: str) -> Any:
    """Per sequence a list of L arrays -> the caller's container (list: as is; concat /
    stacked: a list of L arrays concatenated / stacked over sequences)."""
    if kind == "list":
        return per_seq
    return [restore_container([p[li] for p in per_seq], kind)
            for li in range(len(per_seq[0]))]


# ===================================================================== streaming
class MultiLabelStreamingFilter:
    """Online filter of a multi-label model: one :meth:`update` per raw frame gives
    P(y_{l,t} = k | x_1..x_t) for every layer, exactly the forward pass of
    :func:`filter_proba` (in log space, normalised every frame)."""

    def __init__(self, params: dict[str, Any], layout: MultiLabelLayout,
                 mean: np.ndarray | None = None, scale: np.ndarray | None = None) -> None:
        layout.check_params(params)
        self._params = params
        self._layout = layout
        self._D = layout.n_features
        self._mean = np.zeros(self._D) if mean is None else np.asarray(mean, dtype=float)
        self._scale = np.ones(self._D) if scale is None else np.asarray(scale, dtype=float)
        self._A = [np.asarray(A, dtype=float) for A in params["transition"]]
        self._log_alpha: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the past (start of a new sequence)."""
        self._log_alpha = None

    def update(self, x_t: Any) -> list[np.ndarray]:
        """Consume one frame (D,); returns one array (K_l,) per layer."""
        x = np.asarray(x_t, dtype=float).ravel()
        if x.shape != (self._D,):
            raise ValueError(f"frame has {x.size} features, the model was trained on "
                             f"{self._D}")
        if not np.all(np.isfinite(x)):
            raise ValueError("frame has a non-finite feature value")
        z = ((x - self._mean) / self._scale)[None]
        node = inference.node_potentials(self._params, self._layout, z)[0]
        a = inference.forward_step(self._log_alpha, node, self._A)
        self._log_alpha = a - inference.log_sum_exp(a, axis=None)
        return [p[0] for p in layer_marginals(self._log_alpha[None], self._layout)]


# ===================================================================== estimator
class MultiLabelFLDCRF(FLDCRFEstimator):
    """Multi-label FLDCRF: one label alphabet per layer, layers coupled by influence
    potentials. A sibling of :class:`pystanfldcrf.FLDCRF` with the same settings,
    methods and conventions, except: ``n_states`` defaults to 2; ``partition`` must be
    ``"full"`` (the multi-label Z is over all joint states, which are exactly all label
    tuples); ``grainsize`` is not used. Other settings are keyword arguments as for
    :class:`pystanfldcrf.FLDCRF`.

    ``fit(X, Y, method="optimize")`` finds the penalised MAP with Stan's BFGS;
    ``method="sample"`` runs NUTS (see :mod:`pystanfldcrf.bayes`), after which
    ``predict_proba`` returns posterior means (and credible intervals on request).
    Fitted attributes: ``classes_`` (a list, one array of classes per layer),
    ``layout_`` (:class:`MultiLabelLayout`), ``params_``, ``mean_``/``scale_``,
    ``fit_``, ``objective_``, ``converged_``, ``restarts_``; after sampling also
    ``idata_``, ``diagnostics_`` and ``posterior_``. :meth:`online_filter` streams
    per-layer probabilities; :meth:`save`/:meth:`load` use versioned JSON files.
    """

    _program = "fldcrf_multilabel"
    _format = FORMAT
    _kind = "multi-label FLDCRF"
    _a_kind = "a multi-label FLDCRF"

    def __init__(self, n_layers: int = 2, n_states: int | list[int] = 2,
                 **settings: Any) -> None:
        super().__init__(n_layers=n_layers, n_states=n_states, **settings)

    # ----------------------------------------------------------- label hooks
    def _check_partition(self) -> None:
        if self.partition != "full":
            raise ValueError(f"the multi-label model has one partition space, 'full'; got "
                             f"partition={self.partition!r}")

    def _label_sequences(self, y: Any, lengths: list[int]) -> list[np.ndarray]:
        return as_multilabel_sequences(y, lengths, int(self.n_layers))

    def _learn_classes(self, labels: list[np.ndarray]) -> list[np.ndarray]:
        allv = np.concatenate(labels)
        classes = []
        for li in range(allv.shape[1]):
            c = np.unique(allv[:, li])
            if len(c) < 2:
                raise ValueError(f"y column {li} (layer {li}) has {len(c)} distinct label(s) "
                                 f"({c.tolist()}); each layer needs at least 2")
            classes.append(c)
        return classes

    def _encode(self, labels: list[np.ndarray], classes: list[np.ndarray]
                ) -> list[np.ndarray]:
        out = []
        for i, v in enumerate(labels):
            cols = []
            for li, cls in enumerate(classes):
                idx, bad = encode_labels(v[:, li], cls)
                if np.any(bad):
                    raise ValueError(f"y[{i}] column {li} has labels not seen in training: "
                                     f"{np.unique(v[bad, li]).tolist()} (known: "
                                     f"{cls.tolist()})")
                cols.append(idx)
            out.append(np.stack(cols, axis=1))
        return out

    def _build_layout(self, classes: list[np.ndarray], n_states: Any, n_layers: int,
                      n_features: int, layer_inputs: Any) -> MultiLabelLayout:
        return MultiLabelLayout.build_multi([len(c) for c in classes], n_states, n_features,
                                            layer_inputs)

    def _program_data(self, layout: Layout, n_seq: int) -> dict[str, Any]:
        return {"K": list(layout.n_labels)}

    def _proba_one(self, params: dict[str, Any], x: np.ndarray, mode: str
                   ) -> list[np.ndarray]:
        fn = filter_proba if mode == "filter" else smooth_proba
        return fn(params, self.layout_, x)

    def _restore_proba(self, per_seq: list[Any], kind: str) -> Any:
        return _restore_layers(per_seq, kind)

    def _labels(self, idx: np.ndarray) -> np.ndarray:
        cols = [self.classes_[li][idx[:, li]] for li in range(len(self.classes_))]
        kinds = {c.dtype.kind for c in cols}
        if len(kinds) == 1:
            return np.stack(cols, axis=1)
        return np.stack([c.astype(object) for c in cols], axis=1)

    def _labels_of(self, proba: list[np.ndarray]) -> np.ndarray:
        return self._labels(np.stack([np.argmax(p, axis=-1) for p in proba], axis=1))

    def _decode_one(self, x: np.ndarray) -> np.ndarray:
        return self._labels(viterbi(self.params_, self.layout_, x)[0])

    def _log_likelihoods(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
        return np.array([log_likelihood(self.params_, self.layout_, x, y)
                         for x, y in zip(xs, ys, strict=True)])

    def online_filter(self) -> MultiLabelStreamingFilter:
        """A streaming filter: ``f.update(x_t)`` per raw frame -> one array (K_l,) per
        layer (P(y_{l,t} | x_1..x_t)); ``f.reset()`` starts a new sequence."""
        self._check_fitted()
        return MultiLabelStreamingFilter(self.params_, self.layout_, mean=self.mean_,
                                         scale=self.scale_)

    def _classes_doc(self) -> dict[str, Any]:
        return {"classes": [c.tolist() for c in self.classes_],
                "classes_dtype": [c.dtype.str for c in self.classes_]}

    def _classes_from_doc(self, doc: dict[str, Any]) -> list[np.ndarray]:
        values, dtypes = doc["classes"], doc["classes_dtype"]
        if (not isinstance(values, list) or not isinstance(dtypes, list)
                or len(values) != len(dtypes) or len(values) != int(self.n_layers)):
            raise ValueError(f"expected one list of labels per layer ({self.n_layers})")
        classes = []
        for li, (v, dt) in enumerate(zip(values, dtypes, strict=True)):
            c = np.asarray(v, dtype=np.dtype(dt))
            if c.ndim != 1 or len(c) < 2 or len(np.unique(c)) != len(c):
                raise ValueError(f"layer {li}: expected at least 2 distinct labels")
            classes.append(c)
        return classes
