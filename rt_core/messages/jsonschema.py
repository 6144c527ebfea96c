"""The JSON Schema of each message schema, for MCAP channels and Foxglove."""

from __future__ import annotations

from rt_core.messages.schemas import SCHEMAS


def json_schema(schema_id: str) -> dict:
    """The JSON Schema (draft 2020-12) of a message schema, for MCAP and Foxglove."""
    s = SCHEMAS.get(schema_id)
    if s is None:
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "type": "object",
            "title": schema_id,
            "description": "schema without a built-in description",
            "properties": {"schema": {"type": "string"}, "t": {"type": "number"}},
        }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **s.body.json_schema(),
        "title": schema_id,
        "description": s.doc,
    }
