"""Plant profiles (simhost.plant): the drawn plant against the nominal model loaded independently,
the simulator's latency, noise, bias, quantization and friction against MuJoCo's own data, the
[plant] table of scenario files, and the plant in the run's report."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from rt_core.model.posture import standing_configuration
from rt_core.model.robot_model import ACTUATED_JOINTS, MJCF_FILE, RobotModel
from rt_core.world.scenario import (
    PLANT_PROFILES,
    PlantSpec,
    ScenarioError,
    load_scenario,
    loads_scenario,
    parse_scenario,
    resolve_plant,
)
from simhost.plant import HARSH, IDEAL, PROFILES, REALISTIC, PlantProfile, draw_plant
from simhost.simulator import MODE_POSITION, Simulator


@pytest.fixture(scope="module")
def nominal() -> mujoco.MjModel:
    """The robot file as MuJoCo compiles it, without the simulator host."""
    return mujoco.MjModel.from_xml_path(str(MJCF_FILE))


@pytest.fixture(scope="module")
def q0() -> np.ndarray:
    return standing_configuration(RobotModel.load())


def _body(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


# ------------------------------------------------------------------------------------ profiles


def test_profiles_have_the_issues_figures() -> None:
    assert tuple(PROFILES) == PLANT_PROFILES == ("ideal", "realistic", "harsh")
    r = REALISTIC
    noise = (r.joint_angle_noise, r.joint_rate_noise, r.force_noise, r.torque_noise)
    assert noise == (1e-4, 0.01, 5.0, 0.5)
    assert (r.imu_angle_noise, r.gyro_noise, r.accel_noise) == (2e-3, 5e-3, 0.05)
    assert (r.mass_spread, r.inertia_spread, r.com_spread) == (0.05, 0.05, 0.01)
    assert (r.kp_spread, r.kv_spread, r.friction) == (0.10, 0.10, (0.6, 1.0))
    assert (r.latency_cycles, r.encoder_cpr) == (1, 2**19)
    assert r.quantum == pytest.approx(2 * np.pi / 2**19, rel=1e-15)
    for f in ("force", "torque", "imu_angle", "gyro", "accel"):  # biases of the noise's size
        assert getattr(r, f"{f}_bias") == getattr(r, f"{f}_noise") > 0
    for f in r.__dataclass_fields__:
        if f.endswith(("_noise", "_bias", "_spread")):
            assert getattr(HARSH, f) == pytest.approx(2 * getattr(r, f)), f
            assert getattr(IDEAL, f) == 0.0, f
    assert (HARSH.friction, HARSH.latency_cycles) == ((0.5, 0.5), 2)
    assert (IDEAL.friction, IDEAL.latency_cycles, IDEAL.encoder_cpr) == ((1.0, 1.0), 0, 0)


def test_a_profile_is_frozen_and_checked() -> None:
    with pytest.raises(AttributeError):
        REALISTIC.mass_spread = 0.2  # type: ignore[misc]
    with pytest.raises(ValueError, match="friction"):
        PlantProfile("x", friction=(0.8, 0.6))
    with pytest.raises(ValueError, match="unknown plant profile 'rough'"):
        draw_plant("rough", 1)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            draw_plant("realistic", bad)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------- drawing


def test_drawn_links_lie_within_the_spread_and_differ_from_nominal(nominal) -> None:
    p = draw_plant("realistic", 3)
    sim = Simulator(plant=p)
    m = sim.model
    masses, moments, offsets = [], [], []
    for name in p.bodies:
        b, b0 = _body(m, name), _body(nominal, name)
        masses.append(m.body_mass[b] / nominal.body_mass[b0])
        moments.append(m.body_inertia[b] / nominal.body_inertia[b0])
        offsets.append(m.body_ipos[b] - nominal.body_ipos[b0])
    masses, moments, offsets = np.array(masses), np.array(moments), np.array(offsets)
    assert len(p.bodies) == 25 and p.bodies[0] == "torso"
    assert np.all(np.abs(masses - 1) <= 0.05) and np.all(np.abs(masses - 1) > 1e-6)
    assert np.all(np.abs(moments - 1) <= 0.05) and np.all(np.abs(moments - 1) > 1e-6)
    assert np.allclose(moments, moments[:, :1])  # one factor per link keeps the inertia valid
    assert np.all(np.abs(offsets) <= 0.01) and np.abs(offsets).max() > 0.005
    # spread over the range, not stuck at one value
    assert masses.std() > 0.01 and offsets.std() > 0.003
    assert sum(m.body_mass[_body(m, n)] for n in p.bodies) != pytest.approx(
        sum(nominal.body_mass[_body(nominal, n)] for n in p.bodies), abs=1e-3
    )
    # the derived constants follow the masses (mj_setConst)
    torso = _body(m, "torso")
    assert m.body_subtreemass[torso] == pytest.approx(
        sum(m.body_mass[_body(m, n)] for n in p.bodies)
    )


def test_drawn_servo_gains_are_the_simulators(nominal) -> None:
    p = draw_plant("realistic", 4)
    sim = Simulator(plant=p)
    a0 = [mujoco.mj_name2id(nominal, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ACTUATED_JOINTS]
    kp0, kv0 = nominal.actuator_gainprm[a0, 0], -nominal.actuator_biasprm[a0, 2]
    a = sim.idx.actuators
    ratio_kp = sim.model.actuator_gainprm[a, 0] / kp0
    ratio_kv = -sim.model.actuator_biasprm[a, 2] / kv0
    assert np.all(np.abs(ratio_kp - 1) <= 0.10) and np.abs(ratio_kp - 1).max() > 0.05
    assert np.all(np.abs(ratio_kv - 1) <= 0.10) and not np.allclose(ratio_kp, ratio_kv)
    assert np.array_equal(sim.model.actuator_biasprm[a, 1], -sim.model.actuator_gainprm[a, 0])
    assert np.array_equal(sim.kp, sim.model.actuator_gainprm[a, 0])
    assert np.array_equal(sim.kv, -sim.model.actuator_biasprm[a, 2])


def test_same_seed_same_plant_other_seed_other_plant() -> None:
    a, b, c = draw_plant("realistic", 7), draw_plant("realistic", 7), draw_plant("realistic", 8)
    fields = ("mass_scale", "inertia_scale", "com_offset", "kp_scale", "kv_scale")
    fields += ("imu_angle_bias", "gyro_bias", "accel_bias")
    for f in fields:
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
        assert not np.allclose(getattr(a, f), getattr(c, f)), f
    assert a.friction == b.friction != c.friction
    for s in ("r", "l"):
        assert np.array_equal(a.ft_bias[s], b.ft_bias[s])
        assert not np.allclose(a.ft_bias[s], c.ft_bias[s])
    # harsh is realistic's draw at twice the deviations
    h = draw_plant("harsh", 7)
    assert np.allclose(h.mass_scale - 1, 2 * (a.mass_scale - 1), rtol=1e-12, atol=1e-15)
    assert np.allclose(h.gyro_bias, 2 * a.gyro_bias, rtol=1e-12)
    # the same seed in two simulators: the same sensor noise, sample for sample
    s1, s2 = Simulator(plant=a), Simulator(plant=b)
    for _ in range(3):
        r1, r2 = s1.read_sensors(), s2.read_sensors()
        assert np.array_equal(r1.q, r2.q) and np.array_equal(r1.ft["l"], r2.ft["l"])


def test_the_ideal_plant_is_the_nominal_simulator(q0) -> None:
    plain, ideal = Simulator(), Simulator(plant=draw_plant("ideal", 5))
    for arr in ("body_mass", "body_inertia", "body_ipos", "actuator_gainprm", "actuator_biasprm"):
        assert np.array_equal(getattr(plain.model, arr), getattr(ideal.model, arr)), arr
    assert np.array_equal(plain.model.geom_friction, ideal.model.geom_friction)
    assert ideal.latency == 0
    for sim in (plain, ideal):
        sim.reset(q0)
    for k in range(20):
        q = q0[7:] + 0.01 * np.sin(0.1 * k)
        for sim in (plain, ideal):
            sim.apply_command(q, np.full(24, 0.05), MODE_POSITION)
            sim.step()
        a, b = plain.read_sensors(), ideal.read_sensors()
        assert np.array_equal(a.q, b.q) and np.array_equal(a.ft["r"], b.ft["r"])
        assert np.array_equal(a.imu_quat, b.imu_quat) and np.array_equal(a.gyro, b.gyro)


# ------------------------------------------------------------------------------------- latency


@pytest.mark.parametrize("prof", [REALISTIC, HARSH, replace(IDEAL, name="lag3", latency_cycles=3)])
def test_a_command_reaches_the_servos_n_cycles_later(prof, q0) -> None:
    """MuJoCo's actuator ctrl of the delayed simulator at cycle k is the undelayed one's at k - N
    (joint rate feed-forward zero, so that ctrl depends on the commands alone)."""
    n = prof.latency_cycles
    late = Simulator(plant=draw_plant(prof, 2))
    now = Simulator()
    for sim in (late, now):
        sim.reset(q0)
    rng = np.random.default_rng(0)
    a = now.idx.actuators
    hold = now.data.ctrl[a].copy()
    ctrl_now, ctrl_late = [], []
    for _ in range(12):
        q = q0[7:] + rng.uniform(-1e-3, 1e-3, 24)
        for sim, out in ((now, ctrl_now), (late, ctrl_late)):
            sim.apply_command(q, np.zeros(24), MODE_POSITION)
            out.append(sim.data.ctrl[a].copy())
            sim.step()
    for k in range(12):
        expect = ctrl_now[k - n] if k >= n else hold  # before the first N: the initial posture
        assert np.array_equal(ctrl_late[k], expect), k
    assert not np.array_equal(ctrl_now[n], ctrl_now[0])  # the commands did change


def test_latency_keeps_the_joint_rate_feed_forward(q0) -> None:
    prof = replace(IDEAL, name="lag2", latency_cycles=2)
    late, now = Simulator(plant=draw_plant(prof, 0)), Simulator()
    for sim in (late, now):
        sim.reset(q0)
    a = now.idx.actuators
    seen_now, seen_late = [], []
    for k in range(6):
        qd = np.full(24, 0.1 * (k + 1))
        for sim, out in ((now, seen_now), (late, seen_late)):
            sim.apply_command(q0[7:], qd, MODE_POSITION)
            out.append(sim.data.ctrl[a].copy())
    for k in range(2, 6):
        assert np.array_equal(seen_late[k], seen_now[k - 2])


# -------------------------------------------------------------------------- noise and sensors


def _truth(sim: Simulator) -> dict:
    d, s = sim.data, sim.idx.sensor_slices
    return {
        "q": d.qpos[sim.idx.qpos_joints].copy(),
        "qd": d.qvel[sim.idx.qvel_joints].copy(),
        "ft": {
            x: -np.concatenate(
                [d.sensordata[s[f"{x}_ft_force"]], d.sensordata[s[f"{x}_ft_torque"]]]
            )
            for x in "rl"
        },
        "quat": d.sensordata[s["imu_quat"]].copy(),
        "gyro": d.sensordata[s["imu_gyro"]].copy(),
        "acc": d.sensordata[s["imu_acc"]].copy(),
    }


def _rotvec(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """The small rotation vector v with q_to = q_from * exp(v) (body frame)."""
    inv, rel = np.empty(4), np.empty(4)
    mujoco.mju_negQuat(inv, q_from)
    mujoco.mju_mulQuat(rel, inv, q_to)
    v = np.empty(3)
    mujoco.mju_quat2Vel(v, rel, 1.0)
    return v


def test_noise_and_bias_statistics_are_the_profiles(q0) -> None:
    p = draw_plant("realistic", 11)
    prof = p.profile
    sim = Simulator(plant=p)
    sim.reset(q0)
    tr = _truth(sim)
    n = 4000
    dq, dqd, dft, dang, dgyro, dacc = [], [], {"r": [], "l": []}, [], [], []
    for _ in range(n):
        s = sim.read_sensors()
        dq.append(s.q - tr["q"])
        dqd.append(s.qd - tr["qd"])
        for x in "rl":
            dft[x].append(s.ft[x] - tr["ft"][x])
        dang.append(_rotvec(tr["quat"], s.imu_quat))
        dgyro.append(s.gyro - tr["gyro"])
        dacc.append(s.accel - tr["acc"])

    def check(samples, std, bias, tol=0.05):
        x = np.asarray(samples)
        assert np.std(x, axis=0) == pytest.approx(np.full(x.shape[1], std), rel=tol)
        assert np.mean(x, axis=0) == pytest.approx(bias, abs=4 * std / np.sqrt(n) + 1e-12)

    check(dq, prof.joint_angle_noise, np.zeros(24))
    check(dqd, prof.joint_rate_noise, np.zeros(24))
    for x in "rl":
        ft = np.asarray(dft[x])
        check(ft[:, :3], prof.force_noise, p.ft_bias[x][:3])
        check(ft[:, 3:], prof.torque_noise, p.ft_bias[x][3:])
        assert np.abs(p.ft_bias[x][:3]).max() > 1.0  # a bias of the noise's size is there
    check(dgyro, prof.gyro_noise, p.gyro_bias)
    check(dacc, prof.accel_noise, p.accel_bias)
    # the orientation: a fixed misalignment then the noise, both small rotations
    check(dang, prof.imu_angle_noise, p.imu_angle_bias, tol=0.08)


def test_joint_readings_are_quantized_at_the_encoders_step(q0) -> None:
    for name, cpr in (("realistic", 2**19), ("harsh", 2**18)):
        sim = Simulator(plant=draw_plant(name, 1))
        sim.reset(q0)
        step = 2 * np.pi / cpr
        q = np.concatenate([sim.read_sensors().q for _ in range(50)])
        counts = q / step
        assert np.allclose(counts, np.round(counts), rtol=0, atol=1e-6), name
        diffs = np.diff(np.unique(np.round(counts)))
        assert diffs.min() == 1  # neighbouring counts occur: the step is the encoder's
    # quantization alone: within half a step of the truth, and not the truth itself
    enc = replace(IDEAL, name="enc", encoder_cpr=2**19)
    sim = Simulator(plant=draw_plant(enc, 0))
    sim.reset(q0)
    err = sim.read_sensors().q - sim.data.qpos[sim.idx.qpos_joints]
    step = 2 * np.pi / 2**19
    assert np.all(np.abs(err) <= step / 2 + 1e-15) and np.abs(err).max() > step / 10


# ------------------------------------------------------------------------------------ friction


def test_friction_is_set_on_the_floor_contacts(q0) -> None:
    p = draw_plant("realistic", 6)
    assert 0.6 <= p.friction <= 1.0 and p.friction != 1.0
    sim = Simulator(plant=p)
    m = sim.model
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert m.geom_friction[floor, 0] == p.friction
    sim.reset(q0)
    for _ in range(20):
        sim.apply_command(q0[7:], np.zeros(24), MODE_POSITION)
        sim.step()
    d = sim.data
    on_floor = [
        d.contact[i] for i in range(d.ncon) if floor in (d.contact[i].geom1, d.contact[i].geom2)
    ]
    assert len(on_floor) >= 4  # both soles stand
    for c in on_floor:
        assert c.friction[0] == pytest.approx(p.friction, rel=1e-12)
        assert c.dim == 3
    # the nominal solver parameters stay: only friction changed
    plain = Simulator()
    assert np.array_equal(m.geom_solref, plain.model.geom_solref)
    harsh = Simulator(plant=draw_plant("harsh", 6))
    assert harsh.model.geom_friction[floor, 0] == 0.5


def test_robot_obstacle_contacts_keep_their_friction() -> None:
    sim = Simulator(plant=draw_plant("harsh", 1))
    m = sim.model
    floored = set(sim.floor_contact_geoms())
    robot = set(sim.idx.robot_bodies.tolist())
    others = [g for g in range(m.ngeom) if g not in floored and int(m.geom_bodyid[g]) in robot]
    assert others  # the sole edges (obstacles only) keep 1.0
    assert np.all(m.geom_friction[others, 0] == 1.0)


# ----------------------------------------------------------------------------- scenario files

BASE = """\
name = "t"
[walk]
steps = 2
step_length = 0.2
step_time = 1.0
"""


def test_the_plant_table_is_read_and_written_back() -> None:
    sc = loads_scenario(BASE + '[plant]\nprofile = "realistic"\nseed = 7\n', "t.toml")
    assert sc.plant == PlantSpec("realistic", 7)
    assert parse_scenario(sc.to_dict()).plant == sc.plant
    # a table without a profile: the default profile
    assert loads_scenario(BASE + "[plant]\nseed = 3\n").plant == PlantSpec("realistic", 3)
    assert loads_scenario(BASE).plant is None and "plant" not in loads_scenario(BASE).to_dict()
    assert load_scenario("exp1").plant is None  # the built-ins run on the default plant


@pytest.mark.parametrize(
    "table, where, what",
    [
        ('profile = "rough"', "plant.profile", "must be one of ideal, realistic, harsh"),
        ("profile = 1", "plant.profile", "must be one of"),
        ("seed = -1", "plant.seed", "must be in [0, 2^63 - 1]"),
        ("seed = 1.5", "plant.seed", "must be an integer"),
        ("seed = true", "plant.seed", "must be an integer"),
        ("seed = 9223372036854775808", "plant.seed", "must be in"),
        ("sed = 1", "plant.sed", "unknown key (known: profile, seed)"),
    ],
)
def test_a_bad_plant_table_is_rejected_naming_the_key(table, where, what) -> None:
    with pytest.raises(ScenarioError) as e:
        loads_scenario(BASE + "[plant]\n" + table + "\n", "bad.toml")
    assert str(e.value).startswith(f"bad.toml: {where}: ") and what in str(e.value)


def test_plant_must_be_a_table() -> None:
    with pytest.raises(ScenarioError, match=r"bad.toml: plant: must be a table"):
        loads_scenario('plant = "realistic"\n' + BASE, "bad.toml")


def test_flags_override_the_scenarios_plant() -> None:
    sc = loads_scenario(BASE + '[plant]\nprofile = "harsh"\nseed = 7\n')
    assert resolve_plant(sc) == PlantSpec("harsh", 7)
    assert resolve_plant(sc, "realistic") == PlantSpec("realistic", 7)
    assert resolve_plant(sc, None, 2) == PlantSpec("harsh", 2)
    assert resolve_plant(loads_scenario(BASE)) == PlantSpec("realistic", 0)  # the default
    with pytest.raises(ScenarioError, match="plant: must be an integer >= 0|must be in"):
        resolve_plant(sc, None, -3)
    with pytest.raises(ScenarioError, match="must be one of"):
        resolve_plant(sc, "rough")


# ----------------------------------------------------------------------------- runs and report


def test_the_report_names_the_runs_plant(tmp_path) -> None:
    from deploy.lockstep import LockstepRun, RunOptions
    from deploy.report.build import build_report

    sc = loads_scenario(BASE + '[plant]\nprofile = "harsh"\nseed = 9\n')
    out = tmp_path / "a.mcap"
    run = LockstepRun(RunOptions(sc, duration=0.1, record=out))  # the scenario's plant
    assert (run.plant.name, run.plant.seed, run.host.sim.latency) == ("harsh", 9, 2)
    run.run()
    assert build_report(out)["plant"] == {"profile": "harsh", "seed": 9}
    out2 = tmp_path / "b.mcap"
    run = LockstepRun(RunOptions(sc, duration=0.1, record=out2, plant="realistic", plant_seed=4))
    assert run.host.sim.plant is run.plant and run.plant.friction != 1.0
    run.run()
    assert build_report(out2)["plant"] == {"profile": "realistic", "seed": 4}


def test_lola_launch_rejects_a_bad_plant_seed(capsys) -> None:
    from deploy.cli import main

    assert main(["launch", "flat", "--mode", "lockstep", "--plant-seed", "-2"]) == 2
    assert "plant: must be in" in capsys.readouterr().err


def test_the_launcher_passes_the_plant_to_the_simhost_and_the_recording(tmp_path) -> None:
    import shutil

    from deploy.launch import Launcher, LaunchOptions

    opts = LaunchOptions("flat", "flat", "lockstep", 1.0, tmp_path / "r.mcap")
    launcher = Launcher(replace(opts, plant="harsh", plant_seed=3))
    spawned = {}
    launcher._spawn = lambda role, module, *args, **kw: spawned.setdefault(role, args)
    try:
        launcher._start_children()
    finally:
        shutil.rmtree(launcher.run_dir, ignore_errors=True)
    sim = list(spawned["simhost"])
    assert sim[sim.index("--plant") + 1] == "harsh" and sim[sim.index("--plant-seed") + 1] == "3"
    assert {"plant=harsh", "plant_seed=3"} <= set(spawned["recorder"])


def test_the_simhost_process_takes_the_plant_flags(monkeypatch) -> None:
    import simhost.main as sm

    seen = {}

    class Stub:
        def __init__(self, args) -> None:
            seen.update(vars(args))

        def run(self) -> int:
            return 0

        def close(self, *a) -> None:
            pass

    monkeypatch.setattr(sm, "SimProcess", Stub)
    argv = ["--run-dir", "/tmp/x", "--run-id", "i", "--plant", "realistic", "--plant-seed", "5"]
    assert sm.main(argv) == 0
    assert (seen["plant"], seen["plant_seed"]) == ("realistic", 5)
    with pytest.raises(SystemExit):
        sm.main([*argv[:4], "--plant", "rough"])
