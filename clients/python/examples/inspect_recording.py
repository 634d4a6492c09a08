#!/usr/bin/env python3
"""What an omnirange MCAP recording holds, read with the reference MCAP reader (PyPI `mcap`):
schemas, channels with their message counts, and the scans and the aggregator's pose corrections
per robot decoded from the raw channels with omnirange_client. Prints one JSON object.

    python examples/inspect_recording.py out/run.mcap
"""

import json
import sys
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from omnirange_client import decode  # noqa: E402


def main():
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    per_channel, scans, poses = Counter(), Counter(), Counter()
    schemas = set()
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            per_channel[channel.topic] += 1
            if schema is not None:
                schemas.add(f"{schema.name} ({schema.encoding})")
            if schema is not None and schema.name == "omnirange.RangeScan":
                scan = decode(message.data, expect="RangeScan")
                scans[scan["robot_id"]] += 1
            if schema is not None and schema.name == "omnirange.PoseCorrection":
                correction = decode(message.data, expect="PoseCorrection")
                poses[correction["robot_id"]] += 1
    print(json.dumps({
        "schemas": sorted(schemas),
        "channels": dict(per_channel),
        "scans_by_robot": dict(scans),
        "pose_corrections_by_robot": dict(poses),
    }))


if __name__ == "__main__":
    main()
