"""The fast programs (C++ forward-backward with an analytic gradient) equal the reference.

stan/fldcrf.stan and stan/fldcrf_multilabel.stan compute the log-likelihood and its
gradient in fldcrf_likelihood.hpp; stan/fldcrf_reference.stan and
stan/fldcrf_multilabel_reference.stan compute it with a forward algorithm written in
Stan (reverse-mode autodiff). At random parameters, log density and gradient must agree
to 1e-8 relative, and the fast gradient must equal central finite differences of the
numpy objective (itself checked against enumeration of all paths), for single-label
(both partitions), multi-label, per-layer inputs, sequence weights and potentials large
enough to force the exact log-space path.
"""

from __future__ import annotations

import numpy as np
import oracles
import pytest

from pystanfldcrf import FLDCRF, inference
from pystanfldcrf.multilabel import MultiLabelFLDCRF, MultiLabelLayout
from pystanfldcrf.structure import PARAM_GROUPS, Layout
from pystanfldcrf.toolchain import compile as compile_stan
from pystanfldcrf.toolchain import stan_dir

pytestmark = pytest.mark.compiler


@pytest.fixture(scope="module")
def single():
    return (compile_stan(stan_dir() / "fldcrf.stan"),
            compile_stan(stan_dir() / "fldcrf_reference.stan"))


@pytest.fixture(scope="module")
def multi():
    return (compile_stan(stan_dir() / "fldcrf_multilabel.stan"),
            compile_stan(stan_dir() / "fldcrf_multilabel_reference.stan"))


def _log_prob(model, layout, params, data):
    df = model.log_prob(layout.pack(params), data, jacobian=False, sig_figs=17)
    return (float(df["lp__"].iloc[0]),
            df.drop(columns=["lp__"]).iloc[0].to_numpy(dtype=float))


def _assert_close(fast, ref, rtol=1e-8):
    lp_f, g_f = fast
    lp_r, g_r = ref
    assert abs(lp_f - lp_r) <= rtol * abs(lp_r)
    scale = max(1.0, float(np.max(np.abs(g_r))))
    np.testing.assert_allclose(g_f, g_r, rtol=rtol, atol=rtol * scale)


def _finite_differences(f, layout, params, h=1e-5):
    packed = layout.pack(params)
    out = []
    for g in PARAM_GROUPS:
        for i in range(len(packed[g])):
            up = {k: np.array(v, dtype=float) for k, v in packed.items()}
            dn = {k: np.array(v, dtype=float) for k, v in packed.items()}
            up[g][i] += h
            dn[g][i] -= h
            out.append((f(layout.unpack(up)) - f(layout.unpack(dn))) / (2 * h))
    return np.asarray(out)


SINGLE = [
    # n_states, K, D, lengths, partition, layer_inputs, weights
    ((1,), 2, 3, [5, 1, 7], "full", None, None),
    ((3,), 2, 3, [6, 4], "full", None, [0.5, 2.0]),
    ((2,), 3, 2, [4, 6, 2], "consistent", None, None),
    ((2, 2), 2, 3, [5, 1, 8], "full", None, None),
    ((2, 2), 2, 3, [5, 3, 8], "consistent", None, [1.0, 0.0, 3.0]),
    ((2, 3), 2, 4, [6, 2], "full", [[0, 1], [2, 3]], None),
    ((1, 2), 3, 3, [4, 5], "consistent", [[0, 2], [1]], None),
    ((2, 1, 2), 2, 2, [4, 3], "full", None, None),
    ((2, 1, 2), 2, 2, [4, 3], "consistent", [[0], [1], [0, 1]], None),
]


def _single_problem(case, seed, scale=1.0):
    n_states, K, D, lengths, partition, inputs, weights = case
    rng = np.random.default_rng(seed)
    layout = Layout.build(K, list(n_states), len(n_states), D, inputs)
    params = layout.random_params(rng, scale)
    xs = [rng.normal(size=(t, D)) for t in lengths]
    ys = [rng.integers(0, K, size=t) for t in lengths]
    ys[0][:K] = np.arange(K)
    est = FLDCRF(n_layers=len(n_states), n_states=list(n_states), partition=partition,
                 standardize=False, layer_inputs=inputs)
    return layout, params, xs, ys, est.stan_data(xs, ys, sample_weight=weights)


@pytest.mark.parametrize("case", SINGLE)
def test_single_label_equals_reference_program(single, case):
    fast, ref = single
    layout, params, _, _, data = _single_problem(case, seed=11)
    _assert_close(_log_prob(fast, layout, params, data), _log_prob(ref, layout, params, data))


@pytest.mark.parametrize("case", [SINGLE[1], SINGLE[4], SINGLE[5], SINGLE[8]])
def test_single_label_gradient_equals_finite_differences(single, case):
    fast, _ = single
    layout, params, xs, ys, data = _single_problem(case, seed=12)
    w = np.asarray(data["seq_weight"])
    sig = {g: 1.0 for g in PARAM_GROUPS}

    def objective(p):
        ll = sum(wi * inference.log_likelihood(p, layout, x, y, case[4])
                 for wi, x, y in zip(w, xs, ys, strict=True))
        return ll + inference.log_prior(p, sig)

    lp, grad = _log_prob(fast, layout, params, data)
    np.testing.assert_allclose(lp, objective(params), rtol=1e-10)
    np.testing.assert_allclose(grad, _finite_differences(objective, layout, params),
                               rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("partition", ["full", "consistent"])
def test_large_potentials_take_the_exact_path(single, partition):
    """Potentials of size ~1e3 underflow the scaled sums: the log-space path must give
    the reference's value and gradient."""
    fast, ref = single
    case = ((2, 2), 2, 3, [6, 4], partition, None, None)
    layout, params, _, _, data = _single_problem(case, seed=13, scale=300.0)
    _assert_close(_log_prob(fast, layout, params, data), _log_prob(ref, layout, params, data))


MULTI = [
    ((2,), (2,), 3, [5, 1, 4], None, None),
    ((2, 3), (2, 1), 3, [4, 6], None, [2.0, 0.5]),
    ((3, 2), (1, 2), 4, [5, 3], [[0, 1], [2, 3]], None),
    ((2, 2, 2), (1, 2, 1), 2, [3, 4], [[0], [1], [0, 1]], None),
]


def _multi_problem(case, seed, scale=1.0):
    n_labels, n_states, D, lengths, inputs, weights = case
    rng = np.random.default_rng(seed)
    layout = MultiLabelLayout.build_multi(list(n_labels), list(n_states), D, inputs)
    params = layout.random_params(rng, scale)
    xs = [rng.normal(size=(t, D)) for t in lengths]
    ys = [np.stack([rng.integers(0, k, size=t) for k in n_labels], axis=1) for t in lengths]
    for li, k in enumerate(n_labels):
        ys[0][:k, li] = np.arange(k)
    est = MultiLabelFLDCRF(n_layers=len(n_labels), n_states=list(n_states),
                           standardize=False, layer_inputs=inputs)
    return layout, params, xs, ys, est.stan_data(xs, ys, sample_weight=weights)


@pytest.mark.parametrize("case", MULTI)
def test_multilabel_equals_reference_program(multi, case):
    fast, ref = multi
    layout, params, _, _, data = _multi_problem(case, seed=21)
    _assert_close(_log_prob(fast, layout, params, data), _log_prob(ref, layout, params, data))


def test_multilabel_gradient_equals_finite_differences(multi):
    fast, _ = multi
    case = MULTI[2]
    layout, params, xs, ys, data = _multi_problem(case, seed=22)
    sig = {g: 1.0 for g in PARAM_GROUPS}

    def objective(p):
        return oracles.multilabel_objective(p, layout, xs, ys, sig)

    lp, grad = _log_prob(fast, layout, params, data)
    np.testing.assert_allclose(lp, objective(params), rtol=1e-10)
    np.testing.assert_allclose(grad, _finite_differences(objective, layout, params),
                               rtol=1e-6, atol=1e-6)


def test_multilabel_large_potentials(multi):
    fast, ref = multi
    layout, params, _, _, data = _multi_problem(MULTI[1], seed=23, scale=300.0)
    _assert_close(_log_prob(fast, layout, params, data), _log_prob(ref, layout, params, data))


class _ReferenceFLDCRF(FLDCRF):
    _program = "fldcrf_reference"


@pytest.mark.parametrize("partition", ["full", "consistent"])
def test_fit_reaches_the_reference_programs_optimum(single, partition):
    """Same data, start and seed: Stan's BFGS on the fast program ends where it ends on
    the reference program (objective to 1e-6 relative, parameters close)."""
    rng = np.random.default_rng(31)
    xs = [rng.normal(size=(int(t), 3)) for t in rng.integers(8, 20, size=12)]
    ys = [(x[:, 0] + 0.5 * rng.normal(size=len(x)) > 0).astype(int) for x in xs]
    kw = dict(n_layers=2, n_states=2, partition=partition, random_state=3)
    fast = FLDCRF(**kw).fit(xs, ys)
    ref = _ReferenceFLDCRF(**kw).fit(xs, ys)
    assert fast.objective_ == pytest.approx(ref.objective_, rel=1e-6)
    assert fast.objective_ == pytest.approx(fast.objective(xs, ys), rel=1e-9)
    for g in ("emission", "bias", "transition"):
        for a, b in zip(fast.params_[g], ref.params_[g], strict=True):
            np.testing.assert_allclose(a, b, atol=1e-3)


def _with_threads(data, n):
    return {**data, "n_threads": n}


@pytest.mark.parametrize("case, scale", [(SINGLE[3], 1.0), (SINGLE[5], 1.0),
                                         (SINGLE[4], 1.0), (SINGLE[3], 300.0)])
def test_threads_give_the_single_thread_density_and_gradient(single, case, scale):
    """The sequences shared by 2, 3 or more threads (more than sequences: capped) give
    the one-thread log density and gradient to the last bit (the likelihood's split into
    blocks does not depend on the threads), also on the exact log-space path (scale 300)
    and with zero sequence weights."""
    fast, _ = single
    layout, params, _, _, data = _single_problem(case, seed=14, scale=scale)
    lp1, g1 = _log_prob(fast, layout, params, _with_threads(data, 1))
    for n in (2, 3, 8):
        lp, g = _log_prob(fast, layout, params, _with_threads(data, n))
        assert lp == lp1
        np.testing.assert_array_equal(g, g1)


def test_multilabel_threads_give_the_single_thread_result(multi):
    fast, _ = multi
    layout, params, _, _, data = _multi_problem(MULTI[1], seed=24)
    lp1, g1 = _log_prob(fast, layout, params, _with_threads(data, 1))
    lp2, g2 = _log_prob(fast, layout, params, _with_threads(data, 2))
    assert lp2 == lp1
    np.testing.assert_array_equal(g2, g1)


def test_threads_reach_the_single_thread_optimum(single):
    rng = np.random.default_rng(32)
    xs = [rng.normal(size=(int(t), 3)) for t in rng.integers(8, 20, size=12)]
    ys = [(x[:, 0] + 0.5 * rng.normal(size=len(x)) > 0).astype(int) for x in xs]
    one = FLDCRF(n_layers=2, n_states=2, random_state=3, n_threads=1).fit(xs, ys)
    two = FLDCRF(n_layers=2, n_states=2, random_state=3, n_threads=2).fit(xs, ys)
    assert two.stan_data(xs, ys)["n_threads"] == 2
    assert two.objective_ == one.objective_
    for g in ("emission", "bias", "transition"):
        for a, b in zip(two.params_[g], one.params_[g], strict=True):
            np.testing.assert_array_equal(a, b)
