"""The schema sections of docs/channels.md, written from the declarations.

``python -m rt_core.messages.docs [--write docs/channels.md]`` prints them, or replaces the text
between the two markers in the file; ``tests/test_messages.py`` checks the file holds exactly
what this writes.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from rt_core.messages.schemas import SCHEMAS, Schema
from rt_core.messages.spec import Struct

BEGIN = (
    "<!-- schemas: written by `python -m rt_core.messages.docs --write`; edit rt_core/messages -->"
)
END = "<!-- end of the written schemas -->"


def _table(struct: Struct, envelope: bool) -> list[str]:
    rows = ["| field | type | unit | req. | meaning |", "| --- | --- | --- | --- | --- |"]
    for name, f in struct.fields.items():
        if envelope and name in ("schema", "t"):
            continue  # the envelope's table
        req = "yes" if f.required else "no"
        rows.append(f"| `{name}` | {f.spec.describe()} | {f.unit} | {req} | {f.doc} |")
    return rows


def section(schema: Schema) -> str:
    """The section of one schema: heading, what it is, who sends it, its tables."""
    lines = [
        f"### `{schema.key}` — `{schema.id}`",
        "",
        schema.doc,
        "",
        f"From: {schema.publishers}. To: {schema.subscribers}. "
        f"At most {schema.max_bytes // 1024} KiB per message.",
        "",
        "The message:",
        "",
    ]
    for struct in schema.body.nested():
        if struct is not schema.body:
            lines += ["", f"`{struct.name}`:" + (f" {struct.doc}." if struct.doc else ""), ""]
        lines += _table(struct, struct is schema.body)
    return "\n".join(lines) + "\n"


def schemas_text() -> str:
    """Every schema's section, in the order of ``SCHEMAS``, between the markers."""
    return "\n".join([BEGIN, "", *(section(s) for s in SCHEMAS.values()), END])


def replace_in(text: str) -> str:
    """``text`` with what lies between the markers (the markers included) written anew."""
    start, end = text.index(BEGIN), text.index(END) + len(END)
    return text[:start] + schemas_text() + text[end:]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rt_core.messages.docs", description=__doc__)
    p.add_argument("--write", type=Path, metavar="FILE", help="replace the sections in FILE")
    args = p.parse_args(argv)
    if args.write is None:
        sys.stdout.write(schemas_text() + "\n")
        return 0
    args.write.write_text(replace_in(args.write.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
