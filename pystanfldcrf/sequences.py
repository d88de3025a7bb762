"""Input validation and conversion for sequence estimators (hmmlearn-style containers).

Sequences of feature vectors come either as a list of ``(T_i, D)`` arrays, as one
concatenated ``(sum T_i, D)`` array with ``lengths=[T_1, ...]`` (no ``lengths``: one
sequence), or as one ``(n, T, D)`` array of equal-length sequences. Per-frame labels come
in the matching container: a list of ``(T_i,)`` arrays or one concatenated ``(sum T_i,)``
array. Every function here raises a :class:`ValueError` naming the problem.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "SequenceInput",
    "as_sequences",
    "as_label_sequences",
    "as_multilabel_sequences",
    "check_lengths",
    "restore_container",
    "concatenate",
]


@dataclass(frozen=True)
class SequenceInput:
    """Validated feature sequences plus the kind of container they came in.

    ``kind`` is ``"list"`` (list/tuple of arrays), ``"concat"`` (one 2-D array with
    ``lengths``) or ``"stacked"`` (one 3-D array); :func:`restore_container` uses it to
    give results back in the caller's container.
    """

    sequences: list[np.ndarray]
    kind: str

    @property
    def lengths(self) -> list[int]:
        return [len(s) for s in self.sequences]

    @property
    def n_features(self) -> int:
        return int(self.sequences[0].shape[1])


def check_lengths(lengths: Any, total: int, name: str = "lengths") -> list[int]:
    """Validate ``lengths`` (positive integers summing to ``total``) and return them."""
    arr = np.asarray(lengths)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D list of sequence lengths")
    if not np.issubdtype(arr.dtype, np.integer):
        if not np.issubdtype(arr.dtype, np.floating) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must contain integers, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    if np.any(arr <= 0):
        bad = int(np.flatnonzero(arr <= 0)[0])
        raise ValueError(f"{name}[{bad}] = {arr[bad]}: empty sequences are not allowed")
    if int(arr.sum()) != total:
        raise ValueError(f"{name} sum to {int(arr.sum())} but the data has {total} frames")
    return [int(v) for v in arr]


def _as_feature_matrix(x: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not a numeric array ({exc})") from None
    if arr.ndim == 1:
        raise ValueError(f"{name} must be 2-D (frames, features), got shape {arr.shape}; "
                         "use x.reshape(-1, 1) for a single feature")
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D (frames, features), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is an empty sequence (0 frames)")
    if arr.shape[1] == 0:
        raise ValueError(f"{name} has no feature columns")
    if not np.all(np.isfinite(arr)):
        row, col = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} has a non-finite value ({arr[row, col]}) at frame {row}, "
                         f"feature {col}")
    return arr


def as_sequences(X: Any, lengths: Sequence[int] | None = None, *,
                 n_features: int | None = None, name: str = "X") -> SequenceInput:
    """Validate feature sequences and return them as a list of float ``(T_i, D)`` arrays.

    Checks: numeric, finite, non-empty, the same feature count in every sequence and
    (when ``n_features`` is given, e.g. the count seen in training) equal to it.
    """
    if isinstance(X, (list, tuple)):
        if lengths is not None:
            raise ValueError(f"lengths is only used with a concatenated {name} array, "
                             f"not with a list of sequences")
        if len(X) == 0:
            raise ValueError(f"{name} has no sequences")
        seqs = [_as_feature_matrix(x, f"{name}[{i}]") for i, x in enumerate(X)]
        kind = "list"
    else:
        try:
            arr = np.asarray(X, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a list of 2-D arrays or a numeric array "
                             "(ragged nested lists are not accepted: pass a list of arrays)"
                             ) from None
        if arr.ndim == 3:
            if lengths is not None:
                raise ValueError(f"lengths is not used with a 3-D (n, T, D) {name}")
            if arr.shape[0] == 0:
                raise ValueError(f"{name} has no sequences")
            seqs = [_as_feature_matrix(x, f"{name}[{i}]") for i, x in enumerate(arr)]
            kind = "stacked"
        else:
            full = _as_feature_matrix(arr, name)
            lens = check_lengths([len(full)] if lengths is None else lengths, len(full))
            seqs = np.split(full, np.cumsum(lens)[:-1])
            kind = "concat"
    widths = {s.shape[1] for s in seqs}
    if len(widths) > 1:
        first = seqs[0].shape[1]
        bad = next(i for i, s in enumerate(seqs) if s.shape[1] != first)
        raise ValueError(f"{name}[{bad}] has {seqs[bad].shape[1]} features but {name}[0] "
                         f"has {first}")
    if n_features is not None and seqs[0].shape[1] != n_features:
        raise ValueError(f"{name} has {seqs[0].shape[1]} features, the model was trained on "
                         f"{n_features}")
    return SequenceInput(list(seqs), kind)


def _as_label_vector(v: Any, name: str) -> np.ndarray:
    arr = np.asarray(v)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of per-frame labels, got shape "
                         f"{arr.shape}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains a non-finite label")
    if arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
        bad = arr[arr != np.round(arr)][0]
        raise ValueError(f"{name} looks continuous (label {bad:g}): per-frame labels are "
                         "classes (integers or strings), not probabilities")
    if arr.dtype.kind == "O":
        raise ValueError(f"{name} has labels of mixed types; use one type (ints or strings)")
    return arr


def _one_per_sequence(y: Any, lengths: Sequence[int], ndim: int, name: str) -> bool:
    """Whether ``y`` is a list/tuple of per-sequence label arrays of ``ndim`` dimensions
    (ValueError when their number is not the number of sequences); else it is one array
    over all frames."""
    if not (isinstance(y, (list, tuple)) and len(y) > 0 and np.ndim(y[0]) == ndim):
        return False
    if len(y) != len(lengths):
        raise ValueError(f"{name} has {len(y)} label sequences but X has {len(lengths)} "
                         "sequences")
    return True


def as_label_sequences(y: Any, lengths: Sequence[int], *, name: str = "y") -> list[np.ndarray]:
    """Split/validate per-frame labels to match sequences of the given lengths.

    ``y`` is a list of 1-D arrays (one per sequence) or one concatenated 1-D array.
    """
    if y is None:
        raise ValueError(f"{name} (per-frame labels) is required")
    if _one_per_sequence(y, lengths, 1, name):
        out = []
        for i, (v, t) in enumerate(zip(y, lengths, strict=True)):
            arr = _as_label_vector(v, f"{name}[{i}]")
            if len(arr) != t:
                raise ValueError(f"{name}[{i}] has {len(arr)} labels but X[{i}] has {t} frames")
            out.append(arr)
        kinds = {a.dtype.kind for a in out}
        if len(kinds) > 1 and not kinds <= {"i", "u"}:
            raise ValueError(f"{name} mixes label types across sequences ({sorted(kinds)})")
        return out
    arr = _as_label_vector(y, name)
    total = int(sum(lengths))
    if len(arr) != total:
        raise ValueError(f"{name} has {len(arr)} labels but X has {total} frames")
    return list(np.split(arr, np.cumsum(lengths)[:-1]))


def as_multilabel_sequences(Y: Any, lengths: Sequence[int], n_layers: int, name: str = "y"
                            ) -> list[np.ndarray]:
    """Per-frame label tuples: a list of (T_i, L) arrays or one (sum T_i, L) array."""
    if Y is None:
        raise ValueError(f"{name} (per-frame labels, one column per layer) is required")
    if _one_per_sequence(Y, lengths, 2, name):
        parts = [np.asarray(v) for v in Y]
        names = [f"{name}[{i}]" for i in range(len(parts))]
    else:
        arr = np.asarray(Y)
        if arr.ndim != 2:
            raise ValueError(f"{name} must be (frames, {n_layers}) labels per sequence (one "
                             f"column per layer), got shape {arr.shape}")
        if len(arr) != sum(lengths):
            raise ValueError(f"{name} has {len(arr)} label rows but X has {sum(lengths)} "
                             "frames")
        parts = np.split(arr, np.cumsum(lengths)[:-1])
        names = [f"{name}[{i}]" for i in range(len(parts))]
    for v, t, nm in zip(parts, lengths, names, strict=True):
        if v.ndim != 2 or v.shape[1] != n_layers:
            raise ValueError(f"{nm} must have shape (frames, {n_layers}) (one label column per "
                             f"layer), got {v.shape}")
        if len(v) != t:
            raise ValueError(f"{nm} has {len(v)} label rows but the sequence has {t} frames")
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise ValueError(f"{nm} contains a non-finite label")
    return parts


def concatenate(seqs: Sequence[np.ndarray]) -> np.ndarray:
    """Concatenate per-sequence arrays along the frame axis."""
    return np.concatenate(list(seqs), axis=0)


def restore_container(outputs: list[np.ndarray], kind: str) -> list[np.ndarray] | np.ndarray:
    """Give per-sequence results back in the container the input came in.

    ``"list"`` -> list, ``"concat"`` -> one array concatenated over frames,
    ``"stacked"`` -> one array stacked over sequences.
    """
    if kind == "list":
        return list(outputs)
    if kind == "concat":
        return concatenate(outputs)
    if kind == "stacked":
        return np.stack(outputs)
    raise ValueError(f"unknown container kind {kind!r}")
