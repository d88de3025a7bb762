"""Multi-label FLDCRF: layer l carries its own label y_{l,t} from its own alphabet.

Definitions: docs/fldcrf-model.md. Layer l has K_l labels with N_l hidden states each
(S_l = K_l N_l states, label-major blocks: state s has label ``s // N_l``). The partition
function sums over every joint state, which in the multi-label model is exactly the set
of all label tuples, so sum_y P(y | x) = 1; the clamped numerator fixes every layer's
label at every frame (prod_l N_l joint states per frame).

The numpy engine is the single-label engine's (:mod:`pystanfldcrf.inference`: potentials,
forward, backward and Viterbi steps, ``log_likelihood``) on a :class:`MultiLabelLayout`,
whose :meth:`~MultiLabelLayout.label_mask` clamps every layer to its own label; only the
per-layer label marginals (``layer_*`` functions) are its own. The Stan program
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
    "layer_filter_proba",
    "layer_smooth_proba",
    "layer_viterbi",
    "layer_marginals",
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

    def label_mask(self, y: np.ndarray) -> np.ndarray:
        """Boolean (T, S_1, ..., S_L): at frame t, the joint states whose layer l has label
        ``y[t, l]`` for every l (``y``: (T, L) label indices)."""
        y = np.asarray(y)
        keep = np.ones((len(y), *self.sizes), dtype=bool)
        extra = (1,) * self.n_layers
        for li in range(self.n_layers):
            keep &= self.layer_labels(li)[None] == y[:, li].reshape((-1,) + extra)
        return keep


# ===================================================================== engine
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


def layer_filter_proba(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
                       ) -> list[np.ndarray]:
    """P(y_{l,t} = k | x_1..x_t): a list of L arrays (T, K_l)."""
    node = inference.node_potentials(params, layout, x)
    return layer_marginals(inference.forward(node, params["transition"]), layout)


def layer_smooth_proba(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
                       ) -> list[np.ndarray]:
    """P(y_{l,t} = k | x_1..x_T): a list of L arrays (T, K_l)."""
    node = inference.node_potentials(params, layout, x)
    A = params["transition"]
    return layer_marginals(inference.forward(node, A) + inference.backward(node, A), layout)


def layer_viterbi(params: dict[str, Any], layout: MultiLabelLayout, x: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Most probable joint hidden path (:func:`pystanfldcrf.inference.viterbi_states`, over
    every joint state); returns (labels (T, L), states (T, L))."""
    node = inference.node_potentials(params, layout, x)
    states = inference.viterbi_states(node, params["transition"])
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
    :func:`layer_filter_proba` (in log space, normalised every frame)."""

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
    potentials.

    A sibling of :class:`pystanfldcrf.FLDCRF` with the same settings, methods and
    conventions. ``fit(X, Y, method="optimize")`` finds the penalised MAP with Stan's
    BFGS; ``method="sample"`` runs NUTS (see :mod:`pystanfldcrf.bayes`), after which
    ``predict_proba`` returns posterior means (and credible intervals on request).
    :meth:`online_filter` streams per-layer probabilities; :meth:`save`/:meth:`load` use
    versioned JSON files.

    Parameters
    ----------
    n_layers : int, default 2
        Number of layers L, one label column of ``Y`` each.
    n_states : int or list of int, default 2
        Hidden states per label, one int for every layer or a list (one per layer).
    **settings
        The other settings of :class:`pystanfldcrf.FLDCRF` (sigma2, standardize,
        algorithm, n_restarts, random_state, layer_inputs, init_scale, max_iter,
        tol_rel_grad, tol_rel_obj); ``partition`` must be ``"full"`` (the multi-label Z
        is over all joint states, which are exactly all label tuples); ``grainsize`` is
        not used.

    Attributes
    ----------
    classes_ : list of ndarray
        One array of classes per layer.
    layout_ : MultiLabelLayout
        Sizes and input columns.
    params_, mean_, scale_, fit_, objective_, converged_, restarts_
        As for :class:`pystanfldcrf.FLDCRF`; after sampling also ``idata_``,
        ``diagnostics_`` and ``posterior_``.

    Raises
    ------
    SettingError
        (A ValueError naming the setting) from :meth:`fit` when a setting is out of
        range, e.g. a partition other than ``"full"``.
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
        fn = layer_filter_proba if mode == "filter" else layer_smooth_proba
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
        return self._labels(layer_viterbi(self.params_, self.layout_, x)[0])

    def _log_likelihoods(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
        return np.array([inference.log_likelihood(self.params_, self.layout_, x, y)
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
