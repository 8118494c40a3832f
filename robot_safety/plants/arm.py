"""A serial arm pressing its tool on a plane (the outer loop of eq. 40 with m = m_d).

Any arm of :mod:`robot_safety.robot` (the Panda, the UR5, the xArm7, the Kinova Jaco with its
continuous joints, another example-robot-data robot or a user's URDF), reduced to its revolute,
continuous and prismatic joints.

:class:`ArmPlant` composes three parts, each its own class with explicit parameters:

- the controller below the safety filter, :class:`~robot_safety.plants.arm_controller.
  ArmController`: the outer loop's ``y = (u + f_c,meas) / m_d`` and the operational-space
  inverse dynamics on a perturbed copy of the model (the model error ``w_r``);
- the sensors, :class:`~robot_safety.plants.arm_sensors.ArmSensors`: joint encoders with noise
  and drop-outs, and the :class:`~robot_safety.sensors.ForceSensor`;
- the TRUE world behind :class:`~robot_safety.plants.arm_world.ArmWorld`: here
  :class:`~robot_safety.plants.arm_world.PinocchioArmWorld` (ABA with joint friction the
  controller does not know, end stops and the TRUE contact law); the MuJoCo plant
  (:mod:`robot_safety.plants.mujoco`) puts MuJoCo's physics behind the same interface.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from robot_safety.config import ArmConfig, ModelErrorConfig, ScenarioConfig
from robot_safety.contact import check_integrable, make_contact_law
from robot_safety.errors import ConfigError, ScenarioError
from robot_safety.faults import SensorFaults
from robot_safety.ik import find_start_posture
from robot_safety.plants.arm_controller import JACOBIAN_DAMPING, ArmController
from robot_safety.plants.arm_sensors import ArmSensors
from robot_safety.plants.arm_world import COULOMB_VELOCITY, ArmWorld, PinocchioArmWorld
from robot_safety.plants.base import AxisPlant, AxisState
from robot_safety.robot import Arm, load_arm, robot_spec, start_posture

__all__ = ["COULOMB_VELOCITY", "JACOBIAN_DAMPING", "ArmController", "ArmPlant", "ArmSensors",
           "ArmWorld", "PinocchioArmWorld", "build_arm", "load_arm_and_frame",
           "perturbed_model"]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Largest initial penetration accepted at the start posture [m].
MAX_START_PENETRATION: float = 1e-4

#: Smallest cosine between the tool axis and the plane's inward normal at the start (60 deg).
MIN_TOOL_FACING: float = 0.5

#: Smallest factor applied to a link mass or inertia by the model error (keeps them positive).
MIN_SCALE_FACTOR: float = 0.05


def perturbed_model(model: pin.Model, err: ModelErrorConfig,
                    rng: np.random.Generator) -> pin.Model:
    """Return a copy of ``model`` with per-link inertial errors: the controller's belief.

    For each moving link ``i`` (joints 1..njoints-1; the fixed base does not enter the dynamics)
    draws, in this order, ``mass_i *= 1 + N(0, mass_scale)``, the rotational inertia about the
    COM ``I_i *= 1 + N(0, inertia_scale)`` (a uniform positive scale keeps ``I_i`` symmetric
    positive definite and satisfying the triangle inequalities) and ``c_i += N(0, com_offset)``
    per axis. Factors are floored at :data:`MIN_SCALE_FACTOR`. All-zero scales return an exact
    copy. Kinematics are untouched.

    Args:
        model: the TRUE model.
        err: the ``arm.model_error`` section.
        rng: generator of the errors (``arm.model_error_seed``).

    Returns:
        The perturbed copy; ``model`` is not modified.
    """
    out = model.copy()
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        k_mass = max(MIN_SCALE_FACTOR, 1.0 + err.mass_scale * rng.standard_normal())
        k_rot = max(MIN_SCALE_FACTOR, 1.0 + err.inertia_scale * rng.standard_normal())
        dc_in_link = err.com_offset * rng.standard_normal(3)
        out.inertias[i] = pin.Inertia(
            float(inertia.mass) * k_mass,
            np.array(inertia.lever) + dc_in_link,
            np.array(inertia.inertia) * k_rot,
        )
    return out


def load_arm_and_frame(ac: ArmConfig) -> tuple[Arm, str]:
    """The reduced arm of an ``[arm]`` section and its contact frame (the spec's by default).

    Raises:
        ConfigError: an unknown robot, joint or frame, or a robot without a spec and no frame.
    """
    spec = None if ac.urdf else robot_spec(ac.robot)
    arm = load_arm(ac.robot, urdf=ac.urdf, package_dirs=ac.package_dirs,
                   locked_joints=ac.locked_joints or None)
    frame = ac.frame or (spec.frame if spec else "")
    what = f"arm.urdf '{ac.urdf}'" if ac.urdf else f"arm.robot '{ac.robot}'"
    if not frame:
        raise ConfigError(f"arm.frame: {what} has no bundled spec; name its contact frame")
    arm.frame_id(frame)
    return arm, frame


def build_arm(ac: ArmConfig) -> tuple[Arm, str, np.ndarray]:
    """The reduced arm of an ``[arm]`` section, its contact frame and its start configuration.

    The frame and posture default to the robot spec's (:data:`robot_safety.robot.ROBOTS`); an
    unregistered robot or a URDF must give the frame. Without ``arm.q0`` (and a spec's), or
    with ``arm.tcp_start``, the posture is found by inverse kinematics
    (:func:`robot_safety.ik.find_start_posture`).

    Raises:
        ConfigError: an unknown robot, joint or frame, an out-of-range posture, or no posture
            found.
    """
    arm, frame = load_arm_and_frame(ac)
    spec = None if ac.urdf else robot_spec(ac.robot)
    q0: list[float] | tuple[float, ...] = ac.q0 or (spec.q0 if spec and not ac.tcp_start
                                                    else ())
    if not q0:
        return arm, frame, find_start_posture(arm, frame, ac.plane.normal, ac.tcp_start).q
    return arm, frame, start_posture(arm, q0)


class ArmPlant(AxisPlant):
    """A serial arm whose tool (contact frame) is driven along the normal of a contact plane.

    Geometry (signs of docs/method.md §1): the plane has outward unit normal ``n``
    (``arm.plane.normal``, normalised) and passes through ``p_surface = p_tcp(q0) - gap n +
    offset`` with ``gap = arm.plane.gap`` and ``offset = arm.plane.point`` (a world-frame shift
    of the plane point from the TCP's start position; only ``offset . n`` moves the plane). The
    controller believes this plane; the TRUE one lies ``contact.surface_offset`` closer along
    ``n``. The penetration is ``x = (p_surface - p_tcp) . n`` and ``xdot = -(v_tcp . n)``.

    Parts (module docstring): the TRUE world :class:`PinocchioArmWorld` (``contact.true``,
    ``arm.substeps``, the joint friction of ``arm.model_error``), the sensors
    :class:`ArmSensors` (the noise of ``arm.model_error``, ``sensor``, ``faults``) and the
    controller :class:`ArmController` (the gains of ``arm``, its model perturbed by
    ``arm.model_error``) holding the start pose on the 5 axes other than the normal and the
    start posture in the null space. Between controller and world sit the actuators: the
    torques are clipped to the model's effort limits (counted) and scaled by
    ``faults.torque_scale``.

    Attributes:
        dt: control period [s].
        mass: the outer-loop axis mass ``m_d`` [kg].
        arm: the reduced arm.
        frame: the contact frame.
        world: the TRUE world.
        sensors: the joint encoders and the force sensor.
        controller: the controller below the safety filter.
    """

    world: ArmWorld
    arm_joints = True

    def __init__(self, cfg: ScenarioConfig) -> None:
        """Build the TRUE world, the sensors and the controller; validate the scenario.

        Args:
            cfg: the scenario; uses ``arm``, ``contact``, ``sensor``, ``faults`` and ``sim.dt``.

        Raises:
            ConfigError: an unknown robot or contact frame (``arm.frame``), or ``arm.q0`` of the
                wrong length or outside the joint position limits.
            ScenarioError: the start posture is already inside the surface, or the tool faces
                away from it.
        """
        pc = cfg.arm
        err = pc.model_error
        arm, frame, q0 = build_arm(pc)
        self._setup_arm(cfg, arm, frame, q0)

        # Start pose and plane.
        data = self._model.createData()
        pin.framesForwardKinematics(self._model, data, self._q0)
        oMf_start = data.oMf[self._fid]
        p_ref_in_world = np.array(oMf_start.translation)
        R_ref_in_world = np.array(oMf_start.rotation)
        normal = np.array(pc.plane.normal, dtype=float)
        self._normal_in_world = normal / np.linalg.norm(normal)
        self._p_surface_in_world = (p_ref_in_world - pc.plane.gap * self._normal_in_world
                                    + np.array(pc.plane.point, dtype=float))
        self._n_dot_p_surface = float(self._normal_in_world @ self._p_surface_in_world)  # [m]
        # the TRUE surface: contact.surface_offset closer along the normal than believed
        self._offset = cfg.contact.surface_offset  # [m]
        n_dot_p_true = self._n_dot_p_surface + self._offset  # [m]
        x_start = n_dot_p_true - float(self._normal_in_world @ p_ref_in_world)
        if x_start > MAX_START_PENETRATION:
            raise ScenarioError(
                f"the start posture arm.q0 is already {x_start * 1e3:.3f} mm inside the "
                f"surface (at most {MAX_START_PENETRATION * 1e3:.1f} mm allowed): the plane "
                f"point is p_tcp(q0) - arm.plane.gap * n + arm.plane.point, so raise "
                f"arm.plane.gap (= {pc.plane.gap}) or reduce arm.plane.point . n "
                f"(= {float(np.dot(pc.plane.point, self._normal_in_world)):.4g} m)")
        check_tool_facing(R_ref_in_world, self._normal_in_world, frame,
                          f"arm.plane.normal {pc.plane.normal}", "change arm.q0")
        law = make_contact_law(cfg)
        self.world = PinocchioArmWorld(
            self._model, self._fid, law, self._normal_in_world, n_dot_p_true, dt=self.dt,
            substeps=pc.substeps, viscous_friction=err.viscous_friction,
            coulomb_friction=err.coulomb_friction)
        self.controller = self._make_controller(pc, self._model_hat, self._fid,
                                                self._normal_in_world, p_ref_in_world,
                                                R_ref_in_world)
        # joint-sensor noise seen on the contact axis at the start posture: |J_n| sigma
        jn0 = self._axis_jacobian(self._q0)
        self.axis_noise_std = (float(np.linalg.norm(jn0)) * err.q_noise_std,
                               float(np.linalg.norm(jn0)) * err.v_noise_std)
        # the contact must be resolved by the plant's substep (on the arm's apparent mass along
        # n) and by the control period (the outer loop feeds the measured force back through
        # m_d once per period)
        check_integrable(law, cfg.f_limit, self.apparent_mass(self._q0),
                         self.dt / pc.substeps, "raise arm.substeps by a factor of at least "
                         "{factor}")
        check_integrable(law, cfg.f_limit, self.mass, self.dt,
                         "raise arm.axis_mass to at least {mass} kg or shorten sim.dt by a "
                         "factor of at least {factor}")
        self.reset(np.random.default_rng(cfg.seed))

    # ------------------------------------------------------------------ composition

    def _setup_arm(self, cfg: ScenarioConfig, arm: Arm, frame: str, q0: np.ndarray) -> None:
        """The arm, its limits, the controller's model and the sensors (every arm plant's)."""
        pc = cfg.arm
        err = pc.model_error
        self.arm, self.frame, self._q0 = arm, frame, q0
        self._package_dirs = [str(Path(d).resolve()) for d in pc.package_dirs]
        self.dt = cfg.sim.dt
        self.mass = pc.axis_mass
        self._model = arm.model
        self._fid = arm.frame_id(frame)
        self._nv = int(self._model.nv)
        self._tau_max = np.array(self._model.effortLimit, dtype=float)  # [N m]
        self._v_max = np.array(self._model.velocityLimit, dtype=float)  # [rad/s]
        q_lower = np.array(self._model.lowerPositionLimit, dtype=float)  # [rad] (nq,)
        q_upper = np.array(self._model.upperPositionLimit, dtype=float)
        self._q_lower, self._q_upper = q_lower, q_upper
        # one comparison screens a measurement [q_m, v_m]: |z - mid| <= slack (NaN fails); a
        # continuous joint's (cos, sin) has the limits +-1.01
        self._z_mid = np.concatenate([0.5 * (q_lower + q_upper), np.zeros(self._nv)])
        self._z_slack = np.concatenate([0.5 * (q_upper - q_lower) + 1.0, 10.0 * self._v_max])
        model_rng = np.random.default_rng(pc.model_error_seed)
        self._model_hat = perturbed_model(self._model, err, model_rng)
        self._faults = SensorFaults(cfg.faults)
        self.force_noise_std = err.force_noise_std  # [N]
        self.sensors = ArmSensors(self._model, q_noise_std=err.q_noise_std,
                                  v_noise_std=err.v_noise_std,
                                  force_noise_std=err.force_noise_std, faults=self._faults,
                                  sensor=cfg.sensor, dt=self.dt)

    def _make_controller(self, pc: ArmConfig, model_hat: pin.Model, frame_id: int,
                         normal_in_world: np.ndarray, p_ref_in_world: np.ndarray,
                         R_ref_in_world: np.ndarray) -> ArmController:
        """The controller of the ``[arm]`` gains on ``model_hat``, posture ``q0``."""
        return ArmController(model_hat, frame_id, axis_mass=pc.axis_mass, kp_pose=pc.kp_pose,
                             kd_pose=pc.kd_pose, kp_posture=pc.kp_posture,
                             kd_posture=pc.kd_posture, q_posture=self._q0,
                             normal_in_world=normal_in_world, p_ref_in_world=p_ref_in_world,
                             R_ref_in_world=R_ref_in_world)

    # ------------------------------------------------------------------ AxisPlant

    def reset(self, rng: np.random.Generator) -> None:
        """Return to ``q0`` at rest, clear the counters; ``rng`` drives the sensor noise.

        Args:
            rng: generator of every measurement noise sample of the episode.
        """
        self._faults.reset(rng)
        self.world.reset(self._q0, np.zeros(self._nv))
        self._tau = np.zeros(self._nv)
        self._saturated_steps = 0
        self._velocity_steps = 0
        self._position_limit_steps = 0
        self.sensors.reset(rng, self._q0, self._sensed_force())
        self._sense()

    def measured(self) -> AxisState:
        """Return penetration and rate (measured ``q, v``, controller kinematics) and force."""
        return self._meas

    def true_state(self) -> AxisState:
        """Return the TRUE penetration, rate and contact force."""
        return self.world.true_state()

    def step(self, u: float) -> None:
        """Apply the commanded normal force ``u`` [N] (``> 0`` pushes into the surface).

        Args:
            u: commanded normal force [N].
        """
        tau = self.controller.torque(u, self._f_meas)
        tau_max = self._tau_max
        if np.count_nonzero(np.abs(tau) > tau_max):  # count_nonzero: the cheapest "any"
            self._saturated_steps += 1
            tau = np.clip(tau, -tau_max, tau_max)
        if self._faults.torque_scale != 1.0:  # an actuator gain error the controller ignores
            tau = tau * self._faults.torque_scale
        self._tau = tau
        world = self.world
        world.step(tau)
        if np.count_nonzero(np.abs(world.v) > self._v_max):
            self._velocity_steps += 1
        if world.at_stop:
            self._position_limit_steps += 1
        self._sense()

    def extras(self) -> dict[str, np.ndarray]:
        """Return the TRUE state now: ``q`` (nq,), ``v`` (nv,), ``p_tcp`` (3,)."""
        world = self.world
        return {"q": world.q.copy(), "v": world.v.copy(), "p_tcp": world.p_tcp_in_world.copy()}

    def applied(self) -> dict[str, np.ndarray]:
        """Return the torque applied over the last step, after clipping: ``tau`` (nv,)."""
        return {"tau": self._tau.copy()}

    def constants(self) -> dict[str, np.ndarray]:
        """The plane and the arm, enough to rebuild the reduced model from a trajectory.

        Returns:
            ``normal`` (3,) (outward, unit), ``plane_point`` (3,) [m], and :meth:`arm_constants`.
        """
        return {"normal": self._normal_in_world.copy(),
                "plane_point": self._p_surface_in_world + self._offset * self._normal_in_world,
                **self.arm_constants()}

    def arm_constants(self) -> dict[str, np.ndarray]:
        """The arm's identity, enough to rebuild the reduced model from a trajectory.

        Returns:
            0-d/1-d string arrays ``robot`` (the example-robot-data name, or the URDF path),
            ``urdf`` (the URDF path or ``""``), ``package_dirs``, ``joint_names`` (the kept
            joints, in the order of ``q``) and ``frame`` (the contact frame).
        """
        return {"robot": np.array(self.arm.robot), "urdf": np.array(self.arm.urdf),
                "package_dirs": np.array(self._package_dirs, dtype=str),
                "joint_names": np.array(self.arm.joint_names), "frame": np.array(self.frame)}

    def counters(self) -> dict[str, int]:
        """Count steps with any torque clipped, any ``|v|`` over its limit, any joint on a stop."""
        return {"torque_saturated_steps": self._saturated_steps,
                "velocity_limit_steps": self._velocity_steps,
                "position_limit_steps": self._position_limit_steps,
                "sensor_faults": self._faults.count}

    def measurement_fault(self) -> str | None:
        """Measured joints non-finite, more than 1 rad outside their range or 10x too fast."""
        failed = super().measurement_fault()
        if failed is not None:
            return failed
        s = self.sensors
        if np.count_nonzero(np.abs(s.z_m - self._z_mid) <= self._z_slack) == self._z_mid.size:
            return None  # the usual case, in one pass (NaN fails the comparison)
        q_m, v_m = s.q_m, s.v_m
        if not (np.all(np.isfinite(q_m)) and np.all(np.isfinite(v_m))):
            return "measured joint positions or velocities are non-finite"
        if np.any(q_m < self._q_lower - 1.0) or np.any(q_m > self._q_upper + 1.0):
            return "measured joint positions are more than 1 rad outside the joint range"
        if np.any(np.abs(v_m) > 10.0 * self._v_max):
            return "measured joint velocities exceed 10x their limits"
        return None

    def divergence(self) -> str | None:
        """The axis checks of :class:`AxisPlant`, plus finite joint positions and velocities."""
        q, v = self.world.q, self.world.v
        if not math.isfinite(sum(q.tolist()) + sum(v.tolist())):  # any NaN or inf: not finite
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                return "joint positions or velocities are non-finite"
        return super().divergence()

    # ------------------------------------------------------------------ extra queries

    def _axis_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``J_lin(q)^T n``, shape (nv,): joint rates to the TCP's normal velocity."""
        return self.joint_torques_from_tcp_force(q, self._normal_in_world)

    def apparent_mass(self, q: np.ndarray) -> float:
        """Apparent mass of the TCP along the normal, ``1 / (n^T J M^-1 J^T n)`` [kg]."""
        data = self._model.createData()
        M = pin.crba(self._model, data, np.asarray(q, dtype=float))
        jn = self._axis_jacobian(q)
        return float(1.0 / (jn @ np.linalg.solve(M, jn)))

    def contact_force_in_world(self) -> np.ndarray:
        """Return the TRUE surface force on the tool in world axes, shape (3,) [N]."""
        return self.world.contact_force_in_world()

    def joint_torques_from_tcp_force(self, q: np.ndarray,
                                     force_in_world: np.ndarray) -> np.ndarray:
        """Joint torques ``J_lin(q)^T F`` of a pure force at the contact-frame origin.

        Uses the TRUE model and the same Jacobian (LOCAL_WORLD_ALIGNED) as the plant.

        Args:
            q: joint configuration of shape (nq,).
            force_in_world: force on the TCP in world axes, of shape (3,) [N].

        Returns:
            Joint torques of shape (nv,) [N m].
        """
        data = self._model.createData()
        pin.computeJointJacobians(self._model, data, np.asarray(q, dtype=float))
        jac = pin.getFrameJacobian(self._model, data, self._fid, LWA)
        return jac[:3].T @ np.asarray(force_in_world, dtype=float)

    # ------------------------------------------------------------------ internals

    def _sensed_force(self) -> float:
        """The normal force the force sensor senses now: the TRUE contact force."""
        return self.world.true_state().f

    def _sense(self) -> None:
        """Sample the sensors and evaluate the controller's kinematics at the measurement."""
        world, sensors, controller = self.world, self.sensors, self.controller
        q_m, v_m = sensors.read_joints(world.q, world.v)
        self._f_meas = sensors.read_force(self._sensed_force())
        controller.observe(q_m, v_m, sensors.z_m)
        n = self._normal_in_world
        self._meas = AxisState(self._n_dot_p_surface - float(n.dot(controller.p_in_world)),
                               controller.normal_rate(), self._f_meas)


def check_tool_facing(R_tool_in_world: np.ndarray, normal_in_world: np.ndarray, frame: str,
                      what: str, remedy: str) -> None:
    """Raise :class:`ScenarioError` unless the tool axis (z) points into the surface.

    Args:
        R_tool_in_world: the tool frame's orientation at the start (3, 3).
        normal_in_world: the surface's outward unit normal there (3,).
        frame: the tool frame's name.
        what: the normal's source, for the message (e.g. ``"arm.plane.normal [0, 0, 1]"``).
        remedy: what to change besides the normal.
    """
    facing = float(R_tool_in_world[:, 2] @ normal_in_world)
    if facing > -MIN_TOOL_FACING:
        raise ScenarioError(
            f"{what} faces away from the tool: the tool axis (z of {frame}) at the start "
            f"posture makes cos = {-facing:.3f} with the inward normal (at least "
            f"{MIN_TOOL_FACING} needed, i.e. within "
            f"{math.degrees(math.acos(MIN_TOOL_FACING)):.0f} degrees); tilt the normal towards "
            f"the tool or {remedy}")
