"""Reading recordings back: an MCAP file's messages by topic, as dicts, from complete and cut files.

A complete file (the recorder closed it) is read with mcap's seeking reader through its summary
and index. A file cut short (the recorder was killed, the disk filled up) has no summary and
its last record may be incomplete: such a file reads only with the non-seeking reader, in file
order (the reader's log-time ordering would load everything first and fail on the cut). The
reader stops cleanly at the first incomplete or corrupt record and says so: ``Recording``
tells how many messages were read and whether (and why) the file was cut.

Messages come in file order (the recorder's write order) in both cases, so the two kinds of
file give the same sequence up to the cut.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader

#: what a cut or damaged file raises inside the mcap readers
_CUT_ERRORS = (McapError, struct.error, EOFError, ValueError, KeyError, IndexError, OSError)


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded message: its topic, times (s) and content (the JSON decoded; None if not)."""

    topic: str
    log_time: float  # when the recorder received it (wall clock; lockstep: epoch + group time)
    publish_time: float  # the message's own t (the record's publish time if it has none)
    schema: str  # the MCAP schema name: the message schema id, e.g. "lola.telemetry/1"
    data: Any
    raw: bytes


class Recording:
    """An MCAP recording, read by iterating ``messages()``.

    Afterwards ``count``, ``truncated`` and ``error`` say what was read. ``truncated`` is True
    when the file has no valid summary/footer: the messages up to the cut are still delivered.
    ``error`` names what stopped the reading (None for a complete read).
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such recording")
        self.count = 0
        self.truncated: bool | None = None  # known after the first messages() call
        self.error: str | None = None
        self.metadata: dict[str, dict[str, str]] = {}

    def is_complete(self) -> bool:
        """True if the file has its summary and footer (it was closed cleanly)."""
        with open(self.path, "rb") as f:
            try:
                return SeekingReader(f, validate_crcs=True).get_summary() is not None
            except _CUT_ERRORS:
                return False

    def messages(
        self, topics: str | Iterable[str] | None = None, *, group_only: bool = False
    ) -> Iterator[RecordedMessage]:
        """The messages on ``topics`` (all if None) in file order, decoded from JSON.

        ``group_only``: only the group's channels and the recorder's (``lola/...``,
        ``recorder/...``), not the Foxglove scene's (``/...``: neither decoded nor counted)."""
        wanted = (
            [topics] if isinstance(topics, str) else (list(topics) if topics is not None else None)
        )
        self.count = 0
        self.error = None
        self.metadata = {}
        complete = self.is_complete()
        self.truncated = not complete
        with open(self.path, "rb") as f:
            if complete:
                reader: Any = SeekingReader(f, validate_crcs=True)
                it = reader.iter_messages(topics=wanted, log_time_order=False)
                for schema, channel, message in it:
                    if group_only and channel.topic.startswith("/"):
                        continue
                    self.count += 1
                    yield _decode(schema, channel, message)
                self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                fix = self.metadata.get("lola.repair")  # deploy.record.repair: complete again
                if fix is not None:
                    self.truncated = True
                    self.error = (
                        f"the file was cut at {fix.get('cut_bytes', '?')} bytes and repaired "
                        f"({fix.get('error', '')})"
                    )
                return
            reader = NonSeekingReader(f, validate_crcs=True)
            it = reader.iter_messages(topics=wanted, log_time_order=False)
            while True:
                try:
                    schema, channel, message = next(it)
                except StopIteration:
                    self.error = "the file ends without its summary and footer"
                    return
                except _CUT_ERRORS as exc:
                    detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                    self.error = (
                        f"the file ({self.path.stat().st_size} bytes) ends inside a record or is "
                        "damaged "
                        f"after message {self.count} ({detail})"
                    )
                    return
                if group_only and channel.topic.startswith("/"):
                    continue
                self.count += 1
                yield _decode(schema, channel, message)

    def by_topic(
        self, topics: str | Iterable[str] | None = None
    ) -> dict[str, list[RecordedMessage]]:
        """All messages grouped by topic (each list in file order)."""
        out: dict[str, list[RecordedMessage]] = {}
        for m in self.messages(topics):
            out.setdefault(m.topic, []).append(m)
        return out

    def describe(self) -> str:
        """One line for people: how much was read and whether the file was cut."""
        state = "cut short" if self.truncated else "complete"
        why = f" ({self.error})" if self.error else ""
        return f"{self.path}: {self.count} messages read, file {state}{why}"


def _decode(schema: Any, channel: Any, message: Any) -> RecordedMessage:
    data: Any = None
    if channel.message_encoding == "json":
        try:
            data = json.loads(message.data)
        except ValueError:
            data = None
    # the message's own t (group time) where it has one: the record's publish time is on the
    # wall clock (the recorder maps group time to it)
    own_t = data.get("t") if isinstance(data, dict) else None
    return RecordedMessage(
        topic=channel.topic,
        log_time=message.log_time * 1e-9,
        publish_time=float(own_t)
        if isinstance(own_t, (int, float))
        else message.publish_time * 1e-9,
        schema=schema.name if schema is not None else "",
        data=data,
        raw=bytes(message.data),
    )


def segment_path(first: str | os.PathLike[str], n: int) -> Path:
    """File ``n`` of a recording in segments: ``run.mcap``, ``run.1.mcap``, ``run.2.mcap``, ...

    The launcher starts a new recorder into the next segment when one dies (docs/reliability.md).
    """
    first = Path(first)
    if n == 0:
        return first
    if first.suffix:
        return first.with_name(f"{first.stem}.{n}{first.suffix}")
    return first.with_name(f"{first.name}.{n}")


def run_metadata(path: str | os.PathLike[str], name: str = "lola.run") -> dict[str, str]:
    """The metadata record ``name`` of a recording ({} if none): the recorder writes ``lola.run``
    and ``lola.config`` first, so they read from a cut file too."""
    from mcap.records import Chunk, Message, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Metadata) and record.name == name:
                    return dict(record.metadata)
                if isinstance(record, (Chunk, Message)):
                    break
    except _CUT_ERRORS:
        pass
    return {}


def recording_segments(first: str | os.PathLike[str]) -> list[Path]:
    """``first`` and the segment files that follow it (``segment_path(first, 1)``, ...): those that
    exist and carry the same ``run_id`` in their ``lola.run`` metadata (the launcher writes it)."""
    out = [Path(first)]
    run_id = run_metadata(first).get("run_id")
    if not run_id:
        return out
    while (nxt := segment_path(first, len(out))).is_file() and run_metadata(nxt).get(
        "run_id"
    ) == run_id:
        out.append(nxt)
    return out


def iter_messages(
    path: str | os.PathLike[str], topics: str | Iterable[str] | None = None
) -> Iterator[RecordedMessage]:
    """Shorthand for ``Recording(path).messages(topics)``."""
    return Recording(path).messages(topics)
