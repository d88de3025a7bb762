"""The simulated NTU experiment: scenes -> features -> the shared protocol -> records.

One code path for both entry points:

- :meth:`ExperimentConfig.full`: the paper's NTU protocol - 35 crossing + 35 stopping
  scenes, pred_ahead = 30, nested 5 x 4 CV through
  :func:`pystanfldcrf.evaluation.run_nested_cv` over the paper's FLDCRF grid (1/1 .. 1/6,
  2/1 .. 2/3) selected by mt, FLDCRF-(mtn), -(mtn+spa), -(mtn+spa+veh) and
  LSTM-(mtn+spa+veh) on the same features, and beyond the paper FLDCRF-(mtn+spa+vta)
  (approaching vehicles and their time to arrival instead of the paper's four numbers);
- :meth:`ExperimentConfig.demo`: the same scenes and labels, one fixed FLDCRF setting and
  5-fold CV (the protocol's single-setting mode), the three FLDCRF systems only, so that
  ``pystanfldcrf demo`` stays within a few minutes.

Each system's results and outer-test predictions are written to ``OUT/systems/`` as soon
as it finishes (:mod:`pystanfldcrf.evaluation.records`, fingerprinted by the protocol,
the feature construction, the family's grid and a hash of the feature data), so
``resume=True`` reuses finished systems and a long run can be made in pieces; the nested
protocol also keeps every single fit in the build cache (:mod:`.fitcache`, keyed by its
exact inputs, the features among them), so a system cut short resumes from its finished
fits.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from pystanfldcrf.evaluation import (
    CVData,
    FLDCRFFamily,
    get_family,
    run_nested_cv,
    system_entry,
    system_name,
)
from pystanfldcrf.evaluation.labels import training_labels
from pystanfldcrf.evaluation.metrics import ScoredSequences
from pystanfldcrf.evaluation.protocol import FitResult
from pystanfldcrf.evaluation.records import fingerprint, load_record, record_path, save_record
from pystanfldcrf.features import feature_columns
from pystanfldcrf.simulator import SimulationConfig
from pystanfldcrf.structure import PARAM_GROUPS

from .fitcache import CachedFamily
from .scenes import FeatureConstruction, SceneRecord

logger = logging.getLogger(__name__)

#: the paper's three FLDCRF systems (the demo's first three)
PAPER_FLDCRF_SYSTEMS: tuple[tuple[str, str], ...] = (
    ("fldcrf", "mtn"), ("fldcrf", "mtn+spa"), ("fldcrf", "mtn+spa+veh"))
#: beyond the paper, the one round of FLDCRF variants (pre-registered in
#: reports/simulated/studies/fldcrf_gap.md, chosen there by the inner-validation mt);
#: FLDCRF-mtn+spa+vta was chosen before (reports/simulated/studies/diagnostics.md)
ROUND_SYSTEMS: tuple[tuple[str, str], ...] = (
    ("fldcrf", "mtn+spa+vta"), ("fldcrf", "mtn+spa+vta+krb"),
    ("fldcrf", "mtn+spa+vta+krb+mrg"), ("fldcrf", "mtn+spa+vta+krb+mrg+int"),
    ("fldcrf-bal", "mtn+spa+vta+krb+mrg+int"), ("fldcrf-pl", "mtn+spa+vta+krb+mrg+int"))
#: the round's chosen design (by its rule) and, for the demo, its fixed setting: the
#: setting its inner folds selected most often in the full protocol
CHOSEN_SYSTEM: tuple[str, str] = ("fldcrf-bal", "mtn+spa+vta+krb+mrg+int")
CHOSEN_SETTING: dict = {"n_layers": 2, "n_states": 1}
#: the pedestrian-only counterpart of the kerb variants (no vehicle input: it splits their
#: gain over FLDCRF-mtn+spa into the kerb's and the vehicles'; reported, not a candidate)
KERB_ONLY_SYSTEM: tuple[str, str] = ("fldcrf", "mtn+spa+krb")
#: the NTU systems in report order: the paper's, the round's, the kerb-only counterpart,
#: the LSTM on the paper's and on the chosen inputs
NTU_SYSTEMS: tuple[tuple[str, str], ...] = (
    PAPER_FLDCRF_SYSTEMS + ROUND_SYSTEMS + (KERB_ONLY_SYSTEM,)
    + (("lstm", "mtn+spa+veh"), ("lstm", CHOSEN_SYSTEM[1])))
#: the demo's systems: the paper's three FLDCRFs and the chosen design, one fixed setting
DEMO_SYSTEMS: tuple[tuple[str, str], ...] = PAPER_FLDCRF_SYSTEMS + (CHOSEN_SYSTEM,)
#: prior variance of the FLDCRF transition weights on the simulated set (the other groups
#: keep ``sigma2``), chosen before the full run on the inner cross-validation by the
#: paper's selection metric (reports/simulated/studies/diagnostics.md):
#: with 1.0 the learned transitions are so sticky that the filter turns to not-crossing late
SIM_TRANSITION_SIGMA2 = 0.1
#: window groups of the NTU-style results
GROUPS: dict[str, tuple[str, ...]] = {"crossing": ("crossing",), "stopping": ("stopping",),
                                      "overall": ("crossing", "stopping")}
#: the paper's NTU selection window for mt: from 2 s before to 0.5 s after the event
NTU_MT_WINDOW: tuple[float, float] = (2.0, -0.5)
#: the demo's fixed FLDCRF setting: the chosen design's (every demo system uses it)
DEMO_SETTING: dict = CHOSEN_SETTING


@dataclass
class ExperimentConfig:
    """Sizes and protocol of a run (defaults: the paper's full NTU protocol)."""

    seed: int = 0
    n_crossing: int = 35
    n_stopping: int = 35
    systems: tuple[tuple[str, str], ...] = NTU_SYSTEMS
    #: model family -> fixed grid; a family not listed uses its own full grid
    settings: dict[str, list[dict]] = field(default_factory=dict)
    n_outer: int = 5
    n_inner: int = 4  # 0: single-setting mode (no inner loop, nothing selected)
    pred_ahead: int = 30
    sigma2: float = 1.0
    #: prior variance of the FLDCRF transition weights (None: ``sigma2`` like the others)
    transition_sigma2: float | None = SIM_TRANSITION_SIGMA2
    jobs: int = 1
    quick: bool = False
    mode: str = "full"
    #: how the scenes' observations become features (default: online;
    #: ``scenes.OFFLINE_CONSTRUCTION`` repeats the reports made before)
    features: FeatureConstruction = field(default_factory=FeatureConstruction)
    #: folder of the nested protocol's per-fit cache (default: the build cache's ``fits/``;
    #: where the fits are kept does not change them, so it is not fingerprinted)
    fit_cache: str | None = None
    #: keep the nested protocol's fits in ``fit_cache`` (False: fit everything afresh and
    #: store nothing, e.g. to time the fits)
    cache_fits: bool = True

    @classmethod
    def full(cls, seed: int = 0, jobs: int = 1) -> ExperimentConfig:
        return cls(seed=seed, jobs=jobs)

    @classmethod
    def demo(cls, seed: int = 0, jobs: int = 2) -> ExperimentConfig:
        return cls(seed=seed, jobs=jobs, systems=DEMO_SYSTEMS,
                   settings={m: [dict(DEMO_SETTING)] for m in ("fldcrf", *FLDCRF_VARIANTS)},
                   n_inner=0, mode="demo")

    @classmethod
    def quick_config(cls, seed: int = 0, jobs: int = 1, mode: str = "demo"
                     ) -> ExperimentConfig:
        """A reduced run through every stage (tests, CI): 6 + 6 scenes, 2 folds."""
        return cls(seed=seed, n_crossing=6, n_stopping=6, systems=DEMO_SYSTEMS,
                   settings={m: [{"n_layers": 1, "n_states": 1}]
                             for m in ("fldcrf", "fldcrf-bal")}
                   | {"fldcrf-pl": [{"n_layers": 2, "n_states": 1}]}, n_outer=2,
                   n_inner=0, jobs=jobs, quick=True, mode=mode)

    def grid(self, model: str) -> list[dict]:
        if model in self.settings:
            return [dict(s) for s in self.settings[model]]
        if model == "fldcrf-pl":
            return [dict(s) for s in PER_LAYER_GRID]
        return family_of(model, self).settings(self.quick)

    def protocol(self) -> dict:
        """What the numbers depend on (fingerprinted with each system's record; the feature
        construction's choices where they differ from the offline one, so records made
        with it keep their fingerprint and those of the online one are told apart)."""
        return {"n_outer": self.n_outer, "n_inner": self.n_inner, "seed": self.seed,
                "pred_ahead": self.pred_ahead, "sigma2": self.sigma2,
                "transition_sigma2": self.transition_sigma2, "quick": self.quick,
                "counts": [self.n_crossing, self.n_stopping], "selection": "mt",
                "mt_window": list(NTU_MT_WINDOW), **self.features.fingerprint_parts()}


def fldcrf_sigma2(cfg: ExperimentConfig) -> float | dict[str, float]:
    """The FLDCRF prior variances of the experiment: ``sigma2``, or a dict with the
    transition weights' own (the other groups default to 1.0 in the estimator)."""
    if cfg.transition_sigma2 is None:
        return cfg.sigma2
    out = {} if cfg.sigma2 == 1.0 else {g: cfg.sigma2 for g in PARAM_GROUPS}
    out["transition"] = cfg.transition_sigma2
    return out


#: beyond the paper, the FLDCRF variants of the simulated set's round
#: (reports/simulated/studies/fldcrf_gap.md): "fldcrf-pl", the interaction variant with
#: per-layer inputs (2 layers: layer 1 the pedestrian's columns, layer 2 the traffic's),
#: and "fldcrf-bal", FLDCRF's fits with the prior-corrected decision (P(class) over the
#: class's share of the training frames)
FLDCRF_VARIANTS = ("fldcrf-pl", "fldcrf-bal")
#: feature groups read by the pedestrian layer of "fldcrf-pl" (the rest: the traffic layer)
PEDESTRIAN_GROUPS = ("mtn", "spa", "krb")
#: the grid of "fldcrf-pl": the paper's two-layer settings
PER_LAYER_GRID: list[dict] = [{"n_layers": 2, "n_states": k} for k in (1, 2, 3)]


def pedestrian_traffic_split(feature_set: str, columns: list[str]) -> list[list[int]]:
    """Column indices of (pedestrian layer, traffic layer) for "fldcrf-pl"."""
    from pystanfldcrf.features.table import FEATURE_GROUPS

    ped = {c for g in feature_set.split("+") if g in PEDESTRIAN_GROUPS
           for c in FEATURE_GROUPS[g]}
    split = [[i for i, c in enumerate(columns) if c in ped],
             [i for i, c in enumerate(columns) if c not in ped]]
    if not all(split):
        raise ValueError(f"feature set {feature_set!r}: per-layer inputs need pedestrian "
                         f"({PEDESTRIAN_GROUPS}) and traffic columns")
    return split


class PerLayerFLDCRFFamily(FLDCRFFamily):
    """FLDCRF with per-layer inputs (``layer_inputs``) for two-layer settings."""

    name = "fldcrf-pl"

    def __init__(self, layer_inputs: list[list[int]], **kwargs) -> None:
        super().__init__(**kwargs)
        self.layer_inputs = [list(map(int, c)) for c in layer_inputs]

    def settings(self, quick: bool) -> list[dict]:
        return [dict(s) for s in PER_LAYER_GRID]

    def fit_predict(self, setting: dict, X_train, y_train, X_eval, seed: int) -> FitResult:
        if int(setting["n_layers"]) != len(self.layer_inputs):
            raise ValueError(f"fldcrf-pl: setting {setting} needs {len(self.layer_inputs)} "
                             "layers")
        self.estimator_kwargs = {**self.estimator_kwargs, "layer_inputs": self.layer_inputs}
        return super().fit_predict(setting, X_train, y_train, X_eval, seed)


class PriorCorrectedFamily:
    """``family``'s fits, each probability divided by its class's share of the training
    frames and renormalised (the decision of balanced class priors)."""

    def __init__(self, family) -> None:
        self.family = family
        self.name = "fldcrf-bal"

    def settings(self, quick: bool) -> list[dict]:
        return self.family.settings(quick)

    def prepare(self) -> None:
        fn = getattr(self.family, "prepare", None)
        if fn is not None:
            fn()

    def fit_predict(self, setting: dict, X_train, y_train, X_eval, seed: int) -> FitResult:
        r = self.family.fit_predict(setting, X_train, y_train, X_eval, seed)
        y = np.concatenate([np.asarray(v) for v in y_train])
        share = np.array([max(float(np.mean(y == c)), 1e-9) for c in r.classes])
        proba = {}
        for v, ps in r.proba.items():
            qs = [np.asarray(p, float) / share for p in ps]
            proba[v] = [q / q.sum(axis=1, keepdims=True) for q in qs]
        return FitResult(proba, r.train_seconds, r.infer_seconds_per_frame, r.classes,
                         r.info)


def family_of(model: str, cfg: ExperimentConfig, feature_set: str | None = None,
              columns: list[str] | None = None):
    """The model family of ``model`` with the experiment's options (``feature_set`` and
    ``columns`` for "fldcrf-pl"'s layer split)."""
    if model in ("fldcrf", "fldcrf-bal"):
        return get_family("fldcrf", sigma2=fldcrf_sigma2(cfg))
    if model == "fldcrf-pl":
        if feature_set is None or columns is None:
            raise ValueError("fldcrf-pl needs the feature set and its columns")
        return PerLayerFLDCRFFamily(pedestrian_traffic_split(feature_set, columns),
                                    sigma2=fldcrf_sigma2(cfg))
    return get_family(model)


def ntu_cv_data(records: list[SceneRecord], feature_set: str, pred_ahead: int = 30,
            fps: float = 15.0) -> tuple[CVData, list[str]]:
    """Sequences of one feature set for the protocol (each scene is its own group) and the
    feature columns."""
    cols = feature_columns(feature_set, records[0].table.columns)
    X, y = [], []
    for r in records:
        X.append(r.table[cols].to_numpy(dtype=float))
        y.append(training_labels(r.kind, r.n_frames, r.event_frame, pred_ahead))
    data = CVData(X, y, [r.kind for r in records], [r.event_frame for r in records],
                  [r.sid for r in records], [r.sid for r in records], fps=fps)
    return data, cols


def data_hash(data: CVData) -> str:
    """Hash of the features and labels (rounded to 1e-6), so changed features refit."""
    h = hashlib.sha256()
    for x, y in zip(data.X, data.y, strict=True):
        h.update(np.round(np.asarray(x, float), 6).tobytes())
        h.update(np.asarray(y, np.int64).tobytes())
    return h.hexdigest()[:16]


def compile_fldcrf() -> float:
    """Compile (or fetch from the cache) the FLDCRF Stan program before the fits run in
    worker processes, so fit times exclude it; returns the seconds it took."""
    from pystanfldcrf.toolchain import compile as compile_stan
    from pystanfldcrf.toolchain import stan_dir

    t0 = time.perf_counter()
    compile_stan(stan_dir() / "fldcrf.stan")
    return time.perf_counter() - t0


@dataclass
class SystemRun:
    """One system's results entry, outer-test predictions and run details."""

    name: str
    model: str
    feature_set: str
    entry: dict
    scored: ScoredSequences
    run: dict
    reused: bool = False


def run_system(records: list[SceneRecord], model: str, feature_set: str,
               cfg: ExperimentConfig, out: str | os.PathLike, *, resume: bool = False,
               command: str = "", progress: Callable[[int], Any] | None = None) -> SystemRun:
    """Run (or, with ``resume``, reuse) one system and save its record in OUT/systems/."""
    from pystanfldcrf import __version__

    name = system_name(model, feature_set)
    data, cols = ntu_cv_data(records, feature_set, cfg.pred_ahead)
    grid = cfg.grid(model)
    key = fingerprint(version=__version__, sequence_ids=data.ids,
                      protocol=dict(cfg.protocol(), grid=grid, data=data_hash(data)),
                      model=model, feature_set=feature_set, feature_columns=cols)
    if resume:
        cached = load_record(out, name, key)
        if cached is not None:
            entry, scored, run = cached
            logger.info("%s: reused %s", name, record_path(out, name))
            return SystemRun(name, model, feature_set, entry, scored, run, reused=True)
    family = family_of(model, cfg, feature_set, cols)
    before = None
    if cfg.n_inner > 0 and cfg.cache_fits:  # a long run cut short then resumes per fit
        from pystanfldcrf.toolchain import cache_dir

        family = CachedFamily(family, cfg.fit_cache or cache_dir() / "fits")
        before = family.stored()
    stored = family
    if model == "fldcrf-bal":  # the same fits as "fldcrf", then the corrected decision
        family = PriorCorrectedFamily(family)
    result = run_nested_cv(family, data, n_outer=cfg.n_outer, n_inner=cfg.n_inner,
                           quick=cfg.quick, jobs=cfg.jobs, seed=cfg.seed, settings=grid,
                           progress=progress, score_window=NTU_MT_WINDOW)
    entry = system_entry(result, GROUPS)
    entry["n_features"] = len(cols)
    entry["feature_columns"] = cols
    entry["grid"] = grid
    run = {"command": command, "jobs": cfg.jobs,
           "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
    if before is not None:  # fits found in the fit cache took the time to read them only
        run["fits_from_cache"] = max(0, result.n_fits - len(stored.stored() - before))
    save_record(out, name, key, entry, result.scored, run)
    return SystemRun(name, model, feature_set, entry, result.scored, run)


def run_order(systems: tuple[tuple[str, str], ...]) -> list[tuple[str, str]]:
    """The order systems are run in: the two FLDCRFs the paper's vehicle-context claim
    compares first, then the LSTM on the same features, then the rest, so that a run cut
    short has the comparisons that matter most."""
    first = [("fldcrf", "mtn+spa+veh"), ("fldcrf", "mtn+spa"), CHOSEN_SYSTEM,
             ("lstm", "mtn+spa+veh"), ("lstm", CHOSEN_SYSTEM[1])]
    return [s for s in first if s in systems] + [s for s in systems if s not in first]


def simulation_parameters(sim: SimulationConfig) -> dict:
    """The simulator's parameters as a JSON-able dict (stated in the report)."""
    d = asdict(sim)
    d["cameras"] = [asdict(c) | {"fx": c.fx} for c in sim.cameras]
    return d


__all__ = ["CHOSEN_SETTING", "CHOSEN_SYSTEM", "DEMO_SETTING", "DEMO_SYSTEMS", "ExperimentConfig",
           "FLDCRF_VARIANTS", "GROUPS", "KERB_ONLY_SYSTEM", "NTU_MT_WINDOW", "NTU_SYSTEMS",
           "PAPER_FLDCRF_SYSTEMS",
           "PerLayerFLDCRFFamily", "PriorCorrectedFamily", "ROUND_SYSTEMS",
           "SIM_TRANSITION_SIGMA2", "SystemRun", "compile_fldcrf", "data_hash",
           "family_of", "fldcrf_sigma2", "ntu_cv_data", "run_order", "run_system",
           "simulation_parameters"]
