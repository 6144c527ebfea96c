"""A minimal client of the Foxglove WebSocket protocol, to check and load the live server:
``python -m deploy.foxglove.client [--port 8765] [--seconds 10] [--topic T ...]``.

It connects (subprotocol ``foxglove.sdk.v1``, or the older ``foxglove.websocket.v1``),
subscribes to every advertised channel (or those of ``--topic``) as the server advertises them,
and counts the message-data frames per topic (opcode 1: subscription id u32, log time u64,
payload), checking that each payload is JSON. Needs the ``websockets`` package (test extra).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from collections import Counter
from collections.abc import Iterable, Sequence


async def count_messages(
    port: int,
    topics: Iterable[str] | None = None,
    seconds: float = 10.0,
    enough: int | None = None,
    connect_timeout: float = 30.0,
) -> dict[str, int]:
    """Messages received per topic within ``seconds`` of connecting (or until every topic of
    ``topics`` has ``enough``)."""
    import websockets

    want = set(topics) if topics is not None else None
    got: Counter = Counter()
    subs: dict[int, str] = {}
    deadline = time.monotonic() + connect_timeout
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}",
                subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                max_size=None,
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    end = time.monotonic() + seconds
    async with ws:
        while time.monotonic() < end:
            if want is not None and enough is not None and all(got[t] >= enough for t in want):
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except asyncio.TimeoutError:
                continue
            except websockets.exceptions.ConnectionClosed:  # the server ended (the run did)
                break
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") != "advertise":
                    continue
                new = []
                for c in op["channels"]:
                    if want is None or c["topic"] in want:
                        if c.get("encoding") != "json":
                            raise ValueError(f"{c['topic']}: encoding {c.get('encoding')!r}")
                        subs[len(subs) + 1] = c["topic"]
                        new.append({"id": len(subs), "channelId": c["id"]})
                if new:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame[0] == 1:
                sub = int.from_bytes(frame[1:5], "little")
                json.loads(frame[13:])
                got[subs[sub]] += 1
    return dict(got)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.foxglove.client", description=__doc__)
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--topic", action="append", default=None)
    args = p.parse_args(argv)
    got = asyncio.run(count_messages(args.port, args.topic, args.seconds))
    json.dump(got, sys.stdout, indent=2, sort_keys=True)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
