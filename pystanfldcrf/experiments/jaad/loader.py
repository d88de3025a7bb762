"""JAAD 2.0 annotation loader: the XML folders as pandas tables, parsed once and cached.

Data folder: the ``root`` argument, else the ``JAAD_ROOT`` environment variable, else
``../shared/data/JAAD`` (relative to the working directory, then to the repository) when it
exists. Expected layout (the public JAAD repository's): ``annotations/video_XXXX.xml``,
``annotations_attributes/video_XXXX_attributes.xml``,
``annotations_vehicle/video_XXXX_vehicle.xml``,
``annotations_traffic/video_XXXX_traffic.xml``, ``split_ids/...``.

Tables of :class:`JAADAnnotations` (all frames 0-based at the clip's native rate):

- ``videos``: video, n_frames, width, height, fps, time_of_day, weather, location,
  road_type;
- ``boxes``: one row per annotated box: video, track (the ``id`` attribute; behaviour
  pedestrians end in "b"), label (pedestrian / ped / people), frame, x1, y1, x2, y2,
  occluded, outside, occlusion (none / part / full) and, on ``pedestrian`` tracks only,
  the behaviour tags action, cross, look, hand_gesture, reaction, nod (else missing);
- ``attributes``: one row per behaviour pedestrian (video, track and the attribute file's
  fields; numeric ones as ints);
- ``vehicle``: video, frame, action (ego-vehicle: stopped, moving_slow, moving_fast,
  decelerating, accelerating);
- ``traffic``: video, frame, ped_crossing, ped_sign, stop_sign (0/1), traffic_light.

Quirks handled: no fps field is stored (the 59.94 fps clips are listed in
:data:`HIGH_FPS_VIDEOS`; every other clip is treated as 30 fps, which also serves the few
29.97 fps clips: sub-sampling by 2 gives 14.985 fps, within 0.1 % of 15); behaviour tracks
with gaps in their frame numbers are kept as they are (the sequence builder marks the
missing frames unobserved); a missing attributes / vehicle / traffic file for a clip is
logged and leaves that clip without those rows. A wrong folder raises FileNotFoundError, a
malformed XML file ValueError naming the file.

The parsed tables are cached as one ``.npz`` file of plain arrays (numbers, fixed-width
strings and missing-value masks, read with ``allow_pickle=False``: nothing in a cache file
is ever executed) plus a JSON manifest naming the format, its version and the folder's
fingerprint. A damaged, foreign or outdated cache file is rebuilt with a warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pystanfldcrf.atomic import atomic_open

logger = logging.getLogger(__name__)

CACHE_VERSION = 2
#: the ``format`` field of a cache file's manifest
CACHE_FORMAT = "pystanfldcrf.experiments.jaad-annotations"
_TABLES = ("videos", "boxes", "attributes", "vehicle", "traffic")
#: clips recorded at 59.94 fps (FORMAT.md); every other clip is 30 (or 29.97) fps
HIGH_FPS_VIDEOS: frozenset[str] = frozenset(
    f"video_{i:04d}" for i in (28, 37, 38, 39, 40, 41, 52, 53))
BEHAVIOUR_TAGS = ("action", "cross", "look", "hand_gesture", "reaction", "nod")
_INT_ATTRS = ("crossing", "crossing_point", "decision_point", "group_size", "num_lanes")


def video_fps(video: str) -> float:
    """Native frame rate of a clip (59.94 for the listed clips, else 30)."""
    return 59.94 if video in HIGH_FPS_VIDEOS else 30.0


def default_root() -> Path | None:
    """JAAD_ROOT, else ../shared/data/JAAD (from the cwd or the repository) if it exists."""
    env = os.environ.get("JAAD_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2]
    for cand in (Path.cwd() / ".." / "shared" / "data" / "JAAD",
                 here / ".." / "shared" / "data" / "JAAD"):
        if (cand / "annotations").is_dir():
            return cand.resolve()
    return None


def resolve_root(root: str | os.PathLike | None) -> Path:
    """The data folder to use (see the module docstring); FileNotFoundError if unusable."""
    path = Path(root) if root is not None else default_root()
    if path is None:
        raise FileNotFoundError(
            "no JAAD folder given: pass --data PATH (or root=...), or set JAAD_ROOT; "
            "../shared/data/JAAD does not exist")
    if not (path / "annotations").is_dir():
        raise FileNotFoundError(f"{path} is not a JAAD folder: {path / 'annotations'} "
                                "does not exist (expected annotations/video_XXXX.xml)")
    return path


@dataclass
class JAADAnnotations:
    """The parsed annotation tables (see the module docstring)."""

    root: Path
    videos: pd.DataFrame
    boxes: pd.DataFrame
    attributes: pd.DataFrame
    vehicle: pd.DataFrame
    traffic: pd.DataFrame
    splits: dict[str, dict[str, list[str]]]


def _parse_xml(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"malformed XML in {path}: {exc}") from None


def _text(el: ET.Element | None, tag: str, default=None):
    found = el.find(tag) if el is not None else None
    return found.text if found is not None and found.text is not None else default


def parse_annotation_file(path: Path) -> tuple[dict, list[dict]]:
    """(video row, box rows) of one annotations/video_XXXX.xml file."""
    root = _parse_xml(path)
    video = path.stem
    task = root.find("meta/task")
    if task is None:
        raise ValueError(f"{path}: no meta/task element (not a JAAD annotation file)")
    try:
        n_frames = int(_text(task, "size"))
        width = int(_text(task, "original_size/width"))
        height = int(_text(task, "original_size/height"))
    except (TypeError, ValueError):
        raise ValueError(f"{path}: meta/task/size or original_size/width,height missing or "
                         "not an integer") from None
    vinfo = {"video": video, "n_frames": n_frames, "width": width, "height": height,
             "fps": video_fps(video),
             "time_of_day": _text(task, "video_attributes/time_of_day"),
             "weather": _text(task, "video_attributes/weather"),
             "location": _text(task, "video_attributes/location")}
    rows = []
    for k, track in enumerate(root.iter("track")):
        label = track.get("label")
        for box in track.iter("box"):
            try:
                row = {"video": video, "label": label, "frame": int(box.get("frame")),
                       "x1": float(box.get("xtl")), "y1": float(box.get("ytl")),
                       "x2": float(box.get("xbr")), "y2": float(box.get("ybr")),
                       "occluded": int(box.get("occluded", 0)),
                       "outside": int(box.get("outside", 0))}
            except (TypeError, ValueError):
                raise ValueError(f"{path}: track {k} has a box with a missing or non-numeric "
                                 "frame/xtl/ytl/xbr/ybr attribute") from None
            for att in box.iter("attribute"):
                row[att.get("name")] = att.text
            if "id" not in row or row["id"] is None:
                row["id"] = f"{video}_track{k}"
            rows.append(row)
    return vinfo, rows


def _frames_file(path: Path, video: str) -> tuple[list[dict], str | None]:
    root = _parse_xml(path)
    rows = []
    for fr in root.iter("frame"):
        try:
            row = {"video": video, "frame": int(fr.get("id"))}
        except (TypeError, ValueError):
            raise ValueError(f"{path}: a <frame> has a missing or non-integer id") from None
        row.update({k: v for k, v in fr.attrib.items() if k != "id"})
        rows.append(row)
    return rows, _text(root, "road_type")


def _attributes_file(path: Path, video: str) -> list[dict]:
    root = _parse_xml(path)
    out = []
    for ped in root.iter("pedestrian"):
        row = {"video": video, **ped.attrib}
        for k in _INT_ATTRS:
            if k in row:
                try:
                    row[k] = int(row[k])
                except ValueError:
                    raise ValueError(f"{path}: pedestrian {row.get('id')}: {k}={row[k]!r} "
                                     "is not an integer") from None
        out.append(row)
    return out


def _parse_all(root: Path) -> JAADAnnotations:
    files = sorted((root / "annotations").glob("video_*.xml"))
    if not files:
        raise FileNotFoundError(f"no video_*.xml files in {root / 'annotations'}")
    videos, boxes, attrs, vehicle, traffic = [], [], [], [], []
    for f in files:
        vinfo, rows = parse_annotation_file(f)
        video = vinfo["video"]
        boxes.extend(rows)
        a = root / "annotations_attributes" / f"{video}_attributes.xml"
        v = root / "annotations_vehicle" / f"{video}_vehicle.xml"
        t = root / "annotations_traffic" / f"{video}_traffic.xml"
        if a.exists():
            attrs.extend(_attributes_file(a, video))
        else:
            logger.warning("%s: no attributes file %s", video, a)
        if v.exists():
            vehicle.extend(_frames_file(v, video)[0])
        else:
            logger.warning("%s: no vehicle file %s", video, v)
        if t.exists():
            rows_t, road = _frames_file(t, video)
            traffic.extend(rows_t)
            vinfo["road_type"] = road
        else:
            logger.warning("%s: no traffic file %s", video, t)
            vinfo["road_type"] = None
        videos.append(vinfo)
    boxes_df = pd.DataFrame(boxes).rename(columns={"id": "track"})
    for tag in BEHAVIOUR_TAGS + ("occlusion", "old_id"):
        if tag not in boxes_df:
            boxes_df[tag] = None
    boxes_df = boxes_df.sort_values(["video", "track", "frame"], kind="stable")
    boxes_df = boxes_df.drop_duplicates(["video", "track", "frame"]).reset_index(drop=True)
    attrs_df = pd.DataFrame(attrs).rename(columns={"id": "track"})
    if attrs_df.empty:
        attrs_df = pd.DataFrame(columns=["video", "track"])
    vehicle_df = pd.DataFrame(vehicle, columns=["video", "frame", "action"]) if not vehicle \
        else pd.DataFrame(vehicle)
    traffic_df = pd.DataFrame(traffic)
    for c in ("ped_crossing", "ped_sign", "stop_sign"):
        if c in traffic_df:
            traffic_df[c] = pd.to_numeric(traffic_df[c], errors="coerce").fillna(0).astype(int)
    return JAADAnnotations(root, pd.DataFrame(videos), boxes_df, attrs_df, vehicle_df,
                           traffic_df, _splits(root))


def _splits(root: Path) -> dict[str, dict[str, list[str]]]:
    out: dict[str, dict[str, list[str]]] = {}
    base = root / "split_ids"
    if not base.is_dir():
        return out
    for d in sorted(p for p in base.iterdir() if p.is_dir()):
        out[d.name] = {f.stem: [ln.strip() for ln in f.read_text().splitlines() if ln.strip()]
                       for f in sorted(d.glob("*.txt"))}
    return out


def _fingerprint(root: Path) -> str:
    h = hashlib.sha256(f"v{CACHE_VERSION}|{root.resolve()}".encode())
    for sub in ("annotations", "annotations_attributes", "annotations_vehicle",
                "annotations_traffic"):
        d = root / sub
        if d.is_dir():
            for f in sorted(d.iterdir()):
                st = f.stat()
                h.update(f"{sub}/{f.name}|{st.st_size}|{st.st_mtime_ns}".encode())
    return h.hexdigest()[:24]


def default_cache_dir() -> Path:
    """$PYSTANFLDCRF_CACHE/jaad, else $XDG_CACHE_HOME (or ~/.cache)/pystanfldcrf/jaad."""
    env = os.environ.get("PYSTANFLDCRF_CACHE")
    if env:
        return Path(env) / "jaad"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pystanfldcrf" / "jaad"


class CacheError(ValueError):
    """A cache file that is not a readable cache of this format and version."""


def _column_arrays(name: str, col: pd.Series) -> tuple[dict, dict[str, np.ndarray]]:
    """(manifest entry, arrays) of one column: numbers as they are, text as integer codes
    (-1 = missing) into an array of its distinct strings."""
    if col.dtype.kind in "biuf":
        return {"name": name, "dtype": col.dtype.str, "kind": "number"}, {"v": col.to_numpy()}
    values = col.to_numpy(dtype=object)
    present = values[~pd.isna(values)]
    if not all(isinstance(v, str) for v in present):
        kinds = sorted({type(v).__name__ for v in present if not isinstance(v, str)})
        raise CacheError(f"column {name!r} holds {kinds} besides text")
    codes, uniques = pd.factorize(values, use_na_sentinel=True)
    text = np.array(list(uniques), dtype=str) if len(uniques) else np.array([], dtype="<U1")
    return ({"name": name, "dtype": str(col.dtype), "kind": "text"},
            {"codes": codes.astype(np.int32), "text": text})


def _table_from_arrays(columns: list[dict], arrays, prefix: str) -> pd.DataFrame:
    data = {}
    for i, c in enumerate(columns):
        if c["kind"] == "number":
            data[c["name"]] = pd.Series(arrays[f"{prefix}{i}.v"], dtype=np.dtype(c["dtype"]))
        else:
            codes = arrays[f"{prefix}{i}.codes"]
            text = arrays[f"{prefix}{i}.text"].astype(object)
            if len(codes) and (codes.min() < -1 or codes.max() >= len(text)):
                raise CacheError(f"column {c['name']!r} has codes outside its text array")
            obj = np.where(codes >= 0, text[np.clip(codes, 0, None)] if len(text) else None,
                           None)
            data[c["name"]] = pd.Series(obj, dtype=c["dtype"])
    return pd.DataFrame(data, columns=[c["name"] for c in columns])


def write_cache(path: Path, ann: JAADAnnotations, fingerprint: str) -> None:
    """Write ``ann`` to ``path`` (atomically: a temporary file renamed into place)."""
    manifest: dict = {"format": CACHE_FORMAT, "version": CACHE_VERSION,
                      "fingerprint": fingerprint, "splits": ann.splits, "tables": {}}
    arrays: dict[str, np.ndarray] = {}
    for t, table in ((t, getattr(ann, t)) for t in _TABLES):
        cols = []
        for i, name in enumerate(table.columns):
            entry, arrs = _column_arrays(str(name), table[name])
            cols.append(entry)
            arrays.update({f"{t}.{i}.{k}": v for k, v in arrs.items()})
        manifest["tables"][t] = {"columns": cols, "rows": len(table)}
    arrays["manifest"] = np.array(json.dumps(manifest))
    with atomic_open(path, "wb", make_parents=True) as fh:
        np.savez_compressed(fh, **arrays)


def read_cache(path: Path, root: Path, fingerprint: str) -> JAADAnnotations:
    """The annotations cached in ``path``; :class:`CacheError` saying why it is unusable."""
    try:
        with np.load(path, allow_pickle=False) as arrays:
            try:
                manifest = json.loads(str(arrays["manifest"][()]))
            except KeyError:
                raise CacheError("no manifest (not a pystanfldcrf cache file)") from None
            if not isinstance(manifest, dict):
                raise CacheError("the manifest is not a JSON object")
            if manifest.get("format") != CACHE_FORMAT:
                raise CacheError(f"format {manifest.get('format')!r} is not {CACHE_FORMAT!r}")
            if manifest.get("version") != CACHE_VERSION:
                raise CacheError(f"cache version {manifest.get('version')!r}, this library "
                                 f"writes {CACHE_VERSION}")
            if manifest.get("fingerprint") != fingerprint:
                raise CacheError("made for other annotation files (fingerprint differs)")
            tables = {}
            for t in _TABLES:
                spec = manifest["tables"][t]
                tables[t] = _table_from_arrays(spec["columns"], arrays, f"{t}.")
                if len(tables[t]) != spec["rows"]:
                    raise CacheError(f"table {t} has {len(tables[t])} rows, the manifest "
                                     f"says {spec['rows']}")
            return JAADAnnotations(root, splits=manifest["splits"], **tables)
    except CacheError:
        raise
    except Exception as exc:  # truncated zip, foreign file, missing array, bad manifest
        raise CacheError(f"{type(exc).__name__}: {exc}") from None


def load_jaad(root: str | os.PathLike | None = None, *, cache: bool = True,
              cache_dir: str | os.PathLike | None = None) -> JAADAnnotations:
    """Parse (or read from the cache) the JAAD annotation folder.

    The cache file is keyed by the folder's absolute path and every file's size and
    modification time, so edited annotations are re-parsed; it is written atomically, and
    an unreadable one is rebuilt with a warning (see the module docstring).
    """
    root = resolve_root(root)
    if not cache:
        return _parse_all(root)
    cdir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = _fingerprint(root)
    cfile = cdir / f"annotations-{key}.npz"
    if cfile.exists():
        try:
            ann = read_cache(cfile, root, key)
            logger.info("JAAD annotations read from cache %s", cfile)
            return ann
        except CacheError as exc:
            logger.warning("JAAD cache %s is unusable (%s): rebuilding it", cfile, exc)
    ann = _parse_all(root)
    try:
        write_cache(cfile, ann, key)
    except (OSError, CacheError) as exc:
        logger.warning("could not write the JAAD cache %s: %s", cfile, exc)
    return ann
