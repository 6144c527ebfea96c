"""The processes' log lines, for ``foxglove.Log``.

In the process group every child writes its log to ``<run dir>/<role>.log`` in the format of
``rt_core.process_startup`` (``%(asctime)s <name> %(levelname)s %(message)s``); ``LogTail`` reads
what each file gained since the last call. A line that does not start a record (a traceback's)
belongs to the record before it and keeps its level. In a lockstep run (one process)
``RecorderLogHandler`` hands the records to the scene directly.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

from deploy.foxglove.scene import LEVELS

_LINE = re.compile(
    r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) (\S+) (DEBUG|INFO|WARNING|ERROR|CRITICAL) (.*)$"
)
MAX_LINE = 4096  # characters of one line kept
MAX_READ = 1 << 20  # bytes read from one file per call

LogLine = tuple[float, int, str, str, str]  # wall time, level, process, text, file name


def parse_line(line: str, file: str, previous: LogLine | None) -> LogLine:
    """One log line as (wall time, level, process, text, file)."""
    m = _LINE.match(line)
    if m is None:
        t, level, name = (
            (previous[0], previous[1], previous[2]) if previous else (time.time(), 0, "")
        )
        return (t, level, name or Path(file).stem, line[:MAX_LINE], file)
    when, name, level, text = m.groups()
    try:
        t = datetime.strptime(when, "%Y-%m-%d %H:%M:%S,%f").timestamp()
    except ValueError:
        t = time.time()
    return (t, LEVELS[level], name, text[:MAX_LINE], file)


class LogTail:
    """What the ``*.log`` files of a directory gained since the last ``read``."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self._offsets: dict[Path, int] = {}
        self._partial: dict[Path, str] = {}
        self._last: dict[Path, LogLine] = {}

    def read(self) -> list[LogLine]:
        out: list[LogLine] = []
        try:
            files = sorted(self.directory.glob("*.log"))
        except OSError:
            return out
        for path in files:
            try:
                with open(path, "rb") as f:
                    f.seek(self._offsets.get(path, 0))
                    data = f.read(MAX_READ)
                    self._offsets[path] = f.tell()
            except OSError:
                continue
            if not data:
                continue
            text = self._partial.pop(path, "") + data.decode(errors="replace")
            lines = text.split("\n")
            if lines[-1]:
                self._partial[path] = lines[-1]  # an incomplete last line: the next read ends it
            for line in lines[:-1]:
                if not line.strip():
                    continue
                rec = parse_line(line, path.name, self._last.get(path))
                self._last[path] = rec
                out.append(rec)
        return out


class RecorderLogHandler(logging.Handler):
    """A logging handler that hands every record to ``sink`` as a LogLine (lockstep runs)."""

    def __init__(self, sink: Callable[[LogLine], None], level: int = logging.INFO) -> None:
        super().__init__(level)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = LEVELS.get(record.levelname, 0)
            self.sink((record.created, level, record.name, record.getMessage()[:MAX_LINE], ""))
        except Exception:  # noqa: BLE001 - a log line must never break the run
            self.handleError(record)
