"""pystanfldcrf.frame_tables: reading per-frame tables, column selection, validation, conversion.

Also the helpers the other tests/test_cli_*.py files share (synthetic tables, running the
command line in-process).
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf.cli import main
from pystanfldcrf.frame_tables import (
    PARQUET_HINT,
    Columns,
    TableError,
    predictions_frame,
    read_table,
    select_features,
    to_sequences,
    write_table,
)

TYPES = ["crossing", "stopping", "starting", "standing"]


# ------------------------------------------------------------------ helpers
def make_data(n_seq: int = 8, T: int = 30, seed: int = 1, event: int = 15,
              start: int = 100) -> list[dict]:
    """Sequences with a label-dependent feature f_a, noise f_b and an unused column.

    Crossing/starting sequences are labelled 1 from the event on; stopping/standing 0.
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_seq):
        typ = TYPES[i % 4]
        t = np.arange(T)
        y = ((typ in ("crossing", "starting")) & (t >= event)).astype(int)
        x = np.column_stack([2.0 * y + rng.normal(scale=0.7, size=T), rng.normal(size=T)])
        out.append({"id": f"s{i}", "type": typ, "frames": start + 10 * i + t,
                    "event_frame": start + 10 * i + event, "X": x, "y": y,
                    "other": rng.normal(size=T)})
    return out


def to_frame(data: list[dict], reverse_frames: bool = True) -> pd.DataFrame:
    """The per-frame table of ``make_data`` (frames of each sequence in reverse order, to
    check sorting; sequences keep their order of first appearance)."""
    parts = []
    for s in data:
        part = pd.DataFrame({"seq": s["id"], "frame": s["frames"], "label": s["y"],
                             "type": s["type"], "event_frame": s["event_frame"],
                             "f_a": s["X"][:, 0], "f_b": s["X"][:, 1], "other": s["other"]})
        parts.append(part.iloc[::-1] if reverse_frames else part)
    return pd.concat(parts, ignore_index=True)


def write(df: pd.DataFrame, path) -> str:
    if str(path).endswith(".csv"):
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)
    return str(path)


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# -------------------------------------------------------------------- reading
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_read_and_split_sorts_frames_and_keeps_sequence_order(tmp_path, suffix):
    data = make_data(n_seq=4, T=6)
    df = to_frame(data)
    path = write(df, tmp_path / f"t{suffix}")
    table = read_table(path)
    seqs = to_sequences(table, ["f_a", "f_b"], labels="required", source=path)
    assert seqs.ids == [s["id"] for s in data]
    for got, want in zip(seqs.frames, data, strict=True):
        np.testing.assert_array_equal(got, want["frames"])
    for i, s in enumerate(data):
        np.testing.assert_allclose(seqs.X[i], s["X"], rtol=1e-15)
        np.testing.assert_array_equal(seqs.y[i], s["y"])
    assert seqs.types == [s["type"] for s in data]
    assert seqs.event_frames == [s["event_frame"] for s in data]
    assert seqs.events == [15] * 4        # event frame minus the first frame
    assert seqs.n_frames == 24


def test_events_ignored_and_labels_optional():
    df = to_frame(make_data(n_seq=2, T=5)).drop(columns=["label"])
    seqs = to_sequences(df, ["f_a"], events="ignore")
    assert seqs.y is None and seqs.types is None and not seqs.has_events
    with pytest.raises(TableError, match="label column 'label' \\(--label-col\\)"):
        to_sequences(df, ["f_a"], labels="required")


def test_custom_column_names():
    df = to_frame(make_data(n_seq=2, T=5)).rename(
        columns={"seq": "track", "frame": "t", "label": "cross", "type": "kind",
                 "event_frame": "ev"})
    cols = Columns(seq="track", frame="t", label="cross", type="kind", event="ev")
    seqs = to_sequences(df, ["f_a"], cols, labels="required")
    assert seqs.ids == ["s0", "s1"] and seqs.has_events
    with pytest.raises(TableError, match="'seq' \\(--id-col\\)"):
        to_sequences(df, ["f_a"])


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(TableError, match="t.xlsx.*unknown table format"):
        read_table(tmp_path / "t.xlsx")
    with pytest.raises(TableError, match="nope.csv.*does not exist"):
        read_table(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("seq,frame\n")
    with pytest.raises(TableError, match="empty.csv.*no rows"):
        read_table(tmp_path / "empty.csv")


def test_parquet_without_pyarrow_says_how_to_install(tmp_path, monkeypatch):
    path = write(to_frame(make_data(n_seq=1, T=3)), tmp_path / "t.parquet")
    monkeypatch.setitem(sys.modules, "pyarrow", None)      # import pyarrow -> ImportError
    with pytest.raises(TableError) as err:
        read_table(path)
    assert 'pip install "pystanfldcrf[parquet]"' in PARQUET_HINT
    assert PARQUET_HINT in str(err.value)
    with pytest.raises(TableError, match="pystanfldcrf\\[parquet\\]"):
        write_table(pd.DataFrame({"a": [1]}), tmp_path / "out.parquet")
    assert not (tmp_path / "out.parquet").exists()


# ------------------------------------------------------------------ features
def test_feature_selection_by_name_prefix_set_and_default():
    from pystanfldcrf.features import FEATURE_SETS
    mtn = FEATURE_SETS["mtn"]
    df = pd.DataFrame({"seq": [1], "frame": [0], "label": [0], "zz": [1.0], "f_b": [1.0],
                       "f_a": [2.0], **{c: [0.0] for c in mtn}})
    assert select_features(df, names=["zz", "f_a"]) == ["zz", "f_a"]
    assert select_features(df, prefixes=["f_"]) == ["f_b", "f_a"]          # table order
    assert select_features(df, feature_set="mtn") == mtn
    assert select_features(df, feature_set="mtn", names=["zz"], prefixes=["f_", "z"]) == \
        mtn + ["zz", "f_b", "f_a"]                                          # no duplicates
    assert select_features(df) == ["zz", "f_b", "f_a"] + mtn               # not key columns


def test_feature_selection_errors_name_the_option_and_column():
    df = pd.DataFrame({"seq": [1], "frame": [0], "label": [0], "f_a": [1.0]})
    with pytest.raises(TableError, match="--features names column 'nope'"):
        select_features(df, names=["nope"], source="t.csv")
    with pytest.raises(TableError, match="t.csv: --prefix 'x_' matches no column"):
        select_features(df, prefixes=["x_"], source="t.csv")
    with pytest.raises(TableError, match="--feature-set 'mtn'.*lacks mtn columns"):
        select_features(df, feature_set="mtn", source="t.csv")
    with pytest.raises(TableError, match="label column 'label' \\(--label-col\\) cannot also"):
        select_features(df, names=["f_a", "label"])
    with pytest.raises(TableError, match="no feature columns"):
        select_features(df[["seq", "frame", "label"]])


# ---------------------------------------------------------------- validation
def _bad(df, **kwargs):
    with pytest.raises(TableError) as err:
        to_sequences(df, kwargs.pop("features", ["f_a", "f_b"]), source="t.csv", **kwargs)
    return str(err.value)


def test_non_numeric_feature_names_column_and_row():
    df = to_frame(make_data(n_seq=2, T=4), reverse_frames=False)
    df["f_b"] = df["f_b"].astype(object)
    df.loc[5, "f_b"] = "fast"
    msg = _bad(df)
    assert "feature column 'f_b' is not numeric" in msg
    assert "row 6 (seq 's1', frame 111)" in msg and "'fast'" in msg


@pytest.mark.parametrize("value, kind", [(np.nan, "missing"), (np.inf, "infinite")])
def test_nan_and_inf_features(value, kind):
    df = to_frame(make_data(n_seq=2, T=4), reverse_frames=False)
    df.loc[2, "f_a"] = value
    msg = _bad(df)
    assert "feature column 'f_a' has 1 missing or infinite" in msg
    assert "row 3 (seq 's0', frame 102)" in msg and kind in msg


def test_label_frame_type_and_event_checks():
    base = to_frame(make_data(n_seq=2, T=4), reverse_frames=False)
    df = base.astype({"label": float})
    df.loc[1, "label"] = 0.5
    assert "label column 'label' (--label-col) must hold integers" in _bad(df,
                                                                           labels="required")
    df = base.astype({"label": float})
    df.loc[1, "label"] = np.nan
    assert "label column 'label' (--label-col) has 1 missing" in _bad(df, labels="required")
    df = base.copy()
    df.loc[1, "frame"] = df.loc[0, "frame"]
    assert "seq 's0' has frame 100 twice" in _bad(df)
    df = base.copy()
    df.loc[1, "type"] = "walking"
    assert "must be constant within a sequence; seq 's0'" in _bad(df)
    df.loc[:3, "type"] = "walking"
    assert "type column 'type' (--type-col) of seq 's0' is 'walking'" in _bad(df)
    df = base.copy()
    df.loc[2, "event_frame"] = 7
    assert "event column 'event_frame' (--event-col) must be constant" in _bad(df)
    df = base.drop(index=2)
    assert "seq 's0' skips frames after frame 101" in _bad(df)
    assert to_sequences(df, ["f_a"], events="ignore").frames[0].tolist() == [100, 101, 103]
    assert "missing event column 'event_frame'" in _bad(base.drop(columns=["event_frame"]))
    assert "missing feature column(s) ['zz']" in _bad(base, features=["zz"])


def test_one_class_label():
    df = to_frame(make_data(n_seq=2, T=4))
    df["label"] = 1
    seqs = to_sequences(df, ["f_a"], labels="required", source="t.csv")
    with pytest.raises(TableError, match="t.csv: label column 'label' \\(--label-col\\) has "
                                         "only one class \\(\\[1\\]\\)"):
        seqs.check_trainable()


# ------------------------------------------------------------------ writing
def test_predictions_frame_and_round_trip(tmp_path):
    data = make_data(n_seq=3, T=4)
    seqs = to_sequences(to_frame(data), ["f_a"], source="t")
    proba = [np.column_stack([np.full(4, i / 10), 1 - np.full(4, i / 10)]) for i in range(3)]
    pred = [np.array([0, 1, 1, 0]) + i for i in range(3)]
    df = predictions_frame(seqs, proba, [0, 1], pred)
    assert list(df.columns) == ["seq", "frame", "p_0", "p_1", "predicted"]
    row = df[(df["seq"] == "s2") & (df["frame"] == data[2]["frames"][1])]
    assert row["p_0"].item() == pytest.approx(0.2) and row["predicted"].item() == 3
    for suffix in (".csv", ".parquet"):
        back = read_table(write_table(df, tmp_path / f"p{suffix}"))
        pd.testing.assert_frame_equal(back, df, check_dtype=False)
    with pytest.raises(ValueError, match="proba\\[0\\] has shape"):
        predictions_frame(seqs, [p[:2] for p in proba], [0, 1], pred)


def test_numeric_ids_stay_numeric(tmp_path):
    df = to_frame(make_data(n_seq=2, T=3)).assign(seq=lambda d: d["seq"].str[1:].astype(int))
    seqs = to_sequences(df, ["f_a"])
    assert seqs.ids == [0, 1]
    out = predictions_frame(seqs, [np.full((3, 2), 0.5)] * 2, [0, 1], [np.zeros(3)] * 2)
    back = read_table(write_table(out, tmp_path / "p.parquet"))
    assert back["seq"].tolist() == [0, 0, 0, 1, 1, 1]
    assert pd.api.types.is_integer_dtype(back["seq"])


def test_write_table_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "out.csv"
    path.write_text("old contents\n")

    def boom(self, target, *args, **kwargs):
        with open(target, "w") as fh:
            fh.write("half")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", boom)
    with pytest.raises(OSError, match="disk full"):
        write_table(pd.DataFrame({"a": [1]}), path)
    assert path.read_text() == "old contents\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]     # no temporary left


@pytest.mark.parametrize("command", ["fit", "predict", "evaluate", "stan-data"])
def test_help_shows_an_example(command, capsys):
    with pytest.raises(SystemExit) as ex:
        main([command, "--help"])
    assert ex.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and f"pystanfldcrf {command} " in out
    if command == "stan-data":
        assert "pystanfldcrf toolchain --path fldcrf" in out
        assert "$EXE method=optimize algorithm=bfgs data file=data.json output file=out.csv" \
            in out
