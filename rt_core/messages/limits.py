"""Bounds of the channels: element counts of the schemas, byte limits, the unpacker's limits."""

from __future__ import annotations

MAX_OBSTACLES = 10_000  #: obstacles in one snapshot
MAX_PARTS = 64  #: SSV parts of one obstacle
MAX_OBJECTS = 10_000  #: real objects in one world snapshot
MAX_BATCH = 1_000  #: controller cycles in one telemetry message (2 s at 2 ms)
MAX_STAGES = 16  #: named compute stages in telemetry
MAX_CONTACTS = 1_000  #: body pairs in one truth message
MAX_SEQ = 2**62  #: a source's message sequence number
MAX_ID_LEN = 64  #: characters of an id, process or body name
MAX_DETAIL_LEN = 1_000  #: characters of a free-text detail
MAX_COORD = 1.0e4  #: |coordinate| in m: anything farther is a unit or frame error
#: the distance reported when there is nothing to measure against (no obstacle in range), m
NO_DISTANCE = 1.0e3
MIN_DISTANCE = -10.0  #: m: deeper penetration than this is impossible for a 1.8 m robot

#: byte limits of one payload per schema name; at the extreme they bind before the count limits
#: (10,000 obstacles of 64 triangle parts would be 70 MB; 8 MiB holds ~75,000 triangle parts)
MAX_BYTES: dict[str, int] = {
    "world_objects": 8 * 1024 * 1024,
    "obstacles": 8 * 1024 * 1024,
    "obstacle_changes": 8 * 1024 * 1024,
    "walk_cmd": 4 * 1024,
    "plan_request": 4 * 1024,
    "plan_step": 1024 * 1024,
    "telemetry": 4 * 1024 * 1024,
    "pose_estimate": 256 * 1024,
    "sim_truth": 1024 * 1024,
    "heartbeat": 4 * 1024,
    "status": 256 * 1024,
    "rejected": 16 * 1024,
    "sim_event": 16 * 1024,
    "start": 4 * 1024,
    "stop": 4 * 1024,
    "plan_stats": 4 * 1024,
    "run_info": 256 * 1024,
}
_MAX_ARRAY = 100_000
#: numbers up to which FloatArray checks a nested list in Python (FloatArray._small_valid)
SMALL_ARRAY = 64
_MAX_MAP = 4_096
_MAX_STR = 64 * 1024
_CONTAINER_BYTES = 16  # at most one list or map per this many payload bytes
