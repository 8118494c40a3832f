"""Reading and checking the trajectories a replay shows.

:func:`load_replay_trajectory` reads a ``trajectory.npz`` after checking its zip directory and
array headers (no pickled data, no archive expanding past :data:`MAX_TRAJECTORY_BYTES`);
:func:`validate_replay_trajectory` checks the arrays' keys, shapes and magnitudes
(:data:`PLAUSIBLE_ABS`), completes the derivable ones and rebuilds the recorded arm.
"""

from __future__ import annotations

import logging
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robot_safety.errors import ConfigError, InputError
from robot_safety.replay.scale import CONTACT_EPS_N
from robot_safety.robot import Arm, load_arm
from robot_safety.workpiece import Workpiece, workpieces_from_arrays

logger = logging.getLogger(__name__)

ARM_KEYS: tuple[str, ...] = ("q", "p_tcp", "normal")
_REQUIRED_KEYS: tuple[str, ...] = ("t", "f_true")

#: Largest uncompressed size of a trajectory archive ``replay`` reads (a 1 h arm run is ~1.4 GB).
MAX_TRAJECTORY_BYTES: int = 2 * 2**30


@dataclass(frozen=True, eq=False)
class ReplayTrajectory:
    """A trajectory checked for a replay (:func:`validate_replay_trajectory`), SI units.

    Attributes:
        t: time (N,) [s], non-decreasing.
        q: joint positions (N, nq) [rad].
        p_tcp: the TCP (N, 3) [m].
        f_true: the TRUE normal force (N,) [N], negative when pressing.
        margin: ``f_true - f_limit`` (N,) [N].
        normal: the plane's outward unit normal (3,).
        plane_point: a point of the contact plane (3,) [m].
        f_limit: the force limit [N].
        arm: the recorded arm, rebuilt (:class:`~robot_safety.robot.Arm`).
        workpieces: the recorded parts, or ``None`` (a plane through ``plane_point``).
        normal_true: the TRUE unit normal per step (N, 3), or ``None``.
        tool: ``(shape, radius, thickness)`` [m], or ``None``.
        frame: the contact frame's name (``""`` when not recorded).
        filter, scenario: what the run was (``""`` when not recorded).
        package_dirs: where the arm's meshes were found.
    """

    t: np.ndarray
    q: np.ndarray
    p_tcp: np.ndarray
    f_true: np.ndarray
    margin: np.ndarray
    normal: np.ndarray
    plane_point: np.ndarray
    f_limit: float
    arm: Arm
    workpieces: tuple[Workpiece, ...] | None = None
    normal_true: np.ndarray | None = None
    tool: tuple[str, float, float] | None = None
    frame: str = ""
    filter: str = ""
    scenario: str = ""
    package_dirs: tuple[str, ...] = ()

    def __len__(self) -> int:
        """Recorded steps."""
        return len(self.t)



def load_replay_trajectory(path: str | Path) -> ReplayTrajectory:
    """Load a ``trajectory.npz`` of an arm plant and check it can be replayed.

    Args:
        path: an ``.npz`` archive with at least ``t`` (N,), ``q`` (N, nq), ``p_tcp`` (N, 3),
            ``f_true`` (N,), ``normal`` (3,) and ``margin`` (N,) or ``f_limit`` (scalar);
            ``plane_point`` (3,) is optional (see :func:`validate_replay_trajectory`).

    Returns:
        The checked trajectory (:func:`validate_replay_trajectory`).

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


def validate_replay_trajectory(data: Mapping[str, Any] | ReplayTrajectory, *,
                               source: str = "trajectory") -> ReplayTrajectory:
    """Check the arrays a replay needs and complete the derivable ones.

    Args:
        data: named arrays as in ``<filter>/trajectory.npz`` (extra keys are ignored), or an
            already checked :class:`ReplayTrajectory` (returned as it is).
        source: name of the trajectory in error messages.

    Returns:
        The :class:`ReplayTrajectory`. A missing ``margin`` is ``f_true - f_limit``, a missing
        ``f_limit`` is the median of ``f_true - margin``, a missing ``plane_point`` is the TCP
        at the first contact sample (or, without contact, 5 cm beyond the path's deepest point
        along ``-normal``). The arm is rebuilt from the strings ``robot``, ``urdf``,
        ``joint_names`` and ``package_dirs`` (absent: the Panda of version 0.1's files).

    Raises:
        InputError: a key is missing, an array has the wrong shape, or a value is not finite.
    """
    if isinstance(data, ReplayTrajectory):
        return data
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
    if "normal_true" in data:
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
    return ReplayTrajectory(
        t=t, q=arrays["q"], p_tcp=arrays["p_tcp"], f_true=f_true, margin=margin, normal=normal,
        plane_point=plane_point, f_limit=f_limit, arm=arm,
        workpieces=None if workpieces is None else tuple(workpieces), normal_true=normals,
        tool=tool, frame=_text(data, "frame"), filter=_text(data, "filter"),
        scenario=_text(data, "scenario"), package_dirs=tuple(_package_dirs(data)))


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
