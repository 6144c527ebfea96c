"""The robot model files: the SSV loader's error messages, MuJoCo vs pinocchio kinematics and mass,
MuJoCo's collision geoms vs the SSV model, and the generated MJCF vs the committed one."""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from ssv_reference import core_closest_points

from rt_core.model import build_mjcf
from rt_core.model.robot_model import RobotModel, pin_to_mujoco_q
from rt_core.model.ssv_model import DEFAULT_SSV_FILE, SSVModelError, load_ssv_model

GOOD = DEFAULT_SSV_FILE.read_text()


@pytest.fixture(scope="module")
def lola() -> RobotModel:
    return RobotModel.load()


def _sub(old: str, new: str, count: int = 1):
    """A mutation of the committed file: replace the first ``count`` occurrences of ``old``."""

    def mutate(text: str) -> str:
        assert old in text, f"test setup: {old!r} is not in the committed file"
        return text.replace(old, new, count)

    return mutate


BAD_FILES = {
    "unknown top-level key": (
        _sub('schema = "lola.ssv/1"', 'schema = "lola.ssv/1"\ncolour = "red"'),
        r"^lola_ssv\.toml: colour: unknown key$",
    ),
    "unknown key in an SSV": (
        _sub("radius = 0.075 }", "radius = 0.075, mass = 1.0 }"),
        r"^lola_ssv\.toml: segment 'r_thigh' ssv\[0\]\.mass: unknown key$",
    ),
    "unknown key in a segment": (
        _sub('name = "r_toe"', 'name = "r_toe"\ncolor = 3'),
        r"^lola_ssv\.toml: segment 'r_toe' color: unknown key$",
    ),
    "negative radius": (
        _sub("radius = 0.035 }", "radius = -0.035 }"),
        r"^lola_ssv\.toml: segment 'r_toe' ssv\[0\]\.radius: "
        r"must be a finite number > 0, got -0\.035$",
    ),
    "inf radius": (
        _sub("radius = 0.12 }", "radius = inf }"),
        r"^lola_ssv\.toml: segment 'head' ssv\[0\]\.radius: must be a finite number > 0, got inf$",
    ),
    "nan radius": (
        _sub("radius = 0.12 }", "radius = nan }"),
        r"^lola_ssv\.toml: segment 'head' ssv\[0\]\.radius: must be a finite number > 0, got nan$",
    ),
    "nan coordinate": (
        _sub("[[0.03, 0.0, 0.08]]", "[[nan, 0.0, 0.08]]"),
        r"^lola_ssv\.toml: segment 'head' ssv\[0\]\.points\[0\]: "
        r"must be 3 finite numbers, got \[nan, 0\.0, 0\.08\]$",
    ),
    "inf coordinate": (
        _sub("[[0.0, 0.0, -0.05], [0.0, 0.0, -0.38]]", "[[0.0, 0.0, -inf], [0.0, 0.0, -0.38]]"),
        r"^lola_ssv\.toml: segment 'r_thigh' ssv\[0\]\.points\[0\]: must be 3 finite numbers",
    ),
    "wrong point count": (
        _sub("[[0.03, -0.05, 0.0], [0.03, 0.05, 0.0]]", "[[0.03, -0.05, 0.0]]"),
        r"^lola_ssv\.toml: segment 'r_toe' ssv\[0\]\.points: "
        r"must be a list of 2 points \[x, y, z\]",
    ),
    "two coordinates": (
        _sub("[[0.03, 0.0, 0.08]]", "[[0.03, 0.0]]"),
        r"^lola_ssv\.toml: segment 'head' ssv\[0\]\.points\[0\]: "
        r"must be 3 finite numbers, got \[0\.03, 0\.0\]$",
    ),
    "unknown SSV type": (
        _sub('type = "point"', 'type = "box"'),
        r"^lola_ssv\.toml: segment 'head' ssv\[0\]\.type: must "
        r"be one of \['line', 'point', 'triangle'\], got 'box'$",
    ),
    "unknown segment in a pair": (
        _sub('["r_shank", "l_shank"]', '["r_shank", "r_calf"]'),
        r"^lola_ssv\.toml: self_pairs\[0\]: unknown segment 'r_calf'$",
    ),
    "adjacent pair": (
        _sub('["r_shank", "l_shank"]', '["r_thigh", "r_shank"]'),
        r"^lola_ssv\.toml: self_pairs\[0\]: 'r_thigh' and 'r_shank' are adjacent links$",
    ),
    "missing bbl": (
        lambda t: re.sub(r"\[bbl\]\nsegment = \"torso\"\npoints = .*\n", "", t),
        r"^lola_ssv\.toml: bbl: a \[bbl\] table \{segment, points\} is needed$",
    ),
    "segment that is no body": (
        _sub('name = "head"', 'name = "helmet"'),
        r"^lola_ssv\.toml: segment 'helmet' name: names no body of the kinematic model$",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_loader_rejects_bad_file(tmp_path: Path, lola: RobotModel, case: str):
    mutate, message = BAD_FILES[case]
    bad = mutate(GOOD)
    assert bad != GOOD
    path = tmp_path / "lola_ssv.toml"
    path.write_text(bad)
    with pytest.raises(SSVModelError, match=message):
        load_ssv_model(path, parent_of=lola.body_parent)


def test_loader_rejects_missing_file(tmp_path: Path):
    missing = tmp_path / "nowhere" / "lola_ssv.toml"
    with pytest.raises(
        SSVModelError, match=rf"^{re.escape(str(missing))}: no such collision-model file$"
    ):
        load_ssv_model(missing)


def test_loader_is_a_value_error_and_accepts_the_committed_file(lola: RobotModel):
    assert issubclass(SSVModelError, ValueError)
    ssv = load_ssv_model(DEFAULT_SSV_FILE, parent_of=lola.body_parent)
    assert ssv.element_count == 20 and len(ssv.self_pairs) == 14 and ssv.bbl.segment == "torso"


# -- MuJoCo and pinocchio describe the same robot --------------------------------------------------
def random_q(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    q = robot.neutral()
    q[7:] = rng.uniform(robot.joint_lower, robot.joint_upper)
    q[:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    return q


def test_mujoco_and_pinocchio_agree_on_mass_com_and_frames(lola: RobotModel):
    m = mujoco.MjModel.from_xml_path(str(lola.mjcf_path))
    d = mujoco.MjData(m)
    pdata = lola.model.createData()
    assert float(np.sum(m.body_mass)) == pytest.approx(lola.mass, abs=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = random_q(lola, rng)
        d.qpos[:] = pin_to_mujoco_q(q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        com = pin.centerOfMass(lola.model, pdata, q)
        pin.framesForwardKinematics(lola.model, pdata, q)
        np.testing.assert_allclose(d.subtree_com[0], com, atol=1e-9)
        for side in ("r", "l"):
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{side}_sole")
            M = pdata.oMf[lola.frame_id(f"{side}_sole")]
            np.testing.assert_allclose(d.site_xpos[sid], M.translation, atol=1e-9)
            np.testing.assert_allclose(d.site_xmat[sid].reshape(3, 3), M.rotation, atol=1e-9)
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}_foot")
            F = pdata.oMf[lola.frame_id(f"{side}_foot")]
            np.testing.assert_allclose(d.xpos[bid], F.translation, atol=1e-9)
            np.testing.assert_allclose(d.xmat[bid].reshape(3, 3), F.rotation, atol=1e-9)


def test_mujoco_collision_geoms_are_the_ssvs(lola: RobotModel):
    """For probe points around every segment, the distance to the segment's MuJoCo geoms
    (mj_geomDistance to a tiny probe sphere) equals the distance to its SSVs outside, and both are
    <= 0 inside."""
    spec = mujoco.MjSpec.from_file(str(lola.mjcf_path))
    probe_r = 1e-5
    body = spec.worldbody.add_body(name="probe", mocap=True)
    body.add_geom(
        name="probe",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[probe_r, 0, 0],
        contype=0,
        conaffinity=0,
    )
    m = spec.compile()
    d = mujoco.MjData(m)
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    rng = np.random.default_rng(1)
    q = random_q(lola, rng)
    d.qpos[:] = pin_to_mujoco_q(q)
    pdata = lola.model.createData()
    pin.framesForwardKinematics(lola.model, pdata, q)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    fromto = np.zeros(6)
    for seg_name, seg in lola.ssv.segments.items():
        geoms = [i for i, n in enumerate(names) if n and n.startswith(f"{seg_name}_c")]
        assert geoms, f"segment {seg_name} has no collision geom"
        M = pdata.oMf[lola.frame_id(seg_name)]
        ssvs = [s.transformed(M.rotation, M.translation) for s in seg.ssvs]
        pts = np.vstack([s.points for s in ssvs])
        lo, hi = pts.min(axis=0) - 0.15, pts.max(axis=0) + 0.15
        inside = outside = 0
        for p in rng.uniform(lo, hi, size=(40, 3)):
            d.mocap_pos[0] = p
            mujoco.mj_kinematics(m, d)
            d_mj = min(mujoco.mj_geomDistance(m, d, probe, g, 1.0, fromto) for g in geoms) + probe_r
            d_ssv = min(core_closest_points(p[None], s.points)[0] - s.radius for s in ssvs)
            if d_ssv > 1e-6:
                outside += 1
                assert d_mj == pytest.approx(d_ssv, abs=1e-6), f"{seg_name}: at {p}"
            elif d_ssv < -1e-6:
                inside += 1
                assert d_mj < 1e-6, f"{seg_name}: {p} is inside the SSVs but outside the geoms"
        assert outside > 10, seg_name


def test_generated_mjcf_equals_committed_file(lola: RobotModel):
    assert build_mjcf.build_xml() == lola.mjcf_path.read_text()


def test_a_file_with_three_errors_names_all_three(tmp_path: Path, lola: RobotModel):
    bad = _sub("radius = 0.035 }", "radius = -0.035 }")(GOOD)
    bad = _sub('type = "point"', 'type = "box"')(bad)
    bad = _sub('schema = "lola.ssv/1"', 'schema = "lola.ssv/1"\ncolour = "red"')(bad)
    path = tmp_path / "lola_ssv.toml"
    path.write_text(bad)
    with pytest.raises(SSVModelError) as info:
        load_ssv_model(path, parent_of=lola.body_parent)
    lines = str(info.value).splitlines()
    assert len(lines) == 3 and lines == info.value.errors, lines
    assert "lola_ssv.toml: colour: unknown key" in lines
    assert any(e.startswith("lola_ssv.toml: segment 'r_toe' ssv[0].radius: must be") for e in lines)
    assert any(e.startswith("lola_ssv.toml: segment 'head' ssv[0].type: must be") for e in lines)
