"""The robot's SSVs placed in the world frame for one configuration."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pinocchio as pin

from rt_core.ssv_model import SSV

if TYPE_CHECKING:
    from rt_core.robot_model import RobotModel


def world_ssvs(robot: RobotModel, data: pin.Data) -> list[SSV]:
    """Every SSV element of the robot in world coordinates; ``data.oMf`` must be up to date."""
    out: list[SSV] = []
    for name, seg in robot.ssv.segments.items():
        M = data.oMf[robot.frame_id(name)]
        out.extend(s.transformed(M.rotation, M.translation) for s in seg.ssvs)
    return out
