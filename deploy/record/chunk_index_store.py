"""A compact in-memory store for an MCAP writer's chunk indexes.

The mcap writer keeps one ``ChunkIndex`` record per written chunk until ``finish`` writes them
into the summary. As Python objects they cost about 410 bytes each without message indexes and
about 1.3 kB with them (a dict of channel id -> message index offset per chunk; measured with
tracemalloc, mcap 1.x); the recorder closes a chunk every 0.08 s to bound what a kill -9 loses.

``CompactChunkIndexes`` stands in for the writer's list: ``append`` packs the seven integer
fields into one ``array('q')`` (56 bytes per chunk) and the message index offsets into another
(16 bytes per channel in the chunk), and iteration rebuilds equal ``ChunkIndex`` records for the
summary. The newest record is packed only when the next one arrives (or on iteration), so a
writer that fills in its offsets after appending is served as well. One compression name per
file. ``nbytes`` is what the recorder bounds by starting a new segment (``RunRecorder``).
"""

from __future__ import annotations

from array import array
from collections.abc import Iterator

from mcap.records import ChunkIndex
from mcap.writer import Writer

_FIELDS = (
    "message_start_time",
    "message_end_time",
    "chunk_start_offset",
    "chunk_length",
    "message_index_length",
    "compressed_size",
    "uncompressed_size",
)
_MANGLED = "_Writer__chunk_indices"  # the writer's private list (mcap 1.x)


class CompactChunkIndexes:
    """A list-like of ChunkIndex records, stored as packed integers (module docstring)."""

    def __init__(self) -> None:
        self._values = array("q")
        self._offsets = array("q")  # (channel id, offset) pairs of every chunk, in chunk order
        self._starts = array("q")  # where each chunk's pairs begin in _offsets
        self._compression: str | None = None
        self._pending: ChunkIndex | None = None

    def append(self, index: ChunkIndex) -> None:
        if self._compression is None:
            self._compression = index.compression
        elif index.compression != self._compression:
            raise ValueError(
                f"one compression per file: {index.compression!r} after {self._compression!r}"
            )
        self._pack()
        self._pending = index

    def _pack(self) -> None:
        index, self._pending = self._pending, None
        if index is None:
            return
        self._values.extend(int(getattr(index, f)) for f in _FIELDS)
        self._starts.append(len(self._offsets))
        for cid, off in index.message_index_offsets.items():
            self._offsets.extend((int(cid), int(off)))

    def __len__(self) -> int:
        return len(self._starts) + (self._pending is not None)

    def __iter__(self) -> Iterator[ChunkIndex]:
        self._pack()
        n = len(_FIELDS)
        ends = list(self._starts[1:]) + [len(self._offsets)]
        for k, (a, b) in enumerate(zip(self._starts, ends)):
            v = self._values[k * n : (k + 1) * n]
            pairs = self._offsets[a:b]
            yield ChunkIndex(
                compression=self._compression or "",
                message_index_offsets=dict(zip(pairs[0::2], pairs[1::2])),
                **dict(zip(_FIELDS, v)),
            )

    @property
    def nbytes(self) -> int:
        """Bytes of packed storage (the newest record counted as if packed)."""
        pending = self._pending
        extra = (
            0
            if pending is None
            else 8 * (len(_FIELDS) + 1 + 2 * len(pending.message_index_offsets))
        )
        return sum(a.itemsize * len(a) for a in (self._values, self._offsets, self._starts)) + extra


def install(writer: Writer) -> CompactChunkIndexes | None:
    """Replace the writer's chunk index list by a CompactChunkIndexes, before its first chunk.

    Returns the store, or None (and changes nothing) when this mcap version keeps its chunk
    indexes elsewhere or the writer has written a chunk already: the writer then works as it is,
    with more memory.
    """
    current = getattr(writer, _MANGLED, None)
    if not isinstance(current, list) or current:
        return None
    store = CompactChunkIndexes()
    setattr(writer, _MANGLED, store)
    return store
