"""Writing the replay page: the recorded scene in the ``web/replay.html.j2`` template.

:func:`write_replay` checks the trajectories, builds their scene and writes the self-contained
HTML page (meshcat's viewer, fflate and ``web/replay.js`` inlined) atomically.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import meshcat.geometry as mg
import numpy as np

from robot_safety import assets
from robot_safety.errors import InputError
from robot_safety.fileio import write_text_atomic
from robot_safety.replay.recorder import _Scene
from robot_safety.replay.scale import (
    CONTACT_EPS_N,
    NEAR_MARGIN_N,
    READOUT_WORDS,
    STATE_COLORS,
)
from robot_safety.replay.scene import _build_scene
from robot_safety.replay.trajectory import ReplayTrajectory, validate_replay_trajectory

logger = logging.getLogger(__name__)

_VIEWER_JS = Path(mg.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"


def write_replay(trajectories: Mapping[str, Mapping[str, np.ndarray] | ReplayTrajectory],
                 out_path: str | Path, *,
                 fps: float = 50.0, title: str = "") -> Path:
    """Write one self-contained HTML page replaying one or several Panda trajectories.

    Args:
        trajectories: name (e.g. the filter) → arrays as in ``trajectory.npz`` or a checked
            :class:`ReplayTrajectory` (see :func:`validate_replay_trajectory`); several names
            are shown side by side.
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


def _render_page(scene: _Scene, trajs: dict[str, ReplayTrajectory], title: str,
                 fps: float) -> str:
    """The page: ``web/replay.html.j2`` with meshcat's viewer, fflate and ``web/replay.js``."""
    readout = {"colors": [f"#{c:06x}" for c in STATE_COLORS], "states": list(READOUT_WORDS),
               "near": NEAR_MARGIN_N, "contact_eps": CONTACT_EPS_N, "arms": scene.readout}
    return assets.template("replay.html.j2").render(
        title=title, arrow_cm_per_n=scene.arrow_m_per_n * 100.0, near=NEAR_MARGIN_N, fps=fps,
        limits=[f"{v:g}" for v in sorted({tr.f_limit for tr in trajs.values()})],
        colors=[f"#{c:06x}" for c in STATE_COLORS], n_arms=len(trajs),
        viewer_js=assets.inline_script(_VIEWER_JS.read_text(encoding="utf-8"), str(_VIEWER_JS)),
        fflate_js=assets.inline_script(assets.asset("fflate.min.js"), "web/fflate.min.js"),
        replay_js=assets.inline_script(assets.asset("replay.js"), "web/replay.js"),
        readout_json=_js_literal(readout),
        steps_json=",\n".join(_js_literal(list(step)) for step in scene.steps))


def _js_literal(value: Any) -> str:
    """JSON safe to inline in a <script> element."""
    return json.dumps(value).replace("<", "\\u003c").replace(">", "\\u003e")
