#!/usr/bin/env python3
"""A Foxglove WebSocket client written from the protocol's spec: connects to an omnirange
live view (`omnirange run --foxglove HOST:PORT`), subscribes to every advertised channel
(also the ones advertised later) and counts the messages it receives per topic for
--seconds (or, with --until-schemas, until a message of each named schema has arrived,
--seconds at most). Prints one JSON object: the topics with their schema names and message
counts.

    python examples/foxglove_probe.py ws://127.0.0.1:8765 --seconds 10
    python examples/foxglove_probe.py ws://127.0.0.1:8765 --seconds 60 \
        --until-schemas foxglove.LaserScan,foxglove.Grid
"""

import argparse
import json
import struct
import time
from collections import Counter

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

# The Foxglove SDK's server speaks "foxglove.sdk.v1", the successor of "foxglove.websocket.v1"
# with the same serverInfo / advertise / subscribe / message-data messages used here.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("url")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--until-schemas", default="",
                   help="comma-separated schema names: stop once each has had a message")
    args = p.parse_args()
    wanted = {s for s in args.until_schemas.split(",") if s}
    channels, subscribed, counts = {}, {}, Counter()
    server_name = None
    deadline = time.time() + args.seconds
    with connect(args.url, subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None) as ws:
        next_sub = 1
        while time.time() < deadline:
            try:
                frame = ws.recv(timeout=max(0.05, deadline - time.time()))
            except (TimeoutError, ConnectionClosed):
                break  # time is up, or the server stopped (the run ended)
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "serverInfo":
                    server_name = msg.get("name")
                elif msg.get("op") == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        subscribed[next_sub] = ch["id"]
                        subs.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame and frame[0] == MESSAGE_DATA:
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                ch = channels.get(subscribed.get(sub_id))
                if ch is not None:
                    counts[ch["topic"]] += 1
                    seen = {c.get("schemaName") for c in channels.values() if counts[c["topic"]] > 0}
                    if wanted and wanted <= seen:
                        break
    print(json.dumps({
        "server": server_name,
        "subprotocol": ws.subprotocol,
        "topics": {ch["topic"]: {"schema": ch.get("schemaName"), "messages": counts[ch["topic"]]} for ch in channels.values()},
    }))


if __name__ == "__main__":
    main()
