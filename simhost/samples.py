"""The true state of every simulated cycle, batched into the ground-truth message.

``TruthSamples.add`` copies the robot's base pose, joint angles, rates and servo torques after a
cycle into preallocated rows; ``flush`` returns the rows since the last flush as the ``samples``
field of ``lola.sim_truth/1`` (the recorder draws the true robot and plots the joints from it:
``deploy.foxglove.scene``). A full buffer keeps its newest rows (a flush is due every
``truth_every`` cycles, so it is never full unless the host is called irregularly).
"""

from __future__ import annotations

import numpy as np

from simhost.simulator import Simulator


class TruthSamples:
    def __init__(self, capacity: int) -> None:
        self.capacity = max(1, int(capacity))
        z = lambda *shape: np.zeros((self.capacity, *shape))  # noqa: E731
        self.t, self.base_pos, self.base_quat = z(), z(3), z(4)
        self.q, self.qd, self.tau = z(24), z(24), z(24)
        self.n = 0

    def add(self, sim: Simulator) -> None:
        if self.n == self.capacity:  # keep the newest rows
            for a in (self.t, self.base_pos, self.base_quat, self.q, self.qd, self.tau):
                a[:-1] = a[1:]
            self.n -= 1
        i, d, idx = self.n, sim.data, sim.idx
        self.t[i] = d.time
        self.base_pos[i] = d.qpos[:3]
        self.base_quat[i] = d.qpos[3:7]
        self.q[i] = d.qpos[idx.qpos_joints]
        self.qd[i] = d.qvel[idx.qvel_joints]
        self.tau[i] = d.actuator_force[idx.actuators]
        self.n += 1

    def flush(self) -> dict | None:
        """The rows since the last flush (None if there are none)."""
        n, self.n = self.n, 0
        if n == 0:
            return None
        return {
            "t": self.t[:n].copy(),
            "base_pos": self.base_pos[:n].copy(),
            "base_quat": self.base_quat[:n].copy(),
            "q": self.q[:n].copy(),
            "qd": self.qd[:n].copy(),
            "tau": self.tau[:n].copy(),
        }
