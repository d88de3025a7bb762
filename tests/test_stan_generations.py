"""The two tested Stan generations give the same fits.

Stan 2.35 with cmdstanpy 1.3 (the project's first venv) and Stan 2.39 with cmdstanpy 2
(`make test`'s second venv): a 2/3 FLDCRF BFGS fit (objective, parameters, filtered
probabilities) and a NUTS run (posterior of the normal-mean example) agree between them.

Under cmdstanpy 1.3 both Stan versions run in this process. cmdstanpy 2 runs only Stan
>= 2.37, so under it the Stan 2.35 side is computed by the first venv's Python, named by
$PYSTANFLDCRF_OTHER_GENERATION (the Makefile sets it); without it the test is skipped.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from generation_fits import results

from pystanfldcrf import cmdstanpy_compat, stan_wheels

pytestmark = pytest.mark.compiler

OLD, NEW = "2.35", "2.39"
HERE = Path(__file__).parent


def _other_generation(version: str) -> dict:
    python = os.environ.get("PYSTANFLDCRF_OTHER_GENERATION")
    if not python:
        pytest.skip("cmdstanpy 2 cannot run Stan 2.35: set PYSTANFLDCRF_OTHER_GENERATION "
                    "to a Python with cmdstanpy 1.3 (make test does)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([python, str(HERE / "generation_fits.py"), version],
                          capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def both(tmp_path_factory) -> tuple[dict, dict]:
    saved = os.environ.get("PYSTANFLDCRF_STAN_VERSION")
    try:
        stan_wheels.select(NEW)      # installs Stan 2.39 on first use
        new = results(NEW)
        old = results(OLD) if cmdstanpy_compat.MAJOR < 2 else _other_generation(OLD)
    finally:
        if saved is None:
            os.environ.pop("PYSTANFLDCRF_STAN_VERSION", None)
        else:
            os.environ["PYSTANFLDCRF_STAN_VERSION"] = saved
    return old, new


def test_each_side_ran_its_own_stan_version(both):
    old, new = both
    assert old["stan_version"] == "2.35.0" and old["exe_stan_minor"] == "35"
    assert new["stan_version"] == "2.39.0" and new["exe_stan_minor"] == "39"
    assert new["cmdstanpy"] == cmdstanpy_compat.VERSION
    assert old["cmdstanpy"].startswith("1.")


def test_fldcrf_fit_agrees(both):
    old, new = both
    assert new["objective"] == pytest.approx(old["objective"], rel=1e-9)
    np.testing.assert_allclose(new["params"], old["params"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(new["proba"], old["proba"], atol=1e-7)
    assert new["n_iter"] == old["n_iter"]


def test_nuts_runs_agree(both):
    old, new = both
    # conjugate normal posterior of mu (tests/test_toolchain.py's data)
    sd = 1 / np.sqrt(1 / 1.5**2 + 12 / 0.8**2)
    for side in (old, new):
        assert side["nuts_draws"] == 2000 and side["nuts_divergences"] == 0
    # two independent Monte Carlo estimates (ESS >= 400 each): their difference
    # has sd <= sd * sqrt(2 / 400)
    assert abs(new["nuts_mu_mean"] - old["nuts_mu_mean"]) < 4 * sd * np.sqrt(2 / 400)
    assert new["nuts_mu_sd"] == pytest.approx(old["nuts_mu_sd"], rel=0.15)
