"""``pystanfldcrf features``: per-frame features of the pedestrian tracks in a video."""

from __future__ import annotations

import argparse
import sys

HELP = "extract per-frame features of pedestrian tracks from a video"
DESCRIPTION = ("Reads the video with OpenCV and writes the motion, location and "
               "vehicle-context features of every pedestrian track as CSV.")

EPILOG = """example:
  pystanfldcrf features clip.mp4 --detections clip_det.txt --calibration calib.json \\
      -o clip_features.csv

Detections: MOT-challenge CSV (frame, id, x, y, w, h, score, class), frames from 1.
Calibration: JSON with camera, depth_lines {"10": [m, c], "20": ..., "30": ...} and
road_mask (see pystanfldcrf.features.video). Output: one row per (track_id, frame).
"""


def _classes(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") \
            from exc


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("video", help="video file readable by OpenCV")
    p.add_argument("--detections", required=True, help="MOT-challenge detection CSV")
    p.add_argument("--calibration", help="calibration JSON (camera, depth lines, road mask)")
    p.add_argument("-o", "--output", required=True, help="output CSV")
    p.add_argument("--road-mask", help="road mask image for all frames (overrides calibration)")
    p.add_argument("--mask-pattern", help="per-frame road masks, e.g. 'masks/%%06d.png'")
    p.add_argument("--ped-classes", type=_classes, default=(1, -1),
                   help="MOT classes of pedestrians (default 1,-1)")
    p.add_argument("--vehicle-classes", type=_classes, default=(3, 4, 5, 6),
                   help="MOT classes of vehicles (default 3,4,5,6)")
    p.add_argument("--min-score", type=float, default=float("-inf"),
                   help="drop detections scoring below this")
    p.add_argument("--hfov", type=float, default=60.0,
                   help="horizontal field of view (deg) when the calibration has no camera")
    p.add_argument("--tau", type=int, default=10, help="motion window in frames (default 10)")
    p.add_argument("--method", choices=("paper", "pinhole"), default="paper",
                   help="lateral-motion method (default paper)")


def run(args: argparse.Namespace) -> int:
    import cv2
    from tqdm import tqdm

    from pystanfldcrf.features.video import read_detections, video_features, write_csv_atomic

    try:
        dets = read_detections(args.detections)
        cap = cv2.VideoCapture(args.video)
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
        cap.release()
        last = int(dets["frame"].max()) if len(dets) else 0
        with tqdm(total=min(total, last) or None, unit="frame", desc="features") as bar:
            table = video_features(
                args.video, dets, args.calibration, ped_classes=args.ped_classes,
                vehicle_classes=args.vehicle_classes, min_score=args.min_score,
                road_mask=args.road_mask, mask_pattern=args.mask_pattern, hfov_deg=args.hfov,
                tau=args.tau, method=args.method, on_frame=bar.update)
        write_csv_atomic(table, args.output)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    n_tracks = table["track_id"].nunique()
    print(f"wrote {args.output}: {len(table)} rows, {n_tracks} track(s), "
          f"{table.shape[1]} columns")
    return 0
