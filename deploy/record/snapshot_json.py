"""The recorder's JSON of the two repeated snapshots, from each item's text kept while it repeats.

A repeated snapshot is decoded from its predecessor (``rt_core.messages.repeats``) and shares its
items with it: a ``lola/world/objects`` item is the very dict, an ``lola/env/obstacles`` item has
the very ``parts`` list and a new ``stamp``. The recorder writes every message as JSON; converting
and dumping a 1,000-object snapshot cost it 10-20 ms, 5,000 more than its 50 ms period. Here each
item's text is kept with the object it was made of (held, so that its id is not reused) and the
message's text is joined from the head's and the items' texts: the same text as
``json.dumps(to_jsonable(msg), separators=(",", ":"))`` (a JSON object is its members joined by
commas; ``tests/test_crowd.py`` compares them). Any other message gives None: the caller dumps it.
"""

from __future__ import annotations

import json
import operator
from collections.abc import Mapping
from typing import Any

from rt_core import messages as msgs

#: topic -> the list field of its items
TOPICS = {msgs.KEY_WORLD_OBJECTS: "objects", msgs.KEY_OBSTACLES: "obstacles"}
#: the key orders of an obstacle item whose text is kept: a standing one (velocity None, which the
#: JSON leaves out, or absent)
ITEM_KEYS = (["id", "parts", "velocity", "stamp"], ["id", "parts", "stamp"])


def _dumps(value: Any) -> str:
    return json.dumps(msgs.to_jsonable(value), separators=(",", ":"), allow_nan=False)


class SnapshotJSON:
    """JSON text of snapshot messages, reusing the texts of repeated items."""

    def __init__(self) -> None:
        self._kept: dict[str, dict[str, tuple[object, str]]] = {t: {} for t in TOPICS}
        #: topic -> (the last message's items, or their parts lists; their texts in order)
        self._last: dict[str, tuple[list, list[str]]] = {}

    def _repeat(self, topic: str, items: list) -> str | None:
        """The items' joined text when they are the very items (parts lists) of the last
        message, in the same order, and (obstacles) all stamped alike; else None."""
        last = self._last.get(topic)
        if last is None or len(last[0]) != len(items):
            return None
        try:
            if TOPICS[topic] != "obstacles":
                same = all(map(operator.is_, items, last[0]))
                return ",".join(last[1]) if same else None
            if not all(map(operator.is_, [it["parts"] for it in items], last[0])):
                return None
            stamps = {it["stamp"] for it in items}
        except (KeyError, TypeError):
            return None
        if len(stamps) != 1:
            return None
        tx = _dumps(next(iter(stamps))) + "}"
        return tx.join(last[1]) + tx

    def dumps(self, topic: str, msg: Mapping[str, Any]) -> str | None:
        """The JSON text of the decoded snapshot ``msg`` of ``topic``, or None (not one of the
        snapshot topics, or not in the decoded form)."""
        field = TOPICS.get(topic)
        if field is None or not isinstance(msg, dict) or next(reversed(msg), None) != field:
            return None
        items = msg[field]
        if not isinstance(items, list):
            return None
        head = _dumps({k: v for k, v in msg.items() if k != field})
        sep = "," if head != "{}" else ""
        body = self._repeat(topic, items)
        if body is not None:
            return f'{head[:-1]}{sep}"{field}":[{body}]}}'
        kept, new = self._kept[topic], {}
        texts = []
        stamped = field == "obstacles"
        stamp_text: dict[float, str] = {}  # a snapshot's items mostly share one stamp
        for item in items:
            if not isinstance(item, dict):
                return None
            oid = item.get("id")
            what = item.get("parts") if stamped else item
            if stamped and item.get("velocity") is not None:
                return None  # a moving obstacle: its text is not kept (``ITEM_KEYS``)
            k = kept.get(oid)
            if k is None or k[0] is not what:
                if stamped:
                    if list(item) not in ITEM_KEYS:
                        return None
                    k = (what, _dumps({"id": oid, "parts": what})[:-1] + ',"stamp":')
                else:
                    k = (what, _dumps(item))
            new[oid] = k
            if stamped:
                st = item["stamp"]
                tx = stamp_text.get(st)
                if tx is None:
                    tx = stamp_text[st] = _dumps(st) + "}"
                texts.append(k[1] + tx)
            else:
                texts.append(k[1])
        self._kept[topic] = new
        self._last[topic] = (
            [it.get("parts") if stamped else it for it in items],
            [new[it.get("id")][1] for it in items],
        )
        return f'{head[:-1]}{sep}"{field}":[{",".join(texts)}]}}'
