"""``run_experiment``: simulate, run every system through the shared protocol, analyse and
write the report folder (results.json, figures, README.md, systems/ records).

The report is rewritten after every system, so a run cut short keeps what finished and
``resume=True`` completes it.
"""

from __future__ import annotations

import logging
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf import atomic
from pystanfldcrf.evaluation.results import results_payload, write_json_atomic
from pystanfldcrf.simulator import SimulationConfig

from . import figures
from .analysis import analyse
from .animation import write_scenes_animation, write_scenes_still
from .experiment import (
    CHOSEN_SYSTEM,
    ExperimentConfig,
    SystemRun,
    compile_fldcrf,
    run_order,
    run_system,
    simulation_parameters,
)
from .probe import critical_vehicle_summary, outcome_probe
from .report import report_markdown
from .scenes import SceneRecord, scene_seeds, simulate_records

logger = logging.getLogger(__name__)

TITLES = {"full": "Simulated NTU: the paper's NTU protocol on two-camera scenes",
          "demo": "Simulator demo: does vehicle context advance the prediction of stopping?"}


def run_experiment(cfg: ExperimentConfig, out_dir: str | os.PathLike, *,
                   sim: SimulationConfig | None = None, resume: bool = False,
                   command: str = "pystanfldcrf demo",
                   progress: Callable[[int, str], Any] | None = None,
                   on_system: Callable[[SystemRun], Any] | None = None) -> dict:
    """Run ``cfg`` into ``out_dir`` and return the results.json payload.

    ``progress(total, description)`` returns a tqdm-like bar (the CLI passes tqdm);
    ``on_system(run)`` is called after each system (the CLI prints a line).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sim = sim or SimulationConfig()
    t0 = time.perf_counter()

    def bar(desc: str):
        return (lambda total: progress(total, desc)) if progress else None

    todo = scene_seeds(cfg.n_crossing, cfg.n_stopping, cfg.seed)
    records = simulate_records(todo, sim, cfg.jobs, bar("simulate + features"), cfg.features)
    t_sim = time.perf_counter() - t0
    t_compile = compile_fldcrf() if any(m == "fldcrf" for m, _ in cfg.systems) else 0.0
    probe = outcome_probe(records, n_folds=min(5, cfg.n_crossing, cfg.n_stopping),
                          seed=cfg.seed)
    figures.plot_camera_plan(sim, out / "camera_plan.png")
    figures.write_camera_views(out / "camera_views.png", records, sim)
    runs: dict[str, SystemRun] = {}
    payload: dict = {}
    for model, fs in run_order(cfg.systems):
        from pystanfldcrf.evaluation import system_name

        run = run_system(records, model, fs, cfg, out, resume=resume, command=command,
                         progress=bar(system_name(model, fs)))
        runs[run.name] = run
        if on_system:
            on_system(run)
        payload = write_ntu_report(out, cfg, sim, records, runs, probe, t_sim, t_compile,
                               time.perf_counter() - t0, command)
    pair = animation_systems(cfg)
    if pair is not None and all(n in runs for n in pair):
        t1 = time.perf_counter()
        write_scenes_animation(out / ANIMATION_NAME, records, runs, pair, sim)
        write_scenes_still(out / STILL_NAME, records, runs, pair, sim)
        logger.info("animation written in %.1f s", time.perf_counter() - t1)
        payload = write_ntu_report(out, cfg, sim, records, runs, probe, t_sim, t_compile,
                               time.perf_counter() - t0, command, animation=pair)
    logger.info("simulated experiment done in %.1f s", time.perf_counter() - t0)
    return payload


#: the demo's animation and its still (in the output folder)
ANIMATION_NAME = "scenes.gif"
STILL_NAME = "scenes_still.png"


def animation_systems(cfg: ExperimentConfig) -> tuple[str, str] | None:
    """(without, with vehicle context) of the demo's animation: FLDCRF-mtn+spa and the last
    FLDCRF system of the demo (its chosen design); None outside the demo."""
    from pystanfldcrf.evaluation import system_name

    if cfg.mode != "demo":
        return None
    names = [system_name(m, f) for m, f in cfg.systems]
    if "FLDCRF-mtn+spa" not in names or names[-1] == "FLDCRF-mtn+spa":
        return None
    return "FLDCRF-mtn+spa", names[-1]


def write_ntu_report(out: Path, cfg: ExperimentConfig, sim: SimulationConfig,
                 records: list[SceneRecord], runs: dict[str, SystemRun], probe: dict,
                 t_sim: float, t_compile: float, wall: float, command: str,
                 animation: tuple[str, str] | None = None) -> dict:
    """results.json, figures and README.md of the systems run so far (report order)."""
    from pystanfldcrf.evaluation import system_name

    order = [system_name(m, f) for m, f in cfg.systems]
    runs = {n: runs[n] for n in order if n in runs}
    systems = {n: r.entry for n, r in runs.items()}
    chosen = system_name(*CHOSEN_SYSTEM)
    analysis = analyse(records, runs, cfg.seed, chosen if chosen in runs else None)
    counts = {"crossing": cfg.n_crossing, "stopping": cfg.n_stopping}
    grids = {}
    for model, _ in cfg.systems:
        grids.setdefault(model, cfg.grid(model))
    protocol = {
        "title": TITLES.get(cfg.mode, TITLES["full"]), "mode": cfg.mode, "command": command,
        "dataset": "simulated NTU-style crossing (pystanfldcrf.simulator), two static cameras",
        "seed": cfg.seed, "quick": cfg.quick, "jobs": cfg.jobs,
        "n_outer": cfg.n_outer, "n_inner": cfg.n_inner, "grids": grids,
        "pred_ahead_frames": cfg.pred_ahead, "sigma2": cfg.sigma2,
        "transition_sigma2": cfg.transition_sigma2,
        "selection": "mt over [2, -0.5] s" if cfg.n_inner else "none (one fixed setting)",
        "headline": {"faithful": "FLDCRF-mtn+spa+veh", "base": "FLDCRF-mtn+spa",
                     "chosen": chosen, "lstm": "LSTM-mtn+spa+veh",
                     "lstm_same": system_name("lstm", CHOSEN_SYSTEM[1])},
        "systems_planned": order,
        "system_runs": {n: dict(r.run, reused=r.reused) for n, r in runs.items()},
        "feature_construction": dict(asdict(cfg.features), online=cfg.features.online),
        "sequences_cut_at_first_detection": {
            "n": sum(r.first_frame > 0 for r in records),
            "frames_left_out": sum(r.first_frame for r in records)},
        "sequence_frames": {"min": min(r.n_frames for r in records),
                            "max": max(r.n_frames for r in records),
                            "total": sum(r.n_frames for r in records)},
        "simulation_draws_per_scene_mean": float(np.mean([r.attempts for r in records])),
        "observed_fraction_mean": float(np.mean([r.observed_fraction for r in records])),
        "critical_vehicle": critical_vehicle_summary(records),
        "outcome_probe_accuracy": probe,
        "simulation": simulation_parameters(sim),
        "simulate_features_seconds": t_sim, "stan_compile_seconds": t_compile,
        "wall_seconds": wall,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version(),
                    "load_average_1_5_15": list(os.getloadavg())},
        "config": asdict(cfg),
    }
    fig_names = {}
    if runs:
        stop_n = cfg.n_stopping
        figures.plot_stopping(systems, analysis, out / "stopping_curves.png", stop_n,
                              len(analysis["positive_context_ids"]))
        figures.plot_crossing_overall(systems, analysis, out / "crossing_overall_curves.png")
        figures.plot_lead_times(analysis, out / "lead_times.png", "FLDCRF-mtn+spa",
                                "FLDCRF-mtn+spa+veh")
        fig_names = figures.plot_sequence_panels(
            runs, lambda n: out / f"sequences_{n.replace('+', '_')}.png")
    if animation is not None:
        protocol["animation"] = {"file": ANIMATION_NAME, "still": STILL_NAME,
                                 "systems": list(animation),
                                 "scenes": [next(r.sid for r in records if r.kind == k)
                                            for k in ("stopping", "crossing")]}
    payload = {"protocol": protocol, "counts": counts, "systems": systems,
               "analysis": analysis, "sequence_figures": fig_names}
    results = results_payload(protocol, counts, systems)
    results["analysis"] = analysis  # the report's statistics (lead times, gains, 70 % times)
    write_json_atomic(out / "results.json", results)
    atomic.write_text(out / "README.md", report_markdown(payload))
    return payload


__all__ = ["run_experiment", "write_ntu_report"]
