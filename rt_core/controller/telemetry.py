"""Per-cycle controller records for the telemetry channel, in preallocated arrays.

``add`` stores one cycle; ``flush`` returns the pending cycles as the body of a
``lola.telemetry/1`` message (every per-cycle field filled: the schema rejects NaN). Batching
keeps the message rate at a few per second (architecture.md: a zenoh message costs 130-150 us of
receiver CPU). The joint fields (measured and commanded angles and rates) and the estimated base
pose are what the recorder draws the estimated robot and plots the joints from
(``deploy.foxglove.scene``); storing them costs the loop a few row copies per cycle
(docs/foxglove.md has the figure).
"""

from __future__ import annotations

import numpy as np

from rt_core import messages as msgs
from rt_core.controller.walking_controller import STAGES, WalkingController

SUPPORT_CODE = {"double": 0, "r": 1, "l": 2}


class TelemetryBuffer:
    """Per-cycle controller records for the telemetry schema (preallocated arrays)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.n = 0
        z = lambda *shape: np.zeros((size, *shape))  # noqa: E731
        self.cycle = np.zeros(size, dtype=np.int64)
        self.t = z()
        self.wake = z()
        self.compute = {s: z() for s in STAGES + ("total",)}
        self.w0, self.w1, self.e = z(6), z(6), z(6)
        self.d_obstacle, self.d_self = z(), z()
        self.active = np.zeros(size, dtype=np.int64)
        self.obstacles = np.zeros(size, dtype=np.int64)
        self.support = np.zeros(size, dtype=np.int64)
        self.com_ref, self.com_est = z(3), z(3)
        self.zmp_ref, self.zmp_meas = z(2), z(2)
        self.feet_ref = {"r": z(3), "l": z(3)}
        self.feet_est = {"r": z(3), "l": z(3)}
        self.q, self.qd, self.q_cmd, self.qd_cmd = z(24), z(24), z(24), z(24)
        self.base_pos, self.base_quat = z(3), z(4)

    def full(self) -> bool:
        return self.n == self.size

    def add(
        self, k: int, t: float, ctrl: WalkingController, compute: float, wake_latency: float = 0.0
    ) -> None:
        i = self.n
        ref, est = ctrl.last_reference, ctrl.last_estimate
        self.cycle[i], self.t[i], self.wake[i] = k, t, wake_latency
        for j, s in enumerate(STAGES):
            self.compute[s][i] = ctrl.stage_s[j]
        self.compute["total"][i] = compute
        swing = ref.swing or "r"
        w0 = ref.feet6[swing]
        self.w0[i], self.e[i] = w0, ctrl.e_F
        self.w1[i] = w0 + ctrl.e_F
        self.d_obstacle[i] = min(ctrl.min_obstacle_distance, msgs.NO_DISTANCE)
        self.d_self[i] = min(ctrl.min_self_distance, msgs.NO_DISTANCE)
        self.active[i] = ctrl.active_pairs
        self.obstacles[i] = ctrl.rca.engine.obstacle_count
        self.support[i] = SUPPORT_CODE[ref.support]
        self.com_ref[i] = ref.targets.com
        self.com_est[i] = est.com
        self.zmp_ref[i] = ref.zmp
        self.zmp_meas[i] = est.zmp if est.zmp is not None else est.com[:2]
        for s in ("r", "l"):
            self.feet_ref[s][i] = ref.targets.foot_pos[s]
            self.feet_est[s][i] = est.sole_pos[s]
        eq = est.q
        self.q[i] = eq[7:]
        self.qd[i] = est.v[6:]
        self.base_pos[i] = eq[:3]
        self.base_quat[i] = eq[6], eq[3], eq[4], eq[5]  # pinocchio's x, y, z, w -> w, x, y, z
        cmd = ctrl.last_command
        if cmd is not None:
            self.q_cmd[i] = cmd.q
            self.qd_cmd[i] = cmd.qd
        self.n += 1

    def flush(self) -> dict:
        n = self.n
        self.n = 0
        return {
            "cycle": self.cycle[:n].copy(),
            "t_cycle": self.t[:n].copy(),
            "wake_latency": self.wake[:n].copy(),
            "compute": {s: a[:n].copy() for s, a in self.compute.items()},
            "w0_F": self.w0[:n].copy(),
            "w1_F": self.w1[:n].copy(),
            "e_F": self.e[:n].copy(),
            "d_obstacle": self.d_obstacle[:n].copy(),
            "d_self": self.d_self[:n].copy(),
            "active_pairs": self.active[:n].copy(),
            "obstacles": self.obstacles[:n].copy(),
            "support": self.support[:n].copy(),
            "com_ref": self.com_ref[:n].copy(),
            "com_est": self.com_est[:n].copy(),
            "zmp_ref": self.zmp_ref[:n].copy(),
            "zmp_meas": self.zmp_meas[:n].copy(),
            "r_ref": self.feet_ref["r"][:n].copy(),
            "l_ref": self.feet_ref["l"][:n].copy(),
            "r_est": self.feet_est["r"][:n].copy(),
            "l_est": self.feet_est["l"][:n].copy(),
            "q": self.q[:n].copy(),
            "qd": self.qd[:n].copy(),
            "q_cmd": self.q_cmd[:n].copy(),
            "qd_cmd": self.qd_cmd[:n].copy(),
            "base_pos_est": self.base_pos[:n].copy(),
            "base_quat_est": self.base_quat[:n].copy(),
        }
