"""The estimator core shared by FLDCRF and MultiLabelFLDCRF: one settings check that
names the setting, the same settings on both, no data or compiler needed."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from pystanfldcrf import FLDCRF, MultiLabelFLDCRF
from pystanfldcrf.estimator import SETTINGS, FLDCRFEstimator, SettingError

BAD = [
    ("n_layers", dict(n_layers=0), r"n_layers must be an integer >= 1, got 0"),
    ("n_layers", dict(n_layers=True), r"n_layers must be an integer"),
    ("n_states", dict(n_states=0), r"n_states must be >= 1 per layer"),
    ("n_states", dict(n_layers=2, n_states=[1, 2, 3]), r"n_states has 3 entries but n_layers=2"),
    ("n_states", dict(n_states="three"), r"n_states must be an integer >= 1 or a list"),
    ("layer_inputs", dict(n_layers=2, layer_inputs=[[0]]),
     r"layer_inputs has 1 entries but n_layers=2"),
    ("n_restarts", dict(n_restarts=0), r"n_restarts must be an integer >= 1"),
    ("max_iter", dict(max_iter=2.5), r"max_iter must be an integer >= 1, got 2\.5"),
    ("grainsize", dict(grainsize=0), r"grainsize must be an integer >= 1"),
    ("n_threads", dict(n_threads=0), r"n_threads must be an integer >= 1, got 0"),
    ("tol_rel_grad", dict(tol_rel_grad=-1.0), r"tol_rel_grad must be a positive finite"),
    ("tol_rel_obj", dict(tol_rel_obj=float("inf")), r"tol_rel_obj must be a positive finite"),
    ("init_scale", dict(init_scale=0), r"init_scale must be a positive finite number"),
    ("algorithm", dict(algorithm="adam"), r"algorithm must be one of \('bfgs', 'lbfgs'\)"),
    ("sigma2", dict(sigma2={"emision": 1.0}), r"sigma2 has unknown parameter groups"),
    ("sigma2", dict(sigma2={"bias": -1.0}), r"sigma2\['bias'\] must be a positive finite"),
]


@pytest.mark.parametrize("cls", [FLDCRF, MultiLabelFLDCRF])
@pytest.mark.parametrize("setting, kwargs, message", BAD)
def test_check_settings_names_the_setting(cls, setting, kwargs, message):
    with pytest.raises(SettingError, match=message) as info:
        cls(**kwargs).check_settings()
    assert info.value.setting == setting
    assert isinstance(info.value, ValueError)


def test_partition_is_checked_per_model():
    FLDCRF(partition="consistent").check_settings()
    with pytest.raises(SettingError, match="partition must be one of") as info:
        FLDCRF(partition="bogus").check_settings()
    assert info.value.setting == "partition"
    with pytest.raises(SettingError, match="one partition space, 'full'") as info:
        MultiLabelFLDCRF(partition="consistent").check_settings()
    assert info.value.setting == "partition"


def test_good_settings_pass_and_both_models_share_them():
    FLDCRF(n_layers=2, n_states=[2, np.int64(1)], layer_inputs=[[0], [1, 2]],
           sigma2={"transition": 0.01}, max_iter=10.0).check_settings()
    MultiLabelFLDCRF(n_layers=3, n_states=1).check_settings()
    assert tuple(FLDCRF().get_params()) == SETTINGS
    assert tuple(inspect.signature(FLDCRFEstimator).parameters) == SETTINGS
    custom = dict(zip(SETTINGS, range(len(SETTINGS)), strict=True))
    assert FLDCRF(**custom).get_params() == custom           # each stored under its name
    assert tuple(MultiLabelFLDCRF().get_params()) == SETTINGS
    assert MultiLabelFLDCRF(max_iter=7, random_state=3).get_params()["max_iter"] == 7
    m = MultiLabelFLDCRF().set_params(n_restarts=4)
    assert m.n_restarts == 4
    with pytest.raises(ValueError, match="unknown MultiLabelFLDCRF setting 'multilabel'"):
        m.set_params(multilabel=True)
    assert repr(MultiLabelFLDCRF()).startswith("MultiLabelFLDCRF(n_layers=2, n_states=2")


def test_the_training_loop_exists_once():
    """Both models train, sample, save and load through the same base-class code: neither
    overrides it."""
    for name in ("fit", "_restarts", "_optimize", "check_settings", "_sigma2", "save",
                 "load", "predict_proba", "predict", "decode", "score", "objective",
                 "stan_data", "_fit_inputs", "_transform"):
        assert name in FLDCRFEstimator.__dict__
        assert name not in FLDCRF.__dict__ and name not in MultiLabelFLDCRF.__dict__, name


@pytest.mark.parametrize("cls", [FLDCRF, MultiLabelFLDCRF])
def test_unfitted_models_refuse_inference(cls, tmp_path):
    m = cls()
    with pytest.raises(RuntimeError, match="is not fitted yet"):
        m.predict([np.zeros((3, 2))])
    with pytest.raises(RuntimeError, match="is not fitted yet"):
        m.online_filter()
    with pytest.raises(RuntimeError, match="is not fitted yet"):
        m.save(tmp_path / "m.json")
    assert not (tmp_path / "m.json").exists()
