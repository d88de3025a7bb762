"""Bayesian FLDCRF: NUTS through cmdstanpy, arviz diagnostics, posterior predictions.

The Stan programs' Gaussian prior, theta ~ normal(0, sigma2[group]) independently, is a
proper prior (the programs add its kernel; the dropped constant does not depend on
theta), so the same programs that give the penalised MAP with ``optimize`` give a
posterior with ``sample``. :func:`fit_posterior` runs the chains on an estimator's data,
keeps the draws (``Posterior``), stores ``arviz.InferenceData`` as ``idata_`` and
reports R-hat, ESS and divergences (warning with :class:`SamplingWarning` when they are
poor). The estimators call it from ``fit(X, y, method="sample", **options)``
(:class:`pystanfldcrf.estimator.FLDCRFEstimator`) and read their predictions from
``posterior_``; this module needs nothing of theirs beyond public settings
(``random_state``, ``init_scale``) and the fitted ``layout_``.

Label switching. The hidden states of one label are exchangeable: permuting them (the
rows of W_l, b_l, both axes of A_l within the block and the matching axis of every
B_lm) leaves the likelihood and the prior unchanged, so the posterior has
prod_l (N_l!)^K_l symmetric modes. No ordering constraint is imposed (it would have to
order whole state blocks and breaks the symmetric random starts that training needs).
Instead every reported quantity is label-level and therefore invariant: predicted label
probabilities (posterior means and credible intervals, computed by running the numpy
inference at every kept draw and averaging over draws), the log density ``lp__`` and the
log-likelihood. Parameter-level R-hat is still reported, but a chain-to-chain
disagreement there can be a different permutation mode, not a sampling failure; the
warnings say so, and ``diagnostics_["lp_rhat"]`` together with the per-chain label
probabilities (:meth:`Posterior.chain_proba`) is the invariant check.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pystanfldcrf.structure import PARAM_GROUPS

__all__ = ["SamplingWarning", "Posterior", "fit_posterior", "diagnostics"]

log = logging.getLogger(__name__)

RHAT_LIMIT = 1.01
ESS_PER_CHAIN = 50      # warn below this bulk/tail ESS per chain


class SamplingWarning(UserWarning):
    """NUTS diagnostics (divergences, R-hat, ESS) are outside the usual limits."""


@dataclass
class Posterior:
    """Kept posterior draws of the FLDCRF parameters.

    ``draws[i]`` is a ``params_``-style dict, ``chain[i]`` its chain, ``lp[i]`` its log
    density (``lp__``). ``max_draws`` draws (evenly thinned over each chain) are used for
    predictions.
    """

    draws: list[dict[str, Any]]
    chain: np.ndarray
    lp: np.ndarray
    max_draws: int = 200
    _kept: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._kept = self._thin(np.arange(len(self.draws)), self.max_draws)

    def _thin(self, idx: np.ndarray, n: int) -> np.ndarray:
        if len(idx) <= n:
            return idx
        out = []
        chains = np.unique(self.chain[idx])
        per = max(1, n // len(chains))
        for c in chains:
            ci = idx[self.chain[idx] == c]
            out.append(ci[np.linspace(0, len(ci) - 1, per).round().astype(int)])
        return np.concatenate(out)

    @property
    def best(self) -> dict[str, Any]:
        """The kept draw of highest log density (used for Viterbi decoding)."""
        return self.draws[int(np.argmax(self.lp))]

    def _evaluate(self, fn: Callable[[dict[str, Any], np.ndarray], Any], xs: Sequence[Any],
                  idx: np.ndarray) -> tuple[list[list[np.ndarray]], bool]:
        """fn at every draw in idx for every sequence: [seq][part] (n_draws, T, K), and
        whether fn returns a list (one array per layer) rather than one array."""
        out: list[list[list[np.ndarray]]] = [[] for _ in xs]
        is_list = False
        for d in idx:
            for i, x in enumerate(xs):
                res = fn(self.draws[d], x)
                is_list = isinstance(res, list)
                out[i].append(list(res) if is_list else [res])
        return [[np.stack([r[p] for r in per_draw]) for p in range(len(per_draw[0]))]
                for per_draw in out], is_list

    def proba(self, fn: Callable[[dict[str, Any], np.ndarray], Any], xs: Sequence[Any],
              interval: float | None = None) -> tuple[list[Any], Any, Any]:
        """Posterior mean of fn over the kept draws, per sequence; with ``interval`` also
        the equal-tailed credible bounds. fn returns an array or a list of arrays (one
        per layer); the result per sequence has the same form."""
        if interval is not None and not 0 < float(interval) < 1:
            raise ValueError(f"interval must be in (0, 1), got {interval}")
        vals, is_list = self._evaluate(fn, xs, self._kept)

        def reduce(f: Callable[[np.ndarray], np.ndarray]) -> list[Any]:
            res = []
            for parts in vals:
                r = [f(v) for v in parts]
                res.append(r if is_list else r[0])
            return res

        mean = reduce(lambda v: v.mean(axis=0))
        if interval is None:
            return mean, None, None
        a = (1.0 - float(interval)) / 2.0
        lo = reduce(lambda v: np.quantile(v, a, axis=0))
        hi = reduce(lambda v: np.quantile(v, 1.0 - a, axis=0))
        return mean, lo, hi

    def chain_proba(self, fn: Callable[[dict[str, Any], np.ndarray], Any],
                    xs: Sequence[Any]) -> dict[int, list[Any]]:
        """Posterior mean of fn per chain (label-level, so comparable across chains even
        when the chains sit in different hidden-state permutation modes)."""
        out = {}
        for c in np.unique(self.chain):
            idx = self._thin(np.flatnonzero(self.chain == c), self.max_draws)
            vals, is_list = self._evaluate(fn, xs, idx)
            out[int(c)] = [[v.mean(axis=0) for v in parts] if is_list else parts[0].mean(axis=0)
                           for parts in vals]
        return out


# ---------------------------------------------------------------- diagnostics
def diagnostics(idata: Any) -> dict[str, Any]:
    """R-hat, bulk/tail ESS (over all parameters and for lp__), divergences."""
    import arviz as az

    summ = az.summary(idata, var_names=[g for g in PARAM_GROUPS
                                        if g in idata.posterior.data_vars],
                      kind="diagnostics")
    stats = idata.sample_stats
    lp = np.asarray(stats["lp"]) if "lp" in stats else None
    n_chains = int(idata.posterior.sizes["chain"])
    out = {
        "n_chains": n_chains,
        "n_draws": int(idata.posterior.sizes["draw"]),
        "rhat_max": float(np.nanmax(summ["r_hat"])),
        "ess_bulk_min": float(np.nanmin(summ["ess_bulk"])),
        "ess_tail_min": float(np.nanmin(summ["ess_tail"])),
        "divergences": int(np.asarray(stats["diverging"]).sum()),
        "lp_rhat": float(az.rhat(lp)) if lp is not None and n_chains > 1 else float("nan"),
        "lp_ess_bulk": float(az.ess(lp)) if lp is not None else float("nan"),
        "summary": summ,
    }
    if "tree_depth" in stats:
        out["max_tree_depth_seen"] = int(np.asarray(stats["tree_depth"]).max())
    return out


def _warn(diag: dict[str, Any]) -> list[str]:
    problems = []
    if diag["divergences"] > 0:
        problems.append(f"{diag['divergences']} divergent transitions (raise adapt_delta)")
    if diag["n_chains"] > 1 and not diag["lp_rhat"] <= RHAT_LIMIT:
        problems.append(f"R-hat of lp__ is {diag['lp_rhat']:.3f} > {RHAT_LIMIT}: the chains "
                        "disagree on an invariant quantity (not converged)")
    if diag["n_chains"] > 1 and not diag["rhat_max"] <= RHAT_LIMIT:
        problems.append(f"max parameter R-hat is {diag['rhat_max']:.3f} > {RHAT_LIMIT} (can "
                        "also be label switching between chains: compare label-level "
                        "predictions per chain)")
    if diag.get("treedepth_saturated", 0.0) > 0.1:
        problems.append(f"{100 * diag['treedepth_saturated']:.0f}% of iterations hit "
                        f"max_treedepth={diag['max_treedepth']} (slow exploration)")
    limit = ESS_PER_CHAIN * diag["n_chains"]
    if not diag["ess_bulk_min"] >= limit or not diag["ess_tail_min"] >= limit:
        problems.append(f"smallest ESS bulk/tail {diag['ess_bulk_min']:.0f}/"
                        f"{diag['ess_tail_min']:.0f} < {limit} ({ESS_PER_CHAIN} per chain)")
    for p in problems:
        warnings.warn(f"NUTS: {p}", SamplingWarning, stacklevel=4)
    return problems


# ---------------------------------------------------------------- sampling
def fit_posterior(est: Any, model: Any, data: dict[str, Any], chains: int = 4,
                  iter_warmup: int = 500, iter_sampling: int = 500, seed: int | None = None,
                  adapt_delta: float = 0.9, max_treedepth: int = 10, thin: int = 1,
                  max_draws: int = 200, parallel_chains: int | None = None,
                  metric: str = "diag_e") -> Any:
    """Run NUTS for an estimator whose ``layout_`` is set; store the posterior on it.

    Sets ``fit_`` (CmdStanMCMC), ``idata_`` (arviz.InferenceData), ``diagnostics_``,
    ``posterior_`` (:class:`Posterior`), ``params_`` (the highest-density draw, for
    Viterbi decoding and ``score``) and ``converged_`` (no diagnostic problem). Each chain
    starts from its own random parameters (``est.init_scale``); ``seed`` defaults to the
    estimator's ``random_state``. Geometry: the likelihood is exactly flat along several
    linear directions (a constant added to all of A_l, to all of b_l or to all of B_lm
    cancels between numerator and Z), which only the prior bounds, and hidden states
    within a label are weakly identified, so trees are deep (the limit ``max_treedepth``
    is often reached at small sizes). ``metric="dense_e"`` adapts a dense mass matrix,
    which helps with long warmups (it failed with 150 warmup draws in our runs).
    """
    import arviz as az

    for name, v, low in (("chains", chains, 1), ("iter_warmup", iter_warmup, 1),
                         ("iter_sampling", iter_sampling, 1), ("thin", thin, 1),
                         ("max_draws", max_draws, 1), ("max_treedepth", max_treedepth, 1)):
        if int(v) < low:
            raise ValueError(f"{name} must be >= {low}, got {v}")
    if metric not in ("diag_e", "dense_e", "unit_e"):
        raise ValueError(f"metric must be 'diag_e', 'dense_e' or 'unit_e', got {metric!r}")
    if not 0 < float(adapt_delta) < 1:
        raise ValueError(f"adapt_delta must be in (0, 1), got {adapt_delta}")
    layout = est.layout_
    seed = est.random_state if seed is None else seed
    rng = np.random.default_rng(seed)
    inits = [layout.pack(layout.random_params(rng, float(est.init_scale)))
             for _ in range(int(chains))]
    stan_seed = int(rng.integers(1, 2**31 - 1))
    parallel = parallel_chains or min(int(chains), 2)
    if getattr(est, "n_threads", None) is None and "n_threads" in data:
        # the chains run side by side: their threads share the cores
        data = {**data, "n_threads": max(1, int(data["n_threads"]) // int(parallel))}
    t0 = time.perf_counter()
    from pystanfldcrf.toolchain import quiet_cmdstanpy

    with quiet_cmdstanpy():
        fit = model.sample(data=data, chains=int(chains), iter_warmup=int(iter_warmup),
                           iter_sampling=int(iter_sampling), thin=int(thin), seed=stan_seed,
                           inits=inits, adapt_delta=float(adapt_delta),
                           max_treedepth=int(max_treedepth), show_progress=False,
                           metric=metric, parallel_chains=parallel)
    seconds = time.perf_counter() - t0
    idata = az.from_cmdstanpy(posterior=fit)
    diag = diagnostics(idata)
    diag["seconds"] = seconds
    diag["max_treedepth"] = int(max_treedepth)
    if "tree_depth" in idata.sample_stats:
        depth = np.asarray(idata.sample_stats["tree_depth"])
        diag["treedepth_saturated"] = float(np.mean(depth >= int(max_treedepth)))
    log.info("NUTS: %d chains x %d draws in %.1f s; max R-hat %.3f, lp R-hat %.3f, min ESS "
             "%.0f, %d divergences", diag["n_chains"], diag["n_draws"], seconds,
             diag["rhat_max"], diag["lp_rhat"], diag["ess_bulk_min"], diag["divergences"])
    problems = _warn(diag)
    est.fit_ = fit
    est.idata_ = idata
    est.diagnostics_ = diag
    est.posterior_ = _posterior(fit, layout, int(max_draws))
    est.params_ = est.posterior_.best
    est.converged_ = not problems
    est.termination_ = "; ".join(problems) if problems else "NUTS diagnostics within limits"
    est.objective_ = float(np.max(est.posterior_.lp))
    est.n_iter_ = int(iter_warmup) + int(iter_sampling)
    return est


def _posterior(fit: Any, layout: Any, max_draws: int) -> Posterior:
    """Draws in chain-major order as params dicts."""
    names = list(fit.column_names)
    arr = fit.draws(concat_chains=False)          # (draws, chains, columns)
    n_draw, n_chain = arr.shape[0], arr.shape[1]
    n = layout.n_params()
    cols = {}
    for g in PARAM_GROUPS:
        idx = [names.index(f"{g}[{i + 1}]") for i in range(n[g])]
        cols[g] = idx
    lp_col = names.index("lp__")
    draws, chain, lp = [], [], []
    for c in range(n_chain):
        for d in range(n_draw):
            row = arr[d, c]
            draws.append(layout.unpack({g: row[cols[g]] for g in PARAM_GROUPS}))
            chain.append(c)
            lp.append(row[lp_col])
    return Posterior(draws, np.asarray(chain), np.asarray(lp, dtype=float), max_draws)
