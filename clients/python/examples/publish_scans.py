#!/usr/bin/env python3
"""Publish RangeScans of a robot over zenoh: a robot of your own joining the map, or (what the
tests use it for) strays the aggregator must refuse.

    python publish_scans.py --connect tcp/127.0.0.1:7447 --fleet plant --robot x9 --count 5
    python publish_scans.py ... --robot r1 --key-robot r2     # on another robot's key
    python publish_scans.py ... --robot r2 --pose 1e5 3 0       # a pose 100 km away
    python publish_scans.py ... --robot r2 --stamp-ns 4102444800000000000   # stamped in 2100

Each scan: 360 beams at `--range-m` (hits), odometry `--pose X Y YAW`, no ground truth, stamped
now (or `--stamp-ns`), `seq` and `frame_seq` from `--first-seq`.
"""

import argparse
import math
import os
import sys
import time

import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import omnirange_client as omr  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True)
    p.add_argument("--fleet", required=True)
    p.add_argument("--robot", required=True, help="robot id in the message")
    p.add_argument("--key-robot", help="robot id in the key (default: --robot)")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--first-seq", type=int, default=0)
    p.add_argument("--range-m", type=float, default=2.0)
    p.add_argument("--pose", type=float, nargs=3, default=(1.0, 1.0, 0.0))
    p.add_argument("--stamp-ns", type=int, help="capture stamp of every scan (default: now)")
    args = p.parse_args()

    beams = 360
    bearings = [-math.pi + 2 * math.pi * i / beams for i in range(beams)]
    session = zenoh.open(omr.zenoh_config(args.connect))
    publisher = session.declare_publisher(omr.keys.scan(args.fleet, args.key_robot or args.robot),
                                          congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.5)  # let the subscription reach this session
    for i in range(args.count):
        seq = args.first_seq + i
        stamp_ns = args.stamp_ns if args.stamp_ns is not None else time.time_ns()
        payload = omr.range_scan(args.robot, seq, stamp_ns, bearings, [args.range_m] * beams,
                                 [omr.FLAG_HIT] * beams, args.pose)
        publisher.put(payload)
    time.sleep(0.5)
    publisher.undeclare()
    session.close()
    print(f"published {args.count} scans of {args.robot} on {omr.keys.scan(args.fleet, args.key_robot or args.robot)}")


if __name__ == "__main__":
    main()
