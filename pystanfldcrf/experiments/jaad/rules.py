"""JAAD sequences in the paper's four types, at 15 fps, with event instants and labels.

Every rule, in order (constants are module attributes so that reports quote them):

1. Tracks: only behaviour-annotated pedestrians (``label == "pedestrian"``, ids ending in
   "b"). A track covers its first *observed* frame (a box with ``occlusion`` other than
   ``"full"``; :data:`TRACK_START`) to its last annotated frame: an online system cannot
   track a pedestrian it has not seen yet, and the frames before the first sighting would
   have to repeat a later box. Frames missing inside that range (12 tracks have gaps) are
   *unobserved*: no box (the feature code fills them from earlier frames,
   ``jaad.features.GAP_FILL``), tags carried forward from the last annotated frame. Frames
   with ``occlusion == "full"`` are also unobserved. A track with no observed frame gives
   no sequence. ``"annotated"`` (of :data:`TRACK_STARTS`, for the diagnostics study's
   ``--track-start``) starts at the first annotated frame instead, fully occluded or not.
2. Flicker smoothing (native frame rate, separately for ``action`` and ``cross``): a run
   of equal tags shorter than :data:`MIN_RUN_S` seconds (0.25 s = 8 frames at 30 fps,
   15 at 59.94 fps) is absorbed into the preceding run (the first run of a track into the
   following one); repeated, shortest runs first, until every run is long enough or the
   track has one run.
3. Events and types, from the smoothed runs of ``action`` (walking / standing):
   - crossing: inside one walking run, the first frame tagged ``crossing`` preceded by a
     ``not-crossing`` frame of the same run; event = that frame (the crossing instant);
     segment = the walking run;
   - stopping: a walking run followed by a standing run, ``not-crossing`` on every frame of
     both; event = the first standing frame (the stopping instant); segment = both runs;
   - starting: a standing run (``not-crossing`` throughout) followed by a walking run with
     at least one ``crossing`` frame; event = the first walking frame (the starting
     instant); segment = both runs;
   - standing: a track with a single standing run, ``not-crossing`` throughout; event =
     the critical point (rule 5); segment = the track.
   A walk-stop-walk track therefore gives a stopping and a starting sequence (when both
   qualify).
4. Sampling to 15 fps: every ``step``-th native frame (step 2 at 30 / 29.97 fps, 4 at
   59.94 fps), in phase with the event so the event is a sampled frame. A sequence is its
   whole segment (the motion-state runs that define its type: the walking run of a
   crossing, the walking + standing runs of a stopping, the standing + walking runs of a
   starting, the whole track of a standing pedestrian), as long as the track allows
   around the event, except the track's first :data:`MIN_HISTORY` sampled frames: the
   motion features use a window of :data:`FEATURE_WINDOW` frames (tau = 10), so from the
   track's 10th sampled frame on every frame has its full window (features are computed
   on the whole track and then cut, so a sequence that starts later still has its
   history; the online predictors filter through that history from the track's first
   frame without scoring it, :data:`.features.FILTER_FROM`). Eligibility: the event frame
   lies in that range; there is no other minimum before or after the event (the paper uses
   sequences with 1.2 s of history and its windows pool the frames each sequence has;
   :func:`crop`).
5. Standing critical point: pedestrian depth d_t = fy * 1.7 m / box height (the approximate
   camera of :mod:`.camera`), ego speed v_t from the vehicle action (stopped 0,
   moving_slow 4 m/s, moving_fast 10 m/s; decelerating / accelerating take the nearest
   frame *of the clip* with one of those three labels (:func:`clip_ego_velocity`; the
   same labels feed the ego_vel feature), 4 m/s when a clip has none); time to reach
   d_t / v_t. The critical point is the first sampled frame of the sequence's range
   (rule 4) whose time to reach is at most :data:`CRITICAL_TTR_S` (3 s): the moment a
   pedestrian who meant to cross in front of the car would have to go. If there is none,
   the frame of smallest depth in that range.
6. Draws: ``paper`` always takes the five sequences the paper names
   (:data:`PAPER_NAMED`, its failed cases), then draws the rest of the paper's counts
   (:data:`PAPER_COUNTS`) with one ``numpy.random.default_rng(seed)``, type after type in
   the order of SEQUENCE_TYPES, each from that type's other eligible sequences sorted by id
   ("video/track/type@frame"); all of them if fewer are eligible (logged). ``all`` keeps
   every eligible sequence.

Training labels (:func:`..evaluation.labels.training_labels`, shared with the simulated
experiment; here pred_ahead = :data:`PRED_AHEAD` = 20 frames = 1.33 s): crossing all
CROSSING; standing all NOT_CROSSING; stopping CROSSING before ``event - pred_ahead`` and
NOT_CROSSING from it on; starting NOT_CROSSING before ``event - pred_ahead`` and CROSSING
from it on. Evaluation labels: the type's appropriate class (:mod:`..evaluation.labels`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pystanfldcrf.evaluation.labels import SEQUENCE_TYPES, training_labels

from .camera import approximate_camera
from .loader import JAADAnnotations

logger = logging.getLogger(__name__)

TARGET_FPS = 15.0
MIN_RUN_S = 0.25
FEATURE_WINDOW = 10   # tau of the motion features (frames of one fit window)
MIN_HISTORY = FEATURE_WINDOW - 1  # sampled track frames before a sequence's first frame
PRED_AHEAD = 20   # 1.33 s at 15 fps
CRITICAL_TTR_S = 3.0
PERSON_HEIGHT_M = 1.7
#: where a track starts: "observed" (its first frame with a box that is not fully occluded:
#: online) or "annotated" (its first annotated frame: the frames up to the first sighting
#: then repeat the first observed box, a later frame's, so it is not online)
TRACK_START = "observed"
TRACK_STARTS = ("observed", "annotated")
EGO_SPEED_MPS = {"stopped": 0.0, "moving_slow": 4.0, "moving_fast": 10.0}
PAPER_COUNTS = {"crossing": 45, "stopping": 20, "starting": 40, "standing": 15}
#: the JAAD sequences the paper names (its failed cases), by the paper's JAAD 1.0 id:
#: (video, JAAD 2.0 track, type in the paper, what the paper says about it)
PAPER_NAMED: dict[str, tuple[str, str, str, str]] = {
    "0161_1": ("video_0161", "0_161_1091b", "crossing",
               "a failed crossing case; 1.3 s of history before the crossing instant"),
    "0177_2": ("video_0177", "0_177_1263b", "crossing", "a failed crossing case"),
    "0334_2": ("video_0334", "0_334_2612b", "stopping",
               "a stop followed by a start: the stopping probability falls below 0.5 after "
               "the -1 s mark because the pedestrian starts again"),
    "0336_1": ("video_0336", "0_336_2630b", "stopping",
               "a failed stopping case; 1.2 s of history before the stopping instant "
               "(all stopping sequences correct at the latest 0.75 s after the stop)"),
    "0208_2": ("video_0208", "0_208_1497b", "standing",
               "the failed standing case (standing 93 % correct around and after the "
               "critical point, one of 15 failed)"),
}


def runs(values) -> list[tuple[object, int, int]]:
    """Maximal runs of equal values as (value, start, stop) with stop exclusive."""
    values = list(values)
    out = []
    start = 0
    for i in range(1, len(values) + 1):
        if i == len(values) or values[i] != values[start]:
            out.append((values[start], start, i))
            start = i
    return out


def smooth_flickers(values, min_run: int) -> np.ndarray:
    """Absorb runs shorter than ``min_run`` frames into a neighbour (rule 2)."""
    vals = np.asarray(list(values), dtype=object)
    if min_run <= 1 or len(vals) == 0:
        return vals
    while True:
        rs = runs(vals)
        short = [(stop - start, k) for k, (_, start, stop) in enumerate(rs)
                 if stop - start < min_run]
        if len(rs) == 1 or not short:
            return vals
        _, k = min(short)
        _, start, stop = rs[k]
        vals[start:stop] = rs[k - 1][0] if k > 0 else rs[k + 1][0]


@dataclass(frozen=True)
class Candidate:
    """An event found in one track (native frame indices relative to the track start)."""

    type: str
    event: int
    seg_start: int
    seg_stop: int   # exclusive


def find_events(action, cross) -> list[Candidate]:
    """Candidates of rule 3 from smoothed per-frame ``action`` and ``cross`` tags."""
    action = np.asarray(list(action), dtype=object)
    cross = np.asarray(list(cross), dtype=object)
    if len(action) != len(cross):
        raise ValueError(f"action ({len(action)}) and cross ({len(cross)}) differ in length")
    rs = runs(action)
    out = []
    for k, (val, start, stop) in enumerate(rs):
        seg = cross[start:stop]
        if val == "walking":
            crossing = seg == "crossing"
            onsets = np.flatnonzero(crossing[1:] & ~crossing[:-1]) + 1
            if onsets.size:
                out.append(Candidate("crossing", start + int(onsets[0]), start, stop))
        if k + 1 < len(rs):
            nval, nstart, nstop = rs[k + 1]
            nseg = cross[nstart:nstop]
            if val == "walking" and nval == "standing" and (seg == "not-crossing").all() \
                    and (nseg == "not-crossing").all():
                out.append(Candidate("stopping", nstart, start, nstop))
            if val == "standing" and nval == "walking" and (seg == "not-crossing").all() \
                    and (nseg == "crossing").any():
                out.append(Candidate("starting", nstart, start, nstop))
    if len(rs) == 1 and rs[0][0] == "standing" and (cross == "not-crossing").all():
        out.append(Candidate("standing", -1, 0, len(action)))
    return out


def ego_speed(actions) -> np.ndarray:
    """Nominal ego speed (m/s) per frame (rule 5): stopped / moving_slow / moving_fast,
    the others take the nearest labelled frame, 4 m/s without any."""
    acts = list(actions)
    known = np.array([EGO_SPEED_MPS.get(a, np.nan) if isinstance(a, str) else np.nan
                      for a in acts], dtype=float)
    idx = np.flatnonzero(~np.isnan(known))
    if idx.size == 0:
        return np.full(len(acts), EGO_SPEED_MPS["moving_slow"])
    t = np.arange(len(acts))
    pos = np.clip(np.searchsorted(idx, t), 1, max(1, idx.size - 1)) if idx.size > 1 else None
    if pos is None:
        return np.full(len(acts), known[idx[0]])
    left, right = idx[pos - 1], idx[pos]
    nearest = np.where(np.abs(t - left) <= np.abs(right - t), left, right)
    nearest = np.where(t <= idx[0], idx[0], np.where(t >= idx[-1], idx[-1], nearest))
    return known[nearest]


def clip_ego_velocity(vehicle: pd.DataFrame, direction: str = "nearest") -> pd.Series:
    """Ego velocity label per native frame of one clip (index: frame): JAAD's
    decelerating / accelerating frames take the nearest frame of the *clip* labelled
    stopped / moving_slow / moving_fast (earlier on ties; the features library's rule,
    applied over the whole clip rather than the track, since many tracks see only
    acceleration labels); None if the clip has no such frame (1 of 346 clips). With
    ``direction="previous"``, the last such frame at or before it (online-valid; None before
    the clip's first)."""
    from pystanfldcrf.features import impute_ego_velocity

    v = vehicle.sort_values("frame")
    known = v["action"].isin(list(EGO_SPEED_MPS))
    if not known.any():
        return pd.Series([None] * len(v), index=v["frame"].to_numpy(), dtype=object)
    return pd.Series(impute_ego_velocity(v["action"].tolist(), direction),
                     index=v["frame"].to_numpy(),
                     dtype=object)


def critical_point(depth: np.ndarray, speed: np.ndarray, lo: int, hi: int,
                   fps: float = TARGET_FPS) -> int:
    """Rule 5 over sampled frames lo..hi (inclusive); depth NaN where unobserved."""
    if hi < lo:
        raise ValueError(f"no frame leaves the required margins (lo={lo}, hi={hi})")
    d = np.asarray(depth, dtype=float)[lo:hi + 1]
    v = np.asarray(speed, dtype=float)[lo:hi + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ttr = np.where(v > 0, d / v, np.inf)
    hit = np.flatnonzero(ttr <= CRITICAL_TTR_S)
    if hit.size:
        return lo + int(hit[0])
    if np.all(np.isnan(d)):
        return lo
    return lo + int(np.nanargmin(d))


@dataclass
class JAADSequence:
    """One evaluated sequence at 15 fps, plus the sampled track it was cut from.

    ``track_*`` arrays cover the whole track sampled in phase with the event;
    ``start:stop`` is the sequence inside it and ``event`` the event index in the sequence.
    """

    id: str
    video: str
    track: str
    type: str
    event: int
    start: int
    stop: int
    track_frames: np.ndarray         # native frame numbers
    track_boxes: np.ndarray          # (N, 4), NaN where unobserved
    track_observed: np.ndarray       # (N,) bool
    track_ego: list                  # ego velocity label per sampled frame (clip-imputed)
    track_traffic: pd.DataFrame      # traffic rows per sampled frame
    image_size: tuple[int, int]      # (width, height)
    native_fps: float
    info: dict = field(default_factory=dict)
    #: JAAD's own ego-vehicle action per sampled frame (stopped, moving_slow, moving_fast,
    #: decelerating, accelerating; None where the clip has no label), not imputed
    track_ego_actions: list | None = None
    #: ego velocity label per sampled frame, imputed from the clip's last speed-labelled
    #: frame at or before it (online-valid; None before the clip's first)
    track_ego_previous: list | None = None

    @property
    def n_frames(self) -> int:
        return self.stop - self.start

    @property
    def frames(self) -> np.ndarray:
        return self.track_frames[self.start:self.stop]

    def labels(self, pred_ahead: int = PRED_AHEAD) -> np.ndarray:
        return training_labels(self.type, self.n_frames, self.event, pred_ahead)


def crop(event: int, seg_start: int, seg_stop: int, min_history: int = MIN_HISTORY
         ) -> tuple[int, int] | None:
    """Sampled-index range (start, stop) of a sequence (rule 4): the segment
    [seg_start, seg_stop) without the track's first ``min_history`` frames; None if the
    event falls outside it."""
    start = max(int(seg_start), int(min_history))
    if not start <= event < seg_stop:
        return None
    return start, int(seg_stop)


def _track_table(boxes: pd.DataFrame, first: int, last: int) -> pd.DataFrame:
    t = boxes.set_index("frame").reindex(range(first, last + 1))
    t["observed"] = _observed(t)
    for c in ("action", "cross"):
        t[c] = t[c].ffill().bfill()
    t.loc[~t["observed"], ["x1", "y1", "x2", "y2"]] = np.nan
    return t


def _observed(boxes: pd.DataFrame) -> pd.Series:
    """Per annotated frame: a box that is not fully occluded."""
    return boxes["x1"].notna() & (boxes["occlusion"] != "full")


def build_sequences(ann: JAADAnnotations, camera_fy=None, track_start: str | None = None
                    ) -> tuple[list[JAADSequence], dict]:
    """Every eligible sequence (rules 1-5) and the candidate / eligible counts per type
    (and ``counts["late_tracks"]``: tracks whose first annotated frame is fully occluded,
    cut to their first observed one).

    camera_fy: callable (width, height) -> focal length in pixels for rule 5 (default: the
    approximate camera of :mod:`.camera`). track_start: rule 1's start of a track
    (default :data:`TRACK_START`).
    """
    track_start = TRACK_START if track_start is None else track_start
    if track_start not in TRACK_STARTS:
        raise ValueError(f"track_start must be one of {TRACK_STARTS}, got {track_start!r}")
    if camera_fy is None:
        def camera_fy(w, h):
            return approximate_camera(w, h).fy
    videos = ann.videos.set_index("video")
    direction = ({(r.video, r.track): r.motion_direction
                  for r in ann.attributes.itertuples(index=False)}
                 if {"video", "track", "motion_direction"} <= set(ann.attributes.columns)
                 else {})
    # per clip, its ego labels by native frame: nearest-imputed, previous-imputed, annotated
    clip_ego = {v: (clip_ego_velocity(g), clip_ego_velocity(g, "previous"),
                    g.set_index("frame")["action"]) for v, g in ann.vehicle.groupby("video")}
    traf = {v: g.set_index("frame") for v, g in ann.traffic.groupby("video")}
    beh = ann.boxes[ann.boxes["label"] == "pedestrian"]
    counts = {"candidates": dict.fromkeys(SEQUENCE_TYPES, 0),
              "eligible": dict.fromkeys(SEQUENCE_TYPES, 0), "tracks": 0, "late_tracks": 0}
    out: list[JAADSequence] = []
    for (video, track), g in beh.groupby(["video", "track"], sort=True):
        counts["tracks"] += 1
        if track_start == "observed":
            seen = _observed(g)
            if not seen.any():
                continue
            first_seen = int(g.loc[seen, "frame"].min())
            if first_seen > int(g["frame"].min()):
                counts["late_tracks"] += 1
                g = g[g["frame"] >= first_seen]
        vinfo = videos.loc[video]
        fps = float(vinfo["fps"])
        step = 4 if fps > 45 else 2
        first, last = int(g["frame"].min()), int(g["frame"].max())
        tt = _track_table(g, first, last)
        min_run = int(round(MIN_RUN_S * fps))
        action = smooth_flickers(tt["action"].to_numpy(), min_run)
        cross = smooth_flickers(tt["cross"].to_numpy(), min_run)
        for cand in find_events(action, cross):
            counts["candidates"][cand.type] += 1
            phase = (first + cand.event) % step if cand.event >= 0 else first % step
            native = np.arange(first, last + 1)
            keep = native[(native % step) == phase]
            idx = keep - first
            seg = np.flatnonzero((idx >= cand.seg_start) & (idx < cand.seg_stop))
            ego, prev, acts = ([labels.get(int(f)) for f in keep] for labels in
                               clip_ego.get(video, ({}, {}, {})))
            if cand.type == "standing":
                boxes = tt[["x1", "y1", "x2", "y2"]].to_numpy()[idx]
                height = boxes[:, 3] - boxes[:, 1]
                fy = camera_fy(int(vinfo["width"]), int(vinfo["height"]))
                with np.errstate(divide="ignore", invalid="ignore"):
                    depth = np.where(height > 0, fy * PERSON_HEIGHT_M / height, np.nan)
                lo, hi = max(int(seg[0]), MIN_HISTORY), int(seg[-1])
                if hi < lo:
                    continue
                ev_s = critical_point(depth, ego_speed(ego), lo, hi)
            else:
                hits = np.flatnonzero(idx == cand.event)
                ev_s = int(hits[0])
            c = crop(ev_s, int(seg[0]), int(seg[-1]) + 1)
            if c is None:
                continue
            counts["eligible"][cand.type] += 1
            tf = traf.get(video)
            traffic = (tf.reindex(keep).reset_index(drop=True) if tf is not None
                       else pd.DataFrame(index=range(len(keep))))
            out.append(JAADSequence(
                id=f"{video}/{track}/{cand.type}@{int(keep[ev_s])}", video=video, track=track,
                type=cand.type, event=ev_s - c[0], start=c[0], stop=c[1], track_frames=keep,
                track_boxes=tt[["x1", "y1", "x2", "y2"]].to_numpy()[idx],
                track_observed=tt["observed"].to_numpy(dtype=bool)[idx], track_ego=ego,
                track_traffic=traffic, image_size=(int(vinfo["width"]), int(vinfo["height"])),
                native_fps=fps, info={"event_native_frame": int(keep[ev_s]),
                                      "motion_direction": direction.get((video, track))},
                track_ego_actions=acts, track_ego_previous=prev))
    if track_start == "observed":
        logger.info("%d of %d tracks start fully occluded: cut to their first observed "
                    "frame", counts["late_tracks"], counts["tracks"])
    return out, counts


def named_sequences(sequences: list[JAADSequence]) -> dict[str, JAADSequence | None]:
    """The sequences of :data:`PAPER_NAMED` (paper id -> sequence of that track and type, or
    None if it is not eligible)."""
    out: dict[str, JAADSequence | None] = {}
    for pid, (video, track, typ, _) in PAPER_NAMED.items():
        hits = sorted((s for s in sequences
                       if s.video == video and s.track == track and s.type == typ),
                      key=lambda s: s.id)
        out[pid] = hits[0] if hits else None
    return out


def select_sequences(sequences: list[JAADSequence], mode: str = "paper", seed: int = 0
                     ) -> list[JAADSequence]:
    """``mode="paper"``: the paper's named sequences plus a seeded draw of the rest of
    :data:`PAPER_COUNTS` per type (rule 6); ``"all"``: all."""
    if mode == "all":
        return list(sequences)
    if mode != "paper":
        raise ValueError(f"sequences must be 'paper' or 'all', got {mode!r}")
    named = named_sequences(sequences)
    for pid, seq in named.items():
        if seq is None:
            logger.warning("the paper's sequence %s (%s) is not eligible", pid,
                           "/".join(PAPER_NAMED[pid][:2]))
    forced = {s.id: s for s in named.values() if s is not None}
    rng = np.random.default_rng(seed)
    chosen = []
    for typ in SEQUENCE_TYPES:
        must = sorted((s for s in forced.values() if s.type == typ), key=lambda s: s.id)
        pool = sorted((s for s in sequences if s.type == typ and s.id not in forced),
                      key=lambda s: s.id)
        n = max(PAPER_COUNTS[typ] - len(must), 0)
        if len(pool) < n:
            logger.warning("only %d eligible %s sequences (paper: %d); using all of them",
                           len(pool) + len(must), typ, PAPER_COUNTS[typ])
            picked = pool
        else:
            picked = [pool[i] for i in sorted(rng.choice(len(pool), size=n, replace=False))]
        chosen.extend(sorted(must + picked, key=lambda s: s.id))
    return chosen


def type_counts(sequences: list[JAADSequence]) -> dict[str, int]:
    """Number of sequences per type, in the order of SEQUENCE_TYPES."""
    return {t: sum(s.type == t for s in sequences) for t in SEQUENCE_TYPES}
