"""The JAAD protocol: which sequences, which systems, how each is cross-validated.

Stages (each a function, so a caller can report between them): :func:`prepare_sequences`
(load, select, count), :func:`run_jaad_system` (features + nested CV of one model family on one
feature set), :func:`system_fingerprint` (what a system's record depends on, for
``--resume``) and :func:`protocol_description` (the protocol as results.json states it).
The systems' fixed settings on JAAD (:data:`DEFAULT_SYSTEMS`, :func:`default_family_kwargs`)
live here too; :mod:`.runs` drives the stages and :mod:`.report` writes what they give.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field

import numpy as np

from pystanfldcrf.evaluation.families import get_family
from pystanfldcrf.evaluation.labels import SEQUENCE_TYPES
from pystanfldcrf.evaluation.metrics import MT_WINDOW, WINDOWS
from pystanfldcrf.evaluation.protocol import NestedCVResult, run_nested_cv
from pystanfldcrf.evaluation.records import (
    Fingerprint,
    array_digest,
    fingerprint,
    model_code_digest,
)
from pystanfldcrf.evaluation.results import system_entry
from pystanfldcrf.machine import machine_description

from . import rules
from .camera import HFOV_DEG
from .features import (
    BOX_SHAPE,
    EGO_DEPTH,
    EGO_ENCODING,
    FILTER_FROM,
    GAP_FILL,
    LATERAL_SPEEDS,
    MOTION_METHOD,
    MOTION_ORIENTATION,
    jaad_cv_data,
)
from .loader import load_jaad

#: full protocol (the paper's) and the reduced --quick one (every stage, minutes)
FULL_PROTOCOL = {"n_outer": 5, "n_inner": 4, "per_type": None}
QUICK_PROTOCOL = {"n_outer": 3, "n_inner": 2, "per_type": 10}
#: prior variance of the FLDCRF transition weights on JAAD (the other groups keep 1.0) and
#: the weighting of the training sequences (:data:`..evaluation.families.SEQUENCE_WEIGHTS`),
#: with the features of .features, chosen by the mean inner-validation mt among the
#: variants the selection studies measured (reports/jaad/studies/design_by_mt.md)
JAAD_TRANSITION_SIGMA2 = 0.01
JAAD_SEQUENCE_WEIGHTS = "frames"
#: the seed of the draw (sequences and folds) on whose inner cross-validation the design
#: above was chosen (pystanfldcrf.experiments.jaad.studies.diagnostics); its outer test is not a
#: fresh draw's
DESIGN_SEED = 0
#: rule 1 as it was when the design was chosen: tracks from their first annotated frame
#: (``rules.TRACK_START`` is "observed" since), so seed 0's draw is no longer that draw
DESIGN_TRACK_START = "annotated"
DEFAULT_SYSTEMS = {"fldcrf": ("mtn", "mtn+veh", "mtn+veh+sta"), "lstm": ("mtn", "mtn+veh")}


@dataclass
class PreparedSequences:
    sequences: list
    counts: dict          # used sequences per type
    eligible: dict        # eligible per type
    candidates: dict      # candidates per type
    n_tracks: int
    mode: str
    quick: bool
    root: str
    tables: dict = field(default_factory=dict)
    late_tracks: int = 0  # tracks cut to their first observed frame (rule 1)
    #: the loaded annotations the sequences were built from (for design_draw_ids)
    annotations: object = field(default=None, repr=False, compare=False)


def prepare_sequences(data=None, mode: str = "paper", quick: bool = False, seed: int = 0,
                      cache_dir=None, track_start: str | None = None) -> PreparedSequences:
    """Load JAAD, build every eligible sequence, draw the used ones (``--sequences``); in
    quick mode a further seeded draw of at most QUICK_PROTOCOL["per_type"] per type.
    ``track_start``: rule 1's (default ``rules.TRACK_START``)."""
    ann = load_jaad(data, cache_dir=cache_dir)
    seqs, counts = rules.build_sequences(ann, track_start=track_start)
    used = rules.select_sequences(seqs, mode, seed)
    if quick:
        rng = np.random.default_rng(seed + 7)
        small = []
        for t in SEQUENCE_TYPES:
            pool = [s for s in used if s.type == t]
            k = min(len(pool), QUICK_PROTOCOL["per_type"])
            small.extend(pool[i] for i in sorted(rng.choice(len(pool), k, replace=False)))
        used = small
    if not used:
        raise ValueError(f"no eligible sequence in {ann.root}")
    return PreparedSequences(used, rules.type_counts(used), counts["eligible"],
                             counts["candidates"], counts["tracks"], mode, quick, str(ann.root),
                             late_tracks=counts["late_tracks"], annotations=ann)


def run_jaad_system(prep: PreparedSequences, model: str, feature_set: str, *, jobs: int = 1,
                    seed: int = 0, progress=None, family_kwargs: dict | None = None,
                    selection: str = "mt", executor=None) -> tuple[NestedCVResult, list[str]]:
    """Features of ``feature_set`` + the nested CV of family ``model``; (result, columns).
    ``executor``: where the fits run (:mod:`..evaluation.executors`; default from jobs)."""
    data, cols = jaad_cv_data(prep.sequences, feature_set, prep.tables)
    proto = QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL
    family = get_family(model, **(default_family_kwargs(model) if family_kwargs is None
                                  else family_kwargs))
    res = run_nested_cv(family, data, n_outer=proto["n_outer"], n_inner=proto["n_inner"],
                        quick=prep.quick, jobs=jobs, seed=seed, progress=progress,
                        selection=selection, executor=executor)
    return res, cols


def default_family_kwargs(model: str) -> dict:
    """Constructor arguments of a model family on JAAD: FLDCRF gets the transition prior
    :data:`JAAD_TRANSITION_SIGMA2` and :data:`JAAD_SEQUENCE_WEIGHTS`; other families their
    defaults."""
    if model == "fldcrf":
        return {"sigma2": {"transition": JAAD_TRANSITION_SIGMA2},
                "sequence_weights": JAAD_SEQUENCE_WEIGHTS}
    return {}


def design_draw_ids(prep: PreparedSequences, cache_dir=None) -> list[str] | None:
    """Sequence ids of the draw the design was chosen on (paper draw of
    :data:`DESIGN_SEED` under :data:`DESIGN_TRACK_START`) when the present rules give
    ``prep``'s kind of draw other sequences; None when they are the same rules or ``prep``
    is not a full paper draw."""
    if rules.TRACK_START == DESIGN_TRACK_START or prep.mode != "paper" or prep.quick:
        return None
    ann = (prep.annotations if prep.annotations is not None
           else load_jaad(prep.root, cache_dir=cache_dir))
    seqs, _ = rules.build_sequences(ann, track_start=DESIGN_TRACK_START)
    return [s.id for s in rules.select_sequences(seqs, "paper", DESIGN_SEED)]


def system_fingerprint(prep: PreparedSequences, model: str, feature_set: str, seed: int,
                       selection: str = "mt") -> Fingerprint:
    """Fingerprint of one system's run (see :mod:`..evaluation.records`): version, sequence
    ids, folds, seed, the family's grid, the feature columns, the values the fits read
    (every sequence's features, history and training labels) and the model code."""
    from pystanfldcrf import __version__

    data, cols = jaad_cv_data(prep.sequences, feature_set, prep.tables)
    values = array_digest([*data.X, *data.y, *(data.history or [])])
    proto = dict(QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL, quick=prep.quick, seed=seed,
                 grid=get_family(model).settings(prep.quick),
                 motion=f"{MOTION_METHOD}/{MOTION_ORIENTATION}",
                 lateral_speeds=LATERAL_SPEEDS, filter_from=FILTER_FROM,
                 family=default_family_kwargs(model),
                 ranges=[[int(s.start), int(s.stop), int(s.event)] for s in prep.sequences])
    if selection != "mt":  # (records of mt runs keep their fingerprint)
        proto["selection"] = selection
    if "veh" in feature_set.split("+"):  # (records without veh keep their fingerprint)
        proto["ego_encoding"] = EGO_ENCODING
    if GAP_FILL != "interpolate":  # (records of the offline fill keep their fingerprint)
        proto["gap_fill"] = GAP_FILL
    if rules.TRACK_START != "annotated":  # (records of the rule before keep theirs)
        proto["track_start"] = rules.TRACK_START
    return fingerprint(version=__version__, sequence_ids=[s.id for s in prep.sequences],
                       protocol=proto, model=model, feature_set=feature_set,
                       feature_columns=cols, feature_values=values, code=model_code_digest())


def system_design() -> dict:
    """The JAAD systems' design choices (features, filter start, ego labels, gap fill, track
    start, FLDCRF training), as the report and the replication record them."""
    motion = {"method": MOTION_METHOD, "orientation": MOTION_ORIENTATION,
              "lateral_speeds": LATERAL_SPEEDS}
    if BOX_SHAPE:  # (runs without box-shape columns keep their design record)
        motion["box_shape"] = list(BOX_SHAPE)
    extra = {} if EGO_DEPTH else {"ego_depth": False}  # (earlier records keep theirs)
    return {"motion_features": motion, **extra,
            "filter_from": FILTER_FROM, "ego_encoding": EGO_ENCODING, "gap_fill": GAP_FILL,
            "track_start": rules.TRACK_START,
            "fldcrf_family": default_family_kwargs("fldcrf")}


def protocol_description(prep: PreparedSequences, models, systems, seed: int, jobs: int,
                         command: str, selection: str = "mt") -> dict:
    proto = QUICK_PROTOCOL if prep.quick else FULL_PROTOCOL
    return {
        "dataset": "JAAD 2.0 annotations", "data": prep.root, "command": command,
        "quick": prep.quick, "sequences": prep.mode, "seed": seed, "jobs": jobs,
        "n_outer": proto["n_outer"], "n_inner": proto["n_inner"],
        "grouped_by": "video", "stratified_by": "sequence type",
        "selection_metric": ("mt (eq. 9)" if selection == "mt" else
                             "balanced (per-type mean accuracy; beyond the paper)")
                            + f" over time_before in [{MT_WINDOW[1]}, {MT_WINDOW[0]:.3f}] s, "
                            "pooled inner validation",
        "selection": selection,
        "fps": rules.TARGET_FPS, "pred_ahead_frames": rules.PRED_AHEAD,
        "windows_s_before_event": {k: list(v) for k, v in WINDOWS.items()},
        "models": list(models), "feature_sets": {m: list(s) for m, s in systems.items()},
        "camera": f"approximate pinhole, principal point at the image centre, hfov "
                  f"{HFOV_DEG:g} deg",
        **system_design(),
        "frames": sum(s.n_frames for s in prep.sequences),
        "rules": {"min_run_s": rules.MIN_RUN_S, "min_history": rules.MIN_HISTORY,
                  "feature_window": rules.FEATURE_WINDOW,
                  "critical_ttr_s": rules.CRITICAL_TTR_S,
                  "ego_speed_mps": rules.EGO_SPEED_MPS, "paper_counts": rules.PAPER_COUNTS},
        "eligible": prep.eligible, "candidates": prep.candidates, "tracks": prep.n_tracks,
        "track_start": rules.TRACK_START, "late_tracks": prep.late_tracks,
        "machine": machine_description(),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }


def system_result_entry(res: NestedCVResult, cols: list[str]) -> dict:
    """The system's results.json entry, with its feature columns."""
    entry = system_entry(res)
    entry["n_features"] = len(cols)
    entry["feature_columns"] = cols
    return entry


def systems_of(models, feature_sets=None) -> dict[str, tuple[str, ...]]:
    """The feature sets run per model family: ``feature_sets`` (the same for every family)
    or each family's :data:`DEFAULT_SYSTEMS` (mtn, mtn+veh for a family not listed)."""
    return {m: (tuple(feature_sets) if feature_sets is not None
                else DEFAULT_SYSTEMS.get(m, ("mtn", "mtn+veh"))) for m in models}


__all__ = ["DEFAULT_SYSTEMS", "DESIGN_SEED", "DESIGN_TRACK_START", "FULL_PROTOCOL",
           "JAAD_SEQUENCE_WEIGHTS", "JAAD_TRANSITION_SIGMA2", "QUICK_PROTOCOL",
           "PreparedSequences", "default_family_kwargs", "design_draw_ids",
           "prepare_sequences",
           "protocol_description", "run_jaad_system", "system_fingerprint", "system_result_entry",
           "systems_of"]
