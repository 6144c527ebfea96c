"""The planner's fast paths give the results of the straightforward algorithms they replaced.

Each reference below is the plain implementation the planner had before it was optimized
(a Python loop over the preview periods, the C4 spline assembled knot by knot, the ZMP
reference and the three-mass share step by step with boolean masks, the sole gap on all eight
edge normals with numpy, the SSTA's obstacle table rebuilt on every query). They are kept here,
written out, so that the optimized code is compared with something other than itself: unit by
unit on random input, and end to end, where whole walks are planned once with the planner as it
is and once with the references patched in, and every plan message must agree to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from params import CONFIG, pattern

import rt_core.walking.pattern as pattern_mod
import rt_core.walking.step_sequence as seq_mod
from planner.obstacle_boxes import ObstacleSet
from planner.service import StepPlanner
from planner.ssta import EPS, SSTA
from planner.ssta.fitter import Fitter
from planner.ssta.path import rot
from rt_core.config import PatternParams
from rt_core.model.ssv_model import SSV
from rt_core.walking.com_preview import (
    CoMTrajectory,
    preview_gains,
    run_preview,
    run_preview_axes,
    three_mass_offset,
)
from rt_core.walking.pattern import CoMState, preview_height
from rt_core.walking.quintic import HERMITE_BASIS, PiecewiseQuintic, hermite_coefficients
from rt_core.walking.step_plan import StepPlan
from rt_core.walking.step_sequence import (
    SIDES,
    SOLE_HALF_WIDTH,
    SOLE_HEEL,
    SOLE_TOE,
    Foothold,
    StepSequence,
    WalkCommand,
    smoothstep5,
    walk_command_from_spec,
)
from rt_core.world.scenario import load_scenario

TOL = 1e-9
GAINS = preview_gains(
    preview_height(CONFIG.planner.pattern),
    CONFIG.planner.pattern.dt,
    CONFIG.planner.pattern.preview_horizon,
    CONFIG.planner.pattern.zmp_weight,
    CONFIG.planner.pattern.jerk_weight,
    CONFIG.planner.pattern.g,
)
EXP1 = {"box": [SSV("line", np.array([[1.20, -0.285, 0.07], [1.20, 0.065, 0.07]]), 0.10)]}
EXP2 = {
    "triangle": [
        SSV(
            "triangle",
            np.array([[1.20, -0.065, 0.0], [1.20, 0.065, 0.0], [1.20, 0.0, 0.30]]),
            0.045,
        )
    ]
}


# -- the references --------------------------------------------------------------------------------
def ref_run_preview(gains, state0, ref, n):
    """u_k = ff_k - K X_k, X_{k+1} = A X_k + B u_k, one period at a time."""
    ff = np.correlate(np.asarray(ref, dtype=float)[1:], gains.f, mode="valid").tolist()
    k0, k1, k2 = (float(v) for v in gains.K)
    dt = gains.dt
    d2, d3 = dt * dt / 2.0, dt**3 / 6.0
    x, v, a = (float(s) for s in state0)
    rows, jerks = [(x, v, a)], []
    for k in range(n):
        u = ff[k] - (k0 * x + k1 * v + k2 * a)
        x, v, a = x + dt * v + d2 * a + d3 * u, v + dt * a + d2 * u, a + dt * u
        rows.append((x, v, a))
        jerks.append(u)
    return np.array(rows), np.array(jerks)


def ref_run_preview_axes(gains, states0, ref, n):
    out = [ref_run_preview(gains, s, ref[:, a], n) for a, s in enumerate(states0)]
    return np.stack([X for X, _ in out], axis=2), np.stack([j for _, j in out], axis=1)


def _ref_jerk_snap_rows(h):
    scale = np.array([1.0, h, h * h, 1.0, h, h * h])
    m = HERMITE_BASIS * scale
    c3, c4, c5 = m[3], m[4], m[5]
    return (
        6.0 * c3 / h**3,
        (6.0 * c3 + 24.0 * c4 + 60.0 * c5) / h**3,
        24.0 * c4 / h**4,
        (24.0 * c4 + 120.0 * c5) / h**4,
    )


def ref_through(times, values, start_rate=(0.0, 0.0), end_rate=(0.0, 0.0)):
    """The C4 spline: jerk and snap equal at every interior knot, the system built knot by knot."""
    t, y = [float(v) for v in times], [float(v) for v in values]
    n = len(t) - 1
    h = [b - a for a, b in zip(t, t[1:])]
    v = [float(start_rate[0])] + [0.0] * (n - 1) + [float(end_rate[0])]
    a = [float(start_rate[1])] + [0.0] * (n - 1) + [float(end_rate[1])]
    if n > 1:
        m = 2 * (n - 1)
        mat, rhs = np.zeros((m, m)), np.zeros(m)
        rows = [_ref_jerk_snap_rows(hi) for hi in h]
        for k in range(1, n):
            for eq, (lrow, rrow) in enumerate(
                ((rows[k - 1][1], rows[k][0]), (rows[k - 1][3], rows[k][2]))
            ):
                r = 2 * (k - 1) + eq
                for knot, (cy, cv, ca) in {
                    k - 1: lrow[0:3],
                    k: lrow[3:6] - rrow[0:3],
                    k + 1: -rrow[3:6],
                }.items():
                    rhs[r] -= cy * y[knot]
                    if 0 < knot < n:
                        mat[r, 2 * (knot - 1)] += cv
                        mat[r, 2 * (knot - 1) + 1] += ca
                    else:
                        rhs[r] -= cv * v[knot] + ca * a[knot]
        sol = np.linalg.solve(mat, rhs)
        for k in range(1, n):
            v[k], a[k] = float(sol[2 * (k - 1)]), float(sol[2 * (k - 1) + 1])
    coef = [
        hermite_coefficients(h[i], y[i], v[i], a[i], y[i + 1], v[i + 1], a[i + 1]).tolist()
        for i in range(n)
    ]
    pq = PiecewiseQuintic(tuple(t), tuple(tuple(c) for c in coef))
    object.__setattr__(pq, "_start", (y[0], float(start_rate[0]), float(start_rate[1])))
    object.__setattr__(pq, "_end", (y[-1], float(end_rate[0]), float(end_rate[1])))
    return pq


def ref_zmp_reference(seq: StepSequence, times) -> np.ndarray:
    ts = np.asarray(times, dtype=float)
    out = np.empty((ts.size, 2))
    idx = np.clip(
        np.searchsorted([s.t_start for s in seq.steps], ts, side="right") - 1, 0, len(seq.steps) - 1
    )
    for i in range(int(idx.min()), int(idx.max()) + 1):
        sel = idx == i
        if not sel.any():
            continue
        s = seq.steps[i]
        u = smoothstep5((ts[sel] - s.t_start) / (s.t_zmp_blend_end - s.t_start))
        p0, p1 = np.asarray(s.zmp_from), np.asarray(s.zmp_to)
        out[sel] = p0 + np.multiply.outer(u, p1 - p0)
    out[ts < seq.steps[0].t_start] = seq.steps[0].zmp_from
    return out


def ref_three_mass_offset(m_total, m_foot, com_xy, z_c, feet_pos, feet_acc, g=9.81):
    m_b = m_total - 2.0 * m_foot
    fp, fa = np.asarray(feet_pos), np.asarray(feet_acc)
    body_xy = (m_total * np.asarray(com_xy) - m_foot * fp[:, :, :2].sum(axis=1)) / m_b
    body_z = (m_total * z_c - m_foot * fp[:, :, 2].sum(axis=1)) / m_b
    terms = (fp[:, :, :2] - body_xy[:, None, :]) * fa[:, :, 2:3] - (fp[:, :, 2] - body_z[:, None])[
        :, :, None
    ] * fa[:, :, :2]
    return m_foot / (m_total * g) * terms.sum(axis=1)


def ref_pattern_three_mass(self, ts, ref, index, traj):
    """WalkingPattern._three_mass_offset as it was: each sample's step by mask, (K, 2, 3) arrays."""
    p = self.params
    K = ts.size
    pos, acc = np.zeros((K, 2, 3)), np.zeros((K, 2, 3))
    steps = self.sequence.steps
    idx = np.clip(
        np.searchsorted([s.t_start for s in steps], ts, side="right") - 1, index, len(steps) - 1
    )
    for j in range(int(idx.min()), int(idx.max()) + 1):
        sel = idx == j
        if not sel.any():
            continue
        s = steps[j]
        for k, side in enumerate(("r", "l")):
            if side == s.swing:
                tr = (
                    traj
                    if j == index
                    else pattern_mod.SwingTrajectory.from_points(self.default_swing(int(j)))
                )
                full = np.stack([c.eval_many(ts[sel]) for c in tr.curves[:3]], axis=1)
                pos[sel, k], acc[sel, k] = full[:, :, 0], full[:, :, 2]
            else:
                f = s.feet_start[side] if s.swing is not None else s.feet_end[side]
                pos[sel, k] = (f.x, f.y, 0.0)
    pos[:, :, 2] += p.ankle_height
    return ref_three_mass_offset(p.total_mass, p.foot_mass, ref, p.z_c, pos, acc, p.g)


def ref_rect_gap(a, b) -> float:
    """Separating axes: all eight edge normals of the two polygons."""
    best = -math.inf
    for poly in (a, b):
        for k in range(len(poly)):
            e = poly[(k + 1) % len(poly)] - poly[k]
            n = np.array([e[1], -e[0]]) / math.hypot(e[0], e[1])
            pa, pb = a @ n, b @ n
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


def ref_feet_gap(r: Foothold, l: Foothold) -> float:
    outline = ((SOLE_HEEL, SOLE_TOE), (-SOLE_HALF_WIDTH, SOLE_HALF_WIDTH))
    return ref_rect_gap(r.corners(*outline), l.corners(*outline))


def ref_clusters(self):
    """Fitter._clusters as it was: every obstacle's box and limits rebuilt, every cluster built,
    per call."""
    obs, path, lim = self.obstacles, self.path, self.lim
    n = len(obs)
    if n == 0:
        return []
    u_rear = min(self.u.values())
    u_hi = max(self.goal_u, u_rear) + 4.0
    c = obs.centres()
    if path.straight:
        ox0, oy0, psi0 = path.frame(0.0)
        ex, ey = rot(psi0, path.L, path.s)
        u_star = ((c[:, 0] - ox0) * ex + (c[:, 1] - oy0) * ey) / (ex * ex + ey * ey)
    else:
        grid = np.arange(max(u_rear - 2.0, 0.0), u_hi + 0.125, 0.125)
        fr = np.array([path.frame(float(g))[:2] for g in grid])
        u_star = grid[
            np.argmin(
                (c[:, None, 0] - fr[None, :, 0]) ** 2 + (c[:, None, 1] - fr[None, :, 1]) ** 2,
                axis=1,
            )
        ]
    u_star = np.clip(u_star, u_rear - 2.0, u_hi)
    if path.straight:
        b = obs.boxes(ox0 + u_star * ex, oy0 + u_star * ey, np.full(n, psi0))
    else:
        frames = np.array([path.frame(float(u)) for u in u_star])
        b = obs.boxes(frames[:, 0], frames[:, 1], frames[:, 2])
    m = lim.foothold_margin
    keep = (b[:, 5] > 1e-3) & (b[:, 4] <= lim.leg_height)
    blocked = {
        s: keep
        & (path.lane(s) + SOLE_HALF_WIDTH > b[:, 2] - m)
        & (path.lane(s) - SOLE_HALF_WIDTH < b[:, 3] + m)
        for s in SIDES
    }
    u_f = u_star + (b[:, 0] - m - SOLE_TOE) / path.L
    u_b = u_star + (b[:, 1] + m - SOLE_HEEL) / path.L
    idx = np.flatnonzero(
        (blocked["r"] | blocked["l"]) & (u_f < self.goal_u + EPS) & (u_b > u_rear + EPS)
    )
    groups: list[list[int]] = []
    end = -math.inf
    for k in idx[np.argsort(u_f[idx], kind="stable")]:
        if groups and u_f[k] < end + EPS:
            groups[-1].append(int(k))
            end = max(end, u_b[k])
        else:
            groups.append([int(k)])
            end = u_b[k]
    return [self._build_cluster(g, float(np.mean(u_star[g]))) for g in groups]


# -- unit by unit ----------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 63, 64, 65, 129, 500, 901])
def test_block_preview_equals_the_period_by_period_recursion(n):
    rng = np.random.default_rng(n)
    N = GAINS.horizon_samples
    ref = np.cumsum(rng.normal(0.0, 0.01, (n + N, 2)), axis=0) + (1.0, -0.1)
    states = [tuple(rng.normal(0.0, 0.3, 3)), tuple(rng.normal(0.0, 0.3, 3))]
    X, jerk = run_preview_axes(GAINS, states, ref, n)
    for a in range(2):
        Xr, jr = ref_run_preview(GAINS, states[a], ref[:, a], n)
        assert np.max(np.abs(X[:, :, a] - Xr)) <= TOL
        assert np.max(np.abs(jerk[:, a] - jr)) <= TOL * max(1.0, np.max(np.abs(jr)))
        X1, j1 = run_preview(GAINS, states[a], ref[:, a], n)
        assert np.max(np.abs(X1 - Xr)) <= TOL and np.max(np.abs(j1 - jr)) <= TOL * max(
            1.0, np.max(np.abs(jr))
        )


def test_the_c4_spline_equals_the_knot_by_knot_assembly():
    rng = np.random.default_rng(7)
    for trial in range(60):
        k = int(rng.integers(2, 16))
        t = np.cumsum(rng.uniform(0.02, 0.3, k)) + rng.uniform(-2.0, 5.0)
        y = rng.normal(0.0, 0.5, k)
        ends = (
            (tuple(rng.normal(0.0, 1.0, 2)), tuple(rng.normal(0.0, 1.0, 2)))
            if trial % 2
            else ((0.0, 0.0), (0.0, 0.0))
        )
        got, want = PiecewiseQuintic.through(t, y, *ends), ref_through(t, y, *ends)
        assert got.t == want.t
        scale = max(1.0, float(np.max(np.abs(want.coef))))
        assert np.max(np.abs(np.array(got.coef) - np.array(want.coef))) <= TOL * scale
        assert got.end_state == want.end_state and got.eval(float(t[0]) - 1.0) == want.eval(
            float(t[0]) - 1.0
        )
        ts = np.linspace(t[0] - 0.1, t[-1] + 0.1, 97)
        assert (
            np.max(np.abs(got.eval_many(ts) - want.eval_many(ts)))
            <= TOL * scale / min(np.diff(t)) ** 2
        )
        v, acc = got.value_acc(ts)
        full = got.eval_many(ts)
        assert np.array_equal(v, full[:, 0]) and np.array_equal(acc, full[:, 2])


def test_zmp_reference_equals_the_per_step_masks_for_any_times():
    sp = StepPlanner(walk_command_from_spec(load_scenario("exp1").walk))
    sp.set_obstacles(EXP1)
    seq = sp.sequence
    rng = np.random.default_rng(1)
    for ts in (
        seq[0].t_start + 0.002 * np.arange(1700),
        rng.uniform(-1.0, seq.t_end + 2.0, 500),
        np.array([seq[3].t_start]),
    ):
        assert np.max(np.abs(seq.zmp_reference(ts) - ref_zmp_reference(seq, ts))) <= 1e-12


def test_three_mass_rows_equal_the_stacked_formula():
    rng = np.random.default_rng(2)
    K = 300
    com, pos, acc = (
        rng.normal(0, 1, (K, 2)),
        rng.normal(0, 0.3, (K, 2, 3)),
        rng.normal(0, 5, (K, 2, 3)),
    )
    assert (
        np.max(
            np.abs(
                three_mass_offset(60.6, 4.0, com, 0.97, pos, acc)
                - ref_three_mass_offset(60.6, 4.0, com, 0.97, pos, acc)
            )
        )
        <= 1e-15
    )


def test_sole_gap_on_four_axes_equals_all_eight_edge_normals():
    rng = np.random.default_rng(3)
    for _ in range(400):
        r = Foothold(rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.1), rng.uniform(-1.0, 1.0))
        l = Foothold(rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.4), rng.uniform(-1.0, 1.0))
        assert seq_mod._feet_gap(r, l) == pytest.approx(ref_feet_gap(r, l), abs=1e-12)


def test_obstacle_arrays_are_built_as_before():
    rng = np.random.default_rng(4)
    obs = {
        f"o{k}": [
            SSV("line", rng.uniform(-1, 1, (2, 3)), 0.05),
            SSV("point", rng.uniform(-1, 1, (1, 3)), 0.1 + k),
        ]
        for k in range(9)
    }
    s = ObstacleSet(obs)
    pts = np.concatenate([v.points for oid in s.ids for v in obs[oid]])
    rad = np.concatenate([np.full(len(v.points), v.radius) for oid in s.ids for v in obs[oid]])
    owner = np.concatenate(
        [np.full(len(v.points), k) for k, oid in enumerate(s.ids) for v in obs[oid]]
    )
    assert (
        np.array_equal(s._pts, pts)
        and np.array_equal(s._r, rad)
        and np.array_equal(s._owner, owner)
    )


def test_the_fitters_obstacle_table_and_clusters_follow_the_walks_rear():
    """The table kept between queries is the one for the current u_star, and the clusters (on a
    turning path, where u_star moves with the rear) are those of the straightforward rebuild."""
    cmd = TURN
    ssta = SSTA(cmd, seq_mod.default_initial_feet())
    rng = np.random.default_rng(6)
    obs = dict(_bar_across(cmd))
    for k in range(12):
        f = ssta.path.frame(float(rng.uniform(0.5, 9.5)))
        obs[f"p{k}"] = [
            SSV(
                "point",
                np.array([[f[0] + rng.uniform(-0.1, 0.1), f[1] + rng.uniform(-0.2, 0.2), 0.03]]),
                0.03,
            )
        ]
    fit = Fitter(ssta, ObstacleSet(obs), [], [])
    fresh = Fitter(ssta, ObstacleSet(obs), [], [])

    def key(cs):
        return [(c.members, c.u_star, c.box, c.blocked, c.u_f, c.u_b) for c in cs]

    for u in (0.0, 1.3, 2.6, 2.6, 5.05, 7.9, 3.0):
        fit.u = {"r": u, "l": u + 0.5}
        u_star = np.clip(rng.uniform(-1.0, 12.0, len(obs)), u - 2.0, 14.0)
        got = fit._obstacle_table(u_star)
        fresh._table = None
        want = fresh._obstacle_table(u_star)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))
        assert key(fit._clusters()) == key(ref_clusters(fit))


def test_a_lazily_built_com_evaluates_like_an_eager_one_and_a_decoded_plan_is_eager():
    rng = np.random.default_rng(5)
    x, y = rng.normal(0, 1, (101, 3)), rng.normal(0, 1, (101, 3))
    lazy, eager = (
        CoMTrajectory(1.0, 0.002, x, y, 0.97, lazy=True),
        CoMTrajectory(1.0, 0.002, x, y, 0.97),
    )
    assert lazy._cx is None and eager._cx is not None
    for t in rng.uniform(0.99, 1.21, 200):
        assert lazy.eval(float(t)) == eager.eval(float(t))
    plan = StepPlanner(WalkCommand(3, 0.3)).plan(0).plan
    assert plan.com._cx is None  # the planner does not build what it does not evaluate
    decoded = StepPlan.from_msg(plan.to_msg())
    assert decoded.com._cx is not None  # built in the decoding thread, not in the controller's loop


# -- end to end ------------------------------------------------------------------------------------
def _walk(
    cmd: WalkCommand, base: dict, drift: float, params: PatternParams | None = None
) -> list[dict]:
    sp = StepPlanner(cmd, params=params)
    out, state, i = [], None, 0
    while i < sp.n_plans:
        d = np.array([drift * (i if drift > 0 else (-1) ** i), 0.0, 0.0])
        sp.set_obstacles(
            {k: [SSV(s.kind, s.points + d, s.radius) for s in v] for k, v in base.items()}
        )
        res = sp.plan(i, state)
        state = CoMState.of_plan_end(res.plan)
        out.append(res.plan.to_msg())
        i += 1
    return out


def _max_diff(a, b, path="plan") -> float:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        return max([_max_diff(a[k], b[k], f"{path}.{k}") for k in a] or [0.0])
    if isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        return max([_max_diff(x, y, f"{path}[]") for x, y in zip(a, b)] or [0.0])
    if isinstance(a, float):
        return abs(a - b)
    assert a == b, (path, a, b)
    return 0.0


def _bar_across(cmd: WalkCommand) -> dict:
    f = SSTA(cmd, seq_mod.default_initial_feet()).path.frame(4.0)
    c, s = math.cos(f[2]), math.sin(f[2])
    cx, cy = f[0] + 0.05 * c, f[1] + 0.05 * s
    return {
        "bar": [
            SSV(
                "line",
                np.array(
                    [[cx - 0.25 * s, cy + 0.25 * c, 0.04], [cx + 0.25 * s, cy - 0.25 * c, 0.04]]
                ),
                0.04,
            )
        ]
    }


def _many() -> dict:
    from deploy.bench.planner import obstacles_in_view

    return obstacles_in_view(100)


TURN = WalkCommand(10, 0.25, turn=0.12)
CASES = {
    "exp1 drifting, three-mass": (
        lambda: walk_command_from_spec(load_scenario("exp1").walk),
        lambda: EXP1,
        0.002,
        None,
    ),
    "exp1 jumping, cart-table": (
        lambda: walk_command_from_spec(load_scenario("exp1").walk),
        lambda: EXP1,
        -0.015,
        pattern(foot_mass=0.0),
    ),
    "exp2 standing still": (
        lambda: walk_command_from_spec(load_scenario("exp2").walk),
        lambda: EXP2,
        0.0,
        None,
    ),
    "100 obstacles drifting": (
        lambda: WalkCommand(12, 0.30, step_time=1.0, ds_fraction=0.2, step_height=0.05),
        _many,
        0.002,
        None,
    ),
    "turning walk over a bar": (lambda: TURN, lambda: _bar_across(TURN), 0.0, None),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_whole_walks_plan_as_with_the_straightforward_algorithms(case, monkeypatch):
    make_cmd, make_obs, drift, params = CASES[case]
    fast = _walk(make_cmd(), make_obs(), drift, params)

    calls = {"preview": 0, "three_mass": 0, "through": 0, "zmp": 0, "gap": 0, "clusters": 0}

    def counted(name, fn):
        def wrapper(*a, **k):
            calls[name] += 1
            return fn(*a, **k)

        return wrapper

    monkeypatch.setattr(pattern_mod, "run_preview_axes", counted("preview", ref_run_preview_axes))
    monkeypatch.setattr(
        pattern_mod.WalkingPattern,
        "_three_mass_offset",
        counted("three_mass", ref_pattern_three_mass),
    )
    monkeypatch.setattr(PiecewiseQuintic, "through", staticmethod(counted("through", ref_through)))
    monkeypatch.setattr(StepSequence, "zmp_reference", counted("zmp", ref_zmp_reference))
    monkeypatch.setattr(seq_mod, "_feet_gap", counted("gap", ref_feet_gap))
    monkeypatch.setattr(Fitter, "_clusters", counted("clusters", ref_clusters))
    slow = _walk(make_cmd(), make_obs(), drift, params)

    assert (
        calls["preview"] == len(slow) and calls["zmp"] == len(slow) and calls["through"] > len(slow)
    )
    assert calls["gap"] > 0 and calls["clusters"] > 0
    assert calls["three_mass"] == (
        len(slow) if (params or CONFIG.planner.pattern).foot_mass > 0 else 0
    )
    assert len(fast) == len(slow)
    worst = max(_max_diff(a, b) for a, b in zip(fast, slow))
    assert worst <= TOL, f"{case}: the optimized plans differ by {worst:.3g}"
    assert any(p["ssta"] for p in fast)  # the walks do cross something
