"""ZMP preview control: the Riccati solution, steady-state tracking, agreement with a brute-force
finite-horizon optimum, and the exact piecewise-cubic CoM between knots."""

from __future__ import annotations

import numpy as np
import pytest

from rt_core.walking.com_preview import (
    CoMTrajectory,
    cart_table_matrices,
    preview_gains,
    run_preview,
    settle_correction,
    solve_dare,
    three_mass_offset,
)

G = 9.81


def riccati_by_iteration(A, B, Q, R, iters=20000):
    """Independent reference: the plain Riccati recursion run to convergence."""
    P = Q.copy()
    for _ in range(iters):
        S = R + B.T @ P @ B
        P_next = A.T @ P @ A + Q - A.T @ P @ B @ np.linalg.solve(S, B.T @ P @ A)
        if np.max(np.abs(P_next - P)) < 1e-13 * np.max(np.abs(P)):
            return P_next
        P = P_next
    return P


def test_dare_solution_matches_the_plain_riccati_recursion():
    A, B, C = cart_table_matrices(0.002, 1.0, G)
    Q, R = C.T @ C, np.array([[1e-6]])
    P = solve_dare(A, B, Q, R)
    P_ref = riccati_by_iteration(A, B, Q, R)
    assert np.allclose(P, P_ref, rtol=1e-7, atol=0)


def test_closed_loop_is_stable_with_the_mirrored_lipm_pole():
    g = preview_gains(1.0, 0.002)
    eig = np.abs(np.linalg.eigvals(g.closed_loop()))
    assert eig.max() < 1.0
    # the slowest pole mirrors the cart-table's unstable one: exp(-sqrt(g/z_c) dt)
    assert eig.max() == pytest.approx(np.exp(-np.sqrt(G / 1.0) * 0.002), rel=2e-4)


@pytest.mark.parametrize("z_c", [0.8, 1.0])
def test_steady_state_tracking_of_a_constant_reference(z_c):
    g = preview_gains(z_c, 0.002)
    n = 3000  # 6 s
    ref = np.full(n + g.horizon_samples, 0.12)
    X, _ = run_preview(g, (-0.03, 0.0, 0.0), ref, n)
    x, v, a = X[-1]
    assert x == pytest.approx(0.12, abs=1e-6)
    assert abs(v) < 1e-5 and abs(a) < 1e-4
    zmp = X[:, 0] - z_c / G * X[:, 2]
    assert zmp[-1] == pytest.approx(0.12, abs=1e-6)


def test_preview_agrees_with_a_brute_force_finite_horizon_optimum():
    """Minimize sum Q (C x_k - r_k)^2 + R u_k^2 directly
    (least squares over all jerks of a long horizon)."""
    dt, z_c, q, r = 0.01, 1.0, 1.0, 1e-6
    g = preview_gains(z_c, dt, horizon=2.0, q=q, r=r)
    A, B, C = cart_table_matrices(dt, z_c, G)
    M = 900  # 9 s: far beyond the 3 s compared, so the finite horizon's end does not matter
    t = dt * np.arange(M + 1)
    ref_full = np.where(t < 1.0, 0.0, np.where(t < 2.0, 0.1, -0.05))
    x0 = np.array([0.02, 0.0, 0.0])
    # output p_k = C A^k x0 + sum_{i<k} C A^{k-1-i} B u_i, k = 1..M
    imp = np.array([(C @ np.linalg.matrix_power(A, m) @ B).item() for m in range(M)])
    free = np.array([(C @ np.linalg.matrix_power(A, k) @ x0).item() for k in range(1, M + 1)])
    H = np.zeros((M, M))
    for k in range(M):
        H[k, : k + 1] = imp[k::-1]
    lhs = np.vstack([np.sqrt(q) * H, np.sqrt(r) * np.eye(M)])
    rhs = np.concatenate([np.sqrt(q) * (ref_full[1:] - free), np.zeros(M)])
    u_opt = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    x = x0.copy()
    xs_opt = [x.copy()]
    for u in u_opt[:300]:
        x = A @ x + B.ravel() * u
        xs_opt.append(x.copy())
    n = 300
    ref = np.concatenate([ref_full, np.full(n + g.horizon_samples, ref_full[-1])])[
        : n + g.horizon_samples
    ]
    X, jerk = run_preview(g, tuple(x0), ref, n)
    assert np.max(np.abs(X[:, 0] - np.array(xs_opt)[:, 0])) < 1e-5
    assert np.max(np.abs(jerk - u_opt[:n])) < 1e-2 * np.max(np.abs(u_opt[:n]))


def test_trajectory_between_knots_is_the_cubic_of_the_held_jerk():
    g = preview_gains(1.0, 0.002)
    n = 200
    ref = np.linspace(0.0, 0.1, n + g.horizon_samples)
    X, jerk = run_preview(g, (0.0, 0.0, 0.0), ref, n)
    traj = CoMTrajectory(3.0, 0.002, X, X * 0.5, 1.0)
    for k in (0, 17, 199):
        for tau in (0.0, 0.0007, 0.0019):
            x, v, a = X[k]
            u = jerk[k]
            expect = (
                x + v * tau + a * tau**2 / 2 + u * tau**3 / 6,
                v + a * tau + u * tau**2 / 2,
                a + u * tau,
            )
            got_x, got_y = traj.eval(3.0 + k * 0.002 + tau)
            # 1e-12 m on the position; rates suffer the rounding of 1/dt and 1/dt^2 in the
            # evaluation
            assert got_x == pytest.approx(expect, rel=1e-9, abs=1e-12)
            assert got_y == pytest.approx(tuple(0.5 * e for e in expect), rel=1e-9, abs=1e-12)


def test_settle_correction_keeps_the_start_and_ends_at_rest_on_the_target():
    n, dt = 500, 0.002
    t = dt * np.arange(n + 1)
    states = np.column_stack([0.3 + 0.01 * np.sin(t), 0.01 * np.cos(t), -0.01 * np.sin(t)])
    out = settle_correction(states, dt, 0.31)
    assert np.array_equal(out[0], states[0])
    assert tuple(out[-1]) == (0.31, 0.0, 0.0)
    # the corrected knots are still consistent: velocity is the derivative of position
    fd = (out[2:, 0] - out[:-2, 0]) / (2 * dt)
    assert np.max(np.abs(fd - out[1:-1, 1])) < 1e-6


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(z_c=0.0), "z_c"),
        (dict(dt=-0.002), "dt"),
        (dict(horizon=float("nan")), "horizon"),
        (dict(r=0.0), "r must be"),
        (dict(horizon=0.01), "at least 10 periods"),
    ],
)
def test_bad_gain_parameters_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        preview_gains(**kwargs)


def test_bad_reference_length_and_bad_states_are_rejected():
    g = preview_gains()
    with pytest.raises(ValueError, match="ref must hold"):
        run_preview(g, (0.0, 0.0, 0.0), np.zeros(10), 5)
    with pytest.raises(ValueError, match="finite"):
        CoMTrajectory(0.0, 0.002, np.array([[0.0, 0, 0], [np.nan, 0, 0]]), np.zeros((2, 3)), 1.0)
    with pytest.raises(ValueError, match=r"\(n\+1, 3\)"):
        CoMTrajectory(0.0, 0.002, np.zeros((4, 3)), np.zeros((3, 3)), 1.0)


def test_three_mass_zmp_matches_the_direct_multi_mass_formula():
    """p = [sum m_i x_i (z_i'' + g) - sum m_i z_i x_i''] / sum m_i (z_i'' + g) with analytic
    point-mass motions."""
    M, mf, z_c = 60.0, 4.0, 1.0
    mb = M - 2 * mf
    t = np.linspace(0.0, 1.0, 11)
    w = 2 * np.pi
    # CoM at constant height; right foot swinging (analytic), left foot still
    G = np.column_stack(
        [0.3 * t + 0.02 * np.sin(w * t), 0.05 * np.cos(w * t), np.full_like(t, z_c)]
    )
    Gdd = np.column_stack([-0.02 * w**2 * np.sin(w * t), -0.05 * w**2 * np.cos(w * t), 0 * t])
    fr = np.column_stack([0.6 * t**2, -0.11 + 0.01 * t, 0.1 + 0.08 * np.sin(np.pi * t)])
    fr_dd = np.column_stack([1.2 + 0 * t, 0 * t, -0.08 * np.pi**2 * np.sin(np.pi * t)])
    fl = np.tile([0.3, 0.11, 0.1], (t.size, 1))
    fl_dd = np.zeros_like(fl)
    body = (M * G - mf * (fr + fl)) / mb
    body_dd = (M * Gdd - mf * (fr_dd + fl_dd)) / mb
    pts, acc, m = (body, fr, fl), (body_dd, fr_dd, fl_dd), (mb, mf, mf)
    den = sum(mi * (a[:, 2] + G_) for mi, a, G_ in zip(m, acc, (9.81, 9.81, 9.81)))
    direct = np.column_stack(
        [
            sum(
                mi * (p[:, j] * (a[:, 2] + 9.81) - p[:, 2] * a[:, j])
                for mi, p, a in zip(m, pts, acc)
            )
            / den
            for j in (0, 1)
        ]
    )
    delta = three_mass_offset(
        M, mf, G[:, :2], z_c, np.stack([fr, fl], axis=1), np.stack([fr_dd, fl_dd], axis=1)
    )
    z_b = body[:, 2]
    model = G[:, :2] - (z_b / 9.81)[:, None] * Gdd[:, :2] + delta
    assert np.max(np.abs(model - direct)) < 1e-12
    assert np.max(np.abs(delta)) > 1e-3  # the swinging foot matters
