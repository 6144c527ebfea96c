"""Property: whatever the obstacles, no step the SSTA plans goes beyond the limits it documents, and
every foothold stays outside every obstacle's box inflated by the foothold margin.

Hundreds of seeded random placements (boxes, spheres, capsules, 1-3 at a time, on straight and
turning walks), pairs of slabs placed where the feet stop a few millimetres short of a deep one
(the case that once gave a crossing step 5 mm longer than the longest step), and re-planning from
where the feet stand after such a slab moved a few millimetres. Checked with geometry written out
here: steps in the stance foot's frame, sole rectangles against the boxes (separating axes), the
swings sampled from their polynomials.

On turning walks the steps' and swings' limits are checked, and every foothold against the
obstacles' SSVs themselves (balls and bars: the sole rectangle's plan-view distance to the core,
less the radius), each foothold where it stands: there the SSTA takes each candidate foothold in
its own frame (docs/rca.md, "SSTA", turning paths). A long swing's chord across the turn can
still come a few millimetres closer to the other foot than min_swing_gap (not checked).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from params import CONFIG

from planner.obstacle_boxes import ObstacleSet
from planner.service import StepPlanner
from planner.ssta import SSTA, SSTALimits
from rt_core.model.ssv_model import SSV
from rt_core.walking.step_sequence import Landing, WalkCommand, default_initial_feet
from rt_core.walking.swing import SwingTrajectory

LIM = SSTALimits.for_com_height(
    CONFIG.planner.pattern.z_c, foothold_margin=CONFIG.planner.foothold_margin
)
HEEL, TOE, HALF = -0.08, 0.205, 0.065  # the sole about its TCP
TOL = 1e-9
SWING_SAMPLES = 801


# -- geometry --------------------------------------------------------------------------------------
def box_ssv(cx: float, cy: float, depth: float, width: float, height: float) -> list[SSV]:
    """A box-like obstacle: two triangles of radius 5 mm over its top and two over its bottom."""
    r = 0.005
    x0, x1, y0, y1 = cx - depth / 2 + r, cx + depth / 2 - r, cy - width / 2 + r, cy + width / 2 - r
    out = []
    for z in (r, height - r):
        out.append(SSV("triangle", np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z]]), r))
        out.append(SSV("triangle", np.array([[x0, y0, z], [x1, y1, z], [x0, y1, z]]), r))
    return out


def world_box(ssvs: list[SSV]) -> tuple[float, ...]:
    """(x0, x1, y0, y1, z0, z1): the core points' extent +- the radius, standing on the floor."""
    pts = np.concatenate([s.points for s in ssvs])
    r = np.concatenate([np.full(len(s.points), s.radius) for s in ssvs])
    return (
        float((pts[:, 0] - r).min()),
        float((pts[:, 0] + r).max()),
        float((pts[:, 1] - r).min()),
        float((pts[:, 1] + r).max()),
        max(float((pts[:, 2] - r).min()), 0.0),
        float((pts[:, 2] + r).max()),
    )


def in_the_feets_way(box: tuple[float, ...]) -> bool:
    """Boxes no higher than the floor (1 mm) and boxes above the legs do not restrict the feet."""
    return box[5] > 1e-3 and box[4] <= LIM.leg_height


def sole(x: float, y: float, yaw: float) -> np.ndarray:
    """The sole's corners in order around it."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            (x + c * px - s * py, y + s * px + c * py)
            for px, py in ((HEEL, -HALF), (TOE, -HALF), (TOE, HALF), (HEEL, HALF))
        ]
    )


def separation(a: np.ndarray, box: tuple[float, ...]) -> float:
    """Largest gap between the convex polygon a and the rectangle box[:4] along the rectangle's
    axes and a's edge normals (> 0: apart by at least that)."""
    x0, x1, y0, y1 = box[:4]
    rect = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    for k in range(len(a)):
        e = a[(k + 1) % len(a)] - a[k]
        axes.append(np.array([e[1], -e[0]]) / np.hypot(*e))
    return max(
        max((rect @ n).min() - (a @ n).max(), (a @ n).min() - (rect @ n).max()) for n in axes
    )


# -- the walks -------------------------------------------------------------------------------------
def frame(cmd: WalkCommand, u: float) -> tuple[float, float, float]:
    """The walking frame after u commanded steps (step_sequence's rule:
    o_k = o_{k-1} + R(psi_{k-1} + theta/2) (L, 0))."""
    ox, oy, psi = 0.0, 0.0, 0.0
    for _ in range(int(u)):
        a = psi + cmd.turn / 2
        ox, oy, psi = (
            ox + cmd.step_length * math.cos(a),
            oy + cmd.step_length * math.sin(a),
            psi + cmd.turn,
        )
    f, a = u - int(u), psi + cmd.turn / 2
    return (
        ox + f * cmd.step_length * math.cos(a),
        oy + f * cmd.step_length * math.sin(a),
        psi + f * cmd.turn,
    )


def random_obstacle(rng: np.random.Generator, cmd: WalkCommand, k: int) -> tuple[str, list[SSV]]:
    ox, oy, psi = frame(cmd, rng.uniform(1.0, cmd.n_steps - 1.0))
    lateral = rng.uniform(-0.45, 0.45)
    x, y = ox - math.sin(psi) * lateral, oy + math.cos(psi) * lateral
    kind = k % 3 if rng.uniform() < 0.5 else int(rng.integers(0, 3))
    if kind == 0 and cmd.turn == 0.0:
        return f"box{k}", box_ssv(
            x, y, rng.uniform(0.02, 0.40), rng.uniform(0.05, 0.80), rng.uniform(0.02, 0.40)
        )
    if kind == 1:
        return f"ball{k}", [
            SSV("point", np.array([[x, y, rng.uniform(0.0, 0.30)]]), rng.uniform(0.02, 0.15))
        ]
    a, half = rng.uniform(0.0, math.pi), rng.uniform(0.05, 0.40)
    c, e = (
        np.array([x, y, rng.uniform(0.0, 0.20)]),
        half * np.array([math.cos(a), math.sin(a), 0.0]),
    )
    return f"bar{k}", [SSV("line", np.stack([c - e, c + e]), rng.uniform(0.02, 0.10))]


def clear_of_the_start(obs: dict[str, list[SSV]]) -> bool:
    """No obstacle within the margin (and 1 cm) of the soles the robot starts on: there the first
    footholds cannot keep the margin whatever the SSTA does."""
    feet = default_initial_feet()
    return all(
        separation(sole(f.x, f.y, f.yaw), world_box(v)) >= LIM.foothold_margin + 0.01
        for v in obs.values()
        for f in feet.values()
    )


def slab_pair(rng: np.random.Generator) -> dict[str, list[SSV]]:
    """A shallow slab, then a deep one across both lanes: the gap between them one sole and two
    margins give or take a centimetre (the feet stop right after the first one, a few mm short of
    the second's front limit, or the two are crossed as one), the second within 1 cm of the deepest
    the longest step crosses."""
    m = LIM.foothold_margin
    x1 = rng.uniform(0.6, 1.4)
    d1 = rng.uniform(0.03, 0.15)
    x0b = x1 + (TOE - HEEL + 2 * m) + rng.uniform(-0.003, 0.012)
    d2 = LIM.longest_step - (TOE - HEEL + 2 * m) - rng.uniform(0.0, 0.01)
    return {
        "near": box_ssv(x1 - d1 / 2, 0.0, d1, 0.6, rng.uniform(0.03, 0.10)),
        "deep": box_ssv(x0b + d2 / 2, rng.uniform(-0.05, 0.05), d2, 0.6, rng.uniform(0.03, 0.10)),
    }


COMMANDS = [
    WalkCommand(10, 0.30),
    WalkCommand(10, 0.25),
    WalkCommand(8, 0.35),
    WalkCommand(10, 0.25, turn=0.10),
    WalkCommand(10, 0.30, turn=-0.15),
]


# -- the checks ------------------------------------------------------------------------------------
def check_steps(landings: list[Landing], initial=None) -> None:
    """Every step forward of the stance foot (in its frame) by 0 .. longest step; heights <= highest
    step."""
    feet = dict(initial or default_initial_feet())
    for i, land in enumerate(landings):
        st, new = feet["l" if land.side == "r" else "r"], land.foothold
        ahead = math.cos(st.yaw) * (new.x - st.x) + math.sin(st.yaw) * (new.y - st.y)
        assert -TOL <= ahead <= LIM.longest_step + TOL, (
            f"landing {i}: step {ahead:.4f} m (longest {LIM.longest_step} m)"
        )
        assert land.step_height <= LIM.highest_step + TOL, (
            f"landing {i}: step height {land.step_height:.4f} m"
        )
        feet[land.side] = new


def check_footholds(landings: list[Landing], obs: dict[str, list[SSV]]) -> None:
    """Straight walks from the origin: the walking frame is the world's, and the SSTA's box of an
    obstacle its world box."""
    for i, land in enumerate(landings):
        f = land.foothold
        corners = sole(f.x, f.y, f.yaw)
        for oid, ssvs in obs.items():
            box = world_box(ssvs)
            if not in_the_feets_way(box):
                continue
            gap = separation(corners, box)
            assert gap >= LIM.foothold_margin - TOL, (
                f"landing {i} ({land.side}) is {gap:.4f} m from {oid}'s box"
            )


def ssv_gap(x: float, y: float, yaw: float, ssv: SSV) -> float:
    """Plan-view distance (m) from the sole at (x, y, yaw) to a point or line SSV: the core (a line
    sampled every 0.2 mm) against the sole rectangle in the sole's frame, less the radius."""
    p = ssv.points[:, :2]
    if len(p) == 2:
        n = int(np.linalg.norm(p[1] - p[0]) / 2e-4) + 2
        p = p[0] + np.linspace(0.0, 1.0, n)[:, None] * (p[1] - p[0])
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = p[:, 0] - x, p[:, 1] - y
    fx, fy = c * dx + s * dy, -s * dx + c * dy
    ox = np.maximum(np.maximum(HEEL - fx, fx - TOE), 0.0)
    oy = np.maximum(np.abs(fy) - HALF, 0.0)
    return float(np.min(np.hypot(ox, oy))) - ssv.radius


def check_footholds_turning(landings: list[Landing], obs: dict[str, list[SSV]]) -> None:
    """Turning walks (balls and bars): every foothold at least the foothold margin from every
    obstacle in the feet's way (``ssv_gap``; 0.01 mm for the sampling)."""
    for i, land in enumerate(landings):
        f = land.foothold
        for oid, ssvs in obs.items():
            if not in_the_feets_way(world_box(ssvs)):
                continue
            gap = min(ssv_gap(f.x, f.y, f.yaw, s) for s in ssvs)
            assert gap >= LIM.foothold_margin - 1e-5, (
                f"landing {i} ({land.side}) is {gap:.4f} m from {oid}"
            )


def check_swings(sp: StepPlanner, straight: bool) -> None:
    """Crossing swings: the sole no higher than the highest step, shifted sideways no further than
    the largest shift, and (straight walks) when passing inward no closer than min_swing_gap to the
    stance foot's sole, and clear of the box it crosses (``check_clearance``)."""
    seq, res = sp.sequence, sp.ssta_result()
    for i, cr in res.crossings.items():
        step, pts = seq[i], sp.swing_points(i)
        tr = SwingTrajectory.from_points(pts)
        ts = np.linspace(pts.t_liftoff, pts.t_touchdown, SWING_SAMPLES)
        x, y, z = (c.eval_many(ts)[:, 0] for c in tr.curves[:3])
        assert z.max() <= LIM.highest_step + TOL, f"step {i}: the sole rises to {z.max():.4f} m"
        # the shift: distance from the line through the footholds, along its normal
        (xs, ys), (xe, ye) = pts.start[:2], pts.end[:2]
        n = np.array([-(ye - ys), xe - xs]) / math.hypot(xe - xs, ye - ys)
        shift = (x - xs) * n[0] + (y - ys) * n[1]
        assert np.abs(shift).max() <= LIM.max_sideways + TOL, (
            f"step {i}: the sole shifts {np.abs(shift).max():.4f} m"
        )
        for e in sp.ssta_entries(i):
            assert (
                e["dz_m"] <= LIM.highest_step + TOL and abs(e["dy_m"]) <= LIM.max_sideways + TOL
            ), (i, e)
        st = step.stance_foot
        c, s = math.cos(st.yaw), math.sin(st.yaw)
        lateral = -s * (x - st.x) + c * (
            y - st.y
        )  # the swinging TCP beside the stance foot, in its frame
        sigma = 1.0 if cr.side == "l" else -1.0
        beside = (
            np.abs(c * (x - st.x) + s * (y - st.y)) < TOE - HEEL
        )  # the soles overlap lengthwise
        if (
            straight and cr.strategy == "sideways" and sigma * cr.dy < 0 and beside.any()
        ):  # inward, past the stance foot
            gap = (sigma * lateral[beside]).min() - 2 * HALF
            assert gap >= LIM.min_swing_gap - 1e-6, f"step {i}: the soles pass {gap:.4f} m apart"
        if straight:
            check_clearance(i, cr, x, y, z, tr.curves[5].eval_many(ts)[:, 0])


def check_clearance(
    i: int, cr, x: np.ndarray, y: np.ndarray, z: np.ndarray, yaw: np.ndarray
) -> None:
    """Straight walks: while the sole (its corners) is over the crossing's box's x range (swing
    margin included), having moved forward of where it lifted off and not yet back to where it
    lands, it is dz over the floor ('over') or beside the box by the swing margin ('sideways'), 1 mm
    given for the spline between the samples."""
    b, m = cr.box, LIM.swing_margin
    fx, fy = x - b.ox, y - b.oy  # the frame is the world's, moved (psi = 0 on these walks)
    cxs = np.stack(
        [fx + np.cos(yaw) * px - np.sin(yaw) * py for px in (HEEL, TOE) for py in (-HALF, HALF)]
    )
    cys = np.stack(
        [fy + np.sin(yaw) * px + np.cos(yaw) * py for px in (HEEL, TOE) for py in (-HALF, HALF)]
    )
    front, back = cxs.max(0), cxs.min(0)
    over = (
        (front > b.x0 - m)
        & (back < b.x1 + m)
        & (front > front[0] + 5e-4)
        & (back < back[-1] - 5e-4)
    )
    if not over.any():
        return
    if cr.strategy == "over":
        short = cr.dz - z[over].min()
    elif cr.dy > 0:
        short = b.y1 + m - cys.min(0)[over].min()
    else:
        short = cys.max(0)[over].max() - (b.y0 - m)
    assert short <= 1e-3, (
        f"step {i}: the {cr.strategy} swing falls {1e3 * short:.1f} mm short of the box's clearance"
    )


# -- the properties --------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_random_placements_keep_every_step_within_the_limits_and_every_foothold_outside(seed):
    rng = np.random.default_rng(1000 + seed)
    decisions: set[str] = set()
    crossed = 0
    for trial in range(80):
        cmd = COMMANDS[(trial + seed) % len(COMMANDS)]
        while True:
            obs = dict(random_obstacle(rng, cmd, k) for k in range(int(rng.integers(1, 4))))
            if clear_of_the_start(obs):
                break
        sp = StepPlanner(cmd)
        sp.set_obstacles(obs)
        landings = sp.ssta_result().landings
        straight = cmd.turn == 0.0
        check_steps(landings)
        if straight:
            check_footholds(landings, obs)
        else:
            check_footholds_turning(landings, obs)
        check_swings(sp, straight)
        res = sp.ssta_result()
        decisions |= {e["decision"] for es in res.entries.values() for e in es}
        crossed += len(res.crossings)
    assert crossed > 20 and decisions == {
        "beside",
        "both_feet",
        "too_large",
    }  # the placements do exercise the SSTA


@pytest.mark.parametrize("seed", range(3))
def test_a_deep_slab_right_after_another_is_crossed_within_the_longest_step(seed):
    rng = np.random.default_rng(2000 + seed)
    for trial in range(60):
        obs = slab_pair(rng)
        cmd = WalkCommand(10, (0.30, 0.25)[trial % 2])
        sp = StepPlanner(cmd)
        sp.set_obstacles(obs)
        landings = sp.ssta_result().landings
        check_steps(landings)
        check_footholds(landings, obs)
        check_swings(sp, straight=True)


@pytest.mark.parametrize("seed", range(3))
def test_replanning_from_the_stop_after_the_slab_moved_a_little_keeps_to_the_longest_step(seed):
    """The feet stand side by side before a slab that needs almost the longest step; it then moves
    away by up to 5 mm (SNAP_DISTANCE): the SSTA re-plans from where the feet stand."""
    rng = np.random.default_rng(3000 + seed)
    cmd = WalkCommand(8, 0.30)
    ssta = SSTA(cmd, default_initial_feet(), LIM)
    m = LIM.foothold_margin
    for trial in range(60):
        depth = LIM.longest_step - (TOE - HEEL + 2 * m) - rng.uniform(0.0, 0.006)
        x0 = rng.uniform(0.9, 1.6)
        obs = {"slab": box_ssv(x0 + depth / 2, 0.0, depth, 0.6, 0.06)}
        first = ssta.plan(ObstacleSet(obs))
        stop = min(
            first.crossings
        )  # the first crossing step: the landings before it put the feet at the stop
        dx = rng.uniform(0.0005, 0.0055)
        moved = {"slab": box_ssv(x0 + dx + depth / 2, 0.0, depth, 0.6, 0.06)}
        again = ssta.plan(ObstacleSet(moved), first.landings[:stop], first.progress[:stop])
        check_steps(again.landings)
        check_footholds(again.landings[stop:], moved)
