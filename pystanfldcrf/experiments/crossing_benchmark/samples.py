"""Samples of the JAAD crossing benchmark of Kotseruba, Rasouli & Tsotsos (WACV 2021).

The benchmark ("PedestrianActionBenchmark", with the JAAD repository's data interface)
predicts, from 16 observed frames of a pedestrian, whether the pedestrian crosses 1-2 s
later. Its rules, as its code applies them (constants below, quoted in the report):

1. Splits: the videos of ``split_ids/default/{train,val,test}.txt`` (177 / 29 / 117
   clips), each split's videos in sorted order, each video's tracks sorted by id.
2. Tracks: ids containing "p" (the ``people`` groups) are never used. JAAD_beh
   (``subset="beh"``) keeps the behaviour pedestrians (ids containing "b"); JAAD_all
   (``subset="all"``) also keeps the bystanders (``ped`` tracks, ids without "b").
   A track is the list of its annotated boxes in frame order (all of them: occlusion and
   gaps in the frame numbers are not looked at; windows are positions in that list).
3. Event: a behaviour track ends at its ``crossing_point`` (annotations_attributes),
   inclusive; a track with ``crossing_point == -1`` and every bystander loses its last two
   boxes instead.
4. Label ("crossing"): ``int(crossing > 0)`` of the track's attributes for behaviour
   pedestrians (crossing = -1, "irrelevant", counts as not crossing), 0 for bystanders.
5. Minimum track size: a track shorter than ``OBS_LENGTH + TTE[1]`` = 76 boxes after the
   cut of rule 3 is dropped.
6. Windows: with n boxes, observation windows of ``OBS_LENGTH`` = 16 boxes start at
   positions ``n - 76, n - 76 + step, ..., n - 46`` with ``step = int((1 - OVERLAP) * 16)``
   = 3 (overlap 0.8 for JAAD): 11 samples per track, time to event
   ``n - (start + 16)`` = 60, 57, ..., 30 frames. Every sample has its track's label.
7. Inputs of the benchmark's non-visual models: the box (x1, y1, x2, y2) and the ego
   "speed", which for JAAD is the ego-vehicle action code per frame (stopped 0,
   moving_slow 1, moving_fast 2, decelerating 3, accelerating 4). With
   ``normalize_boxes`` the model sees frames 2..16 of the window: boxes minus the first
   box of the window, the speed codes as they are (:func:`benchmark_inputs`).
8. Class weights of training: negative = n_pos / n, positive = n_neg / n over the
   training samples (:func:`class_weights`).

Frames are native (30 fps; the eight 59.94 fps clips are sampled as the benchmark does,
per annotated box, with the same 16 / 30-60 frame counts).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from pystanfldcrf.experiments.jaad.loader import JAADAnnotations

logger = logging.getLogger(__name__)

OBS_LENGTH = 16
TIME_TO_EVENT = (30, 60)
OVERLAP = 0.8
STEP = max(1, int((1 - OVERLAP) * OBS_LENGTH))
MIN_TRACK_SIZE = OBS_LENGTH + TIME_TO_EVENT[1]
SPLIT_SET = "default"
SPLITS = ("train", "val", "test")
SUBSETS = ("beh", "all")
VEHICLE_CODES = {"stopped": 0, "moving_slow": 1, "moving_fast": 2, "decelerating": 3,
                 "accelerating": 4}


@dataclass
class BenchmarkSamples:
    """The samples of one split and subset, one entry per sample (rule 6).

    boxes: (N, 16, 4) raw boxes; speed: (N, 16) vehicle action codes; frames: (N, 16)
    native frame numbers; label (N,), tte (N,) frames to the event; video / track per
    sample; tracks: the tracks kept (video, track, n boxes, label); dropped: tracks
    dropped as too short.
    """

    split: str
    subset: str
    boxes: np.ndarray
    speed: np.ndarray
    frames: np.ndarray
    label: np.ndarray
    tte: np.ndarray
    video: list[str]
    track: list[str]
    tracks: list[tuple[str, str, int, int]] = field(default_factory=list)
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.label)

    @property
    def counts(self) -> dict[str, int]:
        """Samples and tracks of the split: positives, negatives, tracks kept / dropped."""
        pos = int(np.sum(self.label == 1))
        return {"samples": len(self), "crossing": pos, "not_crossing": len(self) - pos,
                "tracks": len(self.tracks), "tracks_dropped_short": int(self.dropped)}


def track_windows(n_boxes: int) -> list[int]:
    """Start positions of the observation windows of a track of ``n_boxes`` (rule 6);
    empty when the track is shorter than MIN_TRACK_SIZE (rule 5)."""
    if n_boxes < MIN_TRACK_SIZE:
        return []
    first = n_boxes - OBS_LENGTH - TIME_TO_EVENT[1]
    last = n_boxes - OBS_LENGTH - TIME_TO_EVENT[0]
    return list(range(first, last + 1, STEP))


def _vehicle_codes(ann: JAADAnnotations) -> dict[str, dict[int, int]]:
    out: dict[str, dict[int, int]] = {}
    for video, g in ann.vehicle.groupby("video"):
        codes = {}
        for frame, action in zip(g["frame"].to_numpy(), g["action"], strict=True):
            if action not in VEHICLE_CODES:
                raise ValueError(f"annotations_vehicle/{video}_vehicle.xml: frame {frame} has "
                                 f"action {action!r}, expected one of {list(VEHICLE_CODES)}")
            codes[int(frame)] = VEHICLE_CODES[action]
        out[str(video)] = codes
    return out


def build_samples(ann: JAADAnnotations, split: str, subset: str) -> BenchmarkSamples:
    """The benchmark's samples of ``split`` (train / val / test) for ``subset`` (beh /
    all), following the module's rules in order."""
    if split not in SPLITS:
        raise ValueError(f"split {split!r}: expected one of {SPLITS}")
    if subset not in SUBSETS:
        raise ValueError(f"subset {subset!r}: expected one of {SUBSETS}")
    try:
        videos = sorted(ann.splits[SPLIT_SET][split])
    except KeyError:
        raise FileNotFoundError(f"{ann.root}: no split_ids/{SPLIT_SET}/{split}.txt") from None
    attrs = {(str(r.video), str(r.track)): r for r in ann.attributes.itertuples(index=False)}
    vehicle = _vehicle_codes(ann)
    by_track = {key: g for key, g in ann.boxes.groupby(["video", "track"], sort=False)}
    tracks_of: dict[str, list[str]] = {}
    for video, track in by_track:
        tracks_of.setdefault(str(video), []).append(str(track))
    boxes, speed, frames, label, tte, vids, tids, kept = [], [], [], [], [], [], [], []
    dropped = 0
    for video in videos:
        if video not in vehicle:
            raise ValueError(f"{video} (split {split}) has no annotations_vehicle file")
        for track in sorted(tracks_of.get(video, [])):
            if "p" in track or (subset == "beh" and "b" not in track):
                continue
            g = by_track[(video, track)].sort_values("frame")
            frame_ids = g["frame"].to_numpy(dtype=int)
            xyxy = g[["x1", "y1", "x2", "y2"]].to_numpy(dtype=float)
            if "b" in track:
                a = attrs.get((video, track))
                if a is None:
                    raise ValueError(f"{video}: behaviour track {track} has no entry in "
                                     f"annotations_attributes/{video}_attributes.xml")
                event, lab = int(a.crossing_point), int(int(a.crossing) > 0)
            else:
                event, lab = -1, 0
            if event == -1:
                end = len(frame_ids) - 2
            else:
                hits = np.flatnonzero(frame_ids == event)
                if len(hits) == 0:
                    raise ValueError(f"{video}/{track}: crossing_point {event} is not one of "
                                     "the track's annotated frames")
                end = int(hits[0]) + 1
            frame_ids, xyxy = frame_ids[:end], xyxy[:end]
            starts = track_windows(len(frame_ids))
            if not starts:
                dropped += 1
                continue
            codes = vehicle[video]
            try:
                sp = np.array([codes[int(f)] for f in frame_ids], dtype=float)
            except KeyError as exc:
                raise ValueError(f"{video}: no ego-vehicle action for frame {exc.args[0]} "
                                 f"(track {track})") from None
            kept.append((video, track, len(frame_ids), lab))
            for s in starts:
                sl = slice(s, s + OBS_LENGTH)
                boxes.append(xyxy[sl])
                speed.append(sp[sl])
                frames.append(frame_ids[sl])
                label.append(lab)
                tte.append(len(frame_ids) - (s + OBS_LENGTH))
                vids.append(video)
                tids.append(track)
    n = len(label)
    logger.info("benchmark %s/%s: %d samples from %d tracks (%d dropped as short)", subset,
                split, n, len(kept), dropped)
    return BenchmarkSamples(
        split, subset,
        np.asarray(boxes, dtype=float).reshape(n, OBS_LENGTH, 4),
        np.asarray(speed, dtype=float).reshape(n, OBS_LENGTH),
        np.asarray(frames, dtype=int).reshape(n, OBS_LENGTH),
        np.asarray(label, dtype=int), np.asarray(tte, dtype=int), vids, tids, kept, dropped)


def benchmark_inputs(samples: BenchmarkSamples) -> np.ndarray:
    """(N, 15, 5) box + speed inputs as the benchmark feeds them (rule 7): boxes of frames
    2..16 minus the window's first box, then the speed code of frames 2..16."""
    rel = samples.boxes[:, 1:, :] - samples.boxes[:, :1, :]
    return np.concatenate([rel, samples.speed[:, 1:, None]], axis=2)


def class_weights(labels: np.ndarray) -> dict[int, float]:
    """The benchmark's class weights (rule 8): {0: n_pos / n, 1: n_neg / n}."""
    labels = np.asarray(labels)
    n = len(labels)
    if n == 0:
        raise ValueError("class_weights: no training samples")
    pos = int(np.sum(labels == 1))
    return {0: pos / n, 1: (n - pos) / n}


__all__ = ["MIN_TRACK_SIZE", "OBS_LENGTH", "OVERLAP", "SPLITS", "STEP", "SUBSETS",
           "TIME_TO_EVENT", "VEHICLE_CODES", "BenchmarkSamples", "benchmark_inputs",
           "build_samples", "class_weights", "track_windows"]
