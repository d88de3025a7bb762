"""Fit executors: the nested CV gives the same result inline, on a local process pool and
on a real Dask LocalCluster of two workers, and the fits really run on the workers."""

from __future__ import annotations

import json
import os
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest
from test_evaluation_protocol import CentroidFamily, _data

from pystanfldcrf.evaluation import run_nested_cv
from pystanfldcrf.evaluation.executors import (
    DaskFitExecutor,
    InlineExecutor,
    ProcessPoolFitExecutor,
    make_executor,
    threads_per_job,
)

distributed = pytest.importorskip("distributed")


class NoisyCentroid(CentroidFamily):
    """CentroidFamily whose probabilities depend on the fit's seed and on the training
    sequences (so a fit given another fit's seed or data gives other numbers), which
    records the process it ran in, and whose ``prepare`` leaves a marker file per call."""

    name = "noisy-centroid"

    def __init__(self, marker_dir: str | None = None, fail_sign: int | None = None):
        self.marker_dir = marker_dir
        self.fail_sign = fail_sign

    def prepare(self):
        if self.marker_dir:
            Path(self.marker_dir, f"prepared-{os.getpid()}").write_text("ok")

    def fit_predict(self, setting, X_train, y_train, X_eval, seed):
        if self.fail_sign is not None and setting["sign"] == self.fail_sign:
            raise RuntimeError("diverged on purpose")
        r = super().fit_predict(setting, X_train, y_train, X_eval, seed)
        rng = np.random.default_rng(seed)
        shift = 0.05 * rng.uniform(-1, 1) + 1e-3 * len(X_train)
        for v, ps in r.proba.items():
            r.proba[v] = [np.clip(p + np.array([-shift, shift]), 0.0, 1.0) for p in ps]
        r.info = {"pid": os.getpid(), "seed": int(seed),
                  "c_order": all(x.flags.c_contiguous for x in [*X_train, *X_eval])}
        return r


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as c:
        yield c


def _summary(res):
    return {"proba": [np.asarray(p).round(12).tolist() for p in res.scored.proba],
            "folds": [(f.index, f.selected_setting, f.selected_variant,
                       json.dumps(f.inner_mt, sort_keys=True), f.info["seed"])
                      for f in res.folds]}


def test_inline_executor_keeps_the_exception_for_result():
    ex = InlineExecutor()
    ok, bad = ex.submit(divmod, 7, 2), ex.submit(divmod, 1, 0)
    assert ex.wait_any([ok, bad]) == [ok, bad] and ex.slots == 1
    assert ex.result(ok) == (3, 1)
    with pytest.raises(ZeroDivisionError):
        ex.result(bad)


def test_make_executor_choices():
    assert isinstance(make_executor(None, 1), InlineExecutor)
    with make_executor(None, 2) as ex:
        assert isinstance(ex, ProcessPoolFitExecutor) and ex.slots == 2
    with pytest.raises(ValueError, match="jobs"):
        make_executor(None, 0)


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(OSError, match="tcp://127.0.0.1:9"):
        DaskFitExecutor("tcp://127.0.0.1:9", timeout=2)


def test_nested_cv_is_the_same_on_every_executor(cluster, tmp_path):
    data = _data()
    fam = NoisyCentroid(str(tmp_path))
    local = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=4)
    pool = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=4, jobs=2)
    ticks = []

    class Bar:
        def __init__(self, total):
            ticks.append(total)

        def update(self, n):
            ticks.append(n)

        def close(self):
            pass

    with distributed.Client(cluster) as client:
        ex = DaskFitExecutor(client=client)
        assert ex.slots == 2
        dask = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=4,
                             executor=ex, progress=Bar)
        worker_pids = set(client.run(os.getpid).values())
        ex.close()           # a given client is left open
        assert client.status == "running"
    assert _summary(dask) == _summary(local) == _summary(pool)
    # another seed gives other numbers: the comparison above can fail
    other = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=5)
    assert _summary(other)["proba"] != _summary(local)["proba"]
    # progress: one tick per fit on the client side
    assert ticks[0] == 15 and ticks[1:] == [1] * 15
    # the refits ran on the cluster's workers, not here; prepare ran on each worker
    assert {f.info["pid"] for f in dask.folds} <= worker_pids
    assert os.getpid() not in worker_pids and len(worker_pids) == 2
    prepared = {p.name for p in tmp_path.glob("prepared-*")}
    assert {f"prepared-{pid}" for pid in worker_pids} <= prepared


def test_failures_on_the_cluster(cluster):
    data = _data()
    with distributed.Client(cluster) as client:
        ex = DaskFitExecutor(client=client)
        # a failing inner setting is disqualified, as in a local run
        res = run_nested_cv(NoisyCentroid(fail_sign=-1), data, n_outer=2, n_inner=2,
                            quick=True, executor=ex)
        assert all(f.selected_setting == {"sign": 1} for f in res.folds)
        assert all(f.inner_mt['{"sign": -1}'] == {} for f in res.folds)
        # every setting failing stops the sweep with the fold named
        with pytest.raises(RuntimeError, match="outer fold"):
            run_nested_cv(NoisyCentroid(fail_sign=1), data, n_outer=2, n_inner=2,
                          quick=True, executor=ex, settings=[{"sign": 1}])


def test_fits_get_c_ordered_inputs_whatever_the_layout_of_the_data():
    # pickling (process pool, Dask) turns Fortran-ordered views into C arrays, and fit
    # results depend on the layout: every executor must hand the fits the same layout
    data = _data()
    data.X = [np.asfortranarray(np.hstack([x, x]))[:, :2] for x in data.X]
    assert not data.X[0].flags.c_contiguous
    res = run_nested_cv(NoisyCentroid(), data, n_outer=2, n_inner=2, quick=True)
    assert all(f.info["c_order"] for f in res.folds)


def test_cancel_drops_queued_futures():
    ex = InlineExecutor()
    fut: Future = Future()
    ex.cancel([fut])
    assert fut.cancelled()


VOLATILE = ("seconds", "us_per_frame", "date_utc", "command", "machine", "jobs", "run")


def _without_timing(obj):
    """results.json without wall-clock times and the run's own description."""
    if isinstance(obj, dict):
        return {k: _without_timing(v) for k, v in obj.items()
                if not any(word in k for word in VOLATILE)}
    if isinstance(obj, list):
        return [_without_timing(v) for v in obj]
    return obj


@pytest.mark.compiler
@pytest.mark.slow
def test_reproduce_quick_on_a_local_cluster_equals_the_local_run(tmp_path, capsys):
    from test_jaad_loader import write_jaad

    from pystanfldcrf.cli import main

    root = write_jaad(tmp_path / "JAAD", n_videos=9, seed=2)
    common = ["reproduce", "jaad", "--quick", "--data", str(root), "--systems", "mtn",
              "--cache-dir", str(tmp_path / "cache")]
    assert main(common + ["--out", str(tmp_path / "local")]) == 0
    assert main(common + ["--out", str(tmp_path / "dask"), "--scheduler", "local",
                          "--jobs", "2"]) == 0
    printed = capsys.readouterr()
    assert "dask LocalCluster of 2 workers" in printed.out
    assert "FLDCRF-mtn" in printed.err          # the progress bar of the Dask run
    local = json.loads((tmp_path / "local" / "results.json").read_text())
    dask = json.loads((tmp_path / "dask" / "results.json").read_text())
    assert local["systems"]["FLDCRF-mtn"]["n_fits"] == 15
    assert _without_timing(dask) == _without_timing(local)
    # the outer-test predictions themselves, to 1e-6, are the same
    rec = {k: json.loads((tmp_path / k / "systems" / "FLDCRF-mtn.json").read_text())
           for k in ("local", "dask")}
    assert rec["dask"]["scored"]["proba"] == rec["local"]["scored"]["proba"]
    assert rec["dask"]["run"]["executor"] == "dask LocalCluster of 2 workers"
    assert rec["local"]["run"]["executor"] == "inline"


def test_reproduce_names_a_bad_scheduler(capsys):
    from pystanfldcrf.cli import main

    assert main(["reproduce", "jaad", "--quick", "--scheduler", "not-an-address"]) == 1
    assert "not-an-address" in capsys.readouterr().err


def _pem_files(sec, folder: Path) -> dict[str, str]:
    """The temporary Security's CA, client certificate and key as PEM files."""
    files = {"ca_file": sec.tls_ca_file, "cert": sec.tls_client_cert,
             "key": sec.tls_client_key}
    out = {}
    for name, pem in files.items():
        path = folder / f"{name}.pem"
        path.write_text(pem)
        out[name] = str(path)
    return out


def test_nested_cv_over_tls_equals_the_local_run(tmp_path):
    import dask.config
    from distributed import Security

    data = _data()
    fam = NoisyCentroid()
    local = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=4)
    sec = Security.temporary()
    pem = _pem_files(sec, tmp_path)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", security=sec) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        # certificates from files (the CLI's --tls-ca-file/--tls-cert/--tls-key)
        with make_executor(address, 1, tls=pem) as ex:
            assert ex.name == f"dask scheduler {address}" and ex.slots == 2
            assert ex.client.security.require_encryption
            over_files = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True, seed=4,
                                       executor=ex)
            worker_pids = set(ex.client.run(os.getpid).values())
        # ... and from Dask's own configuration
        config = {"distributed.comm.tls.ca-file": pem["ca_file"],
                  "distributed.comm.tls.client.cert": pem["cert"],
                  "distributed.comm.tls.client.key": pem["key"]}
        with dask.config.set(config), DaskFitExecutor(address, timeout=10) as ex:
            over_config = run_nested_cv(fam, data, n_outer=3, n_inner=2, quick=True,
                                        seed=4, executor=ex)
        # without certificates there is no connection: a clear error before any fit
        with pytest.raises(ValueError, match="tls:// scheduler needs the CA certificate"):
            make_executor(address, 1)
    assert _summary(over_files) == _summary(local) == _summary(over_config)
    assert {f.info["pid"] for f in over_files.folds} <= worker_pids
    assert os.getpid() not in worker_pids


def test_tls_options_are_checked(tmp_path):
    with pytest.raises(ValueError, match="need a tls://HOST:PORT scheduler"):
        make_executor("tcp://127.0.0.1:8786", 1, tls={"ca_file": "ca.pem"})
    with pytest.raises(ValueError, match="--tls-cert: file not found: .*missing.pem"):
        make_executor("tls://127.0.0.1:8786", 1,
                      tls={"ca_file": __file__, "cert": str(tmp_path / "missing.pem")})


def _fit_threads():
    from pystanfldcrf import FLDCRF
    return FLDCRF().threads()


def test_pool_workers_divide_the_cores_between_their_fits(monkeypatch):
    """jobs x threads never exceeds the cores: each of the pool's workers gives its fits
    cores // jobs threads by default; PYSTANFLDCRF_THREADS set by the user wins."""
    monkeypatch.delenv("PYSTANFLDCRF_THREADS", raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert [threads_per_job(j) for j in (1, 2, 3, 8, 16)] == [8, 4, 2, 1, 1]
    monkeypatch.setenv("PYSTANFLDCRF_THREADS", "3")
    assert threads_per_job(2) == 3
    monkeypatch.undo()
    cores = len(os.sched_getaffinity(0))
    with ProcessPoolFitExecutor(2) as ex:
        assert ex.submit(_fit_threads).result() == max(1, cores // 2)
