"""The arm with MuJoCo as its TRUE world: a tool on workpieces, a wrist F/T sensor, real tasks.

``plant = "mujoco"``: the arm, its controller and its sensors of :mod:`robot_safety.plants.arm`
(the same ``[arm]`` section: robot, gains, axis mass, the controller's model error, the sensor
noise) with :class:`~robot_safety.mujoco_world.MujocoWorld` behind the
:class:`~robot_safety.plants.arm_world.ArmWorld` interface (:class:`MujocoArmWorld`). MuJoCo
alone decides the contact; the controller never reads the engine's contact data.

The world (``[mujoco]``): the robot description the controller loads, with joint armature,
damping and friction loss the controller does not know; a tool (a ball tip or a flat disc of
``mujoco.tool.mass``) welded at the contact frame; the workpieces at their TRUE poses (a table
plane, a plate or box whose edge a path crosses, a cylinder, a sphere). The contact is MuJoCo's
soft contact calibrated to a spring-damper of ``contact.true.k`` and ``contact.true.b`` per
contact point (the recipe of :mod:`robot_safety.mujoco_world`: static force ``k x`` exactly,
``k x + b xdot`` at a constant rate), with Coulomb ``mujoco.friction``. The law keys
``contact.true.law`` and ``contact.true.n`` have no meaning there: a law other than
``kelvin_voigt`` is refused. The TRUE force of every metric is the engine's summed normal
contact force on the tool, ``f_c = -sum_i f_n,i``; the TRUE penetration (the GP oracle, the
``contact_made`` test) is the tool's from the TRUE geometry.

What the controller believes: the same parts, each surface ``contact.surface_offset`` farther
(``Workpiece.shifted(-offset)``: the TRUE surface lies that much closer). Its penetration and
normal come from that model at the MEASURED tool: ``x = r - d(c)`` with ``c`` the ball tip's
centre (the disc's face centre, ``r = 0``) from the controller's kinematics, ``n`` the gradient
at the closest point (so on a cylinder and around a box edge the normal turns with the tool),
``xdot = -(n . v_c)``. The controller's model carries the tool as a known payload, and its task
frame is the tool's centre ``c``.

Several parts at once (a ball in the concave corner between a table and a plate's edge;
:func:`~robot_safety.workpiece.contact_axis`): the force axis is the one of the SUM of the
normal forces, ``x = sum_i x_i`` over the parts the ball touches, its gradient ``-G u`` (``u``
the unit sum of their normals, ``G`` its length; one part: ``x = r - d``, ``u = n``, ``G = 1``,
bit for bit), so the task asks ``u . a = -(y + c) / G``, feeds forward ``gamma f_meas`` along
``u`` and reports ``xdot = -G u . v_c``. The wrist's reading along ``u`` divided by the
projection ``gamma = min_i (n_i . u - mu sqrt(1 - (n_i . u)^2))`` (``mu =
mujoco.path.friction_bound``) is never below the summed force, whatever the friction within
that cone; within ``mujoco.path.crease_ramp`` of a part it does not touch yet, the reading is
blended by the gap into the bound the corner will have (a bound at every weight), so that it
meets it without a jump. Such readings carry ``AxisState.projection < 1``: the learning filters
do not learn from them and the safeguard judges them by its guard alone. That bound holds for
friction within ``mu``, and the wrist checks it where one part is touched: Coulomb friction keeps
a contact's tangential force within ``mu`` times its normal force, sliding or stuck, so the
ratio of the compensated contact force's tangential to its normal part (beyond
:data:`FRICTION_CHECK_FORCE`) is a lower value of the TRUE ``mu``; the corner's bound counts
the largest such ratio where it exceeds the key (the ``friction_*`` counters). With
``mujoco.path.wrench_bound`` (off by default) the wrist's torque about the ball's centre, which
is friction's alone, bounds the sum too (:func:`~robot_safety.wrench_bound.summed_normal_bound`;
exact beside an edge, where the projection's blend reads up to twice the force), and the
tighter of the two is reported (the ``wrench_bound_*`` counters). The parts the tool does not
touch are guarded (and no step within their reach is a sample for the learning filters,
``AxisState.off_model``: the guards act on the tool there, and the axis may switch to that
part, so the force and the axis's acceleration are not functions of the axis's state alone;
learned, a plate's edge had taught the acceleration model an input gain 40 % low, which made
later presses on the flat table cross the limit): the feed rate slows the path so that its
reference runs into none faster than ``v_a + k max(g - g_0, 0)``
(``mujoco.path.approach_speed``, ``guard_rate`` and ``part_tolerance`` plus ``crease_ramp``,
``g`` the gap to it), and the controller's guard
(:meth:`~robot_safety.plants.arm_controller.ArmController.track`) keeps the tool's own approach
there against the PD's lag and friction; in a corner the path moves at ``v_a`` until the ball
is out of it (``guarded_steps`` counts the steps a guard acted). While a guard holds the tool
back, the path moves at ``v_a`` at most too (``mujoco.path.guard_hold``; ``guard_hold_steps``
counts the steps it slowed the path): off a plate's far edge the guard holds the ball just
above the table while the reference runs along the table, and a reference running on at the
path's speed built a lead the tangential PD threw the tool through when the corner formed and
the guard let go (traced: forward at over 100 mm/s, into the table at 28-37 mm/s). It still
moves, at ``v_a``: the reference's lead is what carries the ball up a near edge against
friction once it touches (with the path stopped instead, the ball stalled in that corner).

The task (``mujoco.path``; :mod:`robot_safety.paths`): the tool starts ``mujoco.start_gap``
above the believed surface at ``mujoco.path.start``, its axis along the inward normal (inverse
kinematics, unless ``arm.q0`` is given); the nominal force controller and the filter drive the
approach, the impact and the press along the normal (the AxisPlant interface is the same:
``measured()`` and ``true_state()`` along the current normal); from ``mujoco.path.start_time``
the reference of the tool's centre moves along the believed surface (a line, an arc) at
``mujoco.path.speed``. The controller's 5 other task axes track it: the tangential position
and velocity on the plane normal to the current believed normal, the orientation turning the
tool axis onto the believed normal at the tool (low-passed, ``mujoco.path.normal_smoothing``:
a jump at a concave corner becomes a turn; and turning at most ``mujoco.path.axis_rate``: the
true world's joints carry armature, damping and dry friction the controller does not model
(``mujoco.armature``, ``joint_damping``, ``frictionloss``), so the wrist realises a fast turn
late, and the orientation error spills into the tool's position; before the cap the axis
swung 45 degrees towards a plate edge's normal within 0.15 s, the guards' braking went
unrealised, and the ball hit the edge at 30 mm/s). The normal's turn along the tool's measured
motion, ``c = ndot . v`` (``ndot`` the believed normal's backward difference over a period;
``v^2 / rho`` over a convex edge of radius ``rho``; left out when the normal jumps by more than
:data:`MAX_NORMAL_STEP`, a corner), is fed forward: the
penetration ``x = r - d(c)`` has ``xddot = -n . a - ndot . v``, so the task asks ``n . a =
-(y + c)`` for the outer loop's ``y``. The tangential path error ``|P_t (c_ref
- c_true)|`` (``P_t`` normal to the reference's normal) is recorded per step (``path_error``)
and summarised in the counters (``path_error_rms_um``, ``path_error_max_um`` over the
``path_error_steps`` steps the path is under way, or the whole episode without one; 0 steps
when a feed hold kept the path from moving at all).

The wrist F/T sensor (:class:`~robot_safety.plants.arm_sensors.WristForceTorqueCompensation`):
MuJoCo's force sensor at the tool's mount reads the flange's force on the tool, the tool's
weight and inertia included. At each episode's first sample (at rest in free space, the arm held
by its gravity torques) it is tared; each step the weight's turn since the tare and the inertia
``m a_c`` are compensated (``m`` the tool mass of the config; ``a_c`` the acceleration of the
tool's centre estimated from the encoders: the controller's measured velocity of it differenced
over a period and low-passed at ``mujoco.accel_lowpass_hz``; the commanded acceleration would
carry the controller's steady model error, ~0.5 m/s^2 on the Panda, i.e. 0.1 N of a 0.2 kg
tool), and the contact force is projected on the believed normal; then the
:class:`~robot_safety.sensors.ForceSensor` adds the noise, low-pass, delay and faults of
``arm.model_error.force_noise_std``, ``sensor.*`` and ``faults.*``.
How well the compensation works: the compensated reading before the force sensor's own noise
(``f_wrist`` of the trajectory) against the engine's summed normal force, filter ``none``, 10 s,
measured on this machine (RMS / max [N]; the joint encoders' noise on, 1e-5 rad and 1e-4 rad/s,
in brackets without it):

============================================  =================  =================
phase (``panda_mj_wipe``, k = 1e4 N/m)         RMS [N]            max [N]
============================================  =================  =================
free space after the tare (80 steps)           0.017 (0.0001)     0.042 (0.0003)
impact, first 0.2 s of contact                 0.051 (0.046)      0.63 (0.61)
static and slow press before the path          0.018 (0.0001)     0.060 (0.001)
sliding at 5 cm/s, mu = 0.5, away from edges   0.018 (0.0003)     0.074 (0.011)
over the plate's edges, one contact point      0.025              0.40
two contact points (a concave corner)          3.8                9.5
============================================  =================  =================

On ``panda_mj_press`` (k = 1e3) the impact gives 0.018 / 0.061 N. What remains: the encoders'
velocity noise differenced (0.017 N RMS for the 0.2 kg tool, added to the sensor's noise in
``force_noise_std``); at a stiff impact the one-period lag of the differenced acceleration
while the deceleration builds up; friction's tangential force where the believed and
the true normal part. At a concave corner, where the ball touches the table and the plate's
edge at once, the TRUE force of the metrics is the SUM of the two normal forces (as MuJoCo's
touch sensor reports it); the table's "two contact points" row is the one-axis reading of the
believed nearest part's normal. The reading along the corner's axis divided by its projection
bounds that sum from above (over the corner steps of ``panda_mj_wipe``, friction 0.5 and a
bound of 1.0: 0.09-0.37 N above it), at the price of reading up to ``1 / gamma`` (about 1.9
there) times the sum.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pinocchio as pin

from robot_safety.config import MujocoConfig, ScenarioConfig
from robot_safety.contact import KelvinVoigt, check_integrable
from robot_safety.errors import ConfigError, ScenarioError
from robot_safety.plants.arm import (
    MAX_START_PENETRATION,
    ArmPlant,
    check_tool_facing,
    load_arm_and_frame,
)
from robot_safety.plants.arm_controller import ArmController
from robot_safety.plants.arm_sensors import WristForceTorqueCompensation
from robot_safety.plants.arm_world import ArmWorld
from robot_safety.plants.base import AxisState
from robot_safety.robot import robot_spec, start_posture
from robot_safety.sensors import lowpass_gain
from robot_safety.workpiece import (
    Assembly,
    Plane,
    Workpiece,
    contact_axis,
    make_workpiece,
    rotation_from_rpy,
    workpiece_arrays,
)
from robot_safety.wrench_bound import summed_normal_bound

#: Gain of the low-pass on the task's disturbance acceleration the guards count (a time
#: constant of about 6 control periods) [-].
DISTURBANCE_GAIN: float = 0.15

#: A believed normal that turned further in one control period [rad] crossed a corner (a jump,
#: not a curvature): no curvature is fed forward that period.
MAX_NORMAL_STEP: float = 0.1

#: The compensated normal force [N] above which a step of one part in contact measures the
#: friction it asks (the tangential over the normal part of the wrist's contact force): at
#: 0.02 N of the compensation's noise the ratio is read within 0.02 there.
FRICTION_CHECK_FORCE: float = 1.0

#: What the compensated wrench's error may add to a contact's friction force [N]: the friction
#: cones of the wrench's bound are widened by it (``robot_safety.wrench_bound``), by the first
#: of these that explains the wrench: five times the compensation's 0.02 N RMS in contact,
#: then its largest error at an impact (0.6 N, the module's table). A wrench neither explains
#: (friction beyond the cones, a part not counted, a larger error) keeps the projection's bound:
#: a wider cone could then read less than the sum (measured: 0.21 N at friction 1.5 with 2 N).
WRENCH_SLACKS: tuple[float, ...] = (0.1, 0.6)

#: The bytes of three floats, as those of a (3,) float array (``ndarray.tobytes``).
_pack3 = struct.Struct("3d").pack


def turn_at_most(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
                 step: float) -> tuple[float, float, float]:
    """The unit vector ``b`` turned back towards the unit vector ``a`` to at most ``step`` [rad].

    On the great circle from ``a`` to ``b`` (spherical interpolation), in plain floats; ``b``
    itself where it lies within ``step`` of ``a``.
    """
    cos = a0 * b0 + a1 * b1 + a2 * b2
    if cos >= math.cos(step):
        return b0, b1, b2
    angle = math.acos(max(cos, -1.0))
    sin = math.sin(angle)
    if sin < 1e-12:  # opposite: no great circle defined; keep a
        return a0, a1, a2
    wa, wb = math.sin(angle - step) / sin, math.sin(step) / sin
    c0, c1, c2 = wa * a0 + wb * b0, wa * a1 + wb * b1, wa * a2 + wb * b2
    norm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    return c0 / norm, c1 / norm, c2 / norm


def turn_tool_axis(R_start: np.ndarray, tool_axis: np.ndarray) -> np.ndarray:
    """``R_start`` turned by the smallest rotation taking its z axis onto ``tool_axis`` (3,)."""
    z = R_start[:, 2]
    z0, z1, z2 = z.tolist()
    t0, t1, t2 = tool_axis.tolist()
    w = np.array([z1 * t2 - z2 * t1, z2 * t0 - z0 * t2, z0 * t1 - z1 * t0])
    s = math.sqrt(float(w.dot(w)))
    c = float(z.dot(tool_axis))
    if s < 1e-12:
        return R_start if c > 0.0 else pin.exp3(math.pi * R_start[:, 0]).dot(R_start)
    return pin.exp3(w * (math.atan2(s, c) / s)).dot(R_start)


#: Name of the task frame added to the controller's model at the tool's contact point.
TASK_FRAME = "rs_tool_centre"

#: ``MujocoWorld`` argument -> the config key it comes from (for its error messages).
_WORLD_KEYS: dict[str, str] = {
    "stiffness": "contact.true.k", "damping": "contact.true.b", "friction": "mujoco.friction",
    "substeps": "mujoco.substeps", "armature": "mujoco.armature",
    "joint_damping": "mujoco.joint_damping", "frictionloss": "mujoco.frictionloss",
    "tool_mass": "mujoco.tool.mass", "tool.radius": "mujoco.tool.radius",
    "tool.thickness": "mujoco.tool.thickness"}


def workpieces_of(mc: MujocoConfig) -> list[Workpiece]:
    """The TRUE workpieces of a ``[mujoco]`` section (its enabled plane, box, cylinder, sphere).

    Raises:
        ConfigError: none is enabled, or one is not physical.
    """
    parts: list[Workpiece] = []
    if mc.plane.enabled:
        parts.append(make_workpiece({"shape": "plane", "point": mc.plane.point,
                                     "normal": mc.plane.normal}, "mujoco.plane"))
    if mc.box.enabled:
        parts.append(make_workpiece({"shape": "box", "center": mc.box.center,
                                     "half_sizes": mc.box.half_sizes,
                                     "rotation": rotation_from_rpy(mc.box.rpy)}, "mujoco.box"))
    if mc.cylinder.enabled:
        parts.append(make_workpiece({"shape": "cylinder", "center": mc.cylinder.center,
                                     "axis": mc.cylinder.axis, "radius": mc.cylinder.radius,
                                     "half_length": mc.cylinder.half_length},
                                    "mujoco.cylinder"))
    if mc.sphere.enabled:
        parts.append(make_workpiece({"shape": "sphere", "center": mc.sphere.center,
                                     "radius": mc.sphere.radius}, "mujoco.sphere"))
    if not parts:
        raise ConfigError("mujoco: no workpiece; enable one of mujoco.plane, mujoco.box, "
                          "mujoco.cylinder, mujoco.sphere")
    return parts


def controller_model(model_hat: pin.Model, tcp: pin.Frame, tool: Any, tool_mass: float,
                     point_in_tool: np.ndarray) -> tuple[pin.Model, int]:
    """The controller's model with the tool as a known payload and a task frame on the tool.

    Args:
        model_hat: the controller's (perturbed) model; copied.
        tcp: the contact frame the tool is mounted at.
        tool: the tool (:class:`~robot_safety.mujoco_world.Tool`).
        tool_mass: its mass [kg].
        point_in_tool: the task frame's origin in the tool frame (3,) [m].

    Returns:
        The model and the task frame's id.
    """
    model = model_hat.copy()
    joint = int(tcp.parentJoint)
    placement = tcp.placement
    if tool_mass > 0.0:
        R = np.array(placement.rotation)
        payload = pin.Inertia(tool_mass, np.array(placement.act(tool.centre_in_tool)),
                              R @ np.diag(tool.inertia_about_centre(tool_mass)) @ R.T)
        model.inertias[joint] = model.inertias[joint] + payload
    frame = pin.Frame(TASK_FRAME, joint, model.getFrameId(tcp.name),
                      placement * pin.SE3(np.eye(3), np.asarray(point_in_tool, dtype=float)),
                      pin.FrameType.OP_FRAME)
    return model, int(model.addFrame(frame))


class MujocoArmWorld(ArmWorld):
    """MuJoCo's arm behind the :class:`ArmWorld` interface, its contact state from the geometry.

    The TRUE contact state: the engine's summed normal force (``f_c = -sum f_n <= 0``) and the
    penetration ``x = r - d(c)`` of the tool's contact point ``c`` (a ball tip's centre, a
    disc's face centre with ``r = 0``) into the TRUE surface, ``xdot = -(n . v_c)``.

    Args:
        world: the MuJoCo world (its tool and workpieces).
        surface: the TRUE surface (the world's workpieces as one).
    """

    def __init__(self, world: Any, surface: Workpiece) -> None:
        self.mujoco = world
        self.dt = float(world.dt)
        self._surface = surface
        self._radius = float(world.tool.reach)
        self._q_lower = np.array(world.arm.model.lowerPositionLimit, dtype=float)
        self._q_upper = np.array(world.arm.model.upperPositionLimit, dtype=float)
        self.reset(world.q, world.v)

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state, held still by the gravity torques (the F/T sensor's tare state)."""
        self.mujoco.reset(q, v)
        self.mujoco.hold(self.mujoco.bias_torques())
        self._update()

    def step(self, tau: np.ndarray) -> None:
        """Advance one control period with ``tau`` (nv,) [N m] held."""
        self.mujoco.step(tau)
        self._update()

    @property
    def q(self) -> np.ndarray:
        """Joint positions (nq = nv,)."""
        return self._q

    @property
    def v(self) -> np.ndarray:
        """Joint velocities (nv,)."""
        return self._v

    @property
    def p_tcp_in_world(self) -> np.ndarray:
        """The TCP's TRUE position (3,) [m]."""
        return self._p_tcp

    @property
    def at_stop(self) -> bool:
        """A joint is at or past an end of its range (MuJoCo's soft limits)."""
        q = self._q
        return bool(np.count_nonzero(q <= self._q_lower) or np.count_nonzero(q >= self._q_upper))

    @property
    def contact_point_in_world(self) -> np.ndarray:
        """The tool's contact point ``c`` (3,) [m] (a ball tip's centre)."""
        return self._c

    @property
    def normal_in_world(self) -> np.ndarray:
        """The TRUE surface's outward normal at the closest point to ``c`` (3,)."""
        return self._n

    @property
    def surface(self) -> Workpiece:
        """The TRUE surface."""
        return self._surface

    @property
    def contacts(self) -> int:
        """Active contact points."""
        return self._contacts

    def true_state(self) -> AxisState:
        """Penetration and rate from the TRUE geometry; the engine's summed normal force."""
        return self._state

    def contact_force_in_world(self) -> np.ndarray:
        """The engine's summed contact force on the tool, friction included (3,) [N]."""
        return np.asarray(self.mujoco.contact_force_in_world())

    def ft_force(self) -> np.ndarray:
        """The wrist F/T sensor's force (3,) [N] in its axes."""
        return np.asarray(self.mujoco.ft_force())

    def ft_torque(self) -> np.ndarray:
        """The wrist F/T sensor's torque about its site (3,) [N m] in its axes."""
        return np.asarray(self.mujoco.ft_reading().torque)

    def _update(self) -> None:
        w = self.mujoco
        self._q, self._v = w.q, w.v
        self._p_tcp = w.tcp_position_in_world()
        self._c, v_c = w.tool_point_in_world()
        axis = contact_axis(self._surface, self._c, self._radius)
        n = axis.normal_in_world
        force = w.normal_force()
        self._n, self._contacts = n, force.contacts
        self._state = AxisState(axis.x, -axis.gain * float(n.dot(v_c)), -force.force)


class MujocoPlant(ArmPlant):
    """A serial arm with MuJoCo as its TRUE world, a wrist F/T sensor, a path along the part.

    The module docstring gives the world, the controller's beliefs, the task and the sensor.

    Attributes:
        world: the TRUE world (:class:`MujocoArmWorld`).
        believed_surface: the controller's model of the parts.
        reference: the tool centre's reference at every control step.
        wrist: the F/T sensor's compensation.
    """

    world: MujocoArmWorld

    def __init__(self, cfg: ScenarioConfig) -> None:
        """Build the MuJoCo world, the sensors, the controller and the task.

        Args:
            cfg: the scenario; uses ``arm``, ``mujoco``, ``contact``, ``sensor``, ``faults``,
                ``sim``.

        Raises:
            ConfigError: a contact law other than Kelvin-Voigt, no workpiece, an unknown robot,
                frame or tool, a path or a posture that cannot be built.
            ScenarioError: the tool starts inside the TRUE surface or faces away from it.
        """
        from robot_safety.mujoco_world import MujocoWorld, make_tool
        from robot_safety.paths import SpeedProfile, centre_reference, make_path

        if cfg.contact.true.law != "kelvin_voigt":
            raise ConfigError(
                f"contact.true.law: '{cfg.contact.true.law}' does not apply to plant = "
                f"'mujoco', whose contact is MuJoCo's soft contact calibrated to a spring-"
                f"damper (Kelvin-Voigt) of contact.true.k and contact.true.b per contact "
                f"point; use law = 'kelvin_voigt', or plant = 'arm' for other laws")
        mc, ac = cfg.mujoco, cfg.arm
        arm, frame = load_arm_and_frame(ac)
        sizes = {"radius": mc.tool.radius}
        if mc.tool.shape == "disc":
            sizes["thickness"] = mc.tool.thickness
            if mc.box.enabled:
                # measured: a disc wiped over a plate's edge passed the limit by 9-40 N
                raise ConfigError(
                    "mujoco.tool.shape: a 'disc' tool with mujoco.box.enabled = true: the "
                    "controller models a disc by its face's centre, and its rim meets the "
                    "box's edges where that model does not see it (its contact points and "
                    "stiffness change there); use shape = 'sphere' for a path over edges, or "
                    "disable the box")
        tool = make_tool(mc.tool.shape, "mujoco.tool.shape", **sizes)
        radius, point_in_tool = tool.reach, tool.reference_point_in_tool
        self.tool = tool
        parts = workpieces_of(mc)
        self.workpieces = tuple(parts)
        self._offset = cfg.contact.surface_offset  # [m]
        true_surface = Assembly(tuple(parts))
        self.believed_surface = true_surface.shifted(-self._offset)
        pc = mc.path
        path = make_path(pc.kind, start=pc.start, end=pc.end, center=pc.center, axis=pc.axis,
                         length=pc.length)
        self.path = path
        self.profile = SpeedProfile(path.length, pc.speed, pc.accel, pc.start_time)
        self.reference = centre_reference(self.believed_surface, path, self.profile, radius,
                                          cfg.sim.dt, cfg.sim.n_steps)
        ref = self.reference
        n0, c0 = ref.normal[0], ref.centre[0]
        self._normal_in_world = n0.copy()
        # the tool's contact point mc.start_gap above the believed surface, its axis along -n
        tcp_start = c0 + mc.start_gap * n0 - radius * n0
        if ac.q0:
            q0 = start_posture(arm, ac.q0)
        else:
            from robot_safety.ik import find_start_posture

            spec = None if ac.urdf else robot_spec(ac.robot)
            # from the spec's posture (elbow up, tool down) when there is one: the nearest
            # solution, not a far branch found from the neutral configuration
            q_initial = start_posture(arm, spec.q0) if spec is not None and spec.q0 else None
            try:
                q0 = find_start_posture(arm, frame, n0, tcp_start, q_initial=q_initial).q
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("arm.tcp_start", "mujoco.path.start", 1)
                                  ) from None
        self._setup_arm(cfg, arm, frame, q0)
        fid = self._fid
        model_hat, task_fid = controller_model(self._model_hat, arm.model.frames[fid], tool,
                                               mc.tool.mass, point_in_tool)
        self._model_hat = model_hat
        try:
            world = MujocoWorld(
                arm, frame, workpieces=parts, tool=tool, stiffness=cfg.contact.true.k,
                damping=cfg.contact.true.b, friction=mc.friction, dt=self.dt,
                substeps=mc.substeps, armature=mc.armature, joint_damping=mc.joint_damping,
                frictionloss=mc.frictionloss, tool_mass=mc.tool.mass,
                package_dirs=ac.package_dirs)
        except ConfigError as exc:
            message = str(exc)
            for arg, key in _WORLD_KEYS.items():
                if message.startswith(arg + ":"):
                    message = key + message[len(arg):]
                    break
            raise ConfigError(message) from None
        self.world = MujocoArmWorld(world, true_surface)
        self._radius = radius

        data = self._model.createData()
        pin.framesForwardKinematics(self._model, data, q0)
        R0 = np.array(data.oMf[fid].rotation)
        check_tool_facing(R0, n0, frame, f"the believed normal {np.round(n0, 4).tolist()} at "
                          f"mujoco.path.start", "change arm.q0")
        self._R_start = R0
        self._axis_gain = (1.0 - math.exp(-self.dt / pc.normal_smoothing)
                           if pc.normal_smoothing > 0.0 else 1.0)
        # the largest turn of the tool axis in one period [rad] (0: no limit)
        self._axis_step = pc.axis_rate * self.dt
        self._guard_hold = pc.guard_hold
        self.world.reset(q0, np.zeros(self._nv))
        x_start = self.world.true_state().x
        if x_start > MAX_START_PENETRATION:
            raise ScenarioError(
                f"the tool starts {x_start * 1e3:.3f} mm inside the TRUE surface (at most "
                f"{MAX_START_PENETRATION * 1e3:.1f} mm allowed): raise mujoco.start_gap (= "
                f"{mc.start_gap} m) above contact.surface_offset (= {self._offset} m), or move "
                f"mujoco.path.start / arm.q0")
        self.controller = controller = ArmController(
            model_hat, task_fid, axis_mass=ac.axis_mass, kp_pose=ac.kp_pose, kd_pose=ac.kd_pose,
            kp_posture=ac.kp_posture, kd_posture=ac.kd_posture, q_posture=q0,
            normal_in_world=n0, p_ref_in_world=c0, R_ref_in_world=R0)
        self._task_fid = task_fid
        self._pd_ref = ac.kp_pose * ref.centre + ac.kd_pose * ref.velocity  # kp c + kd v
        self._kp_ref = ac.kp_pose * ref.centre  # the same at rest
        # joint-sensor noise seen on the contact axis at the start posture: |J_n| sigma
        data_hat = model_hat.createData()
        jac = pin.computeFrameJacobian(model_hat, data_hat, q0, task_fid,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        jn0 = jac[:3].T @ n0
        err = ac.model_error
        self.axis_noise_std = (float(np.linalg.norm(jn0)) * err.q_noise_std,
                               float(np.linalg.norm(jn0)) * err.v_noise_std)
        self.wrist = WristForceTorqueCompensation(mc.tool.mass)
        if mc.accel_lowpass_hz >= 0.5 / self.dt:
            raise ConfigError(f"mujoco.accel_lowpass_hz: {mc.accel_lowpass_hz:g} Hz is at or "
                              f"above the Nyquist rate {0.5 / self.dt:g} Hz of sim.dt")
        self._accel_gain = a = lowpass_gain(mc.accel_lowpass_hz, self.dt)
        # the reading's noise: the sensor's and the inertia compensation's (the noise of the
        # measured normal velocity, differenced and low-passed: a variance gain 2 a^2 / (2 - a))
        sigma_inertia = (mc.tool.mass * self.axis_noise_std[1] / self.dt
                         * math.sqrt(2.0 * a * a / (2.0 - a)))
        self.force_noise_std = math.hypot(ac.model_error.force_noise_std, sigma_inertia)
        check_integrable(KelvinVoigt(cfg.contact.true.k, cfg.contact.true.b), cfg.f_limit,
                         self.mass, self.dt, "raise arm.axis_mass to at least {mass} kg or "
                         "shorten sim.dt by a factor of at least {factor}")
        self._path_kind = path.kind
        self._inv_dt = 1.0 / self.dt
        controller.approach_speed, controller.guard_rate = pc.approach_speed, pc.guard_rate
        # within the tolerance and the corner ramp the tool runs into a part at v_a
        controller.guard_tolerance = pc.part_tolerance + pc.crease_ramp
        self._friction_bound = pc.friction_bound
        # the friction the corner's reading bound counts: the configured bound, raised to the
        # largest ratio the wrist has measured on one part (over every episode)
        self._friction_used = pc.friction_bound
        # friction matters to the reading's bound only where corners can form
        self._several_parts = len(self.workpieces) > 1
        # a ball's contacts lie at c - r n_i: the wrist's torque about its centre is their
        # friction's (robot_safety.wrench_bound); the lever s - c to the sensor, in its axes
        self._wrench = pc.wrench_bound and self.tool.shape == "sphere"
        self._lever = (np.array([0.0, 0.0, -self.tool.extent]) - self.tool.centre_in_tool)
        self._crease_ramp = pc.crease_ramp
        # parts within this gap are guarded: where the path's speed could outrun the guard
        self._lookahead = controller.guard_tolerance + 2.0 * pc.speed / pc.guard_rate + 0.001
        self._speed_ref = np.linalg.norm(ref.velocity, axis=1).tolist()
        self._normal_ref = ref.normal.tolist()
        # the normal turns only on a curved part or around a box's edges
        self._curved = not all(isinstance(w, Plane) for w in parts)
        self.reset(np.random.default_rng(cfg.seed))

    # ------------------------------------------------------------------ AxisPlant

    def reset(self, rng: np.random.Generator) -> None:
        """Back to the start at rest in free space; the F/T sensor is tared at the first sample.

        Args:
            rng: generator of every measurement noise sample of the episode.
        """
        self._k = 0
        self._k_path = 0  # the path's clock [steps]: paused while the filter holds
        self._s_path = 0.0  # ... its fraction of a step: slowed by the guards' feed rate
        self._feed = 1.0  # the feed rate of the last step [-]
        self._guarded_steps = 0  # steps a guard held the tool back
        self._guard_hold_steps = 0  # steps a guard's hold slowed the path to v_a
        self._disturbed = True  # the guards' disturbance estimate may be nonzero
        self._g_last = tuple(self._normal_in_world.tolist())
        self._holding = False
        self.controller.guarded = False  # no guard acted before the episode's first step
        self._tare_pending = True
        self._f_wrist = 0.0
        self._path_sq, self._path_steps, self._path_max = 0.0, 0, 0.0
        # the friction the contacts asked: steps read, the largest ratio, steps beyond the bound
        self._friction_steps, self._friction_max, self._friction_beyond = 0, 0.0, 0
        # steps the wrench bounded several parts' force, and those it read less than the axis
        self._wrench_steps, self._wrench_tighter = 0, 0
        self._a_tool = np.zeros(3)  # the tool centre's acceleration estimate [m/s^2]
        self._n_axis = tuple(self._normal_in_world.tolist())  # the normal the tool axis follows
        self._axis_key = self._normal_in_world.tobytes()
        self._R_ref = self._R_start
        self._v_tool = np.zeros(3)
        super().reset(rng)

    def hold_task(self, holding: bool) -> None:
        """Pause the path while the safety filter's fallback acts (a feed hold)."""
        self._holding = holding

    def step(self, u: float) -> None:
        """Apply the commanded normal force ``u`` [N] (``> 0`` pushes into the surface).

        The path's clock advances at the feed rate unless the filter holds
        (:meth:`hold_task`).
        """
        self._k += 1
        if not self._holding:
            if self._feed == 1.0:
                self._k_path += 1
            else:  # slowed: the clock in fractions of a step
                self._s_path += self._feed
                whole = int(self._s_path)
                self._k_path += whole
                self._s_path -= whole
        super().step(u)
        if self.controller.guarded:
            self._guarded_steps += 1

    def extras(self) -> dict[str, np.ndarray]:
        """The TRUE state now: ``q``, ``v``, ``p_tcp``, and the task's signals.

        Returns:
            Also ``path_error`` [m] (the tangential error of the tool's centre from its
            reference), ``path_ref`` (3,) [m] (the reference), ``normal_true`` (3,) (the TRUE
            surface's normal at the tool), ``contacts`` (active contact points) and
            ``f_wrist`` [N] (the compensated F/T reading on the believed normal, before the
            force sensor's noise, filter, delay and faults).
        """
        world = self.world
        return {"q": world.q.copy(), "v": world.v.copy(), "p_tcp": world.p_tcp_in_world.copy(),
                "path_error": np.array(self._path_error), "path_ref": self._c_ref.copy(),
                "normal_true": world.normal_in_world.copy(),
                "contacts": np.array(world.contacts), "f_wrist": np.array(self._f_wrist)}

    def constants(self) -> dict[str, np.ndarray]:
        """The workpieces (TRUE poses), the tool, the start normal and the arm.

        Returns:
            ``normal`` (3,) (the believed normal at the path's start), ``plane_point`` (3,) [m]
            (the TRUE surface point below the tool's start), the arrays of
            :func:`~robot_safety.workpiece.workpiece_arrays`, ``tool_shape``, ``tool_size``
            (radius, thickness) [m], ``path_kind`` and :meth:`ArmPlant.arm_constants`.
        """
        ref_c = self.reference.centre[0]
        true_point = self.world.surface.closest_point(ref_c)
        thickness = float(getattr(self.tool, "thickness", 0.0))
        radius = float(getattr(self.tool, "radius", 0.0))
        return {"normal": self._normal_in_world.copy(), "plane_point": true_point,
                **workpiece_arrays(self.workpieces), "tool_shape": np.array(self.tool.shape),
                "tool_size": np.array([radius, thickness]),
                "path_kind": np.array(self._path_kind), **self.arm_constants()}

    def counters(self) -> dict[str, int]:
        """The arm's counters, the path error [um] and MuJoCo's warnings."""
        rms = math.sqrt(self._path_sq / self._path_steps) if self._path_steps else 0.0
        warnings = sum(self.world.mujoco.mujoco_warnings().values())
        # path_error_steps says over how many steps: 0 when the path never moved in the
        # episode (a feed hold throughout), where the error of 0 says nothing
        return {**super().counters(), "path_error_rms_um": int(round(1e6 * rms)),
                "path_error_max_um": int(round(1e6 * self._path_max)),
                "path_error_steps": int(self._path_steps),
                "guarded_steps": int(self._guarded_steps),
                "guard_hold_steps": int(self._guard_hold_steps),
                "friction_checked_steps": int(self._friction_steps),
                "friction_ratio_max_permille": int(round(1e3 * self._friction_max)),
                "friction_beyond_bound_steps": int(self._friction_beyond),
                "friction_bound_used_permille": int(round(1e3 * self._friction_used)),
                "wrench_bound_steps": int(self._wrench_steps),
                "wrench_bound_tighter_steps": int(self._wrench_tighter),
                "mujoco_warnings": int(warnings)}

    # ------------------------------------------------------------------ internals

    def _check_friction(self, reading: np.ndarray, R_hat: np.ndarray, n: np.ndarray,
                        f_n: float) -> None:
        """Count the friction one part in contact asks against ``mujoco.path.friction_bound``.

        The wrist's contact force ``F`` (compensated, as its normal part ``f_n = n . F``)
        has the tangential part ``|F - f_n n|``; Coulomb friction keeps it within ``mu f_n``
        whether the tool slides or sticks, so a ratio beyond the bound shows friction (or a
        normal) the corner's reading bound does not cover: from then on that bound counts the
        ratio instead (it only grows, over every episode).
        """
        F = self.wrist.contact_force_in_world(reading, R_hat, self._a_tool)
        f0, f1, f2 = F.tolist()
        n0, n1, n2 = n.tolist()
        along = f0 * n0 + f1 * n1 + f2 * n2
        t0, t1, t2 = f0 - along * n0, f1 - along * n1, f2 - along * n2
        ratio = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2) / f_n
        self._friction_steps += 1
        if ratio > self._friction_max:
            self._friction_max = ratio
        if ratio > self._friction_bound:
            self._friction_beyond += 1
            if ratio > self._friction_used:
                self._friction_used = ratio

    def _sensed_force(self) -> float:
        """The compensated wrist reading on the believed normal (0 before the tare)."""
        return self._f_wrist

    def _sense(self) -> None:
        """Encoders, the controller's kinematics, the believed contact, the task, the F/T."""
        world, sensors, controller = self.world, self.sensors, self.controller
        q_m, v_m = sensors.read_joints(world.q, world.v)
        controller.observe(q_m, v_m, sensors.z_m)
        c_hat, v_hat = controller.p_in_world, controller.twist[:3]
        axis = contact_axis(self.believed_surface, c_hat, self._radius, self._lookahead,
                            self._friction_used, self._crease_ramp)
        n, gain = axis.normal_in_world, axis.gain
        ref = self.reference
        last = len(ref.t) - 1
        k = min(self._k_path, last)
        c_ref = ref.centre[k]
        frac = self._s_path if k < last else 0.0
        if frac:
            c_ref = c_ref + frac * (ref.centre[k + 1] - c_ref)
        # the feed rate: the path's reference runs into no part it does not touch faster
        # than the guard admits at the tool's gap to it (module docstring)
        feed = 1.0
        if axis.clear and self._speed_ref[k] > 0.0:
            v_ref = ref.velocity[k]
            for gap, m in axis.clear:
                approach = -float(m.dot(v_ref))
                if approach > 0.0:
                    feed = min(feed, controller.admitted_speed(gap) / approach)
        # in a corner (out of it at v_a), or a guard held the tool back this step: the
        # reference moves at v_a at most
        held = self._guard_hold and controller.guarded
        if (gain != 1.0 or held) and self._speed_ref[k] > 0.0:
            slow = controller.approach_speed / self._speed_ref[k]
            if slow < feed:
                feed = slow
                if gain == 1.0:  # the guard's hold alone slowed it
                    self._guard_hold_steps += 1
        self._feed = feed
        # the axis's turn along the tool's motion: c = gdot . v with g = G n the gradient of
        # the penetration, by a backward difference (module docstring); in plain floats
        n0, n1, n2 = n.tolist()
        grad = n if gain == 1.0 else gain * n
        g0, g1, g2 = (n0, n1, n2) if gain == 1.0 else (gain * n0, gain * n1, gain * n2)
        curvature = 0.0
        if self._curved:
            l0, l1, l2 = self._g_last
            d0, d1, d2 = g0 - l0, g1 - l1, g2 - l2
            if d0 * d0 + d1 * d1 + d2 * d2 < MAX_NORMAL_STEP**2:  # else a corner: no curvature
                v0, v1, v2 = v_hat.tolist()
                curvature = (d0 * v0 + d1 * v1 + d2 * v2) * self._inv_dt
        self._g_last = (g0, g1, g2)
        # the tool axis follows the believed normal at the tool, low-passed
        a0, a1, a2 = self._n_axis
        w = self._axis_gain
        m0, m1, m2 = a0 + w * (n0 - a0), a1 + w * (n1 - a1), a2 + w * (n2 - a2)
        norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        m0, m1, m2 = m0 / norm, m1 / norm, m2 / norm
        if self._axis_step:  # ... and turning at most mujoco.path.axis_rate
            m0, m1, m2 = turn_at_most(a0, a1, a2, m0, m1, m2, self._axis_step)
        key = _pack3(m0, m1, m2)
        if key != self._axis_key:  # it turned: a new orientation reference
            self._R_ref = turn_tool_axis(self._R_start, np.array([-m0, -m1, -m2]))
            self._axis_key = key
        self._n_axis = (m0, m1, m2)
        # held: the reference stays where it is, at rest (no velocity feed-forward)
        if frac or feed < 1.0:
            kp, kd = controller.kp_pose, controller.kd_pose
            pd_ref = kp * c_ref + (0.0 if self._holding else kd * feed) * ref.velocity[k]
        else:
            pd_ref = self._kp_ref[k] if self._holding else self._pd_ref[k]
        controller.track(n, pd_ref, self._R_ref, curvature, gain, axis.projection, axis.clear)
        R_hat = controller.R_in_world
        reading = world.ft_force()
        if self._tare_pending:  # at rest in free space: the episode's first sample
            self.wrist.tare(reading, R_hat, world.ft_torque(), self._lever)
            self._tare_pending = False
        elif self._accel_gain == 1.0:  # its acceleration: the velocity differenced
            self._a_tool = (v_hat - self._v_tool) * self._inv_dt
        else:  # ... and low-passed
            self._a_tool += self._accel_gain * ((v_hat - self._v_tool) * self._inv_dt
                                                - self._a_tool)
        self._v_tool = v_hat  # a view of this period's own twist
        if axis.clear:  # the guards' disturbance: realised less commanded, low-passed
            controller.disturbance += DISTURBANCE_GAIN * (
                self._a_tool - controller.a_task[:3] - controller.disturbance)
            self._disturbed = True
        elif self._disturbed:
            controller.disturbance[:] = 0.0
            self._disturbed = False
        f_wrist = self.wrist.normal_force(reading, R_hat, self._a_tool, n)
        if (f_wrist < -FRICTION_CHECK_FORCE and gain == 1.0 and axis.ahead is None
                and self._several_parts):
            self._check_friction(reading, R_hat, n, -f_wrist)
        projection = axis.projection
        # along the axis of several parts: the bound on their summed force
        if projection != 1.0:
            f_wrist /= projection
        if axis.ahead is not None:  # a corner ahead: blended into its bound, no jump at it
            u_j, gamma_j, w = axis.ahead
            f_j = self.wrist.normal_force(reading, R_hat, self._a_tool, u_j) / gamma_j
            f_wrist += w * (f_j - f_wrist)
            projection = 1.0 / ((1.0 - w) / projection + w / gamma_j)
        if axis.normals and self._wrench:  # the wrench's own bound, where it is tighter
            F = self.wrist.contact_force_in_world(reading, R_hat, self._a_tool)
            tau = self.wrist.contact_torque_in_world(reading, world.ft_torque(), R_hat,
                                                     self._lever)
            # the least slack that explains the wrench
            bound = summed_normal_bound(F, tau, axis.normals, self._radius,
                                        self._friction_used, WRENCH_SLACKS, axis.depths)
            self._wrench_steps += 1
            if bound is not None and -bound > f_wrist:
                f_wrist = -bound
                self._wrench_tighter += 1
        self._f_wrist = f_wrist
        f_meas = sensors.read_force(f_wrist)
        self._f_meas = f_meas
        # another part within the guards' reach: no sample of the axis's models there
        self._meas = AxisState(axis.x, -float(grad.dot(v_hat)), f_meas, projection,
                               bool(axis.clear))
        # the tangential error of the TRUE tool centre from the reference, in plain floats
        r0, r1, r2 = self._normal_ref[k]
        c0, c1, c2 = c_ref.tolist()
        p0, p1, p2 = world.contact_point_in_world.tolist()
        e0, e1, e2 = c0 - p0, c1 - p1, c2 - p2
        along = e0 * r0 + e1 * r1 + e2 * r2
        e0, e1, e2 = e0 - along * r0, e1 - along * r1, e2 - along * r2
        err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        self._path_error, self._c_ref = err, c_ref
        if self._path_kind == "none" or ref.moving[k]:
            self._path_sq += err * err
            self._path_steps += 1
            self._path_max = max(self._path_max, err)
