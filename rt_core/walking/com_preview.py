"""CoM trajectory by ZMP preview control (Kajita et al. 2003) on the cart-table model.

Per horizontal axis, CoM at constant height z_c, the jerk u held over each period dt:

    p = x - (z_c / g) x'',   X = (x, x', x''),   X_{k+1} = A X_k + B u_k,   p_k = C X_k,
    A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]],   B = (dt^3/6, dt^2/2, dt),   C = (1, 0, -z_c/g).

The LQ tracking law (weights Q = 1, R = 1e-6: Kajita's) with N samples of preview,

    u_k = -K X_k + sum_{j=1..N} f_j p_ref,{k+j},   K = (R + B'PB)^-1 B'PA,
    f_j = (R + B'PB)^-1 B' ((A - BK)')^{j-1} C' Q,   P the DARE's solution (structured doubling),

with the infinite tail of f lumped onto f_N (the reference held at its last value), so that a
constant reference is tracked exactly. The closed loop runs M periods per matrix product
(``PreviewGains.block``): X_{k0+i} = A_c^i X_{k0} + sum_{j<i} A_c^{i-1-j} B ff_{k0+j}, A_c = A - BK.
The CoM is piecewise cubic (``CoMTrajectory``). Why, and the tail's formula: docs/control.md,
"The walking pattern"."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from rt_core.walking.quintic import HERMITE_BASIS, hermite_coefficients

G = 9.81
#: periods of the closed-loop recursion propagated by one matrix product in ``run_preview``
PREVIEW_BLOCK = 64


def cart_table_matrices(
    dt: float, z_c: float, g: float = G
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the discretized cart-table model (module docstring)."""
    A = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([[dt**3 / 6.0], [dt * dt / 2.0], [dt]])
    C = np.array([[1.0, 0.0, -z_c / g]])
    return A, B, C


def solve_dare(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    tol: float = 1e-12,
    max_iter: int = 100,
) -> np.ndarray:
    """Stabilizing solution P of P = A'PA + Q - A'PB (R + B'PB)^-1 B'PA by the structured doubling
    algorithm.

    Iterates A_{k+1} = A_k W A_k, G_{k+1} = G_k + A_k W G_k A_k', H_{k+1} = H_k + A_k' H_k W A_k
    with W = (I + G_k H_k)^-1, from A_0 = A, G_0 = B R^-1 B', H_0 = Q; H_k -> P quadratically.
    """
    n = A.shape[0]
    Ak = A.copy()
    Gk = B @ np.linalg.solve(R, B.T)
    Hk = Q.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        W = np.linalg.inv(eye + Gk @ Hk)
        H_next = Hk + Ak.T @ Hk @ W @ Ak
        G_next = Gk + Ak @ W @ Gk @ Ak.T
        Ak = Ak @ W @ Ak
        Gk = (G_next + G_next.T) / 2.0
        done = np.max(np.abs(H_next - Hk)) <= tol * max(1.0, float(np.max(np.abs(H_next))))
        Hk = (H_next + H_next.T) / 2.0
        if done:
            break
    else:
        raise RuntimeError("DARE: the doubling algorithm did not converge")
    return Hk


def dare_residual(
    P: np.ndarray, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> float:
    """Largest entry of A'PA + Q - A'PB (R + B'PB)^-1 B'PA - P, relative to max |P|."""
    S = R + B.T @ P @ B
    res = A.T @ P @ A + Q - A.T @ P @ B @ np.linalg.solve(S, B.T @ P @ A) - P
    return float(np.max(np.abs(res)) / max(1.0, np.max(np.abs(P))))


@dataclass(frozen=True)
class PreviewGains:
    """The preview controller for one (dt, z_c, weights, horizon): K (3,), f (N,), P (3, 3)."""

    dt: float
    z_c: float
    g: float
    q: float
    r: float
    K: np.ndarray
    f: np.ndarray
    P: np.ndarray

    @property
    def horizon_samples(self) -> int:
        return int(self.f.size)

    def closed_loop(self) -> np.ndarray:
        A, B, _ = cart_table_matrices(self.dt, self.z_c, self.g)
        return A - B @ self.K[None, :]

    @cached_property
    def block(self) -> np.ndarray:
        """(3 M, 3 + M) matrix, M = PREVIEW_BLOCK: [X_{k0+1}; ...; X_{k0+M}] = block @
        [X_{k0}; ff_{k0..k0+M-1}] (module docstring). Rows 3(i-1)..3i-1 are
        [A_c^i, A_c^{i-1} B, ..., A_c B, B, 0, ...]; the first 3 m rows and 3 + m columns alone
        propagate a shorter block of m periods."""
        M = PREVIEW_BLOCK
        Ac = self.closed_loop()
        _, B, _ = cart_table_matrices(self.dt, self.z_c, self.g)
        out = np.zeros((M, 3, 3 + M))
        power = np.eye(3)
        impulse = [B.ravel()]  # A_c^m B, m = 0..M-1
        for m in range(1, M):
            impulse.append(Ac @ impulse[-1])
        for i in range(1, M + 1):
            power = Ac @ power
            out[i - 1, :, :3] = power
            for j in range(i):
                out[i - 1, :, 3 + j] = impulse[i - 1 - j]
        out = out.reshape(3 * M, 3 + M)
        out.setflags(write=False)
        return out


@lru_cache(maxsize=8)
def preview_gains(
    z_c: float = 1.0,
    dt: float = 0.002,
    horizon: float = 1.6,
    q: float = 1.0,
    r: float = 1e-6,
    g: float = G,
) -> PreviewGains:
    """Compute (once per parameter set) the feedback K and the preview gains f_1..f_N,
    N = round(horizon/dt)."""
    for name, v in (("z_c", z_c), ("dt", dt), ("horizon", horizon), ("q", q), ("r", r), ("g", g)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"preview_gains: {name} must be finite and > 0, got {v}")
    if horizon < 10 * dt:
        raise ValueError(
            f"preview_gains: horizon {horizon} s must cover at least 10 periods of {dt} s"
        )
    A, B, C = cart_table_matrices(dt, z_c, g)
    Qx = q * (C.T @ C)
    Rm = np.array([[r]])
    P = solve_dare(A, B, Qx, Rm)
    if dare_residual(P, A, B, Qx, Rm) > 1e-9:
        raise RuntimeError("DARE: solution residual too large")
    S = float(r + (B.T @ P @ B)[0, 0])
    K = (B.T @ P @ A).ravel() / S
    Ac_T = (A - B @ K[None, :]).T
    n = int(round(horizon / dt))
    f = np.empty(n)
    v = C.T.ravel() * q  # ((A - BK)')^{j-1} C' Q
    b = B.ravel()
    for j in range(n):
        f[j] = b @ v / S
        v = Ac_T @ v
    # tail: sum_{j>N} f_j = (R + B'PB)^-1 B' ((A-BK)')^N (I - (A-BK)')^-1 C'Q, lumped onto f_N
    f[-1] += b @ np.linalg.solve(np.eye(3) - Ac_T, v) / S
    K.setflags(write=False)
    f.setflags(write=False)
    P.setflags(write=False)
    gains = PreviewGains(dt, z_c, g, q, r, K, f, P)
    gains.block  # built here, once, not in the first plan
    return gains


def run_preview(
    gains: PreviewGains, state0: tuple[float, float, float], ref: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Run the preview law for n periods from ``state0`` = (x, x', x'').

    ``ref[j]`` is the ZMP reference at sample j (j = 0 .. n + N - 1, the start being j = 0).
    Returns the knot states (n+1, 3) and the jerks (n,).
    """
    N = gains.horizon_samples
    ref = np.asarray(ref, dtype=float)
    if ref.shape != (n + N,):
        raise ValueError(f"run_preview: ref must hold n + N = {n + N} samples, got {ref.shape}")
    X, jerk = run_preview_axes(gains, [state0], ref[:, None], n)
    return X[:, :, 0], jerk[:, 0]


def run_preview_axes(
    gains: PreviewGains, states0, ref: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """``run_preview`` for several axes at once: ``states0`` one (x, x', x'') per axis, ``ref``
    (n + N, axes). Returns the knot states (n+1, 3, axes) and the jerks (n, axes).

    ff_k = sum_j f_j ref_{k+j} (j = 1..N), then the closed loop block by block (module docstring).
    """
    N = gains.horizon_samples
    ref = np.asarray(ref, dtype=float)
    X0 = np.array(states0, dtype=float).T  # (3, axes)
    if ref.ndim != 2 or ref.shape[0] != n + N or X0.shape != (3, ref.shape[1]):
        raise ValueError(
            f"run_preview: ref must be (n + N = {n + N}, axes) with one 3-state per axis, got "
            f"{ref.shape} and {X0.T.shape}"
        )
    m = ref.shape[1]
    ff = np.empty((n, m))
    for a in range(m):
        ff[:, a] = np.correlate(ref[1:, a], gains.f, mode="valid")
    M, W = PREVIEW_BLOCK, gains.block
    out = np.empty((n + 1, 3, m))
    out[0] = X0
    v = np.empty((3 + M, m))
    k = 0
    while k < n:
        b = min(M, n - k)
        v[:3] = out[k]
        v[3 : 3 + b] = ff[k : k + b]
        out[k + 1 : k + 1 + b] = (W[: 3 * b, : 3 + b] @ v[: 3 + b]).reshape(b, 3, m)
        k += b
    jerk = ff - gains.K @ out[:-1]
    return out, jerk


class CoMTrajectory:
    """Horizontal CoM over [t0, t0 + n dt] from knot states; z constant.

    Between knots the CoM is the quintic Hermite interpolant of the knot states (x, x', x''),
    which reproduces the preview controller's piecewise-cubic CoM exactly and stays C2 for any
    consistent knot data (e.g. after a correction). Before t0 / after the end the end states are
    held; within 1e-9 dt of the end the stored end state is returned, so that consecutive plans join
    exactly.

    ``lazy``: build the per-interval coefficients at the first ``eval`` rather than here. The
    planner never evaluates the plans it sends (the message carries the knots), and building and
    freeing the 2 x 500 coefficient rows of a step costs about 0.25 ms of its plan time; a decoded
    plan (``StepPlan.from_msg``, in the controller's worker thread) builds them at once, so the
    controller's loop never does.
    """

    def __init__(
        self, t0: float, dt: float, x: np.ndarray, y: np.ndarray, z: float, lazy: bool = False
    ) -> None:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 2 or y.shape != x.shape:
            raise ValueError(
                "CoMTrajectory: x and y must both be (n+1, 3) with n >= 1, "
                f"got {x.shape} and {y.shape}"
            )
        for name, arr in (("x", x), ("y", y)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"CoMTrajectory: {name} states must be finite")
        if not (math.isfinite(t0) and math.isfinite(dt) and dt > 0.0 and math.isfinite(z)):
            raise ValueError(f"CoMTrajectory: t0, dt > 0 and z must be finite, got {t0}, {dt}, {z}")
        self.t0, self.dt, self.z = float(t0), float(dt), float(z)
        self.n = x.shape[0] - 1
        self.x, self.y = x, y
        self._cx: list[list[float]] | None = None
        self._cy: list[list[float]] | None = None
        if not lazy:
            self._coefficients()
        self._x_end, self._y_end = tuple(x[-1].tolist()), tuple(y[-1].tolist())
        self._x_start, self._y_start = tuple(x[0].tolist()), tuple(y[0].tolist())

    @property
    def t_end(self) -> float:
        return self.t0 + self.n * self.dt

    def times(self) -> np.ndarray:
        return self.t0 + self.dt * np.arange(self.n + 1)

    def _coefficients(self) -> tuple[list[list[float]], list[list[float]]]:
        if self._cx is None or self._cy is None:
            self._cx, self._cy = _hermite_rows(self.x, self.dt), _hermite_rows(self.y, self.dt)
        return self._cx, self._cy

    def eval(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """((x, x', x''), (y, y', y'')) at time t."""
        u = (t - self.t0) / self.dt
        if u <= 0.0:
            return self._x_start, self._y_start
        # at (or a rounding error before) the end: the stored end state, exactly
        if u >= self.n - 1e-9:
            return self._x_end, self._y_end
        k = int(u)
        s = u - k
        cx, cy = (self._cx, self._cy) if self._cy is not None else self._coefficients()
        return _horner(cx[k], s, self.dt), _horner(cy[k], s, self.dt)

    def end_state(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return self._x_end, self._y_end


def _hermite_rows(states: np.ndarray, h: float) -> list[list[float]]:
    """Per-interval quintic coefficients in s from the knot states (vectorized Hermite basis).

    Plain lists of floats: ``eval`` unpacks one row per call, cheaper from a list than from
    numpy."""
    ends = np.hstack([states[:-1], states[1:]])  # (n, 6): y0 v0 a0 y1 v1 a1
    scale = np.array([1.0, h, h * h, 1.0, h, h * h])
    return ((ends * scale) @ HERMITE_BASIS.T).tolist()


def _horner(c: list[float], s: float, h: float) -> tuple[float, float, float]:
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    dp = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
    ddp = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
    return p, dp / h, ddp / (h * h)


def settle_correction(states: np.ndarray, dt: float, target: float) -> np.ndarray:
    """Knot states minus a quintic blend e(t) that makes the last state exactly (target, 0, 0).

    e starts at rest (e = e' = e'' = 0 at the first knot) and ends at (x_n - target, x'_n, x''_n),
    so the corrected trajectory keeps the first state and ends at rest on ``target``. Used at the
    end of the walk, where the preview controller would only approach the final ZMP asymptotically.
    """
    n = states.shape[0] - 1
    T = n * dt
    e_end = states[-1] - np.array([target, 0.0, 0.0])
    c = hermite_coefficients(T, 0.0, 0.0, 0.0, float(e_end[0]), float(e_end[1]), float(e_end[2]))
    s = np.arange(n + 1) / n
    powers = np.vstack([s**i for i in range(6)])  # (6, n+1)
    d1 = np.array([i * c[i] for i in range(1, 6)])
    d2 = np.array([i * (i - 1) * c[i] for i in range(2, 6)])
    e = np.column_stack([c @ powers, (d1 @ powers[:5]) / T, (d2 @ powers[:4]) / (T * T)])
    out = states - e
    out[-1] = (target, 0.0, 0.0)
    return out


# ---------------------------------------------------------------------------------------------
# optional three-mass correction (the swing legs' share of the ZMP)
# ---------------------------------------------------------------------------------------------


def three_mass_body_height(m_total: float, m_foot: float, z_c: float, ankle_height: float) -> float:
    """Body mass height with both feet's masses on the floor: (M z_c - 2 m_f h_a) / (M - 2 m_f)."""
    return (m_total * z_c - 2.0 * m_foot * ankle_height) / (m_total - 2.0 * m_foot)


def three_mass_offset(
    m_total: float,
    m_foot: float,
    com_xy: np.ndarray,
    z_c: float,
    feet_pos: np.ndarray,
    feet_acc: np.ndarray,
    g: float = G,
) -> np.ndarray:
    """The feet's share delta (K, 2) of the three-mass ZMP p = x_G - (z_b/g) x_G'' + delta.

    Three masses: one point mass m_f per foot (at its ankle; ``feet_pos``/``feet_acc`` are
    (K, 2, 3), right and left) and the body m_b = M - 2 m_f, placed so that the total CoM is x_G
    (``com_xy`` (K, 2)) at the constant height z_c. With sum_i m_i z_i'' = 0 the ZMP
    p = [sum m_i x_i (z_i'' + g) - sum m_i z_i x_i''] / (M g) becomes

        p = x_G - (z_b / g) x_G'' + (m_f / (M g)) sum_feet [(x_f - x_b) z_f'' - (z_f - z_b) x_f''],

    x_b = (M x_G - m_f (x_r + x_l)) / m_b,  z_b = (M z_c - m_f (z_r + z_l)) / m_b,

    and likewise in y. So a stationary-foot robot behaves like a cart-table of height z_b (the
    legs' mass is low, the body's high), and a swinging foot adds delta.
    """
    fp, fa = np.asarray(feet_pos, dtype=float), np.asarray(feet_acc, dtype=float)
    return three_mass_offset_rows(
        m_total, m_foot, com_xy, z_c, fp.transpose(1, 2, 0), fa.transpose(1, 2, 0), g
    )


def three_mass_offset_rows(
    m_total: float,
    m_foot: float,
    com_xy: np.ndarray,
    z_c: float,
    feet_pos: np.ndarray,
    feet_acc: np.ndarray,
    g: float = G,
) -> np.ndarray:
    """``three_mass_offset`` with the feet as (2 feet, 3 coordinates, K) arrays: the same formula,
    term by term in the same order (so bit for bit the same numbers), on whole rows."""
    m_b = m_total - 2.0 * m_foot
    com = np.asarray(com_xy, dtype=float)
    (xr, yr, zr), (xl, yl, zl) = feet_pos
    (axr, ayr, azr), (axl, ayl, azl) = feet_acc
    bz = (m_total * z_c - m_foot * (zr + zl)) / m_b
    rzr, rzl = zr - bz, zl - bz
    k = m_foot / (m_total * g)
    out = np.empty((com.shape[0], 2))
    for a, (fr, fl, ar, al) in enumerate(((xr, xl, axr, axl), (yr, yl, ayr, ayl))):
        b = (m_total * com[:, a] - m_foot * (fr + fl)) / m_b
        out[:, a] = k * (((fr - b) * azr - rzr * ar) + ((fl - b) * azl - rzl * al))
    return out
