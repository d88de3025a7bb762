"""The simulated NTU experiment: two-camera scenes of :mod:`pystanfldcrf.simulator` ->
features -> the shared protocol (:func:`pystanfldcrf.evaluation.run_nested_cv`) -> report.

Modules, in the order the data flows:

- :mod:`.context`: vehicle context merged from several calibrated cameras;
- :mod:`.scenes`: scene -> its sequence's feature table (observable outputs only, read
  online: :class:`FeatureConstruction`), :class:`SceneRecord`;
- :mod:`.experiment`: :class:`ExperimentConfig` (full NTU protocol, demo, quick) and one
  system's run with its resumable record;
- :mod:`.leads`, :mod:`.probe`, :mod:`.analysis`: lead times, paired intervals, the
  single-frame probe, subsets;
- :mod:`.figures`, :mod:`.report`: figures and the markdown report;
- :mod:`.pipeline`: :func:`run_experiment`, everything end to end.
"""

from __future__ import annotations

from .experiment import DEMO_SETTING, NTU_SYSTEMS, ExperimentConfig
from .pipeline import run_experiment
from .scenes import OFFLINE_CONSTRUCTION, FeatureConstruction, SceneRecord, scene_features

__all__ = ["DEMO_SETTING", "NTU_SYSTEMS", "OFFLINE_CONSTRUCTION", "ExperimentConfig",
           "FeatureConstruction", "SceneRecord", "run_experiment", "scene_features"]
