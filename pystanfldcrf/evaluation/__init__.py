"""Shared evaluation infrastructure: labels, time alignment, metrics, folds, nested CV,
model families, results.json and plots.

Used by the JAAD reproduction, the simulator demo, the LSTM baseline and the user CLI.
Modules (each docstring states its exact conventions):

- :mod:`.labels`: NOT_CROSSING = 0, CROSSING = 1, SEQUENCE_TYPES, APPROPRIATE_CLASS, FPS,
  training_labels;
- :mod:`.metrics`: ScoredSequences, aligned_table, curves, WINDOWS, window_table,
  frame_accuracy, mt_score / mt_components (eq. 9);
- :mod:`.folds`: stratified_group_kfold, nested_folds;
- :mod:`.protocol`: ModelFamily, FitResult, CVData, run_nested_cv;
- :mod:`.families`: FAMILIES, get_family, FLDCRFFamily;
- :mod:`.results`: system_entry, scored_entry, write_results, write_json_atomic;
- :mod:`.records`: per-system run records (fingerprint, save_record, load_record) that
  let ``--resume`` rebuild a report from runs made in pieces;
- :mod:`.plots`: plot_accuracy, plot_probability, plot_sequences (import it explicitly;
  it loads matplotlib with the Agg backend).
"""

from __future__ import annotations

from .families import FAMILIES, FLDCRF_GRID, FLDCRFFamily, get_family
from .folds import OuterFold, nested_folds, stratified_group_kfold
from .labels import (
    APPROPRIATE_CLASS,
    CROSSING,
    FPS,
    LABEL_NAMES,
    NOT_CROSSING,
    SEQUENCE_TYPES,
    WINDOW_GROUPS,
    appropriate_class,
    training_labels,
)
from .metrics import (
    MT_WINDOW,
    WINDOWS,
    ScoredSequences,
    aligned_table,
    balanced_accuracy,
    constant_predictor,
    curves,
    evaluate,
    frame_accuracy,
    lead_time,
    mt_components,
    mt_score,
    window_accuracy,
    window_table,
)
from .protocol import (
    CVData,
    FitResult,
    FoldOutcome,
    ModelFamily,
    NestedCVResult,
    run_nested_cv,
    setting_key,
)
from .results import scored_entry, system_entry, system_name, write_json_atomic, write_results

__all__ = [
    "APPROPRIATE_CLASS", "CROSSING", "FAMILIES", "FLDCRF_GRID", "FPS", "LABEL_NAMES",
    "MT_WINDOW", "NOT_CROSSING", "SEQUENCE_TYPES", "WINDOWS", "WINDOW_GROUPS", "CVData",
    "FLDCRFFamily", "FitResult", "FoldOutcome", "ModelFamily", "NestedCVResult",
    "OuterFold", "ScoredSequences", "aligned_table", "appropriate_class",
    "balanced_accuracy", "constant_predictor", "curves", "evaluate", "frame_accuracy",
    "get_family", "lead_time", "mt_components", "mt_score", "nested_folds",
    "run_nested_cv", "scored_entry", "setting_key", "stratified_group_kfold", "system_entry",
    "system_name", "training_labels", "window_accuracy", "window_table", "write_json_atomic",
    "write_results",
]
