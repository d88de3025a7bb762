"""A model family whose every fit is kept on disk, so a long protocol run resumes per fit.

:class:`CachedFamily` wraps any family of :func:`pystanfldcrf.evaluation.run_nested_cv`.
Each ``fit_predict`` result is stored under ``cache_dir`` as ``<key>.npz`` (probabilities
as float arrays, the rest as JSON bytes; read with ``allow_pickle=False``), the key a hash
of the family's name and options, the setting, the seed, the exact training and
evaluation data and the code a fit runs (:func:`..evaluation.records.model_code_digest`:
the Stan programs, the C++ front end and the estimator modules), so a fit made by other
code is never reused.
Rerunning the same protocol then takes finished fits from the cache and fits only the
missing ones; results are identical (a fit is deterministic given its
inputs and seed, and reused ones are the stored results bit for bit).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from pystanfldcrf.atomic import atomic_open
from pystanfldcrf.evaluation import FitResult
from pystanfldcrf.evaluation.records import model_code_digest


class CachedFamily:
    """``family`` with its fits stored in ``cache_dir`` (see the module docstring)."""

    def __init__(self, family, cache_dir: str | os.PathLike) -> None:
        self.family = family
        self.name = family.name
        self.cache_dir = str(cache_dir)

    def settings(self, quick: bool) -> list[dict]:
        return self.family.settings(quick)

    def stored(self) -> set[str]:
        """Keys of the fits stored in ``cache_dir`` now (diff two calls around a run to
        count the fits it made; the others it read)."""
        d = Path(self.cache_dir)
        return {f.stem for f in d.glob("*.npz")} if d.is_dir() else set()

    def prepare(self) -> None:
        fn = getattr(self.family, "prepare", None)
        if fn is not None:
            fn()

    def key(self, setting: dict, X_train, y_train, X_eval, seed: int) -> str:
        h = hashlib.sha256()
        options = {k: v for k, v in vars(self.family).items() if not k.startswith("_")}
        h.update(json.dumps({"family": self.name, "options": options, "setting": setting,
                             "seed": int(seed), "code": model_code_digest()},
                            sort_keys=True, default=str).encode())
        for part in (X_train, y_train, X_eval):
            h.update(str(len(part)).encode())
            for a in part:
                a = np.ascontiguousarray(a)
                h.update(str(a.shape).encode() + str(a.dtype).encode())
                h.update(a.tobytes())
        return h.hexdigest()[:24]

    def fit_predict(self, setting: dict, X_train, y_train, X_eval, seed: int) -> FitResult:
        path = Path(self.cache_dir) / f"{self.key(setting, X_train, y_train, X_eval, seed)}.npz"
        if path.exists():
            try:
                return _load(path)
            except (OSError, ValueError, KeyError):
                path.unlink(missing_ok=True)  # damaged (e.g. a killed write): refit
        result = self.family.fit_predict(setting, X_train, y_train, X_eval, seed)
        _save(path, result)
        return result


def _save(path: Path, r: FitResult) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    variants = list(r.proba)
    arrays = {f"p{i}_{j}": np.asarray(p, float) for i, v in enumerate(variants)
              for j, p in enumerate(r.proba[v])}
    meta = {"variants": variants, "n": [len(r.proba[v]) for v in variants],
            "train_seconds": float(r.train_seconds),
            "infer_seconds_per_frame": float(r.infer_seconds_per_frame),
            "classes": [int(c) for c in r.classes], "info": r.info}
    arrays["meta"] = np.frombuffer(json.dumps(meta, default=str).encode(), dtype=np.uint8)
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _load(path: Path) -> FitResult:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        proba = {v: [z[f"p{i}_{j}"] for j in range(n)]
                 for i, (v, n) in enumerate(zip(meta["variants"], meta["n"], strict=True))}
    return FitResult(proba, meta["train_seconds"], meta["infer_seconds_per_frame"],
                     meta["classes"], meta["info"])


__all__ = ["CachedFamily"]
