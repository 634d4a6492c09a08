"""omnirange_client: talk to an omnirange fleet from Python, written from `proto/README.md` and
`proto/WIRE.md` only (no compiled parts of its own).

- `decode(payload)` / `encode(kind, dict)` / `range_scan(...)`: the zenoh messages;
- `FrameHeader`, `LaserHeader`, `FrameAck`, `CameraPublisher`: the iceoryx2 side (needs the
  `iceoryx2` package);
- `keys`: every key and service name;
- `endpoints(run_dir)`: what `omnirange run` wrote to `run/endpoints.json`.
"""

import json
import os

from . import keys
from .bincode import DecodeError
from .frames import (BGR8, BGRA8, BYTES_PER_PIXEL, NAN_POSE, RGB8, RGBA8, YUYV, CameraPublisher,
                     FrameAck, FrameHeader, LaserHeader, padded_stride)
from .messages import FLAG_HIT, FLAG_HIT_UNTRUSTED, FLAG_MAX_RANGE, FLAG_MIN_RANGE, FLAG_REJECTED, decode, encode, range_scan

__version__ = "0.1.0"


def endpoints(run_dir: str) -> dict:
    """`<out>/run/endpoints.json` of a running `omnirange run` (README, "Joining a run")."""
    with open(os.path.join(run_dir, "endpoints.json")) as f:
        return json.load(f)


def zenoh_config(connect, mode: str = "client", tls_dir: str = None, tls_name: str = "client"):
    """A zenoh.Config that connects to `connect` (one endpoint or a list) with multicast
    scouting off, as omnirange's own services do. For a `--secure` fleet give `tls_dir` (the
    folder `omnirange certs` wrote, e.g. `out/run/certs`) and the certificate to use
    (`client`: an observer that may read scans, map updates and models and query the map)."""
    import zenoh

    if isinstance(connect, str):
        connect = [connect]
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    if tls_dir:
        cert, key = os.path.join(tls_dir, tls_name + ".pem"), os.path.join(tls_dir, tls_name + ".key")
        config.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": os.path.join(tls_dir, "ca.pem"), "enable_mtls": True,
            "connect_certificate": cert, "connect_private_key": key,
            "listen_certificate": cert, "listen_private_key": key,
        }))
    return config


def map_grid(snapshot: dict):
    """A decoded MapSnapshot or MapUpdate as (grid, x0_cell, y0_cell): `grid[row][col]` the
    log-odds in 1/16 (row 0 = lowest y), 0 where no tile covers the cell."""
    tiles = snapshot["tiles"]
    if not tiles:
        return [], 0, 0
    x0 = min(t["x0_cell"] for t in tiles)
    y0 = min(t["y0_cell"] for t in tiles)
    x1 = max(t["x0_cell"] + t["width"] for t in tiles)
    y1 = max(t["y0_cell"] + t["height"] for t in tiles)
    grid = [[0] * (x1 - x0) for _ in range(y1 - y0)]
    for t in tiles:
        cells = t["log_odds_q4"]
        for row in range(t["height"]):
            line = grid[t["y0_cell"] - y0 + row]
            col0 = t["x0_cell"] - x0
            line[col0 : col0 + t["width"]] = cells[row * t["width"] : (row + 1) * t["width"]]
    return grid, x0, y0


__all__ = [
    "BGR8", "BGRA8", "BYTES_PER_PIXEL", "CameraPublisher", "DecodeError", "FLAG_HIT", "FLAG_MAX_RANGE",
    "FLAG_HIT_UNTRUSTED", "FLAG_MIN_RANGE", "FLAG_REJECTED", "FrameAck", "FrameHeader", "LaserHeader", "NAN_POSE", "RGB8",
    "RGBA8", "YUYV", "decode", "encode", "endpoints", "keys", "map_grid", "padded_stride", "range_scan",
    "zenoh_config",
]
