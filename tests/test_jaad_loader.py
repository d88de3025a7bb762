"""JAAD loader on a small hand-made XML set (with the quirks of FORMAT.md) and on the real
folder when it is present. ``write_jaad`` is also used by the other JAAD tests."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pystanfldcrf.experiments.jaad.loader import load_jaad, resolve_root, video_fps

REAL = Path(os.environ.get("JAAD_ROOT") or Path(__file__).resolve().parents[2] / "shared"
            / "data" / "JAAD")

_LABELS = ("<labels><label><name>pedestrian</name></label><label><name>ped</name></label>"
           "</labels>")


def _box(frame, box, tags=None, occlusion="none", pid="0_1_1b"):
    x1, y1, x2, y2 = box
    atts = f'<attribute name="id">{pid}</attribute><attribute name="old_id">p</attribute>'
    atts += f'<attribute name="occlusion">{occlusion}</attribute>'
    for k, v in (tags or {}).items():
        atts += f'<attribute name="{k}">{v}</attribute>'
    return (f'<box frame="{frame}" keyframe="1" occluded="0" outside="0" xtl="{x1:.1f}" '
            f'ytl="{y1:.1f}" xbr="{x2:.1f}" ybr="{y2:.1f}">{atts}</box>')


def pedestrian_track(pid, frames, xs, action, cross, y=700.0, h=150.0, occlusion=None):
    """XML of one behaviour track: frames (ints), x positions, per-frame action / cross."""
    boxes = []
    for i, f in enumerate(frames):
        tags = {"action": action[i], "cross": cross[i], "look": "not-looking",
                "hand_gesture": "other", "reaction": "__undefined__", "nod": "__undefined__"}
        occ = occlusion[i] if occlusion is not None else "none"
        boxes.append(_box(f, (xs[i], y, xs[i] + h / 2.5, y + h), tags, occ, pid))
    return '<track label="pedestrian">' + "".join(boxes) + "</track>"


def write_video(root: Path, video: str, n_frames: int, tracks_xml: list[str],
                peds: list[dict], ego: list[str], size=(1920, 1080)) -> None:
    """Write the four XML files of one clip (and make the folders)."""
    for sub in ("annotations", "annotations_attributes", "annotations_vehicle",
                "annotations_traffic"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    other = '<track label="ped">' + _box(0, (10, 10, 40, 90), pid="0_1_9") + "</track>"
    meta = (f"<meta><task><id>1</id><name>{video}</name><size>{n_frames}</size>{_LABELS}"
            f"<original_size><width>{size[0]}</width><height>{size[1]}</height>"
            "</original_size><video_attributes><time_of_day>daytime</time_of_day>"
            "<weather>clear</weather><location>street</location></video_attributes>"
            "</task></meta>")
    (root / "annotations" / f"{video}.xml").write_text(
        f"<annotations><version>1.1</version>{meta}{''.join(tracks_xml)}{other}</annotations>")
    attrs = "".join(
        f'<pedestrian age="adult" crossing="{p.get("crossing", 1)}" crossing_point="-1" '
        f'decision_point="-1" designated="ND" gender="female" group_size="1" id="{p["id"]}" '
        f'intersection="no" motion_direction="LAT" num_lanes="2" old_id="p" '
        f'signalized="n/a" traffic_direction="TW" />' for p in peds)
    (root / "annotations_attributes" / f"{video}_attributes.xml").write_text(
        f"<ped_attributes>{attrs}</ped_attributes>")
    (root / "annotations_vehicle" / f"{video}_vehicle.xml").write_text(
        "<vehicle_info>" + "".join(f'<frame action="{a}" id="{i}" />'
                                   for i, a in enumerate(ego)) + "</vehicle_info>")
    (root / "annotations_traffic" / f"{video}_traffic.xml").write_text(
        "<traffic_scene><road_type>street</road_type>" + "".join(
            f'<frame id="{i}" ped_crossing="{int(i > n_frames // 2)}" ped_sign="0" '
            f'stop_sign="0" traffic_light="{"red" if i % 2 else "n/a"}" />'
            for i in range(n_frames)) + "</traffic_scene>")


def typed_track(kind: str, pid: str, n: int, rng, speed=6.0, fps_mult=1):
    """A track of ``n`` native frames of one kind: crossing / stopping / starting /
    standing (event at frame n // 2 * ...); lateral speed in px per 30 fps frame."""
    ev = int(n * 0.6)
    t = np.arange(n)
    v = speed / fps_mult
    if kind == "crossing":
        xs = 300 + v * t
        action = ["walking"] * n
        cross = ["not-crossing" if i < ev else "crossing" for i in t]
    elif kind == "stopping":
        xs = 300 + v * np.minimum(t, ev)
        action = ["walking" if i < ev else "standing" for i in t]
        cross = ["not-crossing"] * n
    elif kind == "starting":
        xs = 300 + v * np.maximum(t - ev, 0)
        action = ["standing" if i < ev else "walking" for i in t]
        cross = ["not-crossing" if i < ev + 4 * fps_mult else "crossing" for i in t]
    else:
        xs = 300 + 0 * t
        action = ["standing"] * n
        cross = ["not-crossing"] * n
    xs = xs + rng.normal(0, 0.7, n)
    return pedestrian_track(pid, list(t), xs, action, cross), ev


def write_jaad(root: Path, n_videos: int = 12, seed: int = 0) -> Path:
    """A JAAD-shaped folder: every clip has one track of each type (150 frames at 30 fps)."""
    rng = np.random.default_rng(seed)
    for v in range(1, n_videos + 1):
        video = f"video_{v:04d}"
        n = 150
        tracks, peds = [], []
        for k, kind in enumerate(("crossing", "stopping", "starting", "standing")):
            pid = f"0_{v}_{k}b"
            xml, _ = typed_track(kind, pid, n, rng)
            tracks.append(xml)
            peds.append({"id": pid})
        ego = ["moving_slow" if i < 60 else "decelerating" for i in range(n)]
        write_video(root, video, n, tracks, peds, ego)
    return root


def test_loader_tables_and_quirks(tmp_path):
    root = tmp_path / "JAAD"
    rng = np.random.default_rng(1)
    # a track with a gap (frames 40..44 missing), a flicker, a fully occluded frame
    frames = [f for f in range(100) if not 40 <= f < 45]
    action = ["walking"] * 95
    action[10:12] = ["standing", "standing"]
    occl = ["none"] * 95
    occl[3] = "full"
    xs = 100 + 3 * np.arange(95) + rng.normal(0, 0.5, 95)
    tr = pedestrian_track("0_1_1b", frames, xs, action, ["not-crossing"] * 95,
                          occlusion=occl)
    write_video(root, "video_0001", 100, [tr], [{"id": "0_1_1b", "crossing": -1}],
                ["stopped"] * 100, size=(1280, 720))
    write_video(root, "video_0028", 100, [tr], [{"id": "0_1_1b"}], ["moving_fast"] * 100)
    ann = load_jaad(root, cache_dir=tmp_path / "cache")
    assert list(ann.videos["video"]) == ["video_0001", "video_0028"]
    assert ann.videos.set_index("video").loc["video_0001", "width"] == 1280
    assert ann.videos.set_index("video").loc["video_0028", "fps"] == pytest.approx(59.94)
    b = ann.boxes[(ann.boxes.video == "video_0001") & (ann.boxes.label == "pedestrian")]
    assert len(b) == 95 and 42 not in set(b["frame"])
    assert b.iloc[3]["occlusion"] == "full"
    assert set(b["hand_gesture"]) == {"other"}
    peds = ann.boxes[ann.boxes.label == "ped"]
    assert len(peds) == 2 and peds["action"].isna().all()
    assert ann.attributes.set_index("video").loc["video_0001", "crossing"] == -1
    assert ann.vehicle.groupby("video").size().tolist() == [100, 100]
    tr = ann.traffic[ann.traffic.video == "video_0001"]
    assert tr["ped_crossing"].sum() == 49 and set(tr["traffic_light"]) == {"red", "n/a"}
    # the cache returns the same tables, and is invalidated by an edited file
    again = load_jaad(root, cache_dir=tmp_path / "cache")
    assert again.boxes.equals(ann.boxes)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    f = root / "annotations_vehicle" / "video_0001_vehicle.xml"
    f.write_text(f.read_text().replace('action="stopped" id="0"', 'action="moving_slow" id="0"'))
    os.utime(f, ns=(1, 1))
    edited = load_jaad(root, cache_dir=tmp_path / "cache")
    assert edited.vehicle.iloc[0]["action"] == "moving_slow"


def test_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a JAAD folder"):
        resolve_root(tmp_path)
    root = tmp_path / "J"
    write_video(root, "video_0001", 10, [], [], ["stopped"] * 10)
    (root / "annotations" / "video_0002.xml").write_text("<annotations><meta><task>")
    with pytest.raises(ValueError, match="video_0002.xml"):
        load_jaad(root, cache=False)
    (root / "annotations" / "video_0002.xml").write_text(
        "<annotations><meta><task><size>x</size></task></meta></annotations>")
    with pytest.raises(ValueError, match="video_0002.xml.*size"):
        load_jaad(root, cache=False)


def test_root_from_environment(tmp_path, monkeypatch):
    root = write_jaad(tmp_path / "envjaad", n_videos=1)
    monkeypatch.setenv("JAAD_ROOT", str(root))
    assert resolve_root(None) == root


def test_fps_of_listed_clips():
    assert video_fps("video_0037") == pytest.approx(59.94)
    assert video_fps("video_0001") == 30.0


@pytest.mark.skipif(not (REAL / "annotations").is_dir(), reason="real JAAD folder not present")
def test_real_folder_matches_format_md():
    ann = load_jaad(REAL)  # default cache: parsed once per machine
    assert len(ann.videos) == 346
    beh = ann.boxes[ann.boxes.label == "pedestrian"]
    g = beh.groupby(["video", "track"])["frame"]
    assert g.ngroups == 686
    assert len(beh) == 132700
    assert int((g.max() - g.min() + 1 != g.count()).sum()) == 12   # tracks with gaps
    assert set(beh["hand_gesture"]) == {"other", "__undefined__"}
    assert sorted(ann.videos.loc[ann.videos.fps > 50, "video"].str[-4:].astype(int)) == [
        28, 37, 38, 39, 40, 41, 52, 53]
    assert set(ann.splits) == {"all_videos", "default", "high_visibility"}
