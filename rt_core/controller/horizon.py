"""The command's horizon of set points: the joint reference for the next ``horizon`` s.

A shadow RMRC runs ahead of the controller's IK on the plan: its knots are the configurations
S(tau) on the grid tau = t0 + j h (h = ``horizon_step``), each one RMRC step from the last,

    S(tau) = S(tau - h) (+) J#(S(tau - h)) (dw + K h (w(tau - h) - w(S(tau - h)))),

w(tau) = w0(tau) (+) D the plan's task targets moved by D, the controller's modification when
the knot is made (stabilizer, RCA, foothold correction: w1 (-) w0 of that cycle, offsets of the
positions and rotations), dw = w(tau) - w(tau - h) the chord over the step (log3 of the relative
rotation for the orientations), K the IK's gain (K h = 0.4 at 40 1/s and 10 ms), with the IK's
weights, damping, null-space posture, rate and joint limits; the error it corrects is bounded
(``ERROR_BOUND``). Why D: the plan alone ran exp1's second crossing foot into a joint limit that
the RCA's limit potential keeps the controller's IK off, and the shadow ran away from it by 1 rad;
why not the full Newton step to w(tau) (K h = 1): next to the stretched trailing leg before
lift-off it overshot, the knots oscillating by up to 0.17 rad. Should the shadow still come more
than ``RESEED`` from the IK, it starts again from the IK's configuration (the horizon is shorter
until it has caught up).

Each knot also has the inertia feed-forward of the shadow's motion, F(tau)
(``rt_core.controller.swing_ff``: v the step's rates, a their backward difference, on the plan's
fast swings while the plan has the foot in the air, decaying over ``t_leak`` after): on exp1's
fast descent it changes by 10 mrad in 70 ms, and frozen at its value at the gap's start it landed
the foot 23 mm off after an 80 ms gap (reliability.md). One plan sample, one IK step and one
inverse dynamics per knot, about 0.1 ms on the 2-core Xeon, one knot every h / period cycles.

Each command at t carries the knots P(t + dt + i h) + delta, i = 1..n, P = S (joints) + F
linearly interpolated from the grid, with delta = q_cmd - P(t + dt) what the controller adds now
beyond (the servo feed-forward, the change of D since the knots were made), held over the horizon.

When a plan arrives or is revised, the knots from its first changed instant on are dropped and
rebuilt, at most ``MAX_KNOTS_PER_CYCLE`` per cycle (the horizon is shorter meanwhile).

After a gap in which the servos played the horizon (the controller skipped cycles), ``motion``
gives the shadow's motion over the gap, so that the IK goes on from where the servos went instead
of from where it stopped (``WalkingController.cycle``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from rt_core.bus.layout import HORIZON_KNOTS
from rt_core.config import ControllerParams
from rt_core.controller.plan_reference import peak_swing_descent, targets_from_reference
from rt_core.controller.swing_ff import SwingInertiaFF
from rt_core.model.ik import RMRC, TaskTargets
from rt_core.model.posture import nominal_joints
from rt_core.model.robot_model import RobotModel

MAX_KNOTS_PER_CYCLE = 2
#: m, rad: the task error a shadow step corrects at most (the IK tracks within 0.1 mm; where the
#: plan asks for more than the servos' rates, the shadow lags instead of running away)
ERROR_BOUND = (0.005, 0.01)
#: rad: a shadow whose joints come this far from the IK's starts again from the IK
RESEED = 0.1


@dataclasses.dataclass(frozen=True)
class Now:
    """The controller's cycle as the horizon needs it: the IK's configuration (nq) and rates (nv)
    after its step, the inertia feed-forward's offsets (24), the plan's targets (w0) and the
    modified ones (w1) of the cycle."""

    q: np.ndarray
    v: np.ndarray
    ff: np.ndarray
    plan: TaskTargets
    modified: TaskTargets


def _moved(t: TaskTargets, now: Now) -> TaskTargets:
    """The plan's targets ``t`` moved by the controller's modification of ``now`` (w1 (-) w0)."""
    a, b = now.plan, now.modified
    return TaskTargets(
        t.com + (b.com - a.com),
        t.com_vel,
        b.torso_rot @ a.torso_rot.T @ t.torso_rot,
        t.torso_omega,
        {s: t.foot_pos[s] + (b.foot_pos[s] - a.foot_pos[s]) for s in t.foot_pos},
        {s: b.foot_rot[s] @ a.foot_rot[s].T @ t.foot_rot[s] for s in t.foot_rot},
        t.foot_vel,
        t.foot_omega,
    )


def _bounded(v: np.ndarray, bound: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= bound else v * (bound / n)


def _chord(a: TaskTargets, b: TaskTargets, h: float, ik: RMRC) -> TaskTargets:
    """The targets of one shadow step: ``a``'s positions, each at most ``ERROR_BOUND`` from
    where the shadow is (``ik``, prepared), with the rates that take ``a`` to ``b`` in ``h``
    (world frame)."""
    d = ik.data
    p, r = ERROR_BOUND

    def pos(target: np.ndarray, now: np.ndarray) -> np.ndarray:
        return now + _bounded(target - now, p)

    def rot(target: np.ndarray, now: np.ndarray) -> np.ndarray:
        return pin.exp3(_bounded(pin.log3(target @ now.T), r)) @ now

    feet = {s: d.oMf[f] for s, f in ik.fid.items()}
    return TaskTargets(
        pos(a.com, ik.com),
        (b.com - a.com) / h,
        rot(a.torso_rot, d.oMf[ik.torso_fid].rotation),
        pin.log3(b.torso_rot @ a.torso_rot.T) / h,
        {s: pos(a.foot_pos[s], feet[s].translation) for s in feet},
        {s: rot(a.foot_rot[s], feet[s].rotation) for s in feet},
        {s: (b.foot_pos[s] - a.foot_pos[s]) / h for s in feet},
        {s: pin.log3(b.foot_rot[s] @ a.foot_rot[s].T) / h for s in feet},
    )


class CommandHorizon:
    """The shadow IK's knots and the horizon each command carries (``update`` once per cycle).

    ``source`` is the controller's plan queue: ``peek(t)`` (its task targets at t, without
    advancing it) and ``take_change()`` (the earliest instant whose reference changed since the
    last call, or None)."""

    def __init__(self, robot: RobotModel, params: ControllerParams, source) -> None:
        self.dt = params.period
        self.h = params.horizon_step
        self.every = int(round(self.h / self.dt))
        if self.every < 1 or abs(self.every * self.dt - self.h) > 1e-9:
            raise ValueError("controller.horizon_step must be a whole multiple of the period")
        self.n = int(round(params.horizon / self.h))
        if self.n > HORIZON_KNOTS:
            raise ValueError(
                f"controller.horizon / horizon_step = {self.n} knots; the bus carries at most "
                f"{HORIZON_KNOTS}"
            )
        self.source = source
        self.model = robot.model
        self.ik = RMRC(robot, dataclasses.replace(params.ik, dt=self.h))
        self.ik.set_nominal_posture(nominal_joints())
        self.ff = SwingInertiaFF(robot, dt=self.h, params=params.swing_ff)
        self._decay = max(0.0, 1.0 - self.h / params.swing_ff.t_leak)
        self._descent: tuple[object, float] = (None, 0.0)
        self._now: Now | None = None
        self.reseeds = 0
        # the grid: knot i at t0 + i h is row i of q (full configurations), v (the step's rates)
        # and p (the joint targets S + F), i < count
        self.t0 = 0.0
        self.count = 0
        rows = self.n + 3
        self.q = np.zeros((rows, robot.model.nq))
        self.v = np.zeros((rows, robot.model.nv))
        self.p = np.zeros((rows, robot.model.nq - 7))

    @property
    def enabled(self) -> bool:
        return self.n > 0

    @property
    def front(self) -> float:
        """The instant of the last knot."""
        return self.t0 + (self.count - 1) * self.h

    def reset(self, q0: np.ndarray, t0: float = 0.0) -> None:
        """Start the grid at the configuration ``q0`` (at rest) at ``t0``."""
        self._seed(t0, q0, np.zeros(self.model.nv), np.zeros(len(q0) - 7))
        self.source.take_change()
        self.reseeds = 0

    def _seed(self, t0: float, q: np.ndarray, v: np.ndarray, ff: np.ndarray) -> None:
        self.t0 = float(t0)
        self.q[0] = q
        self.v[0] = v
        self.p[0] = q[7:] + ff
        self.count = 1
        self._front = self._goal(self.t0)[0]

    def _swing(self, plan, tau: float) -> str | None:
        """The side whose foot the plan has in the air at tau on a fast swing, else None."""
        if plan is None or plan.swing is None or plan.support_at(tau) == "double":
            return None
        if plan is not self._descent[0]:
            self._descent = (plan, peak_swing_descent(plan))
        return plan.swing if self._descent[1] >= self.ff.params.min_descent else None

    def _goal(self, tau: float):
        """(the shadow's targets at tau: the plan's moved by the last modification, the plan)."""
        plan = self.source.plan_at(tau)
        w0 = self.source.peek(tau) if plan is None else targets_from_reference(plan.sample(tau))
        return (w0 if self._now is None else _moved(w0, self._now)), plan

    def _advance(self) -> None:
        i, tau = self.count, self.front + self.h
        targets, plan = self._goal(tau)
        self.ik.q = self.q[i - 1].copy()
        self.ik.prepare()
        v = self.ik.step(_chord(self._front, targets, self.h, self.ik))
        self._front = targets
        q = self.q[i] = self.ik.q
        self.v[i] = v
        ff = (self.p[i - 1] - self.q[i - 1, 7:]) * self._decay  # the last offset, decaying
        swing = self._swing(plan, tau) if self.ff.params.enabled else None
        if swing is not None:
            tau_dyn = self.ff.dynamic_torques(q, v, (v - self.v[i - 1]) / self.h, swing)
            if np.isfinite(tau_dyn).all():
                ff = self.ff.offsets_of(tau_dyn, swing)
        self.p[i] = q[7:] + ff
        self.count += 1

    def _interpolate(self, t: float) -> np.ndarray:
        """S(t), the full configuration, between the grid's knots (clamped to the grid)."""
        x = (t - self.t0) / self.h
        j = math.floor(x + 1e-9)
        if j <= 0:
            return self.q[0]
        if j >= self.count - 1:
            return self.q[self.count - 1]
        return pin.interpolate(self.model, self.q[j], self.q[j + 1], x - j)

    def motion(self, t_from: float, t_to: float) -> np.ndarray:
        """The shadow's motion from t_from to t_to (a tangent vector, nv), the end clamped to the
        grid's last knot (where the servos' horizon ended)."""
        return pin.difference(self.model, self._interpolate(t_from), self._interpolate(t_to))

    def update(self, t: float, q_cmd: np.ndarray, now: Now | None = None) -> np.ndarray:
        """The horizon of the command of the cycle at t (its targets ``q_cmd``, 24; ``now`` the
        cycle's IK and references): up to ``n`` knots (rows of 24 joint angles) at
        t + dt + i h, i = 1, 2, ...; fewer while the grid is being rebuilt."""
        t_cmd = t + self.dt
        if now is not None:
            self._now = now
        drop = min(self.count - 1, math.floor((t_cmd - self.t0) / self.h + 1e-9))
        if drop > 0:  # knot 0 is the last one at or before t_cmd
            for a in (self.q, self.v, self.p):
                a[: self.count - drop] = a[drop : self.count]
            self.count -= drop
            self.t0 += drop * self.h
        changed = self.source.take_change()
        if changed is not None:  # knots from the change on are stale (not the one t_cmd is on)
            keep = math.floor((changed - self.t0) / self.h - 1e-9) + 1
            self.count = min(self.count, max(1, keep))
            self._front = self._goal(self.front)[0]
        if now is not None:  # a shadow lost from the IK starts again from it
            x = (t_cmd - self.t0) / self.h
            j = min(max(math.floor(x), 0), self.count - 1)
            k = min(j + 1, self.count - 1)
            f = min(max(x - j, 0.0), 1.0)
            s_now = self.q[j, 7:] + f * (self.q[k, 7:] - self.q[j, 7:])
            if np.abs(s_now - now.q[7:]).max() > RESEED:
                self._seed(t_cmd, now.q, now.v, now.ff)
                self.reseeds += 1
        need = t_cmd + self.n * self.h
        for _ in range(MAX_KNOTS_PER_CYCLE):
            if self.front >= need - 1e-9:
                break
            self._advance()
        f = min(max((t_cmd - self.t0) / self.h, 0.0), 1.0)
        grid = self.p[: self.count]
        avail = min(self.n, self.count - 2 if f > 1e-9 else self.count - 1)
        if avail <= 0:
            return grid[:0].copy()
        lo = grid[: avail + 1]
        path = lo + f * (grid[1 : avail + 2] - lo) if f > 1e-9 else lo  # S(t_cmd + i h)
        return path[1:] + (q_cmd - path[0])
