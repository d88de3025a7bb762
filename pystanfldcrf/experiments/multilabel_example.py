"""A generated two-label sequence problem and the worked example of reports/multilabel.md.

Two coupled tasks per frame, each with its own sensor:

- task 0 ("pedestrian"): walking (1) / standing (0), a slow two-state Markov chain; its
  sensor (column 0) is the label plus Gaussian noise;
- task 1 ("vehicle"): braking (1) / cruising (0). The vehicle mostly brakes while the
  pedestrian walks: at every frame y1 copies y0 with probability ``agree`` and otherwise
  keeps its previous value; its sensor (column 1) is much noisier.

Each task's label is predicted from its own sensor (``layer_inputs=[[0], [1]]``). Two
independent LDCRFs cannot use the other task's evidence; the coupled multi-label FLDCRF
can, through the influence potentials B_01. Regenerate the report with

    .venv/bin/python -m pystanfldcrf.experiments.multilabel_example --out reports/multilabel.md
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf import atomic

__all__ = ["make_two_task_sequences", "run_example", "main"]


def make_two_task_sequences(n_seq: int, T: int, seed: int, agree: float = 0.9,
                            stay: float = 0.92, noise: tuple[float, float] = (0.8, 2.5)
                            ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """X: list of (T, 2) sensor arrays; Y: list of (T, 2) labels (task 0, task 1)."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for _ in range(n_seq):
        y = np.zeros((T, 2), dtype=int)
        y[0, 0] = rng.integers(2)
        y[0, 1] = y[0, 0] if rng.random() < agree else 1 - y[0, 0]
        for t in range(1, T):
            y[t, 0] = y[t - 1, 0] if rng.random() < stay else 1 - y[t - 1, 0]
            y[t, 1] = y[t, 0] if rng.random() < agree else y[t - 1, 1]
        x = np.stack([y[:, 0] + noise[0] * rng.normal(size=T),
                      y[:, 1] + noise[1] * rng.normal(size=T)], axis=1)
        xs.append(x)
        ys.append(y)
    return xs, ys


def accuracy(pred: list[np.ndarray], ys: list[np.ndarray]) -> np.ndarray:
    """Per-task frame accuracy: (L,)."""
    p, y = np.concatenate(pred), np.concatenate(ys)
    return (p == y).mean(axis=0)


def fit_independent(xs: list[np.ndarray], ys: list[np.ndarray], n_states: int,
                    seed: int) -> list[Any]:
    """One LDCRF (FLDCRF with one layer) per task, each on its own sensor column."""
    from pystanfldcrf import FLDCRF

    models = []
    for task in range(ys[0].shape[1]):
        m = FLDCRF(n_layers=1, n_states=n_states, layer_inputs=[[task]], random_state=seed)
        models.append(m.fit(xs, [y[:, task] for y in ys]))
    return models


def predict_independent(models: list[Any], xs: list[np.ndarray], mode: str
                        ) -> list[np.ndarray]:
    per_task = [m.predict(xs, mode=mode) for m in models]
    return [np.stack([p[i] for p in per_task], axis=1) for i in range(len(xs))]


def run_example(n_train: int = 40, n_test: int = 40, T: int = 60, n_states: int = 2,
                seed: int = 0, sample: bool = True, n_train_bayes: int = 8, chains: int = 2,
                warmup: int = 200, draws: int = 200, max_treedepth: int = 7
                ) -> dict[str, Any]:
    """Fit coupled vs independent models (and optionally NUTS); return every figure."""
    from pystanfldcrf.multilabel import MultiLabelFLDCRF, smooth_proba

    xs, ys = make_two_task_sequences(n_train, T, seed)
    xt, yt = make_two_task_sequences(n_test, T, seed + 1000)
    res: dict[str, Any] = {"n_train": n_train, "n_test": n_test, "T": T,
                           "n_states": n_states, "seed": seed}
    t0 = time.perf_counter()
    coupled = MultiLabelFLDCRF(n_layers=2, n_states=n_states, layer_inputs=[[0], [1]],
                               random_state=seed).fit(xs, ys)
    res["coupled_seconds"] = time.perf_counter() - t0
    res["coupled_converged"] = coupled.converged_
    t0 = time.perf_counter()
    indep = fit_independent(xs, ys, n_states, seed)
    res["independent_seconds"] = time.perf_counter() - t0
    for mode in ("filter", "smooth"):
        res[f"coupled_{mode}"] = accuracy(coupled.predict(xt, mode=mode), yt)
        res[f"independent_{mode}"] = accuracy(predict_independent(indep, xt, mode), yt)
    res["coupled_decode"] = accuracy(coupled.decode(xt), yt)
    res["coupled_score"] = coupled.score(xt, yt) / sum(len(x) for x in xt)
    res["independent_score"] = sum(
        m.score(xt, [y[:, task] for y in yt]) for task, m in enumerate(indep)
    ) / sum(len(x) for x in xt)
    B = coupled.params_["influence"][(0, 1)]
    res["influence"] = B
    if sample:
        # NUTS on the first n_train_bayes training sequences; the MAP reference is refit
        # on the same subset
        xb, yb = xs[:n_train_bayes], ys[:n_train_bayes]
        res.update(n_train_bayes=n_train_bayes, max_treedepth=max_treedepth, warmup=warmup)
        coupled = MultiLabelFLDCRF(n_layers=2, n_states=n_states, layer_inputs=[[0], [1]],
                                   random_state=seed).fit(xb, yb)
        res["map_small_smooth"] = accuracy(coupled.predict(xt, mode="smooth"), yt)
        bayes = MultiLabelFLDCRF(n_layers=2, n_states=n_states, layer_inputs=[[0], [1]],
                                 random_state=seed)
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            bayes.fit(xb, yb, method="sample", chains=chains, iter_warmup=warmup,
                      iter_sampling=draws, max_treedepth=max_treedepth)
        res["nuts_seconds"] = time.perf_counter() - t0
        res["nuts_warnings"] = [str(w.message) for w in caught]
        diag = bayes.diagnostics_
        res["nuts"] = {k: v for k, v in diag.items() if k != "summary"}
        mean, lo, hi = bayes.predict_proba(xt, mode="smooth", interval=0.9)
        map_p = coupled.predict_proba(xt, mode="smooth")
        diffs = [np.abs(mean[i][li] - map_p[i][li]).max() for i in range(len(xt))
                 for li in range(2)]
        res["nuts_vs_map_max_abs"] = float(np.max(diffs))
        res["nuts_vs_map_mean_abs"] = float(np.mean(
            [np.abs(mean[i][li] - map_p[i][li]).mean() for i in range(len(xt))
             for li in range(2)]))
        res["nuts_interval_width"] = [float(np.mean([(hi[i][li] - lo[i][li])[:, 1].mean()
                                                     for i in range(len(xt))]))
                                      for li in range(2)]
        res["nuts_smooth"] = accuracy(bayes.predict(xt, mode="smooth"), yt)
        per_chain = bayes.posterior_.chain_proba(
            lambda p, x: smooth_proba(p, bayes.layout_, x),
            [(x - bayes.mean_) / bayes.scale_ for x in xt])
        chains_ids = sorted(per_chain)
        res["nuts_chain_max_abs"] = float(max(
            np.abs(per_chain[chains_ids[0]][i][li] - per_chain[c][i][li]).max()
            for c in chains_ids[1:] for i in range(len(xt)) for li in range(2)))
    return res


def _fmt(a: np.ndarray) -> str:
    return " / ".join(f"{v:.3f}" for v in np.asarray(a))


def _render(res: dict[str, Any], command: str) -> str:
    lines = [
        "# Multi-label FLDCRF and Bayesian FLDCRF: worked example",
        "",
        f"Generated by `{command}` (machine: {platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}).",
        "",
        "## Problem",
        "",
        "A generated two-task sequence problem (`pystanfldcrf.experiments.multilabel_example."
        "make_two_task_sequences`): task 0 'pedestrian walking/standing' is a slow Markov "
        "chain seen through a sensor with noise sd 0.8; task 1 'vehicle braking/cruising' "
        "copies task 0 with probability 0.9 per frame (else keeps its previous value) and "
        "is seen through a sensor with noise sd 2.5. Each task has its own sensor column "
        "(`layer_inputs=[[0], [1]]`). "
        f"{res['n_train']} training and {res['n_test']} held-out sequences of {res['T']} "
        f"frames, {res['n_states']} hidden states per label, sigma2 = 1, seed {res['seed']}.",
        "",
        "## Coupled multi-label FLDCRF vs two independent LDCRFs (MAP, BFGS)",
        "",
        "Held-out frame accuracy, task 0 / task 1:",
        "",
        "| model | filter | smooth | Viterbi | held-out log-lik / frame | fit time |",
        "|---|---|---|---|---|---|",
        f"| coupled FLDCRF 2 layers (influence B_01) | {_fmt(res['coupled_filter'])} | "
        f"{_fmt(res['coupled_smooth'])} | {_fmt(res['coupled_decode'])} | "
        f"{res['coupled_score']:.4f} | {res['coupled_seconds']:.1f} s |",
        f"| two independent LDCRFs (`FLDCRF(n_layers=1)`) | {_fmt(res['independent_filter'])}"
        f" | {_fmt(res['independent_smooth'])} | - | {res['independent_score']:.4f} | "
        f"{res['independent_seconds']:.1f} s |",
        "",
        "The log-likelihood column is the joint log P(y0, y1 | x) per frame for the "
        "coupled model and log P(y0 | x0) + log P(y1 | x1) for the independent pair. "
        f"Coupled optimizer converged: {res['coupled_converged']}. Fitted influence "
        "B_01 (rows: task-0 states, columns: task-1 states, label-major):",
        "",
        "```",
        np.array2string(np.asarray(res["influence"]), precision=2),
        "```",
        "",
    ]
    if "nuts" in res:
        n = res["nuts"]
        lines += [
            "## Bayesian fit (NUTS) of the coupled model",
            "",
            f"`fit(X, Y, method='sample', chains={n['n_chains']}, iter_warmup="
            f"{res['warmup']}, iter_sampling={n['n_draws']}, max_treedepth="
            f"{res['max_treedepth']})` on the first {res['n_train_bayes']} training "
            f"sequences ({res['nuts_seconds']:.1f} s wall); the MAP fit it is compared with "
            f"is refit on the same {res['n_train_bayes']} sequences (its held-out smoothed "
            f"accuracy: {_fmt(res['map_small_smooth'])}). Held-out sequences as above.",
            "",
            "| diagnostic | value |",
            "|---|---|",
            f"| divergences | {n['divergences']} |",
            f"| max R-hat over parameters | {n['rhat_max']:.3f} |",
            f"| R-hat of lp__ (invariant to label switching) | {n['lp_rhat']:.3f} |",
            f"| min ESS bulk / tail over parameters | {n['ess_bulk_min']:.0f} / "
            f"{n['ess_tail_min']:.0f} |",
            f"| ESS bulk of lp__ | {n['lp_ess_bulk']:.0f} |",
            f"| iterations at max_treedepth={n['max_treedepth']} | "
            f"{100 * n.get('treedepth_saturated', float('nan')):.0f}% |",
            f"| held-out smoothed accuracy (posterior mean), task 0 / 1 | "
            f"{_fmt(res['nuts_smooth'])} |",
            f"| max / mean abs difference, posterior-mean vs MAP smoothed probabilities | "
            f"{res['nuts_vs_map_max_abs']:.3f} / {res['nuts_vs_map_mean_abs']:.4f} |",
            f"| mean width of the 90% credible interval of P(label 1), task 0 / 1 | "
            f"{_fmt(res['nuts_interval_width'])} |",
            f"| max abs difference of per-chain posterior-mean probabilities | "
            f"{res['nuts_chain_max_abs']:.3f} |",
            "",
            "Warnings raised: " + ("; ".join(res["nuts_warnings"]) or "none") + ".",
            "",
            "Geometry: the likelihood is exactly flat along several linear directions (a "
            "constant added to all of A_l, all of b_l or all of B_lm cancels between the "
            "numerator and Z), bounded only by the prior, and hidden states within a label "
            "are weakly identified with this little data; NUTS needs long trajectories "
            "(the tree-depth row) and parameter-level ESS stays low at these run lengths, "
            "while the label-level quantities agree across chains.",
            "",
            "Label switching: the hidden states within a label are exchangeable, so the "
            "posterior has symmetric modes and chains may settle in different "
            "permutations; parameter-level R-hat can then be large without a sampling "
            "problem. Every reported prediction is label-level (posterior means of label "
            "probabilities over draws), which is invariant; lp__ R-hat and the per-chain "
            "probability comparison above are the invariant convergence checks.",
            "",
        ]
    return "\n".join(lines)


def _write_atomic(path: Path, text: str) -> None:
    atomic.write_text(path, text, make_parents=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Regenerate reports/multilabel.md",
                                 epilog="example: python -m "
                                        "pystanfldcrf.experiments.multilabel_example "
                                        "--out reports/multilabel.md")
    ap.add_argument("--out", default="reports/multilabel.md")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-sample", action="store_true", help="skip the NUTS part")
    args = ap.parse_args(argv)
    res = run_example(seed=args.seed, sample=not args.no_sample)
    cmd = ".venv/bin/python -m pystanfldcrf.experiments.multilabel_example --out " + args.out
    if args.seed:
        cmd += f" --seed {args.seed}"
    if args.no_sample:
        cmd += " --no-sample"
    _write_atomic(Path(args.out), _render(res, cmd))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
