"""Vehicle-interaction context (NTU- and JAAD-style) and static scene context.

NTU-style context {ncl, ncr, nclf, ncrf}
    Vehicles are on the pedestrian's left (right) when their box centre is left of (right
    of, or level with) the pedestrian's box centre in the image. ncl (ncr) is the relative
    depth |d_vehicle - d_pedestrian| in metres of the nearest such vehicle (smallest relative
    depth), nclf (ncrf) that vehicle's speed proxy (mean flow magnitude, pixels / frame).
    With no vehicle on a side (or none of known depth): relative depth -1 and flow 0.

JAAD-style ego context {ego_dep, ego_vel}
    ego_dep is the pedestrian's depth from the ego vehicle (metres); ego_vel the ego
    vehicle's velocity label, one-hot over (stopped, moving_slow, moving_fast). JAAD's
    ``decelerating`` / ``accelerating`` frames (and unlabelled ones) carry no velocity: each
    takes the label of the nearest frame that has one (the earlier on ties). Labels are
    JAAD's strings or the integer codes of JAAD's database interface (0 stopped,
    1 moving_slow, 2 moving_fast, 3 decelerating, 4 accelerating).

Static scene context (beyond the paper, which names it as future work)
    Per frame: ped_crossing, ped_sign, stop_sign (0/1) and the traffic light state one-hot
    over (red, yellow, green) - all 0 for "n/a" (no light). JAAD's integer code for the
    light is 0 n/a, 1 red, 2 green.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ._validate import as_box

logger = logging.getLogger(__name__)

VEHICLE_COLUMNS: list[str] = ["ncl", "ncr", "nclf", "ncrf"]
#: beyond the paper (the simulated NTU set's two-camera context): the same four numbers of
#: the nearest *approaching* vehicle of each side, and each side's time to arrival (s)
APPROACHING_COLUMNS: list[str] = ["ncl_app", "ncr_app", "nclf_app", "ncrf_app", "tal", "tar"]
#: beyond the paper (simulated NTU set, :mod:`pystanfldcrf.experiments.ntu_sim.kerb`): the
#: pedestrian's distance (m), speed (m/s) and time (s) to the kerb
KERB_COLUMNS: list[str] = ["dk", "vk", "ttk"]
#: beyond the paper: perceived margins (s) against the nearest approaching vehicle of the
#: left / right side and their minimum
MARGIN_COLUMNS: list[str] = ["mgl", "mgr", "mg"]
#: beyond the paper: one-hot cells of (margin bin i, time-to-kerb bin j)
BASIS_COLUMNS: list[str] = [f"mg{i}_tk{j}" for i in range(5) for j in range(4)]
EGO_VELOCITIES = ("stopped", "moving_slow", "moving_fast")
EGO_COLUMNS: list[str] = ["ego_dep"] + [f"ego_vel_{v}" for v in EGO_VELOCITIES]
#: JAAD's five ego-vehicle actions; the "actions" encoding one-hots them as annotated, with
#: no imputation, so frame t's context reads frame t's label only (online-valid)
EGO_ACTIONS = ("stopped", "moving_slow", "moving_fast", "decelerating", "accelerating")
EGO_ACTION_COLUMNS: list[str] = ["ego_dep"] + [f"ego_act_{a}" for a in EGO_ACTIONS]
#: how ego_context encodes the labels: "velocity" (the three speeds, acceleration frames
#: imputed from the nearest speed-labelled frame, earlier or later), "previous" (the three
#: speeds, imputed from the last speed-labelled frame at or before: online-valid) or
#: "actions" (the five actions, online-valid)
EGO_ENCODINGS = ("velocity", "previous", "actions")
STATIC_COLUMNS: list[str] = ["ped_crossing", "ped_sign", "stop_sign",
                             "tl_red", "tl_yellow", "tl_green"]

_EGO_CODES = {0: "stopped", 1: "moving_slow", 2: "moving_fast", 3: "decelerating",
              4: "accelerating"}
_UNLABELLED = {"", "none", "nan", "unknown", "n/a"}
_LIGHT_CODES = {0: "n/a", 1: "red", 2: "green"}
_LIGHTS = {"n/a": None, "na": None, "none": None, "": None, "red": 0, "yellow": 1, "amber": 1,
           "green": 2}


def vehicle_context(ped_box, vehicle_boxes, ped_depth: float, vehicle_depths,
                    vehicle_flows) -> tuple[float, float, float, float]:
    """NTU-style context (ncl, ncr, nclf, ncrf) of one frame (see the module docstring).

    ``vehicle_boxes`` (V, 4), ``vehicle_depths`` (V,) metres (NaN = unknown, ignored) and
    ``vehicle_flows`` (V,) speed proxies; ``ped_depth`` the pedestrian's depth.
    """
    pb = as_box(ped_box, "ped_box")
    vb = np.asarray(vehicle_boxes, dtype=float).reshape(-1, 4)
    vd = np.asarray(vehicle_depths, dtype=float).reshape(-1)
    vf = np.asarray(vehicle_flows, dtype=float).reshape(-1)
    if not (len(vb) == len(vd) == len(vf)):
        raise ValueError(f"vehicle_context: {len(vb)} vehicle boxes, {len(vd)} depths and "
                         f"{len(vf)} flows must match")
    if not math.isfinite(ped_depth):
        raise ValueError(f"vehicle_context: ped_depth must be finite, got {ped_depth}")
    ncl, ncr, nclf, ncrf = -1.0, -1.0, 0.0, 0.0
    if len(vb):
        centre = (pb[0] + pb[2]) / 2.0
        rel = np.abs(vd - ped_depth)
        known = np.isfinite(rel)
        left = known & ((vb[:, 0] + vb[:, 2]) / 2.0 < centre)
        right = known & ~left
        if left.any():
            i = np.flatnonzero(left)[np.argmin(rel[left])]
            ncl, nclf = float(rel[i]), float(vf[i])
        if right.any():
            i = np.flatnonzero(right)[np.argmin(rel[right])]
            ncr, ncrf = float(rel[i]), float(vf[i])
    return ncl, ncr, nclf, ncrf


def _ego_label(value, frame: int) -> str | None:
    """The velocity label of one frame; None for acceleration and unlabelled frames."""
    action = _ego_action(value, frame)
    return action if action in EGO_VELOCITIES else None


def impute_ego_velocity(ego_labels, direction: str = "nearest") -> list[str | None]:
    """Per-frame velocity labels with acceleration / unlabelled frames imputed from the
    nearest labelled frame (earlier on ties; it may be a later frame), or with
    ``direction="previous"`` from the last labelled frame at or before it (online-valid;
    None before the first); all None if no frame has a velocity."""
    if direction not in ("nearest", "previous"):
        raise ValueError(f"direction must be 'nearest' or 'previous', got {direction!r}")
    labels = [_ego_label(v, i) for i, v in enumerate(ego_labels)]
    known = np.flatnonzero([lab is not None for lab in labels])
    if len(known) == 0:
        logger.warning("ego_labels: no frame has a velocity label; ego_vel left all zero")
        return labels
    out = []
    for t, lab in enumerate(labels):
        if lab is None:
            j = int(np.searchsorted(known, t))
            if direction == "previous":
                out.append(labels[known[j - 1]] if j > 0 else None)
                continue
            cands = [known[k] for k in (j - 1, j) if 0 <= k < len(known)]
            best = min(cands, key=lambda c: (abs(c - t), c))
            lab = labels[best]
        out.append(lab)
    return out


def _ego_action(value, frame: int) -> str | None:
    """The JAAD action of one frame (codes or names), None for an unlabelled frame."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, float | np.floating) and float(value).is_integer():
        value = int(value)
    if isinstance(value, int | np.integer):
        if int(value) not in _EGO_CODES:
            raise ValueError(f"ego_labels: unknown code {value} in frame {frame} (expected "
                             f"{_EGO_CODES})")
        return _EGO_CODES[int(value)]
    label = str(value).strip().lower()
    if label in EGO_ACTIONS:
        return label
    if label in _UNLABELLED:
        return None
    raise ValueError(f"ego_labels: unknown label {value!r} in frame {frame} (expected one of "
                     f"{EGO_ACTIONS})")


def ego_actions_one_hot(ego_labels) -> np.ndarray:
    """(T, 5) one-hot of the annotated actions in the order of EGO_ACTIONS; unlabelled
    frames are all zero. Nothing is imputed, so row t depends on label t only."""
    labels = [_ego_action(v, i) for i, v in enumerate(ego_labels)]
    out = np.zeros((len(labels), len(EGO_ACTIONS)))
    for t, lab in enumerate(labels):
        if lab is not None:
            out[t, EGO_ACTIONS.index(lab)] = 1.0
    return out


def ego_context(ego_labels, ped_depths, encoding: str = "previous"
                ) -> tuple[np.ndarray, np.ndarray]:
    """JAAD-style context: (ego_dep (T,), one-hot (T, K)). ``encoding`` "previous" (the
    default, online): K = 3 over stopped, moving_slow, moving_fast, acceleration and
    unlabelled frames imputed from the last labelled frame at or before (all zero before
    the first; :func:`impute_ego_velocity`); "velocity": the same from the nearest labelled
    frame, which may be a later one (offline); "actions": K = 5 over EGO_ACTIONS as
    annotated (:func:`ego_actions_one_hot`)."""
    if encoding not in EGO_ENCODINGS:
        raise ValueError(f"ego_encoding must be one of {EGO_ENCODINGS}, got {encoding!r}")
    labels = list(ego_labels)
    dep = np.asarray(ped_depths, dtype=float).reshape(-1)
    if len(labels) != len(dep):
        raise ValueError(f"ego_context: {len(labels)} ego labels but {len(dep)} depths")
    if len(labels) == 0:
        raise ValueError("ego_context: empty track")
    if encoding == "actions":
        return dep, ego_actions_one_hot(labels)
    vel = np.zeros((len(labels), 3))
    direction = "previous" if encoding == "previous" else "nearest"
    for t, lab in enumerate(impute_ego_velocity(labels, direction)):
        if lab is not None:
            vel[t, EGO_VELOCITIES.index(lab)] = 1.0
    return dep, vel


def _flag(value, key: str, frame: int) -> int:
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("1", "true", "yes"):
            return 1
        if v in ("0", "false", "no", "", "n/a"):
            return 0
    elif value is not None and not (isinstance(value, float) and math.isnan(value)):
        if value in (0, 1):
            return int(value)
    else:
        return 0
    raise ValueError(f"traffic: {key} must be 0/1, got {value!r} in frame {frame}")


def static_context(traffic, n_frames: int | None = None) -> np.ndarray:
    """Static scene context per frame, (T, 6) ints in the order of STATIC_COLUMNS.

    ``traffic`` is a mapping (or DataFrame) with per-frame sequences ``ped_crossing``,
    ``ped_sign``, ``stop_sign`` and ``traffic_light`` (strings or JAAD codes).
    """
    missing = [k for k in ("ped_crossing", "ped_sign", "stop_sign", "traffic_light")
               if k not in traffic]
    if missing:
        raise ValueError(f"traffic: missing field(s) {missing}")
    cols = {k: list(traffic[k]) for k in ("ped_crossing", "ped_sign", "stop_sign",
                                           "traffic_light")}
    lengths = {len(v) for v in cols.values()}
    if len(lengths) != 1 or (n_frames is not None and lengths != {n_frames}):
        raise ValueError(f"traffic: per-frame fields have lengths "
                         f"{ {k: len(v) for k, v in cols.items()} }"
                         + ("" if n_frames is None else f", expected {n_frames}"))
    n = lengths.pop()
    out = np.zeros((n, 6), dtype=int)
    for t in range(n):
        for j, k in enumerate(("ped_crossing", "ped_sign", "stop_sign")):
            out[t, j] = _flag(cols[k][t], k, t)
        light = cols["traffic_light"][t]
        if isinstance(light, float | np.floating) and float(light).is_integer():
            light = int(light)  # integer codes read into a float column
        if isinstance(light, int | np.integer):
            if int(light) not in _LIGHT_CODES:
                raise ValueError(f"traffic: traffic_light code {light} in frame {t} (expected "
                                 f"{_LIGHT_CODES})")
            light = _LIGHT_CODES[int(light)]
        if light is None or (isinstance(light, float) and math.isnan(light)):
            light = "n/a"
        key = str(light).strip().lower()
        if key not in _LIGHTS:
            raise ValueError(f"traffic: unknown traffic_light {light!r} in frame {t}")
        if _LIGHTS[key] is not None:
            out[t, 3 + _LIGHTS[key]] = 1
    return out
