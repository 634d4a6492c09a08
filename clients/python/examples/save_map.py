#!/usr/bin/env python3
"""Query a running fleet's merged map (the aggregator's snapshot queryable) and save it as a
greyscale PNG: black occupied, white free, grey unknown; row 0 of the image is the highest y.

    python save_map.py --connect tcp/127.0.0.1:7447 --fleet plant --out map.png

Needs only the `eclipse-zenoh` package (the PNG is written with the standard library).
"""

import argparse
import os
import struct
import sys
import zlib

import zenoh

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import omnirange_client as omr  # noqa: E402


def write_png(path: str, rows) -> None:
    """8-bit greyscale PNG; `rows` top to bottom."""
    height, width = len(rows), len(rows[0])
    raw = b"".join(b"\0" + bytes(row) for row in rows)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", required=True)
    p.add_argument("--fleet", required=True)
    p.add_argument("--out", default="map.png")
    p.add_argument("--timeout-s", type=float, default=10.0)
    args = p.parse_args()

    session = zenoh.open(omr.zenoh_config(args.connect))
    snapshot = None
    for reply in session.get(omr.keys.map_snapshot(args.fleet), timeout=args.timeout_s):
        if reply.ok is not None:
            snapshot = omr.decode(reply.ok.payload.to_bytes(), expect="MapSnapshot")
            break
        print(f"error reply: {reply.err.payload.to_string()}", file=sys.stderr)
    session.close()
    if snapshot is None:
        sys.exit(f"no map snapshot from omnirange/{args.fleet}/map within {args.timeout_s} s")
    grid, x0, y0 = omr.map_grid(snapshot)
    if not grid:
        sys.exit("the map is empty (no scan merged yet)")
    shade = lambda v: 0 if v > 0 else (255 if v < 0 else 128)
    write_png(args.out, [[shade(v) for v in row] for row in reversed(grid)])
    occupied = sum(v > 0 for row in grid for v in row)
    free = sum(v < 0 for row in grid for v in row)
    print(f"{args.out}: {len(grid[0])} x {len(grid)} cells of {snapshot['resolution_m']} m from cell ({x0}, {y0}); "
          f"{occupied} occupied, {free} free; {snapshot['scans_merged']} scans merged")


if __name__ == "__main__":
    main()
