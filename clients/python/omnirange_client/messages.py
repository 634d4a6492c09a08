"""omnirange's six zenoh messages: the envelope, a schema per message, decode and encode.

Field order and types follow `proto/WIRE.md` (the Rust definitions are in
`proto/src/messages.rs`). A decoded message is a dict shaped like serde's JSON of the Rust
struct (`proto/testdata/*.json`): unit enum variants as strings (`"Omnicam"`), other variants
as `{"TwoClass": {...}}`, tuples as lists, `None` as `None`.
"""

import math
import re
import struct

from .bincode import DecodeError, Reader, Writer

MAGIC = b"OMNR"
SCHEMA_VERSION = 3
MAX_MESSAGE_BYTES = 32 * 1024 * 1024

POSE = ("struct", [("x_m", "f64"), ("y_m", "f64"), ("yaw_rad", "f64")])
TILE = ("struct", [("x0_cell", "i64"), ("y0_cell", "i64"), ("width", "u32"), ("height", "u32"), ("log_odds_q4", "i8vec")])
ENTRIES = ("vec", ("tuple", ["u32", "u64"]))
# x m, y m, yaw rad as a fixed array (`[f64; 3]`: no length on the wire).
POSE3 = ("tuple", ["f64", "f64", "f64"])

SCHEMAS = {
    "HistogramUpdate": (1, [
        ("fleet", "str"), ("trainer_id", "str"), ("version", "u64"),
        ("colour_space", ("enum", [("Rgb", None), ("Chromaticity", None), ("Hsv", None), ("C1c2c3", None)])),
        ("bins_per_channel", "u32"), ("entries", ENTRIES), ("total", "u64"),
        ("obstacle_entries", ENTRIES), ("obstacle_total", "u64"),
        ("rule", ("enum", [("OneClass", [("theta", "f64")]),
                           ("TwoClass", [("prior_ratio", "f64"), ("min_free_share", "f64")])])),
        ("decay", "f64"), ("nonfree_pixels", "u32"), ("grouped_pixels", "u32"), ("full", "bool"),
    ]),
    "CameraCalibration": (2, [
        ("fleet", "str"), ("camera_model_id", "str"), ("version", "u64"),
        ("range_model", ("enum", [
            ("Equiangular", [("viewpoint_height_m", "f64"), ("alpha_px_per_rad", "f64")]),
            ("Lookup", [("radius_px", "f64vec"), ("distance_m", "f64vec"),
                        ("viewpoint_height_m", "f64"), ("alpha_px_per_rad", "f64")]),
        ])),
    ]),
    "RangeScan": (3, [
        ("robot_id", "str"), ("seq", "u64"), ("stamp_ns", "u64"),
        ("sensor", ("enum", [("Omnicam", None), ("Laser", None)])),
        ("bearings_rad", "f32vec"), ("ranges_m", "f32vec"), ("flags", "u8vec"),
        ("odometry_pose", POSE), ("ground_truth_pose", ("option", POSE)),
        ("histogram_version", "u64"), ("calibration_version", "u64"), ("frame_seq", "u64"),
    ]),
    "MapUpdate": (4, [("fleet", "str"), ("seq", "u64"), ("resolution_m", "f64"), ("tiles", ("vec", TILE))]),
    "MapSnapshot": (5, [("fleet", "str"), ("scans_merged", "u64"), ("resolution_m", "f64"), ("tiles", ("vec", TILE))]),
    "MapChanges": (7, [
        ("fleet", "str"), ("seq", "u64"), ("resolution_m", "f64"), ("stamp_ns", "u64"),
        ("cells", ("vec", ("struct", [("x_cell", "i64"), ("y_cell", "i64"), ("occupied", "bool")]))),
    ]),
    "PoseCorrection": (6, [
        ("fleet", "str"), ("robot_id", "str"), ("seq", "u64"), ("frame_seq", "u64"), ("stamp_ns", "u64"),
        ("odometry_pose", POSE3), ("map_pose", POSE3),
    ]),
}
KIND_NAMES = {kind: name for name, (kind, _) in SCHEMAS.items()}

# RangeScan flags.
FLAG_HIT, FLAG_MAX_RANGE, FLAG_MIN_RANGE, FLAG_REJECTED = 0, 1, 2, 3
# A boundary the ranger does not trust (its colour model failed on the floor it just drove
# over): free space up to the range, no wall.
FLAG_HIT_UNTRUSTED = 4

_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _read(r: Reader, t, what: str):
    if isinstance(t, str):
        if t in ("u16", "u32", "u64"):
            return r.varint(t, what)
        return {
            "str": r.string, "i64": r.signed, "bool": r.boolean, "f64": r.f64, "f32": r.f32,
            "f32vec": r.f32_vec, "f64vec": r.f64_vec, "u8vec": r.u8_vec, "i8vec": r.i8_vec,
        }[t](what)
    kind = t[0]
    if kind == "struct":
        return {name: _read(r, ft, f"{what}.{name}") for name, ft in t[1]}
    if kind == "tuple":
        return [_read(r, ft, f"{what}[{i}]") for i, ft in enumerate(t[1])]
    if kind == "vec":
        return [_read(r, t[1], f"{what}[{i}]") for i in range(r.length(what))]
    if kind == "option":
        return _read(r, t[1], what) if r.option_tag(what) else None
    if kind == "enum":
        index = r.varint("u32", what + " variant")
        if index >= len(t[1]):
            raise DecodeError(f"{what}: variant {index} of {len(t[1])}")
        name, fields = t[1][index]
        if fields is None:
            return name
        return {name: {fname: _read(r, ft, f"{what}.{fname}") for fname, ft in fields}}
    raise TypeError(t)


def _write(w: Writer, t, value, what: str) -> None:
    if isinstance(t, str):
        if t in ("u16", "u32", "u64"):
            w.varint(int(value))
        elif t == "i64":
            w.signed(int(value))
        elif t in ("f64vec", "i8vec"):
            w.varint(len(value))
            for v in value:
                (w.f64 if t == "f64vec" else w.i8)(v)
        else:
            {"str": w.string, "bool": w.boolean, "f64": w.f64, "f32": w.f32,
             "f32vec": w.f32_vec, "u8vec": w.u8_vec}[t](value)
        return
    kind = t[0]
    if kind == "struct":
        for name, ft in t[1]:
            _write(w, ft, value[name], f"{what}.{name}")
    elif kind == "tuple":
        for ft, v in zip(t[1], value):
            _write(w, ft, v, what)
    elif kind == "vec":
        w.varint(len(value))
        for v in value:
            _write(w, t[1], v, what)
    elif kind == "option":
        if value is None:
            w.u8(0)
        else:
            w.u8(1)
            _write(w, t[1], value, what)
    elif kind == "enum":
        name = value if isinstance(value, str) else next(iter(value))
        names = [n for n, _ in t[1]]
        if name not in names:
            raise ValueError(f"{what}: unknown variant {name!r} (one of {names})")
        index = names.index(name)
        w.varint(index)
        fields = t[1][index][1]
        if fields is not None:
            for fname, ft in fields:
                _write(w, ft, value[name][fname], f"{what}.{fname}")
    else:
        raise TypeError(t)


def _invalid(field: str, reason: str):
    return DecodeError(f"invalid field {field}: {reason}")


def _check_pose(p, field: str):
    for k in ("x_m", "y_m", "yaw_rad"):
        if not math.isfinite(p[k]):
            raise _invalid(f"{field}.{k}", f"{p[k]} is not finite")


def check(name: str, m: dict) -> None:
    """The field checks of `proto::decode` that a client most often trips over (ids, scan
    lengths, ranges, flags, poses, tile sizes); raises DecodeError naming the field."""
    for field in ("fleet", "trainer_id", "robot_id", "camera_model_id"):
        if field in m and not _ID.match(m[field]):
            raise _invalid(field, f"{m[field]!r}: need 1-64 of [A-Za-z0-9_-]")
    if name == "RangeScan":
        n = len(m["bearings_rad"])
        if len(m["ranges_m"]) != n or len(m["flags"]) != n:
            raise _invalid("ranges_m", f"{n} bearings, {len(m['ranges_m'])} ranges, {len(m['flags'])} flags: need equal lengths")
        for i in range(n):
            if not math.isfinite(m["bearings_rad"][i]):
                raise _invalid(f"bearings_rad[{i}]", f"{m['bearings_rad'][i]} is not finite")
            r = m["ranges_m"][i]
            if not (math.isfinite(r) and r >= 0.0):
                raise _invalid(f"ranges_m[{i}]", f"{r} is not a finite range >= 0")
            if m["flags"][i] > FLAG_HIT_UNTRUSTED:
                raise _invalid(f"flags[{i}]", f"unknown flag {m['flags'][i]}")
        _check_pose(m["odometry_pose"], "odometry_pose")
        if m["ground_truth_pose"] is not None:
            _check_pose(m["ground_truth_pose"], "ground_truth_pose")
    if name == "PoseCorrection":
        for field in ("odometry_pose", "map_pose"):
            for i, v in enumerate(m[field]):
                if not (math.isfinite(v) and (i == 2 or abs(v) <= 1.0e6)):
                    raise _invalid(field, f"{m[field]} is not a finite pose within 1e6 m")
    if name in ("MapUpdate", "MapSnapshot"):
        if not (math.isfinite(m["resolution_m"]) and m["resolution_m"] > 0):
            raise _invalid("resolution_m", f"{m['resolution_m']} must be > 0")
        for i, t in enumerate(m["tiles"]):
            if len(t["log_odds_q4"]) != t["width"] * t["height"]:
                raise _invalid(f"tiles[{i}]", f"{len(t['log_odds_q4'])} cells for {t['width']}x{t['height']}")


def kind_of(payload: bytes) -> str:
    """The message name in an envelope (checks magic and version only)."""
    if len(payload) < 8:
        raise DecodeError(f"truncated: {len(payload)} bytes, the envelope needs 8")
    if payload[:4] != MAGIC:
        raise DecodeError(f"bad magic {bytes(payload[:4])!r} (expected b'OMNR')")
    version = struct.unpack("<H", payload[4:6])[0]
    if version != SCHEMA_VERSION:
        raise DecodeError(f"schema version {version}, this client reads {SCHEMA_VERSION}")
    kind = payload[6]
    if kind not in KIND_NAMES:
        raise DecodeError(f"unknown message kind {kind}")
    return KIND_NAMES[kind]


def decode(payload, expect: str = None) -> dict:
    """Decodes one zenoh payload: returns the message as a dict with its name under "kind".
    Raises DecodeError (naming what is wrong and where) for anything `proto::decode` rejects
    at the envelope or bincode level, and for the field checks of `check`."""
    payload = bytes(payload)
    if len(payload) > MAX_MESSAGE_BYTES:
        raise DecodeError(f"too large: {len(payload)} bytes (limit {MAX_MESSAGE_BYTES})")
    name = kind_of(payload)
    if expect is not None and name != expect:
        raise DecodeError(f"wrong kind: {name}, expected {expect}")
    r = Reader(payload, 8)
    message = _read(r, ("struct", SCHEMAS[name][1]), name)
    if r.offset != len(payload):
        raise DecodeError(f"{len(payload) - r.offset} trailing bytes after the {name}")
    check(name, message)
    message["kind"] = name
    return message


def encode(name: str, message: dict) -> bytes:
    """Encodes a message dict (as `decode` returns, "kind" optional) into a zenoh payload,
    after the same field checks."""
    kind, fields = SCHEMAS[name]
    check(name, message)
    w = Writer()
    w.out += MAGIC + struct.pack("<HBB", SCHEMA_VERSION, kind, 0)
    _write(w, ("struct", fields), message, name)
    return w.bytes()


def range_scan(robot_id: str, seq: int, stamp_ns: int, bearings_rad, ranges_m, flags, odometry_pose,
               ground_truth_pose=None, sensor: str = "Omnicam", histogram_version: int = 0,
               calibration_version: int = 0, frame_seq: int = None) -> bytes:
    """Encodes a RangeScan (poses as (x_m, y_m, yaw_rad); `ground_truth_pose` None on a real
    robot) for `omnirange/<fleet>/robot/<id>/scan`."""
    pose = lambda p: None if p is None else {"x_m": float(p[0]), "y_m": float(p[1]), "yaw_rad": float(p[2])}
    return encode("RangeScan", {
        "robot_id": robot_id, "seq": seq, "stamp_ns": stamp_ns, "sensor": sensor,
        "bearings_rad": [float(b) for b in bearings_rad], "ranges_m": [float(r) for r in ranges_m],
        "flags": [int(f) for f in flags], "odometry_pose": pose(odometry_pose),
        "ground_truth_pose": pose(ground_truth_pose), "histogram_version": histogram_version,
        "calibration_version": calibration_version, "frame_seq": seq if frame_seq is None else frame_seq,
    })
