"""The scene served live over the Foxglove WebSocket protocol (``lola launch --foxglove [PORT]``).

A ``foxglove-sdk`` WebSocket server (the ``foxglove`` extra: ``pip install lola-rca[foxglove]``)
in the recorder process, on 127.0.0.1:PORT (``DEFAULT_PORT`` 8765, Foxglove's default): every
channel the scene derives (``deploy.foxglove.scene``) is advertised when its first message
comes and logged with its stamp as log time. The server's own threads do the sending; the
hard loop is in another process and does nothing more for it. Open Foxglove or Lichtblick,
"Open connection", ``ws://localhost:PORT``.

Every channel is latched: a client that subscribes gets the channel's latest message at once.
Why: a channel is advertised by its first message, which therefore never has a subscriber, and
some channels change seldom (the footholds once per plan); without the latch a client saw them
only at the next plan. The server has one sink for all its clients, so the latched message
reaches the clients already subscribed a second time (same log time; a panel that shows the
latest message is unchanged by it).
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Mapping
from typing import Any

DEFAULT_PORT = 8765
EXTRA = "foxglove"
log = logging.getLogger("lola.foxglove")


class LiveServer:
    """A Foxglove WebSocket server with one latched JSON channel per topic, made on first use."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        try:
            import foxglove
            from foxglove.websocket import ServerListener
        except ImportError as exc:  # the optional extra
            raise RuntimeError(
                f"the live view needs foxglove-sdk: pip install 'lola-rca[{EXTRA}]'"
            ) from exc
        self._fg = foxglove
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._latest: dict[str, tuple[bytes, int]] = {}  # topic: (data, log time ns)
        self._lock = threading.Lock()  # the server's threads call on_subscribe
        self.sent = 0
        self.latched = 0  # latest messages sent to new subscribers
        server = self

        class _Latch(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                server._send_latest(channel.topic)

        self.server = foxglove.start_server(
            name="lola-rca",
            host=host,
            port=port,
            context=self._context,
            server_listener=_Latch(),
        )
        self.port = self.server.port
        log.info("Foxglove live server on ws://%s:%d", host, self.port)

    def log(
        self, topic: str, schema_name: str, schema: Mapping[str, Any], data: bytes, t: float
    ) -> None:
        """Send one JSON message (``data``) on ``topic``, log time ``t`` (s since the epoch)."""
        stamp = max(0, int(round(t * 1e9)))
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channels[topic] = self._fg.Channel(
                    topic,
                    message_encoding="json",
                    schema=self._fg.Schema(
                        name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
                    ),
                    context=self._context,
                )
            self._latest[topic] = (data, stamp)
        if ch.has_sinks():
            ch.log(data, log_time=stamp)
            self.sent += 1

    def _send_latest(self, topic: str) -> None:
        with self._lock:
            ch, latest = self._channels.get(topic), self._latest.get(topic)
        if ch is not None and latest is not None:
            ch.log(latest[0], log_time=latest[1])
            self.latched += 1

    def close(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self.server.stop()
