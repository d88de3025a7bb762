"""Faults in long runs: `reproduce jaad --quick` killed (SIGKILL) during a fit, while writing
a record, while writing the report and at a random moment, then resumed with --resume,
gives the results.json of an uninterrupted run; records made with other code, data or
settings are refused naming the part that differs.

The runs use a synthetic JAAD-shaped folder (tests/test_jaad_loader.write_jaad) through the
real CLI, protocol and FLDCRF family (the --quick configuration: 3 outer x 2 inner folds,
2 settings, 2 systems). Kill points are pystanfldcrf.faults points, chosen at random
(seeded) among the run's fits, or a timer at a random fraction of the uninterrupted run.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_jaad_loader import write_jaad

from pystanfldcrf.evaluation import records
from pystanfldcrf.evaluation.metrics import ScoredSequences

#: results.json keys that differ between two uninterrupted runs (times, dates, the command
#: line); everything else must be identical after a kill and --resume
RUN_DEPENDENT = {"command", "date_utc", "wall_seconds", "train_seconds",
                 "train_seconds_per_fold", "infer_us_per_frame", "inner_train_seconds", "run"}
SYSTEMS = ("FLDCRF-mtn", "FLDCRF-mtn+veh")
FITS_PER_SYSTEM = 3 * (2 * 2 + 1)   # quick: 3 outer folds x (2 inner x 2 settings + refit)


# ------------------------------------------------------------ fingerprint mismatches
def _key(**changes):
    parts = dict(version="1.0", sequence_ids=["a", "b", "c"],
                 protocol={"n_outer": 3, "n_inner": 2, "seed": 0, "quick": True},
                 model="fldcrf", feature_set="mtn", feature_columns=["x", "y"],
                 feature_values="0123456789abcdef", code="fedcba9876543210")
    parts.update(changes)
    return records.fingerprint(**parts)


def _scored():
    return ScoredSequences([np.full((4, 2), 0.5)], [0, 1], ["crossing"], [2], ["a"], 15.0)


MISMATCHES = {
    "package version": (dict(version="1.1"), r"package version \('1\.0' in the record, "
                                             r"'1\.1' now\)"),
    "sequence ids": (dict(sequence_ids=["a", "b", "d"]),
                     r"sequence ids \(3 in the record, 3 now; only in the record: \['c'\], "
                     r"only now: \['d'\]\)"),
    "seed": (dict(protocol={"n_outer": 3, "n_inner": 2, "seed": 1, "quick": True}),
             r"protocol setting 'seed' \(0 in the record, 1 now\)"),
    "folds": (dict(protocol={"n_outer": 5, "n_inner": 2, "seed": 0, "quick": True}),
              r"protocol setting 'n_outer' \(3 in the record, 5 now\)"),
    "model family": (dict(model="lstm"), r"model family \('fldcrf' in the record, 'lstm'"),
    "feature columns": (dict(feature_columns=["x", "z"]), r"feature columns"),
    "feature values": (dict(feature_values="0123456789abcdee"),
                       r"feature values \('0123456789abcdef' in the record, "),
    "model code": (dict(code="fedcba9876543211"), r"model code \('fedcba9876543210' in the"),
}


@pytest.mark.parametrize("what", list(MISMATCHES))
def test_a_record_with_another_fingerprint_is_refused_naming_the_part(tmp_path, what,
                                                                       record_property):
    record_property("target", "records.load_record")
    records.save_record(tmp_path, "FLDCRF-mtn", _key(), {"windows": {}}, _scored(), {})
    assert records.load_record(tmp_path, "FLDCRF-mtn", _key()) is not None   # same: reused
    changes, pattern = MISMATCHES[what]
    with pytest.raises(records.RecordMismatch) as err:
        records.load_record(tmp_path, "FLDCRF-mtn", _key(**changes))
    msg = str(err.value)
    record_property("got", f"RecordMismatch: {msg}")
    assert "FLDCRF-mtn.json" in msg and re.search(pattern, msg), msg
    # only the differing part is named
    for other, (_, other_pattern) in MISMATCHES.items():
        if MISMATCHES[other][0].keys() != changes.keys():
            assert not re.search(other_pattern, msg), (other, msg)
    record_property("left_behind", 0)
    record_property("clear", 1)


def test_a_record_without_parts_is_refused_with_both_hashes(tmp_path):
    path = records.save_record(tmp_path, "FLDCRF-mtn", str(_key()), {}, _scored(), {})
    assert json.loads(path.read_text())["fingerprint_parts"] is None
    with pytest.raises(records.RecordMismatch, match=r"does not list its parts"):
        records.load_record(tmp_path, "FLDCRF-mtn", _key(version="2"))


def test_fault_points_kill_on_the_chosen_pass(tmp_path):
    code = ("from pystanfldcrf import faults\nfor _ in range(3):\n    faults.point('x')\n"
            "print('alive')")
    for spec, alive in (("x:2", False), ("x:4", True), ("y:1", True)):
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env={**os.environ, "PYSTANFLDCRF_KILL_AT": spec})
        assert (proc.returncode == 0 and "alive" in proc.stdout) is alive, (spec, proc)
        if not alive:
            assert proc.returncode == -signal.SIGKILL


# ------------------------------------------------------------------ kill and resume
def _normalised(doc, ignore: frozenset | set = frozenset(RUN_DEPENDENT)):
    if isinstance(doc, dict):
        return {k: _normalised(v, ignore) for k, v in doc.items() if k not in ignore}
    if isinstance(doc, list):
        return [_normalised(v, ignore) for v in doc]
    return doc


def _command(root: Path, out: Path, cache: Path) -> list[str]:
    return [sys.executable, "-m", "pystanfldcrf", "reproduce", "jaad", "--quick", "--data",
            str(root), "--systems", "mtn,mtn+veh", "--cache-dir", str(cache), "--jobs", "1",
            "--out", str(out)]


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYSTANFLDCRF_KILL_AT"}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run: (folder of data, results.json, its duration in seconds)."""
    base = tmp_path_factory.mktemp("kill")
    root = write_jaad(base / "JAAD", n_videos=6, seed=2)
    out = base / "reference"
    t0 = time.monotonic()
    proc = subprocess.run(_command(root, out, base / "cache"), capture_output=True, text=True,
                          env=_env())
    seconds = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "results.json").read_text())
    assert set(doc["systems"]) == set(SYSTEMS)
    assert all(e["n_fits"] == FITS_PER_SYSTEM for e in doc["systems"].values())
    return base, root, doc, seconds


_rng = np.random.default_rng(20261216)
KILLS = {
    # name: (fault point, what a resumed run reuses)
    "during a fit": (f"fit:{int(_rng.integers(FITS_PER_SYSTEM + 1, 2 * FITS_PER_SYSTEM))}",
                     ["FLDCRF-mtn"]),
    "while writing a record": ("write FLDCRF-mtn.json:1", []),
    "while writing the report": ("write results.json:2", ["FLDCRF-mtn", "FLDCRF-mtn+veh"]),
    "at a random moment": ("timer", None),
}


def _temporaries(out: Path) -> list[Path]:
    return sorted(p for p in out.rglob(".*") if p.is_file())


@pytest.mark.slow
@pytest.mark.compiler
@pytest.mark.parametrize("kill", list(KILLS))
def test_killed_run_resumes_to_the_uninterrupted_results(reference, kill, record_property):
    base, root, ref_doc, ref_seconds = reference
    point, reused = KILLS[kill]
    out = base / re.sub(r"\W+", "_", kill)
    cmd = _command(root, out, base / "cache")
    record_property("target", "cli reproduce jaad --quick")
    if point == "timer":
        # a random moment of the run; on a machine whose load fell since the reference run
        # the run may finish first: then again from scratch, sooner
        fraction = float(np.random.default_rng(7).uniform(0.3, 0.7))
        for delay in (fraction * ref_seconds, fraction * ref_seconds / 3, 2.0):
            shutil.rmtree(out, ignore_errors=True)
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    env=_env())
            try:
                proc.wait(timeout=delay)
            except subprocess.TimeoutExpired:
                proc.kill()
            rc = proc.wait()
            if rc == -signal.SIGKILL:
                break
        point = f"SIGKILL after {delay:.0f} s (reference run: {ref_seconds:.0f} s)"
    else:
        rc = subprocess.run(cmd, capture_output=True, text=True,
                            env=_env(PYSTANFLDCRF_KILL_AT=point)).returncode
    record_property("kill_point", point)
    assert rc == -signal.SIGKILL, f"the run was not killed ({rc})"
    if point.startswith("write "):
        # killed between writing the temporary file and renaming it: nothing published
        name = point.split()[1].rsplit(":", 1)[0]
        assert any(p.name.startswith(f".{name}.") for p in _temporaries(out))
    resumed = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, env=_env())
    assert resumed.returncode == 0, resumed.stderr
    if reused is not None:
        got = re.findall(r"^(\S+): reused", resumed.stdout, re.MULTILINE)
        assert got == reused, resumed.stdout
    doc = json.loads((out / "results.json").read_text())
    identical = _normalised(doc) == _normalised(ref_doc)
    record_property("resumed_identical", int(identical))
    assert identical, "the resumed results differ from the uninterrupted run"
    for name in SYSTEMS:   # and so do the per-system records (outer-test predictions)
        a = json.loads(records.record_path(out, name).read_text())["scored"]
        b = json.loads(records.record_path(base / "reference", name).read_text())["scored"]
        assert a == b
    left = _temporaries(out)
    record_property("left_behind", len(left))
    assert not left, left
    record_property("got", "resumed; results.json identical"
                    + (f", reused {', '.join(reused)}" if reused else ""))


# --------------------------------------------- the simulator's protocol run (demo)
#: further run-dependent keys of the demo's results.json: stage times, the machine's load
#: and whether a system was reused
SIM_TIMES = {"simulate_features_seconds", "stan_compile_seconds", "load_average_1_5_15",
             "reused"}


def _demo_command(out: Path) -> list[str]:
    return [sys.executable, "-m", "pystanfldcrf", "demo", "--quick", "--jobs", "1", "--out",
            str(out)]


@pytest.mark.slow
@pytest.mark.compiler
def test_killed_demo_resumes_to_the_uninterrupted_results(tmp_path, record_property):
    """`demo --quick` (4 systems, 2 fits each) killed during the second system's fits."""
    record_property("target", "cli demo --quick")
    ref = subprocess.run(_demo_command(tmp_path / "reference"), capture_output=True,
                         text=True, env=_env())
    assert ref.returncode == 0, ref.stderr
    ref_doc = json.loads((tmp_path / "reference" / "results.json").read_text())
    names = re.findall(r"^(\S+): stopping .*\[", ref.stdout, re.MULTILINE)  # run order
    assert sorted(names) == sorted(ref_doc["systems"]) and len(names) == 4, ref.stdout
    point = f"fit:{int(np.random.default_rng(5).integers(3, 5))}"   # in the second system
    record_property("kill_point", f"demo: {point}")
    out = tmp_path / "killed"
    rc = subprocess.run(_demo_command(out), capture_output=True, text=True,
                        env=_env(PYSTANFLDCRF_KILL_AT=point)).returncode
    assert rc == -signal.SIGKILL, f"the run was not killed ({rc})"
    resumed = subprocess.run([*_demo_command(out), "--resume"], capture_output=True,
                             text=True, env=_env())
    assert resumed.returncode == 0, resumed.stderr
    assert re.findall(r"^(\S+): .*\[reused\]", resumed.stdout, re.MULTILINE) == names[:1]
    ignore = RUN_DEPENDENT | SIM_TIMES
    identical = (_normalised(json.loads((out / "results.json").read_text()), ignore)
                 == _normalised(ref_doc, ignore))
    record_property("resumed_identical", int(identical))
    assert identical, "the resumed demo results differ from the uninterrupted run"
    left = _temporaries(out)
    record_property("left_behind", len(left))
    assert not left, left
    record_property("got", f"resumed; results.json identical, reused {names[0]}")


def test_array_digest_sees_values_and_shapes_not_the_last_float64_bits():
    rng = np.random.default_rng(0)
    x = [rng.normal(size=(5, 3)), rng.normal(size=(2, 3))]
    base = records.array_digest(x)
    assert records.array_digest([a * (1.0 + 1e-13) for a in x]) == base   # last bits only
    moved = [x[0].copy(), x[1]]
    moved[0][2, 1] += 1e-3
    assert records.array_digest(moved) != base
    assert records.array_digest([x[0].reshape(3, 5), x[1]]) != base        # same values
    assert records.array_digest(x[::-1]) != base                           # order counts
    with_nan = [x[0].copy(), x[1]]
    with_nan[0][0, 0] = np.nan
    assert records.array_digest(with_nan) == records.array_digest(with_nan)
    assert records.array_digest(with_nan) != base
