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

from mcap.writer import CompressionType, Writer

from deploy.record import chunk_index_store
from deploy.record.mcap_read import segment_path
from deploy.record.snapshot_json import SnapshotJSON
from rt_core import messages as msgs
from rt_core.config import Config, load_config_file
from rt_core.process_startup import start_process

#: s the recorder waits at its end for the scene thread to draw what it still has
SCENE_DRAIN_S = 3.0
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


#: bytes of messages (uncompressed) after which a chunk is closed: large enough that the flush
#: timer (``flush_interval``), not the size, closes the chunks of a realtime run with the scene
#: (about 4 MB/s of JSON), so that a segment holds fewer chunk indexes
CHUNK_SIZE = 1024 * 1024
#: bytes of packed chunk indexes a segment may hold in memory before the next segment starts:
#: about 8 minutes of a realtime run with the scene's channels (docs/foxglove.md)
INDEX_BUDGET = 4 * 1024 * 1024

#: the recorder process's nice value: below the simulator, planner and perception (0) for CPU
#: time. Deriving and writing the Foxglove scene more than doubled its CPU time (1.1 -> 2.6 s in a
#: 17 s realtime flat walk); its queue absorbs the delay, and control does not wait for it.
RECORDER_NICE = 5

PROFILE = ""  # JSON channels need no MCAP profile
LIBRARY = "lola-rca recorder"


class RunRecorder:
    """Writes validated messages to an MCAP file with bounded loss on a crash. Thread-safe.

    ``clock`` gives wall time in seconds (the default log time and the flush timer); tests pass
    a fake one. With ``background_flush`` a daemon thread flushes old chunks while no messages
    arrive.

    Segments: the file written is ``segment_path(path, segment)``; once the writer's packed chunk
    indexes (what it must hold until the summary) reach ``index_budget`` bytes, the file is closed
    and the next segment opened (``segment_path(path, n + 1)``, skipping files that exist), with
    the run's metadata again (``segment`` and ``continues`` set: nothing was lost between the
    two), the newest ``lola/run/info`` and what ``latched`` returns (the scene's state), so that
    each segment reads on its own. ``paths`` lists the files written.

    Time base: ``epoch`` is the wall-clock time of group time 0 (``t0_wall``). Log times are the
    caller's wall-clock times (``t``; the receipt time in the recorder process, ``epoch`` + group
    time in a lockstep run); the publish time of a message is ``epoch`` + its own ``t``, or with
    no epoch yet its receipt time (``publish_receipt_before_epoch``) or its ``t`` as it is.

    ``leave_out`` names fields per channel that are not written (those the scene's channels
    hold: ``deploy.foxglove.scene.RECORDED_IN_SCENE``).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str] | None = None,
        config: Config | None = None,
        chunk_size: int = CHUNK_SIZE,
        flush_interval: float = 0.08,
        compression: str = "zstd",
        background_flush: bool = True,
        clock: Callable[[], float] = time.time,
        segment: int = 0,
        index_budget: int | None = INDEX_BUDGET,
        epoch: float | None = None,
        publish_receipt_before_epoch: bool = False,
        attachments: Sequence[tuple[str, str, bytes]] = (),
        latched: Callable[[], list[tuple[str, str, dict, bytes, float]]] | None = None,
        leave_out: Mapping[str, Sequence[str]] | None = None,
    ):
        if not 0.0 < flush_interval <= 60.0:
            raise ValueError(f"flush_interval must be in (0, 60] s, got {flush_interval}")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        if index_budget is not None and index_budget < 1024:
            raise ValueError(f"index_budget must be >= 1024 bytes, got {index_budget}")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }.get(compression)
        if comp is None:
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.first_path = Path(path)
        self.flush_interval = flush_interval
        self.clock = clock
        self.epoch = epoch
        self.publish_receipt_before_epoch = publish_receipt_before_epoch
        self.index_budget = index_budget
        self.rejections = msgs.Rejections(process="recorder")
        self.counts: dict[str, int] = {}
        self.dropped = 0  # messages lost before reaching write (the process's queue was full)
        self._snapshots = SnapshotJSON()  # the repeated snapshots' item texts
        self.paths: list[Path] = []
        self._lock = threading.RLock()
        self._chunk_size = chunk_size
        self._compression = comp
        self._metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self._config = config
        self._attachments = list(attachments)
        self._latched = latched
        self._leave_out = {k: tuple(v) for k, v in (leave_out or {}).items()}
        self._run_info: tuple[str, bytes, float] | None = None  # the newest, for a new segment
        self._pending_since: float | None = None
        self._closed = False
        self._open(segment, continues=False)
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            self._flusher = threading.Thread(
                target=self._flush_loop, name="mcap-flush", daemon=True
            )
            self._flusher.start()

    # -- files ------------------------------------------------------------------------------------
    def _open(self, segment: int, continues: bool) -> None:
        """Start segment file ``segment``: header, metadata, attachments."""
        self.segment = segment
        self.path = segment_path(self.first_path, segment)
        self.paths.append(self.path)
        # a buffered file: mcap wraps an unbuffered one in a BufferedWriter that finish() never
        # flushes
        self._file = open(self.path, "wb")
        # every index, message indexes included: Foxglove's indexed reader (@mcap/core) refuses a
        # chunk index without them. The writer keeps every chunk's index until the summary,
        # packed (chunk_index_store: 64 B per chunk + 16 B per channel in it, not about 1.3 kB);
        # index_budget bounds that memory by starting a new segment.
        self._writer = Writer(
            self._file, chunk_size=self._chunk_size, compression=self._compression
        )
        self._index_store = chunk_index_store.install(self._writer)
        if self._index_store is None:
            log.warning(
                "mcap %s keeps its chunk indexes elsewhere: they stay unpacked (about 1.3 kB per "
                "chunk) and no new segment bounds them",
                _mcap_version(),
            )
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        meta = dict(self._metadata)
        if segment or "segment" in meta:
            meta["segment"] = str(segment)
        if continues:
            meta["continues"] = "1"  # the previous segment ends where this one begins
        if meta:
            self._writer.add_metadata("lola.run", meta)
        if self._config is not None:  # what ran: lola report names it
            self._writer.add_metadata(
                CONFIG_METADATA,
                {
                    "json": self._config.to_json(),
                    "digest": self._config.digest(),
                    "changes": json.dumps(self._config.changes(), sort_keys=True),
                },
            )
        for name, media_type, data in self._attachments:
            self._writer.add_attachment(
                create_time=_ns(self.clock()),
                log_time=_ns(self.clock()),
                name=name,
                media_type=media_type,
                data=data,
            )

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """An attachment of this file and of every later segment (e.g. the robot's MJCF)."""
        with self._lock:
            self._attachments.append((name, media_type, data))
            now = _ns(self.clock())
            self._writer.add_attachment(
                create_time=now, log_time=now, name=name, media_type=media_type, data=data
            )

    def _roll(self) -> None:
        """Close this segment and go on in the next (the index budget is reached)."""
        if "run_id" not in self._metadata:
            log.warning(
                "%s: a new segment without a run_id in the metadata: readers will not join them",
                self.path,
            )
        self._finish_file()
        n = self.segment + 1
        while segment_path(self.first_path, n).exists():
            n += 1
        self._open(n, continues=True)
        log.info(
            "recording goes on in %s (index budget %d B reached)", self.path, self.index_budget
        )
        if self._run_info is not None:
            data, log_t, pub_t = self._run_info
            self._add(msgs.KEY_RUN_INFO, "lola.run_info/1", data, log_t, pub_t, roll=False)
        for topic, schema_name, schema, data, log_t in self._latched() if self._latched else ():
            self.add_derived(topic, schema_name, schema, data, log_t, roll=False)

    def _finish_file(self) -> None:
        s = self.summary()
        s["segment"] = self.segment
        self._writer.add_metadata("lola.recorder", {k: json.dumps(v) for k, v in s.items()})
        self._writer.finish()
        self._file.close()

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

    def write_payload(self, topic: str, payload: bytes, t: float | None = None) -> Any:
        """Decode a msgpack payload received on ``topic`` (bounded, validated) and record it.

        Returns the validated message (None when it was rejected)."""
        try:
            if msgs.schema_for_key(topic).owner is None:  # the validated dict is what is recorded
                raw = norm = msgs.decode(payload, topic)
            else:  # a plan: recorded as sent, after its decoder accepted it
                raw = msgs.unpack(payload, msgs.max_bytes_for_key(topic))
                norm = msgs.validate(raw, topic)
        except msgs.MessageError as err:
            self._reject(topic, err.on(topic), t)
            return None
        self._write_valid(topic, raw, norm, t)
        return raw

    def _write_valid(self, topic: str, raw: Mapping[str, Any], norm: Any, t: float | None) -> None:
        schema_id = str(raw["schema"])
        builtin = msgs.SCHEMAS[schema_id].owner is None  # else norm is the built object
        leave = self._leave_out.get(topic, ())
        # a repeated snapshot's JSON from its items' kept texts (deploy/record/snapshot_json.py)
        text = self._snapshots.dumps(topic, norm) if builtin and not leave else None
        if text is None:
            body = msgs.to_jsonable(norm if builtin else raw)
            for name in leave:
                body.pop(name, None)
            text = json.dumps(body, separators=(",", ":"), allow_nan=False)
        data = text.encode()
        log_t = self.clock() if t is None else t
        if self.epoch is not None:
            pub_t = self.epoch + float(raw["t"])
        elif self.publish_receipt_before_epoch:
            pub_t = log_t
        else:
            pub_t = float(raw["t"])
        if topic == msgs.KEY_RUN_INFO:
            self._run_info = (data, log_t, pub_t)
        self._add(topic, schema_id, data, log_t, pub_t)

    def add_derived(
        self,
        topic: str,
        schema_name: str,
        schema: Mapping[str, Any],
        data: bytes,
        t: float,
        roll: bool = True,
    ) -> None:
        """Record an already encoded JSON message of another schema (the Foxglove scene's
        channels: ``deploy.foxglove.scene``), log and publish time ``t`` (wall clock, s)."""
        with self._lock:
            if schema_name not in self._schemas:
                self._register_schema(schema_name, schema)
            self._add(topic, schema_name, data, t, t, roll=roll)

    def _reject(self, topic: str, err: msgs.MessageError, t: float | None) -> None:
        self.rejections.add(err, topic)
        rec = self.rejections.rejected_message(self.clock() if t is None else t, err)
        rec["channel"] = str(topic)[:256]
        data = json.dumps(msgs.to_jsonable(rec), separators=(",", ":")).encode()
        log_t = self.clock() if t is None else t
        self._add(REJECTED_TOPIC, rec["schema"], data, log_t, log_t)

    def _register_schema(self, name: str, schema: Mapping[str, Any]) -> int:
        sid = self._writer.register_schema(
            name=name, encoding="jsonschema", data=json.dumps(schema).encode()
        )
        self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema_id: str) -> int:
        cid = self._channels.get((topic, schema_id))
        if cid is None:
            sid = self._schemas.get(schema_id)
            if sid is None:
                sid = self._register_schema(schema_id, msgs.json_schema(schema_id))
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[(topic, schema_id)] = cid
        return cid

    def _add(
        self,
        topic: str,
        schema_id: str,
        data: bytes,
        log_t: float,
        publish_t: float,
        roll: bool = True,
    ) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError(f"{self.path}: the recorder is closed")
            now = self.clock()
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
            if roll:
                self._maybe_roll()

    def _maybe_roll(self) -> None:
        store = self._index_store
        budget = self.index_budget
        if budget is not None and store is not None and store.nbytes >= budget:
            self._roll()

    @property
    def index_bytes(self) -> int:
        """Bytes the current segment's packed chunk indexes take in memory (0 if not packed)."""
        return self._index_store.nbytes if self._index_store is not None else 0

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
                self._maybe_roll()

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
            self._finish_file()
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
    wait: Callable[[], bool | int] | None = None,
    segment: int = 0,
    scene: bool = True,
    log_dir: Path | None = None,
    foxglove_port: int | None = None,
    index_budget: int | None = INDEX_BUDGET,
) -> dict[str, Any] | None:
    """Subscribe to ``key`` with zenoh config ``conf`` and record until SIGINT/SIGTERM.

    ``out`` is the recording's first file; this process writes segment ``segment`` on
    (``segment_path``). ``wait`` (a standby recorder): called once the session is open, before
    the file is created and the subscriber declared; it blocks until the recorder is needed and
    returns True (or the segment number to write), or False to end without recording (then the
    result is None and no file is written).

    With ``scene`` the Foxglove channels are derived from what arrives (``deploy.foxglove.scene``)
    and recorded too, with the processes' log lines read from the ``*.log`` files of ``log_dir``
    (the run directory); with ``foxglove_port`` they (and every recorded channel) are also served
    live over the Foxglove WebSocket protocol (``deploy.foxglove.live``).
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
    deriver = live = tail = None
    # the scene's models are loaded before a standby waits: taking over must be quick
    if scene:
        from deploy.foxglove.scene import RECORDED_IN_SCENE, SceneDeriver

        deriver = SceneDeriver()
    if wait is not None:
        go = wait()
        if go is False:
            session.close()
            for s, h in old.items():
                signal.signal(s, h)
            return None
        if not isinstance(go, bool):
            segment = int(go)
    try:
        rec = RunRecorder(
            out,
            metadata=metadata,
            config=config,
            segment=segment,
            index_budget=index_budget,
            publish_receipt_before_epoch=True,
            attachments=deriver.attachments() if deriver else (),
            latched=deriver.latched if deriver else None,
            leave_out=RECORDED_IN_SCENE if deriver else None,
        )
        if deriver is not None and log_dir is not None:
            from deploy.foxglove.logs import LogTail

            tail = LogTail(Path(log_dir))
        if foxglove_port is not None:
            from deploy.foxglove.live import LiveServer

            try:
                live = LiveServer(foxglove_port)
            except Exception as exc:  # noqa: BLE001 - recording goes on without the live view
                log.error("no live Foxglove server on port %d: %s", foxglove_port, exc)
    except BaseException:
        session.close()
        raise

    def group_now() -> float:
        return time.time() - rec.epoch if rec.epoch is not None else 0.0

    def derived(items: list) -> None:
        for topic, schema_name, schema, data, t in items:
            rec.add_derived(topic, schema_name, schema, data, t)
            if live is not None:
                live.log(topic, schema_name, schema, data, t)

    # the scene is derived in a thread of its own, every call of the deriver through its queue: a
    # snapshot of thousands of obstacles takes it seconds, which must delay neither the
    # recording nor the heartbeat (docs/world.md)
    scene_jobs: queue.Queue = queue.Queue()

    def scene_loop() -> None:
        while (job := scene_jobs.get()) is not None:
            try:
                derived(job())
            except Exception:  # noqa: BLE001 - a scene the deriver cannot draw: the recording goes on
                log.exception("the Foxglove scene")

    scene_thread = None
    if deriver is not None:
        scene_thread = threading.Thread(target=scene_loop, name="scene", daemon=True)
        scene_thread.start()

    def log_job(lines: list) -> Callable[[], list]:
        return lambda: deriver.log_lines(lines)

    def set_epoch(epoch: float) -> list:
        deriver.epoch = epoch
        return []

    def record(topic: str, payload: bytes, t_rx: float) -> None:
        msg = rec.write_payload(topic, payload, t_rx)
        if msg is None:
            return
        if topic == msgs.KEY_START and rec.epoch is None:
            rec.epoch = float(msg["t0_wall"])
            if deriver is not None:
                scene_jobs.put(lambda e=rec.epoch: set_epoch(e))
        if deriver is not None:
            scene_jobs.put(lambda: deriver.feed(topic, msg, t_rx))

    sub = None
    next_tail = 0.0
    try:
        sub = session.declare_subscriber(key, on_sample)
        pub_status = msgs.sys_key("status", process)
        pub_hb = msgs.sys_key("heartbeat", process)
        session.put(
            pub_status,
            msgs.encode(msgs.message("status", group_now(), process=process, state="running")),
        )
        seq, next_hb = 0, time.monotonic()
        while not stop.is_set():
            try:
                topic, payload, t_rx = inbox.get(timeout=0.02)
                record(topic, payload, t_rx)
            except queue.Empty:
                rec.tick()
            if tail is not None and time.monotonic() >= next_tail:
                next_tail = time.monotonic() + 0.1
                scene_jobs.put(log_job(tail.read()))
            if time.monotonic() >= next_hb:
                session.put(
                    pub_hb,
                    msgs.encode(
                        msgs.message(
                            "heartbeat", group_now(), process=process, pid=os.getpid(), seq=seq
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
            record(topic, payload, t_rx)
        if tail is not None:
            scene_jobs.put(log_job(tail.read()))
        if scene_thread is not None:  # the scene's backlog, within the launcher's grace
            scene_jobs.put(None)
            scene_thread.join(SCENE_DRAIN_S)
        rec.dropped = dropped[0]
        final = msgs.message(
            "status",
            group_now(),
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
        if live is not None:
            live.close()
        for s, h in old.items():
            signal.signal(s, h)
    summary["paths"] = [str(p) for p in rec.paths]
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
        "line on stdin before creating the file and recording (the line may give the segment "
        "number to write); end of stdin ends it without a file",
    )
    p.add_argument(
        "--segment",
        type=int,
        default=0,
        help="write segment N of the recording OUT (OUT.N.mcap for N > 0; default 0: OUT)",
    )
    p.add_argument(
        "--no-scene",
        action="store_true",
        help="record the group's channels only, not the Foxglove scene derived from them",
    )
    p.add_argument(
        "--foxglove",
        type=int,
        default=None,
        metavar="PORT",
        help="also serve the scene live over the Foxglove WebSocket protocol on PORT",
    )
    args = p.parse_args(list(argv) if argv is not None else None)
    start_process("recorder", nice=RECORDER_NICE)
    meta = {}
    for kv in args.meta:
        k, sep, v = kv.partition("=")
        if not sep or not k:
            p.error(f"--meta takes KEY=VALUE, got {kv!r}")
        meta[k] = v
    run_config = load_config_file(args.config) if args.config is not None else None
    wait = None
    if args.standby:

        def wait() -> bool | int:
            line = sys.stdin.readline()
            if not line:
                return False
            word = line.strip()
            n = int(word) if word.isdigit() else args.segment
            log.info("standby recorder: recording into %s", segment_path(args.out, n))
            return n

    try:
        conf = _config_from_args(args)
        summary = run_process(
            args.out,
            conf,
            key=args.key,
            metadata=meta,
            wait=wait,
            config=run_config,
            segment=args.segment,
            scene=not args.no_scene,
            log_dir=args.run_dir,
            foxglove_port=args.foxglove,
        )
    except Exception as exc:
        log.error("%s: %s", type(exc).__name__, exc)
        return 1
    if summary is None:
        return 0
    log.info(
        "wrote %s: %d messages, %d rejected, %d dropped",
        ", ".join(summary["paths"]),
        sum(summary["messages"].values()),
        sum(n for per in summary["rejected"].values() for n in per.values()),
        summary["dropped"],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
