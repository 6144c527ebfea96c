"""The campaign's scene generator: one scene per seed, from the distribution of docs/campaign.md.

``generate(seed, kinds)`` draws, with ``random.Random(seed)`` and only its ``random()`` (so the
stream is the same on every Python), in this order: the kind (uniform over ``kinds``), the walk
(steps, step length, step time, turn), the number of objects, then per object its shape, size,
distance ahead along the path, lateral offset, yaw, appearance lead, speed and heading. Every
value is drawn whatever the kind, so one seed gives the same geometry in every kind and the kind
only decides which of the draws are used. A scene is a scenario in the file's layout
(``rt_core.world.scenario.parse_scenario`` reads it); ``scene_file`` writes it.

Placement: an object's centre lies ``ahead`` metres of path (progress u = ahead / L) from the
start and ``lateral`` metres to the left of it in the walking frame F(u)
(``planner.ssta.WalkPath``); its yaw is the frame's heading plus the drawn yaw. The time the
robot reaches it (``t_reach``) is the nominal touchdown of the first step whose sole's toe
reaches the object's near edge along the path (the late box of tests/scenarios/late_box.toml
appears 1.5 s before that time).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any

from deploy.campaign import KINDS
from planner.ssta import WalkPath
from rt_core.walking.step_sequence import (
    SOLE_TOE,
    default_initial_feet,
    plan_sequence,
    walk_command_from_spec,
)
from rt_core.world.scenario import Scenario, WalkSpec, parse_scenario

#: names the distribution; a scene file records it, so a file from another version is recognised
GENERATOR = "lola.campaign.scenes/1"
__all__ = ["GENERATOR", "KINDS", "Scene", "SceneError", "generate", "parse_kinds"]

# -- the distribution (docs/campaign.md); ranges are closed, lengths in m, times in s ------------
STEPS = (8, 14)  #: commanded steps, integer, uniform
STEP_LENGTH = (0.20, 0.35)
STEP_TIME = (0.8, 1.2)
STEP_WIDTH = 0.22
TURN_DEG = (3.0, 8.0)  #: |turn per step| of a turning walk, deg, either sign
OBJECTS = (1, 3)  #: objects per scene, integer, uniform
SHAPES = (("box", 0.4), ("prism", 0.2), ("cylinder", 0.2), ("sphere", 0.2))
HEIGHT = (0.02, 0.30)  #: box and prism height, standing cylinder height
DEPTH = (0.04, 0.40)  #: box and prism depth (local x)
WIDTH = (0.10, 1.20)  #: box width, prism base width (local y)
CYLINDER_RADIUS = (0.02, 0.20)
SPHERE_RADIUS = (0.01, 0.15)
AHEAD = (
    0.8,
    3.0,
)  #: centre's distance along the path; the upper end is capped at the walk's length
LATERAL = (-0.30, 0.30)  #: centre's offset to the left of the path (feet lanes reach +-0.175 m)
YAW_DEG = (-45.0, 45.0)  #: relative to the path's heading there
LATE_LEAD = (0.8, 2.5)  #: a late object appears this long before t_reach (not before t = 0)
LATE_SHARE = 0.5  #: of a late scene's objects (the first one always)
SPEED = (0.02, 0.15)  #: m/s, a moving object's horizontal speed, heading uniform over 360 deg
MOVING_SHARE = 0.5  #: of a moving scene's objects (the first one always)
START_GAP = 0.4  #: m, a moving object's bounding circle from the robot's start position at t = 0

#: rounding of the drawn values in the file: mm, 0.1 mrad, ms, mm/s
LENGTH_DIGITS, ANGLE_DIGITS, TIME_DIGITS, SPEED_DIGITS = 3, 4, 3, 3


class SceneError(ValueError):
    """A generator request that cannot be served (an unknown kind, a negative seed)."""


@dataclass(frozen=True)
class Scene:
    """A drawn scene: its seed, kind, the scenario in the file's layout and what was drawn per
    object (``objects``: id, shape, size, height_m, depth_m, width_m, ahead_m, lateral_m, yaw_deg,
    t_reach_s, appear_at, appear_lead_s (None unless late), speed_mps)."""

    seed: int
    kind: str
    raw: dict[str, Any]
    objects: tuple[dict[str, Any], ...]

    @property
    def name(self) -> str:
        return str(self.raw["name"])

    def scenario(self) -> Scenario:
        return parse_scenario(self.raw, f"{self.name}.toml")


def parse_kinds(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """``"static,late"`` (or a list) -> the kinds in canonical order (KINDS), each once."""
    items = text.split(",") if isinstance(text, str) else list(text)
    chosen = {k.strip() for k in items if k.strip()}
    unknown = sorted(chosen - set(KINDS))
    if unknown:
        raise SceneError(f"unknown kind {', '.join(unknown)} (known: {', '.join(KINDS)})")
    if not chosen:
        raise SceneError(f"no kind given (known: {', '.join(KINDS)})")
    return tuple(k for k in KINDS if k in chosen)


class _Draw:
    """The seed's stream: uniform reals and integers from ``random()`` alone."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    def real(self, lo: float, hi: float) -> float:
        return lo + (hi - lo) * self.rng.random()

    def integer(self, lo: int, hi: int) -> int:
        """Uniform over lo..hi inclusive."""
        return min(hi, lo + int((hi - lo + 1) * self.rng.random()))

    def chance(self, p: float) -> bool:
        return self.rng.random() < p

    def pick(self, weighted: tuple[tuple[str, float], ...]) -> str:
        x = self.rng.random() * sum(w for _, w in weighted)
        for name, w in weighted:
            if x < w:
                return name
            x -= w
        return weighted[-1][0]


def _r(v: float, digits: int, lo: float | None = None, hi: float | None = None) -> float:
    """``v`` rounded, kept within [lo, hi] (rounding must not leave the documented range)."""
    out = round(v, digits)
    if lo is not None:
        out = max(out, lo)
    if hi is not None:
        out = min(out, hi)
    return float(out)


def _size(d: _Draw, shape: str) -> tuple[list[float], float, float, float]:
    """(size entries, height, depth along local x, width along local y) of one drawn object."""
    L = LENGTH_DIGITS
    if shape in ("box", "prism"):
        depth = _r(d.real(*DEPTH), L, *DEPTH)
        width = _r(d.real(*WIDTH), L, *WIDTH)
        height = _r(d.real(*HEIGHT), L, *HEIGHT)
        return [depth, width, height], height, depth, width
    if shape == "cylinder":
        radius = _r(d.real(*CYLINDER_RADIUS), L, *CYLINDER_RADIUS)
        height = _r(d.real(*HEIGHT), L, *HEIGHT)
        return [radius, height], height, 2 * radius, 2 * radius
    radius = _r(d.real(*SPHERE_RADIUS), L, *SPHERE_RADIUS)
    return [radius], 2 * radius, 2 * radius, 2 * radius


def _half_along(shape: str, depth: float, width: float, yaw_rel: float) -> float:
    """Half the object's footprint extent along the path direction."""
    if shape in ("box", "prism"):
        return 0.5 * (abs(math.cos(yaw_rel)) * depth + abs(math.sin(yaw_rel)) * width)
    return 0.5 * depth


def _reach_time(seq, step_length: float, u_near: float) -> float:
    """Nominal touchdown of the first step whose toe reaches progress ``u_near`` (landing i of
    the sequence stands at progress i + 1, the closing step at the last), else the last one."""
    swings = [s for s in seq.steps if s.swing is not None]
    n_walk = len(swings) - 1
    for i, s in enumerate(swings):
        u = float(min(i + 1, n_walk))
        if u + SOLE_TOE / step_length >= u_near:
            return float(s.t_touchdown)
    return float(swings[-1].t_touchdown)


def generate(seed: int, kinds: tuple[str, ...] | str = KINDS) -> Scene:
    """Scene ``seed`` of the distribution restricted to ``kinds`` (see the module docstring)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneError(f"a scene seed is an integer >= 0, got {seed!r}")
    kinds = parse_kinds(kinds)
    d = _Draw(seed)
    kind = kinds[d.integer(0, len(kinds) - 1)]
    steps = d.integer(*STEPS)
    step_length = _r(d.real(*STEP_LENGTH), LENGTH_DIGITS, *STEP_LENGTH)
    step_time = _r(d.real(*STEP_TIME), TIME_DIGITS - 1, *STEP_TIME)  # to 10 ms
    turn = _r(d.real(*TURN_DEG), 2, *TURN_DEG) * (1.0 if d.chance(0.5) else -1.0)
    n_objects = d.integer(*OBJECTS)
    walk = {
        "steps": steps,
        "step_length": step_length,
        "step_time": step_time,
        "step_width": STEP_WIDTH,
        "turn_per_step_deg": turn if kind == "turning" else 0.0,
    }
    spec = WalkSpec(**walk)
    cmd = walk_command_from_spec(spec)
    feet = default_initial_feet(STEP_WIDTH)
    seq = plan_sequence(cmd, feet)
    path = WalkPath(cmd, feet)
    walk_length = steps * step_length
    objects, meta = [], []
    for j in range(n_objects):
        shape = d.pick(SHAPES)
        size, height, depth, width = _size(d, shape)
        ahead = _r(d.real(AHEAD[0], min(AHEAD[1], walk_length)), LENGTH_DIGITS)
        lateral = _r(d.real(*LATERAL), LENGTH_DIGITS, *LATERAL)
        yaw_rel_deg = d.real(*YAW_DEG)
        lead = _r(d.real(*LATE_LEAD), TIME_DIGITS, *LATE_LEAD)
        late = j == 0 or d.chance(LATE_SHARE)
        speed = _r(d.real(*SPEED), SPEED_DIGITS, *SPEED)
        heading = d.real(0.0, 2.0 * math.pi)
        moving = j == 0 or d.chance(MOVING_SHARE)

        yaw_rel = math.radians(yaw_rel_deg)
        ox, oy, psi = path.frame(ahead / step_length)
        px, py = ox - math.sin(psi) * lateral, oy + math.cos(psi) * lateral
        u_near = (ahead - _half_along(shape, depth, width, yaw_rel)) / step_length
        t_reach = _reach_time(seq, step_length, u_near)
        oid = f"{shape}{j + 1}"
        obj: dict[str, Any] = {
            "id": oid,
            "shape": shape,
            "size": size,
            "position": [_r(px, LENGTH_DIGITS), _r(py, LENGTH_DIGITS), 0.0],
            "yaw": _r(psi + yaw_rel, ANGLE_DIGITS),
        }
        appear_lead, v = None, 0.0
        if kind == "late" and late:
            obj["appear_at"] = _r(max(0.0, t_reach - lead), TIME_DIGITS)
            appear_lead = _r(t_reach - obj["appear_at"], TIME_DIGITS)
        if kind == "moving" and moving:
            # at t_reach the object is where it was drawn; it started there minus v t_reach,
            # or, if that is on the robot, from the other side (or, failing that, it stands)
            vx, vy = speed * math.cos(heading), speed * math.sin(heading)
            bound = math.hypot(depth, width) / 2.0
            for sign in (1.0, -1.0):
                sx, sy = px - sign * vx * t_reach, py - sign * vy * t_reach
                if math.hypot(sx, sy) - bound >= START_GAP:
                    obj["position"] = [_r(sx, LENGTH_DIGITS), _r(sy, LENGTH_DIGITS), 0.0]
                    obj["velocity"] = [
                        _r(sign * vx, SPEED_DIGITS + 1),
                        _r(sign * vy, SPEED_DIGITS + 1),
                        0.0,
                    ]
                    v = speed
                    break
        objects.append(obj)
        meta.append(
            {
                "id": oid,
                "shape": shape,
                "size": list(size),
                "height_m": height,
                "depth_m": depth,
                "width_m": width,
                "ahead_m": ahead,
                "lateral_m": lateral,
                "yaw_deg": round(yaw_rel_deg, 2),
                "t_reach_s": t_reach,
                "appear_at": float(obj.get("appear_at", 0.0)),
                "appear_lead_s": appear_lead,
                "speed_mps": v,
            }
        )
    raw = {
        "name": f"campaign-{seed}",
        "description": f"lola campaign scene {seed}, kind {kind} ({GENERATOR}): "
        f"{steps} steps of {step_length} m every {step_time} s, {n_objects} object(s)",
        "walk": walk,
        "object": objects,
    }
    return Scene(seed, kind, raw, tuple(meta))
