"""Per-sequence weights: sum_n w_n log P(y_n | x_n) - prior.

A weight of 2 must be the same objective as giving the sequence twice (Stan log density
and gradient at any parameters, and the fitted optimum, standardisation included); a
weight of 0 the same as leaving it out; bad weights and sigma2 <= 0 are refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest

from pystanfldcrf import FLDCRF
from pystanfldcrf.multilabel import MultiLabelFLDCRF, MultiLabelLayout
from pystanfldcrf.structure import Layout

pytestmark = pytest.mark.compiler


@pytest.fixture(scope="module")
def single_model():
    return FLDCRF.compiled_program()


@pytest.fixture(scope="module")
def multi_model():
    from pystanfldcrf.toolchain import compile as compile_stan
    return compile_stan(MultiLabelFLDCRF.stan_program())


def _log_prob(model, layout, params, data):
    df = model.log_prob(layout.pack(params), data, jacobian=False, sig_figs=17)
    return (float(df["lp__"].iloc[0]),
            df.drop(columns=["lp__"]).iloc[0].to_numpy(dtype=float))


def _sequences(rng, lengths, D, K, multi_layers=0):
    xs = [rng.normal(size=(t, D)) for t in lengths]
    if multi_layers:
        ys = [rng.integers(0, K, size=(t, multi_layers)) for t in lengths]
        ys[1][:K] = np.arange(K)[:, None]
    else:
        ys = [rng.integers(0, K, size=t) for t in lengths]
        ys[1][:K] = np.arange(K)
    return xs, ys


@pytest.mark.parametrize("partition", ["full", "consistent"])
def test_weight_two_is_the_sequence_twice_single_label(single_model, partition):
    rng = np.random.default_rng(3)
    xs, ys = _sequences(rng, [4, 6, 3], D=3, K=2)
    est = FLDCRF(n_layers=2, n_states=[2, 1], partition=partition, standardize=False)
    layout = Layout.build(2, [2, 1], 2, 3, None)
    params = layout.random_params(rng, 1.0)
    weighted = est.stan_data(xs, ys, sample_weight=[2.0, 1.0, 0.0])
    twice = est.stan_data([xs[0], xs[0], xs[1]], [ys[0], ys[0], ys[1]])
    lp_w, g_w = _log_prob(single_model, layout, params, weighted)
    lp_2, g_2 = _log_prob(single_model, layout, params, twice)
    np.testing.assert_allclose(lp_w, lp_2, rtol=1e-12)
    np.testing.assert_allclose(g_w, g_2, rtol=1e-9, atol=1e-12)
    # and weights do change the density (the test could fail)
    lp_1, _ = _log_prob(single_model, layout, params, est.stan_data(xs, ys))
    assert abs(lp_1 - lp_w) > 1e-3


def test_weight_two_is_the_sequence_twice_multilabel(multi_model):
    rng = np.random.default_rng(4)
    xs, ys = _sequences(rng, [5, 4, 2], D=2, K=2, multi_layers=2)
    est = MultiLabelFLDCRF(n_layers=2, n_states=[1, 2], standardize=False)
    layout = MultiLabelLayout.build_multi([2, 2], [1, 2], 2, None)
    params = layout.random_params(rng, 1.0)
    weighted = est.stan_data(xs, ys, sample_weight=[0.0, 2.0, 1.0])
    twice = est.stan_data([xs[1], xs[1], xs[2]], [ys[1], ys[1], ys[2]])
    lp_w, g_w = _log_prob(multi_model, layout, params, weighted)
    lp_2, g_2 = _log_prob(multi_model, layout, params, twice)
    np.testing.assert_allclose(lp_w, lp_2, rtol=1e-12)
    np.testing.assert_allclose(g_w, g_2, rtol=1e-9, atol=1e-12)


def test_fitted_optimum_with_weight_two_equals_duplicating():
    rng = np.random.default_rng(5)
    xs, ys = _sequences(rng, [12, 9, 15, 7], D=2, K=2)
    xs = [x + 3.0 for x in xs]                  # standardisation matters
    kw = dict(n_layers=1, n_states=2, algorithm="lbfgs", random_state=1,
              tol_rel_grad=1e2, tol_rel_obj=1)
    a = FLDCRF(**kw).fit(xs, ys, sample_weight=[2, 1, 1, 1])
    b = FLDCRF(**kw).fit([xs[0], *xs], [ys[0], *ys])
    c = FLDCRF(**kw).fit(xs, ys)
    np.testing.assert_allclose(a.mean_, b.mean_, rtol=1e-12)
    np.testing.assert_allclose(a.scale_, b.scale_, rtol=1e-12)
    np.testing.assert_allclose(a.objective_, b.objective_, rtol=1e-6)
    assert abs(a.objective_ - c.objective_) > 1e-3 * abs(c.objective_)
    for g in ("emission", "bias", "transition"):
        for pa, pb in zip(a.params_[g], b.params_[g], strict=True):
            np.testing.assert_allclose(pa, pb, atol=2e-3)
    # score with the same weights is the weighted log-likelihood
    np.testing.assert_allclose(a.score(xs, ys, sample_weight=[2, 1, 1, 1]),
                               a.score([xs[0], *xs], [ys[0], *ys]), rtol=1e-10)


@pytest.mark.parametrize("weights, match", [
    ([1.0, -1.0, 1.0], r"sample_weight\[1\] = -1.0.*>= 0"),
    ([1.0, 1.0], r"one weight per sequence \(3\)"),
    ([1.0, np.nan, 1.0], r"sample_weight\[1\] is nan.*finite"),
    ([0.0, 0.0, 0.0], "all zero"),
    ([[1.0, 1.0, 1.0]], "one weight per sequence"),
    (["a", "b", "c"], "sample_weight must be numbers"),
])
def test_bad_weights_are_refused_by_name(weights, match):
    rng = np.random.default_rng(6)
    xs, ys = _sequences(rng, [4, 5, 3], D=2, K=2)
    with pytest.raises(ValueError, match=match):
        FLDCRF(n_layers=1, n_states=1).fit(xs, ys, sample_weight=weights)
    with pytest.raises(ValueError, match=match):
        FLDCRF(n_layers=1, n_states=1).stan_data(xs, ys, sample_weight=weights)
    xm = [np.stack([y, 1 - y], axis=1) for y in ys]
    with pytest.raises(ValueError, match=match):
        MultiLabelFLDCRF(n_layers=2, n_states=1).fit(xs, xm, sample_weight=weights)


def test_stan_programs_refuse_zero_prior_variance(single_model, multi_model, caplog):
    rng = np.random.default_rng(7)
    xs, ys = _sequences(rng, [4, 5, 3], D=2, K=2)
    est = FLDCRF(n_layers=1, n_states=1, standardize=False)
    layout = Layout.build(2, [1], 1, 2, None)
    data = est.stan_data(xs, ys)
    data["sigma2"] = [1.0, 1.0, 0.0, 1.0]
    with pytest.raises(RuntimeError, match="log_prob"):
        _log_prob(single_model, layout, layout.random_params(rng, 0.1), data)
    assert "sigma2[3] must be > 0" in caplog.text   # Stan's message (cmdstanpy logs it)
    xm = [np.stack([y, 1 - y], axis=1) for y in ys]
    mest = MultiLabelFLDCRF(n_layers=2, n_states=1, standardize=False)
    mlayout = MultiLabelLayout.build_multi([2, 2], [1, 1], 2, None)
    mdata = mest.stan_data(xs, xm)
    mdata["sigma2"] = [0.0, 1.0, 1.0, 1.0]
    with pytest.raises(RuntimeError, match="log_prob"):
        _log_prob(multi_model, mlayout, mlayout.random_params(rng, 0.1), mdata)
    assert "sigma2[1] must be > 0" in caplog.text
