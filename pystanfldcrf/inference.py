"""Exact FLDCRF inference in numpy: likelihood, filtering, smoothing, Viterbi, streaming.

Everything follows docs/fldcrf-model.md. A quantity over joint states has shape
``(..., S_1, ..., S_L)`` (axis l = state of layer l, leading axes = frames and/or a batch
of sequences). Excluded joint states (outside the partition space, or inconsistent with a
clamped label: :meth:`Layout.label_mask`) carry ``-inf`` in log space.

Every engine is built from three step functions over the joint state space, each defined
once here:

- the filter step :func:`forward_step`,
  ``log alpha_t(j) = node_t(j) + LSE_i [ log alpha_{t-1}(i) + sum_l A_l(i_l, j_l) ]``;
- the backward step :func:`backward_step`,
  ``log beta_t(i) = LSE_j [ sum_l A_l(i_l, j_l) + node_{t+1}(j) + log beta_{t+1}(j) ]``;
- the Viterbi step :func:`viterbi_step` (the filter step with max for LSE, and its
  argmaxes).

In log space they run layer by layer (the transition factors over layers, so a step
costs prod(S) * sum(S) operations instead of prod(S)^2); :func:`forward`,
:func:`backward`, :func:`log_partition`, :func:`log_likelihood`, :func:`filter_proba`,
:func:`smooth_proba`, :func:`viterbi_states`, the multi-label model
(:mod:`pystanfldcrf.multilabel`) and the exact path of the streaming filter use them so.
The batched passes (:func:`batch_proba`, :func:`batch_log_likelihood`) and
:class:`StreamingFilter` take the same filter and backward steps in scaled probability
space over the flattened joint states (:func:`scaled_forward_step`,
:func:`scaled_backward_step`: one dense J x J product per step for a whole batch) and fall
back to the log-space engine for a sequence whose sums underflow.

Inputs ``x`` are the model's (already standardised) feature arrays ``(T, D)``; labels
``y`` are integer label indices 0..K-1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from pystanfldcrf.structure import PARAM_GROUPS, Layout

__all__ = [
    "PARTITIONS",
    "node_potentials",
    "partition_mask",
    "forward_step",
    "backward_step",
    "viterbi_step",
    "scaled_forward_step",
    "scaled_backward_step",
    "forward",
    "backward",
    "log_sum_exp",
    "log_partition",
    "log_numerator",
    "log_likelihood",
    "total_log_likelihood",
    "log_prior",
    "label_proba",
    "filter_proba",
    "smooth_proba",
    "viterbi",
    "viterbi_states",
    "batch_proba",
    "batch_log_partition",
    "batch_log_likelihood",
    "StreamingFilter",
]

PARTITIONS = ("full", "consistent")


# --------------------------------------------------------------------- helpers
def log_sum_exp(a: np.ndarray, axis: int | tuple[int, ...] | None) -> np.ndarray:
    """log-sum-exp over ``axis``, exact for -inf entries (all -inf gives -inf)."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis) if axis is not None else out.reshape(())


_lse = log_sum_exp


def _joint_axes(layout: Layout) -> tuple[int, ...]:
    """Negative axes of the layer dimensions (the last L axes)."""
    return tuple(range(-layout.n_layers, 0))


# ---------------------------------------------------------------- potentials
def emission_potentials(params: dict[str, Any], layout: Layout, x: np.ndarray
                        ) -> list[np.ndarray]:
    """Per layer, W_l x_t[C_l] + b_l for every frame: list of (T, S_l)."""
    return [x[:, list(cols)] @ np.asarray(W).T + np.asarray(b)
            for W, b, cols in zip(params["emission"], params["bias"], layout.layer_inputs,
                                  strict=True)]


def influence_potential(params: dict[str, Any], layout: Layout) -> np.ndarray:
    """sum_{l<m} B_lm[h_l, h_m] for every joint state: tensor (S_1, ..., S_L)."""
    out = np.zeros(layout.sizes)
    L = layout.n_layers
    for (li, m), B in params["influence"].items():
        shape = [1] * L
        shape[li], shape[m] = layout.sizes[li], layout.sizes[m]
        out = out + np.asarray(B).reshape(shape)
    return out


def node_potentials(params: dict[str, Any], layout: Layout, x: np.ndarray) -> np.ndarray:
    """State + influence potential of every joint state at every frame: (T, S_1..S_L)."""
    T, L = len(x), layout.n_layers
    out = np.broadcast_to(influence_potential(params, layout), (T, *layout.sizes)).copy()
    for li, em in enumerate(emission_potentials(params, layout, x)):
        shape = [T] + [1] * L
        shape[1 + li] = layout.sizes[li]
        out += em.reshape(shape)
    return out


def partition_mask(layout: Layout, partition: str) -> np.ndarray | None:
    """Joint states of the partition space (None = all of them)."""
    if partition == "full":
        return None
    if partition == "consistent":
        return layout.consistent_mask()
    raise ValueError(f"partition must be one of {PARTITIONS}, got {partition!r}")


def _restrict(node: np.ndarray, allowed: np.ndarray | None) -> np.ndarray:
    return node if allowed is None else np.where(allowed, node, -np.inf)


def _clamp(node: np.ndarray, layout: Layout, y: np.ndarray) -> np.ndarray:
    """Keep, at frame t, only the joint states that carry the labels y_t
    (:meth:`Layout.label_mask`: every layer label y_t, or layer l label y_t[l])."""
    return np.where(layout.label_mask(y), node, -np.inf)


# ------------------------------------------------------------ factored steps
def _layer_by_layer(a: np.ndarray, transitions: Sequence[np.ndarray],
                    step: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """Apply ``step(a, A_l)`` to the axis of layer l (moved last), for l = 1..L."""
    L = len(transitions)
    for li, A in enumerate(transitions):
        ax = li - L
        a = np.moveaxis(step(np.moveaxis(a, ax, -1), A), -1, ax)
    return a


def forward_step(log_alpha: np.ndarray | None, node_t: np.ndarray,
                 transitions: Sequence[np.ndarray]) -> np.ndarray:
    """The filter step: log alpha_t from log alpha_{t-1} (None at the first frame) and
    node_t, ``node_t(j) + LSE_i [log_alpha(..., i) + sum_l A_l(i_l, j_l)]`` (the sum over
    the from-state of one layer at a time)."""
    if log_alpha is None:
        return node_t
    return node_t + _layer_by_layer(log_alpha, transitions,
                                    lambda a, A: _lse(a[..., :, None] + A, axis=-2))


def backward_step(v: np.ndarray, transitions: Sequence[np.ndarray]) -> np.ndarray:
    """The backward step: ``LSE_j [sum_l A_l(i_l, j_l) + v(..., j)]`` with
    v = node_{t+1} + log beta_{t+1} (the sum over the to-state of one layer at a time)."""
    return _layer_by_layer(v, transitions, lambda a, A: _lse(A + a[..., None, :], axis=-1))


def viterbi_step(score: np.ndarray, transitions: Sequence[np.ndarray]
                 ) -> tuple[np.ndarray, list[np.ndarray]]:
    """The Viterbi step: ``max_i [score(i) + sum_l A_l(i_l, j_l)]`` layer by layer, with
    per-layer argmaxes: ``pointers[l]`` is indexed by (j_1..j_l, i_{l+1}..i_L) and gives
    i_l."""
    L = len(transitions)
    a = score
    pointers = []
    for li, A in enumerate(transitions):
        ax = li - L
        a = np.moveaxis(a, ax, -1)
        cand = a[..., :, None] + A
        pointers.append(np.moveaxis(np.argmax(cand, axis=-2), -1, ax))
        a = np.moveaxis(np.max(cand, axis=-2), -1, ax)
    return a, pointers


def scaled_forward_step(a: np.ndarray, er: np.ndarray, E: np.ndarray, en_t: np.ndarray,
                        u: np.ndarray | None = None, q: np.ndarray | None = None,
                        out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The filter step in scaled probability space over flattened joint states: with
    ``a`` the previous alphas normalised to sum 1 (..., J), ``E = exp(logA - r)`` (rows
    with maximum 1), ``er = exp(r - max r)`` and ``en_t = exp(node_t - max node_t)``,
    ``q = (a * er) E``; returns (q, q * en_t), the second the unnormalised alphas.
    ``u``, ``q``, ``out``: optional buffers. The caller checks q against underflow."""
    u = np.multiply(a, er, out=u)
    q = np.matmul(u, E, out=q)
    return q, np.multiply(q, en_t, out=out)


def scaled_backward_step(beta: np.ndarray, ec: np.ndarray, Fc: np.ndarray,
                         en_next: np.ndarray) -> np.ndarray:
    """The backward step in scaled probability space: with ``Fc = exp(logA - c)``
    (columns with maximum 1) and ``ec = exp(c - max c)``, the unnormalised betas of frame
    t from the normalised betas and scaled node factors of frame t + 1,
    ``(en_{t+1} * beta_{t+1} * ec) Fc'``."""
    return (en_next * beta * ec) @ Fc.T


# ----------------------------------------------------------- forward/backward
def forward(node: np.ndarray, transitions: Sequence[np.ndarray]) -> np.ndarray:
    """Unnormalised log alphas, same shape as ``node`` (frames on axis 0)."""
    out = np.empty_like(node)
    out[0] = node[0]
    for t in range(1, len(node)):
        out[t] = forward_step(out[t - 1], node[t], transitions)
    return out


def backward(node: np.ndarray, transitions: Sequence[np.ndarray]) -> np.ndarray:
    """Log betas: beta_T = 0, beta_t(i) = LSE_j [A(i, j) + node_{t+1}(j) + beta_{t+1}(j)]."""
    out = np.zeros_like(node)
    for t in range(len(node) - 2, -1, -1):
        out[t] = backward_step(node[t + 1] + out[t + 1], transitions)
    # states outside the space (node = -inf) keep a finite beta; their alpha is -inf
    return out


def _log_sum_paths(node: np.ndarray, transitions: Sequence[np.ndarray],
                   n_layers: int) -> np.ndarray:
    """log sum over hidden paths of exp(sum_t phi_t); node may have batch axes after
    the frame axis: (T, ..., S_1..S_L) -> (...)."""
    a = None
    for node_t in node:
        a = forward_step(a, node_t, transitions)
    return _lse(a, axis=tuple(range(-n_layers, 0)))


def log_partition(params: dict[str, Any], layout: Layout, x: np.ndarray,
                  partition: str = "full") -> float:
    """log Z(x) over the chosen partition space."""
    node = _restrict(node_potentials(params, layout, x), partition_mask(layout, partition))
    return float(_log_sum_paths(node, params["transition"], layout.n_layers))


def log_numerator(params: dict[str, Any], layout: Layout, x: np.ndarray,
                  y: np.ndarray) -> float:
    """log sum over hidden paths whose layers all carry label y_t at every t."""
    node = _clamp(node_potentials(params, layout, x), layout, y)
    return float(_log_sum_paths(node, params["transition"], layout.n_layers))


def log_likelihood(params: dict[str, Any], layout: Layout, x: np.ndarray, y: np.ndarray,
                   partition: str = "full") -> float:
    """log P(y | x) of one sequence (nats)."""
    node = node_potentials(params, layout, x)
    A = params["transition"]
    logz = _log_sum_paths(_restrict(node, partition_mask(layout, partition)), A,
                          layout.n_layers)
    num = _log_sum_paths(_clamp(node, layout, y), A, layout.n_layers)
    return float(num - logz)


def total_log_likelihood(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
                         ys: Sequence[np.ndarray], partition: str = "full") -> float:
    """sum_n log P(y_n | x_n) in log space; sequences of equal length are processed as one
    batch (the log-space engine that reports/performance.md times)."""
    by_len: dict[int, list[int]] = {}
    for i, x in enumerate(xs):
        by_len.setdefault(len(x), []).append(i)
    allowed = partition_mask(layout, partition)
    A = params["transition"]
    total = 0.0
    for idx in by_len.values():
        # (T, batch, S_1..S_L)
        node = np.stack([node_potentials(params, layout, xs[i]) for i in idx], axis=1)
        ys_b = np.stack([np.asarray(ys[i]) for i in idx], axis=1)
        labels = layout.joint_labels()
        y_b = ys_b.reshape(ys_b.shape + (1,) * layout.n_layers)
        num = _log_sum_paths(np.where(labels == y_b, node, -np.inf), A, layout.n_layers)
        logz = _log_sum_paths(_restrict(node, allowed), A, layout.n_layers)
        total += float(np.sum(num - logz))
    return total


def log_prior(params: dict[str, Any], sigma2: dict[str, float]) -> float:
    """-sum theta^2 / (2 sigma^2) per parameter group."""
    total = 0.0
    for group in PARAM_GROUPS:
        vals = params[group].values() if group == "influence" else params[group]
        ss = sum(float(np.sum(np.square(v))) for v in vals)
        total -= ss / (2.0 * float(sigma2[group]))
    return total


# -------------------------------------------------------------- marginals
def label_proba(log_q: np.ndarray, layout: Layout) -> np.ndarray:
    """Label probabilities from log joint-state marginals (..., S_1..S_L) -> (..., K).

    m_k = sum of q over joint states whose layers all have label k (eq. 9), reported
    normalised over k.
    """
    labels = layout.joint_labels()
    axes = _joint_axes(layout)
    log_m = np.stack([_lse(np.where(labels == k, log_q, -np.inf), axis=axes)
                      for k in range(layout.n_labels)], axis=-1)
    return np.exp(log_m - _lse(log_m, axis=-1)[..., None])


def filter_proba(params: dict[str, Any], layout: Layout, x: np.ndarray,
                 partition: str = "full") -> np.ndarray:
    """P(y_t = k | x_1..x_t) for every frame: (T, K)."""
    node = _restrict(node_potentials(params, layout, x), partition_mask(layout, partition))
    return label_proba(forward(node, params["transition"]), layout)


def smooth_proba(params: dict[str, Any], layout: Layout, x: np.ndarray,
                 partition: str = "full") -> np.ndarray:
    """P(y_t = k | x_1..x_T) for every frame: (T, K)."""
    node = _restrict(node_potentials(params, layout, x), partition_mask(layout, partition))
    A = params["transition"]
    return label_proba(forward(node, A) + backward(node, A), layout)


def viterbi_states(node: np.ndarray, transitions: Sequence[np.ndarray]) -> np.ndarray:
    """Joint states (T, L) of the most probable hidden path under node potentials
    ``node`` (T, S_1..S_L; excluded states -inf), by :func:`viterbi_step` and
    backtracking."""
    T, L = len(node), len(transitions)
    score = node[0]
    back: list[list[np.ndarray]] = []
    for t in range(1, T):
        best, pointers = viterbi_step(score, transitions)
        score = node[t] + best
        back.append(pointers)
    state = np.unravel_index(int(np.argmax(score)), score.shape)
    path = [tuple(int(s) for s in state)]
    for pointers in reversed(back):
        idx = list(path[-1])
        for li in range(L - 1, -1, -1):
            idx[li] = int(pointers[li][tuple(idx)])
        path.append(tuple(idx))
    return np.array(path[::-1], dtype=np.int64).reshape(T, L)


def viterbi(params: dict[str, Any], layout: Layout, x: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Most probable label-consistent joint hidden path.

    Returns (labels (T,), joint states (T, L)). The partition space does not matter:
    Z is a constant of the sequence.
    """
    node = _restrict(node_potentials(params, layout, x), layout.consistent_mask())
    states = viterbi_states(node, params["transition"])
    labels = states[:, 0] // layout.n_states[0]
    return labels, states


# -------------------------------------------------------------- streaming
class StreamingFilter:
    """Online filter: one :meth:`update` per frame, constant time, exact.

    ``mean``/``scale`` (optional) standardise each raw frame before the potentials.
    Everything that does not depend on the frame is prepared once here: the
    standardisation, emissions, biases and influence potentials fold into one (J x D)
    matrix and a (J,) offset over the joint states of the partition space, and the
    transitions into one scaled (J x J) matrix. An update is then two small
    matrix-vector products and a few element-wise operations into preallocated buffers
    (the scheme of the batched passes: probabilities scaled per step, a step whose sums
    fall below 1e-250 is redone exactly in log space, and the filter stays there until
    :meth:`reset`).
    """

    def __init__(self, params: dict[str, Any], layout: Layout, partition: str = "full",
                 mean: np.ndarray | None = None, scale: np.ndarray | None = None) -> None:
        layout.check_params(params)
        self._layout = layout
        self._sizes = layout.sizes
        self._D = layout.n_features
        mean_v = np.zeros(self._D) if mean is None else np.asarray(mean, dtype=float)
        scale_v = np.ones(self._D) if scale is None else np.asarray(scale, dtype=float)
        self._A = [np.asarray(A, dtype=float) for A in params["transition"]]
        batch = _Batch(params, layout, partition)
        keep = (np.arange(batch.J) if batch.allowed is None
                else np.flatnonzero(batch.allowed))
        # node(x) = selector' [W_l ((x - mean) / scale)[C_l] + b_l]_l + psi, restricted
        W_full = np.zeros((sum(layout.sizes), self._D))
        b_full = np.concatenate([np.asarray(b, dtype=float) for b in params["bias"]])
        offset = 0
        for W, cols, S in zip(params["emission"], layout.layer_inputs, layout.sizes,
                              strict=True):
            W_full[offset:offset + S][:, list(cols)] += np.asarray(W, dtype=float)
            offset += S
        sel = batch.selector[:, keep].T                       # (J', sum S)
        M = sel @ (W_full / scale_v)
        self._M = np.ascontiguousarray(M)
        self._c = sel @ (b_full - W_full @ (mean_v / scale_v)) + batch.psi[keep]
        self._mean, self._scale = mean_v, scale_v
        self._E = np.ascontiguousarray(batch.E[np.ix_(keep, keep)])
        self._er = batch.er[keep]
        self._label_t = np.ascontiguousarray(batch.label_matrix[keep].T)  # (K, J')
        self._full_index = keep
        n = len(keep)
        self._node = np.empty(n)
        self._q = np.empty(n)
        self._u = np.empty(n)
        self._v = np.empty(n)
        self._alpha = np.empty(n)
        self._m = np.empty(layout.n_labels)
        self._started = False
        self._log_alpha: np.ndarray | None = None   # exact log-space mode
        self._base = np.full(batch.J, -np.inf)
        self._base[keep] = batch.psi[keep]
        self._W = [np.asarray(W, dtype=float) for W in params["emission"]]
        self._b = [np.asarray(b, dtype=float) for b in params["bias"]]
        self._cols = [np.asarray(c, dtype=int) for c in layout.layer_inputs]
        self._digits = np.unravel_index(np.arange(layout.n_joint), self._sizes)

    def reset(self) -> None:
        """Forget the past (start of a new sequence)."""
        self._started = False
        self._log_alpha = None

    def update(self, x_t: Any) -> np.ndarray:
        """Consume one frame (D,) and return P(y_t = k | x_1..x_t), shape (K,)."""
        x = np.asarray(x_t, dtype=float)
        if x.shape != (self._D,):
            x = x.ravel()
            if x.shape != (self._D,):
                raise ValueError(f"frame has {x.size} features, the model was trained on "
                                 f"{self._D}")
        node, alpha = self._node, self._alpha
        np.dot(self._M, x, out=node)
        node += self._c
        top = float(node.max())
        if not -math.inf < top < math.inf:     # NaN or inf in the frame
            raise ValueError("frame has a non-finite feature value")
        if self._log_alpha is not None:
            return self._exact_update(x)
        node -= top
        np.exp(node, out=node)
        if self._started:
            q, v = scaled_forward_step(alpha, self._er, self._E, node, u=self._u, q=self._q,
                                       out=self._v)
            if not float(q.min()) > _FLOOR:
                return self._exact_update(x, from_alpha=True)
            alpha[:] = v
        else:
            alpha[:] = node
            self._started = True
        alpha /= alpha.sum()        # >= the largest q (>= 1e-250) or 1 at the first frame
        m = np.dot(self._label_t, alpha, out=self._m)
        mass = float(m.sum())
        if mass > _FLOOR:
            return m * (1.0 / mass)
        return self._exact_update(x, from_alpha=True, redo=False)

    def _exact_update(self, x: np.ndarray, from_alpha: bool = False,
                      redo: bool = True) -> np.ndarray:
        """The step in log space (switches the filter to log space until reset)."""
        if from_alpha:
            prev = None
            if redo and self._started and self._log_alpha is None:
                # self._alpha still holds the previous step's normalised alphas unless
                # this is the first frame
                prev = self._prev_log_alpha()
            if not redo:
                a = np.full(self._layout.n_joint, -np.inf)
                with np.errstate(divide="ignore"):
                    a[self._full_index] = np.log(self._alpha)
                self._log_alpha = a.reshape(self._sizes)
                return label_proba(self._log_alpha, self._layout)
            self._log_alpha = prev
        z = (x - self._mean) / self._scale
        node = self._base.copy()
        for W, b, cols, digits in zip(self._W, self._b, self._cols, self._digits,
                                      strict=True):
            node += (W @ z[cols] + b)[digits]
        node = node.reshape(self._sizes)
        a = forward_step(self._log_alpha, node, self._A)
        a = a - _lse(a, axis=None)
        self._log_alpha = a
        return label_proba(a, self._layout)

    def _prev_log_alpha(self) -> np.ndarray:
        a = np.full(self._layout.n_joint, -np.inf)
        with np.errstate(divide="ignore"):
            a[self._full_index] = np.log(self._alpha)
        return a.reshape(self._sizes)


# ------------------------------------------------- batched, scaled probability space
# The functions below run many sequences at once, frame by frame (sequences sorted by
# decreasing length; step t holds the sequences at least t + 1 frames long), over the
# flattened joint states of the space with the dense joint transition matrix (J x J,
# one matrix product per step for the whole batch). They work in probability space
# scaled per step, the scheme of stan/fldcrf_likelihood.hpp: u = alpha * exp(r - max r)
# with E = exp(logA - r) (rows with maximum 1), q = u E; a step is accepted when every
# sum over an allowed state is above 1e-250, so terms lost to underflow are negligible.
# A sequence with a smaller sum is redone exactly in log space by the functions above.

_FLOOR = 1e-250


class _Batch:
    """Joint-space tables of a model for batched passes: node potentials of a list of
    sequences (flattened joint states, C order), the scaled transition factors and the
    label matrix."""

    def __init__(self, params: dict[str, Any], layout: Layout, partition: str) -> None:
        self.layout = layout
        self.J = layout.n_joint
        digits = np.unravel_index(np.arange(self.J), layout.sizes)
        allowed = partition_mask(layout, partition)
        self.allowed = None if allowed is None else allowed.ravel()
        log_a = np.zeros((self.J, self.J))
        for li, A in enumerate(params["transition"]):
            log_a += np.asarray(A, dtype=float)[np.ix_(digits[li], digits[li])]
        r = log_a.max(axis=1)
        c = log_a.max(axis=0)
        self.r_max, self.c_max = float(r.max()), float(c.max())
        self.E = np.exp(log_a - r[:, None])              # rows with maximum 1
        self.Fc = np.exp(log_a - c[None, :])             # columns with maximum 1
        self.er = np.exp(r - self.r_max)
        self.ec = np.exp(c - self.c_max)
        self.labels = layout.joint_labels().ravel()
        self.label_matrix = np.stack([self.labels == k for k in range(layout.n_labels)],
                                     axis=1).astype(float)             # (J, K)
        # node potentials: [W_l x[C_l] + b_l for all l] (sum S) -> joint states
        self.selector = np.zeros((sum(layout.sizes), self.J))
        offset = 0
        for li, S in enumerate(layout.sizes):
            self.selector[offset + digits[li], np.arange(self.J)] = 1.0
            offset += S
        self.psi = influence_potential(params, layout).ravel()
        self.params = params

    def nodes(self, xs: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Node potentials (T_i, J) of every sequence (one matrix product for all)."""
        x = np.concatenate(xs)
        phi = np.concatenate(emission_potentials(self.params, self.layout, x), axis=1)
        node = phi @ self.selector + self.psi
        return np.split(node, np.cumsum([len(s) for s in xs])[:-1])

    def padded(self, nodes: list[np.ndarray], mask: list[np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step-major scaled node factors: (order, n_active, EN (T_max, B, J), log node
        maxima (T_max, B), allowed (T_max, B, J) or None). ``mask``: per sequence a
        (T_i, J) boolean of the states allowed at each frame (else the space)."""
        lengths = np.array([len(n) for n in nodes])
        order = np.argsort(-lengths, kind="stable")
        T_max, B = int(lengths.max()), len(nodes)
        node = np.full((T_max, B, self.J), -np.inf)
        for b, i in enumerate(order):
            node[:lengths[i], b] = nodes[i]
        allowed = None
        if mask is not None:
            allowed = np.zeros((T_max, B, self.J), dtype=bool)
            for b, i in enumerate(order):
                allowed[:lengths[i], b] = mask[i]
        elif self.allowed is not None:
            allowed = np.broadcast_to(self.allowed, node.shape)
        if allowed is not None:
            node = np.where(allowed, node, -np.inf)
        n_max = node.max(axis=2)
        n_max = np.where(np.isfinite(n_max), n_max, 0.0)
        with np.errstate(invalid="ignore"):
            en = np.exp(node - n_max[:, :, None])
        n_active = (lengths[order][None, :] > np.arange(T_max)[:, None]).sum(axis=1)
        return order, n_active, en, n_max, allowed

    def forward(self, en: np.ndarray, n_max: np.ndarray, n_active: np.ndarray,
                allowed: np.ndarray | None, keep: bool
                ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """Scaled forward pass: (alphas normalised per step (T_max, B, J) if keep, log Z
        per batch column, columns that need the exact path)."""
        T_max, B, J = en.shape
        bad = np.zeros(B, dtype=bool)
        alpha = np.empty_like(en) if keep else None
        a = en[0].copy()
        s = a.sum(axis=1)
        bad |= ~(s > 1e-200)
        a /= np.where(bad, 1.0, s)[:, None]
        log_z = n_max[0] + np.log(np.where(bad, 1.0, s))
        if keep:
            alpha[0] = a
        for t in range(1, T_max):
            n = int(n_active[t])
            q, v = scaled_forward_step(a[:n], self.er, self.E, en[t, :n])
            low = q if allowed is None else np.where(allowed[t, :n], q, np.inf)
            bad[:n] |= ~(low.min(axis=1) > _FLOOR)
            s = v.sum(axis=1)
            ok = s > 1e-200
            bad[:n] |= ~ok
            s = np.where(ok, s, 1.0)
            a[:n] = v / s[:, None]
            log_z[:n] += np.log(s) + self.r_max + n_max[t, :n]
            if keep:
                alpha[t] = a
        return alpha, log_z, bad

    def backward(self, en: np.ndarray, n_active: np.ndarray, lengths_sorted: np.ndarray,
                 allowed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Scaled backward pass: betas normalised per step (T_max, B, J), bad columns."""
        T_max, B, J = en.shape
        beta = np.zeros_like(en)
        beta[lengths_sorted - 1, np.arange(B)] = 1.0
        bad = np.zeros(B, dtype=bool)
        for t in range(T_max - 1, 0, -1):
            n = int(n_active[t])
            p = scaled_backward_step(beta[t, :n], self.ec, self.Fc, en[t, :n])
            low = p if allowed is None else np.where(allowed[t - 1, :n], p, np.inf)
            bad[:n] |= ~(low.min(axis=1) > _FLOOR)
            s = p.sum(axis=1)
            ok = s > 1e-200
            bad[:n] |= ~ok
            beta[t - 1, :n] = p / np.where(ok, s, 1.0)[:, None]
        return beta, bad

    def label_proba(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T_max, B, J) joint marginals -> (T_max, B, K) label probabilities (eq. 9,
        normalised over labels) and the (T_max, B) mass they were normalised by."""
        m = q @ self.label_matrix
        total = m.sum(axis=-1)
        return m / np.where(total > 0, total, 1.0)[..., None], total


def _unpad(values: np.ndarray, order: np.ndarray, lengths: list[int]) -> list[np.ndarray]:
    out: list[np.ndarray] = [np.empty(0)] * len(order)
    for b, i in enumerate(order):
        out[i] = values[:lengths[i], b]
    return out


def batch_proba(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
                partition: str = "full", mode: str = "filter") -> list[np.ndarray]:
    """:func:`filter_proba` (``mode="filter"``) or :func:`smooth_proba` (``"smooth"``)
    of many sequences at once: list of (T_i, K), the same numbers."""
    if len(xs) == 0:
        return []
    batch = _Batch(params, layout, partition)
    lengths = [len(x) for x in xs]
    order, n_active, en, n_max, allowed = batch.padded(batch.nodes(xs))
    alpha, _, bad = batch.forward(en, n_max, n_active, allowed, keep=True)
    if mode == "filter":
        q = alpha
    elif mode == "smooth":
        beta, bad_b = batch.backward(en, n_active, np.asarray(lengths)[order], allowed)
        bad |= bad_b
        q = alpha * beta
        norm = q.sum(axis=-1)
        bad |= ~np.all((norm > _FLOOR) | (np.arange(len(q))[:, None]
                                          >= np.asarray(lengths)[order][None, :]), axis=0)
    else:
        raise ValueError(f"mode must be 'filter' or 'smooth', got {mode!r}")
    proba, mass = batch.label_proba(q)
    # label mass too small to normalise in probability space: the exact path
    valid = np.arange(len(q))[:, None] < np.asarray(lengths)[order][None, :]
    bad |= np.any(valid & ~(mass > _FLOOR * np.maximum(q.sum(axis=-1), 1e-300)), axis=0)
    out = _unpad(proba, order, lengths)
    exact = filter_proba if mode == "filter" else smooth_proba
    for b in np.flatnonzero(bad):
        i = int(order[b])
        out[i] = exact(params, layout, xs[i], partition)
    return out


def batch_log_partition(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
                        partition: str = "full") -> np.ndarray:
    """log Z(x_n) of every sequence (:func:`log_partition`, batched): (n,)."""
    batch = _Batch(params, layout, partition)
    order, n_active, en, n_max, allowed = batch.padded(batch.nodes(xs))
    _, log_z, bad = batch.forward(en, n_max, n_active, allowed, keep=False)
    out = np.empty(len(xs))
    out[order] = log_z
    for b in np.flatnonzero(bad):
        i = int(order[b])
        out[i] = log_partition(params, layout, xs[i], partition)
    return out


def batch_log_likelihood(params: dict[str, Any], layout: Layout, xs: Sequence[np.ndarray],
                         ys: Sequence[np.ndarray], partition: str = "full") -> np.ndarray:
    """log P(y_n | x_n) of every sequence (:func:`log_likelihood`, batched): (n,)."""
    batch = _Batch(params, layout, partition)
    nodes = batch.nodes(xs)
    order, n_active, en, n_max, allowed = batch.padded(nodes)
    _, log_z, bad = batch.forward(en, n_max, n_active, allowed, keep=False)
    masks = [layout.label_mask(y).reshape(len(y), -1) for y in ys]
    order_c, n_active_c, en_c, n_max_c, allowed_c = batch.padded(nodes, masks)
    _, log_num, bad_c = batch.forward(en_c, n_max_c, n_active_c, allowed_c, keep=False)
    out = np.empty(len(xs))
    out[order_c] = log_num
    out[order] -= log_z
    redo = set(order[np.flatnonzero(bad)].tolist()) | set(order_c[np.flatnonzero(bad_c)]
                                                          .tolist())
    for i in redo:
        out[i] = log_likelihood(params, layout, xs[i], ys[i], partition)
    return out
