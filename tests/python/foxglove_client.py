"""A Foxglove WebSocket client for tests/tests/foxglove.rs: it watches a live run the way the
Foxglove app does, and prints what it saw as one JSON line.

    foxglove_client.py URL N [--listen S] [--connect-within S]

It connects to URL with the subprotocol `foxglove.sdk.v1` (retrying until the monitor's
server is up), reads `serverInfo` and the `advertise`d channels, subscribes to `/run`,
`/swarm/poses`, `/swarm/scene` and `/uav/<i>/state` for i < N, and reads binary `messageData`
frames (opcode 1: u32 subscription id, u64 log time, payload) and `time` frames (opcode 2) until
the server closes the connection (the run ended) or S seconds passed. JSON payloads are parsed;
the scene (protobuf `foxglove.SceneUpdate`) is decoded just enough to list its entities.
"""

import json
import struct
import sys
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

# The SDK (0.30) speaks `foxglove.sdk.v1`, the successor of `foxglove.websocket.v1` (same frames;
# it refuses the old name with HTTP 400); `v1` has the schemas inline in `advertise`.
SUBPROTOCOL = "foxglove.sdk.v1"


def connect_retrying(url, within):
    deadline = time.monotonic() + within
    while True:
        try:
            return connect(url, subprotocols=[SUBPROTOCOL], open_timeout=2, max_size=None)
        except (OSError, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def fields(buf):
    """The (field number, value) pairs of a protobuf message; length-delimited values as bytes."""
    i, out = 0, []
    while i < len(buf):
        key, i = varint(buf, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            val, i = varint(buf, i)
        elif wire == 1:
            val, i = buf[i : i + 8], i + 8
        elif wire == 2:
            n, i = varint(buf, i)
            val, i = buf[i : i + n], i + n
        elif wire == 5:
            val, i = buf[i : i + 4], i + 4
        else:
            raise ValueError(f"protobuf wire type {wire}")
        out.append((num, val))
    return out


def varint(buf, i):
    shift = val = 0
    while True:
        b = buf[i]
        i += 1
        val |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            return val, i


def scene_entities(payload):
    """SceneUpdate.entities (field 2): each entity's (id, frame_id) (fields 3 and 2)."""
    ents = []
    for num, val in fields(payload):
        if num == 2:
            f = dict(fields(val))
            ents.append((f.get(3, b"").decode(), f.get(2, b"").decode()))
    return ents


def main():
    url, n = sys.argv[1], int(sys.argv[2])
    listen = float(sys.argv[sys.argv.index("--listen") + 1]) if "--listen" in sys.argv else 30
    within = (
        float(sys.argv[sys.argv.index("--connect-within") + 1])
        if "--connect-within" in sys.argv
        else 20
    )
    ws = connect_retrying(url, within)
    seen = {"subprotocol": ws.subprotocol, "topics": {}, "time": [], "closed": False}
    wanted = ["/run", "/swarm/poses", "/swarm/scene"] + [f"/uav/{i}/state" for i in range(n)]
    subs = {}
    deadline = time.monotonic() + listen
    try:
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                on_text(ws, json.loads(frame), seen, wanted, subs)
            else:
                on_binary(frame, seen, subs)
    except ConnectionClosed:
        seen["closed"] = True
    ws.close()
    print(json.dumps(seen))


def on_text(ws, msg, seen, wanted, subs):
    if msg["op"] == "serverInfo":
        seen["server"] = {"name": msg.get("name"), "capabilities": msg.get("capabilities")}
    elif msg["op"] == "advertise":
        mine = []
        for ch in msg["channels"]:
            seen["topics"][ch["topic"]] = {
                "encoding": ch["encoding"],
                "schemaName": ch["schemaName"],
                "messages": [],
            }
            if ch["topic"] in wanted:
                sub = len(subs) + 1
                subs[sub] = ch
                mine.append({"id": sub, "channelId": ch["id"]})
        if mine:
            ws.send(json.dumps({"op": "subscribe", "subscriptions": mine}))


def on_binary(frame, seen, subs):
    op = frame[0]
    if op == 2:
        seen["time"].append(struct.unpack_from("<Q", frame, 1)[0])
        return
    if op != 1:
        return
    sub, log_time = struct.unpack_from("<IQ", frame, 1)
    ch = subs[sub]
    payload = frame[13:]
    if ch["encoding"] == "json":
        body = json.loads(payload)
    else:
        body = {"entities": scene_entities(payload)}
    seen["topics"][ch["topic"]]["messages"].append({"log_time": log_time, "body": body})


if __name__ == "__main__":
    main()
