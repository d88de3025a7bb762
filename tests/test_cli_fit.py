"""`pystanfldcrf fit` end to end on small tables (CSV and Parquet), CLI = Python API, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_cli_tables import make_data, run_cli, to_frame, write

from pystanfldcrf import FLDCRF

pytestmark = pytest.mark.compiler

FAST = ["--layers", "2", "--states", "2", "--max-iter", "300"]


def _params_equal(a: FLDCRF, b: FLDCRF) -> bool:
    pa, pb = a.layout_.pack(a.params_), b.layout_.pack(b.params_)
    return all(np.array_equal(pa[g], pb[g]) for g in pa)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_fit_end_to_end_prints_summary_and_saves(tmp_path, capsys, suffix):
    data = make_data()
    table = write(to_frame(data), tmp_path / f"train{suffix}")
    out = tmp_path / "model.json"
    rc, stdout, err = run_cli(["fit", table, "--prefix", "f_", *FAST, "-o", out], capsys)
    assert rc == 0, err
    m = FLDCRF.load(out)
    assert m.classes_.tolist() == [0, 1] and m.n_features_in_ == 2
    assert m.layout_.n_states == (2, 2)
    assert f"8 sequences, {8 * 30} frames, 2 features" in stdout
    assert f"objective {m.objective_:.6f}" in stdout
    assert f"iterations {m.n_iter_}," in stdout
    assert "converged: yes" in stdout and m.converged_
    assert " s\n" in stdout.split("objective", 2)[-1]                  # the time is printed
    doc = json.loads(out.read_text())
    assert doc["metadata"]["table"]["features"] == ["f_a", "f_b"]
    assert doc["metadata"]["table"]["columns"]["seq"] == "seq"
    # the model learnt something: f_a carries the label
    pred = m.predict([s["X"] for s in data])
    acc = np.mean(np.concatenate(pred) == np.concatenate([s["y"] for s in data]))
    assert acc > 0.9


def test_cli_fit_equals_python_api_fit(tmp_path, capsys):
    data = make_data()
    table = write(to_frame(data), tmp_path / "train.parquet")
    X = [s["X"] for s in data]
    y = [s["y"] for s in data]
    argv = ["fit", table, "--features", "f_a,f_b", "--layers", "2", "--states", "2,1",
            "--partition", "consistent", "--sigma2", "emission=0.5,transition=2",
            "--restarts", "2", "--seed", "7", "--max-iter", "300", "--init-scale", "0.3"]
    rc, _, err = run_cli([*argv, "-o", tmp_path / "cli.json"], capsys)
    assert rc == 0, err
    cli = FLDCRF.load(tmp_path / "cli.json")
    api = FLDCRF(n_layers=2, n_states=[2, 1], partition="consistent",
                 sigma2={"emission": 0.5, "transition": 2.0}, n_restarts=2, random_state=7,
                 max_iter=300, init_scale=0.3).fit(X, y)
    assert cli.get_params() == api.get_params()
    assert _params_equal(cli, api)
    np.testing.assert_array_equal(cli.mean_, api.mean_)
    assert cli.objective_ == api.objective_
    # ... and the comparison is sensitive: another seed gives other parameters
    rc, _, err = run_cli([*argv[:-6], "--seed", "8", *argv[-4:], "-o", tmp_path / "s8.json"],
                         capsys)
    assert rc == 0, err
    assert not _params_equal(FLDCRF.load(tmp_path / "s8.json"), api)


def test_csv_fit_matches_api_fit_to_rounding(tmp_path, capsys):
    data = make_data(n_seq=4, T=20)
    table = write(to_frame(data), tmp_path / "train.csv")
    rc, _, err = run_cli(["fit", table, "--prefix", "f_", "--layers", "1", "--states", "2",
                          "--no-standardize", "-o", tmp_path / "m.json"], capsys)
    assert rc == 0, err
    cli = FLDCRF.load(tmp_path / "m.json")
    api = FLDCRF(n_layers=1, n_states=2, standardize=False).fit(
        [s["X"] for s in data], [s["y"] for s in data])
    pc, pa = cli.layout_.pack(cli.params_), api.layout_.pack(api.params_)
    for g in pc:
        np.testing.assert_allclose(pc[g], pa[g], rtol=1e-6, atol=1e-9)
    assert not cli.standardize and np.all(cli.scale_ == 1.0)


def assert_cli_error(capsys, argv, *needles, out=None):
    rc, stdout, err = run_cli(argv, capsys)
    assert rc == 1, (stdout, err)
    assert err.startswith("error: ")
    for n in needles:
        assert n in err, err
    if out is not None:
        assert not os.path.exists(out)
    return err


@pytest.fixture
def train_df():
    return to_frame(make_data(n_seq=4, T=10, event=5), reverse_frames=False)


def test_fit_errors_name_the_column(tmp_path, capsys, train_df):
    out = tmp_path / "m.json"
    t = write(train_df, tmp_path / "t.csv")
    assert_cli_error(capsys, ["fit", t, "--features", "f_a,speed", *FAST, "-o", out],
                  "t.csv", "'speed'", "--features", out=out)
    assert_cli_error(capsys, ["fit", t, "--prefix", "f_", "--label-col", "cross", *FAST,
                           "-o", out], "t.csv", "label column 'cross' (--label-col)", out=out)
    bad = train_df.astype({"f_b": object})
    bad.loc[7, "f_b"] = "n/a?"
    t2 = write(bad, tmp_path / "nonnum.csv")
    assert_cli_error(capsys, ["fit", t2, "--prefix", "f_", *FAST, "-o", out], "nonnum.csv",
                  "feature column 'f_b' is not numeric", "row 8", out=out)
    nan = train_df.copy()
    nan.loc[3, "f_a"] = np.nan
    t3 = write(nan, tmp_path / "nan.parquet")
    assert_cli_error(capsys, ["fit", t3, "--prefix", "f_", *FAST, "-o", out], "nan.parquet",
                  "feature column 'f_a' has 1 missing", out=out)
    one = train_df.assign(label=0)
    t4 = write(one, tmp_path / "one.csv")
    assert_cli_error(capsys, ["fit", t4, "--prefix", "f_", *FAST, "-o", out], "one.csv",
                  "label column 'label' (--label-col) has only one class", out=out)
    # default features = every non-key column: the string column is named
    named = train_df.assign(video="v1")
    t5 = write(named, tmp_path / "video.csv")
    assert_cli_error(capsys, ["fit", t5, *FAST, "-o", out], "feature column 'video'",
                  "--features", out=out)


def test_fit_option_errors(tmp_path, capsys, train_df):
    t = write(train_df, tmp_path / "t.csv")
    out = tmp_path / "m.json"
    assert_cli_error(capsys, ["fit", t, "--states", "2,x", "-o", out], "--states", out=out)
    assert_cli_error(capsys, ["fit", t, "--layers", "2", "--states", "2,2,2", "-o", out],
                  "--states", "--layers", out=out)
    assert_cli_error(capsys, ["fit", t, "--sigma2", "emision=1", "-o", out], "--sigma2",
                  "'emision'", out=out)
    assert_cli_error(capsys, ["fit", t, "--sigma2", "-1", "-o", out], "--sigma2", out=out)
    assert_cli_error(capsys, ["fit", t, "--restarts", "0", "-o", out], "--restarts", out=out)
    assert_cli_error(capsys, ["fit", t, "--threads", "0", "-o", out], "--threads", out=out)
    assert_cli_error(capsys, ["fit", t, "-o", tmp_path / "no" / "m.json"], "-o/--output",
                  "does not exist")
    assert_cli_error(capsys, ["fit", tmp_path / "missing.csv", "-o", out], "missing.csv",
                  "does not exist", out=out)


def test_failed_fit_leaves_existing_model_untouched(tmp_path, capsys, train_df):
    out = tmp_path / "m.json"
    out.write_text("previous model")
    t = write(train_df.assign(label=1), tmp_path / "t.csv")
    assert_cli_error(capsys, ["fit", t, "--prefix", "f_", *FAST, "-o", out], "only one class")
    assert out.read_text() == "previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "t.csv"]


def test_not_converged_is_reported(tmp_path, capsys, train_df):
    t = write(train_df, tmp_path / "t.csv")
    out = tmp_path / "m.json"
    argv = ["fit", t, "--prefix", "f_", "--layers", "2", "--states", "2", "--max-iter", "2"]
    rc, stdout, err = run_cli([*argv, "--require-converged", "-o", out], capsys)
    assert rc == 1 and "did not converge" in err and "--require-converged" in err
    assert "converged: no" in stdout and "NOT converged" in stdout
    assert not out.exists()
    rc, stdout, err = run_cli([*argv, "-o", out], capsys)
    assert rc == 0 and "did not converge" in err
    assert FLDCRF.load(out).converged_ is False


def test_real_process_exit_code(tmp_path, train_df):
    t = write(train_df.assign(label=0), tmp_path / "t.csv")
    out = tmp_path / "m.json"
    proc = subprocess.run([sys.executable, "-m", "pystanfldcrf", "fit", t, "--prefix", "f_",
                           "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "label column 'label' (--label-col) has only one class" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_fit_with_a_named_feature_set(tmp_path, capsys):
    from pystanfldcrf.features import FEATURE_SETS
    data = make_data(n_seq=4, T=10, event=5)
    df = to_frame(data)
    rng = np.random.default_rng(3)
    mtn = FEATURE_SETS["mtn"]
    for i, c in enumerate(mtn):                         # f_a in one column, noise elsewhere
        df[c] = df["f_a"] if i == 4 else rng.normal(size=len(df))
    table = write(df, tmp_path / "mtn.parquet")
    out = tmp_path / "m.json"
    rc, stdout, err = run_cli(["fit", table, "--feature-set", "mtn", "--layers", "1",
                               "--states", "1", "-o", out], capsys)
    assert rc == 0, err
    assert json.loads(out.read_text())["metadata"]["table"]["features"] == mtn
    assert FLDCRF.load(out).n_features_in_ == len(mtn) == 27
    assert_cli_error(capsys, ["fit", table, "--feature-set", "mtn+spa", "-o", tmp_path / "x.json"],
                  "--feature-set 'mtn+spa'", "spa", out=tmp_path / "x.json")
