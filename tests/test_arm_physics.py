"""Physics of the arm plant on every bundled robot: task-space tracking, contact torques,
static presses, model error, validation."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from robot_safety.config import ModelErrorConfig, build_config
from robot_safety.errors import ConfigError, ScenarioError
from robot_safety.plants.arm import ArmPlant, perturbed_model
from robot_safety.robot import ROBOTS, load_arm, load_panda_arm

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
ZERO_ERROR = {name: 0.0 for name in ModelErrorConfig.__dataclass_fields__}
TILTED = [0.3, 0.0, 1.0]


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def make_plant(extra: dict[str, Any] | None = None, *, exact: bool = True,
               robot: str = "panda") -> ArmPlant:
    data: dict[str, Any] = {"plant": "arm", "arm": {"robot": robot}}
    if exact:
        data["arm"]["model_error"] = dict(ZERO_ERROR)
    plant = ArmPlant(build_config(_merge(data, extra or {})))
    plant.reset(np.random.default_rng(1))
    return plant


# kinova has continuous joints (nq != nv): its configuration moves by pin.integrate
@pytest.fixture(scope="module", params=list(ROBOTS))
def robot(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture(scope="module")
def arm(robot: str) -> tuple[pin.Model, pin.Data, int]:
    loaded = load_arm(robot)
    return loaded.model, loaded.model.createData(), loaded.frame_id(ROBOTS[robot].frame)


def tcp_pose(arm: tuple[pin.Model, pin.Data, int], q: np.ndarray) -> pin.SE3:
    model, data, fid = arm
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[fid].copy()


def press(plant: ArmPlant, u: float, seconds: float) -> None:
    for _ in range(round(seconds / plant.dt)):
        plant.step(u)


# ----------------------------------------------------------------------------- 1. free space


def test_free_space_task_acceleration_is_exact(robot: str,
                                               arm: tuple[pin.Model, pin.Data, int]) -> None:
    model, data, fid = arm
    cfg = build_config({"plant": "arm", "arm": {"robot": robot, "model_error": ZERO_ERROR,
                                                 "plane": {"gap": 0.1}}})
    plant = ArmPlant(cfg)
    plant.reset(np.random.default_rng(1))
    kp, kd = cfg.arm.kp_pose, cfg.arm.kd_pose
    n = plant.constants()["normal"]
    p_tangent = np.eye(3) - np.outer(n, n)
    start = tcp_pose(arm, plant.extras()["q"])
    u = 4.0
    y = u / plant.mass  # no contact, no force noise: f_meas = 0
    normal_errors, task_errors = [], []
    for _ in range(150):
        before = plant.extras()
        plant.step(u)
        after = plant.extras()
        qdd = (after["v"] - before["v"]) / plant.dt  # the ABA acceleration of the step
        pin.forwardKinematics(model, data, before["q"], before["v"], qdd)
        pin.updateFramePlacements(model, data)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        twist = pin.getFrameVelocity(model, data, fid, LWA).vector
        pose = data.oMf[fid]
        # The commanded 6-D task acceleration, evaluated independently on the true state.
        a_lin = -y * n + p_tangent @ (kp * (start.translation - pose.translation)
                                      - kd * twist[:3])
        a_ang = kp * pin.log3(start.rotation @ pose.rotation.T) - kd * twist[3:]
        normal_errors.append(abs(-acc[:3] @ n - y) / y)
        task_errors.append(np.linalg.norm(acc - np.concatenate([a_lin, a_ang])) / y)
    assert max(normal_errors) < 1e-6
    assert max(task_errors) < 1e-6
    assert plant.true_state().x < 0.0 and plant.true_state().f == 0.0
    # The other axes stay put while the TCP has moved ~2.2 cm along -n.
    end = tcp_pose(arm, plant.extras()["q"])
    dp = end.translation - start.translation
    assert -dp @ n == pytest.approx(0.5 * y * 0.15**2, rel=0.02)
    assert np.linalg.norm(dp - (dp @ n) * n) < 1e-5
    assert np.linalg.norm(pin.log3(start.rotation.T @ end.rotation)) < 1e-6
    # Exact model, no noise: the controller's view is the true one. The two come from other
    # Pinocchio routines on the same model (forward kinematics, frame velocity against the
    # Jacobian times v): within a few gamma_nv of |p| ~ 1 m and |J| |v|, i.e. ~1e-15
    meas, true = plant.measured(), plant.true_state()
    assert meas.x == pytest.approx(true.x, abs=1e-12)
    assert meas.xdot == pytest.approx(true.xdot, abs=1e-12)


# ----------------------------------------------------------------------------- 2. wrench map


def test_tcp_force_maps_to_jacobian_transpose(robot: str,
                                              arm: tuple[pin.Model, pin.Data, int]) -> None:
    model, data, fid = arm
    plant = make_plant(robot=robot)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = pin.randomConfiguration(model)
        force_in_world = rng.normal(size=3) * 10.0
        tau = plant.joint_torques_from_tcp_force(q, force_in_world)
        # Independent 1: LOCAL Jacobian with the force rotated into the TCP frame.
        pin.computeJointJacobians(model, data, q)
        jac_local = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)
        rot = data.oMf[fid].rotation
        # J_lwa^T F against J_local^T (R^T F): sums of a few products of |J| ~ 1 m and |F| ~
        # 20 N in two orders, within ~2 gamma_6 |J| |R| |F| ~ 1e-14 N m
        np.testing.assert_allclose(tau, jac_local[:3].T @ (rot.T @ force_in_world),
                                   atol=1e-10)
        # Independent 2: virtual work tau . dq = F . dp (central differences of FK).
        for j in range(model.nv):
            dq = np.zeros(model.nv)
            dq[j] = 1e-6
            dp = (tcp_pose(arm, pin.integrate(model, q, dq)).translation
                  - tcp_pose(arm, pin.integrate(model, q, -dq)).translation) / 2
            # truncation |d^3 p / dq^3| dq^3 ~ 1e-18 m, round-off of two ~1 m positions ~2e-16
            # m, times |F| ~ 20 N: ~1e-14 J against 1e-11
            assert tau[j] * 1e-6 == pytest.approx(force_in_world @ dp, abs=1e-11)


def test_plant_applies_contact_force_through_dynamics(
        robot: str, arm: tuple[pin.Model, pin.Data, int]) -> None:
    model, data, fid = arm
    plant = make_plant(robot=robot)
    press(plant, 5.0, 0.3)
    assert plant.true_state().f < -1.0  # in contact
    n = plant.constants()["normal"]
    for _ in range(3):
        before, f_c = plant.extras(), plant.true_state().f
        plant.step(5.0)
        after = plant.extras()
        pin.computeJointJacobians(model, data, before["q"])
        jac_local = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)
        force_in_tcp = data.oMf[fid].rotation.T @ (-f_c * n)
        qdd = pin.aba(model, data, before["q"], before["v"],
                      plant.applied()["tau"] + jac_local[:3].T @ force_in_tcp)
        np.testing.assert_allclose((after["v"] - before["v"]) / plant.dt, qdd,
                                   rtol=1e-7, atol=1e-7)


# ----------------------------------------------------------------------------- 3. static press

# Damping chosen for a damping ratio ~0.5 at the equilibrium with m_d = 2 kg so the press
# settles well within the simulated time: KV b = 2*0.5*sqrt(k m_d) = 45; HC (k = 1080,
# n = 1.2, u = 6 N: x* = 13.2 mm, k_eff = n k x*^(n-1) = 545 N/m) needs b x*^n = b u / k
# ~ 33 N s/m, i.e. b = 6000.
PRESS_LAWS = {
    "kelvin_voigt": {"law": "kelvin_voigt", "k": 1000.0, "b": 45.0, "n": 1.0},
    "hunt_crossley": {"law": "hunt_crossley", "k": 1080.0, "b": 6000.0, "n": 1.2},
}


@pytest.mark.parametrize("law", list(PRESS_LAWS))
def test_static_press_settles_at_commanded_force(law: str, robot: str) -> None:
    true = PRESS_LAWS[law]
    plant = make_plant({"contact": {"true": true}}, robot=robot)
    u = 6.0
    press(plant, u, 2.5)
    state = plant.true_state()
    # Equilibrium of m_d xddot = u + f_c: f_c = -u. The residual transient is
    # u exp(-zeta omega t) < 1e-6 N at t = 2.5 s; the damped task solve leaks ~1e-7 relative.
    assert state.f == pytest.approx(-u, abs=1e-4)
    assert state.x == pytest.approx((u / true["k"]) ** (1.0 / true["n"]), rel=1e-4)
    assert abs(state.xdot) < 1e-6
    assert plant.counters() == {"torque_saturated_steps": 0, "velocity_limit_steps": 0,
                                "position_limit_steps": 0, "sensor_faults": 0}


# ----------------------------------------------------------------------------- 4. model error


def _pose_errors(plant: ArmPlant, arm: tuple[pin.Model, pin.Data, int], u: float,
                 seconds: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Peak tangential/rotational error of the held axes and the final (p_ref - p, log R)."""
    n = plant.constants()["normal"]
    start = tcp_pose(arm, plant.extras()["q"])
    dp_max = drot_max = 0.0
    for _ in range(round(seconds / plant.dt)):
        plant.step(u)
        pose = tcp_pose(arm, plant.extras()["q"])
        e_p = start.translation - pose.translation
        e_rot = pin.log3(start.rotation @ pose.rotation.T)
        dp_max = max(dp_max, float(np.linalg.norm(e_p - (e_p @ n) * n)))
        drot_max = max(drot_max, float(np.linalg.norm(e_rot)))
    return dp_max, drot_max, e_p - (e_p @ n) * n, e_rot


def test_model_error_gives_bounded_pose_error() -> None:
    loaded = load_panda_arm()
    arm = (loaded.model, loaded.model.createData(), loaded.frame_id("panda_hand_tcp"))
    # The Panda's observed bounds. Default model error: inertial errors, unmodelled friction
    # and sensor noise.
    plant = make_plant({"contact": {"true": PRESS_LAWS["kelvin_voigt"]}}, exact=False)
    dp_max, drot_max, _, _ = _pose_errors(plant, arm, 6.0, 1.5)
    # Observed ~2.2 mm / 11 mrad peak (static part ~1.3 mm / 5.5 mrad, see the next test, plus
    # the friction-driven impact transient); bound: about twice that.
    assert 1e-4 < dp_max < 5e-3
    assert 1e-3 < drot_max < 2.5e-2
    assert plant.counters()["torque_saturated_steps"] == 0


def test_model_error_static_pose_error_matches_gravity_mismatch(
        robot: str, arm: tuple[pin.Model, pin.Data, int]) -> None:
    # At rest the inner loop realises qdd_cmd = M_hat^-1 (g - g_hat), so the 6-D task PD settles
    # where its acceleration equals da = J M_hat^-1 (g - g_hat): e = da / kp on the 5 held axes
    # and y = -n . da on the normal, i.e. f_c = -u - m_d n . da. Friction off (its smoothed
    # Coulomb term makes the approach a slow creep); inertial errors and noise on.
    no_friction = {"viscous_friction": 0.0, "coulomb_friction": 0.0}
    cfg = build_config({"plant": "arm", "contact": {"true": PRESS_LAWS["kelvin_voigt"]},
                        "arm": {"robot": robot, "model_error": no_friction}})
    plant = ArmPlant(cfg)
    plant.reset(np.random.default_rng(2))
    u, kp = 6.0, cfg.arm.kp_pose
    _, _, e_p_tangent, e_rot = _pose_errors(plant, arm, u, 1.5)
    model, data, fid = arm
    model_hat = perturbed_model(model, cfg.arm.model_error,
                                np.random.default_rng(cfg.arm.model_error_seed))
    data_hat = model_hat.createData()
    q = plant.extras()["q"]
    g_err = (pin.computeGeneralizedGravity(model, data, q)
             - pin.computeGeneralizedGravity(model_hat, data_hat, q))
    m_hat = pin.crba(model_hat, data_hat, q)
    m_hat = np.triu(m_hat) + np.triu(m_hat, 1).T
    pin.computeJointJacobians(model, data, q)
    da = pin.getFrameJacobian(model, data, fid, LWA) @ np.linalg.solve(m_hat, g_err)
    n = plant.constants()["normal"]
    e_p_predicted = (da[:3] - (da[:3] @ n) * n) / kp
    assert np.linalg.norm(e_p_predicted) > 1e-4  # the error is real, not numerical
    np.testing.assert_allclose(e_p_tangent, e_p_predicted,
                               atol=0.02 * np.linalg.norm(e_p_predicted))
    np.testing.assert_allclose(e_rot, da[3:] / kp, atol=0.02 * np.linalg.norm(da[3:] / kp))
    # Force: 0.02 N sensor noise enters y directly; 0.02 N tolerance.
    assert plant.true_state().f == pytest.approx(-u - plant.mass * (n @ da[:3]), abs=0.02)


def test_zero_model_error_is_exact_and_default_is_physical() -> None:
    model = load_panda_arm().model
    exact = perturbed_model(model, ModelErrorConfig(**ZERO_ERROR), np.random.default_rng(7))
    wrong = perturbed_model(model, ModelErrorConfig(), np.random.default_rng(7))
    for i in range(1, model.njoints):
        ref, same, other = model.inertias[i], exact.inertias[i], wrong.inertias[i]
        assert same.mass == ref.mass
        np.testing.assert_array_equal(same.lever, ref.lever)
        np.testing.assert_array_equal(same.inertia, ref.inertia)
        assert other.mass > 0.0 and other.mass != ref.mass
        np.testing.assert_array_equal(other.inertia, other.inertia.T)
        assert np.linalg.eigvalsh(other.inertia).min() > 0.0
    assert model.inertias[1].mass == load_panda_arm().model.inertias[1].mass  # not mutated


# ----------------------------------------------------------------------------- 5. tilted plane


def test_tilted_plane_presses_along_its_normal(robot: str,
                                               arm: tuple[pin.Model, pin.Data, int]) -> None:
    true = PRESS_LAWS["kelvin_voigt"]
    plant = make_plant({"contact": {"true": true}, "arm": {"plane": {"normal": TILTED}}},
                       robot=robot)
    n = plant.constants()["normal"]
    np.testing.assert_allclose(n, np.array(TILTED) / np.linalg.norm(TILTED))
    start = tcp_pose(arm, plant.extras()["q"])
    u = 6.0
    press(plant, u, 2.5)
    assert plant.true_state().f == pytest.approx(-u, abs=1e-4)
    # Recover the world force on the TCP from the arm's own dynamics over one step:
    # tau_ext = RNEA(q, v, qdd) - tau = J_lin^T F (no friction), solved for F by least squares.
    model, data, fid = arm
    before = plant.extras()
    plant.step(u)
    after = plant.extras()
    qdd = (after["v"] - before["v"]) / plant.dt
    tau_ext = pin.rnea(model, data, before["q"], before["v"], qdd) - plant.applied()["tau"]
    pin.computeJointJacobians(model, data, before["q"])
    jac_lin = pin.getFrameJacobian(model, data, fid, LWA)[:3]
    force, *_ = np.linalg.lstsq(jac_lin.T, tau_ext, rcond=None)
    np.testing.assert_allclose(jac_lin.T @ force, tau_ext, atol=1e-8)  # a pure TCP force
    assert np.linalg.norm(np.cross(force, n)) < 1e-6 * u
    assert force @ n == pytest.approx(u, abs=1e-4)
    assert abs(force[0]) > 1.0  # the tilt is real: not the vertical force of a flat plane
    np.testing.assert_allclose(plant.contact_force_in_world(), force, atol=1e-6)
    # The TCP moved along -n by gap + x*, not vertically.
    dp = tcp_pose(arm, before["q"]).translation - start.translation
    np.testing.assert_allclose(dp, -(0.002 + u / true["k"]) * n, atol=1e-6)


# ----------------------------------------------------------------------------- 6. validation


def test_unknown_frame_is_config_error() -> None:
    with pytest.raises(ConfigError, match=r"arm\.frame.*panda_hand_tcpp"):
        ArmPlant(build_config({"plant": "arm", "arm": {"frame": "panda_hand_tcpp"}}))


def test_start_in_surface_is_scenario_error() -> None:
    cfg = build_config({"plant": "arm", "arm": {"plane": {"point": [0.0, 0.0, 0.01]}}})
    with pytest.raises(ScenarioError, match=r"8\.000 mm.*arm\.plane\.gap.*arm\.plane\.point"):
        ArmPlant(cfg)


def test_start_posture_outside_limits_is_config_error() -> None:
    q0 = [0.0, 0.2, 0.0, 0.5, 0.0, 2.4, 0.785]  # joint 4 upper limit is -0.0698 rad
    with pytest.raises(ConfigError, match=r"arm\.q0\[3\] \(panda_joint4\)"):
        ArmPlant(build_config({"plant": "arm", "arm": {"q0": q0}}))
    with pytest.raises(ConfigError, match=r"arm\.q0: expected 6 values .* got 7"):
        ArmPlant(build_config({"plant": "arm", "arm": {"robot": "ur5", "q0": q0}}))


def test_robot_names_and_unregistered_robots_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"arm\.robot: unknown robot 'ur55'.*ur5"):
        ArmPlant(build_config({"plant": "arm", "arm": {"robot": "ur55"}}))
    # An example-robot-data robot without a bundled spec needs its frame; inverse kinematics
    # finds the posture (tool axis along the inward normal).
    with pytest.raises(ConfigError, match=r"arm\.frame: arm\.robot 'ur10' has no bundled spec"):
        ArmPlant(build_config({"plant": "arm", "arm": {"robot": "ur10"}}))
    found = ArmPlant(build_config({"plant": "arm", "arm": {"robot": "ur10", "frame": "tool0"}}))
    np.testing.assert_allclose(tcp_pose((found.arm.model, found.arm.model.createData(),
                                         found.arm.frame_id("tool0")), found._q0).rotation[:, 2],
                               [0.0, 0.0, -1.0], atol=1e-9)
    plant = ArmPlant(build_config({"plant": "arm", "arm": {
        "robot": "ur10", "frame": "tool0", "q0": list(ROBOTS["ur5"].q0)}}))
    assert plant.arm.joint_names == load_arm("ur5").joint_names
    with pytest.raises(ConfigError, match=r"arm\.locked_joints: .* no joint 'elbow'"):
        ArmPlant(build_config({"plant": "arm", "arm": {"robot": "ur5",
                                                         "locked_joints": ["elbow"]}}))


def test_a_user_urdf_is_an_arm(tmp_path) -> None:
    # The UR5's URDF file loaded as a user's robot: its meshes are package://example-robot-data/
    # paths, found through the folder that holds example-robot-data.
    from pathlib import Path

    from example_robot_data.robots_loader import getModelPath

    robots = Path(getModelPath("ur_description/urdf/ur5_robot.urdf")).resolve()
    urdf = str(robots / "ur_description" / "urdf" / "ur5_robot.urdf")
    base = str(robots.parent.parent)
    cfg = build_config({"plant": "arm", "arm": {
        "urdf": urdf, "package_dirs": [str(base)], "frame": "tool0",
        "q0": list(ROBOTS["ur5"].q0), "model_error": ZERO_ERROR}})
    plant = ArmPlant(cfg)
    reference = make_plant(robot="ur5")
    # the same URDF through the same parser: the same model, the same floats (1e-12 m admits
    # round-off of a ~1 m position only)
    np.testing.assert_allclose(plant.extras()["p_tcp"], reference.extras()["p_tcp"], atol=1e-12)
    assert str(plant.constants()["urdf"]) == urdf
    assert plant.arm.visual_model.ngeoms == reference.arm.visual_model.ngeoms
    with pytest.raises(ConfigError, match=r"arm\.urdf: '.*nope\.urdf' is not a file"):
        ArmPlant(build_config({"plant": "arm", "arm": {"urdf": str(tmp_path / "nope.urdf"),
                                                         "frame": "tool0", "q0": [0.0] * 6}}))


def test_version_0_1_configs_still_load() -> None:
    old = build_config({"plant": "panda", "panda": {"plane": {"gap": 0.01}}})
    assert old.plant == "arm" and old.arm.robot == "panda" and old.arm.plane.gap == 0.01


# ----------------------------------------------------------------------------- bookkeeping


def test_reset_replays_the_same_episode() -> None:
    plant = make_plant(exact=False)
    runs = []
    for _ in range(2):
        plant.reset(np.random.default_rng(11))
        press(plant, 6.0, 0.2)  # contact starts at ~37 ms
        runs.append((plant.measured(), plant.extras()["q"]))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_torque_saturation_is_counted_and_clipped() -> None:
    plant = make_plant({"arm": {"plane": {"gap": 0.1}}})
    plant.step(2000.0)  # 1000 m/s^2 along -n: far beyond the effort limits
    tau_max = load_panda_arm().model.effortLimit
    assert plant.counters()["torque_saturated_steps"] == 1
    assert np.all(np.abs(plant.applied()["tau"]) <= tau_max)
    assert np.any(np.isclose(np.abs(plant.applied()["tau"]), tau_max))


# ----------------------------------------------------------------------------- continuous joints


def test_continuous_joints_take_the_shortest_turn_and_have_no_stops() -> None:
    from robot_safety.plants.arm_controller import ArmController
    from robot_safety.plants.arm_world import JointStops
    from robot_safety.robot import configuration_from_angles, is_continuous

    arm = load_arm("kinova")
    model = arm.model
    continuous = [j - 1 for j in range(1, model.njoints) if is_continuous(model, j)]
    assert continuous == [0, 3, 5]
    angles0 = np.array([3.1, 2.5, 3.0, 3.1, 3.0, 3.1])
    q0 = configuration_from_angles(model, angles0)
    ctrl = ArmController(model, arm.frame_id("j2s6s200_tool"), axis_mass=2.0, kp_pose=400.0,
                         kd_pose=40.0, kp_posture=25.0, kd_posture=10.0, q_posture=q0,
                         normal_in_world=np.array([0.0, 0.0, 1.0]), p_ref_in_world=np.zeros(3),
                         R_ref_in_world=np.eye(3))
    angles = angles0.copy()
    angles[continuous] = -3.1  # 0.083 rad past pi: the short way round, not 6.2 rad
    q = configuration_from_angles(model, angles)
    ctrl.observe(q, np.zeros(6), np.concatenate([q, np.zeros(6)]))
    qdd = ctrl.posture_acceleration()
    np.testing.assert_allclose(qdd[continuous], 25.0 * (6.2 - 2 * np.pi), atol=1e-9)
    np.testing.assert_allclose(np.delete(qdd, continuous), 0.0, atol=1e-12)
    # stops: a bounded joint past its range is put back and stopped; continuous joints turn on
    stops = JointStops(model)
    lower = np.array(model.lowerPositionLimit)
    angles = angles0.copy()
    angles[1] = lower[2] - 0.1  # joint 2 (nq index 2) below its range
    q = configuration_from_angles(model, angles)
    v = np.full(6, -1.0)
    q2, v2, on = stops.apply(q, v)
    assert on
    assert q2[2] == lower[2] and v2[1] == 0.0
    np.testing.assert_array_equal(np.delete(v2, 1), -1.0)
    np.testing.assert_array_equal(np.delete(q2, 2), np.delete(q, 2))


def test_kinova_presses_in_the_closed_loop() -> None:
    from robot_safety.sim import run_filter

    cfg = build_config({"plant": "arm", "arm": {"robot": "kinova"},
                        "sim": {"duration": 1.5}, "filter": {"barrier": "force_bound"}})
    run = run_filter(cfg, "cbf")
    traj = run.final.trajectory
    assert run.final.stop_reason == "horizon"
    assert traj.signals["q"].shape == (1500, 9)  # nq = 9 for nv = 6: three (cos, sin) pairs
    assert np.min(traj.f_true) < -7.0 and np.all(traj.f_true > cfg.f_limit - 0.05)
