"""The recorder: every message of the group's bus into one MCAP file (Foxglove, ``lola report``).

Format: one MCAP channel per (key expression, schema); message encoding JSON (msgpack maps
converted, numpy arrays as lists), with the schema's JSON Schema (``rt_core.messages.json_schema``)
as the channel's schema, so the channels open in Foxglove with their fields. Log time = the time
the recorder received the message; publish time = the message's own ``t``. Both in ns.

Loss on kill -9: MCAP keeps the current chunk in memory. Chunks are small (``chunk_size``) and a
chunk holding a message older than ``flush_interval`` is written out and the file flushed, by
the next ``write`` or by a background thread, so a killed recorder loses at most about
``flush_interval`` + the thread's tick (0.08 s + 0.02 s by default). What is on disk reads with
``deploy.record.mcap_read`` even without the summary.

Invalid input is not written on its channel: the recorder counts it (``rejections``) and writes
a ``lola.rejected/1`` record on the topic ``recorder/rejected`` (outside ``lola/``, so that it
is not mistaken for the group's own rejections, which arrive on ``lola/sys/rejected/*``).

``RunRecorder`` is the writer; the ``lola`` launcher may use it in-process (lockstep runs) by
calling ``write(topic, msg, t)``; ``python -m deploy.record.recorder OUT.mcap --run-dir DIR``
runs it as the group's recorder process on zenoh (``lola/**``), ending cleanly on SIGINT or
SIGTERM.
With ``--standby`` it is the launcher's spare: imported and connected, it waits for a line on
stdin before it creates OUT.mcap and subscribes, so that replacing a dead recorder loses little
(docs/reliability.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, IndexType, Writer

from deploy.record import chunk_index_store
from deploy.record.snapshot_json import SnapshotJSON
from rt_core import messages as msgs
from rt_core.config import Config, load_config_file
from rt_core.process_startup import start_process

#: the MCAP metadata record that holds the run's configuration (its JSON and digest)
CONFIG_METADATA = "lola.config"
log = logging.getLogger("lola.recorder")

REJECTED_TOPIC = "recorder/rejected"


def _mcap_version() -> str:
    try:
        from importlib.metadata import version

        return version("mcap")
    except Exception:  # noqa: BLE001 - only for a log line
        return "?"


PROFILE = ""  # JSON channels need no MCAP profile
LIBRARY = "lola-rca recorder"


class RunRecorder:
    """Writes validated messages to an MCAP file with bounded loss on a crash. Thread-safe.

    ``clock`` gives wall time in seconds (the default log time and the flush timer); tests pass
    a fake one. With ``background_flush`` a daemon thread flushes old chunks while no messages
    arrive.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str] | None = None,
        config: Config | None = None,
        chunk_size: int = 64 * 1024,
        flush_interval: float = 0.08,
        compression: str = "zstd",
        background_flush: bool = True,
        clock: Callable[[], float] = time.time,
    ):
        if not 0.0 < flush_interval <= 60.0:
            raise ValueError(f"flush_interval must be in (0, 60] s, got {flush_interval}")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }.get(compression)
        if comp is None:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.path = Path(path)
        self.flush_interval = flush_interval
        self.clock = clock
        self.rejections = msgs.Rejections(process="recorder")
        self.counts: dict[str, int] = {}
        self.dropped = 0  # messages lost before reaching write (the process's queue was full)
        self._snapshots = SnapshotJSON()  # the repeated snapshots' item texts
        self._lock = threading.RLock()
        # a buffered file: mcap wraps an unbuffered one in a BufferedWriter that finish() never
        # flushes
        self._file = open(self.path, "wb")
        # every index but the per-channel message indexes: the writer keeps every chunk's index
        # in memory for the summary, and with message indexes that is about 1.3 kB per chunk
        # (a chunk every 0.08 s: 8 MB in 10 minutes; 0.2 kB per chunk without). Readers
        # (deploy.record.mcap_read, Foxglove) find messages by the chunk indexes and read whole
        # chunks.
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=comp,
            index_types=IndexType.ALL & ~IndexType.MESSAGE,
        )
        # and those chunk indexes packed: 56 instead of about 410 bytes per chunk (3.5 MB in 10
        # minutes)
        if not chunk_index_store.install(self._writer):
            log.warning(
                "mcap %s keeps its chunk indexes elsewhere: they stay unpacked (about 410 B per "
                "chunk)",
                _mcap_version(),
            )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._pending_since: float | None = None
        self._closed = False
        if metadata:
            self._writer.add_metadata("lola.run", {str(k): str(v) for k, v in metadata.items()})
        if config is not None:  # what ran: lola report names it (deploy.report.config_section)
            self._writer.add_metadata(
                CONFIG_METADATA,
                {
                    "json": config.to_json(),
                    "digest": config.digest(),
                    "changes": json.dumps(config.changes(), sort_keys=True),
                },
            )
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            self._flusher = threading.Thread(
                target=self._flush_loop, name="mcap-flush", daemon=True
            )
            self._flusher.start()

    # -- writing ----------------------------------------------------------------------------------
    def write(self, topic: str, msg: Mapping[str, Any], t: float | None = None) -> bool:
        """Validate ``msg`` for channel ``topic``; record it with log time ``t`` (s; default now).

        Returns False (and records the rejection) when the message is invalid.
        """
        try:
            norm = msgs.validate(msg, topic)
        except msgs.MessageError as err:
            self._reject(topic, err, t)
            return False
        self._write_valid(topic, msg, norm, t)
        return True

    def write_payload(self, topic: str, payload: bytes, t: float | None = None) -> bool:
        """Decode a msgpack payload received on ``topic`` (bounded, validated) and record it."""
        try:
            if msgs.schema_for_key(topic).owner is None:  # the validated dict is what is recorded
                raw = norm = msgs.decode(payload, topic)
            else:  # a plan: recorded as sent, after its decoder accepted it
                raw = msgs.unpack(payload, msgs.max_bytes_for_key(topic))
                norm = msgs.validate(raw, topic)
        except msgs.MessageError as err:
            self._reject(topic, err.on(topic), t)
            return False
        self._write_valid(topic, raw, norm, t)
        return True

    def _write_valid(self, topic: str, raw: Mapping[str, Any], norm: Any, t: float | None) -> None:
        schema_id = str(raw["schema"])
        builtin = msgs.SCHEMAS[schema_id].owner is None  # else norm is the built object
        text = self._snapshots.dumps(topic, norm) if builtin else None  # repeated items kept
        if text is None:
            text = json.dumps(
                msgs.to_jsonable(norm if builtin else raw), separators=(",", ":"), allow_nan=False
            )
        data = text.encode()
        self._add(topic, schema_id, data, t, float(raw["t"]))

    def _reject(self, topic: str, err: msgs.MessageError, t: float | None) -> None:
        self.rejections.add(err, topic)
        rec = self.rejections.rejected_message(self.clock() if t is None else t, err)
        rec["channel"] = str(topic)[:256]
        data = json.dumps(msgs.to_jsonable(rec), separators=(",", ":")).encode()
        self._add(REJECTED_TOPIC, rec["schema"], data, t, rec["t"])

    def _channel(self, topic: str, schema_id: str) -> int:
        cid = self._channels.get((topic, schema_id))
        if cid is None:
            sid = self._schemas.get(schema_id)
            if sid is None:
                sid = self._writer.register_schema(
                    name=schema_id,
                    encoding="jsonschema",
                    data=json.dumps(msgs.json_schema(schema_id)).encode(),
                )
                self._schemas[schema_id] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[(topic, schema_id)] = cid
        return cid

    def _add(
        self, topic: str, schema_id: str, data: bytes, t: float | None, publish_t: float
    ) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError(f"{self.path}: the recorder is closed")
            now = self.clock()
            log_t = now if t is None else t
            self._writer.add_message(
                self._channel(topic, schema_id),
                log_time=_ns(log_t),
                data=data,
                publish_time=_ns(publish_t),
                sequence=self.counts.get(topic, 0),
            )
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if self._pending_since is None:
                self._pending_since = now
            elif now - self._pending_since >= self.flush_interval:
                self._flush_locked()

    # -- flushing ---------------------------------------------------------------------------------
    def tick(self) -> None:
        """Write out the chunk in progress if it holds a message older than ``flush_interval``."""
        with self._lock:
            if (
                not self._closed
                and self._pending_since is not None
                and self.clock() - self._pending_since >= self.flush_interval
            ):
                self._flush_locked()

    def flush(self) -> None:
        """Write out the chunk in progress now and flush the file."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        # ends the chunk, writes it and its message indexes, flushes the stream
        self._writer.flush()
        self._pending_since = None

    def _flush_loop(self) -> None:
        tick = min(0.02, self.flush_interval / 4)
        while not self._stop.wait(tick):
            try:
                self.tick()
            except Exception:  # the file may be gone; report once and stop flushing
                log.exception("%s: background flush failed", self.path)
                return

    # -- finishing --------------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> dict[str, Any]:
        """Messages per topic, rejections per channel and reason, messages dropped unwritten."""
        return {
            "messages": dict(self.counts),
            "rejected": self.rejections.as_dict(),
            "dropped": self.dropped,
        }

    def close(self) -> dict[str, Any]:
        """Write the recorder's summary metadata, the MCAP summary and index; close the file."""
        self._stop.set()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join(1.0)
        with self._lock:
            if self._closed:
                return self.summary()
            s = self.summary()
            self._writer.add_metadata("lola.recorder", {k: json.dumps(v) for k, v in s.items()})
            self._writer.finish()
            self._file.close()
            self._closed = True
            return s

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _ns(t: float) -> int:
    """Seconds -> MCAP's uint64 ns; times before the epoch become 0."""
    return max(0, int(round(t * 1e9)))


# ------------------------------------------------------------------------------- the process


def run_process(
    out: Path,
    conf: Any,
    *,
    key: str = msgs.KEY_ALL,
    metadata: Mapping[str, str] | None = None,
    config: Config | None = None,
    queue_size: int = 100_000,
    heartbeat: float = 1.0,
    process: str = "recorder",
    wait: Callable[[], bool] | None = None,
) -> dict[str, Any] | None:
    """Subscribe to ``key`` with zenoh config ``conf`` and record until SIGINT/SIGTERM.

    ``wait`` (a standby recorder): called once the session is open, before the file is created
    and the subscriber declared; it blocks until the recorder is needed and returns True, or
    False to end without recording (then the result is None and no file is written).
    """
    import zenoh

    inbox: queue.Queue[tuple[str, bytes, float]] = queue.Queue(maxsize=queue_size)
    stop = threading.Event()
    dropped = [0]

    def on_sample(sample: Any) -> None:  # on zenoh's thread: only hand over
        try:
            inbox.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), time.time()))
        except queue.Full:
            dropped[0] += 1

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = zenoh.open(conf)
    if wait is not None and not wait():
        session.close()
        for s, h in old.items():
            signal.signal(s, h)
        return None
    try:
        rec = RunRecorder(out, metadata=metadata, config=config)
    except BaseException:
        session.close()
        raise
    sub = None
    try:
        sub = session.declare_subscriber(key, on_sample)
        pub_status = msgs.sys_key("status", process)
        pub_hb = msgs.sys_key("heartbeat", process)
        session.put(
            pub_status,
            msgs.encode(msgs.message("status", time.time(), process=process, state="running")),
        )
        seq, next_hb = 0, time.monotonic()
        while not stop.is_set():
            try:
                topic, payload, t_rx = inbox.get(timeout=0.02)
                rec.write_payload(topic, payload, t_rx)
            except queue.Empty:
                rec.tick()
            if time.monotonic() >= next_hb:
                session.put(
                    pub_hb,
                    msgs.encode(
                        msgs.message(
                            "heartbeat", time.time(), process=process, pid=os.getpid(), seq=seq
                        )
                    ),
                )
                seq += 1
                next_hb += heartbeat
        sub.undeclare()
        sub = None
        while True:  # what arrived before the subscriber closed
            try:
                topic, payload, t_rx = inbox.get_nowait()
            except queue.Empty:
                break
            rec.write_payload(topic, payload, t_rx)
        rec.dropped = dropped[0]
        final = msgs.message(
            "status",
            time.time(),
            process=process,
            state="stopped",
            detail=f"{rec.message_count} messages recorded",
            rejected=rec.rejections.as_dict(),
        )
        rec.write(pub_status, final)
        session.put(pub_status, msgs.encode(final))
    finally:
        if sub is not None:
            sub.undeclare()
        session.close()
        summary = rec.close()
        for s, h in old.items():
            signal.signal(s, h)
    return summary


def _config_from_args(args: argparse.Namespace) -> Any:
    from rt_core import zenoh_config as zc
    from rt_core.group import ENV_CERTS, router_endpoints, session_config

    if args.port is not None:
        return zc.one_host_config(args.port, args.role, lowlatency=args.lowlatency)
    if (
        args.lowlatency
    ):  # session_config has no lowlatency variant; the group's processes do not use it
        if args.certs is not None or os.environ.get(ENV_CERTS):
            raise zc.ZenohConfigError("--lowlatency is not available with --certs")
        if router_endpoints(args.router):
            return zc.client_config(router_endpoints(args.router), lowlatency=True)
        return zc.one_host_config(
            args.run_dir, args.role, lowlatency=True, listen=False if args.standby else None
        )
    # like every process of the group (rt_core.group.session_config): the run directory, or a router
    # (--router or LOLA_ROUTER), with mutual TLS as this role when there are certificates. A standby
    # listens on nothing: the recorder it may replace holds (or held) the role's socket.
    return session_config(
        args.role,
        args.run_dir or ".",
        router=args.router,
        certs=args.certs,
        listen=False if args.standby else None,
    )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m deploy.record.recorder", description=__doc__.splitlines()[0]
    )
    p.add_argument("out", type=Path, help="the MCAP file to write")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument(
        "--run-dir", type=Path, help="one host: the run directory holding the unix sockets"
    )
    where.add_argument("--port", type=int, help="one host: the group's base tcp port on 127.0.0.1")
    where.add_argument(
        "--router", action="append", help="several hosts: a router endpoint (repeatable)"
    )
    p.add_argument(
        "--certs",
        type=Path,
        default=None,
        metavar="DIR",
        help=(
            "with --router: certificate directory of 'lola certs' (mutual TLS as --role; "
            "default $LOLA_CERTS)"
        ),
    )
    p.add_argument(
        "--role",
        default="recorder",
        help=(
            "the role to listen as on one host, or whose certificate to present (default recorder)"
        ),
    )
    p.add_argument(
        "--lowlatency",
        action="store_true",
        help="zenoh lowlatency transport (the whole group must agree)",
    )
    p.add_argument("--key", default=msgs.KEY_ALL, help="key expression to record (default lola/**)")
    p.add_argument(
        "--meta",
        action="append",
        default=[],
        metavar="K=V",
        help="run metadata for the file (repeatable)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="the run's configuration file (the launcher's): recorded in the file's metadata",
    )
    p.add_argument(
        "--standby",
        action="store_true",
        help="a spare recorder: import, open the session (listening on nothing), then wait for a "
        "line on stdin before creating the file and recording; end of stdin ends it without a file",
    )
    args = p.parse_args(list(argv) if argv is not None else None)
    start_process("recorder")
    meta = {}
    for kv in args.meta:
        k, sep, v = kv.partition("=")
        if not sep or not k:
            p.error(f"--meta takes KEY=VALUE, got {kv!r}")
        meta[k] = v
    run_config = load_config_file(args.config) if args.config is not None else None
    wait = None
    if args.standby:

        def wait() -> bool:
            line = sys.stdin.readline()
            if line:
                log.info("standby recorder: recording into %s", args.out)
            return bool(line)

    try:
        conf = _config_from_args(args)
        summary = run_process(
            args.out, conf, key=args.key, metadata=meta, wait=wait, config=run_config
        )
    except Exception as exc:
        log.error("%s: %s", type(exc).__name__, exc)
        return 1
    if summary is None:
        return 0
    log.info(
        "wrote %s: %d messages, %d rejected, %d dropped",
        args.out,
        sum(summary["messages"].values()),
        sum(n for per in summary["rejected"].values() for n in per.values()),
        summary["dropped"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
