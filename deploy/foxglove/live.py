"""The scene served live over the Foxglove WebSocket protocol (``lola launch --foxglove [PORT]``).

A ``foxglove-sdk`` WebSocket server (the ``foxglove`` extra: ``pip install lola-rca[foxglove]``)
in the recorder process, on 127.0.0.1:PORT (``DEFAULT_PORT`` 8765, Foxglove's default): every
channel the scene derives (``deploy.foxglove.scene``) is advertised when its first message
comes and logged with its stamp as log time. The server's own threads do the sending; the
hard loop is in another process and does nothing more for it. Open Foxglove or Lichtblick,
"Open connection", ``ws://localhost:PORT``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from typing import Any

DEFAULT_PORT = 8765
EXTRA = "foxglove"
log = logging.getLogger("lola.foxglove")


class LiveServer:
    """A Foxglove WebSocket server with one JSON channel per topic, made on first use."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        try:
            import foxglove
        except ImportError as exc:  # the optional extra
            raise RuntimeError(
                f"the live view needs foxglove-sdk: pip install 'lola-rca[{EXTRA}]'"
            ) from exc
        self._fg = foxglove
        self._context = foxglove.Context()
        self.server = foxglove.start_server(
            name="lola-rca", host=host, port=port, context=self._context
        )
        self.port = self.server.port
        self._channels: dict[str, Any] = {}
        self.sent = 0
        log.info("Foxglove live server on ws://%s:%d", host, self.port)

    def log(
        self, topic: str, schema_name: str, schema: Mapping[str, Any], data: bytes, t: float
    ) -> None:
        """Send one JSON message (``data``) on ``topic``, log time ``t`` (s since the epoch)."""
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
        if ch.has_sinks():
            ch.log(data, log_time=max(0, int(round(t * 1e9))))
            self.sent += 1

    def close(self) -> None:
        for ch in self._channels.values():
            ch.close()
        self.server.stop()
