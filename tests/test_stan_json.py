"""Stan data files: fast JSON text that gives Stan exactly the doubles it was given."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pystanfldcrf import stan_json, toolchain
from pystanfldcrf.stan_io import write_stan_data


def _values():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(300, 7)) * 10.0 ** rng.integers(-300, 300, size=(300, 7))
    x[0, :6] = [5e-324, -0.0, 1.7976931348623157e308, 1e16, 0.1, 1 / 3]
    return {"N": 300, "X": x, "y": rng.integers(1, 3, size=300), "w": [0.5, 2.0],
            "s": np.float64(2.5), "k": np.int64(3), "nested": [[1, 2], [3, 4]]}


@pytest.mark.parametrize("use_orjson", [True, False])
def test_text_parses_back_to_the_same_doubles(monkeypatch, use_orjson):
    if use_orjson:
        pytest.importorskip("orjson")
    else:
        monkeypatch.setattr(stan_json, "orjson", None)
    data = _values()
    back = json.loads(stan_json.dumps_stan_data(data))
    got = np.asarray(back["X"], dtype=float)
    assert got.shape == data["X"].shape
    assert np.array_equal(got.view(np.int64), data["X"].view(np.int64))  # bit for bit
    assert back["y"] == data["y"].tolist() and all(isinstance(v, int) for v in back["y"])
    assert back["N"] == 300 and back["w"] == [0.5, 2.0] and back["s"] == 2.5
    assert back["k"] == 3 and back["nested"] == [[1, 2], [3, 4]]


def test_non_finite_values_keep_stans_nan_and_infinity():
    data = {"x": np.array([1.0, math.nan, math.inf, -math.inf])}
    text = stan_json.dumps_stan_data(data).decode()
    assert "NaN" in text and "Infinity" in text and "null" not in text


@pytest.mark.compiler
def test_stan_reads_the_file_as_it_reads_cmdstanpys_own(tmp_path):
    model = toolchain.compile(toolchain.stan_dir() / "examples" / "normal_mean.stan")
    rng = np.random.default_rng(9)
    y = rng.normal(size=40) * 1e-3 + 1 / 7
    data = {"N": 40, "y": y, "sigma": 0.3, "mu0": 1 / 3, "tau": 2.0}
    path = write_stan_data(data, tmp_path)
    params = {"mu": 0.2, "s": 1.3}
    ours = model.log_prob(params, data=path, jacobian=False, sig_figs=17)
    theirs = model.log_prob(params, data={**data, "y": y.tolist()}, jacobian=False,
                            sig_figs=17)
    assert ours["lp__"].iloc[0] == theirs["lp__"].iloc[0]
    np.testing.assert_array_equal(ours.to_numpy(), theirs.to_numpy())
