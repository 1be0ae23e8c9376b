"""A Foxglove viewer stand-in for bench/b_recording.py: subscribes to every channel the
server advertises and counts what arrives, in a process of its own (its CPU is not the
robot's).

    python -m bench.foxglove_client PORT

Prints ``subscribed N`` once it has subscribed to N channels, then on SIGTERM one JSON line
with the messages and bytes received.
"""
from __future__ import annotations

import asyncio
import json
import signal
import sys

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


async def watch(port: int, counts: dict, stop: asyncio.Event) -> None:
    import websockets
    from websockets.typing import Subprotocol

    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
                                  max_size=None) as ws:
        subscribed: set[int] = set()
        announced = False
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                if subscribed and not announced:   # the first batch of adverts is in
                    announced = True
                    print(f"subscribed {len(subscribed)}", flush=True)
                continue
            if isinstance(frame, bytes):
                if frame and frame[0] == MESSAGE_DATA:
                    counts["messages"] += 1
                    counts["bytes"] += len(frame)
                continue
            message = json.loads(frame)
            if message.get("op") == "advertise":
                new = [c["id"] for c in message["channels"] if c["id"] not in subscribed]
                subscribed.update(new)
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": channel, "channelId": channel} for channel in new]}))


def main(argv: list[str]) -> int:
    port = int(argv[0])
    counts = {"messages": 0, "bytes": 0}

    async def run() -> None:
        stop = asyncio.Event()
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
        await watch(port, counts, stop)

    asyncio.run(run())
    print(json.dumps(counts), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
