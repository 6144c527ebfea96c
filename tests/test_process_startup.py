"""A group process keeps its heap (``rt_core.process_startup.keep_heap``), whatever malloc tunables
it inherits: judged by glibc's own account (``mallinfo2``: bytes the heap holds from the kernel,
bytes in blocks mapped apart), in a fresh interpreter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: 64 blocks of 64 KB (below malloc's mmap threshold: on the heap) freed in reverse, then one
#: block of 8 MB (above it: mapped apart unless M_MMAP_MAX is 0)
PROBE = """
import ctypes, ctypes.util, json, sys
from rt_core.process_startup import keep_heap

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
libc.mallinfo2.restype = MallInfo2
kept = keep_heap() if sys.argv[1] == "keep" else None
blocks = [libc.malloc(64 * 1024) for _ in range(64)]
full = libc.mallinfo2().arena
for b in reversed(blocks):
    libc.free(b)
freed = libc.mallinfo2().arena
mapped = libc.mallinfo2().hblkhd
big = libc.malloc(8 * 1024 * 1024)
print(json.dumps({"kept": kept, "given_back": full - freed,
                  "big_mapped": libc.mallinfo2().hblkhd - mapped}))
libc.free(big)
"""


def _probe(mode: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_an_inherited_trim_threshold_gives_memory_back_and_keep_heap_stops_it():
    plain = _probe("plain")
    assert plain["given_back"] >= 3 * 1024 * 1024  # the inherited 64 KB threshold trims
    assert plain["big_mapped"] >= 8 * 1024 * 1024  # the 8 MB block had a mapping of its own
    kept = _probe("keep")
    assert kept["kept"] is True
    assert kept["given_back"] == 0  # the heap's top stays
    assert kept["big_mapped"] == 0  # from the heap, kept there too
