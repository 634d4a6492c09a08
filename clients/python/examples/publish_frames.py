#!/usr/bin/env python3
"""Publish a robot's camera frames into a running omnirange fleet, as a vendor camera driver
would: from a folder of images or an OpenCV VideoCapture, in any pixel format omnirange reads,
with padded rows if asked, through iceoryx2 shared memory.

    # a folder rendered by `omnirange render SCENARIO --robot r1 --all-frames --camera-only`
    python publish_frames.py --endpoints out/run/endpoints.json --robot r1 --images frames/
    # a USB camera, 64-byte aligned BGR rows, at 10 Hz
    python publish_frames.py --iox-prefix omnirange_ --fleet plant --robot r1 --camera 0 --align 64

Pacing: under `lock_step` (endpoints.json says which) each frame waits for its consumer's
acknowledgement, so no frame is lost while the ranger waits for the trainer's histogram; under
`real_time` (or `--rate-hz`) frames go out at the rate whatever the consumer does. Poses come
from `<robot>_poses.csv` beside the images (odometry and, in simulation, ground truth); without
one the odometry is 0 and the ground truth NaN, as on a real robot without a base driver.
Prints one JSON line at the end: {"robot_id", "frames_published", "resent"}.
"""

import argparse
import csv
import glob
import json
import math
import os
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import omnirange_client as omr  # noqa: E402

FORMATS = {"rgb8": omr.RGB8, "bgr8": omr.BGR8, "rgba8": omr.RGBA8, "bgra8": omr.BGRA8, "yuyv": omr.YUYV}


def to_format(bgr: np.ndarray, fmt: int) -> np.ndarray:
    """An OpenCV BGR image as rows of `fmt` bytes (h x row_bytes)."""
    h, w = bgr.shape[:2]
    if fmt == omr.BGR8:
        out = bgr
    elif fmt == omr.RGB8:
        out = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    elif fmt == omr.BGRA8:
        out = cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    elif fmt == omr.RGBA8:
        out = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA)
    else:
        out = bgr_to_yuyv(bgr)
    return np.ascontiguousarray(out).reshape(h, -1)


def bgr_to_yuyv(bgr: np.ndarray) -> np.ndarray:
    """ITU-R BT.601 limited range, chroma averaged over each pair of pixels: Y0 U Y1 V."""
    b, g, r = [bgr[:, :, i].astype(np.float64) for i in range(3)]
    y = 16 + (65.481 * r + 128.553 * g + 24.966 * b) / 255
    u = 128 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255
    v = 128 + (112.0 * r - 93.786 * g - 18.214 * b) / 255
    u = (u[:, 0::2] + u[:, 1::2]) / 2
    v = (v[:, 0::2] + v[:, 1::2]) / 2
    h, w = y.shape
    out = np.empty((h, w * 2), np.float64)
    out[:, 0::4], out[:, 2::4] = y[:, 0::2], y[:, 1::2]
    out[:, 1::4], out[:, 3::4] = u, v
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def read_poses(path):
    if not path or not os.path.exists(path):
        return {}
    with open(path) as f:
        rows = csv.DictReader(f)
        return {
            int(r["seq"]): (
                (float(r["odometry_x_m"]), float(r["odometry_y_m"]), float(r["odometry_yaw_rad"])),
                (float(r["ground_truth_x_m"]), float(r["ground_truth_y_m"]), float(r["ground_truth_yaw_rad"])),
            )
            for r in rows
        }


def frames_from(args):
    """(seq, BGR image) pairs from the folder or the camera."""
    if args.images:
        paths = sorted(glob.glob(os.path.join(args.images, args.pattern)))
        if not paths:
            sys.exit(f"no images matching {args.pattern} in {args.images}")
        for seq, path in enumerate(paths[: args.count or None]):
            image = cv2.imread(path, cv2.IMREAD_COLOR)
            if image is None:
                sys.exit(f"cannot read {path}")
            yield seq, image
        return
    capture = cv2.VideoCapture(args.camera)
    if not capture.isOpened():
        sys.exit(f"cannot open camera {args.camera}")
    seq = 0
    while args.count == 0 or seq < args.count:
        ok, image = capture.read()
        if not ok:
            return
        yield seq, image
        seq += 1


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--endpoints", help="run/endpoints.json of `omnirange run` (prefix, fleet, pacing)")
    p.add_argument("--iox-prefix", help="iceoryx2 prefix (else from --endpoints)")
    p.add_argument("--fleet", help="fleet name (else from --endpoints)")
    p.add_argument("--robot", required=True)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of images, sent in name order")
    src.add_argument("--camera", type=int, help="OpenCV VideoCapture index")
    p.add_argument("--pattern", default="*_omni.png", help="image file pattern in --images")
    p.add_argument("--poses", help="poses CSV (default: <images>/<robot>_poses.csv)")
    p.add_argument("--format", choices=sorted(FORMATS), default="bgr8")
    p.add_argument("--align", type=int, default=1, help="pad every row to a multiple of this many bytes")
    p.add_argument("--rate-hz", type=float, help="send at this rate instead of waiting for acknowledgements")
    p.add_argument("--count", type=int, default=0, help="stop after this many frames (0: all)")
    p.add_argument("--glitch", action="append", default=[], metavar="SEQ:KIND",
                   help="what a glitching driver sends, for tests: at frame SEQ, 'nan_odometry' sends "
                        "that frame with odometry x = NaN; 'max_seq' first sends an extra frame "
                        "numbered 2^64-1 (repeatable)")
    p.add_argument("--connect-timeout-s", type=float, default=60.0)
    p.add_argument("--ack-timeout-s", type=float, default=120.0)
    args = p.parse_args()

    info = omr.endpoints(os.path.dirname(args.endpoints)) if args.endpoints else {}
    prefix = args.iox_prefix or info.get("iox_prefix")
    fleet = args.fleet or info.get("fleet")
    if not prefix or not fleet:
        sys.exit("give --endpoints, or --iox-prefix and --fleet")
    lock_step = args.rate_hz is None and info.get("pacing", "real_time") == "lock_step"
    rate_hz = args.rate_hz or 10.0
    fmt = FORMATS[args.format]
    poses = read_poses(args.poses or (args.images and os.path.join(args.images, f"{args.robot}_poses.csv")))

    glitches = {}
    for g in args.glitch:
        at, kind = g.split(":", 1)
        if kind not in ("nan_odometry", "max_seq"):
            sys.exit(f"--glitch {g}: KIND is nan_odometry or max_seq")
        glitches.setdefault(int(at), set()).add(kind)
    publisher = None
    published = resent = glitches_sent = 0
    for seq, bgr in frames_from(args):
        h, w = bgr.shape[:2]
        stride = omr.padded_stride(w, fmt, args.align)
        rows = to_format(bgr, fmt)
        if publisher is None:
            publisher = omr.CameraPublisher(prefix, fleet, args.robot, stride * h)
            started = time.monotonic()
            while publisher.subscribers() == 0:
                if time.monotonic() - started > args.connect_timeout_s:
                    sys.exit(f"no consumer on iceoryx2 service {omr.keys.frame_service(fleet, args.robot)} "
                             f"(prefix {prefix}) after {args.connect_timeout_s} s: check the prefix and fleet name")
                time.sleep(0.05)
            publisher.update_connections()
        odometry, truth = poses.get(seq, ((0.0, 0.0, 0.0), omr.NAN_POSE))
        kinds = glitches.get(seq, set())
        if "nan_odometry" in kinds:
            odometry = (float("nan"), odometry[1], odometry[2])
        header = omr.FrameHeader.new(args.robot, seq, time.time_ns(), w, h, stride, fmt, odometry, truth)

        def send(header=header):
            sample, view = publisher.loan(stride * h)
            dst = np.frombuffer(view, dtype=np.uint8).reshape(h, stride)
            dst[:, : rows.shape[1]] = rows  # the one copy: into shared memory, padding left as is
            publisher.send(sample, header)

        if "max_seq" in kinds:
            send(omr.FrameHeader.new(args.robot, 2**64 - 1, time.time_ns(), w, h, stride, fmt, odometry, truth))
            glitches_sent += 1
        glitches_sent += int("nan_odometry" in kinds)
        send()
        published += 1
        if lock_step:
            def again():
                nonlocal resent
                resent += 1
                send()

            if not publisher.wait_for_ack(seq, args.ack_timeout_s, resend=again):
                sys.exit(f"frame {seq}: no acknowledgement within {args.ack_timeout_s} s")
        else:
            time.sleep(max(0.0, 1.0 / rate_hz))
    print(json.dumps({"robot_id": args.robot, "frames_published": published, "resent": resent,
                      "glitches_sent": glitches_sent}), flush=True)


if __name__ == "__main__":
    main()
