"""The wire test vectors (proto/testdata) decoded by the Python client and re-encoded byte for
byte; the decoder's refusals. Standard library only: `python3 -m unittest discover tests`."""

import glob
import json
import math
import os
import struct
import sys
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
import omnirange_client as omr  # noqa: E402
from omnirange_client import messages  # noqa: E402

TESTDATA = os.path.join(HERE, "..", "..", "..", "proto", "testdata")


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(decoded, expected, path="") -> None:
    """Equal, with JSON's shortest decimal form of an f32 read back through f32."""
    if isinstance(expected, dict):
        assert isinstance(decoded, dict) and set(decoded) - {"kind"} == set(expected), f"{path}: keys {set(decoded)} vs {set(expected)}"
        for k in expected:
            same(decoded[k], expected[k], f"{path}.{k}")
    elif isinstance(expected, list):
        assert isinstance(decoded, list) and len(decoded) == len(expected), f"{path}: {decoded} vs {expected}"
        for i, (d, e) in enumerate(zip(decoded, expected)):
            same(d, e, f"{path}[{i}]")
    elif isinstance(expected, float) and isinstance(decoded, float):
        assert decoded == expected or decoded == f32(expected), f"{path}: {decoded} vs {expected}"
    else:
        assert decoded == expected, f"{path}: {decoded!r} vs {expected!r}"


class WireVectors(unittest.TestCase):
    def vectors(self):
        bins = sorted(glob.glob(os.path.join(TESTDATA, "*.bin")))
        self.assertGreaterEqual(len(bins), 6, f"test vectors in {TESTDATA}")
        for path in bins:
            with open(path, "rb") as f:
                payload = f.read()
            with open(path[:-4] + ".json") as f:
                expected = json.load(f)
            yield os.path.basename(path), payload, expected

    def test_every_vector_decodes_to_its_json_and_encodes_back_byte_for_byte(self):
        kinds = set()
        for name, payload, expected in self.vectors():
            with self.subTest(name):
                decoded = omr.decode(payload)
                same(decoded, expected, name)
                kinds.add(decoded["kind"])
                self.assertEqual(omr.encode(decoded["kind"], decoded), payload, name)
        self.assertEqual(kinds, set(messages.SCHEMAS), "a vector of every message kind")

    def test_range_scan_helper_writes_the_real_camera_vector(self):
        with open(os.path.join(TESTDATA, "range_scan_real_camera.bin"), "rb") as f:
            payload = f.read()
        m = omr.decode(payload)
        built = omr.range_scan(m["robot_id"], m["seq"], m["stamp_ns"], m["bearings_rad"], m["ranges_m"], m["flags"],
                               (m["odometry_pose"]["x_m"], m["odometry_pose"]["y_m"], m["odometry_pose"]["yaw_rad"]),
                               None, histogram_version=m["histogram_version"],
                               calibration_version=m["calibration_version"], frame_seq=m["frame_seq"])
        self.assertEqual(built, payload)

    def test_bad_payloads_are_refused_with_the_reason(self):
        with open(os.path.join(TESTDATA, "range_scan_simulated.bin"), "rb") as f:
            good = f.read()
        cases = {
            "truncated": good[:-3],
            "bad magic": b"XMNR" + good[4:],
            "schema version": good[:4] + b"\x02\x00" + good[6:],
            "trailing bytes": good + b"\x00",
            "unknown message kind": good[:6] + b"\x09" + good[7:],
        }
        for reason, payload in cases.items():
            with self.subTest(reason):
                with self.assertRaises(omr.DecodeError) as ctx:
                    omr.decode(payload)
                self.assertIn(reason, str(ctx.exception))
        scan = omr.decode(good)
        scan["ranges_m"][1] = math.nan
        with self.assertRaisesRegex(omr.DecodeError, r"ranges_m\[1\]"):
            omr.encode("RangeScan", scan)
        with self.assertRaisesRegex(omr.DecodeError, "wrong kind"):
            omr.decode(good, expect="MapSnapshot")

    def test_varint_and_zigzag_rules_of_wire_md(self):
        from omnirange_client.bincode import Reader, Writer

        for value, encoded in [(251, b"\xfb\xfb\x00"), (65536, b"\xfc\x00\x00\x01\x00"), (250, b"\xfa")]:
            w = Writer()
            w.varint(value)
            self.assertEqual(w.bytes(), encoded)
            self.assertEqual(Reader(encoded).varint("u64"), value)
        w = Writer()
        w.signed(-200)
        self.assertEqual(w.bytes(), b"\xfb\x8f\x01")
        self.assertEqual(Reader(b"\xfb\x8f\x01").signed(), -200)

    def test_headers_have_the_documented_layout(self):
        self.assertEqual(omr.FrameHeader.stride_bytes.offset, 56)
        self.assertEqual(omr.FrameHeader.pixel_format.offset, 60)
        self.assertEqual(omr.FrameHeader.ground_truth_pose.offset, 88)
        self.assertEqual(omr.LaserHeader.ground_truth_pose.offset, 104)
        self.assertEqual(omr.padded_stride(641, omr.BGR8, 64), 1984)


if __name__ == "__main__":
    unittest.main()
