#!/usr/bin/env python3
"""Rebuild a run's aggregator scan log in its merge order, from the robots' outboxes.

    tools/rebuild_scan_log.py <run out dir> <new dir>

Writes <new dir>/state/scans-0000000001.log: every scan of <run out dir>/state/outbox-*.log
in the order of <run out dir>/run/merges.csv (matched by robot and stamp). A restarted
aggregator on <new dir> (`omnirange aggregator --scenario ... --out <new dir> --run-dir
<new dir>/run`, stopped with SIGINT once ready) replays it one scan after another, each closure
search awaited, and `omnirange summarize --maps <new dir>` judges the result: the run's scans
in the run's order, without the live run's timing (BENCHMARKS.md, issue 29). Where the run's
own log was whole, the rebuilt one is byte-identical to it.

Record format (services/fleet/src/scan_log.rs): u32 length, u64 FNV-1a, then the encoded scan
(`OMNR`, schema u16, kind, flags, then bincode varint fields: robot_id, seq, stamp_ns, ...).
An outbox file starts with a 16-byte header (`OMOUTBX1`, u64 count).
"""
import csv
import os
import struct
import sys

OUTBOX_HEADER_BYTES = 16
RECORD_HEADER_BYTES = 12
ENVELOPE_BYTES = 8


def varint(b, i):
    """bincode's varint: < 251 inline, else a marker and a little-endian u16/u32/u64."""
    x = b[i]
    if x < 251:
        return x, i + 1
    size = {251: 2, 252: 4, 253: 8}[x]
    return int.from_bytes(b[i + 1:i + 1 + size], "little"), i + 1 + size


def outbox_records(path):
    b = open(path, "rb").read()
    i = OUTBOX_HEADER_BYTES
    while i + RECORD_HEADER_BYTES <= len(b):
        n = struct.unpack_from("<I", b, i)[0]
        record, payload = b[i:i + RECORD_HEADER_BYTES + n], b[i + RECORD_HEADER_BYTES:i + RECORD_HEADER_BYTES + n]
        i += RECORD_HEADER_BYTES + n
        j = ENVELOPE_BYTES
        length, j = varint(payload, j)
        robot = payload[j:j + length].decode()
        _seq, j = varint(payload, j + length)
        stamp, _ = varint(payload, j)
        yield (robot, stamp), record


def main():
    run, out = sys.argv[1], sys.argv[2]
    records = {}
    for name in os.listdir(os.path.join(run, "state")):
        if name.startswith("outbox-"):
            records.update(outbox_records(os.path.join(run, "state", name)))
    order = list(csv.DictReader(open(os.path.join(run, "run", "merges.csv"))))
    os.makedirs(os.path.join(out, "state"), exist_ok=True)
    missing = 0
    with open(os.path.join(out, "state", "scans-0000000001.log"), "wb") as log:
        for row in order:
            record = records.get((row["robot_id"], int(row["stamp_ns"])))
            if record is None:
                missing += 1
                continue
            log.write(record)
    print(f"{len(records)} scans in the outboxes, {len(order)} merges, {missing} not found")


if __name__ == "__main__":
    main()
