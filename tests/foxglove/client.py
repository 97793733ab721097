"""A Foxglove WebSocket viewer that is not SAREx's: it speaks the protocol with the Python
`websockets` client, subscribes to the topics asked for, and prints what it sees as JSON lines
(stdout) until the server closes the connection:

  {"op": "connected", "subprotocol": ...}
  {"op": "serverInfo", ...}                      as the server sent it
  {"op": "advertised", "channels": [...]}        every channel advertised before subscribing
  {"op": "subscribed", "topics": [...]}
  {"op": "message", "topic": ..., "log_time": ns, "payload": "<the message's JSON text>"}
  {"op": "status", ...}                          as the server sent it

Usage: client.py ws://HOST:PORT --topic T [--topic T ...]
"""

import argparse
import json
import struct
import sys

from websockets.sync.client import connect

# The Foxglove SDK's server speaks the v1 messages under this subprotocol name (a client
# offering only the legacy "foxglove.websocket.v1" is refused).
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def out(record):
    print(json.dumps(record), flush=True)


def main():
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("url")
    args.add_argument("--topic", action="append", required=True)
    args.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for each message")
    a = args.parse_args()

    # (no proxy from the environment, no compression, no size limit: a basis grid is ~0.5 MB)
    with connect(a.url, subprotocols=[SUBPROTOCOL], compression=None, proxy=None,
                 max_size=None, ping_interval=None, open_timeout=10) as ws:
        out({"op": "connected", "subprotocol": ws.subprotocol})
        channels = {}
        while not all(t in channels for t in a.topic):
            message = json.loads(ws.recv(timeout=a.timeout))
            if message["op"] == "serverInfo":
                out(message)
            elif message["op"] == "advertise":
                for channel in message["channels"]:
                    channels[channel["topic"]] = channel
        out({"op": "advertised", "channels": list(channels.values())})
        subscriptions = {i: channels[t] for i, t in enumerate(a.topic)}
        ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subscriptions.items()],
        }))
        out({"op": "subscribed", "topics": a.topic})
        for frame in ws:  # ends when the server closes
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "status":
                    out(message)
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            out({"op": "message", "topic": subscriptions[subscription]["topic"],
                 "log_time": log_time, "payload": frame[13:].decode("utf-8")})
    return 0


if __name__ == "__main__":
    sys.exit(main())
