"""Per-cycle telemetry collected into preallocated arrays and emitted as batches.

The controller (and the simulator host for ground truth) calls ``record(**values)`` once per
cycle; every ``batch_size`` cycles ``record`` returns a batch: a dict of field -> list (one entry
per cycle; vectors as lists of lists), ready for msgpack/JSON. Batching keeps the message rate at
a few per second (architecture.md: a zenoh message costs 130-150 us of receiver CPU).

Fields are fixed when the batcher is made (name -> width, 1 for scalars), so nothing is allocated
per cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TelemetryBatcher:
    fields: dict[str, int]
    batch_size: int = 50

    def __post_init__(self) -> None:
        self._buf = {k: np.full((self.batch_size, w), np.nan) for k, w in self.fields.items()}
        self._n = 0

    def record(self, **values: object) -> dict | None:
        """Store one cycle's values (missing fields stay NaN); returns a full batch or None."""
        i = self._n
        for k, v in values.items():
            self._buf[k][i] = v
        self._n += 1
        if self._n == self.batch_size:
            return self.flush()
        return None

    def flush(self) -> dict | None:
        """The pending cycles as a batch (None if there are none)."""
        n = self._n
        if n == 0:
            return None
        out: dict[str, list] = {}
        for k, w in self.fields.items():
            a = self._buf[k][:n]
            out[k] = (a[:, 0] if w == 1 else a).tolist()
            self._buf[k][:n] = np.nan
        self._n = 0
        return out


def concat_batches(batches: list[dict]) -> dict[str, np.ndarray]:
    """Join batches (as read back from a recording) into one array per field."""
    if not batches:
        return {}
    keys = [k for k in batches[0] if isinstance(batches[0][k], list)]
    return {k: np.asarray([x for b in batches for x in b.get(k, [])], dtype=float) for k in keys}
