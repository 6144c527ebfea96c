"""``lola campaign compare A.json B.json [--json]``: two campaigns' outcomes, scene by scene.

Scenes are matched by seed; a scene agrees when both campaigns put it into the same outcome class
(issue 14: the realtime group's classes against the lockstep ones of the same scenes, ``lola
campaign ... --mode realtime --json`` against the same command without ``--mode``). The settings
that decide a scene (generator, kinds, plant, plant seeds, RCA, configuration) are compared too: a
difference is named, since the scenes are then not the same. Exit 0 when compared, 2 when a file
is not a ``lola.campaign/1`` JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

SCHEMA = "lola.campaign-compare/1"
#: the campaign settings that decide what a scene is (besides its seed)
SETTINGS = ("generator", "kinds", "plant", "plant_seed_base", "rca")


class CompareError(ValueError):
    """A file that is not a campaign JSON."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", type=Path, help="a campaign JSON (lola.campaign/1), e.g. the lockstep one")
    p.add_argument("b", type=Path, help="the other, e.g. the realtime one")
    p.add_argument("--json", action="store_true", help=f"print the {SCHEMA} JSON")


def load(path: Path) -> dict[str, Any]:
    from deploy.campaign.summary import SCHEMA as CAMPAIGN

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CompareError(f"{path}: {exc}") from None
    if not isinstance(data, dict) or data.get("schema") != CAMPAIGN:
        raise CompareError(f"{path}: not a {CAMPAIGN} JSON")
    return data


def _side(path: Path, c: dict[str, Any]) -> dict[str, Any]:
    return {"path": str(path), "mode": c.get("mode", "lockstep"), "n": c.get("n")}


def compare(a: dict[str, Any], b: dict[str, Any], paths=("A", "B")) -> dict[str, Any]:
    """The ``lola.campaign-compare/1`` document of campaigns ``a`` and ``b``."""
    sb = {r["seed"]: r for r in b.get("scenes", [])}
    seeds_a = [r["seed"] for r in a.get("scenes", [])]
    rows = []
    for r in a.get("scenes", []):
        other = sb.get(r["seed"])
        if other is None:
            continue
        rows.append(
            {
                "seed": r["seed"],
                "kind": r.get("kind") or other.get("kind"),
                "a": r["outcome"],
                "b": other["outcome"],
                "agree": r["outcome"] == other["outcome"],
            }
        )
    differ = [k for k in SETTINGS if a.get(k) != b.get(k)]
    if (a.get("config") or {}).get("digest") != (b.get("config") or {}).get("digest"):
        differ.append("config")
    return {
        "schema": SCHEMA,
        "a": _side(paths[0], a),
        "b": _side(paths[1], b),
        "scenes": len(rows),
        "agree": sum(1 for r in rows if r["agree"]),
        "only_a": [s for s in seeds_a if s not in sb],
        "only_b": [s for s in sb if s not in set(seeds_a)],
        "settings_differ": differ,
        "rows": rows,
    }


def format_text(c: dict[str, Any]) -> str:
    a, b = c["a"], c["b"]
    lines = [
        f"A {a['path']} ({a['mode']}), B {b['path']} ({b['mode']})",
        f"  agree       {c['agree']} of {c['scenes']} scenes (the same outcome class)",
    ]
    if c["settings_differ"]:
        lines.append(
            "  settings    differ in " + ", ".join(c["settings_differ"]) + ": not the same scenes"
        )
    for side in ("only_a", "only_b"):
        if c[side]:
            lines.append(f"  {side:<11} {len(c[side])} seeds: {_seed_ranges(c[side])}")
    for r in c["rows"]:
        if not r["agree"]:
            lines.append(
                f"  differs     seed {r['seed']} {r['kind'] or '?'}: A {r['a']}, B {r['b']}"
            )
    return "\n".join(lines)


def _seed_ranges(seeds: list[int]) -> str:
    """Sorted seeds as runs of consecutive ones: "1020-1499" or "7, 9-11"."""
    runs: list[list[int]] = []
    for s in sorted(seeds):
        if runs and s == runs[-1][1] + 1:
            runs[-1][1] = s
        else:
            runs.append([s, s])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def run(args: argparse.Namespace) -> int:
    try:
        c = compare(load(args.a), load(args.b), (args.a, args.b))
    except CompareError as exc:
        print(f"lola campaign compare: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(c, indent=2) if args.json else format_text(c))
    return 0
