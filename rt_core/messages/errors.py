"""Rejections: the reason codes and ``MessageError``, which names the field and the value."""

from __future__ import annotations

from rt_core.plain import plain_repr

#: every rejection reason, with what it means
REASONS: dict[str, str] = {
    "too_large": "payload larger than the channel's byte limit, or too many elements",
    "not_msgpack": "the payload is not one complete msgpack value",
    "not_a_map": "the message is not a map",
    "duplicate_key": "a map holds the same key twice",
    "unknown_channel": "the key expression is not a channel of the group",
    "unknown_schema": "the schema field is missing, malformed or names no known schema",
    "unsupported_version": "a known schema, but a version this code does not read",
    "wrong_channel": (
        "the schema does not belong on this channel (or the process in the key differs)"
    ),
    "missing_field": "a required field is absent",
    "unknown_field": "a field the schema does not define",
    "wrong_type": "a field has the wrong type",
    "wrong_size": "an array has the wrong length or shape",
    "too_many": "a list exceeds its bound (obstacles, parts, cycles, ...)",
    "not_finite": "NaN or infinity where a number is needed",
    "out_of_range": "a number outside its physical range (e.g. a negative radius)",
    "bad_value": "a value outside its set of choices, or inconsistent with another field",
    "duplicate_id": "two entries carry the same id",
    "no_decoder": "no decoder is registered for this schema",
    "invalid": "the registered decoder rejected the message",
}


class MessageError(ValueError):
    """A rejected message: ``reason`` is one of ``REASONS``, ``detail`` names the field and the
    value."""

    def __init__(
        self, reason: str, detail: str, channel: str | None = None, schema: str | None = None
    ):
        assert reason in REASONS, reason
        self.reason = reason
        self.detail = detail
        self.channel = channel
        self.schema = schema
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.channel}: " if self.channel else ""
        return f"{where}{self.reason}: {self.detail}"

    def on(self, channel: str | None, schema: str | None = None) -> MessageError:
        """The same error, tagged with the channel (and schema) it arrived on."""
        self.channel = channel if self.channel is None else self.channel
        self.schema = schema if self.schema is None else self.schema
        self.args = (self._text(),)
        return self


def _short(x: object, n: int = 60) -> str:
    s = plain_repr(x)
    return s if len(s) <= n else s[: n - 3] + "..."
