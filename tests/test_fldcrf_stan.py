"""The Stan program agrees with the numpy engine: log density and gradient.

log_prob(params) of stan/fldcrf.stan minus the Gaussian prior must equal the numpy
log-likelihood at the same parameters, and its gradient must equal finite differences of
the numpy objective. (The numpy engine itself is checked against brute-force enumeration
in test_fldcrf_bruteforce.py.)
"""

from __future__ import annotations

import numpy as np
import oracles
import pytest

from pystanfldcrf import FLDCRF, inference
from pystanfldcrf.structure import PARAM_GROUPS, Layout

pytestmark = pytest.mark.compiler


@pytest.fixture(scope="module")
def stan_model():
    from pystanfldcrf.toolchain import compile as compile_stan
    from pystanfldcrf.toolchain import stan_dir
    return compile_stan(stan_dir() / "fldcrf.stan")


def _problem(n_states, K, D, lengths, partition, seed, scale=1.0, layer_inputs=None,
             sigma2=1.0, grainsize=None):
    rng = np.random.default_rng(seed)
    layout = Layout.build(K, list(n_states), len(n_states), D, layer_inputs)
    params = layout.random_params(rng, scale)
    xs = [rng.normal(size=(t, D)) for t in lengths]
    ys = [rng.integers(0, K, size=t) for t in lengths]
    ys[0][:K] = np.arange(K)                 # every label occurs, so classes_ = 0..K-1
    est = FLDCRF(n_layers=len(n_states), n_states=list(n_states), partition=partition,
                 sigma2=sigma2, standardize=False, layer_inputs=layer_inputs,
                 grainsize=grainsize)
    data = est.stan_data(xs, ys)
    assert data["K"] == K
    return layout, params, xs, ys, data, est


def _log_prob(stan_model, layout, params, data):
    df = stan_model.log_prob(layout.pack(params), data, jacobian=False, sig_figs=17)
    lp = float(df["lp__"].iloc[0])
    grad = df.drop(columns=["lp__"]).iloc[0].to_numpy(dtype=float)
    return lp, grad


CASES = [
    # n_states, K, D, lengths, partition, layer_inputs
    ((1,), 2, 3, [5, 1, 7], "full", None),
    ((3,), 2, 3, [6, 4], "full", None),
    ((2,), 3, 2, [4, 6, 2], "consistent", None),
    ((2, 2), 2, 3, [5, 1, 8], "full", None),
    ((2, 2), 2, 3, [5, 3, 8], "consistent", None),
    ((2, 3), 2, 4, [6, 2], "full", [[0, 1], [2, 3]]),
    ((1, 2), 3, 3, [4, 5], "consistent", [[0, 2], [1]]),
    ((2, 1, 2), 2, 2, [4, 3], "full", None),
    ((2, 1, 2), 2, 2, [4, 3], "consistent", [[0], [1], [0, 1]]),
]


@pytest.mark.parametrize("case", CASES)
def test_log_density_equals_numpy(stan_model, case):
    n_states, K, D, lengths, partition, inputs = case
    sigma2 = {"emission": 2.0, "bias": 0.5, "transition": 3.0, "influence": 1.5}
    layout, params, xs, ys, data, est = _problem(n_states, K, D, lengths, partition, seed=3,
                                                 layer_inputs=inputs, sigma2=sigma2)
    lp, _ = _log_prob(stan_model, layout, params, data)
    loglik = inference.total_log_likelihood(params, layout, xs, ys, partition)
    prior = inference.log_prior(params, est._sigma2())
    assert lp - prior == pytest.approx(loglik, rel=1e-10, abs=1e-9)


def _numeric_gradient(fn, layout, params, h=1e-5):
    packed = {g: np.asarray(v, dtype=float) for g, v in layout.pack(params).items()}
    out = []
    for g in PARAM_GROUPS:
        for i in range(packed[g].size):
            vals = []
            for sign in (1, -1):
                p = {k: v.copy() for k, v in packed.items()}
                p[g][i] += sign * h
                vals.append(fn(layout.unpack(p)))
            out.append((vals[0] - vals[1]) / (2 * h))
    return np.array(out)


@pytest.mark.parametrize("case", [CASES[1], CASES[4], CASES[5]])
def test_gradient_equals_finite_differences_of_numpy_objective(stan_model, case):
    n_states, K, D, lengths, partition, inputs = case
    layout, params, xs, ys, data, est = _problem(n_states, K, D, lengths, partition, seed=5,
                                                 layer_inputs=inputs)
    _, grad = _log_prob(stan_model, layout, params, data)
    sig = est._sigma2()
    numeric = _numeric_gradient(
        lambda p: oracles.objective(p, layout, xs, ys, partition, sig), layout, params)
    assert grad.shape == numeric.shape
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-6)


def test_large_potentials_are_stable(stan_model):
    """Potentials of magnitude ~1e3: finite and equal to numpy."""
    for partition in ("full", "consistent"):
        layout, params, xs, ys, data, est = _problem((2, 2), 2, 3, [5, 4], partition, seed=8,
                                                     scale=300.0)
        lp, grad = _log_prob(stan_model, layout, params, data)
        loglik = inference.total_log_likelihood(params, layout, xs, ys, partition)
        prior = inference.log_prior(params, est._sigma2())
        assert np.isfinite(lp) and np.all(np.isfinite(grad))
        assert lp - prior == pytest.approx(loglik, rel=1e-9)


@pytest.fixture(scope="module")
def reference_model():
    """stan/fldcrf_reference.stan: the forward algorithm in Stan, over reduce_sum tasks."""
    from pystanfldcrf.toolchain import compile as compile_stan
    from pystanfldcrf.toolchain import stan_dir
    return compile_stan(stan_dir() / "fldcrf_reference.stan")


def test_reference_program_equals_numpy(reference_model):
    for case in (CASES[4], CASES[5], CASES[8]):
        n_states, K, D, lengths, partition, inputs = case
        layout, params, xs, ys, data, est = _problem(n_states, K, D, lengths, partition,
                                                     seed=9, layer_inputs=inputs)
        lp, _ = _log_prob(reference_model, layout, params, data)
        loglik = inference.total_log_likelihood(params, layout, xs, ys, partition)
        assert lp - inference.log_prior(params, est._sigma2()) == pytest.approx(loglik,
                                                                                rel=1e-10)


def test_grainsize_does_not_change_the_density(reference_model):
    stan_model = reference_model
    results = []
    for grain in (None, 1, 2):
        layout, params, xs, ys, data, _ = _problem((2, 2), 2, 3, [5, 1, 8, 3], "full",
                                                   seed=6, grainsize=grain)
        results.append(_log_prob(stan_model, layout, params, data))
    for lp, grad in results[1:]:
        assert lp == pytest.approx(results[0][0], rel=1e-12)
        np.testing.assert_allclose(grad, results[0][1], rtol=1e-10, atol=1e-12)


def test_threaded_tasks_give_the_same_density(reference_model, monkeypatch):
    """With STAN_THREADS, reduce_sum of the reference program really splits the sequences
    into tasks (the serial build always runs one task): every split gives the serial
    density and gradient."""
    from pystanfldcrf.toolchain import compile as compile_stan
    from pystanfldcrf.toolchain import stan_dir
    stan_model = reference_model
    threaded = compile_stan(stan_dir() / "fldcrf_reference.stan", threads=True)
    monkeypatch.setenv("STAN_NUM_THREADS", "2")
    for partition in ("full", "consistent"):
        layout, params, xs, ys, data, _ = _problem((2, 2), 2, 3, [5, 1, 8, 3, 6], partition,
                                                   seed=7)
        lp, grad = _log_prob(stan_model, layout, params, data)
        for grain in (1, 2, 5):
            lp_t, grad_t = _log_prob(threaded, layout, params, {**data, "grainsize": grain})
            assert lp_t == pytest.approx(lp, rel=1e-12)
            np.testing.assert_allclose(grad_t, grad, rtol=1e-10, atol=1e-12)
