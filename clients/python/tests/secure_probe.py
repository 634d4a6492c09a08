"""Used by tests/e2e/python_client.rs against `omnirange run --secure`: prints one JSON line
with what a client without a certificate, the observer certificate and a ranger's certificate
could do. Arguments: ENDPOINT TLS_DIR FLEET."""

import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import zenoh  # noqa: E402

import omnirange_client as omr  # noqa: E402

endpoint, tls_dir, fleet = sys.argv[1:4]
out = {}
try:
    # The fleet CA is trusted, but no certificate of our own: the handshake must fail.
    bare = zenoh.Config()
    bare.insert_json5("mode", '"client"')
    bare.insert_json5("connect/endpoints", json.dumps([endpoint]))
    bare.insert_json5("scouting/multicast/enabled", "false")
    bare.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": os.path.join(tls_dir, "ca.pem")}))
    zenoh.open(bare).close()
    out["no_certificate_connected"] = True
except Exception as e:  # noqa: BLE001 - zenoh raises a plain ZError
    out["no_certificate_connected"] = False
    out["no_certificate_error"] = str(e)[:200]

observer = zenoh.open(omr.zenoh_config(endpoint, tls_dir=tls_dir, tls_name="client"))
replies = [r for r in observer.get(omr.keys.map_snapshot(fleet), timeout=10) if r.ok is not None]
out["observer_map_replies"] = len(replies)
if replies:
    out["observer_map_scans"] = omr.decode(replies[0].ok.payload.to_bytes())["scans_merged"]
observer.close()

# A ranger's certificate publishes a histogram far ahead of the trainer's: the rangers must
# never adopt it.
with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "proto", "testdata", "histogram_update_full.bin"), "rb") as f:
    forged = omr.decode(f.read())
forged.update({"fleet": fleet, "trainer_id": "t1", "version": 10**9})
intruder = zenoh.open(omr.zenoh_config(endpoint, tls_dir=tls_dir, tls_name="ranger-r2"))
time.sleep(0.5)
for _ in range(5):
    intruder.put(omr.keys.histogram(fleet), omr.encode("HistogramUpdate", forged))
time.sleep(1.0)
intruder.close()
out["forged_histograms_sent"] = 5

# The same ranger certificate (r2's) publishes a plausible scan of robot r1 on r1's key: the
# access control must refuse it (without --secure the aggregator would merge it as r1's).
import math  # noqa: E402
bearings = [-math.pi + 2 * math.pi * i / 360 for i in range(360)]
intruder = zenoh.open(omr.zenoh_config(endpoint, tls_dir=tls_dir, tls_name="ranger-r2"))
time.sleep(0.5)
for k in range(3):
    scan = omr.range_scan("r1", 900 + k, time.time_ns(), bearings, [2.0] * 360, [omr.FLAG_HIT] * 360, (1.0, 1.0, 0.0))
    intruder.put(omr.keys.scan(fleet, "r1"), scan)
time.sleep(1.0)
intruder.close()
out["forged_scans_sent"] = 3
print(json.dumps(out), flush=True)
