"""Per-frame tables (CSV or Parquet) to lists of sequences and back, for the command line.

A table holds one row per frame of one or more pedestrian tracks:

- a sequence id column (default ``seq``) and a frame column (default ``frame``, integer
  frame numbers; rows are sorted by frame within a sequence, duplicates are an error);
- a label column (default ``label``, integer or string classes, e.g. 0 = not crossing, 1 =
  crossing) for training and plain evaluation;
- optional ``type`` (one of :data:`pystanfldcrf.evaluation.SEQUENCE_TYPES`) and
  ``event_frame`` (the frame number of the event, constant per sequence) columns for the
  time-aligned evaluation;
- feature columns, selected by name, by prefix or by a named feature set of
  :data:`pystanfldcrf.features.FEATURE_SETS` (default: every other column).

Sequences keep the order in which their ids first appear. Every check raises a
:class:`TableError` (a ValueError) naming the file, the column and, where it helps, the
row (1-based data row, header not counted), sequence and frame at fault.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pystanfldcrf.atomic import atomic_path

__all__ = [
    "CSV_SUFFIXES",
    "PARQUET_SUFFIXES",
    "Columns",
    "SequenceTable",
    "TableError",
    "check_output_path",
    "predictions_frame",
    "read_table",
    "select_features",
    "table_format",
    "to_sequences",
    "write_table",
]

CSV_SUFFIXES = (".csv",)
PARQUET_SUFFIXES = (".parquet", ".pq")
PARQUET_HINT = 'Parquet tables need pyarrow: pip install "pystanfldcrf[parquet]"'


class TableError(ValueError):
    """A per-frame table (or an option about it) is not usable; the message says why."""


@dataclass(frozen=True)
class Columns:
    """Names of the key columns, and the command-line option that sets each."""

    seq: str = "seq"
    frame: str = "frame"
    label: str = "label"
    type: str = "type"
    event: str = "event_frame"

    OPTIONS = {"seq": "--id-col", "frame": "--frame-col", "label": "--label-col",
               "type": "--type-col", "event": "--event-col"}

    def keys(self) -> list[str]:
        """All key column names (never used as features)."""
        return [self.seq, self.frame, self.label, self.type, self.event]

    def describe(self, role: str) -> str:
        """E.g. "label column 'y' (--label-col)"."""
        return f"{role} column {getattr(self, role)!r} ({self.OPTIONS[role]})"

    def as_dict(self) -> dict[str, str]:
        return {role: getattr(self, role) for role in self.OPTIONS}


# ------------------------------------------------------------------------ files
def table_format(path: str | os.PathLike[str], option: str = "table") -> str:
    """"csv" or "parquet" from the file name's suffix (TableError for anything else)."""
    suffix = Path(path).suffix.lower()
    if suffix in CSV_SUFFIXES:
        return "csv"
    if suffix in PARQUET_SUFFIXES:
        return "parquet"
    raise TableError(f"{option} {str(path)!r}: unknown table format {suffix or '(no suffix)'!r}"
                     f"; use one of {', '.join(CSV_SUFFIXES + PARQUET_SUFFIXES)}")


def _require_pyarrow() -> None:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise TableError(PARQUET_HINT) from None


def read_table(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read a CSV or Parquet table (by suffix)."""
    path = Path(path)
    fmt = table_format(path)
    if not path.is_file():
        raise TableError(f"table {str(path)!r} does not exist")
    try:
        if fmt == "parquet":
            _require_pyarrow()
            df = pd.read_parquet(path, engine="pyarrow")
        else:
            df = pd.read_csv(path)
    except TableError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types for unreadable files
        raise TableError(f"table {str(path)!r}: cannot read it as {fmt} ({exc})") from None
    if df.empty:
        raise TableError(f"table {str(path)!r} has no rows")
    df.columns = [str(c) for c in df.columns]
    return df


def check_output_path(path: str | os.PathLike[str], option: str, table: bool = True) -> Path:
    """Validate an output path before any work: its folder exists, its suffix is known."""
    path = Path(path)
    if table:
        if table_format(path, option) == "parquet":
            _require_pyarrow()
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise TableError(f"{option} {str(path)!r}: folder {str(parent)!r} does not exist")
    if path.is_dir():
        raise TableError(f"{option} {str(path)!r} is a folder, expected a file name")
    return path


def write_table(df: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write ``df`` as CSV or Parquet (by suffix) atomically: temporary file + os.replace."""
    path = Path(path)
    fmt = table_format(path, "output")
    if fmt == "parquet":
        _require_pyarrow()
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            df.to_parquet(tmp, index=False, engine="pyarrow")
        else:
            df.to_csv(tmp, index=False)
    return path


# -------------------------------------------------------------------- features
def select_features(df: pd.DataFrame, columns: Columns = Columns(), *,
                    names: Sequence[str] | None = None, prefixes: Sequence[str] | None = None,
                    feature_set: str | None = None, source: str = "table") -> list[str]:
    """Feature column names: a named feature set, then names, then prefix matches (in
    table order), without duplicates. With no selection at all: every column that is not
    a key column. Key columns are never features."""
    have = list(df.columns)
    keys = set(columns.keys())
    out: list[str] = []
    if feature_set:
        from pystanfldcrf.features import feature_columns
        try:
            out += feature_columns(feature_set, have)
        except ValueError as exc:
            raise TableError(f"{source}: --feature-set {feature_set!r}: {exc}") from None
    for name in names or []:
        if name not in have:
            raise TableError(f"{source}: --features names column {name!r}, which the table "
                             f"lacks (columns: {_short_list(have)})")
        out.append(name)
    for prefix in prefixes or []:
        found = [c for c in have if c.startswith(prefix) and c not in keys]
        if not found:
            raise TableError(f"{source}: --prefix {prefix!r} matches no column (columns: "
                             f"{_short_list(have)})")
        out += found
    if not (feature_set or names or prefixes):
        out = [c for c in have if c not in keys]
        if not out:
            raise TableError(f"{source}: no feature columns (every column is a key column: "
                             f"{have}); select features with --features, --prefix or "
                             "--feature-set")
    out = list(dict.fromkeys(out))
    for role in Columns.OPTIONS:
        if getattr(columns, role) in out:
            raise TableError(f"{source}: {columns.describe(role)} cannot also be a feature")
    return out


def _short_list(items: Sequence[str], n: int = 12) -> str:
    items = list(items)
    text = ", ".join(repr(c) for c in items[:n])
    return text + (f", ... ({len(items)} in all)" if len(items) > n else "")


# ------------------------------------------------------------------- sequences
@dataclass
class SequenceTable:
    """A table split into sequences (each sorted by frame).

    ids: sequence ids (table order of first appearance); frames: (T_i,) int frame numbers;
    X: (T_i, D) float features in ``features`` order; y: (T_i,) int labels or None; types:
    sequence types or None; events: event index *within* each sequence (event frame minus
    the first frame) or None; event_frames: the event frame numbers or None.
    """

    source: str
    columns: Columns
    features: list[str]
    ids: list[Any]
    frames: list[np.ndarray]
    X: list[np.ndarray]
    y: list[np.ndarray] | None = None
    types: list[str] | None = None
    events: list[int] | None = None
    event_frames: list[int] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(sum(len(f) for f in self.frames))

    @property
    def has_events(self) -> bool:
        return self.types is not None and self.events is not None

    def classes(self) -> np.ndarray:
        """Sorted distinct labels (TableError when there are no labels)."""
        if self.y is None:
            raise TableError(f"{self.source}: no {self.columns.describe('label')}")
        return np.unique(np.concatenate(self.y))

    def check_trainable(self) -> None:
        """At least two distinct labels (an FLDCRF needs K >= 2)."""
        classes = self.classes()
        if len(classes) < 2:
            raise TableError(f"{self.source}: {self.columns.describe('label')} has only one "
                             f"class ({classes.tolist()}); training needs at least 2")


def _where(df: pd.DataFrame, pos: int, columns: Columns) -> str:
    row = df.iloc[pos]
    parts = [f"row {pos + 1}"]
    for role in ("seq", "frame"):
        name = getattr(columns, role)
        if name in df.columns:
            parts.append(f"{role} {row[name]!r}" if role == "seq" else f"frame {row[name]}")
    return " (".join([parts[0], ", ".join(parts[1:]) + ")"]) if len(parts) > 1 else parts[0]


def _numeric(df: pd.DataFrame, name: str, what: str, source: str, columns: Columns,
             integer: bool = False, allow_missing: bool = False) -> np.ndarray:
    """A column as float (or int64 with ``integer``), with errors naming the column/row."""
    col = df[name]
    if pd.api.types.is_bool_dtype(col):
        col = col.astype(int)
    values = pd.to_numeric(col, errors="coerce")
    bad = values.isna() & col.notna()
    if bad.any():
        pos = int(np.flatnonzero(bad.to_numpy())[0])
        raise TableError(f"{source}: {what} is not numeric: {_where(df, pos, columns)} holds "
                         f"{col.iloc[pos]!r}" + _hint(what))
    arr = values.to_numpy(dtype=float)
    finite = np.isfinite(arr)
    if not allow_missing and not finite.all():
        pos = int(np.flatnonzero(~finite)[0])
        kind = "missing (NaN)" if np.isnan(arr[pos]) else "infinite"
        raise TableError(f"{source}: {what} has {int((~finite).sum())} missing or infinite "
                         f"value(s); the first, at {_where(df, pos, columns)}, is {kind}")
    if integer:
        frac = finite & (arr != np.round(arr))
        if frac.any():
            pos = int(np.flatnonzero(frac)[0])
            raise TableError(f"{source}: {what} must hold integers: {_where(df, pos, columns)} "
                             f"holds {arr[pos]!r}")
    return arr


def _hint(what: str) -> str:
    if what.startswith("feature"):
        return " (choose numeric feature columns with --features, --prefix or --feature-set)"
    return ""


def _per_sequence(values: np.ndarray, starts: np.ndarray, stops: np.ndarray, ids: list,
                  what: str, source: str) -> list:
    out = []
    for sid, a, b in zip(ids, starts, stops, strict=True):
        v = values[a:b]
        first = v[0]
        same = (v == first) | (pd.isna(v) & pd.isna(first))
        if not np.all(same):
            other = v[np.flatnonzero(~same)[0]]
            raise TableError(f"{source}: {what} must be constant within a sequence; seq "
                             f"{sid!r} has {first!r} and {other!r}")
        out.append(first)
    return out


def _labels(df: pd.DataFrame, columns: Columns, source: str) -> np.ndarray:
    """The label column: int64 classes when it is numeric (integers), else its values as
    string classes (e.g. ``cross`` / ``wait``), as ``FLDCRF.fit`` takes them."""
    col = df[columns.label]
    what = columns.describe("label")
    number = pd.to_numeric(col, errors="coerce").notna()
    text = col.notna() & ~number
    if pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col) or not text.any():
        return _numeric(df, columns.label, what, source, columns,
                        integer=True).astype(np.int64)
    if number.any():   # numbers and text: a typo in a numeric column, not class names
        pos = int(np.flatnonzero(text.to_numpy())[0])
        raise TableError(f"{source}: {what} is not numeric: {_where(df, pos, columns)} holds "
                         f"{col.iloc[pos]!r} among numbers (class names must all be text)")
    if col.isna().any():
        pos = int(np.flatnonzero(col.isna().to_numpy())[0])
        raise TableError(f"{source}: {what} is empty at {_where(df, pos, columns)}")
    return col.astype(str).to_numpy(dtype=str)


def to_sequences(df: pd.DataFrame, features: Sequence[str], columns: Columns = Columns(), *,
                 labels: str = "optional", events: str = "auto", source: str = "table"
                 ) -> SequenceTable:
    """Split a per-frame table into sequences.

    labels: "required" (a missing label column is an error), "optional" (read it when
    present) or "ignore". events: "required", "auto" (use the type and event columns when
    both are present; one without the other is an error) or "ignore".
    """
    have = set(df.columns)
    for role in ("seq", "frame"):
        if getattr(columns, role) not in have:
            raise TableError(f"{source}: missing {columns.describe(role)}")
    missing = [c for c in features if c not in have]
    if missing:
        raise TableError(f"{source}: missing feature column(s) {missing}")
    use_labels = labels == "required" or (labels == "optional" and columns.label in have)
    if use_labels and columns.label not in have:
        raise TableError(f"{source}: missing {columns.describe('label')}")
    use_events = False
    if events != "ignore":
        present = [role for role in ("type", "event") if getattr(columns, role) in have]
        if events == "required" or len(present) == 1:
            for role in ("type", "event"):
                if getattr(columns, role) not in have:
                    raise TableError(f"{source}: missing {columns.describe(role)} (the "
                                     "time-aligned evaluation needs both the type and the "
                                     "event column)")
        use_events = len(present) == 2

    seq_col = df[columns.seq]
    if seq_col.isna().any():
        pos = int(np.flatnonzero(seq_col.isna().to_numpy())[0])
        raise TableError(f"{source}: {columns.describe('seq')} is empty at row {pos + 1}")
    frame = _numeric(df, columns.frame, columns.describe("frame"), source, columns,
                     integer=True)
    codes, uniques = pd.factorize(seq_col, sort=False)
    order = np.lexsort((frame, codes))          # by sequence (first appearance), then frame
    codes_sorted = codes[order]
    frame_sorted = frame[order].astype(np.int64)
    dup = (np.diff(codes_sorted) == 0) & (np.diff(frame_sorted) == 0)
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise TableError(f"{source}: seq {uniques[codes_sorted[i]]!r} has frame "
                         f"{frame_sorted[i]} twice in the {columns.describe('frame')}")
    bounds = np.flatnonzero(np.diff(codes_sorted)) + 1
    starts = np.concatenate([[0], bounds])
    stops = np.concatenate([bounds, [len(order)]])
    ids = [v.item() if isinstance(v, np.generic) else v for v in uniques]

    feats = np.column_stack([
        _numeric(df, c, f"feature column {c!r}", source, columns) for c in features
    ]) if len(features) else np.zeros((len(df), 0))
    feats = feats[order]
    out = SequenceTable(source=source, columns=columns, features=list(features), ids=ids,
                        frames=[frame_sorted[a:b] for a, b in zip(starts, stops, strict=True)],
                        X=[feats[a:b] for a, b in zip(starts, stops, strict=True)])
    if use_labels:
        lab = _labels(df, columns, source)[order]
        out.y = [lab[a:b] for a, b in zip(starts, stops, strict=True)]
    if use_events:
        types = df[columns.type].to_numpy(dtype=object)[order]
        out.types = [str(t) for t in _per_sequence(types, starts, stops, ids,
                                                   columns.describe("type"), source)]
        from pystanfldcrf.evaluation import SEQUENCE_TYPES
        for sid, t in zip(ids, out.types, strict=True):
            if t not in SEQUENCE_TYPES:
                raise TableError(f"{source}: {columns.describe('type')} of seq {sid!r} is "
                                 f"{t!r}; expected one of {list(SEQUENCE_TYPES)}")
        ev = _numeric(df, columns.event, columns.describe("event"), source, columns,
                      integer=True)[order]
        ev_frames = [int(v) for v in _per_sequence(ev, starts, stops, ids,
                                                   columns.describe("event"), source)]
        for sid, fr in zip(ids, out.frames, strict=True):
            gaps = np.flatnonzero(np.diff(fr) != 1)
            if gaps.size:
                raise TableError(f"{source}: seq {sid!r} skips frames after frame "
                                 f"{fr[gaps[0]]} ({columns.describe('frame')}); the "
                                 "time-aligned evaluation needs one row per frame")
        out.event_frames = ev_frames
        out.events = [e - int(fr[0]) for e, fr in zip(ev_frames, out.frames, strict=True)]
    return out


# ---------------------------------------------------------------------- back out
def probability_column(label: Any) -> str:
    """Name of the probability column of a class, e.g. ``p_1``."""
    return f"p_{label}"


def predictions_frame(table: SequenceTable, proba: Sequence[np.ndarray], classes: Sequence,
                      predicted: Sequence[np.ndarray]) -> pd.DataFrame:
    """One row per frame: sequence id, frame, one probability column per class
    (:func:`probability_column`), and the predicted label."""
    lengths = [len(f) for f in table.frames]
    for i, (p, t) in enumerate(zip(proba, lengths, strict=True)):
        if np.shape(p) != (t, len(classes)):
            raise ValueError(f"proba[{i}] has shape {np.shape(p)}, expected ({t}, "
                             f"{len(classes)})")
    cols: dict[str, Any] = {
        table.columns.seq: np.repeat(np.asarray(table.ids, dtype=object), lengths),
        table.columns.frame: np.concatenate(table.frames),
    }
    stacked = np.concatenate([np.asarray(p, dtype=float) for p in proba])
    for k, c in enumerate(classes):
        cols[probability_column(c)] = stacked[:, k]
    cols["predicted"] = np.concatenate([np.asarray(v) for v in predicted])
    df = pd.DataFrame(cols)
    seq = pd.Series(table.ids)
    if pd.api.types.is_numeric_dtype(seq):
        df[table.columns.seq] = df[table.columns.seq].astype(seq.dtype)
    else:
        df[table.columns.seq] = df[table.columns.seq].astype(str)
    return df
