"""Serial arms: example-robot-data robots (or a user's URDF), reduced to the joints that move.

A :class:`RobotSpec` names a robot of example-robot-data with what a contact scenario needs
beyond its URDF: the joints to lock (grippers), the contact frame (added to the model when the
URDF has none with its z axis along the tool), and a start posture from which the tool points
down at a table, reachable and well conditioned (or none: :mod:`robot_safety.ik` finds one).
Specs live in :data:`ROBOTS`; :func:`register_robot` adds one. :func:`load_arm` builds the
reduced Pinocchio models of a spec, of any other example-robot-data name, or of a URDF file.

Joints: revolute, prismatic and continuous (revolute without limits), one degree of freedom
each. A continuous joint has two configuration values ``(cos, sin)`` in Pinocchio (``nq = nv +
number of continuous joints``); a posture given as one value per joint (``arm.q0``) becomes
Pinocchio's configuration with :func:`configuration_from_angles` and back with
:func:`angles_from_configuration`.

A trajectory records the robot's name, the kept joints in order and the contact frame, so
:func:`load_arm` (``joint_names=...``) rebuilds the same reduced model from the file alone.

The files of a user's URDF stay where the robot is: every mesh must resolve inside the URDF's
folder or a folder of ``arm.package_dirs`` (after following symbolic links), because a replay
page embeds the meshes it loads, and such a page is shared. A mesh given as an absolute path, a
``file://`` URL or a link that leads elsewhere is refused before any mesh is read.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from robot_safety.errors import ConfigError, did_you_mean
from robot_safety.registry import ROBOTS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSpec:
    """What a contact scenario needs to know about a robot beyond its URDF.

    Attributes:
        name: the example-robot-data name (``example_robot_data.load(name)``).
        description: one line for ``robot-safety list``.
        frame: the contact (tool) frame; its z axis is the tool axis.
        q0: start posture, one value per kept joint [rad]: the tool axis pointing down (world
            -z), inside the joint ranges, away from singularities; empty: found by inverse
            kinematics (:func:`robot_safety.ik.find_start_posture`).
        locked_joints: joints held at their neutral position (grippers).
        frame_parent: when set, ``frame`` is a frame added to the model, fixed to this frame
            of the URDF at ``frame_placement``.
        frame_placement: ``(x, y, z, roll, pitch, yaw)`` [m, rad] of ``frame`` in
            ``frame_parent`` (``pin.rpy`` convention).
    """

    name: str
    description: str
    frame: str
    q0: tuple[float, ...]
    locked_joints: tuple[str, ...] = ()
    frame_parent: str = ""
    frame_placement: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def register_robot(spec: RobotSpec) -> RobotSpec:
    """Add ``spec`` to :data:`ROBOTS` (replacing a spec of the same name) and return it.

    :data:`ROBOTS` is :data:`robot_safety.registry.ROBOTS`: ``ROBOTS[name]`` is the spec.
    """
    ROBOTS.register(spec.name, spec, description=spec.description)
    return spec


register_robot(RobotSpec(
    "panda", "Franka Emika Panda, 7-DoF, fingers locked; tool frame at the fingertips",
    frame="panda_hand_tcp", q0=(0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785),
    locked_joints=("panda_finger_joint1", "panda_finger_joint2")))
# Start postures by damped least-squares IK to the tool pointing down at the named TCP point;
# sigma_min(J) 0.25 (UR5) and 0.21 (xArm7), every joint >= 0.86 rad inside its range.
register_robot(RobotSpec(
    "ur5", "Universal Robots UR5, 6-DoF; contact at the flange (tool0), TCP at (0.45, 0.1, 0.3) m",
    frame="tool0", q0=(-0.0204, -1.6092, 1.9512, -1.9128, -1.5708, -1.5912)))
register_robot(RobotSpec(
    "xarm7", "UFactory xArm7, 7-DoF; contact at the flange (link_eef), TCP at (0.4, 0, 0.25) m",
    frame="link_eef", q0=(0.0, -0.0232, 0.0, 0.6693, 0.0, 0.6924, 0.0)))
# The URDF's end-effector frame has its x axis along the fingers: the tool frame turns it onto z.
register_robot(RobotSpec(
    "kinova", "Kinova Jaco j2s6s200, 6-DoF, 3 continuous joints; contact at the gripper's end",
    frame="j2s6s200_tool", q0=(), frame_parent="j2s6s200_end_effector",
    frame_placement=(0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0)))


@dataclass(frozen=True)
class Arm:
    """Pinocchio models of a reduced serial arm.

    Attributes:
        robot: the example-robot-data name, or the URDF path the arm was built from.
        model: kinematic/dynamic model of the kept joints, one degree of freedom each
            (``nv`` of them; ``nq = nv`` plus one per continuous joint, whose configuration is
            the pair ``(cos, sin)``: see :func:`configuration_from_angles`).
        visual_model: visual geometry (meshes) attached to ``model``'s joints.
        collision_model: collision geometry.
        joint_names: the kept joints, in model order.
        urdf: the URDF path for a user's robot, else ``""``.
    """

    robot: str
    model: pin.Model
    visual_model: pin.GeometryModel
    collision_model: pin.GeometryModel
    joint_names: tuple[str, ...]
    urdf: str = ""

    def frame_id(self, name: str, key: str = "arm.frame") -> int:
        """Id of frame ``name``; raises :class:`ConfigError` naming ``key`` and close matches.

        Raises:
            ConfigError: no frame has that name, or several do (a link and the fixed joint
                that holds it, say): the contact frame must be named by one frame.
        """
        if not self.model.existFrame(name):
            names = [f.name for f in self.model.frames]
            raise ConfigError(f"{key}: frame '{name}' does not exist in the {self.robot} "
                              f"model{did_you_mean(name, names)}")
        same = [f for f in self.model.frames if f.name == name]
        if len(same) > 1:
            kinds = ", ".join(str(f.type).rsplit(".", 1)[-1] for f in same)
            raise ConfigError(f"{key}: {len(same)} frames of the {self.robot} model are named "
                              f"'{name}' ({kinds}); the contact frame must be one frame: name "
                              f"another, or rename one in a URDF of your own (arm.urdf)")
        return int(self.model.getFrameId(name))


def robot_spec(name: str, key: str = "arm.robot") -> RobotSpec | None:
    """The registered spec of ``name``, ``None`` for another example-robot-data robot.

    Raises:
        ConfigError: ``name`` is neither registered nor an example-robot-data robot.
    """
    if name in ROBOTS:
        return ROBOTS[name]
    known = _erd_names()
    if name not in known:
        raise ConfigError(f"{key}: unknown robot '{name}'{did_you_mean(name, [*ROBOTS, *known])}"
                          f" (bundled specs: {', '.join(ROBOTS)}; or any example-robot-data "
                          f"name with arm.frame and arm.q0, or arm.urdf)")
    return None


@lru_cache(maxsize=1)
def _erd_names() -> tuple[str, ...]:
    from example_robot_data.robots_loader import ROBOTS as ERD_ROBOTS

    return tuple(sorted(ERD_ROBOTS))


def _broad(folder: Path) -> bool:
    """Whether ``folder`` is ``/``, the home folder or a folder above it (too wide a root)."""
    home = Path(os.path.realpath(Path.home()))
    return folder == Path("/") or home.is_relative_to(folder)


def mesh_roots(urdf: Path, package_dirs: Sequence[str]) -> list[Path]:
    """The folders a URDF's meshes may resolve into: its own, and ``package_dirs``.

    Raises:
        ConfigError: a package folder that is ``/``, the home folder or above it.
    """
    roots = [Path(os.path.realpath(urdf.parent))]
    for d in package_dirs:
        real = Path(os.path.realpath(d))
        if _broad(real):
            raise ConfigError(f"arm.package_dirs: '{d}' is {real}, too wide a folder for a "
                              f"robot's files (not /, your home or above it): give the folder "
                              f"that holds the robot's package")
        roots.append(real)
    return roots


def resolve_mesh(name: str, urdf: Path, package_dirs: Sequence[str]) -> Path | None:
    """Where the URDF ``urdf``'s mesh ``name`` is read from, as Pinocchio resolves it.

    ``package://PKG/REST`` is ``DIR/PKG/REST`` for the first folder ``DIR`` of
    ``package_dirs`` (default: the URDF's folder) where it exists; ``file://PATH`` and an
    absolute path are that path; a relative path is relative to the URDF's folder. Returns the
    path with its links followed, or None for a package path found in none of the folders.
    """
    if name.startswith("package://"):
        rest = name[len("package://"):]
        for d in package_dirs or [str(urdf.parent)]:
            candidate = Path(d) / rest
            if os.path.lexists(candidate):
                return Path(os.path.realpath(candidate))
        return None
    path = Path(name[len("file://"):] if name.startswith("file://") else name)
    return Path(os.path.realpath(path if path.is_absolute() else urdf.parent / path))


def check_urdf_files(urdf: Path, package_dirs: Sequence[str]) -> None:
    """Refuse a URDF whose meshes resolve outside its folder and ``package_dirs``.

    Checked on the file's text, before any mesh is read.

    Raises:
        ConfigError: naming the mesh, its link and where it leads (one line).
    """
    roots = mesh_roots(urdf, package_dirs)
    try:
        tree = ET.parse(urdf)
    except (ET.ParseError, OSError) as exc:
        raise ConfigError(f"arm.urdf: '{urdf}' is not a readable URDF (XML): "
                          f"{' '.join(str(exc).split())}") from None
    for link in tree.getroot().iter("link"):
        for mesh in link.iter("mesh"):
            name = (mesh.get("filename") or "").strip()
            if not name:
                continue
            where = f"arm.urdf: the mesh '{name}' of link '{link.get('name', '?')}'"
            if "://" in name and not name.startswith(("package://", "file://")):
                raise ConfigError(f"{where} is a URL; a mesh is a file in the URDF's folder or "
                                  f"arm.package_dirs")
            real = resolve_mesh(name, urdf, package_dirs)
            if real is None:
                raise ConfigError(f"{where} is in none of arm.package_dirs "
                                  f"({', '.join(package_dirs) or urdf.parent})")
            if not any(real.is_relative_to(root) for root in roots):
                raise ConfigError(f"{where} leads to '{real}', outside the URDF's folder and "
                                  f"arm.package_dirs: a replay page would carry that file; "
                                  f"move the mesh there or add its folder to arm.package_dirs")


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[list[str]]:
    """Capture what C++ libraries (urdfdom) write to file descriptor 2 while inside.

    The lines are handed back in the list yielded; nothing reaches the terminal.
    """
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(ln.strip() for ln in tmp.read().decode("utf-8", "replace").splitlines()
                         if ln.strip())


@lru_cache(maxsize=8)
def _load_full(robot: str, urdf: str,
               package_dirs: tuple[str, ...]) -> tuple[pin.Model, pin.GeometryModel,
                                                       pin.GeometryModel]:
    if urdf:
        path = Path(urdf)
        if not path.is_file():
            raise ConfigError(f"arm.urdf: '{urdf}' is not a file")
        check_urdf_files(path, package_dirs)
        dirs = [str(Path(d)) for d in package_dirs] or [str(path.parent)]
        with _quiet_stderr() as said:
            try:
                model, collision, visual = pin.buildModelsFromUrdf(str(path), dirs)
            except (RuntimeError, ValueError) as exc:
                error: Exception | None = exc
            else:
                error = None
        for line in said:
            log.info("%s: %s", path.name, line)
        if error is not None:
            detail = " ".join(str(error).split()) or (said[0] if said else "")
            raise ConfigError(f"arm.urdf: cannot build a model from '{urdf}': {detail}"
                              ) from None
        roots = mesh_roots(path, package_dirs)
        for geom in [*visual.geometryObjects, *collision.geometryObjects]:
            mesh = str(geom.meshPath or "")
            if mesh and os.path.isabs(mesh) and not any(
                    Path(os.path.realpath(mesh)).is_relative_to(r) for r in roots):
                raise ConfigError(f"arm.urdf: the mesh of '{geom.name}' was found at "
                                  f"'{mesh}', outside the URDF's folder and arm.package_dirs")
        return model, visual, collision
    import example_robot_data

    loaded = example_robot_data.load(robot)
    return loaded.model, loaded.visual_model, loaded.collision_model


def load_arm(robot: str = "panda", *, urdf: str = "", package_dirs: Sequence[str] = (),
             locked_joints: Sequence[str] | None = None,
             joint_names: Sequence[str] | None = None) -> Arm:
    """Load a robot and lock the joints that do not take part (grippers).

    Args:
        robot: an example-robot-data name (a :data:`ROBOTS` spec gives the joints to lock).
        urdf: a URDF file instead of ``robot`` (meshes found through ``package_dirs``, by
            default the URDF's folder).
        package_dirs: folders that ``package://`` mesh paths are resolved against.
        locked_joints: joints to lock at their neutral position; ``None``: the spec's (none for
            a URDF or an unregistered robot).
        joint_names: the joints to keep, in order (from a trajectory); every other joint is
            locked, and the kept model must have exactly these joints.

    A spec's added frame (``RobotSpec.frame_parent``) is added to the reduced model.

    Returns:
        A fresh :class:`Arm` (the models are copies: callers may perturb them).

    Raises:
        ConfigError: an unknown robot, joint or URDF, or a kept joint that is not one revolute,
            continuous or prismatic degree of freedom.
    """
    key = "arm.urdf" if urdf else "arm.robot"
    if urdf:  # recorded as an absolute path: a trajectory rebuilds the arm from anywhere
        urdf = os.path.abspath(urdf)
        package_dirs = [os.path.abspath(d) for d in package_dirs]
    spec = None if urdf else robot_spec(robot)
    full, visual, collision = _load_full(robot, urdf, tuple(package_dirs))
    names = [full.names[i] for i in range(1, full.njoints)]
    if joint_names is not None:
        missing = [j for j in joint_names if j not in names]
        if missing:
            raise ConfigError(f"{key}: the {urdf or robot} model has no joint(s) "
                              f"{', '.join(missing)}")
        lock = [j for j in names if j not in joint_names]
    elif locked_joints is None:
        lock = list(spec.locked_joints) if spec else []
    else:
        lock = list(locked_joints)
    for j in lock:
        if j not in names:
            raise ConfigError(f"arm.locked_joints: the {urdf or robot} model has no joint "
                              f"'{j}'{did_you_mean(j, names)}")
    if lock:
        q_lock = pin.neutral(full)
        model, (vis, col) = pin.buildReducedModel(
            full, [visual, collision], [full.getJointId(j) for j in lock], q_lock)
    else:
        model, vis, col = full.copy(), visual.copy(), collision.copy()
    kept = tuple(model.names[i] for i in range(1, model.njoints))
    other = [f"{model.names[i]} ({model.joints[i].shortname()}: nq {model.joints[i].nq}, nv "
             f"{model.joints[i].nv})" for i in range(1, model.njoints)
             if (model.joints[i].nq, model.joints[i].nv) not in ((1, 1), (2, 1))]
    if other:
        raise ConfigError(f"{key}: the {urdf or robot} arm has joints with other than one degree "
                          f"of freedom: {', '.join(other)}; only revolute, continuous and "
                          f"prismatic joints are supported — lock the others with "
                          f"arm.locked_joints")
    if joint_names is not None and kept != tuple(joint_names):
        raise ConfigError(f"{key}: the rebuilt arm's joints {list(kept)} differ from "
                          f"{list(joint_names)}")
    if spec is not None and spec.frame_parent and not model.existFrame(spec.frame):
        parent_id = model.getFrameId(spec.frame_parent)
        parent = model.frames[parent_id]
        xyz, rpy = np.array(spec.frame_placement[:3]), np.array(spec.frame_placement[3:])
        model.addFrame(pin.Frame(spec.frame, parent.parentJoint, parent_id,
                                 parent.placement * pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz),
                                 pin.FrameType.OP_FRAME))
    return Arm(robot=urdf or robot, model=model, visual_model=vis, collision_model=col,
               joint_names=kept, urdf=urdf)


def load_panda_arm() -> Arm:
    """The Panda with both finger joints locked (the ``panda`` spec)."""
    return load_arm("panda")


def start_posture(arm: Arm, q0: Sequence[float], key: str = "arm.q0") -> np.ndarray:
    """Check a start posture against the arm and return its configuration (nq,).

    Args:
        arm: the reduced arm.
        q0: one value per kept joint [rad or m], in ``arm.joint_names`` order; a continuous
            joint takes any angle.
        key: the config key named in errors.

    Raises:
        ConfigError: naming ``key``, the joint and its range.
    """
    q = np.asarray(q0, dtype=float)
    model = arm.model
    if q.shape != (model.nv,):
        raise ConfigError(f"{key}: expected {model.nv} values (one per joint of {arm.robot}: "
                          f"{', '.join(arm.joint_names)}), got {len(q)}")
    lower, upper = joint_limits(model)
    for i in range(model.nv):
        if not lower[i] <= q[i] <= upper[i]:
            raise ConfigError(f"{key}[{i}] ({arm.joint_names[i]}): got {float(q[i]):.3g} rad, "
                              f"must lie within the joint limits [{lower[i]:.3g}, "
                              f"{upper[i]:.3g}] rad")
    return configuration_from_angles(model, q)


def is_continuous(model: pin.Model, joint_id: int) -> bool:
    """Whether joint ``joint_id`` is a revolute joint without limits (``(cos, sin)``, nq 2)."""
    joint = model.joints[joint_id]
    return bool(joint.nq == 2 and joint.nv == 1)


def joint_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limit of each joint (nv,) each [rad or m]; ``-inf, inf`` if continuous."""
    lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    for j in range(1, model.njoints):
        if not is_continuous(model, j):
            iq, iv = model.joints[j].idx_q, model.joints[j].idx_v
            lower[iv], upper[iv] = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
    return lower, upper


def configuration_from_angles(model: pin.Model,
                              angles: Sequence[float] | np.ndarray) -> np.ndarray:
    """Pinocchio's configuration (nq,) of one value per joint (nv,) [rad or m].

    A continuous joint's angle becomes ``(cos, sin)``; the other joints take their value.
    Every joint must have one degree of freedom (the models of :func:`load_arm`).
    """
    a = np.asarray(angles, dtype=float)
    if a.shape != (model.nv,):
        raise ValueError(f"expected {model.nv} joint values, got shape {a.shape}")
    q = np.array(pin.neutral(model), dtype=float)
    for j in range(1, model.njoints):
        iq, iv = model.joints[j].idx_q, model.joints[j].idx_v
        if is_continuous(model, j):
            q[iq:iq + 2] = math.cos(a[iv]), math.sin(a[iv])
        else:
            q[iq] = a[iv]
    return q


def angles_from_configuration(model: pin.Model, q: Sequence[float] | np.ndarray) -> np.ndarray:
    """One value per joint (nv,) [rad or m] of Pinocchio's configuration ``q`` (nq,).

    A continuous joint's ``(cos, sin)`` becomes its angle in ``(-pi, pi]``; the inverse of
    :func:`configuration_from_angles` up to whole turns.
    """
    qa = np.asarray(q, dtype=float)
    if qa.shape != (model.nq,):
        raise ValueError(f"expected a configuration of {model.nq} values, got shape {qa.shape}")
    angles = np.empty(model.nv)
    for j in range(1, model.njoints):
        iq, iv = model.joints[j].idx_q, model.joints[j].idx_v
        angles[iv] = (math.atan2(qa[iq + 1], qa[iq]) if is_continuous(model, j) else qa[iq])
    return angles
