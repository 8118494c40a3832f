"""The MuJoCo plant: configs, the wrist F/T sensor in the loop, closed-loop presses and wipes,
paths on workpieces, replays, and the cross-check against the own arm plant."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
pytest.importorskip("mujoco")
pin = pytest.importorskip("pinocchio")

from robot_safety.config import bundled_configs, load_config  # noqa: E402
from robot_safety.errors import ConfigError, ScenarioError  # noqa: E402
from robot_safety.paths import ArcPath, LinePath, SpeedProfile, lift_to_offset  # noqa: E402
from robot_safety.plants import make_plant  # noqa: E402
from robot_safety.plants.arm_sensors import WristForceTorqueCompensation  # noqa: E402
from robot_safety.plants.mujoco import MujocoPlant, turn_at_most, turn_tool_axis  # noqa: E402
from robot_safety.sim import run_filter  # noqa: E402
from robot_safety.workpiece import (  # noqa: E402
    Assembly,
    Box,
    Cylinder,
    Plane,
    Sphere,
    rotation_from_rpy,
    workpiece_arrays,
    workpieces_from_arrays,
)

MUJOCO_CONFIGS = sorted(name for name, path in bundled_configs().items()
                        if 'plant = "mujoco"' in path.read_text(encoding="utf-8"))
NOISE_FREE = ["arm.model_error.force_noise_std=0.0", "arm.model_error.q_noise_std=0.0",
              "arm.model_error.v_noise_std=0.0"]


def test_the_bundled_mujoco_scenarios_exist_and_build() -> None:
    assert {"panda_mj_press", "panda_mj_wipe", "panda_mj_cylinder", "ur5_mj_wipe",
            "surfaces_mujoco"} <= set(MUJOCO_CONFIGS)
    for name in MUJOCO_CONFIGS:
        cfg = load_config(name)
        plant = make_plant(cfg)
        assert isinstance(plant, MujocoPlant) and cfg.plant == "mujoco"
        # out of contact at the start, the tool above the believed surface by the gap
        assert plant.true_state().x < 0.0 and plant.true_state().f == 0.0
        assert plant.measured().x == pytest.approx(-cfg.mujoco.start_gap, abs=5e-4)
        assert cfg.filter.barrier == "force_bound"


def test_config_errors_name_their_keys() -> None:
    with pytest.raises(ConfigError, match=r"contact\.true\.law: 'hunt_crossley' does not apply"):
        make_plant(load_config("panda_mj_press", ["contact.true.law=\"hunt_crossley\"",
                                                  "contact.true.n=1.2"]))
    with pytest.raises(ConfigError, match=r"mujoco\.tool\.shape: a 'disc' tool with mujoco\.box"):
        make_plant(load_config("panda_mj_wipe", ["mujoco.tool.shape=\"disc\""]))
    with pytest.raises(ConfigError, match=r"mujoco: no workpiece"):
        make_plant(load_config("panda_mj_press", ["mujoco.plane.enabled=false"]))
    with pytest.raises(ConfigError, match=r"arm\.plane: does not apply to plant = 'mujoco'"):
        load_config("panda_mj_press", ["arm.plane.gap=0.01"])
    with pytest.raises(ConfigError, match=r"\[mujoco\] section applies to plant = 'mujoco'"):
        load_config("panda_case2", ["mujoco.friction=0.5"])
    with pytest.raises(ConfigError, match=r"mujoco\.substeps"):
        make_plant(load_config("panda_mj_press", ["contact.true.k=1e8"]))
    with pytest.raises(ScenarioError, match=r"inside the TRUE surface"):
        make_plant(load_config("panda_mj_press", ["contact.surface_offset=0.006"]))


# ------------------------------------------------------------------------- the wrist F/T sensor


def test_wrist_compensation_recovers_the_contact_force_exactly() -> None:
    """Synthetic readings F_s = R^T (m (a - g) - F_c) + b: the compensation returns F_c."""
    rng = np.random.default_rng(3)
    m, g = 0.35, np.array([0.0, 0.0, -9.81])
    bias = rng.normal(size=3)
    comp = WristForceTorqueCompensation(m)
    R0 = pin.exp3(rng.normal(size=3))
    comp.tare(R0.T @ (-m * g) + bias, R0)
    for _ in range(20):
        R = pin.exp3(rng.normal(size=3))
        a, f_contact, n = rng.normal(size=3), rng.normal(scale=5.0, size=3), rng.normal(size=3)
        n /= np.linalg.norm(n)
        reading = R.T @ (m * (a - g) - f_contact) + bias
        np.testing.assert_allclose(comp.contact_force_in_world(reading, R, a), f_contact,
                                   atol=1e-12)
        assert comp.normal_force(reading, R, a, n) == pytest.approx(-n @ f_contact, abs=1e-12)


def test_wrist_compensation_recovers_the_contacts_torque_about_the_ball_exactly() -> None:
    """Synthetic readings of a tool whose mass sits at the ball's centre ``c``: the flange's
    torque about the sensor ``tau_s = -tau_c - (s - c) x F_flange`` (the moment balance about
    ``c``), with offsets on force and torque, taken out by the tare at rest in free space."""
    rng = np.random.default_rng(4)
    m, g = 0.2, np.array([0.0, 0.0, -9.81])
    lever = np.array([0.0, 0.0, -0.01])  # s - c in the sensor's axes
    b_f, b_t = rng.normal(size=3), rng.normal(scale=0.1, size=3)
    comp = WristForceTorqueCompensation(m)
    R0 = pin.exp3(rng.normal(size=3))
    flange0 = R0.T @ (-m * g)
    comp.tare(flange0 + b_f, R0, -np.cross(lever, flange0) + b_t, lever)
    for _ in range(20):
        R = pin.exp3(rng.normal(size=3))
        a, f_c, tau_c = rng.normal(size=3), rng.normal(scale=5.0, size=3), rng.normal(size=3)
        flange = R.T @ (m * (a - g) - f_c)  # in the sensor's axes
        tau_s = R.T @ (-tau_c) - np.cross(lever, flange)
        got = comp.contact_torque_in_world(flange + b_f, tau_s + b_t, R, lever)
        np.testing.assert_allclose(got, tau_c, atol=1e-12)


def test_the_wrist_sensor_is_tared_in_free_space_and_reads_the_press() -> None:
    """The loop's measured force is the tared, compensated F/T reading on the believed normal."""
    cfg = load_config("panda_mj_press", [*NOISE_FREE, "mujoco.tool.mass=0.5"])
    plant = make_plant(cfg)
    assert plant.measured().f == 0.0  # tared at the first sample: at rest in free space
    raw = plant.world.ft_force()
    assert np.linalg.norm(raw) == pytest.approx(0.5 * 9.81, rel=1e-9)  # the tool's weight
    free, press = [], []
    for k in range(2500):
        plant.step(6.0)  # approach, impact, then a static press at ~ -6 N
        f_true, f_meas = plant.true_state().f, plant.measured().f
        (free if f_true == 0.0 else press).append((k, f_true, f_meas))
    # free space: the weight's turn and the tool's inertia compensated to millinewtons
    assert max(abs(f) for _, _, f in free) < 0.02
    static = [(ft, fm) for k, ft, fm in press if k > 2000]
    # -u plus the controller's model error m_d n . da (its gravity and the unknown armature)
    assert static[-1][0] == pytest.approx(-6.0, abs=1.5)
    assert max(abs(fm - ft) for ft, fm in static) < 2e-3
    assert plant.extras()["f_wrist"] == pytest.approx(plant.measured().f)


def test_sensor_keys_apply_to_the_wrist_reading() -> None:
    """f_meas = the compensated wrist reading, delayed (sensor.*) and biased (faults.*)."""
    plant = make_plant(load_config("panda_mj_press", [*NOISE_FREE, "faults.force_bias_N=0.5",
                                                      "sensor.force_delay_steps=3"]))
    wrist, meas = [], []
    for _ in range(400):
        plant.step(5.0)
        wrist.append(plant.extras()["f_wrist"])
        meas.append(plant.measured().f)
    assert min(wrist) < -3.0
    np.testing.assert_allclose(np.array(meas[3:]), np.array(wrist[:-3]) + 0.5, atol=1e-12)


# ------------------------------------------------------------------------- closed loops


@pytest.fixture(scope="module")
def press_run():
    cfg = load_config("panda_mj_press", ["sim.duration=1.5"])
    return cfg, run_filter(cfg, "cbf")


def test_a_short_closed_loop_press_is_safe_and_its_true_force_is_the_engines(press_run) -> None:
    cfg, run = press_run
    traj = run.final.trajectory
    assert run.final.stop_reason == "horizon"
    assert np.min(traj.f_true) < -7.0  # it pressed to near the limit
    assert np.all(traj.f_true >= cfg.f_limit - 0.05)
    # the TRUE force is the engine's: re-run the plant open loop on the applied torques
    plant = make_plant(cfg)
    plant.reset(np.random.default_rng([cfg.seed, 0]))
    for k in range(200):
        assert plant.true_state().f == traj.f_true[k]
        assert plant.world.mujoco.normal_force().force == -traj.f_true[k]
        plant.world.step(traj.signals["tau"][k])
    assert traj.signals["contacts"].max() == 1


def test_a_wipe_tracks_its_path_across_the_plane() -> None:
    cfg = load_config("panda_mj_wipe", ["sim.duration=3.0", "mujoco.box.enabled=false",
                                        "mujoco.path.start_time=1.5",
                                        "mujoco.path.end=[0.5, 0.0, 0.15]"])
    run = run_filter(cfg, "none")
    traj, counters = run.final.trajectory, run.final.counters
    moving = traj.t >= 1.5
    assert np.all(traj.signals["contacts"][moving] == 1)  # pressed all along
    distance = traj.signals["p_tcp"][moving][-1, 1] - traj.signals["p_tcp"][moving][0, 1]
    assert distance > 0.06  # it moved 8 cm along y (less the lag)
    # the tangential error: the controller's model error (~1.6 mm static), the unknown joint
    # friction and armature (~0.6 mm) and the surface's friction (mu f_n = 0.5 x 12 N against
    # the task stiffness, ~2 mm): millimetres (measured 5.1 mm RMS, 5.6 mm max)
    assert 1000 < counters["path_error_rms_um"] < 7000
    assert counters["path_error_max_um"] < 9000
    # over the steps the path was under way (the reference moves from t = 1.5 s on)
    assert counters["path_error_steps"] == pytest.approx(int(np.sum(moving)), abs=2)
    assert counters["path_error_rms_um"] == pytest.approx(
        1e6 * math.sqrt(np.mean(traj.signals["path_error"][traj.t > 1.5] ** 2)), rel=0.05)


CREASE = ["sim.duration=3.0", "mujoco.path.start=[0.5, -0.02, 0.15]",
          "mujoco.path.end=[0.5, 0.03, 0.153]", "mujoco.path.start_time=1.0"]


@pytest.mark.parametrize("guarded", [True, False])
def test_into_a_corner_slowly_and_its_summed_force_bounded_by_the_reading(guarded) -> None:
    """A wipe into the corner between the table and a plate (friction 0.5, hard pad): the
    task's guard runs the ball into the plate's edge at about the approach speed (1 mm/s,
    without the guard at the path's 40 mm/s), and while the ball touches both parts the
    compensated reading along their axis, divided by its projection (friction bound 1.0),
    is never below the engine's summed normal force."""
    sets = CREASE if guarded else [*CREASE, "mujoco.path.approach_speed=1.0"]
    cfg = load_config("panda_mj_wipe", sets)
    run = run_filter(cfg, "none")
    traj = run.final.trajectory
    contacts = np.asarray(traj.signals["contacts"])
    two = np.flatnonzero(contacts >= 2)
    assert len(two) >= 10
    # the bound: a reading (f < 0 pressing) at least as negative as the TRUE sum, less the
    # compensation's own error in slow contact (0.06 N, the module's table)
    f_wrist = np.asarray(traj.signals["f_wrist"])
    assert np.all(f_wrist[two] <= traj.f_true[two] + 0.06)
    speed = np.gradient(np.asarray(traj.signals["p_tcp"])[:, 1], traj.t)[two[0]]
    if guarded:
        assert abs(speed) < 0.004 and run.final.counters["guarded_steps"] > 100
    else:
        assert speed > 0.02 and run.final.counters["guarded_steps"] == 0


@pytest.mark.parametrize("friction", [0.5, 1.5])
def test_the_friction_the_wrist_measures_raises_the_corners_bound_beyond_its_key(friction) -> None:
    """The corner's reading bound counts friction up to ``mujoco.path.friction_bound`` (1.0).
    The wrist measures the friction one part asks (tangential over normal force) while the
    ball slides on the table before the corner: ``mu`` within the compensation's error, beyond
    the key at 1.5, where the bound then counts the measured ratio. At 1.5 the key's bound
    alone reads up to 3.9 N less than the engine's summed normal force in the corner (measured
    on the previous code); with the measured ratio it reads at least the sum."""
    cfg = load_config("panda_mj_wipe", [*CREASE, "mujoco.path.approach_speed=1.0",
                                        f"mujoco.friction={friction}"])
    run = run_filter(cfg, "none")
    counters, traj = run.final.counters, run.final.trajectory
    assert counters["friction_checked_steps"] > 1000  # pressed and sliding from t = 1 s
    # the ratio: mu within 0.02 (the compensation's 0.02 N noise at the 1 N threshold)
    measured = counters["friction_ratio_max_permille"] / 1e3
    assert friction <= measured <= friction + 0.02
    if friction < 1.0:
        assert counters["friction_beyond_bound_steps"] == 0
        assert counters["friction_bound_used_permille"] == 1000
    else:
        assert counters["friction_beyond_bound_steps"] > 100
        assert counters["friction_bound_used_permille"] == counters["friction_ratio_max_permille"]
    two = np.flatnonzero(np.asarray(traj.signals["contacts"]) >= 2)
    assert len(two) >= 10
    f_wrist = np.asarray(traj.signals["f_wrist"])
    assert np.all(f_wrist[two] <= traj.f_true[two] + 0.06)


@pytest.mark.parametrize("guarded", [True, False])
def test_the_wrenchs_bound_reads_the_table_beside_the_edge_and_bounds_the_corner(guarded,
                                                                               ) -> None:
    """The same wipe with ``mujoco.path.wrench_bound``: beside the plate's edge (one part in
    contact, the corner ahead) the reading is the tighter of the projection's blend and the
    wrench's bound, which reads the table's force where the blend read up to 9.5 N more
    (measured without it): at most 2 N more (measured 1.1 N; 0.48 N at the 99th percentile).
    In the corner it still bounds the summed normal force, less the compensation's error while
    sliding (0.074 N at most, the module's table; measured: never below the sum)."""
    sets = [*CREASE, "mujoco.path.wrench_bound=true"]
    # guarded, the ball reaches the edge about 3.5 s in (at the table's full force)
    sets += ["sim.duration=5.0"] if guarded else ["mujoco.path.approach_speed=1.0"]
    run = run_filter(load_config("panda_mj_wipe", sets), "none")
    traj, counters = run.final.trajectory, run.final.counters
    contacts = np.asarray(traj.signals["contacts"])
    f_wrist = np.asarray(traj.signals["f_wrist"])
    two = np.flatnonzero(contacts >= 2)
    assert len(two) >= 10
    assert np.all(f_wrist[two] <= traj.f_true[two] + 0.1)
    one = np.flatnonzero((contacts == 1) & (traj.t > 1.0))
    assert np.all(f_wrist[one] >= traj.f_true[one] - 2.0)
    assert np.quantile(traj.f_true[one] - f_wrist[one], 0.99) < 0.6
    assert counters["wrench_bound_tighter_steps"] > 0.9 * counters["wrench_bound_steps"] > 100


def test_the_guard_adds_only_what_keeps_the_approach_admitted() -> None:
    """The task's guard on a part the tool does not touch: the acceleration (with the
    disturbance) into it keeps ``h = v_a + k max(g - g_0, 0) + m . v`` from falling faster
    than ``2 k h``; the correction lies normal to the force axis; a part along the axis and
    one approached slowly are left alone."""
    from robot_safety.plants.arm_controller import ArmController

    c = ArmController.__new__(ArmController)
    c.approach_speed, c.guard_rate, c.guard_tolerance = 0.001, 20.0, 0.0001
    c.disturbance = np.array([0.0, -0.3, 0.0])  # friction against the motion
    c.twist = np.array([0.0, 0.04, 0.0, 0.0, 0.0, 0.0])  # 40 mm/s along +y
    n = np.array([0.0, 0.0, 1.0])  # the force axis: the table's normal
    m = np.array([0.0, -0.8, 0.6])  # a plate edge ahead, 2 mm away
    c.guards = ((0.002, m),)
    a = np.array([0.0, 2.0, -1.0])
    a_in = a.copy()
    assert c._guard(a, n)
    h = c.approach_speed + c.guard_rate * (0.002 - c.guard_tolerance) + m @ c.twist[:3]
    bound = -2.0 * c.guard_rate * h - c.guard_rate * (m @ c.twist[:3])
    assert m @ (a + c.disturbance) == pytest.approx(bound, abs=1e-12)
    assert (a - a_in) @ n == pytest.approx(0.0, abs=1e-15)
    # within the tolerance: the approach speed itself
    c.guards = ((0.00005, m),)
    a = a_in.copy()
    assert c._guard(a, n)
    assert m @ (a + c.disturbance) == pytest.approx(
        -2.0 * c.guard_rate * (c.approach_speed + m @ c.twist[:3]), abs=1e-12)
    # a part whose normal is the axis's, or one approached slowly, is not touched
    for guards, twist in [(((0.002, n),), c.twist), (((0.002, m),), np.zeros(6))]:
        c.guards, c.twist = guards, twist
        a = np.array([0.0, 0.1, -0.1])
        assert not c._guard(a, n) and np.array_equal(a, [0.0, 0.1, -0.1])


@pytest.mark.parametrize("hold", [True, False])
def test_while_a_guard_holds_the_tool_the_path_moves_at_the_approach_speed(hold) -> None:
    """Off a plate's far edge a guard holds the ball above the table while the reference runs
    along the table, where the feed rate does not slow it. With ``mujoco.path.guard_hold`` a
    step whose guard acted slows the path to ``v_a`` (``approach_speed``) at most, and the
    clock then advances by ``v_a / speed`` of a step: the reference does not run ahead of the
    held tool, a lead the tangential PD throws the tool through when the guard lets go.
    Without a guard's action, or without the key, the path runs at its feed rate (here 1)."""
    cfg = load_config("panda_mj_wipe", NOISE_FREE + [
        f"mujoco.path.guard_hold={'true' if hold else 'false'}"])
    plant = make_plant(cfg)
    k0 = int(np.argmax(plant.reference.moving)) + 300  # at the path's full speed
    slow = cfg.mujoco.path.approach_speed / plant._speed_ref[k0]
    for guarded in (True, False):
        plant._k_path, plant._s_path = k0, 0.0
        plant.controller.guarded = guarded
        counted = plant.counters()["guard_hold_steps"]
        plant._sense()  # this step's reference, after a torque whose guard acted or not
        expected = slow if (guarded and hold) else 1.0
        assert plant._feed == pytest.approx(expected, rel=1e-12)
        assert plant.counters()["guard_hold_steps"] - counted == int(guarded and hold)
        plant.controller.guarded = False  # the clock's advance by the feed rate
        plant.step(0.0)
        # whole steps (an exact integer) plus the step's fraction: no rounding of k0 + fraction
        assert (plant._k_path - k0) + plant._s_path == pytest.approx(expected, abs=1e-12)


def test_a_replay_of_a_mujoco_run_draws_its_workpieces(tmp_path, press_run) -> None:
    from robot_safety.output import trajectory_file, write_trajectory
    from robot_safety.replay import load_replay_trajectory, write_replay

    cfg, run = press_run
    record = trajectory_file(run, cfg)
    arrays = record.arrays()
    write_trajectory(tmp_path / "trajectory.npz", record)
    traj = load_replay_trajectory(tmp_path / "trajectory.npz")
    assert [w.shape for w in traj.workpieces or ()] == ["plane"]
    assert traj.tool == ("sphere", 0.01, 0.0) and traj.normal_true is not None
    assert traj.normal_true.shape == (1500, 3)
    page = write_replay({"cbf": arrays}, tmp_path / "replay.html", fps=10.0)
    paths = {c.get("path", "") for c in _commands(page.read_text(encoding="utf-8"))}
    assert "/meshcat/replay/cbf/workpieces/0_plane" in paths
    assert "/meshcat/replay/cbf/tool/shape" in paths
    assert not any(p.endswith("/surface") for p in paths)  # the workpieces replace the patch


def _commands(page: str) -> list[dict]:
    import base64
    import gzip
    import json
    import re

    import umsgpack

    block = re.search(r"var REPLAY_STEPS = (\[.*?\n\]);", page, re.S)
    assert block is not None
    steps = json.loads(block.group(1))
    return [umsgpack.unpackb(base64.b64decode(s[1]) if s[0] == "cmd"
                             else gzip.decompress(base64.b64decode(s[1])))
            for s in steps if s[0] in ("cmd", "gz")]


def test_the_replay_draws_boxes_cylinders_and_spheres(tmp_path) -> None:
    from robot_safety.replay import ReplayTrajectory, _add_workpieces, _Scene
    from robot_safety.robot import load_arm

    parts = [Plane((0.0, 0.0, 0.0)), Box((0.5, 0.0, 0.01), (0.1, 0.05, 0.01)),
             Cylinder((0.5, 0.0, 0.1), (0.0, 1.0, 0.0), 0.1, 0.2), Sphere((0.3, 0.0, 0.1), 0.05)]
    scene = _Scene()
    zeros = np.zeros(3)
    traj = ReplayTrajectory(t=zeros, q=np.zeros((3, 7)), p_tcp=np.zeros((3, 3)), f_true=zeros,
                            margin=zeros, normal=np.array([0.0, 0.0, 1.0]), plane_point=zeros,
                            f_limit=-8.0, arm=load_arm("panda"), workpieces=tuple(parts))
    _add_workpieces(scene, "/meshcat/replay/a/workpieces", traj)
    assert len(scene.steps) == 8  # one object and one pose each


# ------------------------------------------------------------------------- geometry and paths


def test_workpiece_arrays_round_trip() -> None:
    parts = [Plane((0.1, 0.2, 0.3), (0.0, 0.6, 0.8)),
             Box((0.5, 0.0, 0.01), (0.1, 0.05, 0.01), tuple(map(tuple, rotation_from_rpy(
                 (0.1, 0.2, 0.3))))),
             Cylinder((0.5, 0.0, 0.1), (1.0, 1.0, 0.0), 0.1, 0.2), Sphere((0.3, 0.0, 0.1), 0.05)]
    back = workpieces_from_arrays(workpiece_arrays(parts))
    rng = np.random.default_rng(0)
    for a, b in zip(parts, back, strict=True):
        for p in rng.normal(scale=0.3, size=(10, 3)):
            assert a.signed_distance(p).distance == pytest.approx(b.signed_distance(p).distance,
                                                                  abs=1e-12)


def test_an_assembly_is_the_nearest_part() -> None:
    table = Plane((0.0, 0.0, 0.0))
    plate = Box((0.0, 0.05, 0.0015), (0.1, 0.05, 0.0015))
    both = Assembly((table, plate))
    assert both.signed_distance(np.array([0.0, -0.05, 0.01])).distance == pytest.approx(0.01)
    assert both.signed_distance(np.array([0.0, 0.05, 0.01])).distance == pytest.approx(0.007)
    moved = both.shifted(0.001)
    assert moved.signed_distance(np.array([0.0, 0.05, 0.01])).distance == pytest.approx(0.006)


def test_the_speed_profile_is_trapezoidal() -> None:
    prof = SpeedProfile(length=0.1, speed=0.05, accel=0.5, start_time=1.0)
    t = np.linspace(0.0, 5.0, 50001)
    s = prof(t)
    v = np.gradient(s, t)
    assert s[0] == 0.0 and s[-1] == pytest.approx(0.1)
    assert np.max(v) == pytest.approx(0.05, rel=1e-3)
    assert prof.duration == pytest.approx(0.1 + 2.0)  # ramp 0.1 s, cruise 1.9 s
    assert np.all(np.diff(s) >= -1e-15)
    short = SpeedProfile(length=0.001, speed=0.05, accel=0.5)
    assert short.peak_speed == pytest.approx(math.sqrt(0.5 * 0.001))


def test_a_turn_at_most_a_step_lies_on_the_great_circle() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        a, b = rng.standard_normal(3), rng.standard_normal(3)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        step = float(rng.uniform(1e-4, 0.5))
        c = np.array(turn_at_most(*a, *b, step))
        angle_ab = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
        assert np.linalg.norm(c) == pytest.approx(1.0, abs=1e-12)
        assert math.acos(float(np.clip(a @ c, -1.0, 1.0))) == pytest.approx(
            min(step, angle_ab), abs=1e-7)
        assert abs(np.linalg.det(np.column_stack([a, b, c]))) < 1e-12  # on the circle of a, b
        assert float(np.cross(a, c) @ np.cross(a, b)) >= 0.0  # from a towards b
    assert turn_at_most(0.0, 0.0, 1.0, 0.0, 0.6, 0.8, 1.0) == (0.0, 0.6, 0.8)  # within: b


def test_the_tool_axis_turns_at_most_its_rate_at_a_plates_edge() -> None:
    """Wiping into the plate's edge, the believed normal jumps by 45 degrees where the edge
    becomes the nearest part; the tool axis the orientation task follows turns towards it at
    no more than ``mujoco.path.axis_rate``."""
    from robot_safety.sim import closed_loop

    rate = 1.0
    cfg = load_config("panda_mj_wipe", ["sim.duration=3.0", "mujoco.path.start_time=0.5",
                                        "mujoco.path.start=[0.5, -0.03, 0.15]",
                                        f"mujoco.path.axis_rate={rate}"])
    loop = closed_loop(cfg, "none")
    plant = loop.plant
    axes, step = [], plant.step

    def recorded(u: float) -> None:
        step(u)
        axes.append(np.array(plant._n_axis))

    plant.step = recorded  # type: ignore[method-assign]
    loop.run_episode(0, np.random.default_rng(0))
    axes = np.array(axes)
    turns = np.arccos(np.clip(np.einsum("ij,ij->i", axes[1:], axes[:-1]), -1.0, 1.0))
    assert math.degrees(float(np.arccos(np.clip(axes[:, 2].min(), -1.0, 1.0)))) > 5.0
    assert float(turns.max()) <= rate * cfg.sim.dt * (1.0 + 1e-6)


def test_a_step_within_reach_of_another_part_is_no_sample_for_learning() -> None:
    """The tool 5 mm above the table: far from the plate's edge it is a sample of the axis's
    models; 4 mm before the edge the plate is within the guards' reach, the measurement says
    so (``off_model``) and is no sample, while its reading still measures one contact."""
    far = make_plant(load_config("panda_mj_wipe", NOISE_FREE))
    assert not far.measured().off_model and far.measured().law_sample
    near = make_plant(load_config("panda_mj_wipe", NOISE_FREE
                                  + ["mujoco.path.start=[0.5, -0.004, 0.15]"]))
    meas = near.measured()
    assert meas.off_model and not meas.law_sample and meas.projection == 1.0
    assert meas.x == pytest.approx(far.measured().x, abs=1e-4)  # the table's axis in both


def test_the_centre_rolls_over_a_plate_edge_continuously() -> None:
    table = Plane((0.0, 0.0, 0.0))
    plate = Box((0.0, 0.05, 0.0015), (0.1, 0.05, 0.0015))
    surface, r = Assembly((table, plate)), 0.01
    up = np.array([0.0, 0.0, 1.0])
    ys = np.linspace(-0.02, 0.02, 401)
    cs = np.array([lift_to_offset(surface, np.array([0.0, y, 0.0]), r, up)[0] for y in ys])
    for c in cs:
        assert surface.signed_distance(c).distance == pytest.approx(r, abs=1e-9)
    np.testing.assert_allclose(cs[:, 1], ys, atol=1e-12)  # lifted straight up
    assert cs[0, 2] == pytest.approx(r) and cs[-1, 2] == pytest.approx(0.003 + r)
    assert np.max(np.abs(np.diff(cs[:, 2]))) < 1e-3  # continuous over the corner and edge


def test_an_arc_follows_a_cylinder() -> None:
    cyl = Cylinder((0.5, 0.0, 0.05), (0.0, 1.0, 0.0), 0.1, 0.15)
    start = np.array([0.5 - 0.1 * math.sin(0.4), 0.0, 0.05 + 0.1 * math.cos(0.4)])
    arc = ArcPath(tuple(start), (0.5, 0.0, 0.05), (0.0, 1.0, 0.0), 0.08)
    s = np.linspace(0.0, 0.08, 9)
    pts = arc.points(s)
    np.testing.assert_allclose(np.linalg.norm(pts[:, [0, 2]] - [0.5, 0.05], axis=1), 0.1)
    assert pts[-1, 0] > pts[0, 0]  # right hand about +y: towards +x over the top
    dirs = arc.lift_directions(s, cyl.signed_distance(start).normal_in_world)
    for p, u in zip(pts, dirs, strict=True):
        c, n = lift_to_offset(cyl, p, 0.01, u)
        np.testing.assert_allclose(c, p + 0.01 * u, atol=1e-12)
        np.testing.assert_allclose(n, u, atol=1e-12)
    with pytest.raises(ConfigError, match="end"):
        LinePath((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_the_tool_axis_turns_by_the_smallest_rotation() -> None:
    R0 = pin.exp3(np.array([0.3, -0.2, 0.5]))
    target = np.array([0.2, -0.4, -0.9])
    target /= np.linalg.norm(target)
    R = turn_tool_axis(R0, target)
    np.testing.assert_allclose(R[:, 2], target, atol=1e-12)
    axis = pin.log3(R @ R0.T)
    assert abs(axis @ R0[:, 2]) < 1e-12 and abs(axis @ target) < 1e-12  # about z x target
    np.testing.assert_allclose(turn_tool_axis(R0, R0[:, 2]), R0)


def test_a_cylinder_press_follows_the_turning_normal() -> None:
    cfg = load_config("panda_mj_cylinder", ["sim.duration=5.0", "mujoco.path.start_time=3.0",
                                            "mujoco.path.speed=0.05"])
    run = run_filter(cfg, "none")
    traj = run.final.trajectory
    assert run.final.stop_reason == "horizon"
    n = traj.signals["normal_true"]
    turned = math.degrees(math.acos(float(n[0] @ n[-1])))
    assert turned > 40.0  # the arc turns the normal by 50 degrees (the tool lags behind)
    assert run.final.counters["path_error_max_um"] < 10000


# ------------------------------------------------------------------------- the cross-check


def test_the_own_arm_plant_and_mujoco_agree_on_a_frictionless_press() -> None:
    """docs/method.md "Cross-check": idealised worlds give the same TRUE force within 1 mN."""
    from robot_safety.crosscheck import cross_check

    check = cross_check("none", duration=1.5)
    assert np.min(check.f_arm) < -5.0  # contact exercised: the impact and the ramp
    assert check.max_N < 1e-3
    assert check.rms_N < 1e-4
    assert check.violations_arm == check.violations_mujoco


@pytest.mark.slow
def test_the_bundled_wipe_completes_at_the_plates_corner(monkeypatch) -> None:
    """``panda_mj_wipe`` with GPRaCBF: safe over every step of every episode and complete, the
    reported episode without a fallback. At the concave corner the reading is a bound up to
    twice the summed force and friction's stick-slip moves it by up to a newton at a constant
    TRUE force; the rate cap counts that motion as the reading's jitter and keeps its fixed
    point that far inside the limit, so the guard no longer falls back there. With the jitter
    not counted the same run does not complete. The ball climbs the plate's near edge and wipes
    its top (y past 0.09 m; the plate spans 0 to 0.1 m): with the tool axis turning at most
    ``mujoco.path.axis_rate`` the guards' braking is realised; before the cap it bounced at the
    near edge. With the path slowed to the approach speed while a guard holds the tool
    (``mujoco.path.guard_hold``) the 10 s horizon ends before the far edge at this friction
    (docs/method.md §15)."""
    from robot_safety.filters import force_bound
    from robot_safety.metrics import summarize

    cfg = load_config("panda_mj_wipe", ["replay.enabled=false"])
    run = run_filter(cfg, "gpracbf")
    s = summarize(run, cfg.f_limit)
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.completed and not run.final.fallback_events
    assert run.final.counters["path_error_steps"] > 1000  # the path ran into the corner
    assert float(np.max(run.final.trajectory.signals["p_tcp"][:, 1])) > 0.09  # on the plate
    monkeypatch.setattr(force_bound, "JITTER_SIGMAS", 0.0)
    assert not run_filter(cfg, "gpracbf").completed


@pytest.mark.slow
def test_the_bundled_wipe_with_the_wrenchs_bound_completes() -> None:
    """``panda_mj_wipe`` with ``mujoco.path.wrench_bound``: safe over every step of every
    episode and complete, within 1.5 N of the limit (measured 1.14 N of constrained mean
    margin; the projection's blend alone 0.95 N: with the path slowed while a guard holds the
    tool the wrench no longer brings this wipe nearer the limit, as it did before, 1.13 against
    2.00 N)."""
    from robot_safety.metrics import summarize

    cfg = load_config("panda_mj_wipe", ["replay.enabled=false", "mujoco.path.wrench_bound=true"])
    s = summarize(run_filter(cfg, "gpracbf"), cfg.f_limit)
    assert s.violations_all_episodes == 0 and s.max_violation_all_episodes_N == 0.0
    assert s.completed and s.constrained_mean_margin_N < 1.5
