"""The FLDCRF estimator: training through Stan, inference, containers, errors, files."""

from __future__ import annotations

import json
import subprocess
import warnings

import numpy as np
import oracles
import pytest

from pystanfldcrf import FLDCRF
from pystanfldcrf.model import ConvergenceWarning
from pystanfldcrf.structure import PARAM_GROUPS


def phase_sequences(n_seq: int, seed: int, d_noise: int = 1):
    """Labels with hidden sub-phases.

    Label 0 ("wait") shows up in two hidden phases, feature 0 near -2 or near +2; label
    1 ("go") has feature 0 near 0. No linear function of the features separates the
    labels frame by frame, so a linear-chain CRF (one state per label) cannot fit them,
    while an LDCRF with two hidden states per label can. Extra columns are noise.
    """
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for _ in range(n_seq):
        segments = []
        label = int(rng.integers(0, 2))
        for _ in range(int(rng.integers(3, 6))):
            segments.append((label, int(rng.integers(4, 9))))
            label = 1 - label
        x_parts, y_parts = [], []
        for label, n in segments:
            center = 0.0 if label == 1 else float(rng.choice([-2.0, 2.0]))
            f0 = center + 0.4 * rng.normal(size=n)
            x_parts.append(np.column_stack([f0, rng.normal(size=(n, d_noise))]))
            y_parts.append(np.full(n, label))
        xs.append(np.concatenate(x_parts))
        ys.append(np.concatenate(y_parts))
    return xs, ys


def accuracy(pred, ys):
    return float(np.mean(np.concatenate(pred) == np.concatenate(ys)))


@pytest.fixture(scope="module")
def data():
    return phase_sequences(24, seed=0), phase_sequences(24, seed=1)


@pytest.fixture(scope="module")
def ldcrf(data):
    (xs, ys), _ = data
    return FLDCRF(n_layers=1, n_states=2, random_state=0).fit(xs, ys)


@pytest.fixture(scope="module")
def fldcrf(data):
    (xs, ys), _ = data
    return FLDCRF(n_layers=2, n_states=2, random_state=0).fit(xs, ys)


# ---------------------------------------------------------------- learning
@pytest.mark.compiler
def test_ldcrf_beats_lccrf_on_hidden_sub_phases(data, ldcrf):
    (xs, ys), (xt, yt) = data
    lccrf = FLDCRF(n_layers=1, n_states=1, random_state=0).fit(xs, ys)
    acc_lc = accuracy(lccrf.predict(xt, mode="smooth"), yt)
    acc_ld = accuracy(ldcrf.predict(xt, mode="smooth"), yt)
    assert acc_ld > 0.9
    assert acc_ld > acc_lc + 0.1
    assert ldcrf.score(xt, yt) > lccrf.score(xt, yt)


@pytest.mark.compiler
def test_fitted_objective_is_a_stationary_point(data):
    (xs, ys), _ = data
    m = FLDCRF(n_layers=1, n_states=2, random_state=0, tol_rel_grad=1e2).fit(xs, ys)
    assert m.converged_
    layout, sig = m.layout_, m._sigma2()
    zs = [(x - m.mean_) / m.scale_ for x in xs]
    yi = [np.searchsorted(m.classes_, y) for y in ys]
    packed = {g: np.asarray(v, dtype=float) for g, v in layout.pack(m.params_).items()}
    h = 1e-5
    grad = []
    for g in PARAM_GROUPS:
        for i in range(packed[g].size):
            vals = []
            for sign in (1, -1):
                p = {k: v.copy() for k, v in packed.items()}
                p[g][i] += sign * h
                vals.append(oracles.objective(layout.unpack(p), layout, zs, yi, "full", sig))
            grad.append((vals[0] - vals[1]) / (2 * h))
    grad = np.abs(np.array(grad))
    assert grad.max() < 1e-3
    # and the Stan objective is the numpy objective
    assert m.objective_ == pytest.approx(m.objective(xs, ys), rel=1e-9)
    # moving away from the optimum lowers the objective: a maximum, not a saddle
    rng = np.random.default_rng(0)
    for _ in range(3):
        p = {k: v + 1e-2 * rng.normal(size=v.shape) for k, v in packed.items()}
        assert oracles.objective(layout.unpack(p), layout, zs, yi, "full", sig) < \
            m.objective_


@pytest.mark.compiler
def test_fit_is_deterministic_for_a_seed(data, ldcrf):
    (xs, ys), _ = data
    again = FLDCRF(n_layers=1, n_states=2, random_state=0).fit(xs, ys)
    for g in ("emission", "bias", "transition"):
        for a, b in zip(ldcrf.params_[g], again.params_[g], strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.compiler
def test_restarts_keep_the_best_objective(data):
    (xs, ys), _ = data
    m = FLDCRF(n_layers=1, n_states=2, n_restarts=3, random_state=1, init_scale=1.0)
    m.fit(xs[:8], ys[:8])
    objectives = [r["objective"] for r in m.restarts_]
    assert len(objectives) == 3
    assert m.objective_ == max(objectives)
    assert len({r["seed"] for r in m.restarts_}) == 3


@pytest.mark.compiler
def test_non_converged_run_is_reported(data):
    (xs, ys), _ = data
    m = FLDCRF(n_layers=1, n_states=2, max_iter=3, random_state=0)
    with pytest.warns(ConvergenceWarning, match="Maximum number of iterations"):
        m.fit(xs[:6], ys[:6])
    assert m.converged_ is False
    assert m.n_iter_ == 3


@pytest.mark.compiler
def test_fit_result_and_params_layout(fldcrf):
    m = fldcrf
    assert m.converged_, m.termination_
    assert m.fit_.__class__.__name__ == "CmdStanMLE"
    np.testing.assert_array_equal(m.classes_, [0, 1])
    S = 2 * 2
    assert [w.shape for w in m.params_["emission"]] == [(S, 2), (S, 2)]
    assert [b.shape for b in m.params_["bias"]] == [(S,), (S,)]
    assert [a.shape for a in m.params_["transition"]] == [(S, S), (S, S)]
    assert list(m.params_["influence"]) == [(0, 1)]
    assert m.params_["influence"][(0, 1)].shape == (S, S)
    # params_ are exactly the optimizer's output
    np.testing.assert_allclose(m.layout_.pack(m.params_)["transition"],
                               m.fit_.stan_variable("transition"), rtol=0, atol=0)


# ------------------------------------------------------------- inference API
@pytest.mark.compiler
def test_containers_and_modes(data, fldcrf):
    _, (xt, yt) = data
    m = fldcrf
    proba = m.predict_proba(xt, mode="filter")
    assert isinstance(proba, list) and len(proba) == len(xt)
    assert all(p.shape == (len(x), 2) for p, x in zip(proba, xt, strict=True))
    np.testing.assert_allclose(np.concatenate(proba).sum(axis=1), 1.0)
    lengths = [len(x) for x in xt]
    flat = m.predict_proba(np.concatenate(xt), lengths=lengths, mode="smooth")
    assert isinstance(flat, np.ndarray) and flat.shape == (sum(lengths), 2)
    np.testing.assert_allclose(flat, np.concatenate(m.predict_proba(xt, mode="smooth")))
    dec = m.decode(np.concatenate(xt), lengths=lengths)
    assert dec.shape == (sum(lengths),)
    assert accuracy(m.decode(xt), yt) > 0.85
    assert m.score(np.concatenate(xt), np.concatenate(yt), lengths=lengths) == \
        pytest.approx(m.score(xt, yt))


@pytest.mark.compiler
def test_online_filter_equals_offline_filter(data, fldcrf):
    _, (xt, _) = data
    f = fldcrf.online_filter()
    for x in xt[:3]:
        f.reset()
        online = np.array([f.update(row) for row in x])
        np.testing.assert_allclose(online, fldcrf.predict_proba([x])[0], atol=1e-12)


@pytest.mark.compiler
def test_string_labels_and_save_load(tmp_path, data):
    (xs, ys), (xt, _) = data
    names = np.array(["go", "wait"])             # label 0 = wait, 1 = go
    ys_str = [names[1 - y] for y in ys[:10]]
    m = FLDCRF(n_layers=1, n_states=2, standardize=False, random_state=0)
    m.fit(xs[:10], ys_str)
    np.testing.assert_array_equal(m.classes_, ["go", "wait"])
    pred = m.predict(xt[:3])
    assert pred[0].dtype.kind == "U" and set(np.concatenate(pred)) <= {"go", "wait"}
    path = tmp_path / "model.json"
    m.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "pystanfldcrf.FLDCRF" and doc["version"] == 1
    m2 = FLDCRF.load(path)
    assert m2.fit_ is None
    np.testing.assert_array_equal(m2.classes_, m.classes_)
    for a, b in zip(m.predict_proba(xt[:3], mode="smooth"),
                    m2.predict_proba(xt[:3], mode="smooth"), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=0)
    assert m2.score(xt[:3], [names[1 - y] for y in data[1][1][:3]]) == \
        pytest.approx(m.score(xt[:3], [names[1 - y] for y in data[1][1][:3]]))
    assert m2.metadata_ == {}
    m.save(path, metadata={"table": {"features": ["a", "b"]}})
    assert FLDCRF.load(path).metadata_ == {"table": {"features": ["a", "b"]}}
    with pytest.raises(ValueError, match="metadata must be a dict"):
        m.save(tmp_path / "other.json", metadata=["not", "a", "dict"])
    assert not (tmp_path / "other.json").exists()
    path.write_text(json.dumps({**doc, "version": 99}))
    with pytest.raises(ValueError, match="version 99"):
        FLDCRF.load(path)


@pytest.mark.compiler
def test_stan_data_runs_the_executable_by_hand(tmp_path, data, ldcrf):
    """stan_data is the exact data: a CmdStan-style command line on it reproduces the fit."""
    (xs, ys), _ = data
    run = ldcrf.restarts_[0]
    (tmp_path / "data.json").write_text(json.dumps(ldcrf.stan_data(xs, ys)))
    (tmp_path / "init.json").write_text(json.dumps(run["init"]))
    out = tmp_path / "out.csv"
    cmd = [str(FLDCRF.compiled_program().exe_file), "optimize", "algorithm=bfgs", "iter=2000",
           "jacobian=0",
           "data", f"file={tmp_path / 'data.json'}", f"init={tmp_path / 'init.json'}",
           "random", f"seed={run['seed']}", "output", f"file={out}", "sig_figs=17"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    rows = [line for line in out.read_text().splitlines() if line and line[0] != "#"]
    header, values = rows[0].split(","), np.array(rows[-1].split(","), dtype=float)
    got = {g: values[[i for i, h in enumerate(header) if h.split(".")[0] == g]]
           for g in PARAM_GROUPS}
    packed = ldcrf.layout_.pack(ldcrf.params_)
    for g in ("emission", "bias", "transition"):
        np.testing.assert_allclose(got[g], packed[g], rtol=1e-12, atol=1e-12)
    assert values[header.index("lp__")] == pytest.approx(ldcrf.objective_, rel=1e-12)


# ------------------------------------------------------------------ errors
def test_bad_input_errors():
    m = FLDCRF(n_layers=1, n_states=1)
    x = [np.zeros((5, 2)), np.ones((4, 2))]
    y = [np.zeros(5, int), np.ones(4, int)]
    bad_x = [x[0].copy(), x[1]]
    bad_x[0][2, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        m.stan_data(bad_x, y)
    with pytest.raises(ValueError, match="non-finite"):
        m.stan_data([x[0], np.full((4, 2), np.inf)], y)
    with pytest.raises(ValueError, match="y\\[1\\] has 3 labels but X\\[1\\] has 4"):
        m.stan_data(x, [y[0], np.ones(3, int)])
    with pytest.raises(ValueError, match="empty"):
        m.stan_data([x[0], np.zeros((0, 2))], y)
    with pytest.raises(ValueError, match="lengths sum to 8"):
        m.stan_data(np.concatenate(x), np.concatenate(y), lengths=[5, 3])
    with pytest.raises(ValueError, match="empty sequences"):
        m.stan_data(np.concatenate(x), np.concatenate(y), lengths=[9, 0])
    with pytest.raises(ValueError, match="features"):
        m.stan_data([x[0], np.zeros((4, 3))], y)
    with pytest.raises(ValueError, match="at least 2"):
        m.stan_data(x, [np.zeros(5, int), np.zeros(4, int)])
    with pytest.raises(ValueError, match="2 label sequences but X has 1"):
        m.stan_data([x[0]], y)
    with pytest.raises(ValueError, match="partition"):
        FLDCRF(partition="nope").stan_data(x, y)
    with pytest.raises(ValueError, match="sigma2"):
        FLDCRF(sigma2={"emision": 1.0}).stan_data(x, y)
    with pytest.raises(ValueError, match="sigma2"):
        FLDCRF(sigma2=-1.0).stan_data(x, y)
    with pytest.raises(ValueError, match="layer_inputs\\[1\\]"):
        FLDCRF(n_layers=2, layer_inputs=[[0], [5]]).stan_data(x, y)
    with pytest.raises(ValueError, match="n_states has 3 entries"):
        FLDCRF(n_layers=2, n_states=[1, 2, 3]).stan_data(x, y)
    with pytest.raises(RuntimeError, match="not fitted"):
        m.predict_proba(x)


def test_predict_time_errors_on_a_fitted_model():
    """Errors that need a fitted model, checked on one built from known parameters."""
    from pystanfldcrf.structure import Layout
    layout = Layout.build(2, 1, 1, 2)
    m = FLDCRF(n_layers=1, n_states=1)
    m.classes_ = np.array([3, 7])
    m.layout_, m.n_features_in_ = layout, 2
    m.mean_, m.scale_ = np.zeros(2), np.ones(2)
    m.params_ = layout.random_params(np.random.default_rng(0), 1.0)
    x = [np.zeros((5, 2))]
    assert m.predict(x)[0].shape == (5,)
    with pytest.raises(ValueError, match="trained on 2"):
        m.predict_proba([np.zeros((5, 3))])
    with pytest.raises(ValueError, match="not seen in training: \\[5\\]"):
        m.score(x, [np.array([3, 7, 5, 3, 3])])
    with pytest.raises(ValueError, match="mode"):
        m.predict_proba(x, mode="future")
    f = m.online_filter()
    with pytest.raises(ValueError, match="trained on 2"):
        f.update(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        f.update(np.array([0.0, np.nan]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert f.update(np.zeros(2)).shape == (2,)


def test_sequence_containers_round_trip():
    """Lists stay lists, concatenated arrays stay concatenated, 3-D arrays stay 3-D."""
    from pystanfldcrf.sequences import as_label_sequences, as_sequences, restore_container
    rng = np.random.default_rng(0)
    stacked = rng.normal(size=(3, 4, 2))
    s = as_sequences(stacked)
    assert s.kind == "stacked" and s.lengths == [4, 4, 4] and s.n_features == 2
    out = restore_container([x[:, :1] for x in s.sequences], s.kind)
    assert isinstance(out, np.ndarray) and out.shape == (3, 4, 1)
    flat = as_sequences(stacked.reshape(12, 2), lengths=[5, 7])
    assert flat.kind == "concat" and flat.lengths == [5, 7]
    np.testing.assert_array_equal(restore_container(flat.sequences, flat.kind),
                                  stacked.reshape(12, 2))
    one = as_sequences(stacked[0])
    assert one.kind == "concat" and one.lengths == [4]
    labels = as_label_sequences(np.array(["a", "b"] * 6), [5, 7])
    assert [len(v) for v in labels] == [5, 7] and labels[1][0] == "b"
    with pytest.raises(ValueError, match="lengths is only used"):
        as_sequences([stacked[0]], lengths=[4])
    with pytest.raises(ValueError, match="2-D"):
        as_sequences([np.zeros(4)])
    with pytest.raises(ValueError, match="integers"):
        as_sequences(stacked.reshape(12, 2), lengths=[5.5, 6.5])


def test_predictions_keep_the_input_container():
    from pystanfldcrf.structure import Layout
    layout = Layout.build(2, 2, 2, 2)
    m = FLDCRF(n_layers=2, n_states=2)
    m.classes_ = np.array(["cross", "wait"])
    m.layout_, m.n_features_in_ = layout, 2
    m.mean_, m.scale_ = np.zeros(2), np.ones(2)
    m.params_ = layout.random_params(np.random.default_rng(1), 1.0)
    stacked = np.random.default_rng(2).normal(size=(3, 6, 2))
    p = m.predict_proba(stacked, mode="smooth")
    assert p.shape == (3, 6, 2)
    np.testing.assert_allclose(p[1], m.predict_proba([stacked[1]], mode="smooth")[0])
    assert m.predict(stacked).shape == (3, 6)
    assert m.decode(stacked).shape == (3, 6)
    assert set(np.unique(m.decode(stacked))) <= {"cross", "wait"}
