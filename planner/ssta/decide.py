"""The SSTA's decision per obstacle cluster, and each blocked foot's swing strategy.

beside: one lane is blocked, the other foot lands beside the box; both_feet: both are, the robot
stops before the box and crosses it foot after foot; too_large: it stops in front. A blocked foot
goes sideways (the shortest lateral shift dy, outward or inward, taking its sole's lane the swing
margin clear) if peak(dy) <= its room and (|dy| <= dz or peak(dz) > highest_step), else over at
dz = z1 + clearance if peak(dz) <= highest_step; peak is ``swing_peak`` (docs/rca.md, "SSTA").
"""

from __future__ import annotations

from dataclasses import dataclass, field

from planner.obstacle_boxes import Box
from planner.ssta.limits import EPS, SSTALimits, swing_peak
from planner.ssta.path import WalkPath
from rt_core.walking.step_plan import SIDE_NAMES
from rt_core.walking.step_sequence import OTHER, SIDE_SIGN, SIDES, SOLE_HALF_WIDTH


@dataclass
class Cluster:
    """One obstacle or several merged ones, with its box in the frame F(u*) and, per foot, whether
    its lane is blocked and its forbidden progress (u_f, u_b)."""

    members: list[int]
    u_star: float
    box: Box
    blocked: dict[str, bool]
    u_f: dict[str, float]
    u_b: dict[str, float]


@dataclass
class Decision:
    kind: str
    strategy: dict[str, str]
    dy: dict[str, float]
    dz: float
    reason: str
    limit: dict[str, float] = field(default_factory=dict)  # per crossing foot: Crossing.limit


def _fits_one_step(span: float, path: WalkPath, lim: SSTALimits, step_reach: float) -> bool:
    """A progress difference ``span`` can be made in one step (``WalkPath.step_reach``)."""
    if path.straight:
        return span * path.L <= lim.longest_step + EPS
    return span <= step_reach + EPS


def decide(
    cl: Cluster, path: WalkPath, limits: SSTALimits, step_reach: float, staggered: bool = False
) -> Decision:
    """The decision for a cluster and the strategy, shift and limit of each blocked foot;
    ``step_reach``: the longest step in progress units. ``staggered``: both feet blocked, the
    robot stops with each foot at its own zone's front (``Fitter._cross_both``), so the crossing
    step spans max u_b - max u_f instead of max u_b - min u_f."""
    lim, box = limits, cl.box
    blocked = [s for s in SIDES if cl.blocked[s]]
    dz = box.z1 + lim.clearance
    strategy = {s: "none" for s in SIDES}
    dy = {s: 0.0 for s in SIDES}
    limit: dict[str, float] = {}
    why = []
    infeasible = []
    for s in blocked:
        sigma = SIDE_SIGN[s]
        y = path.lane(s)
        lo, hi = y - SOLE_HALF_WIDTH, y + SOLE_HALF_WIDTH
        out = (box.y1 + lim.swing_margin - lo) if sigma > 0 else (box.y0 - lim.swing_margin - hi)
        inward = (box.y0 - lim.swing_margin - hi) if sigma > 0 else (box.y1 + lim.swing_margin - lo)
        if (
            sigma * out <= 0.0 or sigma * inward >= 0.0
        ):  # the lane already clears the box by the swing margin
            why.append(f"{SIDE_NAMES[s]}: passes beside within the foothold margin")
            continue
        other = path.lane(OTHER[s])
        room_in = (
            (lo - (other + SOLE_HALF_WIDTH)) if sigma > 0 else ((other - SOLE_HALF_WIDTH) - hi)
        )
        # feasible when the built swing (its plateau's allowance and overshoot included) keeps to
        # the limit
        options = []
        if swing_peak(out) <= lim.max_sideways + EPS:
            options.append((out, lim.max_sideways))
        room = min(lim.max_sideways, room_in - lim.min_swing_gap)
        if swing_peak(inward) <= room + EPS:
            options.append((inward, room))
        side = min(options, key=lambda o: abs(o[0])) if options else None
        over_ok = swing_peak(dz) <= lim.highest_step + EPS
        shortest = min(abs(out), abs(inward))
        if side is not None and (abs(side[0]) <= dz or not over_ok):
            strategy[s], dy[s], limit[s] = "sideways", side[0], side[1]
            why.append(f"{SIDE_NAMES[s]}: sideways {side[0]:+.3f} m (height {dz:.3f} m)")
        elif over_ok:
            strategy[s], limit[s] = "over", lim.highest_step
            why.append(f"{SIDE_NAMES[s]}: over at {dz:.3f} m (sideways {shortest:.3f} m)")
        else:
            infeasible.append(
                f"{SIDE_NAMES[s]} foot: over needs {dz:.3f} m > highest step "
                f"{lim.highest_step:.3f} m and sideways {shortest:.3f} m > "
                f"{lim.max_sideways:.3f} m (the swing's allowance and overshoot included: "
                f"{swing_peak(dz):.3f} and {swing_peak(shortest):.3f} m)"
            )

    def made(kind: str, reason: str) -> Decision:
        return Decision(kind, strategy, dy, dz, reason, limit)

    # a step's length from its progress (on a turning path as the outer foot's, ``step_reach``)
    metres = lim.longest_step / step_reach
    if infeasible:
        return made("too_large", "; ".join(infeasible))
    if len(blocked) == 2:
        span = max(cl.u_b.values()) - (max if staggered else min)(cl.u_f.values())
        if not _fits_one_step(span, path, lim, step_reach):
            return made(
                "too_large",
                f"too deep: crossing it needs a step of {span * metres:.3f} m > longest step "
                f"{lim.longest_step:.3f} m",
            )
        return made("both_feet", "; ".join(why))
    s = blocked[0]
    need = (cl.u_b[s] - cl.u_f[s]) * metres
    if need > 2.0 * lim.longest_step + EPS:
        return made(
            "too_large",
            f"too deep: the {SIDE_NAMES[s]} foot's crossing needs {need:.3f} m > two longest steps",
        )
    return made("beside", "; ".join(why))


def over_instead(dec: Decision, limits: SSTALimits) -> Decision | None:
    """``dec`` with every sideways foot stepping over instead, when stepping over keeps to the
    highest step (``Fitter._handle``: on a turning path a slanted obstacle's part beside the
    lane lies elsewhere along it, and a sideways swing that cannot clear it may still step over
    it); None when no foot goes sideways or over is out of reach."""
    sideways = [s for s in SIDES if dec.strategy[s] == "sideways"]
    if not sideways or swing_peak(dec.dz) > limits.highest_step + EPS:
        return None
    strategy = {s: ("over" if s in sideways else v) for s, v in dec.strategy.items()}
    limit = {**dec.limit, **{s: limits.highest_step for s in sideways}}
    reason = "; ".join(
        f"{SIDE_NAMES[s]}: over at {dec.dz:.3f} m (its sideways swing does not clear the box)"
        for s in sideways
    )
    return Decision(dec.kind, strategy, {s: 0.0 for s in SIDES}, dec.dz, reason, limit)
