"""Bayesian FLDCRF (NUTS): posterior predictions, arviz diagnostics, label switching.

Small problems, 2 chains, few draws: these check wiring and invariants, not the quality
of long runs.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from pystanfldcrf import FLDCRF, bayes, inference
from pystanfldcrf.experiments.multilabel_example import make_two_task_sequences
from pystanfldcrf.multilabel import MultiLabelFLDCRF, layer_smooth_proba

pytestmark = pytest.mark.compiler

NUTS = dict(chains=2, iter_warmup=150, iter_sampling=100, max_treedepth=6)
SETTINGS = dict(n_layers=2, n_states=[2, 1], layer_inputs=[[0], [1]], random_state=0)


@pytest.fixture(scope="module")
def problem():
    return make_two_task_sequences(5, 20, seed=3)


@pytest.fixture(scope="module")
def map_fit(problem):
    xs, ys = problem
    return MultiLabelFLDCRF(**SETTINGS).fit(xs, ys)


@pytest.fixture(scope="module")
def sampled(problem):
    xs, ys = problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bayes.SamplingWarning)   # short chains
        return MultiLabelFLDCRF(**SETTINGS).fit(xs, ys, method="sample", **NUTS)


def test_posterior_mean_probabilities_close_to_map(problem, map_fit, sampled):
    xs, _ = problem
    post = sampled.predict_proba(xs, mode="smooth")
    ref = map_fit.predict_proba(xs, mode="smooth")
    diffs = np.concatenate([np.abs(post[i][li] - ref[i][li]).ravel()
                            for i in range(len(xs)) for li in range(2)])
    assert diffs.mean() < 0.04
    assert diffs.max() < 0.2
    # and they are probabilities
    np.testing.assert_allclose(post[0][1].sum(axis=1), 1.0)


def test_credible_intervals_bracket_the_mean(problem, sampled):
    xs, _ = problem
    mean, lo, hi = sampled.predict_proba(xs[:2], mode="filter", interval=0.9)
    for li in range(2):
        assert np.all(lo[0][li] <= mean[0][li] + 1e-12)
        assert np.all(mean[0][li] <= hi[0][li] + 1e-12)
    # a real posterior: the interval is not degenerate for some frames
    assert np.max(hi[0][1] - lo[0][1]) > 0.01
    # the mean is the average of the per-draw filtered probabilities
    xz = (xs[0] - sampled.mean_) / sampled.scale_
    kept = sampled.posterior_._kept
    direct = np.mean([layer_smooth_proba(sampled.posterior_.draws[d], sampled.layout_, xz)[0]
                      for d in kept], axis=0)
    smooth = sampled.predict_proba(xs[:1], mode="smooth")[0][0]
    np.testing.assert_allclose(smooth, direct, atol=1e-12)


def test_arviz_diagnostics_present(sampled):
    import arviz as az

    idata = sampled.idata_
    assert isinstance(idata, az.InferenceData)
    post = idata.posterior
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == NUTS["iter_sampling"]
    assert {"emission", "bias", "transition", "influence"} <= set(post.data_vars)
    assert "diverging" in idata.sample_stats
    d = sampled.diagnostics_
    for key in ("rhat_max", "ess_bulk_min", "ess_tail_min", "lp_rhat", "lp_ess_bulk"):
        assert np.isfinite(d[key]), key
    assert d["divergences"] >= 0 and d["rhat_max"] >= 0.99
    assert {"r_hat", "ess_bulk", "ess_tail"} <= set(d["summary"].columns)
    # the kept draws are the sampler's: lp__ and the bias of the last draw of chain 2
    last = sampled.posterior_.draws[-1]
    np.testing.assert_allclose(np.concatenate(last["bias"]),
                               post["bias"].values[1, -1], rtol=1e-12)


def test_label_level_predictions_stable_across_chains(problem, sampled):
    """Chains start from different random points and may sit in different permutations
    of the hidden states of layer 0 (2 per label); label probabilities are invariant."""
    xs, _ = problem
    xz = [(x - sampled.mean_) / sampled.scale_ for x in xs]
    per_chain = sampled.posterior_.chain_proba(
        lambda p, x: layer_smooth_proba(p, sampled.layout_, x), xz)
    assert sorted(per_chain) == [0, 1]
    diffs = [np.abs(per_chain[0][i][li] - per_chain[1][i][li]).max()
             for i in range(len(xs)) for li in range(2)]
    assert max(diffs) < 0.15


def test_permuting_hidden_states_leaves_label_probabilities_unchanged(problem, sampled):
    """The label-switching symmetry itself: swap the two states of label 0 in layer 0."""
    xs, _ = problem
    p = sampled.params_
    perm = np.array([1, 0, 2, 3])
    q = {"emission": [p["emission"][0][perm], p["emission"][1]],
         "bias": [p["bias"][0][perm], p["bias"][1]],
         "transition": [p["transition"][0][np.ix_(perm, perm)], p["transition"][1]],
         "influence": {(0, 1): p["influence"][(0, 1)][perm]}}
    xz = (xs[0] - sampled.mean_) / sampled.scale_
    a, b = layer_smooth_proba(p, sampled.layout_, xz), layer_smooth_proba(q, sampled.layout_, xz)
    for li in range(2):
        np.testing.assert_allclose(a[li], b[li], atol=1e-12)
    assert not np.allclose(p["bias"][0], q["bias"][0])


def test_single_label_fldcrf_sampling_matches_map(tmp_path):
    rng = np.random.default_rng(0)
    xs, ys = [], []
    for _ in range(5):
        y = (np.cumsum(rng.random(20) < 0.15) % 2).astype(int)
        xs.append((y + 0.8 * rng.normal(size=20)).reshape(-1, 1))
        ys.append(y)
    ref = FLDCRF(n_layers=1, n_states=1).fit(xs, ys)
    est = FLDCRF(n_layers=1, n_states=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bayes.SamplingWarning)
        est.fit(xs, ys, method="sample", chains=2, iter_warmup=150, iter_sampling=100)
    assert est.idata_.posterior.sizes["chain"] == 2
    mean, lo, hi = est.predict_proba(xs, mode="filter", interval=0.8)
    np.testing.assert_allclose(est.predict_proba(xs, mode="filter")[1], mean[1])
    ref_p = ref.predict_proba(xs, mode="filter")
    diffs = np.concatenate([np.abs(m - r).ravel() for m, r in zip(mean, ref_p, strict=True)])
    assert diffs.mean() < 0.04
    assert mean[0].shape == (20, 2)
    assert np.all(lo[0] <= mean[0] + 1e-12) and np.all(mean[0] <= hi[0] + 1e-12)
    # the stored best draw is a valid parameter set for the numpy engine
    xz = [(x - est.mean_) / est.scale_ for x in xs]
    ys_idx = [np.asarray(y) for y in ys]
    assert np.isfinite(inference.total_log_likelihood(est.params_, est.layout_, xz, ys_idx))
    # saving a sampled model keeps only that draw, and says so
    with pytest.warns(UserWarning, match="highest-density draw"):
        est.save(tmp_path / "sampled.json")
    np.testing.assert_allclose(FLDCRF.load(tmp_path / "sampled.json").params_["bias"][0],
                               est.params_["bias"][0])
    # refitting with the optimizer drops the posterior: plain MAP predictions again
    est.fit(xs, ys)
    np.testing.assert_allclose(est.predict_proba(xs[:1])[0], ref_p[0], atol=1e-6)
    with pytest.raises(ValueError, match="credible intervals need a sampled model"):
        est.predict_proba(xs[:1], interval=0.9)


def test_poor_diagnostics_warn():
    diag = {"n_chains": 2, "divergences": 3, "lp_rhat": 1.2, "rhat_max": 1.5,
            "ess_bulk_min": 12.0, "ess_tail_min": 30.0}
    with pytest.warns(bayes.SamplingWarning) as rec:
        problems = bayes._warn(diag)
    text = " ".join(str(w.message) for w in rec)
    assert len(problems) == 4
    assert "divergent" in text and "lp__" in text and "label switching" in text
    good = {"n_chains": 2, "divergences": 0, "lp_rhat": 1.001, "rhat_max": 1.004,
            "ess_bulk_min": 400.0, "ess_tail_min": 300.0}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bayes._warn(good) == []


def test_sampling_option_errors(problem):
    xs, ys = problem
    m = MultiLabelFLDCRF(**SETTINGS)
    with pytest.raises(ValueError, match="only used with method='sample'"):
        m.fit(xs, ys, chains=2)
    with pytest.raises(ValueError, match="adapt_delta"):
        m.fit(xs, ys, method="sample", adapt_delta=1.5)
    fitted = MultiLabelFLDCRF(**SETTINGS).fit(xs[:2], ys[:2])
    with pytest.raises(ValueError, match="credible intervals need a sampled model"):
        fitted.predict_proba(xs[:1], interval=0.9)
