"""The multi-label numpy engine against brute-force enumeration over all hidden paths.

The reference is written from docs/fldcrf-model.md only: the score of a path is the sum
of state, influence and transition potentials; P(y | x) sums exp(score) over the paths
whose layer l sits in label block y_{l,t} at every frame, over the sum over all paths;
marginals and the Viterbi path come from the same enumeration. T <= 3.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pystanfldcrf import inference, multilabel
from pystanfldcrf.multilabel import MultiLabelLayout


def lse(v: np.ndarray) -> float:
    m = float(np.max(v))
    return m + float(np.log(np.sum(np.exp(np.asarray(v) - m))))


class Enumeration:
    """Every path of one short sequence with its score and per-layer labels."""

    def __init__(self, params, n_labels, n_states, layer_inputs, x):
        sizes = [k * n for k, n in zip(n_labels, n_states, strict=True)]
        L, T = len(sizes), len(x)
        joint = list(itertools.product(*[range(s) for s in sizes]))
        self.paths = np.array(list(itertools.product(joint, repeat=T)))  # (P, T, L)
        score = np.zeros(len(self.paths))
        for t in range(T):
            for li in range(L):
                pot = params["emission"][li] @ x[t, layer_inputs[li]] + params["bias"][li]
                score += pot[self.paths[:, t, li]]
                if t:
                    score += params["transition"][li][self.paths[:, t - 1, li],
                                                       self.paths[:, t, li]]
            for a in range(L):
                for c in range(a + 1, L):
                    score += params["influence"][(a, c)][self.paths[:, t, a],
                                                         self.paths[:, t, c]]
        self.score = score
        self.labels = self.paths // np.array(n_states)                   # (P, T, L)
        self.logz = lse(score)

    def loglik(self, y):
        match = np.all(self.labels == np.asarray(y)[None], axis=(1, 2))
        return lse(self.score[match]) - self.logz

    def smooth(self, layer, K):
        w = np.exp(self.score - self.logz)
        T = self.labels.shape[1]
        return np.array([[w[self.labels[:, t, layer] == k].sum() for k in range(K)]
                         for t in range(T)])

    def viterbi(self):
        return self.paths[int(np.argmax(self.score))]


CASES = [
    # n_labels, n_states, D, T, layer_inputs
    ((2,), (2,), 2, 3, None),
    ((2, 3), (1, 1), 2, 3, None),
    ((2, 2), (2, 1), 3, 3, [[0, 1], [2]]),
    ((3, 2), (1, 2), 2, 2, None),
    ((2, 2, 2), (1, 1, 2), 2, 2, [[0], [1], [0, 1]]),
]


def _setup(case, seed, scale=1.0):
    n_labels, n_states, D, T, inputs = case
    rng = np.random.default_rng(seed)
    layout = MultiLabelLayout.build_multi(list(n_labels), list(n_states), D, inputs)
    params = layout.random_params(rng, scale)
    x = rng.normal(size=(T, D))
    return layout, params, x, rng


@pytest.mark.parametrize("case", CASES)
def test_log_likelihood_of_every_label_sequence(case):
    layout, params, x, _ = _setup(case, seed=1)
    ref = Enumeration(params, layout.n_labels, layout.n_states, layout.layer_inputs, x)
    T, L = len(x), layout.n_layers
    total = 0.0
    for flat in itertools.product(*[range(k) for k in layout.n_labels] * T):
        y = np.array(flat).reshape(T, L)
        got = inference.log_likelihood(params, layout, x, y)
        assert got == pytest.approx(ref.loglik(y), abs=1e-10)
        total += np.exp(got)
    assert total == pytest.approx(1.0, abs=1e-10)       # the multi-label model is normalised


@pytest.mark.parametrize("case", CASES)
def test_smoothed_marginals_per_layer(case):
    layout, params, x, _ = _setup(case, seed=2)
    ref = Enumeration(params, layout.n_labels, layout.n_states, layout.layer_inputs, x)
    got = multilabel.layer_smooth_proba(params, layout, x)
    assert len(got) == layout.n_layers
    for li, k in enumerate(layout.n_labels):
        np.testing.assert_allclose(got[li], ref.smooth(li, k), atol=1e-10)


@pytest.mark.parametrize("case", CASES)
def test_filtered_marginals_per_layer(case):
    """Filtering at t = smoothing of the prefix x_1..x_t (enumerated on the prefix)."""
    layout, params, x, _ = _setup(case, seed=3)
    got = multilabel.layer_filter_proba(params, layout, x)
    for t in range(1, len(x) + 1):
        ref = Enumeration(params, layout.n_labels, layout.n_states, layout.layer_inputs,
                          x[:t])
        for li, k in enumerate(layout.n_labels):
            np.testing.assert_allclose(got[li][t - 1], ref.smooth(li, k)[-1], atol=1e-10)


@pytest.mark.parametrize("case", CASES)
def test_viterbi_path(case):
    layout, params, x, _ = _setup(case, seed=4, scale=2.0)
    ref = Enumeration(params, layout.n_labels, layout.n_states, layout.layer_inputs, x)
    labels, states = multilabel.layer_viterbi(params, layout, x)
    np.testing.assert_array_equal(states, ref.viterbi())
    np.testing.assert_array_equal(labels, ref.viterbi() // np.array(layout.n_states))


def test_large_potentials_stay_exact():
    case = ((2, 2), (2, 1), 3, 3, None)
    layout, params, x, _ = _setup(case, seed=5, scale=300.0)
    ref = Enumeration(params, layout.n_labels, layout.n_states, layout.layer_inputs, x)
    y = ref.labels[int(np.argsort(ref.score)[-3])]
    assert np.isfinite(inference.log_likelihood(params, layout, x, y))
    assert inference.log_likelihood(params, layout, x, y) == pytest.approx(ref.loglik(y),
                                                                            rel=1e-9)


def test_layout_rejects_a_layer_with_one_label():
    with pytest.raises(ValueError, match="layer 1 has 1 label"):
        MultiLabelLayout.build_multi([2, 1], 2, 3)
