"""Per-frame inputs of the benchmark's samples: the benchmark's own and ours.

- ``box+speed``: what the benchmark's non-visual models see (15 frames x 5: the box minus
  the window's first box, and the JAAD ego action code; :func:`.samples.benchmark_inputs`).
- ``mtn``, ``mtn+veh``: this project's feature sets (:mod:`pystanfldcrf.features`)
  computed from the 16 observed frames of each sample *only* - nothing before the window
  and nothing after it (the Kalman smoother runs on the window), so our systems observe
  exactly what the benchmark's do. The camera is the approximate JAAD camera of
  :mod:`..jaad.camera`; the ego context is JAAD's five ego-vehicle actions of the window's
  frames as annotated, one-hot (``ego_encoding="actions"``: the information of the
  benchmark's own speed input). Feature version 1 imputed decelerating / accelerating from
  the nearest speed-labelled frame of the clip, which could lie after the window: the
  features read the car's future. The motion fit spans
  :data:`MOTION_TAU` = 10 frames (1/3 s at 30 fps).

Computing our features takes tens of milliseconds per sample; :func:`sample_features`
splits the work into chunks that an executor (:mod:`..evaluation.executors`) can run in
parallel or on a cluster, and caches the result as ``.npz`` keyed by a hash of the samples.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pystanfldcrf.atomic import atomic_open
from pystanfldcrf.experiments.jaad.loader import JAADAnnotations

from .samples import BenchmarkSamples, benchmark_inputs

logger = logging.getLogger(__name__)

INPUT_SETS = ("box+speed", "mtn", "mtn+veh")
MOTION_TAU = 10
FEATURE_VERSION = 2  # 2: ego actions as annotated (1 read later frames' labels)
CHUNK = 400


def _window_features(boxes: np.ndarray, frames: np.ndarray, ego: list, size: tuple[int, int],
                     ) -> tuple[np.ndarray, list[str]]:
    from pystanfldcrf.experiments.jaad.camera import approximate_camera
    from pystanfldcrf.features import feature_columns, track_features

    table = track_features(boxes, camera=approximate_camera(*size), ego_labels=ego,
                           ego_encoding="actions", frame_ids=frames, tau=MOTION_TAU)
    cols = feature_columns("mtn+veh", table.columns)
    return table[cols].to_numpy(dtype=float), cols


def feature_chunk(boxes: np.ndarray, frames: np.ndarray, egos: list[list], sizes: list
                  ) -> tuple[np.ndarray, list[str]]:
    """(n, 16, D) mtn+veh features of a chunk of windows (runs in a worker)."""
    out, cols = [], []
    for b, f, e, s in zip(boxes, frames, egos, sizes, strict=True):
        x, cols = _window_features(b, f, e, s)
        out.append(x)
    return np.asarray(out, dtype=float), cols


def _ego_labels(ann: JAADAnnotations) -> dict[str, dict[int, Any]]:
    """JAAD's ego-vehicle action per frame of every clip, as annotated."""
    return {str(v): g.set_index("frame")["action"].to_dict()
            for v, g in ann.vehicle.groupby("video")}


def _key(samples: BenchmarkSamples) -> str:
    h = hashlib.sha256(f"v{FEATURE_VERSION}|tau{MOTION_TAU}|{samples.subset}|{samples.split}"
                       .encode())
    h.update(np.ascontiguousarray(samples.frames).tobytes())
    h.update(np.ascontiguousarray(samples.boxes).tobytes())
    h.update("|".join(samples.video).encode())
    return h.hexdigest()[:20]


def our_features(ann: JAADAnnotations, samples: BenchmarkSamples, executor=None,
                 cache_dir: str | os.PathLike | None = None,
                 progress: Callable[[int], Any] | None = None
                 ) -> tuple[np.ndarray, list[str]]:
    """(N, 16, D) mtn+veh features of every sample and the column names (cached)."""
    from pystanfldcrf.evaluation.executors import InlineExecutor, run_tasks

    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / f"features-{samples.subset}-{samples.split}-{_key(samples)}.npz"
        if cache.exists():
            with np.load(cache, allow_pickle=False) as z:
                return z["x"], [str(c) for c in z["cols"]]
    ego = _ego_labels(ann)
    size = {str(r.video): (int(r.width), int(r.height)) for r in ann.videos.itertuples()}
    egos = [[ego[v].get(int(f)) for f in fr] for v, fr in zip(samples.video, samples.frames,
                                                              strict=True)]
    sizes = [size[v] for v in samples.video]
    n = len(samples)
    chunks = [(i, min(n, i + CHUNK)) for i in range(0, n, CHUNK)]
    done: dict = {}

    def start(chunk):
        a, b = chunk
        return feature_chunk, (samples.boxes[a:b], samples.frames[a:b], egos[a:b],
                               sizes[a:b]), a

    def finish(a, result):
        done[a] = result()

    run_tasks(executor or InlineExecutor(), deque(chunks), start, finish,
              progress(len(chunks)) if progress else None)
    if n == 0:
        return np.zeros((0, samples.boxes.shape[1], 0)), []
    x = np.concatenate([done[a][0] for a, _ in chunks])
    cols = done[0][1]
    if not np.isfinite(x).all():
        bad = np.flatnonzero(~np.isfinite(x).all(axis=(1, 2)))
        raise ValueError(f"non-finite features in {len(bad)} samples, first "
                         f"{samples.video[bad[0]]}/{samples.track[bad[0]]}")
    if cache is not None:
        with atomic_open(cache, "wb", make_parents=True) as fh:
            np.savez(fh, x=x, cols=np.asarray(cols))
    return x, cols


def select_inputs(input_set: str, samples: BenchmarkSamples, ours: np.ndarray | None,
                  cols: list[str]) -> list[np.ndarray]:
    """The per-sample (T, D) arrays of ``input_set`` (see the module docstring)."""
    if input_set == "box+speed":
        return list(benchmark_inputs(samples))
    if input_set not in INPUT_SETS:
        raise ValueError(f"input set {input_set!r}: expected one of {INPUT_SETS}")
    if ours is None:
        raise ValueError(f"input set {input_set!r} needs our features (our_features)")
    from pystanfldcrf.features import feature_columns

    keep = [cols.index(c) for c in feature_columns(input_set, cols)]
    return [np.ascontiguousarray(x[:, keep]) for x in ours]


__all__ = ["INPUT_SETS", "MOTION_TAU", "feature_chunk", "our_features", "select_inputs"]
