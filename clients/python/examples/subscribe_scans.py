#!/usr/bin/env python3
"""Subscribe to a fleet's range scans over zenoh and print one line per scan.

    python subscribe_scans.py --connect tcp/127.0.0.1:7447 --fleet plant
    python subscribe_scans.py --connect tcp/127.0.0.1:7447 --fleet plant --robot r1 --json-out r1.json

Connects as a zenoh client to a public endpoint of the run (`omnirange run --listen`), with
multicast scouting off. Runs until Ctrl-C / SIGTERM, `--count` scans or `--max-s` seconds, then
(with --json-out) writes what it decoded: per robot the scan count and sequence numbers, and
every message it could not decode with the reason.
"""

import argparse
import json
import os
import signal
import sys
import threading
import time

import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import omnirange_client as omr  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True, help="a zenoh endpoint of the run, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--fleet", required=True)
    p.add_argument("--robot", help="only this robot's scans")
    p.add_argument("--count", type=int, default=0, help="stop after this many scans (0: no limit)")
    p.add_argument("--max-s", type=float, default=0.0, help="stop after this many seconds (0: no limit)")
    p.add_argument("--json-out", help="write the counts here at the end")
    p.add_argument("--quiet", action="store_true", help="no line per scan")
    args = p.parse_args()

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    lock = threading.Lock()
    robots, errors = {}, []

    def on_sample(sample):
        key = str(sample.key_expr)
        try:
            scan = omr.decode(sample.payload.to_bytes(), expect="RangeScan")
        except omr.DecodeError as e:
            with lock:
                errors.append({"key": key, "error": str(e)})
            return
        hits = sum(1 for f in scan["flags"] if f == omr.FLAG_HIT)
        with lock:
            r = robots.setdefault(scan["robot_id"], {"scans": 0, "seqs": [], "sensor": scan["sensor"]})
            r["scans"] += 1
            r["seqs"].append(scan["seq"])
            total = sum(x["scans"] for x in robots.values())
        if not args.quiet:
            pose = scan["odometry_pose"]
            print(f"{scan['robot_id']} seq {scan['seq']} {scan['sensor']}: {len(scan['ranges_m'])} beams, "
                  f"{hits} hits, odometry ({pose['x_m']:.2f}, {pose['y_m']:.2f}, {pose['yaw_rad']:.2f})", flush=True)
        if args.count and total >= args.count:
            stop.set()

    key = omr.keys.scan(args.fleet, args.robot) if args.robot else omr.keys.all_scans(args.fleet)
    session = zenoh.open(omr.zenoh_config(args.connect))
    subscriber = session.declare_subscriber(key, on_sample)
    print(f"subscribed to {key} via {args.connect}", flush=True)
    started = time.monotonic()
    while not stop.wait(0.1):
        if args.max_s and time.monotonic() - started > args.max_s:
            break
    subscriber.undeclare()
    session.close()
    with lock:
        result = {"key": key, "robots": robots, "decode_errors": errors}
    if args.json_out:
        with open(args.json_out + ".tmp", "w") as f:
            json.dump(result, f)
        os.replace(args.json_out + ".tmp", args.json_out)
    print(json.dumps({r: v["scans"] for r, v in robots.items()}), flush=True)


if __name__ == "__main__":
    main()
