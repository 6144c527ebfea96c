"""``lola crowd``: a crowded test world, a straight walk among hundreds to thousands of objects.

``crowd_scene(objects, seed)`` draws, with ``random.Random(seed)``, a straight walk of ``steps``
steps along world x (Exp. 1's: 8 of 0.3 m) and ``objects`` static objects (boxes, cylinders and
spheres in turn):

- ``near`` of them within reach of the feet along the path: ``crossings`` boxes in the path to
  step over (the paper's Exp. 1 box at 1.2 m, further ones 3 m apart), the rest beside the lanes
  (``NEAR_LATERAL`` from the path's centre line, so that a foot that strays meets them) at
  heights up to ``NEAR_HEIGHT``;
- the others beside the path, ``FAR_LATERAL`` m or more from it on either side, spread over the
  walk's length and ``FAR_MARGIN`` before and after it: the world the simulator, perception,
  planner and controller must hold without paying for it.

The scene is a scenario in the file's layout (``rt_core.world.scenario``), written as TOML by
``deploy.campaign.scene_file``; docs/world.md has the acceptance runs on it.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from pathlib import Path
from typing import Any

from deploy.campaign.scene_file import dumps
from rt_core.world.scenario import Scenario, parse_scenario

SHAPES = ("box", "cylinder", "sphere")
NEAR = 20  #: objects within reach of the feet (crossings included)
CROSSINGS = 1  #: of the near objects: boxes in the path, stepped over
#: m, depth, width, height and lateral offset of a crossing box: the paper's Exp. 1 box at its
#: place on Exp. 1's walk (the right foot steps over it, the left one beside it), which the
#: realtime group walks over: the crowd's cost, not a new crossing, is what the scene measures (a
#: low box across both lanes, both feet over it, made the robot touch it in 3 of 3 realtime runs,
#: on main as well, on a loaded machine; two Exp. 1 boxes on a 16-step walk cleared by 1.3 mm in
#: lockstep)
CROSSING_SIZE = (0.08, 0.35, 0.161)
CROSSING_Y = -0.11
CROSSING_FIRST = (
    1.2  #: m along the path of the first crossing's centre (Exp. 1's box); 3 m between them
)
NEAR_LATERAL = (0.45, 0.8)  #: m, |offset| of a near object's centre from the path's centre line
#: m along the path a near object keeps from a crossing: the foot that passes beside the box
#: swings out by up to 0.14 m there
NEAR_CLEAR_OF_CROSSING = 0.5
NEAR_HEIGHT = 0.45  #: m, tallest near object
FAR_LATERAL = 1.5  #: m, least |offset| of a far object's centre from the path
FAR_MARGIN = 5.0  #: m, far objects also stand this far behind the start and beyond the end
FAR_DENSITY = 2.0  #: far objects per square metre (sets the width of the far band)


def _r(v: float) -> float:
    return float(round(v, 3))


def _size(rng: random.Random, shape: str, top: float) -> list[float]:
    if shape == "box":
        return [_r(rng.uniform(0.05, 0.3)), _r(rng.uniform(0.05, 0.3)), _r(rng.uniform(0.05, top))]
    if shape == "cylinder":
        return [_r(rng.uniform(0.02, 0.12)), _r(rng.uniform(0.05, top))]
    return [_r(rng.uniform(0.02, min(0.15, top / 2)))]


def crowd_scene(
    objects: int = 1000,
    seed: int = 0,
    *,
    near: int = NEAR,
    crossings: int = CROSSINGS,
    steps: int = 8,
    step_length: float = 0.3,
    step_time: float = 1.0,
) -> dict[str, Any]:
    """The scene in the scenario file's layout (see the module docstring)."""
    if objects < 0 or near < 0 or crossings < 0:
        raise ValueError("objects, near and crossings must be >= 0")
    near = min(near, objects)
    crossings = min(crossings, near)
    rng = random.Random(seed)
    length = steps * step_length
    out: list[dict[str, Any]] = []
    gap = 3.0
    for k in range(crossings):
        x = _r(CROSSING_FIRST + k * gap)
        half = CROSSING_SIZE[1] / 2
        out.append(
            {
                "id": f"cross{k:02d}",
                "shape": "box",
                "size": list(CROSSING_SIZE),
                "position": [x, CROSSING_Y, 0.0],
                "yaw": 0.0,
                # Exp. 1's hand-made SSV: one line of radius 0.10 m whose axis is 0.07 m up
                "ssv": {
                    "parts": [
                        {
                            "type": "line",
                            "points": [
                                [x, _r(CROSSING_Y - half), 0.07],
                                [x, _r(CROSSING_Y + half), 0.07],
                            ],
                            "radius": 0.10,
                        }
                    ]
                },
            }
        )
    crossing_x = [o["position"][0] for o in out]
    for k in range(near - crossings):
        shape = SHAPES[k % 3]
        side = 1.0 if k % 2 else -1.0
        x = rng.uniform(0.3, length)
        while any(abs(x - c) < NEAR_CLEAR_OF_CROSSING for c in crossing_x):
            x = rng.uniform(0.3, length)
        out.append(
            {
                "id": f"near{k:02d}",
                "shape": shape,
                "size": _size(rng, shape, NEAR_HEIGHT),
                "position": [_r(x), _r(side * rng.uniform(*NEAR_LATERAL)), 0.0],
                "yaw": _r(rng.uniform(-math.pi, math.pi)),
            }
        )
    n_far = objects - near
    span = length + 2 * FAR_MARGIN
    band = max(1.0, n_far / (2 * span * FAR_DENSITY))  # m of width on each side
    for k in range(n_far):
        shape = SHAPES[k % 3]
        side = 1.0 if k % 2 else -1.0
        out.append(
            {
                "id": f"far{k:04d}",
                "shape": shape,
                "size": _size(rng, shape, 0.6),
                "position": [
                    _r(rng.uniform(-FAR_MARGIN, length + FAR_MARGIN)),
                    _r(side * (FAR_LATERAL + rng.uniform(0.0, band))),
                    0.0,
                ],
                "yaw": _r(rng.uniform(-math.pi, math.pi)),
            }
        )
    for o in out:
        o["appear_at"] = 0.0
    return {
        "name": f"crowd{objects}",
        "description": (
            f"A straight walk of {steps} steps among {objects} static objects: {crossings} low "
            f"boxes to step over, {near - crossings} beside the feet lanes, {n_far} at least "
            f"{FAR_LATERAL:g} m beside the path (lola crowd, seed {seed})."
        ),
        "walk": {"steps": steps, "step_length": step_length, "step_time": step_time},
        "object": out,
    }


def crowd_scenario(objects: int = 1000, seed: int = 0, **kwargs: Any) -> Scenario:
    raw = crowd_scene(objects, seed, **kwargs)
    return parse_scenario(raw, f"{raw['name']}.toml")


def write_crowd(path: str | Path, objects: int = 1000, seed: int = 0, **kwargs: Any) -> Path:
    """Write the scene as a scenario file; returns its path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dumps(crowd_scene(objects, seed, **kwargs), comments=[f"lola crowd, seed {seed}"]))
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--objects", type=int, default=1000, help="objects in the world (default 1000)")
    p.add_argument("--near", type=int, default=NEAR, help=f"of them near the feet (default {NEAR})")
    p.add_argument(
        "--crossings",
        type=int,
        default=CROSSINGS,
        help=f"of the near ones: low boxes to step over (default {CROSSINGS})",
    )
    p.add_argument("--steps", type=int, default=8, help="steps of the walk (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draw (default 0)")
    p.add_argument(
        "--out", type=Path, default=None, help="scenario file to write (default crowdN.toml)"
    )


def run(args: argparse.Namespace) -> int:
    out = args.out or Path(f"crowd{args.objects}.toml")
    try:
        write_crowd(
            out,
            args.objects,
            args.seed,
            near=args.near,
            crossings=args.crossings,
            steps=args.steps,
        )
        crowd_scenario(
            args.objects, args.seed, near=args.near, crossings=args.crossings, steps=args.steps
        )
    except ValueError as exc:
        print(f"lola crowd: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0
