"""A compact in-memory store for an MCAP writer's chunk indexes.

The mcap writer keeps one ``ChunkIndex`` record per written chunk until ``finish`` writes them
into the summary. As Python objects they cost about 410 bytes each (measured with tracemalloc,
mcap 1.x, message indexes off); the recorder closes a chunk every 0.08 s to bound what a kill -9
loses, so a 10-minute soak held 3.5 MB of them, most of the recorder's memory growth.

``CompactChunkIndexes`` stands in for the writer's list: ``append`` packs the seven integer
fields into one ``array('q')`` (56 bytes per chunk) and iteration rebuilds equal ``ChunkIndex``
records for the summary. It holds only chunk indexes without message indexes (the recorder
writes none: their offsets are filled in after ``append``, which a packed copy would miss), and
one compression name per file.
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
        self._compression: str | None = None

    def append(self, index: ChunkIndex) -> None:
        if index.message_index_offsets:
            raise ValueError("CompactChunkIndexes holds chunk indexes without message indexes only")
        if self._compression is None:
            self._compression = index.compression
        elif index.compression != self._compression:
            raise ValueError(
                f"one compression per file: {index.compression!r} after {self._compression!r}"
            )
        self._values.extend(int(getattr(index, f)) for f in _FIELDS)

    def __len__(self) -> int:
        return len(self._values) // len(_FIELDS)

    def __iter__(self) -> Iterator[ChunkIndex]:
        n = len(_FIELDS)
        for k in range(len(self)):
            v = self._values[k * n : (k + 1) * n]
            yield ChunkIndex(
                compression=self._compression or "",
                message_index_offsets={},
                **dict(zip(_FIELDS, v)),
            )

    @property
    def nbytes(self) -> int:
        """Bytes of packed storage."""
        return self._values.itemsize * len(self._values)


def install(writer: Writer) -> bool:
    """Replace the writer's chunk index list by a CompactChunkIndexes, before its first chunk.

    Returns False (and changes nothing) when this mcap version keeps its chunk indexes elsewhere
    or the writer has written a chunk already: the writer then works as it is, with more memory.
    """
    current = getattr(writer, _MANGLED, None)
    if not isinstance(current, list) or current:
        return False
    setattr(writer, _MANGLED, CompactChunkIndexes())
    return True
