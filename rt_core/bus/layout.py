"""The actuator bus's contract: the two blocks' fields, the segment's header and offsets, and the
layout hash both sides check (``docs/channels.md``, "The actuator bus").

Segment layout (byte offsets; all little-endian)::

    0                    header (HEADER_DTYPE, padded to HEADER_SIZE = 256)
    256                  state block:   seq (u64) | pad to 64 | payload (state dtype) | pad to 64
    256 + state_size     command block: seq (u64) | pad to 64 | payload (command dtype) | pad to 64

The layout is defined from field lists (name, dtype, shape): the header carries a magic, a layout
version and a 64-bit hash of the field names, dtypes, shapes, offsets and the joint order, so the
side that attaches can refuse a segment that differs, naming what differs.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rt_core.config import default_config
from rt_core.model.robot_model import ACTUATED_JOINTS, N_ACTUATED

MAGIC = b"LOLABUS1"
#: bump when the meaning of the header or of a field changes without changing names/shapes
LAYOUT_VERSION = 1
HEADER_SIZE = 256
CACHE_LINE = 64
DEFAULT_SHM_DIR = Path("/dev/shm")

#: command ``mode`` word (same values as rt_core.controller.walking_controller.MODE_*)
MODE_OFF = 0  # servo off / damping
MODE_POSITION = 1  # position control on q_ref (with qd_ref as rate feed-forward)
MODE_HOLD = 2  # hold the last position targets

#: knots a command's horizon of set points holds at most (``COMMAND_FIELDS`` ``q_horizon``)
HORIZON_KNOTS = 30

#: state ``status`` word: bit flags set by the simhost
STATUS_RUNNING = 1 << 0  # the simulation is stepping
STATUS_SERVO_ON = 1 << 1  # actuators follow commands (not in MODE_OFF)
STATUS_FALLEN = 1 << 2  # the robot has fallen (ground truth)
STATUS_LOCKSTEP = 1 << 3  # the simhost runs in lockstep with the controller

#: header ``state`` word
HDR_READY = 1
HDR_CLOSED = 2

#: free-running default: the simhost's publication period
DEFAULT_PERIOD_S = default_config().controller.period


@dataclass(frozen=True)
class Field:
    """One field of a block: name, numpy dtype string (explicit little-endian), shape, meaning."""

    name: str
    dtype: str
    shape: tuple[int, ...] = ()
    doc: str = ""


STATE_FIELDS: tuple[Field, ...] = (
    Field("counter", "<u8", (), "state number, 1, 2, ... (set by publish_state)"),
    Field(
        "publish_ns",
        "<i8",
        (),
        "writer's CLOCK_MONOTONIC at publication, ns (set by publish_state)",
    ),
    Field("sim_time", "<f8", (), "simulation time, s"),
    Field("q", "<f8", (N_ACTUATED,), "joint angles, rad, in ACTUATED_JOINTS order"),
    Field("qd", "<f8", (N_ACTUATED,), "joint rates, rad/s"),
    Field(
        "foot_ft",
        "<f8",
        (2, 6),
        "rows right, left foot; (fx, fy, fz, tx, ty, tz) in the foot frame, N and N m",
    ),
    Field("imu_quat", "<f8", (4,), "IMU orientation quaternion (w, x, y, z), world <- IMU"),
    Field("gyro", "<f8", (3,), "IMU angular rate, rad/s, IMU frame"),
    Field("accel", "<f8", (3,), "IMU specific force, m/s^2, IMU frame"),
    Field("status", "<u4", (), "STATUS_* bit flags"),
)

COMMAND_FIELDS: tuple[Field, ...] = (
    Field("counter", "<u8", (), "command number, 1, 2, ... (set by publish_command)"),
    Field(
        "state_counter",
        "<u8",
        (),
        "counter of the state this command answers (set by publish_command)",
    ),
    Field(
        "heartbeat",
        "<i8",
        (),
        "controller's CLOCK_MONOTONIC at publication, ns (set by publish_command)",
    ),
    Field("q_ref", "<f8", (N_ACTUATED,), "joint position targets, rad"),
    Field("qd_ref", "<f8", (N_ACTUATED,), "joint rate targets, rad/s"),
    Field("mode", "<u4", (), "MODE_OFF, MODE_POSITION or MODE_HOLD"),
    Field("horizon_n", "<u4", (), "knots of q_horizon in use (0: no horizon)"),
    Field("horizon_dt", "<f8", (), "s between the horizon's knots, from q_ref's cycle"),
    Field(
        "q_horizon",
        "<f8",
        (HORIZON_KNOTS, N_ACTUATED),
        "joint targets (rad) at horizon_dt, 2 horizon_dt, ... after q_ref's cycle, played by the "
        "servos while no newer command arrives (simhost.servo_command)",
    ),
)

HEADER_DTYPE = np.dtype(
    [
        ("magic", "S8"),
        ("version", "<u4"),
        ("header_size", "<u4"),
        ("layout_hash", "<u8"),
        ("total_size", "<u8"),
        ("state_offset", "<u8"),
        ("state_size", "<u8"),
        ("command_offset", "<u8"),
        ("command_size", "<u8"),
        ("creator_pid", "<u8"),
        ("creator_start", "<u8"),  # /proc/<pid>/stat starttime (clock ticks since boot)
        ("state", "<u4"),  # HDR_READY / HDR_CLOSED
        ("lockstep", "<u4"),
        ("period_ns", "<u8"),
        ("run_id", "S64"),
    ]
)
assert HEADER_DTYPE.itemsize <= HEADER_SIZE


def _round_up(n: int, to: int) -> int:
    return (n + to - 1) // to * to


def block_dtype(fields: Sequence[Field]) -> np.dtype:
    """Structured dtype of a block's payload, C-aligned (every field at its natural alignment)."""
    names = [f.name for f in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"field names must be unique, got {names}")
    for f in fields:
        if not re.fullmatch(r"[a-z_][a-z0-9_]*", f.name):
            raise ValueError(f"field name {f.name!r} must match [a-z_][a-z0-9_]*")
        dt = np.dtype(f.dtype)
        if dt.kind not in "uif" or dt.byteorder == ">":
            raise ValueError(
                f"field {f.name!r}: dtype {f.dtype!r} must be a little-endian int/uint/float"
            )
    return np.dtype([(f.name, f.dtype, f.shape) for f in fields], align=True)


@dataclass(frozen=True)
class BusLayout:
    """Both blocks' field lists, their dtypes, the segment's offsets and the layout hash."""

    state_fields: tuple[Field, ...] = STATE_FIELDS
    command_fields: tuple[Field, ...] = COMMAND_FIELDS
    joints: tuple[str, ...] = ACTUATED_JOINTS

    def __post_init__(self) -> None:
        for block, fields, needed in (
            ("state", self.state_fields, ("counter", "publish_ns")),
            ("command", self.command_fields, ("counter", "state_counter", "heartbeat")),
        ):
            dt = block_dtype(fields)
            for name in needed:
                if name not in dt.names or dt[name].shape != () or dt[name].kind not in "ui":
                    raise ValueError(f"{block} block needs a scalar integer field {name!r}")

    @property
    def state_dtype(self) -> np.dtype:
        return block_dtype(self.state_fields)

    @property
    def command_dtype(self) -> np.dtype:
        return block_dtype(self.command_fields)

    @property
    def state_size(self) -> int:
        """Bytes of the state block: the seq word's cache line plus the payload rounded up to
        lines."""
        return CACHE_LINE + _round_up(self.state_dtype.itemsize, CACHE_LINE)

    @property
    def command_size(self) -> int:
        return CACHE_LINE + _round_up(self.command_dtype.itemsize, CACHE_LINE)

    @property
    def state_offset(self) -> int:
        return HEADER_SIZE

    @property
    def command_offset(self) -> int:
        return HEADER_SIZE + self.state_size

    @property
    def total_size(self) -> int:
        return HEADER_SIZE + self.state_size + self.command_size

    def describe(self) -> str:
        """Canonical text of the layout; its SHA-256 gives ``layout_hash``."""
        lines = [f"version={LAYOUT_VERSION}", "joints=" + ",".join(self.joints)]
        for block, dt in (("state", self.state_dtype), ("command", self.command_dtype)):
            for name in dt.names:
                sub, offset = dt.fields[name][0], dt.fields[name][1]
                base = sub.base if sub.shape else sub
                lines.append(f"{block}.{name}:{base.str}:{list(sub.shape)}@{offset}")
            lines.append(f"{block}.itemsize={dt.itemsize}")
        return "\n".join(lines)

    @property
    def layout_hash(self) -> int:
        return int.from_bytes(hashlib.sha256(self.describe().encode()).digest()[:8], "little")


DEFAULT_LAYOUT = BusLayout()
