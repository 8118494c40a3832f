"""Self-contained HTML replay of arm contact trajectories in meshcat's viewer (``replay.html``).

The page is meshcat's own viewer (its ``main.min.js`` inlined) followed by the scene as meshcat
command messages (``set_object``, ``set_transform``, ``set_property``, ``set_animation``), each
msgpack-encoded and base64-embedded, i.e. the bytes a meshcat server would store and replay to a
browser. No server, port, subprocess or network is involved: the file opens in any browser.

Scene, per trajectory (world frame, z up, metres):

- the arm's visual meshes (the robot, kept joints and URDF the trajectory records: ``robot``,
  ``joint_names``, ``urdf``, ``package_dirs``; a file without them is the Panda), loaded and
  placed by Pinocchio's :class:`~pinocchio.visualize.MeshcatVisualizer` (``loadViewerModel``,
  then ``display(q)`` per frame on the TRUE joint positions) into a recording meshcat window
  instead of a server: the placements become animation tracks;
- the contact surface: a thin patch whose top face lies on the plane through ``plane_point``
  with outward unit normal ``normal``, centred under the TCP path; or, when the trajectory
  records its workpieces (a MuJoCo run: ``workpiece_shape``, ``workpiece_center``,
  ``workpiece_rotation``, ``workpiece_size``), each of them at its TRUE pose (a plane as that
  patch, boxes, cylinders and spheres as solids), and the tool (``tool_shape``, ``tool_size``)
  on the contact frame (``frame``);
- the TCP path (a line, drawn over the surface so the few millimetres of penetration do not
  hide it);
- the contact force on the tool, an arrow from the TCP along ``+normal`` (``f_c < 0`` when
  pressing, so the force vector ``f_c * (-normal)`` points out of the surface; along the
  per-step ``normal_true`` when the trajectory has it, turning on curved parts), hidden out of
  contact, drawn over the arm so the fingers do not hide it. Its length per newton is chosen
  per page (:func:`arrow_scale`: the largest force reads about :data:`ARROW_MAX_M` long, at a
  round number of cm per N). A dark disc on the arrow's axis at ``|f_limit|`` marks the limit:
  an arrow reaching past the disc presses past the limit. The arrow's colour is the safety
  margin ``f_c - f_limit``: green above :data:`NEAR_MARGIN_N`, amber in
  ``[0, NEAR_MARGIN_N]``, red below 0 (limit violated). Three pre-coloured arrows swap
  visibility over time: meshcat's animation drives node properties (position, quaternion,
  scale, visible), not material colours;
- a label (trajectory name, minimum margin) on a backing plate in the colour of the worst state.

Several trajectories are placed side by side, :data:`COMPARE_SPACING_M` apart along world ``y``
in the order given (left to right from the default camera). A mesh is embedded once: a later
``set_object`` of the same content (same file, scale and material, whatever its uuids) becomes a
clone of the loaded object in the page, and an arm of a robot already on the page clones that
arm's meshes without packing or comparing them again.

meshcat 0.3.2's camera looks at, and orbits about, the page's origin; the scene-tree node
``replay`` (and meshcat's grid and axes) is shifted so that this origin is just above the
contact points, and the camera is placed as close as fits every arm in view.

Playback runs in real time (frames down-sampled to ``fps``) with meshcat's controls ("Open
Controls" → Animations: play, pause, reset, time). A readout in the page's lower left shows the
replay time and, per arm, the true contact force and margin at that time. Opening the page with
``#t=<seconds>`` appended to its address pauses the replay at that time.

The large commands (meshes, the animation) are gzip-compressed before base64 and inflated in the
page by fflate (``web/fflate.min.js``, MIT, 34 kB; synchronous, so the page is ready when its
scripts have run): the Panda's Collada meshes shrink about threefold. The page is the template
``web/replay.html.j2`` (jinja2, autoescaped) with its script ``web/replay.js``.
"""

from __future__ import annotations

import base64
import gzip
import hashlib
import json
import logging
import math
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import msgpack
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from meshcat.path import Path as MeshcatPath
from pinocchio.visualize import MeshcatVisualizer

from robot_safety import assets
from robot_safety.errors import ConfigError, InputError
from robot_safety.fileio import write_text_atomic
from robot_safety.robot import Arm, load_arm
from robot_safety.workpiece import Box, Cylinder, Plane, Sphere, workpieces_from_arrays

logger = logging.getLogger(__name__)

ARROW_MAX_M = 0.3  # [m] about the length of the page's longest force arrow
NEAR_MARGIN_N = 1.0  # [N] margin at or below which the arrow turns amber
COMPARE_SPACING_M = 0.6  # [m] distance between neighbouring arms along world y
CONTACT_EPS_N = 1e-9  # [N] |f_c| above which the arrow is shown

STATE_NAMES: tuple[str, ...] = ("safe", "near", "violated")
STATE_COLORS: tuple[int, ...] = (0x22C55E, 0xF59E0B, 0xEF4444)  # green, amber, red

ARM_KEYS: tuple[str, ...] = ("q", "p_tcp", "normal")
_REQUIRED_KEYS: tuple[str, ...] = ("t", "f_true")

_VIEWER_JS = Path(mg.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
_ROOT = "/meshcat/replay"
_SURFACE_THICKNESS_M = 0.01  # [m]
_SURFACE_MIN_HALF_M = 0.15  # [m] smallest half side of the surface patch
_SURFACE_BORDER_M = 0.08  # [m] patch border around the TCP path
_SHAFT_RADIUS_M = 0.008  # [m]
_HEAD_RADIUS_M = 0.02  # [m]
_HEAD_LENGTH_M = 0.035  # [m] cone length of an arrow longer than twice this
_LIMIT_MARK_RADIUS_M = 0.035  # [m] the disc marking |f_limit| on the arrow's axis
_LIMIT_MARK_COLOR = 0x111827
_COMPRESS_BYTES = 4096  # commands larger than this are gzip-compressed in the page
#: zlib level of those: 3 packs the Panda's meshes to 4.28 MB in 0.21 s, where 6 takes 0.67 s
#: for 3.99 MB (and 1 takes 0.10 s for 4.51 MB)
_GZIP_LEVEL = 3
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


# ----------------------------------------------------------------------------------- loading


#: Largest uncompressed size of a trajectory archive ``replay`` reads (a 1 h arm run is ~1.4 GB).
MAX_TRAJECTORY_BYTES: int = 2 * 2**30


def load_replay_trajectory(path: str | Path) -> dict[str, Any]:
    """Load a ``trajectory.npz`` of an arm plant and check it can be replayed.

    Args:
        path: an ``.npz`` archive with at least ``t`` (N,), ``q`` (N, nq), ``p_tcp`` (N, 3),
            ``f_true`` (N,), ``normal`` (3,) and ``margin`` (N,) or ``f_limit`` (scalar);
            ``plane_point`` (3,) is optional (see :func:`validate_replay_trajectory`).

    Returns:
        The arrays of :func:`validate_replay_trajectory`.

    Raises:
        InputError: the file is missing, not a readable npz archive, lacks the arm's keys (a
            point_mass trajectory has no joints) or holds arrays of the wrong shape.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a directory, not a file" if path.is_dir() else "does not exist"
        raise InputError(f"replay trajectory '{path}' {what}")
    source = f"replay trajectory '{path}'"
    _check_archive(path, source)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: np.asarray(archive[name]) for name in archive.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise InputError(f"{source} is not a readable .npz archive "
                         f"({type(exc).__name__}: {_one_line(exc)})") from exc
    except MemoryError:
        raise InputError(f"{source} does not fit in memory") from None
    return validate_replay_trajectory(arrays, source=str(path))


def _check_archive(path: Path, source: str) -> None:
    """Refuse a file that is not an ``.npz`` archive of plain arrays, before reading it.

    Reads only the zip directory and each array's ``.npy`` header: the declared shapes and
    types must fit :data:`MAX_TRAJECTORY_BYTES` and the bytes the archive holds, and no array
    may hold Python objects (pickled data).

    Raises:
        InputError: naming what the file is instead, or the array and its declared size.
    """
    if not zipfile.is_zipfile(path):
        with path.open("rb") as fh:
            head = fh.read(6)
        what = ("holds a single array (.npy), not an .npz archive of named arrays"
                if head == b"\x93NUMPY" else "is not an .npz archive")
        raise InputError(f"{source} {what}: replay reads the <filter>/trajectory.npz of an arm "
                         f"run")
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            total = sum(info.file_size for info in infos)
            if total > MAX_TRAJECTORY_BYTES:
                raise InputError(f"{source} expands to {total / 2**30:.3g} GiB; at most "
                                 f"{MAX_TRAJECTORY_BYTES / 2**30:.0f} GiB is read")
            for info in infos:
                if info.filename.endswith(".npy"):
                    _check_npy_header(zf, info, source)
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(f"{source} is not a readable .npz archive "
                         f"({type(exc).__name__}: {_one_line(exc)})") from exc


def _check_npy_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, source: str) -> None:
    """Check one member's ``.npy`` header against what the archive holds."""
    key = info.filename[:-len(".npy")]
    with zf.open(info) as fh:
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        except (ValueError, SyntaxError, TypeError) as exc:
            raise InputError(f"{source}: array '{key}' has an unreadable header "
                             f"({_one_line(exc)})") from exc
    if dtype.hasobject:
        raise InputError(f"{source}: array '{key}' holds Python objects (pickled data), which "
                         f"replay never loads; a trajectory holds numbers and strings")
    nbytes = math.prod(int(n) for n in shape) * int(dtype.itemsize)
    if nbytes > info.file_size:
        raise InputError(f"{source}: array '{key}' declares shape {tuple(shape)} "
                         f"({nbytes:.3g} bytes) but the archive holds {info.file_size} bytes "
                         f"of it: a damaged or forged file")


def validate_replay_trajectory(data: Mapping[str, Any], *,
                               source: str = "trajectory") -> dict[str, Any]:
    """Check the arrays a replay needs and complete the derivable ones.

    Args:
        data: named arrays as in ``<filter>/trajectory.npz`` (extra keys are ignored).
        source: name of the trajectory in error messages.

    Returns:
        A new dict with float arrays ``t`` (N,) [s], ``q`` (N, nq) [rad], ``p_tcp`` (N, 3) [m],
        ``f_true`` (N,) [N], ``margin`` (N,) [N], ``normal`` (3,) (unit), ``plane_point`` (3,)
        [m] and 0-d ``f_limit`` [N]. A missing ``margin`` is ``f_true - f_limit``, a missing
        ``f_limit`` is the median of ``f_true - margin``, a missing ``plane_point`` is the TCP
        at the first contact sample (or, without contact, 5 cm beyond the path's deepest point
        along ``-normal``). Optional, else ``None``: ``workpieces`` (the recorded parts),
        ``normal_true`` (N, 3) (the TRUE normal per step, unit), ``tool`` (shape, radius,
        thickness); ``frame`` the contact frame's name (``""`` when not recorded). The arm:
        string ``robot``, ``urdf``, tuples ``joint_names`` and ``package_dirs`` (absent: the
        Panda of version 0.1's files), and the ``arm`` itself (:class:`~robot_safety.robot.Arm`,
        rebuilt from them; ``nq`` = its joints).

    Raises:
        InputError: a key is missing, an array has the wrong shape, or a value is not finite.
    """
    missing_arm = [k for k in ARM_KEYS if k not in data]
    if missing_arm:
        raise InputError(f"{source}: missing arm key(s) {_names(missing_arm)} — a replay needs "
                         f"an arm plant's joint trajectory (a point_mass trajectory has no "
                         f"arm joints)")
    missing = [k for k in _REQUIRED_KEYS if k not in data]
    if "margin" not in data and "f_limit" not in data:
        missing.append("margin' or 'f_limit")
    if missing:
        raise InputError(f"{source}: missing key(s) {_names(missing)}")

    arrays = {k: _float_array(data[k], k, source) for k in (*_REQUIRED_KEYS, *ARM_KEYS)}
    for key, arr in arrays.items():
        _check_plausible(arr, key, source)
    t = arrays["t"]
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"{source}: 't' has shape {t.shape}, expected (N,) with N >= 1")
    n = t.size
    arm = _trajectory_arm(data, source)
    for key, shape in {"f_true": ("N",), "q": ("N", arm.model.nq), "p_tcp": ("N", 3),
                       "normal": (3,)}.items():
        _check_shape(arrays[key], key, shape, source, n)
    if n > 1 and np.any(np.diff(t) < 0):
        raise InputError(f"{source}: 't' is not non-decreasing")
    norm = float(np.linalg.norm(arrays["normal"]))
    if norm < 1e-9:
        raise InputError(f"{source}: 'normal' is the zero vector, expected the plane's outward "
                         f"unit normal")
    normal = arrays["normal"] / norm
    f_true = arrays["f_true"]

    margin: np.ndarray | None = None
    if "margin" in data:
        margin = _float_array(data["margin"], "margin", source)
        _check_plausible(margin, "margin", source)
        _check_shape(margin, "margin", ("N",), source, n)
    if "f_limit" in data:
        f_limit_arr = _float_array(data["f_limit"], "f_limit", source)
        _check_plausible(f_limit_arr, "f_limit", source)
        if f_limit_arr.size != 1:
            raise InputError(f"{source}: 'f_limit' has shape {f_limit_arr.shape}, expected a "
                             f"scalar")
        f_limit = float(f_limit_arr.reshape(()))
        if margin is None:
            margin = f_true - f_limit
    elif margin is not None:
        f_limit = float(np.median(f_true - margin))

    if "plane_point" in data:
        plane_point = _float_array(data["plane_point"], "plane_point", source)
        _check_plausible(plane_point, "plane_point", source)
        _check_shape(plane_point, "plane_point", (3,), source, n)
    else:
        plane_point = _guess_plane_point(arrays["p_tcp"], f_true, normal)
        logger.info("%s: no 'plane_point'; surface placed through %s", source,
                    np.array2string(plane_point, precision=4))

    if margin is None:  # pragma: no cover - both missing was rejected above
        raise InputError(f"{source}: needs 'margin' or 'f_limit'")
    workpieces = None
    if "workpiece_shape" in data:
        try:
            workpieces = workpieces_from_arrays(data)
        except ConfigError as exc:
            raise InputError(f"{source}: {exc}") from None
    normals = None
    if data.get("normal_true") is not None:  # None: an already validated trajectory's
        normals = _float_array(data["normal_true"], "normal_true", source)
        _check_shape(normals, "normal_true", ("N", 3), source, n)
        norms = np.linalg.norm(normals, axis=1)
        normals = np.where(norms[:, None] > 1e-9, normals / np.maximum(norms, 1e-12)[:, None],
                           normal)
    tool = None
    if "tool_shape" in data and "tool_size" in data:
        size = _float_array(data["tool_size"], "tool_size", source).reshape(-1)
        _check_shape(size, "tool_size", (2,), source, n)
        tool = (_text(data, "tool_shape"), float(size[0]), float(size[1]))
    return {"arm": arm, "workpieces": workpieces, "normal_true": normals, "tool": tool,
            "frame": _text(data, "frame"), "robot": np.array(arm.robot if not arm.urdf else ""),
            "urdf": np.array(arm.urdf), "joint_names": np.array(arm.joint_names),
            "package_dirs": np.array(_package_dirs(data), dtype=str),
            "filter": _text(data, "filter"), "scenario": _text(data, "scenario"),
            "t": t, "q": arrays["q"], "p_tcp": arrays["p_tcp"], "f_true": f_true,
            "margin": margin, "normal": normal, "plane_point": plane_point,
            "f_limit": np.asarray(f_limit)}


def _text(data: Mapping[str, Any], key: str) -> str:
    """A 0-d string entry of a trajectory (``filter``, ``scenario``), ``""`` if absent."""
    value = np.asarray(data.get(key, ""))
    return str(value.reshape(())) if value.size == 1 and value.dtype.kind in "US" else ""


def _package_dirs(data: Mapping[str, Any]) -> list[str]:
    return [str(v) for v in np.asarray(data.get("package_dirs", [])).reshape(-1)]


def _trajectory_arm(data: Mapping[str, Any], source: str) -> Arm:
    """Rebuild the arm a trajectory records (the 0.1 files, without ``robot``: the Panda)."""
    urdf = _text(data, "urdf")
    joints = ([str(v) for v in np.asarray(data["joint_names"]).reshape(-1)]
              if "joint_names" in data else None)
    try:
        return load_arm("" if urdf else (_text(data, "robot") or "panda"), urdf=urdf,
                        package_dirs=_package_dirs(data), joint_names=joints)
    except ConfigError as exc:
        raise InputError(f"{source}: cannot rebuild its arm: {exc}") from None


def margin_states(margin: np.ndarray) -> np.ndarray:
    """Safety state per sample: 0 safe (margin > :data:`NEAR_MARGIN_N`), 1 near, 2 violated.

    Args:
        margin: true margin ``f_c - f_limit`` [N], any shape.

    Returns:
        int array of the shape of ``margin``; indexes :data:`STATE_NAMES` / :data:`STATE_COLORS`.
    """
    margin = np.asarray(margin, dtype=float)
    return np.where(margin < 0.0, 2, np.where(margin <= NEAR_MARGIN_N, 1, 0))


def replay_frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Pick the samples a replay shows: the nearest to every ``1/fps`` tick, plus the last.

    Args:
        t: sample times [s] of shape (N,), non-decreasing.
        fps: replay frame rate [1/s].

    Returns:
        Increasing unique indices into ``t``.
    """
    t = np.asarray(t, dtype=float)
    n_ticks = int(math.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
    ticks = t[0] + np.arange(n_ticks) / fps
    right = np.clip(np.searchsorted(t, ticks), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    idx = np.where(np.abs(ticks - t[left]) <= np.abs(t[right] - ticks), left, right)
    idx = np.unique(np.append(idx, t.size - 1))
    return idx


def arrow_scale(max_force_n: float) -> float:
    """Arrow length per newton [m/N]: a round 1, 2, 2.5 or 5 x 10^k.

    ``max_force_n`` is drawn at most :data:`ARROW_MAX_M` long (and at least 0.4 of it).

    Args:
        max_force_n: the largest ``|f_c|`` (or ``|f_limit|``) the page shows [N]; <= 0 gives
            1 cm/N.
    """
    if not (math.isfinite(max_force_n) and max_force_n > 0.0):
        return 0.01
    raw = ARROW_MAX_M / max_force_n
    decade = 10.0 ** math.floor(math.log10(raw))
    return max(m * decade for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * decade <= raw * (1 + 1e-12))


# ----------------------------------------------------------------------------------- writing


def write_replay(trajectories: Mapping[str, Mapping[str, np.ndarray]], out_path: str | Path, *,
                 fps: float = 50.0, title: str = "") -> Path:
    """Write one self-contained HTML page replaying one or several Panda trajectories.

    Args:
        trajectories: name (e.g. the filter) → arrays as in ``trajectory.npz`` (see
            :func:`validate_replay_trajectory`); several names are shown side by side.
        out_path: the ``.html`` file to write (parent folders are created).
        fps: replay frame rate [1/s]; playback is in real time.
        title: page title; defaults to the trajectory names.

    Returns:
        ``out_path`` as a :class:`~pathlib.Path`.

    Raises:
        InputError: no trajectory, a non-positive ``fps``, or an unusable trajectory.
    """
    if not trajectories:
        raise InputError("write_replay: no trajectory given")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError(f"write_replay: fps must be a positive number, got {fps!r}")
    trajs = {str(name): validate_replay_trajectory(data, source=f"trajectory '{name}'")
             for name, data in trajectories.items()}
    title = title or "robot_safety replay — " + ", ".join(trajs)
    scene = _build_scene(trajs, float(fps))
    page = _render_page(scene, trajs, title, float(fps))

    out_path = Path(out_path)
    write_text_atomic(out_path, page)
    logger.info("wrote replay %s (%d trajectories, %.1f MB)", out_path, len(trajs),
                out_path.stat().st_size / 1e6)
    return out_path


_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def _ext(obj: Any) -> msgpack.ExtType:
    """The typed arrays of meshcat (``umsgpack.Ext``) for the C packer.

    ``msgpack`` (C) packs what meshcat's pure-Python ``umsgpack`` would, byte for byte, ~20x
    faster (0.03 s against 0.54 s for the default compare's page).
    """
    if isinstance(obj, umsgpack.Ext):
        return msgpack.ExtType(obj.type, obj.data)
    raise TypeError(f"cannot pack {type(obj).__name__} for the replay page")


def _content_key(obj: Any) -> str:
    """A hash of a lowered meshcat object with its uuids numbered by first appearance.

    Equal meshes (file, scale, material) give equal keys whatever uuids they were given.
    """
    def raw(value: Any) -> str:  # typed arrays (msgpack Ext) and bytes
        data = getattr(value, "data", value)
        return hashlib.sha1(bytes(data)).hexdigest()

    def digest(value: Any) -> Any:  # a mesh file's text by its hash: the uuids are outside it
        if isinstance(value, dict):
            return {k: digest(v) for k, v in value.items()}
        if isinstance(value, list):
            return [digest(v) for v in value]
        if isinstance(value, str) and len(value) > _COMPRESS_BYTES:
            return "sha1:" + hashlib.sha1(value.encode("utf-8")).hexdigest()
        return value

    text = json.dumps(digest(obj), sort_keys=True, default=raw)
    order: dict[str, str] = {}
    text = _UUID.sub(lambda m: order.setdefault(m.group(0), f"#{len(order)}"), text)
    return hashlib.sha1(text.encode("utf-8")).hexdigest()


class _RecordingWindow:
    """A meshcat window that records into a :class:`_Scene` instead of sending to a server.

    While ``frame`` is a dict, transforms are collected there (path -> matrix) instead: one
    frame of the animation, as :meth:`MeshcatVisualizer.display` places every geometry.
    """

    def __init__(self, scene: _Scene) -> None:
        self.scene = scene
        self.frame: dict[str, np.ndarray] | None = None
        #: while loading an arm whose visual model an earlier arm loaded: (its root, ours)
        self.reuse: tuple[str, str] | None = None

    def send(self, command: Any) -> None:
        if self.frame is not None and isinstance(command, SetTransform):
            self.frame[command.path.lower()] = np.asarray(command.matrix, dtype=float)
            return
        if self.reuse is not None and hasattr(command, "lower"):
            # the same geometry under another arm's root: a clone, neither packed nor hashed
            command = command.lower()  # SetObject, or Pinocchio's own mesh commands
            first, mine = self.reuse
            path = command.get("path", "")
            if command.get("type") == "set_object" and path.startswith(mine):
                self.scene.clone(first + path[len(mine):], path)
                return
        self.scene.send(command)  # lowered or not: the scene takes both


@dataclass
class _Scene:
    """Replay steps in page order, and the data of the page's live readout.

    A step is ``("cmd", base64 msgpack)``, ``("gz", base64 gzip msgpack)`` or
    ``("clone", src, dst)``.
    """

    arrow_m_per_n: float = 0.01
    steps: list[tuple[str, ...]] = field(default_factory=list)
    animation: Animation = field(default_factory=Animation)
    readout: list[dict[str, Any]] = field(default_factory=list)
    objects: dict[str, str] = field(default_factory=dict)  # content key -> first path

    def send(self, command: Any) -> None:
        """Record a meshcat command; a mesh already sent under another path is cloned."""
        lowered = command.lower() if hasattr(command, "lower") else command
        data = msgpack.packb(lowered, use_single_float=True, default=_ext)
        if len(data) > _COMPRESS_BYTES and lowered.get("type") == "set_object":  # a mesh
            key = _content_key(lowered["object"])
            first = self.objects.setdefault(key, lowered["path"])
            if first != lowered["path"]:
                self.clone(first, lowered["path"])
                return
        if len(data) > _COMPRESS_BYTES:
            self.steps.append(("gz", base64.b64encode(gzip.compress(data, _GZIP_LEVEL, mtime=0))
                               .decode("ascii")))
        else:
            self.steps.append(("cmd", base64.b64encode(data).decode("ascii")))

    def clone(self, src: str, dst: str) -> None:
        self.steps.append(("clone", src, dst))


def _build_scene(trajs: dict[str, dict[str, Any]], fps: float) -> _Scene:
    largest = max(max(float(np.max(np.abs(tr["f_true"]))), abs(float(tr["f_limit"])))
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
        idx = replay_frame_indices(traj["t"], fps)
        times = ((traj["t"][idx] - traj["t"][idx[0]]) * fps).tolist()  # [frames]
        arm = traj["arm"]
        model, visual_model = arm.model, arm.visual_model

        # Arm: Pinocchio's meshcat visualizer loads the visual model (each mesh file sent
        # once, later uses cloned) and places every geometry per frame (recorded as tracks).
        viz = MeshcatVisualizer(model, None, visual_model, copy_models=False)
        viz.initViewer(viewer=meshcat.Visualizer(window=window))
        first = loaded.setdefault((arm.robot, arm.urdf, tuple(arm.joint_names)), root)
        window.reuse = (f"{first}/arm", f"{root}/arm") if first != root else None
        viz.loadViewerModel(rootNodeName=root[len("/meshcat/"):] + "/arm")
        window.reuse = None
        for node, matrices in _placements(viz, window, traj["q"][idx]).items():  # (frames, 4, 4)
            scale = np.linalg.norm(matrices[:, :3, :3], axis=1)  # column norms: the mesh scale
            rotations = matrices[:, :3, :3] / scale[:, None, :]
            scene.send(SetTransform(matrices[0], _path(node)))
            tracks = {"position": matrices[:, :3, 3].tolist(),
                      "quaternion": [pin.Quaternion(r).coeffs().tolist() for r in rotations]}
            if not np.allclose(scale, 1.0):
                tracks["scale"] = scale.tolist()
            _animate(scene, node, fps, times, **tracks)

        if traj.get("workpieces"):
            _add_workpieces(scene, f"{root}/workpieces", traj)
        else:
            _add_surface(scene, f"{root}/surface", traj)
        if traj.get("tool") and traj.get("frame") and arm.model.existFrame(traj["frame"]):
            _add_tool(scene, f"{root}/tool", traj, idx, fps, times)
        _add_path(scene, f"{root}/tcp_path", traj["p_tcp"][idx])
        _add_force_arrow(scene, f"{root}/contact_force", traj, idx, fps, times)
        _add_label(scene, f"{root}/label", name, traj, camera_direction)
        scene.readout.append({
            "name": name, "t": np.round(traj["t"][idx] - traj["t"][idx[0]], 6).tolist(),
            "f": np.round(traj["f_true"][idx], 3).tolist(),
            "m": np.round(traj["margin"][idx], 3).tolist(),
            "min_margin": round(float(np.min(traj["margin"])), 3),
            "below": int(np.sum(traj["margin"] < 0.0))})

    _set_camera(scene, trajs, offsets, camera_direction)
    scene.send(SetAnimation(scene.animation, play=True, repetitions=1))
    return scene


def _placements(viz: MeshcatVisualizer, window: _RecordingWindow, qs: np.ndarray,
                ) -> dict[str, np.ndarray]:
    """Each geometry's scaled placement at every configuration of ``qs``: node -> (F, 4, 4).

    What :meth:`MeshcatVisualizer.display` sends per frame (``oMg`` times the mesh scale),
    computed without a meshcat command per geometry and frame: each geometry's node is named
    as the visualizer names it, one ``display`` checks that those are the nodes it moves (in
    its order, which the result keeps), and every frame is Pinocchio's placements times the
    same scale matrices, the same arithmetic.
    """
    window.frame = {}
    viz.display(qs[0])
    sent, window.frame = list(window.frame), None
    model, data = viz.model, viz.data
    gmodel, gdata = viz.visual_model, viz.visual_data
    objs = list(gmodel.geometryObjects)
    nodes = [viz.viewer[viz.getViewerNodeName(o, pin.GeometryType.VISUAL)].path.lower()
             for o in objs]
    if sorted(nodes) != sorted(sent) or any(
            type(o.geometry).__name__ in ("Plane", "Halfspace") for o in objs):
        return _placements_by_display(viz, window, qs)  # not one node per mesh: the slow way
    ids = [gmodel.getGeometryId(o.name) for o in objs]
    scales = [np.diag(np.concatenate((np.asarray(o.meshScale, dtype=float).ravel(), [1.0])))
              for o in objs]
    out = np.empty((len(objs), len(qs), 4, 4))
    for f, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, gmodel, gdata)
        for g, (gid, S) in enumerate(zip(ids, scales, strict=True)):
            out[g, f] = gdata.oMg[gid].homogeneous @ S
    by_node = dict(zip(nodes, out, strict=True))
    return {node: by_node[node] for node in sent}


def _placements_by_display(viz: MeshcatVisualizer, window: _RecordingWindow, qs: np.ndarray,
                           ) -> dict[str, np.ndarray]:
    """:func:`_placements` through ``display`` at every frame (any visual model)."""
    frames: list[dict[str, np.ndarray]] = []
    for q in qs:
        window.frame = {}
        viz.display(q)
        frames.append(window.frame)
    window.frame = None
    return {node: np.array([f[node] for f in frames]) for node in frames[0]}


def _add_surface(scene: _Scene, node: str, traj: dict[str, np.ndarray]) -> None:
    """Thin box whose top face lies on the contact plane, centred under the TCP path."""
    n, p0 = traj["normal"], traj["plane_point"]
    rot = _frame_with_z(n)
    e1, e2 = rot[:, 0], rot[:, 1]
    p = traj["p_tcp"]
    lo = np.array([np.min(p @ e1), np.min(p @ e2)])
    hi = np.array([np.max(p @ e1), np.max(p @ e2)])
    mid = (lo + hi) / 2.0
    half = np.maximum(_SURFACE_MIN_HALF_M, (hi - lo) / 2.0 + _SURFACE_BORDER_M)
    centre = mid[0] * e1 + mid[1] * e2 + float(p0 @ n) * n - 0.5 * _SURFACE_THICKNESS_M * n
    box = mg.Box([2.0 * float(half[0]), 2.0 * float(half[1]), _SURFACE_THICKNESS_M])
    scene.send(SetObject(box, mg.MeshPhongMaterial(color=0xB9A88C), _path(node)))
    scene.send(SetTransform(_homogeneous(rot, centre), _path(node)))


def _add_workpieces(scene: _Scene, node: str, traj: dict[str, Any]) -> None:
    """The recorded workpieces at their TRUE poses: a plane as a patch, the others as solids."""
    color = 0xB9A88C
    for i, w in enumerate(traj["workpieces"]):
        path = f"{node}/{i}_{w.shape}"
        if isinstance(w, Plane):
            _add_surface(scene, path, {**traj, "normal": np.array(w.normal),
                                       "plane_point": np.array(w.point)})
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


def _add_tool(scene: _Scene, node: str, traj: dict[str, Any], idx: np.ndarray, fps: float,
              times: list[float]) -> None:
    """The tool (a ball tip or a disc) on the contact frame, moving with it."""
    shape, radius, thickness = traj["tool"]
    arm = traj["arm"]
    model, data = arm.model, arm.model.createData()
    fid = model.getFrameId(traj["frame"])
    positions, quats = [], []
    for q in traj["q"][idx]:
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


def _add_force_arrow(scene: _Scene, node: str, traj: dict[str, np.ndarray], idx: np.ndarray,
                     fps: float, times: list[float]) -> None:
    """Arrow at the TCP along +normal, length ∝ |f_c|, one pre-coloured copy per safety state."""
    f = traj["f_true"][idx]
    state = margin_states(traj["margin"][idx])
    in_contact = np.abs(f) > CONTACT_EPS_N
    length = np.where(in_contact, np.abs(f) * scene.arrow_m_per_n, 0.0)
    head = np.minimum(_HEAD_LENGTH_M, 0.5 * length)
    shaft = length - head
    # Arrow frame: +y (three.js cylinder axis) along the outward normal.
    rot = _frame_with_z(traj["normal"])[:, [1, 2, 0]]
    scene.send(SetTransform(_homogeneous(rot, traj["p_tcp"][idx[0]]), _path(node)))
    normals = traj.get("normal_true")
    if normals is None:
        _animate(scene, node, fps, times, position=traj["p_tcp"][idx].tolist())
    else:  # the normal turns with the part: the arrow follows it
        quats = [pin.Quaternion(_frame_with_z(nk)[:, [1, 2, 0]]).coeffs().tolist()
                 for nk in normals[idx]]
        _animate(scene, node, fps, times, position=traj["p_tcp"][idx].tolist(),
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
    limit_length = abs(float(traj["f_limit"])) * scene.arrow_m_per_n
    scene.send(SetTransform(_translation([0.0, limit_length, 0.0]), _path(mark)))
    scene.send(SetProperty("visible", bool(in_contact[0]), _path(mark)))
    _animate(scene, mark, fps, times, visible=in_contact.tolist())


def _add_label(scene: _Scene, node: str, name: str, traj: dict[str, np.ndarray],
               camera_direction: np.ndarray) -> None:
    """Name and minimum margin on a plate coloured by the worst state, turned to the camera."""
    margin = traj["margin"]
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


def _set_camera(scene: _Scene, trajs: dict[str, dict[str, np.ndarray]], offsets: np.ndarray,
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
        contact = np.abs(tr["f_true"]) > CONTACT_EPS_N
        points.append(np.mean(tr["p_tcp"][contact] if np.any(contact) else tr["p_tcp"], axis=0))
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


def _animate(scene: _Scene, node: str, fps: float, times: list[float], **tracks: list) -> None:
    jstypes = {"position": "vector3", "quaternion": "quaternion", "scale": "vector3",
               "visible": "boolean"}
    clip = scene.animation.clips.setdefault(_path(node), AnimationClip(fps=fps))
    for prop, values in tracks.items():
        clip.tracks[prop] = AnimationTrack(prop, jstypes[prop], list(times), list(values))


# -------------------------------------------------------------------------------------- page


def _render_page(scene: _Scene, trajs: dict[str, dict[str, Any]], title: str,
                 fps: float) -> str:
    """The page: ``web/replay.html.j2`` with meshcat's viewer, fflate and ``web/replay.js``."""
    readout = {"colors": [f"#{c:06x}" for c in STATE_COLORS], "states": list(STATE_NAMES),
               "near": NEAR_MARGIN_N, "contact_eps": CONTACT_EPS_N, "arms": scene.readout}
    return assets.template("replay.html.j2").render(
        title=title, arrow_cm_per_n=scene.arrow_m_per_n * 100.0, near=NEAR_MARGIN_N, fps=fps,
        limits=[f"{v:g}" for v in sorted({float(tr["f_limit"]) for tr in trajs.values()})],
        colors=[f"#{c:06x}" for c in STATE_COLORS], n_arms=len(trajs),
        viewer_js=assets.inline_script(_VIEWER_JS.read_text(encoding="utf-8"), str(_VIEWER_JS)),
        fflate_js=assets.inline_script(assets.asset("fflate.min.js"), "web/fflate.min.js"),
        replay_js=assets.inline_script(assets.asset("replay.js"), "web/replay.js"),
        readout_json=_js_literal(readout),
        steps_json=",\n".join(_js_literal(list(step)) for step in scene.steps))


# ----------------------------------------------------------------------------------- helpers


class _PlaneGeometry(mg.Geometry):
    """three.js ``PlaneGeometry`` (not wrapped by meshcat 0.3.2), in its local x-y plane."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width, self.height = width, height

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width,
                "height": self.height}


def _path(path: str) -> MeshcatPath:
    return MeshcatPath(tuple(p for p in path.split("/") if p))


def _translation(p: Any) -> np.ndarray:
    return _homogeneous(np.eye(3), p)


def _homogeneous(rot: np.ndarray, p: Any) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = np.asarray(p, dtype=float)
    return m


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """Rotation whose third column is the unit vector ``z``, first column close to world x."""
    z = np.asarray(z, dtype=float) / np.linalg.norm(z)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _guess_plane_point(p_tcp: np.ndarray, f_true: np.ndarray, normal: np.ndarray) -> np.ndarray:
    contact = np.flatnonzero(np.abs(f_true) > CONTACT_EPS_N)
    if contact.size:
        return p_tcp[contact[0]].copy()
    deepest = p_tcp[int(np.argmin(p_tcp @ normal))]
    return deepest - 0.05 * normal


def _float_array(value: Any, key: str, source: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: '{key}' is not numeric ({_one_line(exc)})") from exc
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{source}: '{key}' holds NaN or infinite values")
    return arr


#: Largest magnitude a replayed value may have: anything beyond is not a simulated arm's state.
PLAUSIBLE_ABS: dict[str, tuple[float, str]] = {
    "t": (1e6, "s"), "q": (100.0, "rad"), "p_tcp": (100.0, "m"), "plane_point": (100.0, "m"),
    "f_true": (1e6, "N"), "margin": (1e6, "N"), "f_limit": (1e6, "N"),
}


def _check_plausible(arr: np.ndarray, key: str, source: str) -> None:
    bound = PLAUSIBLE_ABS.get(key)
    if bound is None or arr.size == 0:
        return
    worst = int(np.argmax(np.abs(arr)))
    value = float(arr.flat[worst])
    if abs(value) > bound[0]:
        where = np.unravel_index(worst, arr.shape) if arr.ndim else ()
        raise InputError(f"{source}: '{key}' holds {value:.3g} {bound[1]} at index "
                         f"{tuple(int(i) for i in where)}; a replay takes |{key}| <= "
                         f"{bound[0]:g} {bound[1]} (not a simulated arm's state)")


def _check_shape(arr: np.ndarray, key: str, shape: tuple[int | str, ...], source: str,
                 n: int) -> None:
    """Raise unless ``arr.shape`` is ``shape`` with ``"N"`` standing for ``n = len(t)``."""
    expected = tuple(n if s == "N" else s for s in shape)
    if arr.shape != expected:
        want = "(" + ", ".join(str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        with_n = f" with N = len(t) = {n}" if "N" in shape else ""
        raise InputError(f"{source}: '{key}' has shape {arr.shape}, expected {want}{with_n}")


def _names(keys: list[str]) -> str:
    return ", ".join(f"'{k}'" for k in keys)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "unnamed"


def _unique_node_name(name: str, used: set[str]) -> str:
    base = _safe_name(name)
    node, k = base, 2
    while node in used:
        node, k = f"{base}_{k}", k + 1
    used.add(node)
    return node


def _js_literal(value: Any) -> str:
    """JSON safe to inline in a <script> element."""
    return json.dumps(value).replace("<", "\\u003c").replace(">", "\\u003e")
