"""Per-system run records of an experiment (the JAAD reproduction, the simulated NTU
protocol), so a long run can be made in pieces.

After each system the experiment writes ``<out>/systems/<system>.json`` (atomically): the
system's results.json entry plus its outer-test predictions (what the plots and failed
cases are drawn from) and a *fingerprint* of everything the numbers depend on that the
CLI can see - package version, sequence ids, protocol (folds, seed, quick), model family
and feature columns and, where the experiment gives them, the *values* of the features the
fits read (:func:`array_digest`) and the model code (:func:`model_code_digest`: the Stan
programs, the estimator, inference and toolchain modules, the model families and the LSTM
baseline). ``pystanfldcrf reproduce jaad --resume`` reuses a record whose fingerprint
matches instead of refitting, so the report of every system can be rebuilt from runs made
one system at a time; each record keeps the command and date of its run. A change to the
feature code shows as changed feature values, a change to the model code as changed model
code (also an edit that only touches a docstring there: refit, or run without
``--resume``).

A record whose fingerprint differs is refused (:class:`RecordMismatch`, naming the parts
that differ: version, sequence ids, which protocol settings, model, feature set or columns)
instead of being silently reused or overwritten. Records are written atomically; a run
killed between writing a temporary file and renaming it leaves a hidden ``.NAME.*.tmp``
file, which :func:`remove_stale_temporaries` deletes when the run is resumed.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np

from ..evaluation.metrics import ScoredSequences
from ..evaluation.results import write_json_atomic

logger = logging.getLogger(__name__)

RECORD_VERSION = 1


class Fingerprint(str):
    """The fingerprint hash (a str, as stored) that also carries the parts it hashes."""

    parts: dict

    def __new__(cls, digest: str, parts: dict) -> Fingerprint:
        obj = super().__new__(cls, digest)
        obj.parts = parts
        return obj


class RecordMismatch(ValueError):
    """A record of the same system made with other code, data or settings."""


@functools.lru_cache(maxsize=1)
def model_code_digest() -> str:
    """Hash of the files a fit's result depends on: everything under the Stan folder (the
    programs, user headers, the front end), the package's top-level modules (estimator,
    inference, toolchain), the model families and the LSTM baseline."""
    from .. import toolchain

    root = Path(__file__).resolve().parent.parent
    files = sorted(p for p in Path(toolchain.stan_dir()).rglob("*") if p.is_file())
    frontend = getattr(toolchain, "_frontend_source", None)
    if frontend is not None:
        files.append(Path(frontend()))
    files += sorted(root.glob("*.py")) + sorted((root / "baselines").glob("*.py"))
    files.append(root / "evaluation" / "families.py")
    h = hashlib.sha256()
    for f in files:
        if f.suffix in (".pyc", ".o", ".a", ".so") or not f.is_file():
            continue
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def array_digest(arrays) -> str:
    """Hash of the values of a sequence of arrays (shapes included), each value rounded to
    float32, so that the last bits of a float64 computation (which can differ between
    machines' maths libraries) do not make a record stale; NaN hashes as NaN."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64).astype(np.float32))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def fingerprint(*, version: str, sequence_ids: list[str], protocol: dict, model: str,
                feature_set: str, feature_columns: list[str],
                feature_values: str | None = None, code: str | None = None) -> Fingerprint:
    """Hash of what a system's results depend on (see the module docstring);
    ``feature_values`` (:func:`array_digest` of what the fits read) and ``code``
    (:func:`model_code_digest`) are parts only when given."""
    doc = {"record": RECORD_VERSION, "version": version, "ids": list(sequence_ids),
           "protocol": protocol, "model": model, "feature_set": feature_set,
           "columns": list(feature_columns)}
    if feature_values is not None:
        doc["feature_values"] = feature_values
    if code is not None:
        doc["code"] = code
    doc = json.loads(json.dumps(doc, sort_keys=True))   # the parts as a record stores them
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
    return Fingerprint(digest, doc)


_PART_NAMES = {"record": "record format", "version": "package version",
               "ids": "sequence ids", "model": "model family", "feature_set": "feature set",
               "columns": "feature columns", "feature_values": "feature values",
               "code": "model code"}


def differing_parts(stored: dict, current: dict) -> list[str]:
    """Human-readable names of the fingerprint parts that differ (protocol per setting)."""
    out = []
    for key in sorted(set(stored) | set(current)):
        a, b = stored.get(key), current.get(key)
        if a == b:
            continue
        if key == "protocol" and isinstance(a, dict) and isinstance(b, dict):
            for sub in sorted(set(a) | set(b)):
                if a.get(sub) != b.get(sub):
                    out.append(f"protocol setting {sub!r} ({a.get(sub)!r} in the record, "
                               f"{b.get(sub)!r} now)")
        elif key == "ids" and isinstance(a, list) and isinstance(b, list):
            gone, new = sorted(set(a) - set(b)), sorted(set(b) - set(a))
            out.append(f"sequence ids ({len(a)} in the record, {len(b)} now; only in the "
                       f"record: {gone[:3]}, only now: {new[:3]})" if gone or new else
                       "sequence ids (same ids, other order)")
        elif isinstance(a, (str, int, float)) and isinstance(b, (str, int, float)):
            out.append(f"{_PART_NAMES.get(key, key)} ({a!r} in the record, {b!r} now)")
        else:
            out.append(_PART_NAMES.get(key, key))
    return out


def remove_stale_temporaries(out: str | os.PathLike) -> list[Path]:
    """Delete the hidden temporary files (``.NAME.*.tmp``) a killed run left in ``out``
    and ``out/systems``; returns them."""
    removed = []
    for folder in (Path(out), Path(out) / "systems"):
        if folder.is_dir():
            for p in folder.glob(".*.tmp"):
                if p.is_file():
                    p.unlink(missing_ok=True)
                    removed.append(p)
    if removed:
        logger.warning("removed %d temporary file(s) left by an interrupted run in %s",
                       len(removed), out)
    return removed


def record_path(out: str | os.PathLike, name: str) -> Path:
    """``<out>/systems/<name>.json`` with '+' spelled '_' (file-system friendly)."""
    return Path(out) / "systems" / f"{name.replace('+', '_')}.json"


def save_record(out: str | os.PathLike, name: str, key: str, entry: dict,
                scored: ScoredSequences, run: dict) -> Path:
    """Write one system's record (entry, predictions, run details).

    Predictions are kept at full precision (JSON floats read back bit for bit), so a report
    built from reused records is identical to the one of an uninterrupted run (rounding
    them moved the simulator's analysis, computed from the predictions, by ~1e-7)."""
    payload = {
        "record": RECORD_VERSION, "system": name, "fingerprint": str(key),
        "fingerprint_parts": getattr(key, "parts", None), "run": run,
        "entry": entry,
        "scored": {"classes": [int(c) for c in scored.classes], "types": list(scored.types),
                   "events": [int(e) for e in scored.events], "ids": list(scored.ids),
                   "fps": float(scored.fps),
                   "proba": [np.asarray(p, dtype=float).tolist()
                             for p in scored.proba]},
    }
    return write_json_atomic(record_path(out, name), payload)


def load_record(out: str | os.PathLike, name: str, key: str
                ) -> tuple[dict, ScoredSequences, dict] | None:
    """(entry, scored, run) of a matching record, or None when there is none.

    A record that exists but cannot be read raises ValueError naming the file; one made
    with another fingerprint raises :class:`RecordMismatch` naming the parts that differ."""
    path = record_path(out, name)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
        if doc.get("fingerprint") != key:
            stored, current = doc.get("fingerprint_parts"), getattr(key, "parts", None)
            what = (", ".join(differing_parts(stored, current))
                    if isinstance(stored, dict) and isinstance(current, dict) else
                    f"fingerprint {doc.get('fingerprint')} in the record, {key} now (the "
                    "record does not list its parts)")
            raise RecordMismatch(f"{path} was made with other code, data or settings: "
                                 f"{what}. Run without --resume (or with another --out) to "
                                 "refit it, or delete the record")
        s = doc["scored"]
        scored = ScoredSequences([np.asarray(p, dtype=float) for p in s["proba"]],
                                 s["classes"], s["types"], s["events"], s["ids"], s["fps"])
        return doc["entry"], scored, doc.get("run", {})
    except RecordMismatch:
        raise
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{path}: not a readable system record ({exc}); delete it to "
                         "refit") from exc


__all__ = ["Fingerprint", "RecordMismatch", "differing_parts", "fingerprint", "load_record",
           "record_path", "remove_stale_temporaries", "save_record"]
