"""The command line takes what the library takes: string label classes are read as classes,
kept in the model file and written back by predict; a feature too large to standardise is
refused with the column's name."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pystanfldcrf import FLDCRF
from pystanfldcrf.cli import main
from pystanfldcrf.estimator import FeatureScaleError, weighted_standardization


def _table(labels=("wait", "cross")) -> pd.DataFrame:
    rng = np.random.default_rng(1)
    rows = []
    for s in range(6):
        switch = 4 + s
        for t in range(14):
            y = int(t >= switch)
            rows.append({"seq": f"s{s}", "frame": t, "speed": y + 0.3 * rng.normal(),
                         "dist": rng.normal(), "label": labels[y]})
    return pd.DataFrame(rows)


@pytest.mark.compiler
def test_string_labels_round_trip_through_fit_and_predict(tmp_path, capsys):
    path = tmp_path / "tracks.csv"
    _table().to_csv(path, index=False)
    model = tmp_path / "model.json"
    assert main(["fit", str(path), "--features", "speed,dist", "--layers", "1",
                 "--states", "1", "-o", str(model)]) == 0
    assert "['cross', 'wait']" in capsys.readouterr().out
    assert list(FLDCRF.load(model).classes_) == ["cross", "wait"]
    out = tmp_path / "pred.csv"
    assert main(["predict", str(model), str(path), "-o", str(out)]) == 0
    pred = pd.read_csv(out)
    assert set(pred["predicted"]) <= {"cross", "wait"}
    assert {"p_cross", "p_wait"} <= set(pred.columns)
    truth = _table()["label"].to_numpy()
    assert (pred["predicted"].to_numpy() == truth).mean() > 0.8


def test_numeric_labels_stay_integers(tmp_path):
    from pystanfldcrf.frame_tables import to_sequences

    df = _table(labels=(0, 1))
    seqs = to_sequences(df, ["speed"], labels="required")
    assert seqs.y[0].dtype == np.int64 and set(np.concatenate(seqs.y)) == {0, 1}
    strings = to_sequences(_table(), ["speed"], labels="required")
    assert set(np.concatenate(strings.y)) == {"cross", "wait"}


def test_an_empty_label_is_refused_with_its_row(tmp_path, capsys):
    df = _table()
    df.loc[3, "label"] = None
    path = tmp_path / "t.csv"
    df.to_csv(path, index=False)
    assert main(["fit", str(path), "-o", str(tmp_path / "m.json")]) == 1
    assert "label column 'label' (--label-col) is empty at row 4" in capsys.readouterr().err


def test_a_huge_feature_is_refused_naming_its_column(tmp_path, capsys):
    df = _table()
    df.loc[5, "dist"] = 1e308
    df.loc[20, "dist"] = -1e308
    path = tmp_path / "t.csv"
    df.to_csv(path, index=False)
    rc = main(["fit", str(path), "--features", "speed,dist", "-o", str(tmp_path / "m.json")])
    err = capsys.readouterr().err
    assert rc == 1 and "'dist'" in err and "too large to standardise" in err
    assert not (tmp_path / "m.json").exists()


def test_standardisation_refuses_rather_than_zeroing():
    x = np.array([[1.0, 1e308], [2.0, -1e308], [3.0, 0.0]])
    with pytest.raises(FeatureScaleError) as exc:
        weighted_standardization([x], np.ones(1))
    assert exc.value.feature == 1
    mean, scale = weighted_standardization([x[:, :1]], np.ones(1))
    assert np.isfinite(mean).all() and np.allclose(scale, np.std(x[:, 0]))
