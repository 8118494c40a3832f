"""robot_safety: force-control safety filters (CBF family and GPRaCBF) for robots in contact.

Implements Kim, Iturrate, Langaa & Sloth, "Safe robust adaptive control under both parametric
and nonparametric uncertainty", Advanced Robotics 38(5), 2024, on the paper's 1-D contact plant
and on serial arms simulated in Pinocchio (the Franka Panda, the UR5, the xArm7, or a URDF),
with a certified barrier on the TRUE contact force.

The public API (see :mod:`robot_safety.api`): :func:`load_config` / :func:`build_config`,
:func:`make_filter` and the filters' :meth:`~SafetyFilter.filter` step, :func:`simulate` with
its typed :class:`ScenarioResult`, :class:`FilterSummary` and :class:`Trajectory`, the registries
(:data:`FILTERS`, :data:`PLANTS`, :data:`ROBOTS`, :data:`SOLVERS`, :data:`CONTACT_LAWS`: each a
:class:`Registry` of :class:`Entry` records) and :func:`setting`, the field of a config section
of your own.
Names are imported on first use, so ``import robot_safety`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    "load_config": "robot_safety.config", "build_config": "robot_safety.config",
    "ScenarioConfig": "robot_safety.config", "setting": "robot_safety.config",
    "Registry": "robot_safety.registry", "Entry": "robot_safety.registry",
    "AxisState": "robot_safety.plants.base",
    "make_filter": "robot_safety.filters", "SafetyFilter": "robot_safety.filters",
    "FilterOutput": "robot_safety.filters", "FILTERS": "robot_safety.filters",
    "register_filter": "robot_safety.filters",
    "ContactForceBarrier": "robot_safety.barrier",
    "simulate": "robot_safety.api", "ScenarioResult": "robot_safety.api",
    "FilterSummary": "robot_safety.metrics",
    "Trajectory": "robot_safety.trajectory", "TrajectoryFile": "robot_safety.trajectory",
    "PLANTS": "robot_safety.plants", "register_plant": "robot_safety.plants",
    "make_plant": "robot_safety.plants",
    "ROBOTS": "robot_safety.robot", "RobotSpec": "robot_safety.robot",
    "register_robot": "robot_safety.robot", "load_arm": "robot_safety.robot",
    "find_start_posture": "robot_safety.ik", "solve_tool_axis_ik": "robot_safety.ik",
    "export_run_mcap": "robot_safety.export",
    "SOLVERS": "robot_safety.solvers", "register_solver": "robot_safety.solvers",
    "CONTACT_LAWS": "robot_safety.contact", "register_contact_law": "robot_safety.contact",
    "write_replay": "robot_safety.replay",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'robot_safety' has no attribute '{name}'")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
