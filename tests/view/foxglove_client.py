"""An independent Foxglove WebSocket client for tests/view.rs: the `websockets` library for
the socket, the protocol as its spec says (foxglove/ws-protocol, docs/spec.md), and the
messages decoded by mcap_ros2's CDR decoder from the schemas the server advertised.

usage: foxglove_client.py ws://HOST:PORT SECONDS
Prints one JSON object per message received (topic, log_time, and every decoded field), then a
summary line {"summary": ...}.
"""
import json
import struct
import sys
import time

from mcap_ros2._dynamic import generate_dynamic
from websockets.sync.client import connect


def as_plain(value):
    """A decoded message as JSON values, a nested message (an arm) as an object."""
    if hasattr(value, "__slots__"):
        return {k: as_plain(getattr(value, k)) for k in value.__slots__}
    return value


url, seconds = sys.argv[1], float(sys.argv[2])
with connect(url, subprotocols=["foxglove.websocket.v1"], max_size=None) as ws:
    assert ws.subprotocol == "foxglove.websocket.v1", ws.subprotocol
    info = json.loads(ws.recv())
    assert info["op"] == "serverInfo", info
    adv = json.loads(ws.recv())
    assert adv["op"] == "advertise", adv
    decoders, topics = {}, {}
    subs = []
    for i, ch in enumerate(adv["channels"]):
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg", ch
        decoders[100 + i] = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
        topics[100 + i] = ch["topic"]
        subs.append({"id": 100 + i, "channelId": ch["id"]})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    counts = {t: 0 for t in topics.values()}
    statuses = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            m = ws.recv(timeout=max(0.01, end - time.monotonic()))
        except TimeoutError:
            break
        if isinstance(m, str):
            statuses.append(json.loads(m))
            continue
        assert m[0] == 0x01, m[0]
        sub, log_time = struct.unpack_from("<IQ", m, 1)
        msg = decoders[sub](m[13:])
        counts[topics[sub]] += 1
        print(json.dumps({"topic": topics[sub], "log_time": log_time, **as_plain(msg)}))
    print(json.dumps({"summary": {"counts": counts, "statuses": statuses, "server": info["name"]}}))
