"""One Stan generation's results for tests/test_stan_generations.py.

Run in-process (``results("2.39")``) or by another virtualenv's Python as a script
(``python tests/generation_fits.py 2.35`` prints the results as JSON), so that a test under
cmdstanpy 2 can compare with Stan 2.35 under cmdstanpy 1.3.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np


def _fldcrf_problem() -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(32)
    xs, ys = [], []
    for n in range(8):
        T = 14 + n
        y = (np.arange(T) >= T // 2).astype(int) if n % 2 else np.zeros(T, int)
        x = np.column_stack([y + 0.6 * rng.normal(size=T), rng.normal(size=T)])
        xs.append(x)
        ys.append(y)
    return xs, ys


def results(stan_version: str) -> dict:
    """A 2/3 FLDCRF BFGS fit and a NUTS run of the normal-mean example with Stan
    ``stan_version`` (the toolchain chosen through PYSTANFLDCRF_STAN_VERSION)."""
    os.environ["PYSTANFLDCRF_STAN_VERSION"] = stan_version
    import cmdstanpy

    from pystanfldcrf import FLDCRF, toolchain
    from pystanfldcrf.structure import PARAM_GROUPS

    xs, ys = _fldcrf_problem()
    m = FLDCRF(n_layers=2, n_states=3, n_restarts=1, random_state=3, max_iter=500,
               init_scale=0.3).fit(xs, ys)
    packed = m.layout_.pack(m.params_)
    params = np.concatenate([np.ravel(packed[g]) for g in PARAM_GROUPS])
    proba = np.concatenate([p[:, 1] for p in m.predict_proba(xs)])

    model = toolchain.compile(toolchain.stan_dir() / "examples" / "normal_mean.stan")
    rng = np.random.default_rng(7)
    y = rng.normal(1.3, 0.8, size=12)
    data = {"N": len(y), "y": y.tolist(), "sigma": 0.8, "mu0": -0.5, "tau": 1.5}
    fit = model.sample(data=data, chains=2, seed=11, iter_warmup=500, iter_sampling=1000,
                       show_progress=False)
    mu = fit.stan_variable("mu")
    return {"stan_version": toolchain.info().stan_version,
            "exe_stan_minor": model.exe_info()["stan_version_minor"],
            "cmdstanpy": cmdstanpy.__version__,
            "objective": float(m.objective_), "n_iter": int(m.n_iter_),
            "params": params.tolist(), "proba": proba.tolist(),
            "nuts_mu_mean": float(mu.mean()), "nuts_mu_sd": float(mu.std()),
            "nuts_draws": int(mu.size), "nuts_divergences": int(fit.divergences.sum())}


if __name__ == "__main__":
    print(json.dumps(results(sys.argv[1])))
