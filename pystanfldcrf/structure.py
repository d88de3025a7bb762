"""Joint hidden-state layout and parameter packing of an FLDCRF.

Follows docs/fldcrf-model.md ("Structure"): layer l has K labels with N_l hidden states
each, S_l = K * N_l states in label-major blocks (state s has label ``s // N_l``). A
joint state is one state per layer; in numpy it is a tensor index ``(s_1, ..., s_L)``
(axis l = layer l). The Stan program numbers joint states 1..prod(S) with layer 1
fastest (column-major), which is ``np.ravel_multi_index(..., order="F")``.

Parameters (the model's ``params_`` dict):

- ``"emission"``: list of (S_l, |C_l|) arrays W_l
- ``"bias"``: list of (S_l,) arrays b_l
- ``"transition"``: list of (S_l, S_l) arrays A_l, indexed [from, to]
- ``"influence"``: dict {(l, m): (S_l, S_m) array B_lm} for every pair l < m

The Stan program receives each group packed into one vector, matrices column-major,
layers (pairs) in order; :meth:`Layout.pack` / :meth:`Layout.unpack` convert.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np

__all__ = ["Layout", "PARAM_GROUPS"]

PARAM_GROUPS = ("emission", "bias", "transition", "influence")


@dataclass(frozen=True)
class Layout:
    """Sizes of an FLDCRF: labels, hidden states per label per layer, input columns."""

    n_labels: int
    n_states: tuple[int, ...]
    n_features: int
    layer_inputs: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        if self.n_labels < 2:
            raise ValueError(f"need at least 2 labels, got {self.n_labels}")
        if len(self.n_states) == 0 or any(int(n) < 1 for n in self.n_states):
            raise ValueError(f"n_states must be >= 1 per layer, got {self.n_states}")
        if len(self.layer_inputs) != len(self.n_states):
            raise ValueError(f"layer_inputs has {len(self.layer_inputs)} entries for "
                             f"{len(self.n_states)} layers")
        for li, cols in enumerate(self.layer_inputs):
            if len(cols) == 0:
                raise ValueError(f"layer_inputs[{li}] is empty")
            if len(set(cols)) != len(cols):
                raise ValueError(f"layer_inputs[{li}] repeats a column: {list(cols)}")
            if min(cols) < 0 or max(cols) >= self.n_features:
                raise ValueError(f"layer_inputs[{li}] has a column outside 0..{self.n_features - 1}"
                                 f": {list(cols)}")

    @classmethod
    def build(cls, n_labels: int, n_states: int | list[int] | tuple[int, ...], n_layers: int,
              n_features: int, layer_inputs: Any = None) -> Layout:
        """Layout from estimator settings (``n_states`` scalar or one per layer)."""
        if np.ndim(n_states) == 0:
            states = (int(n_states),) * int(n_layers)
        else:
            states = tuple(int(n) for n in n_states)
            if len(states) != n_layers:
                raise ValueError(f"n_states has {len(states)} entries but n_layers={n_layers}")
        if layer_inputs is None:
            inputs = tuple(tuple(range(n_features)) for _ in states)
        else:
            if len(layer_inputs) != len(states):
                raise ValueError(f"layer_inputs has {len(layer_inputs)} entries but "
                                 f"n_layers={len(states)}")
            inputs = tuple(tuple(int(c) for c in cols) for cols in layer_inputs)
        return cls(int(n_labels), states, int(n_features), inputs)

    # ----------------------------------------------------------------- sizes
    @property
    def n_layers(self) -> int:
        return len(self.n_states)

    @property
    def sizes(self) -> tuple[int, ...]:
        """S_l = K * N_l states per layer."""
        return tuple(self.n_labels * n for n in self.n_states)

    @property
    def n_joint(self) -> int:
        """prod_l S_l joint states (the "full" partition space)."""
        return int(np.prod(self.sizes))

    @property
    def n_clamped(self) -> int:
        """prod_l N_l joint states consistent with one given label."""
        return int(np.prod(self.n_states))

    @property
    def pairs(self) -> list[tuple[int, int]]:
        """Layer pairs (l, m), l < m, in packing order."""
        return list(combinations(range(self.n_layers), 2))

    # ------------------------------------------------------------- labels
    def state_labels(self, layer: int) -> np.ndarray:
        """Label of each state of ``layer``: ``s // N_l``."""
        return np.arange(self.sizes[layer]) // self.n_states[layer]

    def joint_labels(self) -> np.ndarray:
        """Tensor (S_1, ..., S_L): label k if every layer's state has label k, else -1."""
        labels = []
        for li in range(self.n_layers):
            shape = [1] * self.n_layers
            shape[li] = self.sizes[li]
            labels.append(self.state_labels(li).reshape(shape))
        out = np.broadcast_to(labels[0], self.sizes).astype(np.int64)
        for lab in labels[1:]:
            out = np.where(out == lab, out, -1)
        return out

    def consistent_mask(self) -> np.ndarray:
        """Boolean tensor (S_1, ..., S_L): all layers sit in the same label block."""
        return self.joint_labels() >= 0

    def label_mask(self, y: np.ndarray) -> np.ndarray:
        """Boolean (T, S_1, ..., S_L): at frame t, the joint states whose layers all carry
        label ``y[t]`` (the states the clamped numerator sums over)."""
        y = np.asarray(y).reshape((-1,) + (1,) * self.n_layers)
        return self.joint_labels()[None] == y

    # --------------------------------------------------------- parameters
    def param_shapes(self) -> dict[str, Any]:
        S = self.sizes
        return {
            "emission": [(S[li], len(self.layer_inputs[li])) for li in range(self.n_layers)],
            "bias": [(S[li],) for li in range(self.n_layers)],
            "transition": [(S[li], S[li]) for li in range(self.n_layers)],
            "influence": {(li, m): (S[li], S[m]) for li, m in self.pairs},
        }

    def _group_arrays(self, params: dict[str, Any], group: str) -> list[np.ndarray]:
        shapes = self.param_shapes()[group]
        if group == "influence":
            got = params.get(group, {})
            arrays = [np.asarray(got[p], dtype=float) for p in self.pairs]
            expected = [shapes[p] for p in self.pairs]
        else:
            arrays = [np.asarray(a, dtype=float) for a in params[group]]
            expected = list(shapes)
            if len(arrays) != len(expected):
                raise ValueError(f"params[{group!r}] has {len(arrays)} entries, expected "
                                 f"{len(expected)}")
        for i, (a, shp) in enumerate(zip(arrays, expected, strict=True)):
            if a.shape != tuple(shp):
                raise ValueError(f"params[{group!r}][{i}] has shape {a.shape}, expected {shp}")
        return arrays

    def check_params(self, params: dict[str, Any]) -> None:
        """ValueError unless ``params`` has every group with the right shapes."""
        for group in PARAM_GROUPS:
            if group not in params:
                raise ValueError(f"params has no {group!r} entry")
            self._group_arrays(params, group)

    def pack(self, params: dict[str, Any]) -> dict[str, list[float]]:
        """Stan parameter vectors (column-major per matrix, layers/pairs in order)."""
        out = {}
        for group in PARAM_GROUPS:
            arrays = self._group_arrays(params, group)
            flat = [a.ravel(order="F") for a in arrays]
            out[group] = np.concatenate(flat).tolist() if flat else []
        return out

    def n_params(self) -> dict[str, int]:
        shapes = self.param_shapes()
        n = {g: int(sum(np.prod(s) for s in shapes[g])) for g in ("emission", "bias",
                                                                    "transition")}
        n["influence"] = int(sum(np.prod(s) for s in shapes["influence"].values()))
        return n

    def unpack(self, vectors: dict[str, Any]) -> dict[str, Any]:
        """Inverse of :meth:`pack` (accepts Stan output vectors)."""
        shapes = self.param_shapes()
        out: dict[str, Any] = {}
        for group in PARAM_GROUPS:
            flat = np.asarray(vectors.get(group, []), dtype=float).ravel()
            expected = self.n_params()[group]
            if flat.size != expected:
                raise ValueError(f"{group} has {flat.size} values, expected {expected}")
            keys = self.pairs if group == "influence" else range(self.n_layers)
            shp_list = [shapes[group][k] for k in keys]
            parts, pos = [], 0
            for shp in shp_list:
                size = int(np.prod(shp))
                parts.append(flat[pos:pos + size].reshape(shp, order="F").copy())
                pos += size
            out[group] = dict(zip(self.pairs, parts, strict=True)) if group == "influence" \
                else parts
        return out

    def random_params(self, rng: np.random.Generator, scale: float) -> dict[str, Any]:
        """Parameters drawn from N(0, scale^2) (random starts break the symmetry of the
        hidden states of a label)."""
        n = self.n_params()
        return self.unpack({g: rng.normal(0.0, scale, size=n[g]) for g in PARAM_GROUPS})

    def zero_params(self) -> dict[str, Any]:
        n = self.n_params()
        return self.unpack({g: np.zeros(n[g]) for g in PARAM_GROUPS})
