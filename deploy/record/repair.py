"""A recording cut short (its recorder was killed) rewritten with a summary and indexes.

A cut file has no summary: Foxglove's indexed reader (``@mcap/core``'s ``McapIndexedReader``)
refuses it and only the streaming reader opens it. ``repair`` reads what the file holds up to
its cut (``mcap_read``'s non-seeking reading: schemas, channels, every message of the whole
chunks, metadata, attachments) and writes it again as a complete file, in place (a temporary
file renamed over it). The metadata record ``lola.repair`` says so: the size of the cut file,
the messages kept and what stopped the reading, and ``mcap_read.Recording`` reports such a file
as cut (``truncated``) with that reason, as before the repair.
"""

from __future__ import annotations

import os
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from deploy.record.mcap_read import _CUT_ERRORS, Recording

REPAIR_METADATA = "lola.repair"


def repair(path: str | os.PathLike[str]) -> dict[str, str] | None:
    """Rewrite the cut file ``path`` complete; returns the ``lola.repair`` metadata written, or
    None when the file is complete already (nothing is changed)."""
    path = Path(path)
    if Recording(path).is_complete():
        return None
    size = path.stat().st_size
    tmp = path.with_name(f".{path.name}.repair")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    kept = 0
    error = "the file ends without its summary and footer"
    with open(path, "rb") as src, open(tmp, "wb") as out:
        w = Writer(out, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library="lola-rca recorder (repaired)")
        try:
            for rec in StreamReader(src, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    channels[rec.id] = w.register_channel(
                        rec.topic, rec.message_encoding, schemas.get(rec.schema_id, 0), rec.metadata
                    )
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Attachment):
                    w.add_attachment(
                        rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data
                    )
                elif isinstance(rec, Message):
                    if rec.channel_id not in channels:
                        continue
                    w.add_message(
                        channels[rec.channel_id],
                        rec.log_time,
                        rec.data,
                        rec.publish_time,
                        rec.sequence,
                    )
                    kept += 1
        except _CUT_ERRORS as exc:
            error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        note = {
            "cut_bytes": str(size),
            "messages": str(kept),
            "error": error,
        }
        w.add_metadata(REPAIR_METADATA, note)
        w.finish()
    os.replace(tmp, path)
    return note
