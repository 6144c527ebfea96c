"""Balance stabilization in the spirit of Lola's hybrid position/force control.

The joints are position-controlled; the measured foot wrenches and the estimated CoM modify the
feet's and the CoM's task-space references (Buschmann et al.), each by a first-order law:

1. DCM feedback, xi = c + cdot / omega, omega = sqrt(g / z_c):
   p_d = p_ref + (1 + k_dcm / omega) (xi_meas - xi_ref), clamped into the shrunk support polygon;
2. ankle torque compliance of each foot in contact, tau_d = (p_d - sole) x f:
   phi_dot = k_tau (tau_m - tau_d) - phi / T_leak (the roll and pitch of the foot's reference);
3. double-support force distribution, right foot +dz/2, left -dz/2:
   dz_dot = k_z ((F_r - F_l)_meas - dF_d) - dz / T_leak;
4. landing search: a foot the plan has on the floor but that has no contact is lowered at
   ``search_speed`` until it touches.

The offsets decay (T_leak) when the robot is balanced, so the feet land on the planned footholds.
What each part is for: docs/control.md, "Stabilizer"."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from rt_core.config import StabilizerParams, default_config
from rt_core.controller.estimator import BaseEstimate
from rt_core.model.ik import TaskTargets
from rt_core.model.spec import SUPPORT_X, SUPPORT_Y

G = 9.81


@dataclass
class StabilizerState:
    phi: dict[str, np.ndarray] = field(default_factory=lambda: {"r": np.zeros(2), "l": np.zeros(2)})
    dz: float = 0.0
    search: dict[str, float] = field(default_factory=lambda: {"r": 0.0, "l": 0.0})
    zmp_desired: np.ndarray = field(default_factory=lambda: np.zeros(2))


def _clamp_to_rectangle(
    p: np.ndarray, center: np.ndarray, rot: np.ndarray, margin: float
) -> np.ndarray:
    local = rot[:2, :2].T @ (p - center[:2])
    local[0] = min(max(local[0], SUPPORT_X[0] + margin), SUPPORT_X[1] - margin)
    local[1] = min(max(local[1], SUPPORT_Y[0] + margin), SUPPORT_Y[1] - margin)
    return center[:2] + rot[:2, :2] @ local


@dataclass
class Stabilizer:
    dt: float = field(default_factory=lambda: default_config().controller.period)
    params: StabilizerParams = field(default_factory=lambda: default_config().controller.stabilizer)

    def __post_init__(self) -> None:
        self.state = StabilizerState()
        self.omega = np.sqrt(G / self.params.com_height)

    def reset(self) -> None:
        self.state = StabilizerState()

    def apply(
        self,
        ref: TaskTargets,
        zmp_ref: np.ndarray,
        support: str,
        est: BaseEstimate,
        ft: dict[str, np.ndarray],
    ) -> TaskTargets:
        """Return a modified copy of ``ref``. ``support`` is 'double', 'r' or 'l'
        (the planned stance); ``ft`` the sensor wrenches (foot frame, at the ankle)."""
        p, st = self.params, self.state
        if not p.enabled:
            return ref
        # 1. where the ZMP should be
        xi_m = est.com[:2] + est.com_vel[:2] / self.omega
        xi_r = ref.com[:2] + ref.com_vel[:2] / self.omega
        p_d = zmp_ref + (1.0 + p.k_dcm / self.omega) * (xi_m - xi_r)
        stance = ("r", "l") if support == "double" else (support,)
        if len(stance) == 1:
            s = stance[0]
            p_d = _clamp_to_rectangle(p_d, ref.foot_pos[s], ref.foot_rot[s], p.zmp_margin)
            cop_d = {s: p_d}
            share_r = 1.0 if s == "r" else 0.0
        else:
            a, b = ref.foot_pos["r"][:2], ref.foot_pos["l"][:2]
            ab = b - a
            lam = min(max(float((p_d - a) @ ab / (ab @ ab)), 0.0), 1.0)  # 0 at the right foot
            share_r = 1.0 - lam
            off = p_d - (a + lam * ab)  # the part of p_d across the line between the feet
            cop_d = {
                s: _clamp_to_rectangle(
                    ref.foot_pos[s][:2] + off, ref.foot_pos[s], ref.foot_rot[s], p.zmp_margin
                )
                for s in stance
            }
        st.zmp_desired = p_d
        # 2. ankle torque compliance of the feet in contact
        out = TaskTargets(
            ref.com,
            ref.com_vel,
            ref.torso_rot,
            ref.torso_omega,
            dict(ref.foot_pos),
            dict(ref.foot_rot),
            ref.foot_vel,
            ref.foot_omega,
        )
        dt, t_leak, tilt = self.dt, p.t_leak, p.max_tilt
        for s in ("r", "l"):
            phi = st.phi[s]
            p0, p1 = phi.tolist()  # floats: the same IEEE arithmetic as numpy's scalars
            if s in stance and est.contact[s]:
                fx, fy, fz, tx, ty = ft[s][:5].tolist()
                # torque about the sole point (foot frame): tau_sole = tau_ankle + (o - sole) x f,
                # with o - sole = (0, 0, h): (tx - h fy, ty + h fx)
                h = p.ankle_to_sole
                R = est.sole_rot[s].tolist()
                d0, d1 = (cop_d[s] - est.sole_pos[s][:2]).tolist()
                cx = R[0][0] * d0 + R[1][0] * d1  # the desired CoP in the foot frame, R^T d
                cy = R[0][1] * d0 + R[1][1] * d1
                # desired torque of a pure normal force at the CoP: c x (0, 0, fz) = (cy fz, -cx fz)
                p0 += dt * (p.k_tau * ((tx - h * fy) - cy * fz) - p0 / t_leak)
                p1 += dt * (p.k_tau * ((ty + h * fx) + cx * fz) - p1 / t_leak)
            else:
                p0 -= dt * p0 / t_leak
                p1 -= dt * p1 / t_leak
            p0 = min(max(p0, -tilt), tilt)
            p1 = min(max(p1, -tilt), tilt)
            phi[0], phi[1] = p0, p1
            out.foot_rot[s] = ref.foot_rot[s] @ pin.rpy.rpyToMatrix(p0, p1, 0.0)
        # 3. normal force distribution in double support
        if len(stance) == 2 and est.contact["r"] and est.contact["l"]:
            fr, fl = float(ft["r"][2]), float(ft["l"][2])
            total = fr + fl
            df_d = (2.0 * share_r - 1.0) * total
            st.dz += self.dt * (p.k_z * ((fr - fl) - df_d) - st.dz / p.t_leak)
        else:
            st.dz -= self.dt * st.dz / p.t_leak
        st.dz = min(max(float(st.dz), -p.max_dz), p.max_dz)
        # 4. landing search
        for s in ("r", "l"):
            if s in stance and not est.contact[s]:
                st.search[s] = max(st.search[s] - p.search_speed * self.dt, -p.max_search)
            else:
                st.search[s] -= self.dt * st.search[s] / p.t_leak
        out.foot_pos["r"] = ref.foot_pos["r"] + np.array([0.0, 0.0, 0.5 * st.dz + st.search["r"]])
        out.foot_pos["l"] = ref.foot_pos["l"] + np.array([0.0, 0.0, -0.5 * st.dz + st.search["l"]])
        return out
