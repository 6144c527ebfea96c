"""The group's zenoh key expressions (channels) and the names that may appear in them."""

from __future__ import annotations

import re

KEY_WORLD_OBJECTS = "lola/world/objects"
KEY_OBSTACLES = "lola/env/obstacles"
#: a source's changes of its obstacle set since its last message (below the snapshots' key, so
#: that one subscriber on ``KEY_OBSTACLES_ALL`` gets a source's snapshots and changes in order)
KEY_OBSTACLE_CHANGES = "lola/env/obstacles/changes"
KEY_OBSTACLES_ALL = "lola/env/obstacles/**"  #: both: ``**`` matches zero chunks too
KEY_WALK = "lola/cmd/walk"
KEY_PLAN_REQUEST = "lola/plan/request"
KEY_PLAN_STEP = "lola/plan/step"
KEY_TELEMETRY = "lola/ctrl/telemetry"
#: the controller's base pose estimate of each cycle, batched as the telemetry (a few kB where a
#: telemetry batch is about 80 kB: what perception's odometry frame reads)
KEY_POSE_ESTIMATE = "lola/ctrl/pose"
KEY_TRUTH = "lola/sim/truth"
KEY_EVENTS = "lola/sim/events"
KEY_PLAN_STATS = "lola/plan/stats"
KEY_RUN_INFO = "lola/run/info"
KEY_START = "lola/sys/start"
KEY_STOP = "lola/sys/stop"
KEY_ALL = "lola/**"
_SYS_KINDS = ("heartbeat", "status", "rejected")

_PROCESS_RE = re.compile(r"[a-z0-9_\-]{1,64}")
_SCHEMA_RE = re.compile(r"lola\.([a-z][a-z0-9_]*)/([0-9]{1,6})")


def sys_key(kind: str, process: str) -> str:
    """``lola/sys/<kind>/<process>`` for kind in heartbeat, status, rejected."""
    if kind not in _SYS_KINDS:
        raise ValueError(f"sys key kind must be one of {_SYS_KINDS}, got {kind!r}")
    if not _PROCESS_RE.fullmatch(process or ""):
        raise ValueError(f"process name must match {_PROCESS_RE.pattern}, got {process!r}")
    return f"lola/sys/{kind}/{process}"
