"""The JAAD report: results.json, the figures and README.md of one output folder.

:func:`write_jaad_report` is the entry point. Its parts, each with one job:

- :mod:`.paper`: the paper's published JAAD figures (``PAPER_NUMBERS``), shown beside ours;
- :mod:`.analysis`: what the report computes beyond the window tables (accuracy by track
  age, the constant predictors, ego-label and motion-direction shares, compared pairs);
- :mod:`.rows`: the markdown rows of its tables;
- :mod:`.replication`: the notice of how this draw compares with other draws of the same
  design (when ``pystanfldcrf.experiments.jaad.studies.replication`` has left ``replication.json``
  beside it);
- :mod:`.sections`: the README's sections, one function each, joined by ``markdown``.
"""

from __future__ import annotations

import os
from pathlib import Path

from pystanfldcrf import atomic
from pystanfldcrf.evaluation import plots
from pystanfldcrf.evaluation.metrics import aligned_table
from pystanfldcrf.evaluation.results import write_results

from ..protocol import PreparedSequences, design_draw_ids, system_design
from .analysis import AGE_BINS, AGE_MIN_FRAMES, reference_entries, track_age_accuracy
from .replication import load_replication
from .sections import markdown


def write_jaad_report(out: str | os.PathLike, prep: PreparedSequences, protocol: dict,
                 systems: dict[str, dict], scored: dict, wall_seconds: float) -> Path:
    """results.json, plots and README.md under ``out``; returns the README path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    protocol = dict(protocol, wall_seconds=wall_seconds)
    references = reference_entries(next(iter(scored.values()))) if scored else {}
    write_results(out / "results.json", protocol, prep.counts, systems, references)
    curves = {n: e["curves"] for n, e in systems.items()}
    plots.plot_accuracy(curves, out / "accuracy_vs_time.png")
    plots.plot_probability(curves, out / "stopping_probability_vs_time.png")
    plots.plot_runtime({n: (e["train_seconds"], e["infer_us_per_frame"])
                        for n, e in systems.items()}, out / "runtime.png")
    starts = {x.id: int(x.start) for x in prep.sequences}
    plots.plot_binned_accuracy({n: track_age_accuracy(sc, starts) for n, sc in scored.items()},
                               AGE_BINS, out / "accuracy_by_track_age.png",
                               "Outer-test accuracy by track age (hollow: bins under "
                               f"{AGE_MIN_FRAMES} frames, left out of the spread)",
                               "track age (sampled frames since the track's first frame)",
                               AGE_MIN_FRAMES)
    seq_figs = []
    for name, sc in scored.items():
        fname = f"sequences_{name.replace('+', '_')}.png"
        plots.plot_sequences(aligned_table(sc), out / fname, f"{name}: P(not-crossing) per "
                             "sequence (outer test folds)")
        seq_figs.append((name, fname))
    failed = {name: plots.failed_sequences(aligned_table(sc)) for name, sc in scored.items()}
    atomic.write_text(out / "README.md", markdown(prep, protocol, systems, seq_figs, failed,
                                                  wall_seconds, references, scored,
                                                  load_replication(out, system_design()),
                                                  design_draw_ids(prep)))
    return out / "README.md"


__all__ = ["write_jaad_report"]
