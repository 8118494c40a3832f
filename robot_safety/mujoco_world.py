"""The independent true world: MuJoCo physics of the controller's own arm, tool and workpieces.

The scene is built at run time with :class:`mujoco.MjSpec` from the SAME URDF that
:func:`robot_safety.robot.load_arm` gives Pinocchio (an example-robot-data robot, or a user's URDF
and its package folders). The joints Pinocchio locks (grippers) are deleted, which welds their
links at the neutral value 0 as :func:`pinocchio.buildReducedModel` does; the kept joints keep
their names, order and signs, so ``q``, ``v`` and ``tau`` are in Pinocchio's order. With
``armature = joint_damping = frictionloss = tool_mass = 0`` the kinematics, ``M(q)`` and ``g(q)``
equal Pinocchio's to round-off (tests/test_mujoco_world.py). The true world's deliberate
differences from the controller's model are explicit constructor arguments:

- ``armature`` 0.1 kg m^2 and ``joint_damping`` 1 N m s/rad per joint: the MuJoCo Menagerie
  Panda's values (``franka_emika_panda/panda.xml``, which has no friction loss). At the bundled
  start postures the armature adds 12 % to the apparent mass along the tool axis of the Panda
  (4.77 to 5.35 kg), 13 % for the UR5 and 83 % for the lighter xArm7 (1.78 to 3.26 kg);
- ``frictionloss`` 0.1 N m per joint (MuJoCo's dry joint friction; the Coulomb friction default
  of the project's own arm plant);
- ``tool_mass`` 0.2 kg, a solid of the tool's shape, which the wrist sensor weighs.

The URDF's own ``<dynamics>`` damping and friction are replaced by these values. The joint ranges
are MuJoCo joint limits (soft end stops), and each joint is driven by a motor whose torque is
clamped to the URDF effort limit.

Tool. A body welded at the controller's contact frame (a Pinocchio frame such as
``panda_hand_tcp``, ``tool0`` or ``link_eef``), placed on the MuJoCo body of the frame's parent
joint at Pinocchio's ``model.frames[fid].placement`` (MuJoCo fuses or drops fixed URDF links, so
the frame is not looked up there). The tool axis is the frame's z, pointing INTO the surface:
a ``sphere`` tip of radius ``r`` has its centre at ``TCP - r z`` (the TCP is its lowest point), a
flat ``disc`` has its contact face at the TCP. A site at the tool's mount (its far end from the
surface, ``TCP - extent z``) carries MuJoCo ``force`` and ``torque`` sensors: a wrist F/T sensor
between the flange and the tool, which reads the tool's weight and inertia as a real one does.

Workpieces (:mod:`robot_safety.workpiece`) are static geoms at their TRUE poses. Only the tool's
geoms touch them (explicit contact pairs); the robot's links collide with nothing.

Contact as a spring-damper of stiffness ``k`` [N/m] and damping ``b`` [N s/m] (MuJoCo
documentation, Computation chapter, "Soft constraints" / "Parameters", and Modeling chapter,
"Solver parameters", direct solref format). For one contact row with distance ``r`` (``< 0`` in
penetration, ``r = -x``) and rate ``v = rdot``, MuJoCo's solver finds the force

    ``f = -(J a - a_ref) / R``,   ``a_ref = -B v - K d r``,   ``R = (1 - d) / d * A``,

with ``J a`` the row's acceleration, ``d`` the impedance (``solimp = (d, d, 0.001, 0.5, 2)`` is
flat: ``d(r) = d``), ``A`` MuJoCo's approximation of the row's inverse inertia (``efc_diagA``,
which for a contact between the tool body and a static geom is the constant
``body_invweight0[tool_body, 0]`` of the compiled model; MuJoCo 4's ``enableflags`` bit
``mjENBL_DIAGEXACT`` would replace it by the exact, posture-dependent diagonal, so it is kept
off) and, in the direct (negative) solref format, ``K = -solref[0] / d^2``,
``B = -solref[1] / d``. Choosing

    ``solref = (-k (1 - d) A, -b (1 - d) A)``

gives ``a_ref / R = k x + b xdot``, hence

    ``f = k x + b xdot + eps m_A xddot``,   ``eps = d / (1 - d)``,   ``m_A = 1 / A``.

At rest (``xdot = xddot = 0``) the force is exactly ``k x`` whatever the arm's posture (the
approximation ``A`` cancels); at a constant rate it is ``k x + b xdot``; in transients the contact
carries the small inertia term (``eps = 1e-4`` for the default ``d = 1e-4``, MuJoCo's smallest
impedance). ``k`` is per contact point: a sphere makes one point on a plane, box, cylinder or
sphere, so its law is exactly the calibrated one. A disc pressed flat makes three on a plane
(MuJoCo's plane-cylinder collider: the lowest rim point and two at +-120 degrees; static force
``3 k x``), four on a box face (multi-point convex collision), two along a cylinder's side and
one on a sphere, and one on a plane once it tilts: its stiffness is the point count times ``k``.

Friction: Coulomb ``mu`` on an elliptic cone (``condim = 3``; ``mu = 0`` is frictionless,
``condim = 1``). The friction rows have no spring (``K = 0``); their own reference
``solreffriction = (0, -(d + (1 - d) / impratio) / (2 h))`` (``h`` the MuJoCo timestep) makes a
sticking contact's slip velocity decay with time constant ``2 h`` (MuJoCo's "timeconst >= 2
timestep" rule), independently of ``b`` (the default, the normal rows' reference, loses friction
at ``b = 0``). The friction rows' regularisation is ``R / impratio``; from the elliptic cone's
cost (``mj_constraintUpdate`` in MuJoCo's engine_core_constraint.c) two effects remain:

- sticking: a tangential load ``F_t < mu f_n`` creeps at ``v = 2 h A (1 - d) F_t / (1 - d + d
  impratio)``;
- sliding at speed ``v_s`` (the cone's middle zone): the friction force is exactly ``mu f_n``,
  and the normal force is ``f_n = (k x + b xdot + mu c_t v_s) / (1 + mu^2 / impratio)`` with
  ``c_t = (d + (1 - d) / impratio) / (2 h (1 - d) A)`` [N s/m].

With the defaults ``d = 1e-4``, ``impratio = 1e6`` (``d impratio = 100``: friction rows a hundred
times stiffer than the tool's inertia) and the Panda (``A = 0.148 1/kg``) at ``h = 1 ms``, the
creep is 3 um/s per N and ``c_t = 0.34 N s/m`` (17 mN at ``mu = 0.5`` and 10 cm/s). The recipe
``d = 0.01``, ``impratio = 100`` gives the same static ``k x`` but 0.15 mm/s per N of creep and
``c_t = 68 N s/m`` (3.4 N more normal force sliding at 10 cm/s with ``mu = 0.5``) and a 1 %
inertia term.

Integration is explicit in the contact force, so :class:`MujocoWorld` asks for
``h sqrt(k A) <= 1`` and ``h b A <= 1``: semi-implicit Euler's limits ``h sqrt(k / m) < 2`` and
``h b / m < 2`` then hold for apparent masses ``m`` down to a quarter (spring) and a half
(damper) of ``1 / A``.

The TRUE force is read back from the constraint solution: the summed normal force is a MuJoCo
touch sensor on the tool (the sum of :func:`mujoco.mj_contactForce`'s normal components), the
force vector is ``cfrc_ext`` of the tool body (the contacts' ``mj_contactForce`` rotated to world
and summed by MuJoCo).

Speed (measured on this machine, 2 shared cores, MuJoCo 4.1.0; best of 5 x 20000 steps of the
Panda pressing a sphere tip on a plane with friction, one contact): ``mj_step`` 7.9 us and
:meth:`MujocoWorld.step` (``substeps = 1``) 11.4 us, which also re-evaluates the new state so
that every output refers to it; with other jobs on the cores 12 and 17 us. The readouts cost
1-2 us each.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np

from robot_safety.errors import ConfigError, RobotSafetyError, did_you_mean
from robot_safety.robot import Arm
from robot_safety.workpiece import Box, Cylinder, Plane, Sphere, Workpiece, make_workpiece

try:
    import mujoco
except ImportError:  # pragma: no cover - a dependency; missing only in a broken install
    mujoco = None

log = logging.getLogger(__name__)

#: Menagerie Panda joint armature (reflected rotor inertia) [kg m^2].
DEFAULT_ARMATURE: float = 0.1
#: Menagerie Panda joint viscous damping [N m s/rad].
DEFAULT_JOINT_DAMPING: float = 1.0
#: Dry joint friction [N m] (the own arm plant's Coulomb friction default).
DEFAULT_FRICTIONLOSS: float = 0.1
#: Tool mass [kg]: a small tip on its holder.
DEFAULT_TOOL_MASS: float = 0.2
#: Constant contact impedance d of ``solimp = (d, d, 0.001, 0.5, 2)`` [-].
DEFAULT_IMPEDANCE: float = 1e-4
#: MuJoCo ``opt.impratio``: friction rows ``impratio`` times harder than the normal row [-].
DEFAULT_IMPRATIO: float = 1e6
#: Mesh formats MuJoCo reads; robot geoms with other meshes (e.g. Collada) are dropped.
MESH_FORMATS: tuple[str, ...] = (".stl", ".obj", ".msh")
#: Largest offscreen image [pixels].
MAX_RENDER_SIZE: tuple[int, int] = (1920, 1080)

#: Colour of the robot's links in renderings.
ROBOT_RGBA: tuple[float, ...] = (0.82, 0.82, 0.85, 1.0)
#: Names of the elements this module adds to the robot's scene.
TOOL_BODY, FT_SITE, TOUCH_SITE = "rs_tool", "rs_ft_site", "rs_touch_zone"
POINT_SITE = "rs_tool_point"
FORCE_SENSOR, TORQUE_SENSOR, TOUCH_SENSOR = "rs_ft_force", "rs_ft_torque", "rs_touch"


_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL) if mujoco is not None else 0
_OBJ_SITE = int(mujoco.mjtObj.mjOBJ_SITE) if mujoco is not None else 0


class RenderingUnavailableError(RobotSafetyError, RuntimeError):
    """MuJoCo cannot open an offscreen OpenGL context (set ``MUJOCO_GL=egl`` or ``osmesa``)."""


def _require_mujoco() -> None:
    if mujoco is None:
        raise ImportError("the MuJoCo true world needs mujoco (a dependency of robot_safety): "
                          "pip install mujoco")


def _check(value: float, key: str, *, gt: float | None = None, ge: float | None = None,
           le: float | None = None, lt: float | None = None) -> float:
    """``value`` as a finite float within the bounds; raises :class:`ConfigError` naming ``key``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected a number, got {value!r}") from None
    bad = (not math.isfinite(out) or (gt is not None and not out > gt)
           or (ge is not None and not out >= ge) or (le is not None and not out <= le)
           or (lt is not None and not out < lt))
    if bad:
        bounds = " and ".join(f"{op} {b:g}" for op, b in ((">", gt), (">=", ge), ("<=", le),
                                                           ("<", lt)) if b is not None)
        raise ConfigError(f"{key}: must be finite and {bounds}, got {value!r}")
    return out


def _per_joint(value: float | Sequence[float], key: str, nv: int) -> np.ndarray:
    """A scalar or one value per joint, each finite and >= 0, as an array of shape (nv,)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise ConfigError(f"{key}: expected one number or {nv} (one per joint), got {value!r}")
    for i, a in enumerate(arr):
        _check(a, f"{key}[{i}]" if np.ndim(value) else key, ge=0.0)
    return arr


# ---------------------------------------------------------------------------------- tools


class Tool(ABC):
    """A tool shape in its frame: origin at the TCP, z the tool axis pointing into the part."""

    #: The name the tool is known by.
    shape: ClassVar[str]

    @property
    @abstractmethod
    def extent(self) -> float:
        """Length of the tool along its axis [m]; the mount (F/T site) is at ``-extent z``."""

    @property
    @abstractmethod
    def centre_in_tool(self) -> np.ndarray:
        """Centre of the tool's geom (and of its mass) in the tool frame, shape (3,) [m]."""

    @property
    @abstractmethod
    def bounding_radius(self) -> float:
        """Radius of the smallest ball about :attr:`centre_in_tool` holding the tool [m]."""

    @property
    @abstractmethod
    def reference_point_in_tool(self) -> np.ndarray:
        """The point whose distance from a part gives the penetration, in the tool frame (3,).

        A ball's centre (penetration ``r - d``), a flat face's centre (penetration ``-d``).
        """

    @property
    def reach(self) -> float:
        """How far the surface lies from :attr:`reference_point_in_tool` in contact [m]."""
        return 0.0

    @abstractmethod
    def inertia_about_centre(self, mass: float) -> np.ndarray:
        """Principal moments of inertia of a solid of this shape and ``mass`` [kg m^2], (3,)."""

    @abstractmethod
    def add_geom(self, body: Any, name: str) -> None:
        """Add the tool's geom to the MuJoCo spec body ``body``."""


@dataclass(frozen=True)
class SphereTool(Tool):
    """A ball tip of radius ``radius`` [m] whose lowest point along the tool axis is the TCP."""

    shape: ClassVar[str] = "sphere"
    radius: float = 0.01

    def __post_init__(self) -> None:
        _check(self.radius, "tool.radius", gt=0.0)

    @property
    def extent(self) -> float:
        """The diameter [m]."""
        return 2.0 * self.radius

    @property
    def centre_in_tool(self) -> np.ndarray:
        """``(0, 0, -r)``."""
        return np.array([0.0, 0.0, -self.radius])

    @property
    def bounding_radius(self) -> float:
        """The radius [m]."""
        return self.radius

    @property
    def reference_point_in_tool(self) -> np.ndarray:
        """The centre ``(0, 0, -r)``."""
        return self.centre_in_tool

    @property
    def reach(self) -> float:
        """The radius [m]."""
        return self.radius

    def inertia_about_centre(self, mass: float) -> np.ndarray:
        """``2/5 m r^2`` about every axis."""
        return np.full(3, 0.4 * mass * self.radius**2)

    def add_geom(self, body: Any, name: str) -> None:
        """A sphere geom."""
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      size=[self.radius, 0.0, 0.0], pos=self.centre_in_tool,
                      rgba=[0.9, 0.45, 0.1, 1.0])


@dataclass(frozen=True)
class DiscTool(Tool):
    """A flat disc (a short cylinder along the tool axis) whose contact face is centred at the TCP.

    Attributes:
        radius: disc radius [m].
        thickness: disc thickness along the tool axis [m].
    """

    shape: ClassVar[str] = "disc"
    radius: float = 0.02
    thickness: float = 0.005

    def __post_init__(self) -> None:
        _check(self.radius, "tool.radius", gt=0.0)
        _check(self.thickness, "tool.thickness", gt=0.0)

    @property
    def extent(self) -> float:
        """The thickness [m]."""
        return self.thickness

    @property
    def centre_in_tool(self) -> np.ndarray:
        """``(0, 0, -thickness / 2)``."""
        return np.array([0.0, 0.0, -0.5 * self.thickness])

    @property
    def bounding_radius(self) -> float:
        """``sqrt(R^2 + (t / 2)^2)`` [m]."""
        return math.hypot(self.radius, 0.5 * self.thickness)

    @property
    def reference_point_in_tool(self) -> np.ndarray:
        """The contact face's centre, the TCP ``(0, 0, 0)``."""
        return np.zeros(3)

    def inertia_about_centre(self, mass: float) -> np.ndarray:
        """Solid cylinder: ``m (3 R^2 + t^2) / 12`` across, ``m R^2 / 2`` about the axis."""
        across = mass * (3.0 * self.radius**2 + self.thickness**2) / 12.0
        return np.array([across, across, 0.5 * mass * self.radius**2])

    def add_geom(self, body: Any, name: str) -> None:
        """A cylinder geom along z."""
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[self.radius, 0.5 * self.thickness, 0.0], pos=self.centre_in_tool,
                      rgba=[0.9, 0.45, 0.1, 1.0])


#: Tool shape name -> class.
TOOLS: dict[str, type[Tool]] = {SphereTool.shape: SphereTool, DiscTool.shape: DiscTool}


def make_tool(shape: str, key: str = "tool.shape", **sizes: float) -> Tool:
    """A tool by shape name (:data:`TOOLS`) and its sizes, e.g. ``make_tool("sphere", radius=r)``.

    Raises:
        ConfigError: an unknown shape or size.
    """
    if shape not in TOOLS:
        raise ConfigError(f"{key}: unknown tool {shape!r}{did_you_mean(shape, TOOLS)} (known: "
                          f"{', '.join(TOOLS)})")
    cls = TOOLS[shape]
    allowed = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    for name in sizes:
        if name not in allowed:
            raise ConfigError(f"{key}: a {shape} tool has no size '{name}'"
                              f"{did_you_mean(name, allowed)} (sizes: {', '.join(allowed)})")
    return cls(**sizes)


# ---------------------------------------------------------------------------------- results


class NormalForce(NamedTuple):
    """The summed normal contact force on the tool.

    Attributes:
        force: sum of the contact points' normal forces [N], ``>= 0`` (the project's ``f_c`` is
            its negative).
        contacts: number of active contact points.
    """

    force: float
    contacts: int


class FTReading(NamedTuple):
    """A wrist force/torque sensor sample in the sensor site's frame.

    MuJoCo's convention: the wrench the flange (parent) exerts on the tool (child), torque about
    the site. At rest in free space ``force = R_site^T (0, 0, m g)``; pressing quasi-statically,
    after subtracting a free-space tare, ``force = -F_contact`` (in site axes).

    Attributes:
        force: force [N] of shape (3,).
        torque: torque [N m] of shape (3,).
    """

    force: np.ndarray
    torque: np.ndarray


class ContactPoints(NamedTuple):
    """The tool's active contact points (one row each).

    Attributes:
        positions_in_world: contact points (n, 3) [m].
        normals_in_world: the workpiece's outward normals (n, 3), i.e. the direction in which
            the normal force pushes the tool.
        normal_forces: normal force of each point (n,) [N], ``>= 0``.
        forces_in_world: full contact force (normal and friction) on the tool (n, 3) [N].
        distances: signed contact distances (n,) [m], negative in penetration.
    """

    positions_in_world: np.ndarray
    normals_in_world: np.ndarray
    normal_forces: np.ndarray
    forces_in_world: np.ndarray
    distances: np.ndarray


# ---------------------------------------------------------------------------------- robot source


def robot_urdf(arm: Arm, package_dirs: Sequence[str] = ()) -> tuple[str, tuple[str, ...]]:
    """The URDF file and package folders ``load_arm`` built ``arm`` from.

    Args:
        arm: an arm of :func:`robot_safety.robot.load_arm`.
        package_dirs: for a user's URDF, the folders ``package://`` paths resolve against
            (default: the URDF's folder, as in ``load_arm``); ignored for example-robot-data.

    Returns:
        The URDF path and the package folders.

    Raises:
        ConfigError: the robot has no URDF (an SDF robot of example-robot-data).
    """
    if arm.urdf:
        dirs = tuple(str(Path(d).resolve()) for d in package_dirs) or (
            str(Path(arm.urdf).resolve().parent),)
        return str(Path(arm.urdf).resolve()), dirs
    from example_robot_data.robots_loader import ROBOTS as ERD_ROBOTS
    from example_robot_data.robots_loader import getModelPath

    loader = ERD_ROBOTS.get(arm.robot)
    if loader is None or not loader.urdf_filename:
        raise ConfigError(f"arm.robot: '{arm.robot}' has no example-robot-data URDF for MuJoCo")
    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    model_path = loader.model_path or getModelPath(rel)
    return (os.path.normpath(os.path.join(model_path, rel)),
            (os.path.normpath(os.path.join(model_path, "..", "..")),))


def _resolve_mesh(file: str, urdf_dir: str, package_dirs: Sequence[str]) -> str | None:
    """An existing absolute path for a URDF mesh reference, or None."""
    if file.startswith("package://"):
        rest = file[len("package://"):]
        candidates = [os.path.join(d, rest) for d in package_dirs]
    elif file.startswith("file://"):
        candidates = [file[len("file://"):]]
    else:
        candidates = [file if os.path.isabs(file) else os.path.join(urdf_dir, file)]
    return next((os.path.normpath(c) for c in candidates if os.path.isfile(c)), None)


# ---------------------------------------------------------------------------------- the world


class MujocoWorld:
    """MuJoCo true physics of an arm pressing a tool on workpieces, with a wrist F/T sensor.

    Each :meth:`step` holds the joint torques for ``substeps`` MuJoCo steps of
    ``dt / substeps``. The contact of the tool on a workpiece is a spring-damper of ``stiffness``
    and ``damping`` per contact point with Coulomb ``friction`` (the calibration of the module
    docstring). Joint vectors are in the order of ``arm.joint_names`` (Pinocchio's).

    Attributes:
        arm: the arm the world was built from.
        frame: the contact (tool) frame.
        tool: the tool shape.
        workpieces: the workpieces at their TRUE poses.
        dt: control period [s].
        substeps: MuJoCo steps per control period.
        stiffness: contact stiffness per contact point [N/m].
        damping: contact damping per contact point [N s/m].
        friction: Coulomb friction coefficient [-].
        tool_mass: the tool's mass [kg].
    """

    def __init__(self, arm: Arm, frame: str, *, workpieces: Sequence[Workpiece | Any] = (),
                 tool: Tool | None = None, stiffness: float = 1e3, damping: float = 10.0,
                 friction: float = 0.0, dt: float = 1e-3, substeps: int = 1,
                 armature: float | Sequence[float] = DEFAULT_ARMATURE,
                 joint_damping: float | Sequence[float] = DEFAULT_JOINT_DAMPING,
                 frictionloss: float | Sequence[float] = DEFAULT_FRICTIONLOSS,
                 tool_mass: float = DEFAULT_TOOL_MASS, package_dirs: Sequence[str] = (),
                 impedance: float = DEFAULT_IMPEDANCE, impratio: float = DEFAULT_IMPRATIO,
                 robot_geoms: bool = True) -> None:
        """Build and compile the scene.

        Args:
            arm: the reduced arm of :func:`robot_safety.robot.load_arm` (its URDF is reloaded).
            frame: the Pinocchio contact frame the tool is mounted at (its z into the part).
            workpieces: TRUE workpieces (:mod:`robot_safety.workpiece` shapes or mappings for
                :func:`~robot_safety.workpiece.make_workpiece`).
            tool: the tool shape (default a 10 mm-radius :class:`SphereTool`).
            stiffness: contact stiffness k per contact point [N/m], > 0.
            damping: contact damping b per contact point [N s/m], >= 0.
            friction: Coulomb friction coefficient mu [-], >= 0.
            dt: control period [s], > 0.
            substeps: MuJoCo steps per control period, >= 1.
            armature: joint armature [kg m^2] (one value or one per joint), >= 0.
            joint_damping: joint viscous damping [N m s/rad] (one or one per joint), >= 0.
            frictionloss: joint dry friction [N m] (one or one per joint), >= 0.
            tool_mass: the tool's mass [kg], >= 0 (0: a massless tool).
            package_dirs: folders for a user URDF's ``package://`` meshes (default its folder).
            impedance: the constant contact impedance d, in [1e-4, 0.5].
            impratio: MuJoCo's friction-to-normal impedance ratio, >= 1.
            robot_geoms: keep the robot's link meshes (rendering only; they never collide).

        Raises:
            ConfigError: a bad value (named by its argument), an unknown frame, or a robot
                MuJoCo cannot build to match the Pinocchio model.
            ImportError: mujoco is not installed.
        """
        _require_mujoco()
        self.arm, self.frame = arm, frame
        self.tool = tool if tool is not None else SphereTool()
        if not isinstance(self.tool, Tool):
            raise ConfigError(f"tool: expected a Tool ({', '.join(TOOLS)}), got {tool!r}")
        self.workpieces = tuple(make_workpiece(w, f"workpieces[{i}]")
                                for i, w in enumerate(workpieces))
        self.stiffness = _check(stiffness, "stiffness", gt=0.0)
        self.damping = _check(damping, "damping", ge=0.0)
        self.friction = _check(friction, "friction", ge=0.0)
        self.dt = _check(dt, "dt", gt=0.0)
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
                or substeps < 1:
            raise ConfigError(f"substeps: must be an integer >= 1, got {substeps!r}")
        self.substeps = int(substeps)
        self.tool_mass = _check(tool_mass, "tool_mass", ge=0.0)
        self._impedance = _check(impedance, "impedance", ge=1e-4, le=0.5)
        impratio = _check(impratio, "impratio", ge=1.0)
        model = arm.model
        if model.nq != model.nv:
            raise ConfigError(f"arm: the MuJoCo world needs one coordinate per joint (nq = nv), "
                              f"the {arm.robot} model has nq = {model.nq}, nv = {model.nv}; "
                              f"lock or replace continuous and multi-DoF joints")
        nv = int(model.nv)
        armature_v = _per_joint(armature, "armature", nv)
        damping_v = _per_joint(joint_damping, "joint_damping", nv)
        frictionloss_v = _per_joint(frictionloss, "frictionloss", nv)
        fid = arm.frame_id(frame, key="frame")
        self._fid = fid

        urdf, dirs = robot_urdf(arm, package_dirs)
        spec = self._robot_spec(urdf, dirs, robot_geoms)
        h = self.dt / self.substeps  # MuJoCo timestep [s]
        spec.option.timestep = h
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # step() integrates by mj_Euler
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = impratio
        # A = body_invweight0 (no exact diagonal), no sleeping islands, and a diverging state
        # stays visible (non-finite) instead of MuJoCo's silent reset to the initial state
        for bit in ("mjENBL_DIAGEXACT", "mjENBL_SLEEP"):  # MuJoCo 4 options
            spec.option.enableflags &= ~int(getattr(mujoco.mjtEnableBit, bit, 0))
        spec.option.disableflags |= int(getattr(mujoco.mjtDisableBit, "mjDSBL_AUTORESET", 0))
        spec.visual.global_.offwidth, spec.visual.global_.offheight = MAX_RENDER_SIZE

        # kept joints: parameters of the true world, one motor each (in Pinocchio order)
        for i, name in enumerate(arm.joint_names):
            joint = spec.joint(name)
            joint.armature = float(armature_v[i])
            joint.damping = [float(damping_v[i]), 0.0, 0.0]
            joint.frictionloss = float(frictionloss_v[i])
            effort = float(model.effortLimit[i])
            spec.add_actuator(name=f"rs_motor_{name}", target=name,
                              trntype=mujoco.mjtTrn.mjTRN_JOINT,
                              ctrllimited=(mujoco.mjtLimited.mjLIMITED_TRUE if effort > 0
                                           else mujoco.mjtLimited.mjLIMITED_FALSE),
                              ctrlrange=[-effort, effort] if effort > 0 else [0.0, 0.0])

        tool_geoms = self._add_tool(spec, model.frames[fid])
        wp_geoms = [self._add_workpiece(spec, w, f"rs_workpiece_{i}")
                    for i, w in enumerate(self.workpieces)]
        self._condim = 3 if self.friction > 0.0 else 1
        for g in tool_geoms:
            for w in wp_geoms:
                spec.add_pair(name=f"rs_pair_{g}_{w}", geomname1=g, geomname2=w,
                              condim=self._condim,
                              friction=[max(self.friction, mujoco.mjMINMU)] * 2
                              + [mujoco.mjMINMU] * 3, margin=0.0, gap=0.0)
        spec.add_sensor(name=FORCE_SENSOR, type=mujoco.mjtSensor.mjSENS_FORCE,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
        spec.add_sensor(name=TORQUE_SENSOR, type=mujoco.mjtSensor.mjSENS_TORQUE,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
        spec.add_sensor(name=TOUCH_SENSOR, type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=TOUCH_SITE)
        spec.worldbody.add_light(name="rs_light", pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0],
                                 diffuse=[0.6, 0.6, 0.6])
        try:
            m = spec.compile()
        except ValueError as exc:
            raise ConfigError(f"arm: MuJoCo cannot compile the {arm.robot} scene: "
                              f"{' '.join(str(exc).split())}") from None
        self._spec, self._model = spec, m
        self._data = mujoco.MjData(m)
        self._check_joints(m)

        # contact calibration (module docstring): A = body_invweight0 of the tool body
        self._tool_body = m.body(TOOL_BODY).id
        self.contact_inverse_inertia = float(m.body_invweight0[self._tool_body, 0])  # [1/kg]
        d, A = self._impedance, self.contact_inverse_inertia
        if h * math.sqrt(self.stiffness * A) > 1.0 or h * self.damping * A > 1.0:
            need = max(h * math.sqrt(self.stiffness * A), h * self.damping * A)
            raise ConfigError(
                f"substeps: the contact (stiffness {self.stiffness:g} N/m, damping "
                f"{self.damping:g} N s/m on the tool's inertia 1/A = {1.0 / A:.3g} kg) needs a "
                f"MuJoCo step of at most {h / need * 1e3:.3g} ms, got {h * 1e3:.3g} ms: raise "
                f"substeps to at least {math.ceil(self.substeps * need)}")
        solref = (-self.stiffness * (1.0 - d) * A, -self.damping * (1.0 - d) * A)
        solreffriction = (0.0, -(d + (1.0 - d) / impratio) / (2.0 * h))
        for i in range(m.npair):
            m.pair_solref[i] = solref
            m.pair_solimp[i] = (d, d, 0.001, 0.5, 2.0)
            m.pair_solreffriction[i] = solreffriction

        # per-step views and lookups
        self._tool_geom_ids = np.array([m.geom(g).id for g in tool_geoms], dtype=int)
        sign = -np.ones(m.ngeom)
        sign[self._tool_geom_ids] = 1.0
        self._sign_if_geom2 = sign  # +1 when a contact's second geom is the tool's
        self._site = m.site(FT_SITE).id
        self._point_site = m.site(POINT_SITE).id
        self._velocity6 = np.zeros(6)
        f_adr, t_adr = m.sensor(FORCE_SENSOR).adr[0], m.sensor(TORQUE_SENSOR).adr[0]
        self._force_slice = slice(int(f_adr), int(f_adr) + 3)
        self._torque_slice = slice(int(t_adr), int(t_adr) + 3)
        self._touch = int(m.sensor(TOUCH_SENSOR).adr[0])
        self._tool_centre_in_body = self.tool.centre_in_tool  # the tool body is the tool frame
        # start at rest at q = 0 moved inside the joint ranges (the lead resets to its q0)
        self.reset(np.clip(np.zeros(nv), model.lowerPositionLimit, model.upperPositionLimit),
                   np.zeros(nv))

    # ------------------------------------------------------------------ building

    def _robot_spec(self, urdf: str, package_dirs: Sequence[str], robot_geoms: bool) -> Any:
        """The robot's spec: URDF parsed, locked joints deleted, meshes resolved, no collisions."""
        try:
            spec = mujoco.MjSpec.from_file(urdf)
        except ValueError as exc:
            raise ConfigError(f"arm: MuJoCo cannot read the URDF '{urdf}': "
                              f"{' '.join(str(exc).split())}") from None
        spec.compiler.fusestatic = False  # keep every URDF link a body (the tool is placed by us)
        spec.compiler.discardvisual = False  # keep the (non-colliding) link geoms for rendering
        # masses and inertias only from the URDF's <inertial>, as in Pinocchio
        spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        kept = set(self.arm.joint_names)
        for eq in list(spec.equalities):  # URDF <mimic> couplings of locked joints
            if eq.type == mujoco.mjtEq.mjEQ_JOINT and (eq.name1 not in kept
                                                       or (eq.name2 and eq.name2 not in kept)):
                spec.delete(eq)
        names = [j.name for j in spec.joints]
        missing = [j for j in self.arm.joint_names if j not in names]
        if missing:
            raise ConfigError(f"arm: MuJoCo's model of '{urdf}' has no joint(s) "
                              f"{', '.join(missing)}")
        for joint in list(spec.joints):
            if joint.name not in kept:
                spec.delete(joint)  # welds the link at the joint's zero (Pinocchio's neutral)
        urdf_dir = os.path.dirname(urdf)
        dropped: set[str] = set()
        for mesh in list(spec.meshes):
            path = _resolve_mesh(mesh.file, urdf_dir, package_dirs)
            if robot_geoms and path is not None and path.lower().endswith(MESH_FORMATS):
                mesh.file = path
            else:
                dropped.add(mesh.name)
        for geom in list(spec.geoms):
            if not robot_geoms or geom.meshname in dropped:
                spec.delete(geom)
            else:
                geom.contype, geom.conaffinity, geom.group = 0, 0, 1
                geom.rgba = ROBOT_RGBA
        for mesh in list(spec.meshes):
            if mesh.name in dropped:
                spec.delete(mesh)
        if dropped and robot_geoms:
            log.info("MuJoCo world: %d robot mesh(es) not found or not STL/OBJ/MSH; their "
                     "link geoms are not drawn", len(dropped))
        return spec

    def _add_tool(self, spec: Any, frame: Any) -> list[str]:
        """The tool body at the frame's placement on its parent joint's body; its geom names."""
        parent_joint = int(frame.parentJoint)
        if parent_joint == 0:
            parent = spec.worldbody
        else:
            parent = spec.joint(self.arm.model.names[parent_joint]).parent
        placement = frame.placement  # the frame in its parent joint's frame = the body frame
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(placement.rotation).reshape(-1))
        body = parent.add_body(name=TOOL_BODY, pos=np.array(placement.translation), quat=quat)
        body.explicitinertial = True
        body.mass = self.tool_mass
        body.ipos = self.tool.centre_in_tool
        body.inertia = self.tool.inertia_about_centre(self.tool_mass)
        geom = "rs_tool_geom"
        self.tool.add_geom(body, geom)
        body.add_site(name=FT_SITE, pos=[0.0, 0.0, -self.tool.extent], size=[0.004, 0.0, 0.0],
                      rgba=[0.2, 0.6, 0.9, 1.0])
        body.add_site(name=POINT_SITE, pos=self.tool.reference_point_in_tool,
                      size=[0.002, 0.0, 0.0], rgba=[0.0, 0.0, 0.0, 0.0], group=5)
        # a touch sensor's zone: a hidden ball twice the tool's size holding every contact point
        body.add_site(name=TOUCH_SITE, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      pos=self.tool.centre_in_tool,
                      size=[2.0 * self.tool.bounding_radius, 0.0, 0.0], rgba=[0.0, 0.0, 0.0, 0.0],
                      group=5)
        for g in spec.geoms:  # the tool's geoms only touch workpieces, through the pairs
            if g.name == geom:
                g.contype, g.conaffinity = 0, 0
        return [geom]

    @staticmethod
    def _add_workpiece(spec: Any, w: Workpiece, name: str) -> str:
        """A static geom for ``w`` in the world body; its name."""
        quat = np.zeros(4)
        rgba = [0.45, 0.55, 0.7, 1.0]
        kwargs: dict[str, Any]
        if isinstance(w, Plane):
            mujoco.mju_quatZ2Vec(quat, np.array(w.normal))
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.05],
                          pos=list(w.point))
        elif isinstance(w, Box):
            mujoco.mju_mat2Quat(quat, np.array(w.rotation).reshape(-1))
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(w.half_sizes),
                          pos=list(w.center))
        elif isinstance(w, Cylinder):
            mujoco.mju_quatZ2Vec(quat, np.array(w.axis))
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[w.radius, w.half_length, 0.0], pos=list(w.center))
        elif isinstance(w, Sphere):
            quat[:] = (1.0, 0.0, 0.0, 0.0)
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[w.radius, 0.0, 0.0],
                          pos=list(w.center))
        else:
            raise ConfigError(f"workpieces: no MuJoCo geom for {type(w).__name__}")
        spec.worldbody.add_geom(name=name, quat=quat, contype=0, conaffinity=0, rgba=rgba,
                                **kwargs)
        return name

    def _check_joints(self, m: Any) -> None:
        """Map Pinocchio's joint order to MuJoCo's addresses; check the joint types."""
        model = self.arm.model
        if m.njnt != len(self.arm.joint_names) or m.nv != model.nv:
            raise ConfigError(f"arm: MuJoCo's {self.arm.robot} has {m.njnt} joints and nv = "
                              f"{m.nv}, Pinocchio's {len(self.arm.joint_names)} and nv = "
                              f"{model.nv}")
        qadr, dadr = [], []
        for i, name in enumerate(self.arm.joint_names):
            j = m.joint(name)
            kind = model.joints[i + 1].shortname()
            hinge = int(j.type[0]) == int(mujoco.mjtJoint.mjJNT_HINGE)
            slide = int(j.type[0]) == int(mujoco.mjtJoint.mjJNT_SLIDE)
            revolute = kind.startswith("JointModelR") and not kind.startswith("JointModelRUB")
            prismatic = kind.startswith("JointModelP")
            if not ((hinge and revolute) or (slide and prismatic)):
                raise ConfigError(f"arm: joint '{name}' is {kind} in Pinocchio but MuJoCo "
                                  f"type {int(j.type[0])}; only revolute and prismatic joints "
                                  f"are supported")
            qadr.append(int(j.qposadr[0]))
            dadr.append(int(j.dofadr[0]))
        self._qadr = np.array(qadr)
        self._dadr = np.array(dadr)
        self._identity_order = qadr == list(range(m.nq)) and dadr == list(range(m.nv))
        act = [m.actuator(f"rs_motor_{n}").id for n in self.arm.joint_names]
        if act != list(range(m.nu)):  # pragma: no cover - actuators are added in this order
            raise ConfigError("arm: MuJoCo reordered the joint motors")

    # ------------------------------------------------------------------ simulation

    @property
    def model(self) -> Any:
        """The compiled :class:`mujoco.MjModel` (read it; changing it changes the world)."""
        return self._model

    @property
    def data(self) -> Any:
        """The :class:`mujoco.MjData` of the current state (read it; step through :meth:`step`)."""
        return self._data

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state (Pinocchio order), time 0, and evaluate contacts and sensors.

        Args:
            q: joint positions of shape (nv,) [rad or m].
            v: joint velocities of shape (nv,) [rad/s or m/s].

        Raises:
            ConfigError: a wrong shape or a non-finite value.
        """
        nv = len(self.arm.joint_names)
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        for name, x in (("q", q), ("v", v)):
            if x.shape != (nv,) or not np.all(np.isfinite(x)):
                raise ConfigError(f"reset: {name} must be {nv} finite numbers (the joints "
                                  f"{', '.join(self.arm.joint_names)}), got {x.tolist()}")
        m, d = self._model, self._data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q
        d.qvel[self._dadr] = v
        mujoco.mj_forward(m, d)

    def step(self, tau: np.ndarray) -> None:
        """Advance one control period with the joint torques ``tau`` (nv,) [N m] held.

        The torques are clamped to the URDF effort limits by the motors. Afterwards every
        output (contacts, forces, the F/T sensor, poses) refers to the new state at
        :attr:`time`, with ``tau`` still applied (a sample taken just before the next command).
        """
        m, d = self._model, self._data
        d.ctrl[:] = tau  # the motors are in Pinocchio order
        # the state's position and velocity stages are current (the last mj_forward): redo only
        # actuation, the constraint solve and integration for the new torque
        mujoco.mj_forwardSkip(m, d, _STAGE_VEL, 1)
        mujoco.mj_Euler(m, d)
        if self.substeps > 1:
            mujoco.mj_step(m, d, self.substeps - 1)
        mujoco.mj_forward(m, d)

    def hold(self, tau: np.ndarray) -> None:
        """Apply the joint torques ``tau`` (nv,) [N m] at the current state, time not advanced.

        Every output is re-evaluated with them (e.g. the F/T sensor of an arm held at rest by
        ``tau = bias_torques()``: the tool's weight alone).
        """
        self._data.ctrl[:] = tau
        mujoco.mj_forward(self._model, self._data)

    def bias_torques(self) -> np.ndarray:
        """Gravity and velocity-product joint torques (nv,) [N m] now, Pinocchio order.

        MuJoCo's ``qfrc_bias``; at rest, the torques that hold the arm still.
        """
        return self._data.qfrc_bias[self._dadr].copy()

    def tool_point_in_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and velocity (3,) [m/s] of the tool's reference point (copies).

        The point is :attr:`Tool.reference_point_in_tool` (a ball's centre, a disc face's
        centre), a site of the tool body.
        """
        res = self._velocity6
        mujoco.mj_objectVelocity(self._model, self._data, _OBJ_SITE, self._point_site, res, 0)
        return self._data.site_xpos[self._point_site].copy(), res[3:].copy()

    @property
    def q(self) -> np.ndarray:
        """Joint positions (nv,) [rad or m], Pinocchio order (a copy)."""
        return self._data.qpos.copy() if self._identity_order else self._data.qpos[self._qadr]

    @property
    def v(self) -> np.ndarray:
        """Joint velocities (nv,) [rad/s or m/s], Pinocchio order (a copy)."""
        return self._data.qvel.copy() if self._identity_order else self._data.qvel[self._dadr]

    @property
    def time(self) -> float:
        """Simulated time since :meth:`reset` [s]."""
        return float(self._data.time)

    def mujoco_warnings(self) -> dict[str, int]:
        """MuJoCo's warning counters that are non-zero (e.g. ``mjWARN_BADQACC``) since reset."""
        return {mujoco.mjtWarning(i).name: int(self._data.warning[i].number)
                for i in range(int(mujoco.mjtWarning.mjNWARNING))
                if self._data.warning[i].number}

    # ------------------------------------------------------------------ contact and sensing

    def contact_points(self) -> ContactPoints:
        """The tool's active contacts with the workpieces, from the constraint solution."""
        d = self._data
        n = int(d.ncon)
        if n == 0:
            empty3, empty = np.zeros((0, 3)), np.zeros(0)
            return ContactPoints(empty3, empty3, empty, empty3, empty)
        con = d.contact
        adr = con.efc_address
        if np.any(adr < 0):  # excluded contacts make no force
            keep = adr >= 0
            adr = adr[keep]
            frames = con.frame[keep].reshape(-1, 3, 3)
            geom2, pos, dist = con.geom[keep, 1], con.pos[keep], con.dist[keep]
        else:
            frames = con.frame.reshape(-1, 3, 3)
            geom2, pos, dist = con.geom[:, 1], con.pos, con.dist
        sign = self._sign_if_geom2[geom2]  # the normal points from geom1 to geom2
        efc = d.efc_force
        f_local = np.zeros((adr.size, 3))
        f_local[:, 0] = efc[adr]
        if self._condim == 3:
            f_local[:, 1] = efc[adr + 1]
            f_local[:, 2] = efc[adr + 2]
        forces = sign[:, None] * np.einsum("kij,ki->kj", frames, f_local)
        return ContactPoints(pos.copy(), sign[:, None] * frames[:, 0, :], f_local[:, 0].copy(),
                             forces, dist.copy())

    def contact_force_in_world(self) -> np.ndarray:
        """The summed contact force of the workpieces on the tool, world axes, (3,) [N].

        MuJoCo's ``cfrc_ext`` of the tool body: the sum over its contacts of
        :func:`mujoco.mj_contactForce` rotated to world (the tool body has no other external
        force).
        """
        return self._data.cfrc_ext[self._tool_body, 3:].copy()

    def normal_force(self) -> NormalForce:
        """The summed normal contact force [N] (``>= 0``) and the number of contact points.

        A MuJoCo touch sensor on the tool: the sum of :func:`mujoco.mj_contactForce`'s normal
        components over the tool's contacts (its zone, a ball twice the tool's size, holds
        every contact point). Only the tool's contacts exist, so ``ncon`` counts them.
        """
        d = self._data
        return NormalForce(float(d.sensordata[self._touch]), int(d.ncon))

    def ft_reading(self) -> FTReading:
        """The wrist F/T sensor: force [N] and torque [N m] in the sensor site frame (copies)."""
        s = self._data.sensordata
        return FTReading(s[self._force_slice].copy(), s[self._torque_slice].copy())

    def ft_force(self) -> np.ndarray:
        """The wrist F/T sensor's force (3,) [N] in the sensor site frame (a copy)."""
        return self._data.sensordata[self._force_slice].copy()

    def sensor_rotation_in_world(self) -> np.ndarray:
        """Orientation of the F/T sensor site (its axes in world columns), (3, 3)."""
        return self._data.site_xmat[self._site].reshape(3, 3).copy()

    def tool_centre_in_world(self) -> np.ndarray:
        """Centre of the tool's geom (a sphere tip's centre, a disc's mid-plane centre), (3,)."""
        d, b = self._data, self._tool_body
        return d.xpos[b] + d.xmat[b].reshape(3, 3) @ self._tool_centre_in_body

    def tcp_position_in_world(self) -> np.ndarray:
        """The contact frame's position (3,) [m] in the true world (a copy)."""
        return self._data.xpos[self._tool_body].copy()

    def tcp_pose_in_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The contact frame's position (3,) [m] and rotation (3, 3) in the true world."""
        d, b = self._data, self._tool_body
        return d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()

    # ------------------------------------------------------------------ rendering

    def render_png(self, path: str | os.PathLike[str], width: int = 640, height: int = 480, *,
                   distance: float = 1.4, azimuth: float = 135.0,
                   elevation: float = -25.0) -> Path:
        """Render the current state offscreen to a PNG, looking at the tool.

        Needs an offscreen OpenGL context: set ``MUJOCO_GL=egl`` (or ``osmesa``) before mujoco
        is first imported on a machine without a display.

        Args:
            path: the PNG file to write.
            width: image width [pixels], at most 1920.
            height: image height [pixels], at most 1080.
            distance: camera distance from the tool [m].
            azimuth: camera azimuth [deg].
            elevation: camera elevation [deg].

        Returns:
            The path written.

        Raises:
            ConfigError: an image larger than :data:`MAX_RENDER_SIZE`.
            RenderingUnavailableError: no OpenGL context can be created.
        """
        if not (0 < width <= MAX_RENDER_SIZE[0] and 0 < height <= MAX_RENDER_SIZE[1]):
            raise ConfigError(f"render_png: width x height must be within 1 x 1 and "
                              f"{MAX_RENDER_SIZE[0]} x {MAX_RENDER_SIZE[1]}, got "
                              f"{width} x {height}")
        try:
            renderer = mujoco.Renderer(self._model, height=height, width=width)
        except Exception as exc:  # GLFW, EGL and OSMesa each raise their own kinds
            raise RenderingUnavailableError(
                f"MuJoCo cannot render offscreen ({type(exc).__name__}: {exc}); set "
                f"MUJOCO_GL=egl or osmesa before importing mujoco") from None
        try:
            camera = mujoco.MjvCamera()
            camera.lookat[:] = self.tool_centre_in_world()
            camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
            renderer.update_scene(self._data, camera=camera)
            pixels = renderer.render()
        finally:
            renderer.close()
        from matplotlib import image

        out = Path(path)
        image.imsave(out, pixels, format="png")
        return out
