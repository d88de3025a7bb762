"""Per-system run records of the JAAD reproduction, so a long run can be made in pieces.

After each system the CLI writes ``<out>/systems/<system>.json`` (atomically): the
system's results.json entry plus its outer-test predictions (what the plots and failed
cases are drawn from) and a *fingerprint* of everything the numbers depend on that the
CLI can see - package version, sequence ids, protocol (folds, seed, quick), model family
and feature columns. ``pystanfldcrf reproduce jaad --resume`` reuses a record whose
fingerprint matches instead of refitting, so the report of every system can be rebuilt
from runs made one system at a time; each record keeps the command and date of its run.
Code changes that leave the version unchanged are not detected: delete ``systems/`` (or
run without ``--resume``) after changing the models or features.
"""

from __future__ import annotations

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


def fingerprint(*, version: str, sequence_ids: list[str], protocol: dict, model: str,
                feature_set: str, feature_columns: list[str]) -> str:
    """Hash of what a system's results depend on (see the module docstring)."""
    doc = {"record": RECORD_VERSION, "version": version, "ids": list(sequence_ids),
           "protocol": protocol, "model": model, "feature_set": feature_set,
           "columns": list(feature_columns)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def record_path(out: str | os.PathLike, name: str) -> Path:
    """``<out>/systems/<name>.json`` with '+' spelled '_' (file-system friendly)."""
    return Path(out) / "systems" / f"{name.replace('+', '_')}.json"


def save_record(out: str | os.PathLike, name: str, key: str, entry: dict,
                scored: ScoredSequences, run: dict) -> Path:
    """Write one system's record (entry, predictions rounded to 1e-6, run details)."""
    payload = {
        "record": RECORD_VERSION, "system": name, "fingerprint": key, "run": run,
        "entry": entry,
        "scored": {"classes": [int(c) for c in scored.classes], "types": list(scored.types),
                   "events": [int(e) for e in scored.events], "ids": list(scored.ids),
                   "fps": float(scored.fps),
                   "proba": [np.round(np.asarray(p, dtype=float), 6).tolist()
                             for p in scored.proba]},
    }
    return write_json_atomic(record_path(out, name), payload)


def load_record(out: str | os.PathLike, name: str, key: str
                ) -> tuple[dict, ScoredSequences, dict] | None:
    """(entry, scored, run) of a matching record, or None (missing or other fingerprint).

    A record that exists but cannot be read raises ValueError naming the file."""
    path = record_path(out, name)
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
        if doc.get("fingerprint") != key:
            logger.info("%s: fingerprint %s != %s, refitting", path, doc.get("fingerprint"),
                        key)
            return None
        s = doc["scored"]
        scored = ScoredSequences([np.asarray(p, dtype=float) for p in s["proba"]],
                                 s["classes"], s["types"], s["events"], s["ids"], s["fps"])
        return doc["entry"], scored, doc.get("run", {})
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable system record ({exc}); delete it to "
                         "refit") from exc


__all__ = ["fingerprint", "load_record", "record_path", "save_record"]
