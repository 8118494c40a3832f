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

The package's modules: :mod:`~robot_safety.replay.trajectory` reads and checks the
trajectories, :mod:`~robot_safety.replay.scale` holds the safety states, frame indices, arrow
scale and transforms, :mod:`~robot_safety.replay.recorder` records meshcat's commands and
animation, :mod:`~robot_safety.replay.scene` builds the scene and
:mod:`~robot_safety.replay.page` writes the page.
"""

from __future__ import annotations

from robot_safety.replay.page import write_replay
from robot_safety.replay.recorder import _placements as _placements
from robot_safety.replay.recorder import _placements_by_display as _placements_by_display
from robot_safety.replay.recorder import _RecordingWindow as _RecordingWindow
from robot_safety.replay.recorder import _Scene as _Scene
from robot_safety.replay.scale import (
    ARROW_MAX_M,
    CONTACT_EPS_N,
    NEAR_MARGIN_N,
    STATE_COLORS,
    STATE_NAMES,
    arrow_scale,
    margin_states,
    replay_frame_indices,
)
from robot_safety.replay.scene import COMPARE_SPACING_M
from robot_safety.replay.scene import _add_workpieces as _add_workpieces
from robot_safety.replay.trajectory import (
    ARM_KEYS,
    MAX_TRAJECTORY_BYTES,
    PLAUSIBLE_ABS,
    ReplayTrajectory,
    load_replay_trajectory,
    validate_replay_trajectory,
)

__all__ = [
    "ARM_KEYS",
    "ARROW_MAX_M",
    "COMPARE_SPACING_M",
    "CONTACT_EPS_N",
    "MAX_TRAJECTORY_BYTES",
    "NEAR_MARGIN_N",
    "PLAUSIBLE_ABS",
    "STATE_COLORS",
    "STATE_NAMES",
    "ReplayTrajectory",
    "arrow_scale",
    "load_replay_trajectory",
    "margin_states",
    "replay_frame_indices",
    "validate_replay_trajectory",
    "write_replay",
]
