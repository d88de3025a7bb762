"""MultiLabelFLDCRF estimator: coupling beats independent LDCRFs, containers, errors."""

from __future__ import annotations

import numpy as np
import oracles
import pytest

from pystanfldcrf.experiments.multilabel_example import (
    accuracy,
    fit_independent,
    make_two_task_sequences,
    predict_independent,
)
from pystanfldcrf.multilabel import MultiLabelFLDCRF

pytestmark = pytest.mark.compiler


@pytest.fixture(scope="module")
def data():
    return make_two_task_sequences(16, 40, seed=3), make_two_task_sequences(16, 40, seed=4)


@pytest.fixture(scope="module")
def coupled(data):
    (xs, ys), _ = data
    return MultiLabelFLDCRF(n_layers=2, n_states=2, layer_inputs=[[0], [1]],
                            random_state=0).fit(xs, ys)


def test_coupling_beats_two_independent_ldcrfs(data, coupled):
    """Each task sees only its own sensor; task 1's sensor is weak, but its label follows
    task 0's, which the influence potentials carry over. Held-out accuracy."""
    (xs, ys), (xt, yt) = data
    indep = fit_independent(xs, ys, n_states=2, seed=0)
    acc_c = accuracy(coupled.predict(xt, mode="smooth"), yt)
    acc_i = accuracy(predict_independent(indep, xt, "smooth"), yt)
    assert acc_c[1] > acc_i[1] + 0.08           # the weakly observed task gains clearly
    assert acc_c[0] > acc_i[0] - 0.02           # and the other one does not lose
    # the joint held-out likelihood is better than the product of the independent ones
    joint = coupled.score(xt, yt)
    indep_ll = sum(m.score(xt, [y[:, k] for y in yt]) for k, m in enumerate(indep))
    assert joint > indep_ll


def test_fit_reaches_a_stationary_point(data, coupled):
    (xs, ys), _ = data
    m = coupled
    xz = [(x - m.mean_) / m.scale_ for x in xs]
    ys_idx = m._label_indices(ys, [len(x) for x in xs])
    packed = {g: np.asarray(v, dtype=float) for g, v in m.layout_.pack(m.params_).items()}
    sig = m._sigma2()
    grads = []
    for g in ("bias", "influence"):
        for i in range(packed[g].size):
            vals = []
            for s in (1, -1):
                p = {k: v.copy() for k, v in packed.items()}
                p[g][i] += s * 1e-5
                vals.append(oracles.multilabel_objective(m.layout_.unpack(p), m.layout_, xz, ys_idx,
                                                 sig))
            grads.append((vals[0] - vals[1]) / 2e-5)
    assert np.max(np.abs(grads)) < 1e-2
    assert m.objective_ == pytest.approx(oracles.multilabel_objective(m.params_, m.layout_, xz,
                                                              ys_idx, sig), rel=1e-8)


def test_outputs_and_containers(data, coupled):
    _, (xt, yt) = data
    m = coupled
    assert [c.tolist() for c in m.classes_] == [[0, 1], [0, 1]]
    proba = m.predict_proba(xt[:3], mode="filter")
    assert len(proba) == 3 and len(proba[0]) == 2
    assert proba[0][1].shape == (len(xt[0]), 2)
    np.testing.assert_allclose(proba[0][0].sum(axis=1), 1.0)
    # concatenated input: a list of L arrays over all frames, same numbers
    lengths = [len(x) for x in xt[:3]]
    cat = m.predict_proba(np.concatenate(xt[:3]), lengths=lengths, mode="filter")
    np.testing.assert_allclose(cat[1], np.concatenate([p[1] for p in proba]))
    pred = m.predict(xt[:3], mode="smooth")
    assert pred[0].shape == (len(xt[0]), 2)
    dec = m.decode(np.concatenate(xt[:3]), lengths=lengths)
    assert dec.shape == (sum(lengths), 2)


def test_string_labels_per_layer(data):
    (xs, ys), _ = data
    names = [np.array(["stand", "walk"]), np.array(["cruise", "brake"])]
    ys_s = [np.stack([names[0][y[:, 0]], names[1][y[:, 1]]], axis=1) for y in ys[:6]]
    m = MultiLabelFLDCRF(n_layers=2, n_states=1, layer_inputs=[[0], [1]]).fit(xs[:6], ys_s)
    assert m.classes_[1].tolist() == ["brake", "cruise"]
    pred = m.predict(xs[:2])
    assert set(np.unique(pred[0][:, 0])) <= {"stand", "walk"}
    with pytest.raises(ValueError, match="column 1 has labels not seen"):
        m.score(xs[:1], [np.stack([ys_s[0][:, 0], np.full(len(xs[0]), "fly")], axis=1)])


def test_input_errors(data):
    (xs, ys), _ = data
    m = MultiLabelFLDCRF(n_layers=2, n_states=1)
    with pytest.raises(ValueError, match="one label column per layer"):
        m.fit(xs[:2], [y[:, :1] for y in ys[:2]])
    with pytest.raises(ValueError, match="distinct label"):
        m.fit(xs[:2], [np.zeros_like(y) for y in ys[:2]])
    with pytest.raises(ValueError, match="label rows"):
        m.fit(xs[:2], [ys[0][:-1], ys[1]])
    with pytest.raises(ValueError, match="method must be 'optimize' or 'sample'"):
        m.fit(xs[:2], ys[:2], method="vb")
    with pytest.raises(RuntimeError, match="not fitted"):
        m.predict(xs[:1])


def test_fldcrf_and_multilabel_fldcrf_are_siblings(data):
    """FLDCRF has no multi-label setting; MultiLabelFLDCRF is a sibling class with its own
    defaults and the full partition."""
    from pystanfldcrf import FLDCRF
    from pystanfldcrf.estimator import FLDCRFEstimator

    (xs, ys), _ = data
    with pytest.raises(TypeError, match="multilabel"):
        FLDCRF(n_layers=2, n_states=1, multilabel=True)
    m = MultiLabelFLDCRF(n_layers=2, n_states=1, layer_inputs=[[0], [1]])
    assert isinstance(m, FLDCRFEstimator) and not isinstance(m, FLDCRF)
    assert "multilabel" not in m.get_params()
    assert MultiLabelFLDCRF().n_states == 2 and FLDCRF().n_states == 3
    assert set(m.get_params()) == set(FLDCRF().get_params())
    m.fit(xs[:4], ys[:4])
    assert len(m.classes_) == 2 and m.predict(xs[:1])[0].shape == (len(xs[0]), 2)
    with pytest.raises(ValueError, match="one partition space"):
        MultiLabelFLDCRF(n_layers=2, partition="consistent").fit(xs[:2], ys[:2])


def test_online_filter_equals_batch_filter_per_label(data, coupled):
    _, (xt, _) = data
    f = coupled.online_filter()
    batch = coupled.predict_proba(xt[:3], mode="filter")
    for x, per_label in zip(xt[:3], batch, strict=True):
        f.reset()
        online = [f.update(row) for row in x]
        for li in range(2):
            got = np.array([p[li] for p in online])
            assert got.shape == per_label[li].shape == (len(x), 2)
            np.testing.assert_allclose(got, per_label[li], rtol=0, atol=1e-12)
    # the filter is causal: a frame's output does not depend on later frames
    f.reset()
    first = [f.update(row) for row in xt[0][:5]]
    for li in range(2):
        np.testing.assert_allclose(np.array([p[li] for p in first]), batch[0][li][:5],
                                   rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="3 features, the model was trained on 2"):
        f.update(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        f.update(np.array([np.nan, 0.0]))
    with pytest.raises(RuntimeError, match="not fitted"):
        MultiLabelFLDCRF().online_filter()


def test_save_load_round_trip(tmp_path, data, coupled):
    import json

    from pystanfldcrf import FLDCRF

    (xs, ys), (xt, yt) = data
    path = tmp_path / "ml.json"
    coupled.save(path, metadata={"tasks": ["crossing", "braking"]})
    doc = json.loads(path.read_text())
    assert doc["format"] == "pystanfldcrf.MultiLabelFLDCRF" and doc["version"] == 1
    m2 = MultiLabelFLDCRF.load(path)
    assert m2.fit_ is None and m2.metadata_ == {"tasks": ["crossing", "braking"]}
    assert m2.get_params() == coupled.get_params()
    assert m2.layout_ == coupled.layout_
    for mode in ("filter", "smooth"):
        for a, b in zip(coupled.predict_proba(xt[:3], mode=mode),
                        m2.predict_proba(xt[:3], mode=mode), strict=True):
            for li in range(2):
                np.testing.assert_array_equal(a[li], b[li])
    for a, b in zip(coupled.decode(xt[:3]), m2.decode(xt[:3]), strict=True):
        np.testing.assert_array_equal(a, b)
    assert m2.score(xt, yt) == coupled.score(xt, yt)
    assert m2.objective_ == coupled.objective_
    # a loaded model streams like the fitted one
    f1, f2 = coupled.online_filter(), m2.online_filter()
    for row in xt[0][:8]:
        for p, q in zip(f1.update(row), f2.update(row), strict=True):
            np.testing.assert_array_equal(p, q)
    # each class reads only its own files, and says which class reads the other's
    with pytest.raises(ValueError, match="it is a MultiLabelFLDCRF model: use "
                                         "MultiLabelFLDCRF.load"):
        FLDCRF.load(path)
    single = tmp_path / "single.json"
    FLDCRF(n_layers=1, n_states=1).fit(xs[:4], [y[:, 0] for y in ys[:4]]).save(single)
    with pytest.raises(ValueError, match="not a multi-label FLDCRF model file .*use "
                                         "FLDCRF.load"):
        MultiLabelFLDCRF.load(single)


def test_save_load_string_labels_per_layer_and_damaged_files(tmp_path, data):
    import json

    (xs, ys), (xt, _) = data
    names = [np.array(["stand", "walk"]), np.array([10, 20])]
    ys_m = [np.stack([names[0][y[:, 0]], names[1][y[:, 1]].astype(str)], axis=1)
            for y in ys[:6]]
    m = MultiLabelFLDCRF(n_layers=2, n_states=1, layer_inputs=[[0], [1]]).fit(xs[:6], ys_m)
    path = tmp_path / "m.json"
    m.save(path)
    m2 = MultiLabelFLDCRF.load(path)
    assert [c.tolist() for c in m2.classes_] == [["stand", "walk"], ["10", "20"]]
    np.testing.assert_array_equal(np.concatenate(m.predict(xt[:2])),
                                  np.concatenate(m2.predict(xt[:2])))
    doc = json.loads(path.read_text())
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**doc, "classes": doc["classes"][:1]}))
    with pytest.raises(ValueError, match="damaged multi-label FLDCRF model file: field "
                                         "'classes': expected one list of labels per layer"):
        MultiLabelFLDCRF.load(bad)
    bad.write_text(json.dumps({k: v for k, v in doc.items() if k != "params"}))
    with pytest.raises(ValueError, match="field 'params' is missing"):
        MultiLabelFLDCRF.load(bad)
    bad.write_text(path.read_text()[:200])
    with pytest.raises(ValueError, match="not a multi-label FLDCRF model file \\(truncated"):
        MultiLabelFLDCRF.load(bad)


def test_weighted_score_and_objective(data, coupled):
    """score/objective take sample_weight like FLDCRF's: sum_n w_n log P(y_n | x_n)."""
    _, (xt, yt) = data
    per_seq = [coupled.score([x], [y]) for x, y in zip(xt[:4], yt[:4], strict=True)]
    w = [2.0, 0.0, 1.0, 0.5]
    assert coupled.score(xt[:4], yt[:4], sample_weight=w) == pytest.approx(
        float(np.dot(w, per_seq)), rel=1e-12)
    prior = coupled.objective(xt[:4], yt[:4]) - coupled.score(xt[:4], yt[:4])
    assert coupled.objective(xt[:4], yt[:4], sample_weight=w) == pytest.approx(
        float(np.dot(w, per_seq)) + prior, rel=1e-12)
    assert prior < 0
    with pytest.raises(ValueError, match="one weight per sequence"):
        coupled.score(xt[:4], yt[:4], sample_weight=[1.0])
