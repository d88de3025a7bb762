"""The offline Stan toolchain, driven through cmdstanpy exactly as real CmdStan is."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import arviz as az
import cmdstanpy
import numpy as np
import pytest

from pystanfldcrf import cmdstanpy_compat, toolchain

pytestmark = pytest.mark.compiler

EXAMPLE = toolchain.stan_dir() / "examples" / "normal_mean.stan"


@pytest.fixture(scope="module")
def model() -> cmdstanpy.CmdStanModel:
    return toolchain.compile(EXAMPLE)


@pytest.fixture(scope="module")
def data() -> dict:
    rng = np.random.default_rng(7)
    y = rng.normal(1.3, 0.8, size=12)
    return {"N": len(y), "y": y.tolist(), "sigma": 0.8, "mu0": -0.5, "tau": 1.5}


def posterior_mu(data: dict) -> tuple[float, float]:
    """Analytic posterior mean and sd of mu (conjugate normal)."""
    precision = 1 / data["tau"] ** 2 + data["N"] / data["sigma"] ** 2
    mean = (data["mu0"] / data["tau"] ** 2 + sum(data["y"]) / data["sigma"] ** 2) / precision
    return mean, precision ** -0.5


def log_density(data: dict, mu: float, s: float) -> float:
    """Exact log density of normal_mean.stan on the constrained scale."""
    y = np.asarray(data["y"])
    def normal(x, m, sd):
        return -0.5 * np.log(2 * np.pi) - np.log(sd) - 0.5 * ((x - m) / sd) ** 2
    lognormal = normal(np.log(s), 0.0, 1.0) - np.log(s)
    return float(normal(mu, data["mu0"], data["tau"]) + normal(y, mu, data["sigma"]).sum()
                 + lognormal)


@pytest.mark.parametrize("algorithm", ["bfgs", "lbfgs", "newton"])
def test_optimize_reaches_analytic_optimum(model, data, algorithm):
    fit = model.optimize(data=data, algorithm=algorithm, seed=1, sig_figs=12)
    assert fit.converged
    mu_hat, _ = posterior_mu(data)
    est = fit.optimized_params_dict
    tol = 1e-4 if algorithm == "newton" else 1e-5  # newton's stopping rule is fixed, looser
    assert est["mu"] == pytest.approx(mu_hat, abs=tol)
    # Without the Jacobian the mode of lognormal(0, 1) in s is exp(-1).
    assert est["s"] == pytest.approx(np.exp(-1), rel=10 * tol)
    assert est["lp__"] == pytest.approx(log_density(data, est["mu"], est["s"]), abs=1e-6)


def test_jacobian_gives_the_map_on_the_unconstrained_scale(model, data):
    fit = model.optimize(data=data, algorithm="bfgs", jacobian=True, seed=1, sig_figs=12)
    # With the log-Jacobian the density of log(s) is normal(0, 1): mode s = 1.
    assert fit.optimized_params_dict["s"] == pytest.approx(1.0, rel=1e-4)
    assert fit.optimized_params_dict["mu"] == pytest.approx(posterior_mu(data)[0], abs=1e-5)


def test_optimize_inits_iterations_and_tolerances(model, data):
    fit = model.optimize(data=data, inits={"mu": 3.0, "s": 2.0}, iter=3, seed=2,
                         save_iterations=True, require_converged=False, algorithm="lbfgs",
                         tol_rel_grad=1e3, history_size=3)
    rows = fit.optimized_iterations_pd
    # save_iterations writes the initial point then one row per iteration (at most 3).
    assert rows["mu"].iloc[0] == pytest.approx(3.0)
    assert 2 <= len(rows) <= 4


def test_two_chain_nuts_matches_the_analytic_posterior(model, data):
    fit = model.sample(data=data, chains=2, seed=11, iter_warmup=400, iter_sampling=600,
                       show_progress=False)
    idata = az.from_cmdstanpy(fit)
    assert idata.posterior.sizes["chain"] == 2 and idata.posterior.sizes["draw"] == 600
    summary = az.summary(idata, var_names=["mu"])
    mean, sd = posterior_mu(data)
    mcse = float(summary.loc["mu", "mcse_mean"])
    assert abs(float(summary.loc["mu", "mean"]) - mean) < 4 * mcse + 1e-3
    assert float(summary.loc["mu", "sd"]) == pytest.approx(sd, rel=0.15)
    assert float(summary.loc["mu", "r_hat"]) < 1.05
    assert fit.metric_type == "diag_e" and len(fit.step_size) == 2
    assert "diverging" in idata.sample_stats


@pytest.mark.parametrize("metric", ["dense_e", "unit_e"])
def test_other_metrics_and_no_adaptation(model, data, metric):
    fit = model.sample(data=data, chains=1, seed=5, iter_warmup=200, iter_sampling=200,
                       metric=metric, show_progress=False)
    assert fit.draws().shape == (200, 1, 9)  # 7 sampler columns + mu + s
    fixed = model.sample(data=data, chains=1, seed=5, iter_warmup=0, iter_sampling=50,
                         adapt_engaged=False, step_size=0.3, show_progress=False)
    assert fixed.draws().shape[0] == 50


def test_log_prob_is_the_analytic_density_and_gradient(model, data):
    mu, s = 0.7, 1.9
    for jacobian in (False, True):
        out = model.log_prob({"mu": mu, "s": s}, data=data, jacobian=jacobian, sig_figs=15)
        assert list(out.columns) == ["lp__", "g_mu", "g_s"]
        lp = log_density(data, mu, s) + (np.log(s) if jacobian else 0.0)
        assert out["lp__"].iloc[0] == pytest.approx(lp, abs=1e-9)
        y = np.asarray(data["y"])
        g_mu = -(mu - data["mu0"]) / data["tau"] ** 2 + (y - mu).sum() / data["sigma"] ** 2
        # gradient with respect to the unconstrained log(s)
        g_s = -1.0 - np.log(s) + (1.0 if jacobian else 0.0)
        assert out["g_mu"].iloc[0] == pytest.approx(g_mu, abs=1e-9)
        assert out["g_s"].iloc[0] == pytest.approx(g_s, abs=1e-9)


def test_missing_data_variable_is_named(model, data):
    incomplete = {k: v for k, v in data.items() if k != "tau"}
    with pytest.raises(RuntimeError, match=r"variable name=tau"):
        model.optimize(data=incomplete, seed=1)


def test_front_end_rejects_bad_arguments_with_usage_errors(model, tmp_path):
    exe = model.exe_file
    cases = [
        (["method=optimize", "iter=abc"], 64, "iter"),
        (["method=optimize", "bogus=1"], 64, "bogus"),
        (["method=sample", "metric=fancy"], 64, "metric"),
        (["method=optimize", "data", f"file={tmp_path / 'missing.json'}"], 66, "missing.json"),
        (["method=variational"], 64, "not supported"),
    ]
    for argv, code, needle in cases:
        proc = subprocess.run([exe, *argv, "output", f"file={tmp_path / 'o.csv'}"],
                              capture_output=True, text=True)
        assert proc.returncode == code, (argv, proc.stdout, proc.stderr)
        assert needle in proc.stderr + proc.stdout
    bad_json = tmp_path / "bad.json"
    bad_json.write_text('{"N": 2, "y": [1.0,')
    proc = subprocess.run([exe, "method=optimize", "data", f"file={bad_json}"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 65 and "bad.json" in proc.stderr


def test_info_reports_the_stan_version(model):
    out = subprocess.run([model.exe_file, "info"], capture_output=True, text=True, check=True)
    assert "stan_version_major = 2" in out.stdout and "STAN_THREADS = false" in out.stdout
    # the Stan version of the toolchain in use (2.35 or 2.39: PYSTANFLDCRF_STAN_VERSION)
    major, minor, patch = toolchain.info().stan_version.split(".")
    info = model.exe_info()
    assert (info["stan_version_major"], info["stan_version_minor"],
            info["stan_version_patch"]) == (major, minor, patch)
    assert minor in ("35", "39")


def test_syntax_error_surfaces_stancs_message(tmp_path):
    bad = tmp_path / "broken.stan"
    bad.write_text("parameters { real mu }\nmodel { mu ~ normal(0, 1); }\n")
    with pytest.raises(toolchain.StanCompileError, match=r"(?s)stanc.*line 1"):
        toolchain.compile(bad)


def test_bad_file_names_are_rejected(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.stan"):
        toolchain.compile(tmp_path / "nowhere.stan")
    odd = tmp_path / "1-model.stan"
    odd.write_text("parameters { real mu; }\n")
    with pytest.raises(ValueError, match="1-model.stan"):
        toolchain.compile(odd)


def test_included_files_change_the_build_key(tmp_path):
    inc = tmp_path / "prior.stanfunctions"
    inc.write_text("real my_prior(real x) { return -x^2; }\n")
    prog = tmp_path / "uses_include.stan"
    prog.write_text("functions {\n#include prior.stanfunctions\n}\nparameters { real x; }\n"
                    "model { target += my_prior(x); }\n")
    incs = toolchain._included_files(prog, [])
    assert incs == [inc.resolve()]
    key1 = toolchain._build_key(prog, incs)
    inc.write_text("real my_prior(real x) { return -2 * x^2; }\n")
    assert toolchain._build_key(prog, incs) != key1


def test_concurrent_compiles_build_once(tmp_path):
    # A source nobody has built: a unique comment changes the cache key.
    prog = tmp_path / "concurrent.stan"
    prog.write_text(f"// {uuid.uuid4()}\n" + EXAMPLE.read_text())
    script = textwrap.dedent("""
        import json, sys
        from pystanfldcrf import toolchain
        r = toolchain.build(sys.argv[1])
        print(json.dumps({"exe": str(r.exe_file), "built": r.built}))
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script, str(prog)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert results[0]["exe"] == results[1]["exe"]
    assert sorted(r["built"] for r in results) == [False, True]
    assert os.access(results[0]["exe"], os.X_OK)
    # The cached build is what a third call gets, without building.
    assert toolchain.build(prog).built is False


def test_real_cmdstan_is_used_when_present(tmp_path, monkeypatch):
    home = tmp_path / "cmdstan-2.36.0"
    home.mkdir()
    (home / "makefile").write_text("CMDSTAN_VERSION := 2.36.0\n")
    monkeypatch.setenv("CMDSTAN", str(home))
    got = toolchain.info()
    assert got.toolchain == "cmdstan"
    assert got.cmdstan_path == home and got.cmdstan_version == "2.36.0"

    # compiling with it (in the cache, never beside the program): test_faults_toolchain.py


def test_cache_folder_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv("CMDSTAN", raising=False)
    # info() reports the folder compile() uses (asked before moving the cache: an empty
    # cache holds no downloaded Stan version, so under Stan 2.39 it has nothing to describe)
    assert toolchain.info().cache_dir == toolchain.cache_dir()
    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path / "c"))
    assert toolchain.cache_dir() == tmp_path / "c"
    monkeypatch.delenv("PYSTANFLDCRF_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert toolchain.cache_dir() == tmp_path / "xdg" / "pystanfldcrf"


def test_cli_shows_the_toolchain():
    out = subprocess.run([sys.executable, "-m", "pystanfldcrf", "toolchain"],
                         capture_output=True, text=True, check=True).stdout
    assert "httpstan-wheel" in out and f"stan version     {toolchain.info().stan_version}" in out
    # every installed Stan version is listed (the installed httpstan's at least)
    assert "Stan 2.35.0 (httpstan 4.13.0, installed package" in out


def test_find_program_takes_paths_and_shipped_names(tmp_path, monkeypatch):
    assert toolchain.find_program(str(EXAMPLE)) == EXAMPLE.resolve()
    monkeypatch.setattr(toolchain, "stan_dir", lambda: tmp_path)
    (tmp_path / "shipped.stan").write_text("parameters { real x; }\n")
    assert toolchain.find_program("shipped") == tmp_path / "shipped.stan"
    with pytest.raises(FileNotFoundError, match="no_such_program"):
        toolchain.find_program("no_such_program")


def test_stan_dir_holds_the_front_end_source():
    assert (toolchain.stan_dir() / "frontend" / "cmdstan_frontend.cpp").is_file()
    assert Path(toolchain.stan_dir() / "examples" / "normal_mean.stan").is_file()


def test_threaded_build_runs_chains_in_one_process(data):
    threaded = toolchain.compile(EXAMPLE, threads=True)
    assert threaded.exe_info()["STAN_THREADS"] == "true"
    assert threaded.exe_file != toolchain.compile(EXAMPLE).exe_file
    fit = threaded.sample(data=data, chains=2, seed=3, iter_warmup=300, iter_sampling=300,
                          show_progress=False)
    # cmdstanpy ran both chains in one process (num_chains=2) and read one CSV per chain
    assert len(cmdstanpy_compat.csv_files(fit)) == 2
    assert len(cmdstanpy_compat.stdout_files(fit)) == 1   # one process's transcript
    draws = fit.draws(concat_chains=False)
    assert draws.shape[:2] == (300, 2)
    assert not np.allclose(draws[:, 0, 7], draws[:, 1, 7])  # chains differ (own RNG)
    mean, sd = posterior_mu(data)
    assert abs(fit.stan_variable("mu").mean() - mean) < 5 * sd / np.sqrt(300)
    opt = threaded.optimize(data=data, seed=1, sig_figs=12)
    assert opt.optimized_params_dict["mu"] == pytest.approx(mean, abs=1e-5)


def test_compile_slots_limit_concurrent_compiles(tmp_path, monkeypatch):
    """With every slot held by another process, a compile waits; it goes on once one frees."""
    import threading

    from filelock import FileLock

    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path))
    monkeypatch.setenv("PYSTANFLDCRF_COMPILE_SLOTS", "1")
    (tmp_path / "locks").mkdir()
    held = FileLock(str(tmp_path / "locks" / "compile-slot-0.lock"), thread_local=False)
    held.acquire()
    entered = threading.Event()

    def compile_step():
        with toolchain._compile_slot():
            entered.set()

    worker = threading.Thread(target=compile_step)
    worker.start()
    assert not entered.wait(1.5), "a compile started while every slot was taken"
    held.release()
    assert entered.wait(5), "the compile did not start after a slot was freed"
    worker.join(5)
    monkeypatch.setenv("PYSTANFLDCRF_COMPILE_SLOTS", "zero")
    with pytest.raises(ValueError, match="PYSTANFLDCRF_COMPILE_SLOTS"):
        with toolchain._compile_slot():
            pass


def test_executables_carry_their_shared_libraries(model, tmp_path):
    """A cached build loads libtbb from its own folder (runpath $ORIGIN), so removing the
    virtualenv that linked it cannot break it; a copy of the folder loads its own copy."""
    import shutil

    if toolchain.info().toolchain != "httpstan-wheel":
        pytest.skip("real CmdStan builds link as CmdStan does")
    exe = Path(model.exe_file)
    copy = tmp_path / "moved"
    shutil.copytree(exe.parent, copy)
    moved = copy / exe.name
    resolved = subprocess.run(["ldd", str(moved)], capture_output=True, text=True,
                              check=True).stdout
    tbb = [line for line in resolved.splitlines() if "libtbb" in line]
    assert tbb and all(str(copy) in line for line in tbb), resolved
    out = subprocess.run([str(moved), "info"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_each_stan_version_has_its_own_builds():
    """The cache keys hold the Stan version (its httpstan release): a program built with
    Stan 2.35 is never reused for 2.39, and each executable reports its own version."""
    from pystanfldcrf import stan_wheels

    old, new = stan_wheels.select("2.35") if cmdstanpy_compat.MAJOR < 2 else None, \
        stan_wheels.select("2.39")
    includes = toolchain._included_files(EXAMPLE, [])
    wheels = [w for w in (old, new) if w is not None]
    keys = {w.stan_version: (toolchain._build_key(EXAMPLE, includes, wheel=w),
                             toolchain._model_key(EXAMPLE, includes, wheel=w),
                             toolchain._frontend_key(wheel=w)) for w in wheels}
    if old is not None:
        assert all(a != b for a, b in zip(keys["2.35.0"], keys["2.39.0"], strict=True))
    exe = toolchain.build(EXAMPLE, stan_version="2.39").exe_file
    out = subprocess.run([exe, "info"], capture_output=True, text=True, check=True).stdout
    assert "stan_version_minor = 39" in out
    listed = [w.stan_version for w in stan_wheels.available()]
    assert "2.39.0" in listed and "2.35.0" in listed
    with pytest.raises(ValueError, match="Stan 2.1 is not one of the supported versions"):
        toolchain.build(EXAMPLE, stan_version="2.1")


def test_the_stan_version_variable_is_checked(monkeypatch):
    monkeypatch.setenv("PYSTANFLDCRF_STAN_VERSION", "newest")
    with pytest.raises(ValueError, match="PYSTANFLDCRF_STAN_VERSION must be a Stan version"):
        toolchain.info()


def test_front_end_writes_cmdstans_config_and_metric_json(model, data, tmp_path):
    """The files cmdstanpy 2 reads besides the CSV: FILE_config.json (output
    save_cmdstan_config=1) in CmdStan's layout and FILE_metric.json (adapt save_metric=1)."""
    (tmp_path / "d.json").write_text(json.dumps(data))
    csv = tmp_path / "run.csv"
    cmd = [model.exe_file, "id=3", "random", "seed=5", "data", f"file={tmp_path / 'd.json'}",
           "output", f"file={csv}", "save_cmdstan_config=1", "method=sample",
           "num_samples=40", "num_warmup=60", "thin=2", "algorithm=hmc", "engine=nuts",
           "max_depth=7", "metric=dense_e", "adapt", "engaged=1", "save_metric=1"]
    subprocess.run(cmd, capture_output=True, text=True, check=True)
    config = json.loads((tmp_path / "run_config.json").read_text())
    major, minor, patch = toolchain.info().stan_version.split(".")
    assert (config["stan_major_version"], config["stan_minor_version"],
            config["stan_patch_version"]) == (major, minor, patch)
    assert config["model_name"] == "normal_mean_model" and config["id"] == 3
    method = config["method"]
    assert method["value"] == "sample"
    sample = method["sample"]
    assert (sample["num_samples"], sample["num_warmup"], sample["thin"]) == (40, 60, 2)
    assert sample["save_warmup"] is False and sample["adapt"]["save_metric"] is True
    hmc = sample["algorithm"]["hmc"]
    assert sample["algorithm"]["value"] == "hmc" and hmc["engine"]["nuts"]["max_depth"] == 7
    assert hmc["metric"]["value"] == "dense_e"
    assert config["random"]["seed"] == 5 and config["output"]["file"] == str(csv)
    metric = json.loads((tmp_path / "run_metric.json").read_text())
    assert metric["metric_type"] == "dense_e" and metric["stepsize"] > 0
    inv = np.asarray(metric["inv_metric"])
    assert inv.shape == (2, 2) and np.allclose(inv, inv.T)   # mu and log s: 2 x 2, symmetric
    # the CSV's own adaptation block holds the same step size
    step = [line for line in csv.read_text().splitlines() if line.startswith("# Step size")]
    assert float(step[0].split("=")[1]) == pytest.approx(metric["stepsize"], rel=1e-5)
    # as in CmdStan, a metric can only be saved when it is adapted
    bad = subprocess.run([*cmd[:-2], "engaged=0", "save_metric=1"], capture_output=True,
                         text=True)
    assert bad.returncode == 64 and "adaptation is engaged" in bad.stderr


def test_cmdstanpy2_never_gets_an_older_stan(monkeypatch, tmp_path):
    """Under cmdstanpy 2 (which refuses Stan < 2.37) the default skips Stan 2.35, asking for
    it is a clear error, and describing the toolchain never downloads one."""
    from pystanfldcrf import stan_wheels

    monkeypatch.setattr(cmdstanpy_compat, "MAJOR", 2)
    monkeypatch.setenv("PYSTANFLDCRF_CACHE", str(tmp_path / "empty"))   # no 2.39 here
    monkeypatch.delenv("PYSTANFLDCRF_STAN_VERSION", raising=False)
    with pytest.raises(RuntimeError, match="toolchain --install 2.39"):
        stan_wheels.select(install_missing=False)
    with pytest.raises(RuntimeError, match="no Stan toolchain that cmdstanpy 2 runs"):
        toolchain.info()
    with pytest.raises(RuntimeError, match="runs only Stan 2.37 or later, but Stan 2.35.0"):
        stan_wheels.select("2.35")
    assert not (tmp_path / "empty" / "toolchains").exists()
