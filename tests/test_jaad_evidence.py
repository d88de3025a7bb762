"""The AUC of benchmarks/jaad_evidence.py against the pairwise definition."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "jaad_evidence.py"
_spec = importlib.util.spec_from_file_location("jaad_evidence", _PATH)
evidence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(evidence)


def test_auc_is_the_pairwise_probability_with_ties_halved():
    rng = np.random.default_rng(0)
    pos = np.round(rng.normal(0.5, 1.0, 37), 1)     # rounded: many ties
    neg = np.round(rng.normal(0.0, 1.0, 23), 1)
    diff = pos[:, None] - neg[None, :]
    brute = ((diff > 0).sum() + 0.5 * (diff == 0).sum()) / diff.size
    assert abs(evidence.auc(pos, neg) - brute) < 1e-12
    assert evidence.auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert evidence.auc(np.array([0.0]), np.array([1.0, 2.0])) == 0.0
    assert np.isnan(evidence.auc(np.array([]), neg))
