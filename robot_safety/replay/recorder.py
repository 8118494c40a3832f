"""Recording meshcat's commands into a replay page's steps instead of sending them.

:class:`_RecordingWindow` stands in for a meshcat server's window; :class:`_Scene` keeps the
commands as msgpack-encoded (large ones gzip-compressed) steps, a mesh sent twice becoming a
clone, and the animation the tracks build (:func:`_animate`). :func:`_placements` computes the
arm's geometry placements per frame as Pinocchio's meshcat visualizer sends them.
"""

from __future__ import annotations

import base64
import gzip
import hashlib
import json
import re
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.commands import SetTransform
from meshcat.path import Path as MeshcatPath
from pinocchio.visualize import MeshcatVisualizer

_COMPRESS_BYTES = 4096  # commands larger than this are gzip-compressed in the page
#: zlib level of those: 3 packs the Panda's meshes to 4.28 MB in 0.21 s, where 6 takes 0.67 s
#: for 3.99 MB (and 1 takes 0.10 s for 4.51 MB)
_GZIP_LEVEL = 3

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


def _animate(scene: _Scene, node: str, fps: float, times: list[float], **tracks: list) -> None:
    jstypes = {"position": "vector3", "quaternion": "quaternion", "scale": "vector3",
               "visible": "boolean"}
    clip = scene.animation.clips.setdefault(_path(node), AnimationClip(fps=fps))
    for prop, values in tracks.items():
        clip.tracks[prop] = AnimationTrack(prop, jstypes[prop], list(times), list(values))


def _path(path: str) -> MeshcatPath:
    return MeshcatPath(tuple(p for p in path.split("/") if p))
