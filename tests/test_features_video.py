"""The `pystanfldcrf features` command on a short rendered video."""

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from pystanfldcrf.cli import main
from pystanfldcrf.features.video import read_detections

W, H, N = 320, 240, 12


def write_scene(tmp_path):
    """A static textured background, a pedestrian walking right 1 px/frame and a car
    moving left 3 px/frame; detections in MOT format."""
    rng = np.random.default_rng(7)
    bg = cv2.GaussianBlur(rng.integers(0, 256, (H, W, 3)).astype(np.uint8), (5, 5), 1.0)
    car = cv2.GaussianBlur(rng.integers(0, 256, (40, 80, 3)).astype(np.uint8), (5, 5), 1.0)
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (W, H))
    assert writer.isOpened()
    rows = []
    for t in range(N):
        img = bg.copy()
        cx = 200 - 3 * t
        img[116:156, cx:cx + 80] = car
        px = 60 + t
        img[95:155, px:px + 25] = (40, 40, 200)  # feet at 12 m
        writer.write(img)
        if t != 5:  # the pedestrian is missed once
            rows.append([t + 1, 1, px, 95, 25, 60, 0.9, 1])
        rows.append([t + 1, 2, cx + 4, 120, 72, 28, 0.8, 3])  # bottom at 15 m
    writer.release()
    dets = tmp_path / "det.txt"
    pd.DataFrame(rows).to_csv(dets, header=False, index=False)
    road = np.zeros((H, W), np.uint8)
    road[145:, :] = 255
    cv2.imwrite(str(tmp_path / "road.png"), road)
    calib = {"camera": {"fx": 300.0, "fy": 300.0, "cx": 160.0, "cy": 120.0},
             "depth_lines": {"10": [0.0, 120 + 300 * 1.4 / 10], "20": [0.0, 120 + 300 * 1.4 / 20],
                             "30": [0.0, 120 + 300 * 1.4 / 30]},
             "road_mask": "road.png"}
    (tmp_path / "calib.json").write_text(json.dumps(calib))
    return video, dets, tmp_path / "calib.json"


def test_features_command_writes_per_frame_features(tmp_path, capsys):
    video, dets, calib = write_scene(tmp_path)
    out = tmp_path / "out" / "features.csv"
    code = main(["features", str(video), "--detections", str(dets), "--calibration",
                 str(calib), "-o", str(out)])
    assert code == 0, capsys.readouterr()
    assert "wrote" in capsys.readouterr().out
    table = pd.read_csv(out)
    assert len(table) == N and set(table["track_id"]) == {1}
    assert table["frame"].tolist() == list(range(1, N + 1))
    assert table["observed"].tolist() == [t != 5 for t in range(N)]
    assert {"ncl", "ncr", "nclf", "ncrf", "spa_below", "mtn_a0_0"} <= set(table.columns)
    # the car is right of the pedestrian, moving 3 px/frame; nothing on the left
    np.testing.assert_allclose(table["ncrf"].iloc[1:], 3.0, rtol=0.2)
    assert table["ncrf"].iloc[0] == 0.0  # the video's first frame: no earlier frame
    np.testing.assert_allclose(table["ncr"], 3.0, atol=0.3)  # car at 15 m, pedestrian 12 m
    assert (table["ncl"] == -1).all() and (table["nclf"] == 0).all()
    assert (table["spa_below"] == 1).all()
    # walking right at about 1 px/frame once the window has filled
    assert table["mtn_a0_4"].iloc[6:].between(0.7, 1.3).all()
    assert not list(tmp_path.joinpath("out").glob(".*tmp"))


def test_features_command_bad_inputs(tmp_path, capsys):
    video, dets, calib = write_scene(tmp_path)
    out = tmp_path / "features.csv"
    bad = tmp_path / "bad.txt"
    bad.write_text("1,1,10,10,-5,20,0.9,1\n")
    assert main(["features", str(video), "--detections", str(bad), "-o", str(out)]) == 1
    assert "w or h <= 0" in capsys.readouterr().err
    late = tmp_path / "late.txt"
    late.write_text("99,1,10,10,5,20,0.9,1\n")
    assert main(["features", str(video), "--detections", str(late), "-o", str(out)]) == 1
    assert "reach frame 99" in capsys.readouterr().err
    calib.write_text(json.dumps({"depth_lines": {"10": [0, 200], "20": [0, 170]}}))
    assert main(["features", str(video), "--detections", str(dets), "--calibration",
                 str(calib), "-o", str(out)]) == 1
    assert "three calibration lines" in capsys.readouterr().err
    assert not out.exists()


def test_read_detections_errors(tmp_path):
    path = tmp_path / "d.txt"
    path.write_text("1,1,10,x,5,20,0.9,1\n")
    with pytest.raises(ValueError, match="non-numeric value in row 1"):
        read_detections(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_detections(tmp_path / "missing.txt")


def test_per_frame_masks_override_the_calibration(tmp_path):
    video, dets, calib = write_scene(tmp_path)
    (tmp_path / "masks").mkdir()
    for f in range(1, N + 1):
        mask = np.zeros((H, W), np.uint8)
        if f > 6:
            mask[145:, :] = 255  # the road appears under the pedestrian from frame 7
        cv2.imwrite(str(tmp_path / "masks" / f"{f:04d}.png"), mask)
    out = tmp_path / "f.csv"
    assert main(["features", str(video), "--detections", str(dets), "--calibration", str(calib),
                 "--mask-pattern", str(tmp_path / "masks" / "%04d.png"), "-o", str(out)]) == 0
    table = pd.read_csv(out)
    assert table["spa_below"].tolist() == [0] * 6 + [1] * (N - 6)
