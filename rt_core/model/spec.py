"""The Lola-like robot's specification: geometry, joints and servo parameters, contact bits.

Kinematics and joint ranges follow lola-model.md [pub]; masses, inertias and servo parameters are
the sheet's estimates [est]. ``build_mjcf`` writes ``lola.xml`` from these; the simulator host and
the robot model read them from here, never from the generator script.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

BIT_ROBOT, BIT_OBSTACLE, BIT_FLOORED, BIT_FLOOR = 1, 2, 4, 8

# Geometry [pub]/[est] (lola-model.md), metres
HIP_Y, HIP_Z = 0.09, -0.10
THIGH_LEN = SHANK_LEN = 0.44
ANKLE_TO_SOLE = 0.10
TOE_JOINT = (0.14, 0.0, -0.065)
SHOULDER = (0.0, 0.20, 0.45)
UPPER_ARM_LEN = 0.30
HEAD_PAN_Z = 0.55
STANDING_TORSO_Z = -HIP_Z + THIGH_LEN + SHANK_LEN + ANKLE_TO_SOLE  # 1.08 m in the zero pose


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint: range (deg, right side), armature (kg m^2), passive damping (N m s/rad),
    servo gains kp (N m/rad), kv (N m s/rad), torque limit (N m), speed limit (rad/s)."""

    lo_deg: float
    hi_deg: float
    armature: float
    damping: float
    kp: float
    kv: float
    torque: float
    speed: float


# Servo parameters: kp ~ I_eff (2 pi f)^2 with f about 10-25 Hz for the link inertia plus the
# rotor's reflected inertia (armature); kv gives a damping ratio of about 0.7.
JOINTS: dict[str, JointSpec] = {
    "pelvis_rot": JointSpec(-19.4, 19.4, 0.2, 2.0, 6000, 80, 60, 6),
    "pelvis_add": JointSpec(-15.1, 14.7, 0.3, 2.0, 15000, 200, 150, 6),
    "hip_rot": JointSpec(-26.1, 24.7, 0.1, 1.0, 3000, 40, 60, 6),
    "hip_add": JointSpec(-34.5, 40.4, 0.2, 1.0, 15000, 150, 150, 6),
    "hip_flex": JointSpec(-92.0, 44.9, 0.2, 1.0, 15000, 150, 200, 7),
    "knee": JointSpec(-4.5, 120.0, 0.2, 1.0, 15000, 150, 250, 9),
    "ankle_add": JointSpec(-23.5, 23.9, 0.1, 1.0, 6000, 60, 100, 6),
    "ankle_flex": JointSpec(-49.0, 43.8, 0.1, 1.0, 8000, 80, 180, 7),
    "toe": JointSpec(-49.5, 14.3, 0.02, 0.2, 500, 5, 40, 6),
    "shoulder_flex": JointSpec(-170.0, 60.0, 0.05, 0.5, 1500, 15, 40, 6),
    "shoulder_add": JointSpec(-120.0, 1.5, 0.05, 0.5, 1500, 15, 40, 6),
    "elbow": JointSpec(-120.0, 5.0, 0.03, 0.3, 600, 6, 25, 6),
    "head_pan": JointSpec(-113.0, 113.0, 0.01, 0.1, 100, 1.0, 10, 4),
    "head_tilt": JointSpec(-51.0, 11.0, 0.01, 0.1, 100, 1.0, 10, 4),
}
AXES = {"z": (0, 0, 1), "x": (1, 0, 0), "y": (0, 1, 0)}
PITCH_JOINTS = {"hip_flex", "knee", "ankle_flex", "toe", "shoulder_flex", "elbow"}


MJCF_FILE = Path(__file__).resolve().parent / "lola.xml"
#: the sole's support rectangle in its TCP frame (m): x from heel to toe, y across
SUPPORT_X = (-0.07, 0.19)
SUPPORT_Y = (-0.06, 0.06)


@functools.cache
def total_mass() -> float:
    """The robot's mass (kg): the sum of the bodies' masses in ``lola.xml``."""
    root = ET.parse(MJCF_FILE).getroot()
    masses = (float(i.get("mass", 0.0)) for i in root.iter("inertial"))
    return round(sum(masses), 9)  # the file gives 6 digits: drop the summation's last bits
