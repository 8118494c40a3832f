"""The replay's scene: each trajectory's arm, surface or workpieces, tool, path and arrow.

:func:`_build_scene` places the trajectories side by side and records, per arm, its visual
meshes and their motion, the contact surface (or the recorded workpieces), the tool, the TCP
path, the force arrow coloured by the safety margin and the label, then aims the camera.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from pinocchio.visualize import MeshcatVisualizer

from robot_safety.replay.recorder import _animate, _path, _placements, _RecordingWindow, _Scene
from robot_safety.replay.scale import (
    CONTACT_EPS_N,
    STATE_COLORS,
    STATE_NAMES,
    _frame_with_z,
    _homogeneous,
    _translation,
    arrow_scale,
    margin_states,
    replay_frame_indices,
)
from robot_safety.replay.trajectory import ReplayTrajectory
from robot_safety.workpiece import Box, Cylinder, Plane, Sphere

COMPARE_SPACING_M = 0.6  # [m] distance between neighbouring arms along world y
_ROOT = "/meshcat/replay"
_SURFACE_THICKNESS_M = 0.01  # [m]
_SURFACE_MIN_HALF_M = 0.15  # [m] smallest half side of the surface patch
_SURFACE_BORDER_M = 0.08  # [m] patch border around the TCP path
_SHAFT_RADIUS_M = 0.008  # [m]
_HEAD_RADIUS_M = 0.02  # [m]
_HEAD_LENGTH_M = 0.035  # [m] cone length of an arrow longer than twice this
_LIMIT_MARK_RADIUS_M = 0.035  # [m] the disc marking |f_limit| on the arrow's axis
_LIMIT_MARK_COLOR = 0x111827
_TINY_SCALE = 1e-4  # scale of a hidden arrow part (a zero scale gives singular matrices)
_LABEL_HEIGHT_M = 0.85  # [m] label height above the arm's base
_LABEL_WIDTH_M = 0.36  # [m] (text heights scale with it)
# From the look-at point towards the camera: one arm seen from the front right; a comparison
# more from the front, so that the row of arms reads left to right.
_CAMERA_DIRECTION_ONE = np.array([1.0, -0.8, 0.55])
_CAMERA_DIRECTION_ROW = np.array([1.0, -0.3, 0.45])
_CAMERA_DISTANCE_M = 1.3  # [m] for one arm; grows with the width of a comparison
_CAMERA_HALF_FOV_TAN = 0.95  # tan of the half horizontal field of view assumed (aspect ~1.25)
_FRAME_MARGIN_M = 0.4  # [m] beyond the outer arms' bases kept in view
_LOOK_ABOVE_CONTACT_M = 0.2  # [m] the camera's target above the mean contact point


def _build_scene(trajs: dict[str, ReplayTrajectory], fps: float) -> _Scene:
    largest = max(max(float(np.max(np.abs(tr.f_true))), abs(tr.f_limit))
                  for tr in trajs.values())
    scene = _Scene(arrow_m_per_n=arrow_scale(largest))
    window = _RecordingWindow(scene)
    offsets = (np.arange(len(trajs)) - (len(trajs) - 1) / 2.0) * COMPARE_SPACING_M
    used: set[str] = set()
    camera_direction = _CAMERA_DIRECTION_ONE if len(trajs) == 1 else _CAMERA_DIRECTION_ROW
    loaded: dict[tuple[Any, ...], str] = {}  # an arm's identity -> the root that loaded it

    for (name, traj), y_offset in zip(trajs.items(), offsets, strict=True):
        root = f"{_ROOT}/{_unique_node_name(name, used)}"
        scene.send(SetTransform(_translation([0.0, float(y_offset), 0.0]), _path(root)))
        idx = replay_frame_indices(traj.t, fps)
        times = ((traj.t[idx] - traj.t[idx[0]]) * fps).tolist()  # [frames]
        arm = traj.arm
        model, visual_model = arm.model, arm.visual_model

        # Arm: Pinocchio's meshcat visualizer loads the visual model (each mesh file sent
        # once, later uses cloned) and places every geometry per frame (recorded as tracks).
        viz = MeshcatVisualizer(model, None, visual_model, copy_models=False)
        viz.initViewer(viewer=meshcat.Visualizer(window=window))
        first = loaded.setdefault((arm.robot, arm.urdf, tuple(arm.joint_names)), root)
        window.reuse = (f"{first}/arm", f"{root}/arm") if first != root else None
        viz.loadViewerModel(rootNodeName=root[len("/meshcat/"):] + "/arm")
        window.reuse = None
        for node, matrices in _placements(viz, window, traj.q[idx]).items():  # (frames, 4, 4)
            scale = np.linalg.norm(matrices[:, :3, :3], axis=1)  # column norms: the mesh scale
            rotations = matrices[:, :3, :3] / scale[:, None, :]
            scene.send(SetTransform(matrices[0], _path(node)))
            tracks = {"position": matrices[:, :3, 3].tolist(),
                      "quaternion": [pin.Quaternion(r).coeffs().tolist() for r in rotations]}
            if not np.allclose(scale, 1.0):
                tracks["scale"] = scale.tolist()
            _animate(scene, node, fps, times, **tracks)

        if traj.workpieces:
            _add_workpieces(scene, f"{root}/workpieces", traj)
        else:
            _add_surface(scene, f"{root}/surface", traj)
        if traj.tool and traj.frame and arm.model.existFrame(traj.frame):
            _add_tool(scene, f"{root}/tool", traj, idx, fps, times)
        _add_path(scene, f"{root}/tcp_path", traj.p_tcp[idx])
        _add_force_arrow(scene, f"{root}/contact_force", traj, idx, fps, times)
        _add_label(scene, f"{root}/label", name, traj, camera_direction)
        scene.readout.append({
            "name": name, "t": np.round(traj.t[idx] - traj.t[idx[0]], 6).tolist(),
            "f": np.round(traj.f_true[idx], 3).tolist(),
            "m": np.round(traj.margin[idx], 3).tolist(),
            "min_margin": round(float(np.min(traj.margin)), 3),
            "below": int(np.sum(traj.margin < 0.0))})

    _set_camera(scene, trajs, offsets, camera_direction)
    scene.send(SetAnimation(scene.animation, play=True, repetitions=1))
    return scene


def _add_surface(scene: _Scene, node: str, traj: ReplayTrajectory) -> None:
    """Thin box whose top face lies on the contact plane, centred under the TCP path."""
    n, p0 = traj.normal, traj.plane_point
    rot = _frame_with_z(n)
    e1, e2 = rot[:, 0], rot[:, 1]
    p = traj.p_tcp
    lo = np.array([np.min(p @ e1), np.min(p @ e2)])
    hi = np.array([np.max(p @ e1), np.max(p @ e2)])
    mid = (lo + hi) / 2.0
    half = np.maximum(_SURFACE_MIN_HALF_M, (hi - lo) / 2.0 + _SURFACE_BORDER_M)
    centre = mid[0] * e1 + mid[1] * e2 + float(p0 @ n) * n - 0.5 * _SURFACE_THICKNESS_M * n
    box = mg.Box([2.0 * float(half[0]), 2.0 * float(half[1]), _SURFACE_THICKNESS_M])
    scene.send(SetObject(box, mg.MeshPhongMaterial(color=0xB9A88C), _path(node)))
    scene.send(SetTransform(_homogeneous(rot, centre), _path(node)))


def _add_workpieces(scene: _Scene, node: str, traj: ReplayTrajectory) -> None:
    """The recorded workpieces at their TRUE poses: a plane as a patch, the others as solids."""
    color = 0xB9A88C
    for i, w in enumerate(traj.workpieces or ()):
        path = f"{node}/{i}_{w.shape}"
        if isinstance(w, Plane):
            _add_surface(scene, path, dataclasses.replace(
                traj, normal=np.array(w.normal), plane_point=np.array(w.point)))
            continue
        if isinstance(w, Box):
            geometry: Any = mg.Box([2.0 * h for h in w.half_sizes])
            pose = _homogeneous(np.array(w.rotation), w.center)
        elif isinstance(w, Cylinder):
            geometry = mg.Cylinder(2.0 * w.half_length, radius=w.radius)
            # three.js cylinders run along their y axis: turn y onto the part's axis
            pose = _homogeneous(_frame_with_z(np.array(w.axis)) @ _Y_TO_Z, w.center)
        elif isinstance(w, Sphere):
            geometry, pose = mg.Sphere(w.radius), _translation(w.center)
        else:  # pragma: no cover - workpieces_from_arrays gives these four
            continue
        scene.send(SetObject(geometry, mg.MeshPhongMaterial(color=color), _path(path)))
        scene.send(SetTransform(pose, _path(path)))


#: Rotation taking three.js's cylinder axis (y) onto z.
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _add_tool(scene: _Scene, node: str, traj: ReplayTrajectory, idx: np.ndarray, fps: float,
              times: list[float]) -> None:
    """The tool (a ball tip or a disc) on the contact frame, moving with it."""
    if traj.tool is None:
        return
    shape, radius, thickness = traj.tool
    arm = traj.arm
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId(traj.frame)
    positions, quats = [], []
    for q in traj.q[idx]:
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[fid]
        positions.append(np.array(oMf.translation).tolist())
        quats.append(pin.Quaternion(oMf.rotation).coeffs().tolist())
    scene.send(SetTransform(_homogeneous(np.eye(3), positions[0]), _path(node)))
    _animate(scene, node, fps, times, position=positions, quaternion=quats)
    material = mg.MeshPhongMaterial(color=0xE07020)
    if shape == "disc":
        geometry: Any = mg.Cylinder(thickness, radius=radius)
        local = _homogeneous(_Y_TO_Z, [0.0, 0.0, -0.5 * thickness])
    else:
        geometry, local = mg.Sphere(radius), _translation([0.0, 0.0, -radius])
    scene.send(SetObject(geometry, material, _path(f"{node}/shape")))
    scene.send(SetTransform(local, _path(f"{node}/shape")))


def _add_path(scene: _Scene, node: str, p_tcp: np.ndarray) -> None:
    """TCP path as a line, drawn over the surface (the TCP is a few mm inside it in contact)."""
    points = np.ascontiguousarray(p_tcp.T, dtype=np.float32)
    material = mg.LineBasicMaterial(color=0x1D3FBB, transparent=True, depthTest=False)
    line = mg.Line(mg.PointsGeometry(points), material)
    cmd = SetObject(line, path=_path(node)).lower()
    cmd["object"]["object"]["renderOrder"] = 5
    scene.send(cmd)


def _add_force_arrow(scene: _Scene, node: str, traj: ReplayTrajectory, idx: np.ndarray,
                     fps: float, times: list[float]) -> None:
    """Arrow at the TCP along +normal, length ∝ |f_c|, one pre-coloured copy per safety state."""
    f = traj.f_true[idx]
    state = margin_states(traj.margin[idx])
    in_contact = np.abs(f) > CONTACT_EPS_N
    length = np.where(in_contact, np.abs(f) * scene.arrow_m_per_n, 0.0)
    head = np.minimum(_HEAD_LENGTH_M, 0.5 * length)
    shaft = length - head
    # Arrow frame: +y (three.js cylinder axis) along the outward normal.
    rot = _frame_with_z(traj.normal)[:, [1, 2, 0]]
    scene.send(SetTransform(_homogeneous(rot, traj.p_tcp[idx[0]]), _path(node)))
    normals = traj.normal_true
    if normals is None:
        _animate(scene, node, fps, times, position=traj.p_tcp[idx].tolist())
    else:  # the normal turns with the part: the arrow follows it
        quats = [pin.Quaternion(_frame_with_z(nk)[:, [1, 2, 0]]).coeffs().tolist()
                 for nk in normals[idx]]
        _animate(scene, node, fps, times, position=traj.p_tcp[idx].tolist(),
                 quaternion=quats)

    shaft_scale = np.maximum(shaft, _TINY_SCALE)
    head_scale = np.maximum(head / _HEAD_LENGTH_M, _TINY_SCALE)
    ones = np.ones_like(shaft)
    zeros = np.zeros_like(shaft)
    _animate(scene, f"{node}/shaft", fps, times,
             position=np.column_stack([zeros, shaft / 2.0, zeros]).tolist(),
             scale=np.column_stack([ones, shaft_scale, ones]).tolist())
    _animate(scene, f"{node}/head", fps, times,
             position=np.column_stack([zeros, shaft + head / 2.0, zeros]).tolist(),
             scale=np.column_stack([head_scale, head_scale, head_scale]).tolist())
    shapes = {"shaft": mg.Cylinder(1.0, radius=_SHAFT_RADIUS_M),
              "head": mg.Cylinder(_HEAD_LENGTH_M, radiusTop=0.0, radiusBottom=_HEAD_RADIUS_M)}
    for part, shape in shapes.items():
        for s, (state_name, color) in enumerate(zip(STATE_NAMES, STATE_COLORS, strict=True)):
            leaf = f"{node}/{part}/{state_name}"
            material = mg.MeshBasicMaterial(color=color, transparent=True, depthTest=False)
            cmd = SetObject(shape, material, _path(leaf)).lower()
            cmd["object"]["object"]["renderOrder"] = 10
            scene.send(cmd)
            visible = (in_contact & (state == s)).tolist()
            scene.send(SetProperty("visible", bool(visible[0]), _path(leaf)))
            _animate(scene, leaf, fps, times, visible=visible)
    # The limit: a disc across the arrow's axis at |f_limit|, shown in contact.
    mark = f"{node}/limit"
    disc = mg.Cylinder(0.003, radius=_LIMIT_MARK_RADIUS_M)
    material = mg.MeshBasicMaterial(color=_LIMIT_MARK_COLOR, transparent=True, opacity=0.75,
                                    depthTest=False)
    cmd = SetObject(disc, material, _path(mark)).lower()
    cmd["object"]["object"]["renderOrder"] = 11
    scene.send(cmd)
    limit_length = abs(traj.f_limit) * scene.arrow_m_per_n
    scene.send(SetTransform(_translation([0.0, limit_length, 0.0]), _path(mark)))
    scene.send(SetProperty("visible", bool(in_contact[0]), _path(mark)))
    _animate(scene, mark, fps, times, visible=in_contact.tolist())


def _add_label(scene: _Scene, node: str, name: str, traj: ReplayTrajectory,
               camera_direction: np.ndarray) -> None:
    """Name and minimum margin on a plate coloured by the worst state, turned to the camera."""
    margin = traj.margin
    worst = int(np.max(margin_states(margin)))
    facing = camera_direction * np.array([1.0, 1.0, 0.0])
    normal = facing / np.linalg.norm(facing)
    up = np.array([0.0, 0.0, 1.0])
    rot = np.column_stack([np.cross(up, normal), up, normal])
    scene.send(SetTransform(_homogeneous(rot, [0.0, 0.0, _LABEL_HEIGHT_M]), _path(node)))
    w = _LABEL_WIDTH_M
    plate = mg.Box([w, 0.38 * w, 0.005])
    scene.send(SetObject(plate, mg.MeshLambertMaterial(color=STATE_COLORS[worst]),
                         _path(f"{node}/plate")))
    lines = {"name": (name, 0.067 * w, 64),
             "margin": (f"min margin {float(np.min(margin)):+.2f} N", -0.1 * w, 40)}
    for key, (text, height, font_size) in lines.items():
        texture = mg.GenericTexture({"type": "_text", "text": text, "font_size": font_size,
                                     "font_face": "sans-serif"})
        material = mg.MeshBasicMaterial(map=texture, transparent=True, alphaTest=0.3)
        plane = _PlaneGeometry(w, w)
        text_node = f"{node}/{key}"
        scene.send(SetObject(plane, material, _path(text_node)))
        # The canvas draws the text's baseline at its centre: shift it up by ~1/3 font height.
        shift = height - w * font_size / 256.0 / 3.0
        scene.send(SetTransform(_translation([0.0, shift, 0.004]), _path(text_node)))


def _set_camera(scene: _Scene, trajs: dict[str, ReplayTrajectory], offsets: np.ndarray,
                camera_direction: np.ndarray) -> None:
    """Aim just above the contact, from the front right, as close as fits every arm.

    The target is :data:`_LOOK_ABOVE_CONTACT_M` above the mean TCP position in contact (the
    mean TCP without contact), so the tool, the arrow and the arm above it are in the middle
    of the view. The distance fits the row of arms (plus :data:`_FRAME_MARGIN_M` each side)
    into a horizontal field of view of half-angle ``atan(_CAMERA_HALF_FOV_TAN)``.

    meshcat 0.3.2's camera always looks at, and orbits about, the world origin (its orbit
    target cannot be set by a command). So the point of interest is moved there instead: the
    replay content and meshcat's floor grid and axes are shifted by minus that point.
    """
    points = []
    for tr in trajs.values():
        contact = np.abs(tr.f_true) > CONTACT_EPS_N
        points.append(np.mean(tr.p_tcp[contact] if np.any(contact) else tr.p_tcp, axis=0))
    tcp = np.mean(points, axis=0)
    look_at = np.array([tcp[0], 0.0, tcp[2] + _LOOK_ABOVE_CONTACT_M])
    for node in (_ROOT, "/Grid", "/Axes"):
        scene.send(SetTransform(_translation(-look_at), _path(node)))
    half_span = 0.5 * float(offsets[-1] - offsets[0]) if offsets.size > 1 else 0.0
    direction = camera_direction / np.linalg.norm(camera_direction)
    across = math.sqrt(max(1e-9, 1.0 - direction[1] ** 2))  # the row's extent seen face-on
    distance = max(_CAMERA_DISTANCE_M,
                   (half_span * across + _FRAME_MARGIN_M) / _CAMERA_HALF_FOV_TAN)
    eye = direction * distance
    # The camera sits in meshcat's y-up "rotated" frame: world (x, y, z) is (x, z, -y) there.
    scene.send(SetProperty("position", [float(eye[0]), float(eye[2]), float(-eye[1])],
                           _path("/Cameras/default/rotated/<object>")))


class _PlaneGeometry(mg.Geometry):
    """three.js ``PlaneGeometry`` (not wrapped by meshcat 0.3.2), in its local x-y plane."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width, self.height = width, height

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width,
                "height": self.height}


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "unnamed"


def _unique_node_name(name: str, used: set[str]) -> str:
    base = _safe_name(name)
    node, k = base, 2
    while node in used:
        node, k = f"{base}_{k}", k + 1
    used.add(node)
    return node
