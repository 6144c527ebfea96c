"""Message schemas of the group's zenoh channels: msgpack encoding and validating, bounded decoders.

Every message is a msgpack map with ``"schema": "lola.<name>/<version>"`` and ``"t"`` (seconds on
the group's clock: simulation time in lockstep mode, ``time.time()`` in real-time mode). The
schemas are declared once, as data (``SCHEMAS``); the validator, the JSON Schema the recorder
writes to MCAP and the field tables of docs/channels.md all follow from that declaration.

Why the decoders are strict: the controller and the planner act on what they receive, so a
message that is malformed, non-finite, out of range, of an unknown version or on the wrong
channel is rejected whole, with a ``MessageError`` naming the field and one reason code
(``REASONS``). A ``Rejections`` counter keeps the per-channel, per-reason counts that a process
reports on ``lola/sys/**`` and the run report sums into ``inputs.rejected``.

Why the unpacker is bounded: see ``codec.unpack`` and docs/channels.md ("Decoding").

One concept per module: ``keys`` (channels), ``limits``, ``errors`` (reasons, MessageError),
``spec`` (the field types), ``schemas`` (the declarations), ``fast`` (the msgspec types compiled
from them), ``decoders`` (registered decoders: plan steps), ``codec`` (unpack, validate, decode,
encode), ``jsonschema``, ``docs`` (the tables of docs/channels.md), ``ssv`` (SSV helpers),
``rejections``. ``from rt_core import messages as msgs`` gives all of their public names.
"""

from __future__ import annotations

from rt_core.messages.codec import (
    decode,
    encode,
    encode_item,
    encode_items,
    message,
    to_jsonable,
    unpack,
    validate,
)
from rt_core.messages.decoders import register_decoder
from rt_core.messages.errors import REASONS, MessageError
from rt_core.messages.jsonschema import json_schema
from rt_core.messages.keys import (
    KEY_ALL,
    KEY_EVENTS,
    KEY_OBSTACLE_CHANGES,
    KEY_OBSTACLES,
    KEY_OBSTACLES_ALL,
    KEY_PLAN_REQUEST,
    KEY_PLAN_STATS,
    KEY_PLAN_STEP,
    KEY_POSE_ESTIMATE,
    KEY_RUN_INFO,
    KEY_START,
    KEY_STOP,
    KEY_TELEMETRY,
    KEY_TRUTH,
    KEY_WALK,
    KEY_WORLD_OBJECTS,
    sys_key,
)
from rt_core.messages.limits import (
    MAX_BATCH,
    MAX_BYTES,
    MAX_CONTACTS,
    MAX_COORD,
    MAX_DETAIL_LEN,
    MAX_ID_LEN,
    MAX_OBJECTS,
    MAX_OBSTACLES,
    MAX_PARTS,
    MAX_SEQ,
    MAX_STAGES,
    MIN_DISTANCE,
    NO_DISTANCE,
    SMALL_ARRAY,
)
from rt_core.messages.rejections import Rejections
from rt_core.messages.schemas import (
    CURRENT,
    SCHEMAS,
    Schema,
    max_bytes_for_key,
    schema_for_key,
)
from rt_core.messages.spec import (
    Bool,
    Field,
    Float,
    FloatArray,
    Int,
    IntArray,
    ListOf,
    MapOf,
    Spec,
    Str,
    Struct,
)
from rt_core.messages.ssv import distance_for_message, obstacle_ssvs, ssv_part

__all__ = [
    "CURRENT",
    "KEY_ALL",
    "KEY_EVENTS",
    "KEY_OBSTACLE_CHANGES",
    "KEY_OBSTACLES",
    "KEY_OBSTACLES_ALL",
    "KEY_PLAN_REQUEST",
    "KEY_PLAN_STATS",
    "KEY_PLAN_STEP",
    "KEY_RUN_INFO",
    "KEY_START",
    "KEY_STOP",
    "KEY_POSE_ESTIMATE",
    "KEY_TELEMETRY",
    "KEY_TRUTH",
    "KEY_WALK",
    "KEY_WORLD_OBJECTS",
    "MAX_BATCH",
    "MAX_BYTES",
    "MAX_CONTACTS",
    "MAX_COORD",
    "MAX_DETAIL_LEN",
    "MAX_ID_LEN",
    "MAX_OBJECTS",
    "MAX_OBSTACLES",
    "MAX_PARTS",
    "MAX_SEQ",
    "MAX_STAGES",
    "MIN_DISTANCE",
    "NO_DISTANCE",
    "REASONS",
    "SCHEMAS",
    "SMALL_ARRAY",
    "Bool",
    "Field",
    "Float",
    "FloatArray",
    "Int",
    "IntArray",
    "ListOf",
    "MapOf",
    "MessageError",
    "Rejections",
    "Schema",
    "Spec",
    "Str",
    "Struct",
    "decode",
    "distance_for_message",
    "encode",
    "encode_item",
    "encode_items",
    "json_schema",
    "max_bytes_for_key",
    "message",
    "obstacle_ssvs",
    "register_decoder",
    "schema_for_key",
    "ssv_part",
    "sys_key",
    "to_jsonable",
    "unpack",
    "validate",
]
