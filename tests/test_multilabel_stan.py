"""stan/fldcrf_multilabel.stan agrees with the numpy multi-label engine.

log_prob at random parameters = numpy log-likelihood + Gaussian prior kernel, and the
Stan gradient = finite differences of the numpy objective. (The numpy engine is checked
against enumeration in test_multilabel_bruteforce.py.)
"""

from __future__ import annotations

import numpy as np
import oracles
import pytest

from pystanfldcrf import inference
from pystanfldcrf.multilabel import MultiLabelFLDCRF, MultiLabelLayout
from pystanfldcrf.structure import PARAM_GROUPS

pytestmark = pytest.mark.compiler


@pytest.fixture(scope="module")
def stan_model():
    from pystanfldcrf.toolchain import compile as compile_stan
    return compile_stan(MultiLabelFLDCRF.stan_program())


def _problem(n_labels, n_states, D, lengths, inputs, seed, scale=1.0, sigma2=1.0):
    rng = np.random.default_rng(seed)
    layout = MultiLabelLayout.build_multi(list(n_labels), list(n_states), D, inputs)
    params = layout.random_params(rng, scale)
    xs = [rng.normal(size=(t, D)) for t in lengths]
    ys = [np.stack([rng.integers(0, k, size=t) for k in n_labels], axis=1) for t in lengths]
    for li, k in enumerate(n_labels):              # every label occurs: classes_ = 0..K-1
        ys[0][:k, li] = np.arange(k)
    est = MultiLabelFLDCRF(n_layers=len(n_labels), n_states=list(n_states), sigma2=sigma2,
                           standardize=False, layer_inputs=inputs)
    data = est.stan_data(xs, ys)
    assert data["K"] == list(n_labels)
    return layout, params, xs, ys, data, est


def _log_prob(stan_model, layout, params, data):
    df = stan_model.log_prob(layout.pack(params), data, jacobian=False, sig_figs=17)
    return (float(df["lp__"].iloc[0]),
            df.drop(columns=["lp__"]).iloc[0].to_numpy(dtype=float))


CASES = [
    ((2,), (2,), 3, [5, 1, 4], None),
    ((2, 3), (2, 1), 3, [4, 6], None),
    ((3, 2), (1, 2), 4, [5, 3], [[0, 1], [2, 3]]),
    ((2, 2, 2), (1, 2, 1), 2, [3, 4], [[0], [1], [0, 1]]),
]


@pytest.mark.parametrize("case", CASES)
def test_log_prob_equals_numpy_log_likelihood_plus_prior(stan_model, case):
    sigma2 = {"emission": 2.0, "bias": 0.5, "transition": 3.0, "influence": 1.5}
    layout, params, xs, ys, data, est = _problem(*case, seed=7, sigma2=sigma2)
    lp, _ = _log_prob(stan_model, layout, params, data)
    expected = (oracles.multilabel_total_log_likelihood(params, layout, xs, ys)
                + inference.log_prior(params, est._sigma2()))
    assert lp == pytest.approx(expected, rel=1e-10, abs=1e-9)


def test_gradient_equals_finite_differences(stan_model):
    layout, params, xs, ys, data, est = _problem(*CASES[1], seed=8)
    _, grad = _log_prob(stan_model, layout, params, data)
    packed = {g: np.asarray(v, dtype=float) for g, v in layout.pack(params).items()}
    sig = est._sigma2()
    numeric = []
    for g in PARAM_GROUPS:
        for i in range(packed[g].size):
            vals = []
            for sign in (1, -1):
                p = {k: v.copy() for k, v in packed.items()}
                p[g][i] += sign * 1e-5
                vals.append(oracles.multilabel_objective(layout.unpack(p), layout, xs, ys, sig))
            numeric.append((vals[0] - vals[1]) / 2e-5)
    np.testing.assert_allclose(grad, np.array(numeric), rtol=1e-6, atol=1e-6)


def test_large_potentials(stan_model):
    layout, params, xs, ys, data, est = _problem(*CASES[1], seed=9, scale=300.0)
    lp, grad = _log_prob(stan_model, layout, params, data)
    expected = (oracles.multilabel_total_log_likelihood(params, layout, xs, ys)
                + inference.log_prior(params, est._sigma2()))
    assert np.isfinite(lp) and np.all(np.isfinite(grad))
    assert lp == pytest.approx(expected, rel=1e-9)
