"""``reproduce jaad`` as a library call: every planned system run (or reused), recorded and
reported, one after the other.

:func:`run_systems` runs the stages of :mod:`.protocol` for each system of a
:class:`RunSettings`: with ``resume`` it reuses the system's record in ``OUT/systems/``
when its fingerprint matches (:mod:`..evaluation.records`), else it runs the nested CV and
saves the record; after every system it rewrites the report (:func:`.report.write_jaad_report`),
so a long run keeps what it has. It yields a :class:`JAADSystemRun` per system, for the caller
to show; it prints nothing. Errors: ImportError (a model family's extra is missing),
ValueError (among them :class:`..evaluation.records.RecordMismatch`: a record made with
other code, data or settings; a damaged record, naming the file).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pystanfldcrf.evaluation import records
from pystanfldcrf.evaluation.executors import FitExecutor
from pystanfldcrf.evaluation.metrics import ScoredSequences
from pystanfldcrf.evaluation.results import system_name

from . import protocol
from .protocol import PreparedSequences
from .report import write_jaad_report


def default_out(quick: bool) -> str:
    """The report folder of ``reproduce jaad`` without ``--out``."""
    return "reports/jaad/quick" if quick else "reports/jaad"


@dataclass(frozen=True)
class RunSettings:
    """What one ``reproduce jaad`` run does (the CLI's options, parsed)."""

    out: str
    models: tuple[str, ...]
    systems: dict[str, tuple[str, ...]]   # feature sets per model family (protocol.systems_of)
    seed: int = 0
    jobs: int = 1
    selection: str = "mt"
    resume: bool = False
    command: str = "pystanfldcrf reproduce jaad"


@dataclass
class JAADSystemRun:
    """One system done: its results.json entry, outer-test predictions and run details."""

    name: str
    entry: dict
    scored: ScoredSequences
    run: dict             # command, jobs, executor, date_utc of the run that fitted it
    reused: bool          # taken from its record (--resume) rather than fitted now
    record: Path
    readme: Path          # the report, rewritten after this system
    wall_seconds: float   # since ``started``


def run_systems(prep: PreparedSequences, settings: RunSettings, executor: FitExecutor, *,
                progress: Callable[[str, int], Any] | None = None,
                started: float | None = None) -> Iterator[JAADSystemRun]:
    """Run (or reuse) every system of ``settings`` in order; see the module docstring.

    ``progress(name, total)`` makes a progress bar for a system's fits; ``started``: the
    ``time.perf_counter()`` the report's wall time counts from (default: now)."""
    t0 = time.perf_counter() if started is None else started
    results: dict[str, dict] = {}
    scored: dict[str, ScoredSequences] = {}
    for model in settings.models:
        for fs in settings.systems[model]:
            name = system_name(model, fs)
            key = protocol.system_fingerprint(prep, model, fs, settings.seed,
                                              settings.selection)
            cached = records.load_record(settings.out, name, key) if settings.resume else None
            if cached is not None:
                results[name], scored[name], run = cached
            else:
                bar = None if progress is None else (
                    lambda total, _name=name: progress(_name, total))
                res, cols = protocol.run_jaad_system(prep, model, fs, jobs=settings.jobs,
                                                     seed=settings.seed, progress=bar,
                                                     selection=settings.selection,
                                                     executor=executor)
                results[name] = protocol.system_result_entry(res, cols)
                scored[name] = res.scored
                run = {"command": settings.command, "jobs": settings.jobs,
                       "executor": executor.name,
                       "date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
                records.save_record(settings.out, name, key, results[name], scored[name], run)
            results[name]["run"] = run
            wall = time.perf_counter() - t0
            description = protocol.protocol_description(
                prep, settings.models, settings.systems, settings.seed, settings.jobs,
                settings.command, settings.selection)
            readme = write_jaad_report(settings.out, prep, description, results, scored, wall)
            yield JAADSystemRun(name, results[name], scored[name], run, cached is not None,
                            records.record_path(settings.out, name), readme, wall)


__all__ = ["RunSettings", "JAADSystemRun", "default_out", "run_systems"]
