"""Generates ``lola.xml``, the MJCF model of the Lola-like robot, from the parameter sheet and the
SSV file.

Run ``python -m rt_core.model.build_mjcf`` after changing this file or ``lola_ssv.toml``; the test
suite checks that the committed ``lola.xml`` is what this script writes.

Kinematics and joint ranges follow lola-model.md [pub]; masses, inertias and servo parameters are
the sheet's estimates [est]. Frames: x forward, y left, z up; the zero pose stands straight with
the soles on z = 0.

Left-side joints are mounted mirror-wise: their axes are the right side's negated. A mirrored
pitch joint then needs the mirrored range [-max, -min], while roll and yaw ranges keep their
numbers, which is what the sheet states for Lola ("pitch ranges are mirrored, roll are not").

Collision geoms are generated from the SSV model so that MuJoCo contacts and SSV distances describe
the same robot: a point becomes a sphere, a line a capsule, and a triangle its exact swept volume
(a prism of thickness 2r plus three edge capsules). Two coplanar triangles that form a rectangle
(the sole) become one box of thickness 2r plus four edge capsules, again exact. Contact bits:

- robot geoms: contype ROBOT (1) or FLOORED (4), conaffinity 0, so robot geoms never touch each
  other by bitmask; self contacts come only from explicit ``<pair>`` entries for the SSV self pairs,
- the sole box and the toe capsule (and every other robot geom but the sole's edge capsules)
  carry FLOORED and so touch the floor (contype 8, conaffinity 4),
- obstacles (added by the simulator host) take contype 2, conaffinity 1|4, touching every robot
  geom.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from rt_core.model.spec import (
    ANKLE_TO_SOLE,
    AXES,
    BIT_FLOORED,
    BIT_ROBOT,
    HEAD_PAN_Z,
    HIP_Y,
    HIP_Z,
    JOINTS,
    PITCH_JOINTS,
    SHANK_LEN,
    SHOULDER,
    STANDING_TORSO_Z,
    THIGH_LEN,
    TOE_JOINT,
    UPPER_ARM_LEN,
)
from rt_core.model.ssv_model import DEFAULT_SSV_FILE, SSV, load_ssv_model

OUT_FILE = Path(__file__).resolve().parent / "lola.xml"


def _f(v: float) -> str:
    s = f"{v:.6g}"
    return "0" if s in ("-0", "0") else s


def _vec(v) -> str:
    return " ".join(_f(float(x)) for x in v)


def _box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Principal inertia of a solid box of full side lengths sx, sy, sz: m (b^2 + c^2) / 12."""
    return (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def _cyl_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    """Solid cylinder along z, principal inertia: m (3 r^2 + h^2) / 12 across, m r^2 / 2 along."""
    ixx = m * (3 * r**2 + h**2) / 12
    return (ixx, ixx, m * r**2 / 2)


class _Builder:
    def __init__(self) -> None:
        self.ssv = load_ssv_model(DEFAULT_SSV_FILE)
        self.root = ET.Element("mujoco", model="lola")
        ET.SubElement(self.root, "compiler", angle="radian", autolimits="true")
        ET.SubElement(
            self.root, "option", timestep="0.001", integrator="implicitfast", cone="elliptic"
        )
        self.asset = ET.SubElement(self.root, "asset")
        self.defaults = ET.SubElement(self.root, "default")
        self._defaults()
        self.world = ET.SubElement(self.root, "worldbody")
        self.actuators = ET.SubElement(self.root, "actuator")
        self.sensors = ET.SubElement(self.root, "sensor")
        self.contact = ET.SubElement(self.root, "contact")
        self.geoms_of: dict[str, list[str]] = {}
        self.joint_order: list[str] = []

    def _defaults(self) -> None:
        d = ET.SubElement(self.defaults, "default", attrib={"class": "robot"})
        ET.SubElement(
            d,
            "geom",
            contype=str(BIT_FLOORED),
            conaffinity="0",
            condim="3",
            friction="1.0 0.02 0.002",
            solref="0.004 1",
            solimp="0.95 0.99 0.001",
            rgba="0.7 0.7 0.75 0.6",
            group="3",
        )
        ET.SubElement(d, "site", group="4", size="0.01")

    # -- bodies ---------------------------------------------------------------------------------
    def body(self, parent: ET.Element, name: str, pos, mass: float, com, inertia) -> ET.Element:
        b = ET.SubElement(parent, "body", name=name, pos=_vec(pos), childclass="robot")
        ET.SubElement(b, "inertial", pos=_vec(com), mass=_f(mass), diaginertia=_vec(inertia))
        if name in self.ssv.segments:
            self._collision_geoms(b, name)
        return b

    def joint(self, body: ET.Element, name: str, kind: str, axis: str, side: str | None) -> None:
        spec = JOINTS[kind]
        sign = -1.0 if side == "l" else 1.0
        lo, hi = math.radians(spec.lo_deg), math.radians(spec.hi_deg)
        if side == "l" and kind in PITCH_JOINTS:
            lo, hi = -hi, -lo
        ax = tuple(sign * a for a in AXES[axis])
        ET.SubElement(
            body,
            "joint",
            name=name,
            type="hinge",
            axis=_vec(ax),
            range=f"{_f(lo)} {_f(hi)}",
            armature=_f(spec.armature),
            damping=_f(spec.damping),
        )
        ET.SubElement(
            self.actuators,
            "position",
            name=name,
            joint=name,
            kp=_f(spec.kp),
            kv=_f(spec.kv),
            forcerange=f"{_f(-spec.torque)} {_f(spec.torque)}",
            ctrlrange=f"{_f(lo)} {_f(hi)}",
        )
        ET.SubElement(self.sensors, "jointpos", name=f"{name}_pos", joint=name)
        ET.SubElement(self.sensors, "jointvel", name=f"{name}_vel", joint=name)
        self.joint_order.append(name)

    # -- collision geoms from the SSV model -----------------------------------------------------
    def _geom(self, body: ET.Element, seg: str, floored: bool, **attrib: str) -> None:
        name = f"{seg}_c{len(self.geoms_of.setdefault(seg, []))}"
        attrib["contype"] = str(BIT_FLOORED if floored else BIT_ROBOT)
        ET.SubElement(body, "geom", name=name, **attrib)
        self.geoms_of[seg].append(name)

    def _capsule(self, body, seg, a, b, r, floored=True) -> None:
        self._geom(
            body, seg, floored, type="capsule", fromto=_vec(np.concatenate([a, b])), size=_f(r)
        )

    def _collision_geoms(self, body: ET.Element, seg: str) -> None:
        ssvs = list(self.ssv.segments[seg].ssvs)
        rect = _rectangle_of(ssvs)
        if rect is not None:
            center, axes, half, r = rect
            quat = _quat_from_matrix(np.column_stack(axes))
            self._geom(
                body,
                seg,
                True,
                type="box",
                pos=_vec(center),
                quat=_vec(quat),
                size=_vec([half[0], half[1], r]),
            )
            corners = [
                center + sx * half[0] * axes[0] + sy * half[1] * axes[1]
                for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
            for i in range(4):
                self._capsule(body, seg, corners[i], corners[(i + 1) % 4], r, floored=False)
            return
        for s in ssvs:
            if s.kind == "point":
                self._geom(body, seg, True, type="sphere", pos=_vec(s.points[0]), size=_f(s.radius))
            elif s.kind == "line":
                self._capsule(body, seg, s.points[0], s.points[1], s.radius)
            else:
                self._triangle(body, seg, s)

    def _triangle(self, body: ET.Element, seg: str, s: SSV) -> None:
        """Exact triangle-SSV: a prism (the triangle swept +-r along its normal), edge capsules."""
        p = s.points
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= np.linalg.norm(n)
        verts = np.vstack([p + s.radius * n, p - s.radius * n])
        mesh = f"{seg}_tri{len(self.geoms_of.get(seg, []))}"
        ET.SubElement(self.asset, "mesh", name=mesh, vertex=_vec(verts.ravel()))
        self._geom(body, seg, True, type="mesh", mesh=mesh)
        for i in range(3):
            self._capsule(body, seg, p[i], p[(i + 1) % 3], s.radius, floored=False)

    def self_pairs(self) -> None:
        for a, b in self.ssv.self_pairs:
            for ga in self.geoms_of[a]:
                for gb in self.geoms_of[b]:
                    ET.SubElement(self.contact, "pair", geom1=ga, geom2=gb, condim="3")

    # -- the robot --------------------------------------------------------------------------------
    def build(self) -> ET.Element:
        ET.SubElement(
            self.asset,
            "texture",
            name="grid",
            type="2d",
            builtin="checker",
            width="512",
            height="512",
            rgb1="0.82 0.84 0.86",
            rgb2="0.72 0.74 0.76",
        )
        torso = self.body(
            self.world,
            "torso",
            (0, 0, STANDING_TORSO_Z),
            22.0,
            (0, 0, 0.25),
            _box_inertia(22.0, 0.25, 0.35, 0.45),
        )
        ET.SubElement(torso, "freejoint", name="root")
        ET.SubElement(torso, "site", name="imu", pos="0 0 0.30")
        # Tree (and so joint) order: pelvis, right leg, left leg, right arm, left arm, head.
        pelvis_rot = self.body(
            torso, "pelvis_rot_link", (0, 0, 0), 1.0, (0, 0, 0), (4e-3, 4e-3, 4e-3)
        )
        self.joint(pelvis_rot, "pelvis_rot", "pelvis_rot", "z", None)
        pelvis = self.body(
            pelvis_rot, "pelvis", (0, 0, 0), 5.8, (0, 0, -0.06), _box_inertia(5.8, 0.2, 0.3, 0.12)
        )
        self.joint(pelvis, "pelvis_add", "pelvis_add", "x", None)
        self._leg(pelvis, "r")
        self._leg(pelvis, "l")
        self._arm(torso, "r")
        self._arm(torso, "l")
        head_pan = self.body(
            torso, "head_pan_link", (0, 0, HEAD_PAN_Z), 0.2, (0, 0, 0.02), (2e-4, 2e-4, 2e-4)
        )
        self.joint(head_pan, "head_pan", "head_pan", "z", None)
        head = self.body(
            head_pan, "head", (0, 0, 0), 1.8, (0.03, 0, 0.08), _box_inertia(1.8, 0.2, 0.22, 0.2)
        )
        self.joint(head, "head_tilt", "head_tilt", "y", None)
        ET.SubElement(head, "site", name="camera", pos="0.10 0 0.02")
        self.self_pairs()
        return self.root

    def _leg(self, pelvis: ET.Element, side: str) -> None:
        y = HIP_Y if side == "l" else -HIP_Y
        hip_rot = self.body(
            pelvis, f"{side}_hip_rot_link", (0, y, HIP_Z), 1.2, (0, 0, 0.02), (2e-3, 2e-3, 2e-3)
        )
        self.joint(hip_rot, f"{side}_hip_rot", "hip_rot", "z", side)
        hip_add = self.body(
            hip_rot, f"{side}_hip_add_link", (0, 0, 0), 1.5, (0, 0, 0), (3e-3, 3e-3, 3e-3)
        )
        self.joint(hip_add, f"{side}_hip_add", "hip_add", "x", side)
        thigh = self.body(
            hip_add, f"{side}_thigh", (0, 0, 0), 4.0, (0, 0, -0.15), _cyl_inertia(4.0, 0.06, 0.40)
        )
        self.joint(thigh, f"{side}_hip_flex", "hip_flex", "y", side)
        shank = self.body(
            thigh,
            f"{side}_shank",
            (0, 0, -THIGH_LEN),
            2.8,
            (-0.01, 0, -0.12),
            _cyl_inertia(2.8, 0.05, 0.40),
        )
        self.joint(shank, f"{side}_knee", "knee", "y", side)
        ankle = self.body(
            shank, f"{side}_ankle", (0, 0, -SHANK_LEN), 0.3, (0, 0, 0), (3e-4, 3e-4, 3e-4)
        )
        self.joint(ankle, f"{side}_ankle_add", "ankle_add", "x", side)
        foot = self.body(
            ankle,
            f"{side}_foot",
            (0, 0, 0),
            1.5,
            (0.03, 0, -0.07),
            _box_inertia(1.5, 0.22, 0.13, 0.06),
        )
        self.joint(foot, f"{side}_ankle_flex", "ankle_flex", "y", side)
        ET.SubElement(foot, "site", name=f"{side}_ft", pos="0 0 0")
        ET.SubElement(foot, "site", name=f"{side}_sole", pos=f"0 0 {_f(-ANKLE_TO_SOLE)}")
        ET.SubElement(self.sensors, "force", name=f"{side}_ft_force", site=f"{side}_ft")
        ET.SubElement(self.sensors, "torque", name=f"{side}_ft_torque", site=f"{side}_ft")
        toe = self.body(
            foot,
            f"{side}_toe",
            TOE_JOINT,
            0.3,
            (0.03, 0, -0.01),
            _box_inertia(0.3, 0.06, 0.12, 0.04),
        )
        self.joint(toe, f"{side}_toe_flex", "toe", "y", side)

    def _arm(self, torso: ET.Element, side: str) -> None:
        y = SHOULDER[1] if side == "l" else -SHOULDER[1]
        shoulder = self.body(
            torso,
            f"{side}_shoulder_link",
            (SHOULDER[0], y, SHOULDER[2]),
            0.2,
            (0, 0, 0),
            (2e-4, 2e-4, 2e-4),
        )
        self.joint(shoulder, f"{side}_shoulder_flex", "shoulder_flex", "y", side)
        upper = self.body(
            shoulder,
            f"{side}_upper_arm",
            (0, 0, 0),
            2.3,
            (0, 0, -0.12),
            _cyl_inertia(2.3, 0.045, 0.28),
        )
        self.joint(upper, f"{side}_shoulder_add", "shoulder_add", "x", side)
        fore = self.body(
            upper,
            f"{side}_forearm",
            (0, 0, -UPPER_ARM_LEN),
            0.8,
            (0, 0, -0.13),
            _cyl_inertia(0.8, 0.04, 0.28),
        )
        self.joint(fore, f"{side}_elbow", "elbow", "y", side)

    def finish(self) -> None:
        ET.SubElement(self.sensors, "framequat", name="imu_quat", objtype="site", objname="imu")
        ET.SubElement(self.sensors, "gyro", name="imu_gyro", site="imu")
        ET.SubElement(self.sensors, "accelerometer", name="imu_acc", site="imu")


def _rectangle_of(ssvs: list[SSV]):
    """If ``ssvs`` are two triangles of equal radius that tile one rectangle, return
    (centre, (u, v, n) unit axes, (half_u, half_v), r); otherwise None."""
    if (
        len(ssvs) != 2
        or any(s.kind != "triangle" for s in ssvs)
        or ssvs[0].radius != ssvs[1].radius
    ):
        return None
    pts = np.unique(np.round(np.vstack([s.points for s in ssvs]), 12), axis=0)
    if len(pts) != 4:
        return None
    center = pts.mean(axis=0)
    # order the 4 corners by angle around the centre in their common plane
    n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
    if np.linalg.norm(n) < 1e-12:
        return None
    n /= np.linalg.norm(n)
    if np.max(np.abs((pts - center) @ n)) > 1e-9:
        return None
    u0 = pts[0] - center
    u0 /= np.linalg.norm(u0)
    v0 = np.cross(n, u0)
    ang = np.arctan2((pts - center) @ v0, (pts - center) @ u0)
    c = pts[np.argsort(ang)]
    e1, e2 = c[1] - c[0], c[2] - c[1]
    is_rectangle = (
        abs(e1 @ e2) < 1e-9
        and np.linalg.norm(c[3] - c[2] + e1) < 1e-9
        and np.linalg.norm(c[0] - c[3] + e2) < 1e-9
    )
    if not is_rectangle:
        return None
    u, v = e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)
    # the two triangles must cover the rectangle: their areas add up to its area
    area = sum(
        0.5 * np.linalg.norm(np.cross(s.points[1] - s.points[0], s.points[2] - s.points[0]))
        for s in ssvs
    )
    if abs(area - np.linalg.norm(e1) * np.linalg.norm(e2)) > 1e-9:
        return None
    w = np.cross(u, v)
    return center, (u, v, w), (np.linalg.norm(e1) / 2, np.linalg.norm(e2) / 2), ssvs[0].radius


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2 * math.sqrt(1 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)


def build_xml() -> str:
    """The complete MJCF text of the robot."""
    b = _Builder()
    b.build()
    b.finish()
    ET.indent(b.root, space="  ")
    header = (
        "<!-- Generated by rt_core/model/build_mjcf.py from lola_ssv.toml and the parameter sheet; "
        "do not edit by hand. -->\n"
    )
    return header + ET.tostring(b.root, encoding="unicode") + "\n"


def main() -> int:
    OUT_FILE.write_text(build_xml())
    print(f"wrote {OUT_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
