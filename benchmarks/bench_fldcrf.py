"""FLDCRF performance on a JAAD-sized synthetic problem; writes reports/performance.md.

    .venv/bin/python benchmarks/bench_fldcrf.py            # full run (~6 min idle)
    .venv/bin/python benchmarks/bench_fldcrf.py --quick    # smaller problem, smoke test

Measures, on 100 training sequences x 150 frames x 29 features (binary labels whose
frames come in hidden sub-phases), each figure beside its reference in the same run
(issue 15's goal table):

- log density + gradient of the Stan program (its log_prob method over many parameter
  sets): the fast program (C++ forward-backward, analytic gradient) against the
  reference program (forward algorithm in Stan, autodiff) and a batched numpy log Z
  forward pass of the same model;
- training: FLDCRF 1/1, 1/3, 2/2, 2/3 (Stan BFGS through cmdstanpy) and 2/3 L-BFGS with
  the fast program, and 2/3 BFGS with the reference program from the same start (same
  optimum?), with held-out accuracy;
- where a 1/1 fit's wall time goes (data preparation, data file, Stan process);
- LCCRF (1/1) trained here versus CRFsuite (python-crfsuite, L2 only, same data and
  the same penalty): the median wall time of 5 alternating pairs of fits (each fit takes
  well under a second, so a single pair moved the ratio between 1.7 and 4.1 x);
- numpy filter + smooth of the 15,000 training frames (batched) against the
  per-sequence log-space code and the log Z pass;
- streaming filter latency per frame for 2/3, against the log-space update.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pystanfldcrf import FLDCRF, inference
from pystanfldcrf.estimator import compiled_program
from pystanfldcrf.machine import machine_description
from pystanfldcrf.stan_io import write_stan_data

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = [(1, 1), (1, 3), (2, 2), (2, 3)]
FITS = [(1, 1, "bfgs"), (1, 3, "bfgs"), (2, 2, "bfgs"), (2, 3, "bfgs"), (2, 3, "lbfgs")]


def synthetic(n_seq: int, n_frames: int, n_features: int, seed: int):
    """Binary labels in 3-6 segments; label 0 has two hidden phases (feature 0 near -2
    or +2, feature 1 shifted by phase), label 1 sits near 0. Other features: AR(1) noise
    with a weak label signal."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for _ in range(n_seq):
        cuts = np.sort(rng.choice(np.arange(10, n_frames - 10), size=int(rng.integers(2, 6)),
                                  replace=False))
        bounds = [0, *cuts.tolist(), n_frames]
        label = int(rng.integers(0, 2))
        y = np.empty(n_frames, dtype=int)
        f0 = np.empty(n_frames)
        f1 = np.empty(n_frames)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            y[a:b] = label
            phase = float(rng.choice([-1.0, 1.0]))
            f0[a:b] = (2.0 * phase if label == 0 else 0.0) + 0.5 * rng.normal(size=b - a)
            f1[a:b] = (0.5 * phase if label == 0 else -0.5) + 0.8 * rng.normal(size=b - a)
            label = 1 - label
        noise = np.empty((n_frames, n_features - 2))
        noise[0] = rng.normal(size=n_features - 2)
        for t in range(1, n_frames):
            noise[t] = 0.8 * noise[t - 1] + 0.6 * rng.normal(size=n_features - 2)
        noise[:, :3] += 0.3 * y[:, None]
        xs.append(np.column_stack([f0, f1, noise]))
        ys.append(y)
    return xs, ys


def child_cpu() -> float:
    """CPU seconds (user + system) used so far by finished child processes: the Stan
    executables. Unlike wall time it does not grow when other jobs share the cores."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def accuracy(pred, ys) -> float:
    return float(np.mean(np.concatenate(pred) == np.concatenate(ys)))


class ReferenceFLDCRF(FLDCRF):
    """FLDCRF fitted with stan/fldcrf_reference.stan (the forward algorithm in Stan)."""

    _program = "fldcrf_reference"


def time_log_prob(est: FLDCRF, xs, ys, n_sets: int, rng: np.random.Generator,
                  exe: str | None = None, threads: int = 1, grainsize: int | None = None,
                  with_cpu: bool = False) -> float | tuple[float, float]:
    """Seconds per log density + gradient evaluation of the Stan program: its log_prob
    method on n_sets parameter sets minus the same on one set (start-up, data reading).
    All parameters are unconstrained, so the unconstrained vector is the packed one."""
    exe = exe or str(compiled_program().exe_file)
    layout = est.layout_
    groups = ("emission", "bias", "transition", "influence")
    env = dict(os.environ, STAN_NUM_THREADS=str(threads))
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data.json"
        d = est.stan_data(xs, ys)
        if grainsize is not None:
            d["grainsize"] = grainsize
        d["n_threads"] = threads
        data.write_text(json.dumps(d))
        seconds, cpu = {}, {}
        for n in (1, n_sets):
            rows = []
            for _ in range(n):
                packed = layout.pack(layout.random_params(rng, 0.1))
                rows.append(np.concatenate([packed[g] for g in groups]).tolist())
            params = Path(tmp) / f"params{n}.json"
            params.write_text(json.dumps({"params_r": rows}))
            cmd = [exe, "log_prob", f"unconstrained_params={params}", "jacobian=0", "data",
                   f"file={data}", "output", f"file={Path(tmp) / 'out.csv'}"]
            best, best_cpu = np.inf, np.inf
            for _ in range(2):
                t0, c0 = time.perf_counter(), child_cpu()
                subprocess.run(cmd, check=True, capture_output=True, env=env)
                best = min(best, time.perf_counter() - t0)
                best_cpu = min(best_cpu, child_cpu() - c0)
            seconds[n] = best
            cpu[n] = best_cpu
    if with_cpu:
        return ((seconds[n_sets] - seconds[1]) / (n_sets - 1),
                (cpu[n_sets] - cpu[1]) / (n_sets - 1))
    return (seconds[n_sets] - seconds[1]) / (n_sets - 1)


#: alternating (LCCRF fit, CRFsuite fit) pairs behind the LCCRF goal's median ratio
LCCRF_PAIRS = 5


#: CRFsuite keeps a state feature only when its attribute's summed value reaches
#: feature.minfreq (default 0): on z-scored inputs that drops about half of them. Far
#: below 0 keeps them all, so both trainers fit the same 64-parameter model.
CRFSUITE_MINFREQ = -1e300


def crfsuite_run(xs, ys, xt, yt, c2: float, max_iter: int,
                 minfreq: float = CRFSUITE_MINFREQ) -> dict:
    """Train CRFsuite (L-BFGS, L2 c2, a bias attribute, every state and transition
    feature) in this process: wall and CPU seconds, iterations, its final loss, the
    number of features kept, its weights and its held-out Viterbi accuracy."""
    import pycrfsuite

    def feats(x):
        return [{**{f"f{j}": float(v) for j, v in enumerate(row)}, "bias": 1.0} for row in x]

    trainer = pycrfsuite.Trainer(verbose=False, algorithm="lbfgs")
    for x, y in zip(xs, ys, strict=True):
        trainer.append(feats(x), [str(v) for v in y])
    trainer.set_params({"c1": 0.0, "c2": c2, "max_iterations": max_iter,
                        "feature.minfreq": minfreq,
                        "feature.possible_transitions": True,
                        "feature.possible_states": True})
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "m.crfsuite")
        t0, c0 = time.perf_counter(), time.process_time()
        trainer.train(path)
        seconds = time.perf_counter() - t0
        cpu = time.process_time() - c0
        iters = trainer.logparser.iterations
        tagger = pycrfsuite.Tagger()
        tagger.open(path)
        pred = [np.array([int(v) for v in tagger.tag(feats(x))]) for x in xt]
        info = tagger.info()
        tagger.close()
    return {"seconds": seconds, "cpu": cpu, "iters": len(iters),
            "loss": float(iters[-1]["loss"]), "n_features": len(info.state_features)
            + len(info.transitions), "state_features": dict(info.state_features),
            "transitions": dict(info.transitions), "acc": accuracy(pred, yt)}


def crfsuite_objective(lc: FLDCRF, cs: dict, xs, ys) -> float:
    """This project's objective (log-likelihood minus the prior penalty) at CRFsuite's
    weights: the LCCRF ``lc`` with its parameters replaced by CRFsuite's."""
    K, D = len(lc.classes_), lc.n_features_in_
    W = np.zeros((K, D))
    b = np.zeros(K)
    A = np.zeros((K, K))
    for (attr, label), w in cs["state_features"].items():
        k = int(label)
        if attr == "bias":
            b[k] = w
        else:
            W[k, int(attr[1:])] = w
    for (a, c), w in cs["transitions"].items():
        A[int(a), int(c)] = w
    m = copy.deepcopy(lc)
    m.params_ = {**lc.params_, "emission": [W], "bias": [b], "transition": [A]}
    return float(m.objective(xs, ys))


def lccrf_versus_crfsuite(xs, ys, xt, yt, c2: float) -> dict:
    """LCCRF_PAIRS alternating (FLDCRF 1/1 fit, CRFsuite fit) pairs on one data set:
    wall times, both objectives (this project's, at each trainer's optimum), held-out
    Viterbi accuracies, and CRFsuite with its default feature.minfreq (0) for scale."""
    walls, cs_walls = [], []
    for _ in range(LCCRF_PAIRS):
        lc = FLDCRF(n_layers=1, n_states=1, partition="full", sigma2=1.0, algorithm="bfgs",
                    random_state=0)
        t0 = time.perf_counter()
        lc.fit(xs, ys)
        walls.append(time.perf_counter() - t0)
        zs = [(x - lc.mean_) / lc.scale_ for x in xs]
        zt = [(x - lc.mean_) / lc.scale_ for x in xt]
        cs = crfsuite_run(zs, ys, zt, yt, c2, 2000)
        cs_walls.append(cs["seconds"])
    default = crfsuite_run(zs, ys, zt, yt, c2, 2000, minfreq=0.0)
    obj_cs = crfsuite_objective(lc, cs, xs, ys)
    ratios = [a / b for a, b in zip(walls, cs_walls, strict=True)]
    out = {"wall": float(np.median(walls)), "cs_wall": float(np.median(cs_walls)),
           "ratio": float(np.median(walls)) / float(np.median(cs_walls)),
           "ratios": ratios, "objective": lc.objective_, "cs_objective": obj_cs,
           "cs_loss": cs["loss"], "rel_obj": abs(lc.objective_ - obj_cs) / abs(obj_cs),
           "acc": accuracy(lc.decode(xt), yt), "cs_acc": cs["acc"], "iter": lc.n_iter_,
           "cs_iters": cs["iters"], "cs_cpu": cs["cpu"], "cs_features": cs["n_features"],
           "n_params": sum(lc.layout_.n_params().values()),
           "default_features": default["n_features"], "default_acc": default["acc"],
           "default_objective": crfsuite_objective(lc, default, xs, ys),
           "threads": lc.threads()}
    print(f"LCCRF vs CRFsuite: {out['wall']:.3f} s vs {out['cs_wall']:.3f} s = "
          f"{out['ratio']:.2f} x (pairs {', '.join(f'{r:.2f}' for r in ratios)}); objectives "
          f"{out['objective']:.6f} / {obj_cs:.6f} (CRFsuite loss {cs['loss']:.6f}); "
          f"accuracy {out['acc']:.3f} / {cs['acc']:.3f}; CRFsuite features "
          f"{cs['n_features']} (default minfreq: {default['n_features']})", flush=True)
    return out


def machine() -> str:
    from pystanfldcrf import toolchain
    info = toolchain.info()
    return (f"{machine_description(compiler=True)}, numpy {np.__version__}; toolchain "
            f"{info.toolchain}, Stan {info.stan_version}")


def fit_row(m: FLDCRF, xs, ys, xt, yt, label: str) -> dict:
    """Fit ``m`` and measure it: wall, Stan CPU, iterations, objective, accuracies."""
    t0, c0 = time.perf_counter(), child_cpu()
    m.fit(xs, ys)
    wall = time.perf_counter() - t0
    cpu = child_cpu() - c0
    run = m.restarts_[0]
    row = {"config": f"{m.n_layers}/{m.n_states}", "algorithm": m.algorithm, "program": label,
           "wall": wall, "cpu": cpu, "optimizer": run["seconds"], "iter": run["n_iter"],
           "evals": run["n_evals"], "converged": m.converged_, "reason": m.termination_,
           "acc_filter": accuracy(m.predict(xt, mode="filter"), yt),
           "acc_smooth": accuracy(m.predict(xt, mode="smooth"), yt),
           "acc_viterbi": accuracy(m.decode(xt), yt),
           "n_params": sum(m.layout_.n_params().values()), "objective": m.objective_,
           "threads": m.threads() if label != "reference" else 1}
    print(f"{row['config']} {row['algorithm']} ({label}, {row['threads']} threads): fit "
          f"{wall:.1f} s (Stan CPU {cpu:.1f} s), {row['iter']} iterations, {row['evals']} "
          f"evaluations, objective "
          f"{row['objective']:.6f}, converged={m.converged_}; held-out accuracy filter "
          f"{row['acc_filter']:.3f} smooth {row['acc_smooth']:.3f} viterbi "
          f"{row['acc_viterbi']:.3f}", flush=True)
    return row


def cpu_time(fn, reps: int) -> tuple[float, float]:
    """(wall, CPU) seconds per call of ``fn``, best of ``reps`` calls."""
    walls, cpus = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def fit_overhead(m: FLDCRF, xs, ys) -> dict:
    """Where a fit's wall time goes: the data dict, the data file (ours and cmdstanpy's
    own writer), and the Stan process (from the fit's own record)."""
    from stanio import write_stan_json

    t0 = time.perf_counter()
    data = m.stan_data(xs, ys)
    prep = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_stan_data(data, tmp)
        ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_stan_json(os.path.join(tmp, "stanio.json"), data)
        stanio = time.perf_counter() - t0
    return {"prep": prep, "json": ours, "stanio_json": stanio}


def streaming(m: FLDCRF, xt) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame latency (us) of online_filter().update, and of the same update done
    in log space (the exact path, the previous implementation's algorithm)."""
    f = m.online_filter()
    fast, exact = [], []
    for x in xt:
        f.reset()
        for row in x:
            t0 = time.perf_counter()
            f.update(row)
            fast.append(time.perf_counter() - t0)
    for x in xt:
        f.reset()
        for row in x:
            t0 = time.perf_counter()
            f._exact_update(np.asarray(row, dtype=float))
            exact.append(time.perf_counter() - t0)
    return np.array(fast) * 1e6, np.array(exact) * 1e6


def verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


JAAD_RESULTS = Path(__file__).resolve().parents[1] / "reports" / "jaad" / "results.json"
JAAD_FLDCRF = ("FLDCRF-mtn", "FLDCRF-mtn+veh", "FLDCRF-mtn+veh+sta")


def jaad_protocol_reason() -> str:
    """Where the JAAD protocol's time goes, from the same committed records."""
    try:
        systems = json.loads(JAAD_RESULTS.read_text())["systems"]
        runs = [systems[name] for name in JAAD_FLDCRF]
    except (OSError, KeyError, ValueError):
        return "- JAAD protocol: no record in reports/jaad/results.json."
    fits = sum(r["n_fits"] for r in runs)
    inner = [v["total"] for r in runs for v in r["inner_train_seconds"].values()]
    top = sum(r["inner_train_seconds"].get('{"n_layers": 2, "n_states": 3}', {}).get(
        "total", 0.0) for r in runs)
    train = sum(inner) + sum(sum(r["train_seconds_per_fold"]) for r in runs)
    wall = sum(r["wall_seconds"] for r in runs)
    return (f"- JAAD protocol (the records): {fits} fits (9 settings x 20 inner parts + 5 "
            f"refits per system) train for {train / 60:.1f} min in all, {train / fits:.1f} s "
            f"per fit on average under those runs' load (2/3 alone "
            f"{100 * top / max(1e-9, sum(inner)):.0f} % of the "
            f"inner training), i.e. {train / 2 / 60:.1f} min on 2 jobs of the "
            f"{wall / 60:.1f} min of wall time: the time is the fits themselves"
            + ("." if wall <= 20 * 60 else "; 20 min needs fewer or cheaper fits (warm "
               "starts, no refit of an identical fit), not less overhead.")
            + " The runs' load is in reports/jaad/NOTES.md: per-fit times depend on it.")


def jaad_protocol_row() -> str:
    """The JAAD protocol goal, read from the committed run records (this script does not
    run the protocol): the three FLDCRF systems' own run times, summed."""
    head = "| full JAAD protocol, 3 FLDCRF systems, --jobs 2 | 58.5 min (issue 15) | "
    try:
        systems = json.loads(JAAD_RESULTS.read_text())["systems"]
        runs = [systems[name] for name in JAAD_FLDCRF]
    except (OSError, KeyError, ValueError):
        return head + "no record in reports/jaad/results.json | <= 20 min | not measured |"
    minutes = sum(r["wall_seconds"] for r in runs) / 60
    dates = sorted(r["run"]["date_utc"] for r in runs)
    return (head + f"{minutes:.1f} min: sum of the systems' run times in reports/jaad "
            f"(runs {dates[0]} .. {dates[-1]} UTC, not this run; their load: "
            "reports/jaad/NOTES.md) | "
            f"<= 20 min | {verdict(minutes <= 20)} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small problem (smoke test)")
    ap.add_argument("--out", default=str(ROOT / "reports" / "performance.md"))
    args = ap.parse_args(argv)
    n_train, n_test, T, D = (20, 10, 60, 29) if args.quick else (100, 50, 150, 29)
    xs, ys = synthetic(n_train, T, D, seed=0)
    xt, yt = synthetic(n_test, T, D, seed=1)
    print(f"data: {n_train} train + {n_test} test sequences x {T} frames x {D} features",
          flush=True)
    t_start = time.perf_counter()
    load_before = os.getloadavg()
    fast_exe = str(compiled_program().exe_file)   # compile (or find) before timing anything
    ref_exe = str(compiled_program("fldcrf_reference").exe_file)

    # ---------------------------------------------------------------- training
    rows, models = [], {}
    for L, N, algorithm in FITS:
        m = FLDCRF(n_layers=L, n_states=N, partition="full", sigma2=1.0, algorithm=algorithm,
                   random_state=0)
        rows.append(fit_row(m, xs, ys, xt, yt, "fast"))
        if algorithm == "bfgs":
            models[(L, N)] = m
    ref_row = fit_row(ReferenceFLDCRF(n_layers=2, n_states=3, partition="full", sigma2=1.0,
                                      algorithm="bfgs", random_state=0),
                      xs, ys, xt, yt, "reference")
    fast23 = next(r for r in rows if r["config"] == "2/3" and r["algorithm"] == "bfgs")
    one23 = fit_row(FLDCRF(n_layers=2, n_states=3, partition="full", sigma2=1.0,
                           algorithm="bfgs", random_state=0, n_threads=1),
                    xs, ys, xt, yt, "fast")
    rel_threads = abs(fast23["objective"] - one23["objective"]) / abs(one23["objective"])
    ratio_threads = fast23["wall"] / one23["wall"]
    rel_obj = abs(fast23["objective"] - ref_row["objective"]) / abs(ref_row["objective"])
    overhead = fit_overhead(models[(1, 1)], xs, ys)
    lc_row = rows[0]

    # ------------------------------------------------------ one evaluation
    rng = np.random.default_rng(0)
    eval_rows = []
    for L, N in CONFIGS:
        m = models[(L, N)]
        fast, fast_cpu = time_log_prob(m, xs, ys, 21, rng, exe=fast_exe, with_cpu=True)
        ref, ref_cpu = time_log_prob(m, xs, ys, 11, rng, exe=ref_exe, with_cpu=True)
        zs = [(x - m.mean_) / m.scale_ for x in xs]
        yi = [np.searchsorted(m.classes_, y) for y in ys]
        lz, lz_cpu = cpu_time(lambda m=m, zs=zs: inference.batch_log_partition(
            m.params_, m.layout_, zs, "full"), 5)
        ll, ll_cpu = cpu_time(lambda m=m, zs=zs, yi=yi: inference.total_log_likelihood(
            m.params_, m.layout_, zs, yi, "full"), 3)
        eval_rows.append({"config": f"{L}/{N}", "fast": fast, "fast_cpu": fast_cpu,
                          "ref": ref, "ref_cpu": ref_cpu, "logz": lz, "logz_cpu": lz_cpu,
                          "numpy_ll": ll, "numpy_ll_cpu": ll_cpu})
        print(f"{L}/{N}: log density + gradient: fast {fast_cpu * 1e3:.1f} ms CPU, reference "
              f"{ref_cpu * 1e3:.1f} ms CPU; numpy batched log Z {lz_cpu * 1e3:.1f} ms CPU, "
              f"numpy log-space log-likelihood {ll_cpu * 1e3:.1f} ms CPU", flush=True)
    e23 = eval_rows[-1]

    # ------------------------------------------------------- numpy inference
    m23 = models[(2, 3)]
    z23 = [(x - m23.mean_) / m23.scale_ for x in xs]
    p, lay = m23.params_, m23.layout_
    fs, fs_cpu = cpu_time(lambda: (inference.batch_proba(p, lay, z23, "full", "filter"),
                                   inference.batch_proba(p, lay, z23, "full", "smooth")), 3)
    old, old_cpu = cpu_time(lambda: ([inference.filter_proba(p, lay, z, "full") for z in z23],
                                     [inference.smooth_proba(p, lay, z, "full") for z in z23]),
                            1)
    print(f"2/3 filter + smooth of {sum(map(len, z23))} frames: batched {fs_cpu * 1e3:.1f} ms "
          f"CPU, per-sequence log space {old_cpu * 1e3:.1f} ms CPU, log Z pass "
          f"{e23['logz_cpu'] * 1e3:.1f} ms CPU", flush=True)

    # ------------------------------------------------------------ CRFsuite
    # both fits take well under a second, so one pair is at the mercy of the moment's
    # load: the goal's ratio is the median of LCCRF_PAIRS alternating pairs, on the
    # report's data and on a second synthetic set of the same size
    c2 = 1.0 / (2 * 1.0)
    lccrf = {"report": lccrf_versus_crfsuite(xs, ys, xt, yt, c2)}
    xs2, ys2 = synthetic(n_train, T, D, seed=2)
    xt2, yt2 = synthetic(n_test, T, D, seed=3)
    lccrf["second"] = lccrf_versus_crfsuite(xs2, ys2, xt2, yt2, c2)
    cmp = lccrf["report"]

    # ----------------------------------------------------------- streaming
    lat, lat_exact = streaming(m23, xt)
    print(f"streaming 2/3: mean {lat.mean():.1f} us, p99 {np.percentile(lat, 99):.1f} us per "
          f"frame; log-space update mean {lat_exact.mean():.1f} us, p99 "
          f"{np.percentile(lat_exact, 99):.1f} us", flush=True)
    total = time.perf_counter() - t_start

    # -------------------------------------------------------------- report
    cmd = "  .venv/bin/python benchmarks/bench_fldcrf.py" + (" --quick" if args.quick else "")
    ratio_grad = e23["fast_cpu"] / e23["logz_cpu"]
    ratio_fs = fs_cpu / e23["logz_cpu"]
    p99 = float(np.percentile(lat, 99))
    goals = [
        ("Stan log density + gradient, 2/3, 15k frames (CPU)",
         f"reference program {e23['ref_cpu'] * 1e3:.0f} ms",
         f"{e23['fast_cpu'] * 1e3:.1f} ms = {ratio_grad:.2f} x the numpy log Z pass "
         f"({e23['logz_cpu'] * 1e3:.1f} ms)", "<= 2x the log Z pass", ratio_grad <= 2.0),
        ("2/3 BFGS fit on the benchmark (wall)",
         f"reference program {ref_row['wall']:.1f} s, objective {ref_row['objective']:.6f}",
         f"{fast23['wall']:.1f} s, objective {fast23['objective']:.6f} (relative difference "
         f"{rel_obj:.1e})", "< 20 s, objective within 1e-6",
         fast23["wall"] < 20 and rel_obj <= 1e-6),
        (f"LCCRF 1/1 fit vs CRFsuite, same data (wall, median of {LCCRF_PAIRS} pairs; "
         "issue 15)", f"CRFsuite {cmp['cs_wall']:.2f} s",
         f"{cmp['wall']:.2f} s = {cmp['ratio']:.2f} x", "<= 2x", cmp["ratio"] <= 2.0),
    ]
    for key, name in (("report", "this report's data"), ("second", "a second synthetic set")):
        r = lccrf[key]
        goals.append((
            f"LCCRF 1/1 fit vs CRFsuite, {name} (wall, median of {LCCRF_PAIRS} pairs; "
            "issue 33)",
            f"CRFsuite {r['cs_wall']:.3f} s, objective {r['cs_objective']:.6f}, held-out "
            f"accuracy {r['cs_acc']:.3f}",
            f"{r['wall']:.3f} s = {r['ratio']:.2f} x (pairs {min(r['ratios']):.2f} .. "
            f"{max(r['ratios']):.2f} x), objective {r['objective']:.6f} (relative "
            f"difference {r['rel_obj']:.1e}), accuracy {r['acc']:.3f}",
            "<= 1.0x, objectives within 1e-4, same accuracy",
            r["ratio"] <= 1.0 and r["rel_obj"] <= 1e-4 and r["acc"] == r["cs_acc"]))
    goals += [
        ("2/3 BFGS fit, 2 threads vs 1 (wall; issue 33)",
         f"1 thread {one23['wall']:.1f} s, objective {one23['objective']:.6f}",
         f"{fast23['threads']} threads {fast23['wall']:.1f} s = {ratio_threads:.2f} x, "
         f"objective {fast23['objective']:.6f} (relative difference {rel_threads:.1e})",
         "<= 0.6x, objective within 1e-6", ratio_threads <= 0.6 and rel_threads <= 1e-6),
        ("numpy filter + smooth, 15k frames, 2/3 (CPU)",
         f"per-sequence log space {old_cpu * 1e3:.0f} ms",
         f"{fs_cpu * 1e3:.1f} ms = {ratio_fs:.2f} x the log Z pass", "<= 3x the log Z pass",
         ratio_fs <= 3.0),
        ("streaming update, 2/3",
         f"log-space update: mean {lat_exact.mean():.0f} us, p99 "
         f"{np.percentile(lat_exact, 99):.0f} us",
         f"mean {lat.mean():.1f} us, p99 {p99:.1f} us", "<= 20 us mean, <= 100 us p99",
         lat.mean() <= 20 and p99 <= 100),
    ]
    load_after = os.getloadavg()
    lines = [
        "# FLDCRF performance",
        "",
        "Generated by `benchmarks/bench_fldcrf.py`; every figure below comes from one run of",
        "",
        cmd,
        "",
        f"({total / 60:.1f} min). Machine: {machine()}.",
        f"Load average (1, 5, 15 min) at the start: {load_before[0]:.1f}, {load_before[1]:.1f}, "
        f"{load_before[2]:.1f}; at the end: {load_after[0]:.1f}. Timed figures are only "
        "comparable to the goals when the run had the machine to itself (load near 1 from "
        "the run itself); CPU times are less sensitive to load than wall times.",
        f"Run at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        "",
        f"Data: synthetic, {n_train} training and {n_test} held-out sequences of {T} frames "
        f"with {D} features (JAAD-sized), binary labels with hidden sub-phases (see "
        "`synthetic()` in the script). Inputs z-scored; partition \"full\", sigma2 = 1, Stan "
        "BFGS with its default tolerances, one start (random_state=0). The fast program is "
        "`stan/fldcrf.stan` (likelihood and analytic gradient in "
        "`stan/fldcrf_likelihood.hpp`), the reference `stan/fldcrf_reference.stan` (forward "
        "algorithm in Stan, reverse-mode autodiff).",
        "",
        "## Goals (issues 15 and 33), each beside its reference from the same run",
        "",
        "| measure | reference (same run) | now | goal | |",
        "|---|---|---|---|---|",
    ]
    for name, ref_txt, now_txt, goal, ok in goals:
        lines.append(f"| {name} | {ref_txt} | {now_txt} | {goal} | {verdict(ok)} |")
    per_iter = fast23["cpu"] / max(1, fast23["iter"])
    grad_part = fast23["evals"] / max(1, fast23["iter"]) * e23["fast_cpu"]
    update_part = max(0.0, per_iter - grad_part)
    lines += [
        jaad_protocol_row(),
        "",
        "Where the time of the two training goals goes (from the figures below):",
        "",
        f"- 2/3 BFGS fit: of {fast23['cpu']:.1f} s of Stan CPU, the {fast23['evals']} "
        f"log density + gradient evaluations take about "
        f"{fast23['evals'] * e23['fast_cpu']:.1f} s and the rest of the iterations (mostly "
        f"BFGS's update of the {fast23['n_params']} x {fast23['n_params']} inverse Hessian) "
        "about "
        f"{update_part * fast23['iter']:.1f} s ({update_part * 1e3:.1f} ms per iteration; "
        "O(n^2) in the project's front end, O(n^3) with a real CmdStan); the rest of the "
        "wall time is the process, the data file and the machine's load. L-BFGS "
        "(`algorithm=\"lbfgs\"`) "
        f"reaches {rows[4]['objective']:.6f} in {rows[4]['wall']:.1f} s.",
        f"- LCCRF vs CRFsuite: the 1/1 fit spends {lc_row['cpu']:.2f} s of Stan CPU "
        f"({lc_row['threads']} threads) inside {lc_row['optimizer']:.2f} s of the Stan "
        f"process (start, reading a {sum(map(len, xs)) * D} number data file, writing the "
        f"CSV) and {overhead['prep'] + overhead['json']:.2f} s preparing and writing the "
        "data; CRFsuite trains in-process on data in memory, on one core. Per step: "
        f"{lc_row['cpu'] / max(1, lc_row['evals']) * 1e3:.1f} ms of Stan CPU per log density "
        f"+ gradient evaluation ({lc_row['evals']} of them) against "
        f"{cmp['cs_cpu'] / max(1, cmp['cs_iters']) * 1e3:.1f} ms per CRFsuite iteration "
        f"({cmp['cs_iters']}). The state potentials W x_t + b and their gradient are "
        "computed inside the C++ likelihood (one Eigen product per layer and block of "
        "sequences, in the same pass as forward-backward) and the blocks are shared by the "
        "threads.",
        jaad_protocol_reason(),
        "",
        "## Training (Stan BFGS through cmdstanpy)",
        "",
        "| L/N | algorithm | program | threads | parameters | fit wall time (s) | Stan CPU "
        "time (s) | iterations | gradient evaluations | converged | objective | held-out "
        "accuracy filter / smooth / Viterbi |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in [*rows, one23, ref_row]:
        lines.append(f"| {r['config']} | {r['algorithm']} | {r['program']} | {r['threads']} | "
                     f"{r['n_params']} | "
                     f"{r['wall']:.1f} | {r['cpu']:.1f} | {r['iter']} | {r['evals']} | "
                     f"{'yes' if r['converged'] else 'no'} | {r['objective']:.6f} | "
                     f"{r['acc_filter']:.3f} / {r['acc_smooth']:.3f} / "
                     f"{r['acc_viterbi']:.3f} |")
    lines += [
        "",
        "Termination messages: " + "; ".join(
            f"{r['config']} {r['algorithm']} ({r['program']}): {r['reason']}"
            for r in [*rows, ref_row]) + ".",
        "",
        f"A BFGS iteration of 2/3 (fast program) cost {per_iter * 1e3:.0f} ms of Stan CPU: "
        f"{fast23['evals'] / max(1, fast23['iter']):.2f} log density + gradient evaluations "
        f"({grad_part * 1e3:.0f} ms) and about {max(0.0, per_iter - grad_part) * 1e3:.0f} ms "
        f"in the rest of the iteration, mostly BFGS's update of the {fast23['n_params']} x "
        f"{fast23['n_params']} inverse Hessian: O(n^2) in this project's front end "
        "(stan/frontend/cmdstan_frontend.cpp, the rank-one expansion of Stan's "
        "`_Hk = Hupd * _Hk * Hupd.transpose()`, which a real CmdStan build runs as two "
        "O(n^3) products).",
        "",
        "## Where a 1/1 fit's wall time goes",
        "",
        f"1/1 fit: {lc_row['wall']:.2f} s wall, of which the Stan process (cmdstanpy's "
        f"optimize call: start-up, reading the data, {lc_row['iter']} iterations, writing "
        f"the CSV) {lc_row['optimizer']:.2f} s and {lc_row['cpu']:.2f} s CPU; the data dict "
        f"{overhead['prep']:.2f} s; the data file {overhead['json']:.2f} s with the "
        f"project's writer (`stan_io.write_stan_data`: orjson when installed, exact "
        f"shortest round-trip floats; written once per fit for all restarts; the front end "
        f"reads it from memory) where cmdstanpy's own writer (stanio) takes "
        f"{overhead['stanio_json']:.2f} s for the same dict.",
        "",
        "## Cost of one objective evaluation",
        "",
        "Stan: the executable's `log_prob` method (log density and gradient) over 21 (fast) or",
        "11 (reference) random parameter sets minus the same over 1 set, per set (best of 2",
        "runs each). numpy: `inference.batch_log_partition` (the batched scaled log Z forward",
        "pass, value only; best of 5) and `inference.total_log_likelihood` (the log-space",
        "numerator and Z per sequence length, value only; best of 3), at the fitted",
        "parameters.",
        "",
        "| L/N | fast program: wall (ms) | CPU (ms) | reference program: wall (ms) | CPU (ms) | "
        "numpy log Z pass: CPU (ms) | numpy log-space log-likelihood: CPU (ms) | fast / log Z |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in eval_rows:
        lines.append(f"| {r['config']} | {r['fast'] * 1e3:.1f} | {r['fast_cpu'] * 1e3:.1f} | "
                     f"{r['ref'] * 1e3:.1f} | {r['ref_cpu'] * 1e3:.1f} | "
                     f"{r['logz_cpu'] * 1e3:.1f} | {r['numpy_ll_cpu'] * 1e3:.1f} | "
                     f"{r['fast_cpu'] / r['logz_cpu']:.2f} |")
    lines += [
        "",
        "## LCCRF (1/1): this project versus CRFsuite",
        "",
        f"Same standardised data; L2 only with the same penalty (CRFsuite c2 = {c2} = "
        "1 / (2 sigma2), c1 = 0), a bias attribute, all states and transitions, and "
        f"feature.minfreq = {CRFSUITE_MINFREQ:g} so that CRFsuite keeps every state feature "
        "(its default, 0, drops each feature whose summed attribute value is below 0: on "
        "z-scored inputs about half of them). Both fit the same model "
        f"({cmp['n_params']} parameters; CRFsuite kept {cmp['cs_features']} features). "
        "CRFsuite's L-BFGS against Stan's BFGS "
        f"on {cmp['threads']} threads; times are the medians of {LCCRF_PAIRS} alternating "
        "pairs. Objective: this project's (log-likelihood minus the prior penalty, "
        "`FLDCRF.objective`) at each trainer's weights; CRFsuite's own final loss is its "
        "negative. Accuracy: held-out, Viterbi labels for both.",
        "",
        "| data | trainer | wall time (s) | iterations | objective | held-out accuracy "
        "(Viterbi) |",
        "|---|---|---|---|---|---|",
    ]
    for key, name in (("report", "this report's"), ("second", "second synthetic set")):
        r = lccrf[key]
        lines += [
            f"| {name} | pystanfldcrf FLDCRF 1/1 (Stan BFGS) | {r['wall']:.3f} | {r['iter']} | "
            f"{r['objective']:.6f} | {r['acc']:.3f} |",
            f"| {name} | CRFsuite (python-crfsuite, L-BFGS) | {r['cs_wall']:.3f} | "
            f"{r['cs_iters']} | {r['cs_objective']:.6f} (loss {r['cs_loss']:.6f}) | "
            f"{r['cs_acc']:.3f} |",
            f"| {name} | CRFsuite, default feature.minfreq = 0 | | | "
            f"{r['default_objective']:.6f} ({r['default_features']} features) | "
            f"{r['default_acc']:.3f} |",
        ]
    lines += [
        "",
        "The 1/1 wall time includes the Stan process start and the data file (see above);",
        "CRFsuite runs inside this process on data already in memory.",
        "",
        "## numpy inference (2/3, the training frames)",
        "",
        f"Filter + smooth of {sum(map(len, z23))} frames: batched over sequences "
        f"(`inference.batch_proba`, scaled probability space, dense joint transitions) "
        f"{fs_cpu * 1e3:.1f} ms CPU (best of 3); the per-sequence log-space functions "
        f"(`filter_proba`, `smooth_proba`, the previous implementation) {old_cpu * 1e3:.0f} ms "
        f"CPU; the log Z pass {e23['logz_cpu'] * 1e3:.1f} ms CPU.",
        "",
        "## Streaming filter (2/3)",
        "",
        f"`FLDCRF.online_filter().update(x_t)` over the {n_test} held-out sequences "
        f"({lat.size} frames): mean {lat.mean():.1f} us, median {np.median(lat):.1f} us, "
        f"99th percentile {p99:.1f} us per frame. The same update in log space (factored "
        f"log-sum-exp, the previous implementation's algorithm, now only the exact path for "
        f"underflowing sums): mean {lat_exact.mean():.0f} us, 99th percentile "
        f"{np.percentile(lat_exact, 99):.0f} us.",
        "",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".performance.", dir=out.parent)
    with os.fdopen(fd, "w") as fh:
        fh.write("\n".join(lines))
    os.replace(tmp, out)
    print(f"wrote {out} ({total / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
