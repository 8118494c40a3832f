"""Writing run outputs atomically: ``summary.json`` and ``<filter>/trajectory.npz`` (README.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from robot_safety.config import ScenarioConfig
from robot_safety.fileio import write_atomic, write_text_atomic
from robot_safety.sim import RunResult
from robot_safety.trajectory import TrajectoryFile


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (NaN/inf become null: the file is always valid JSON)."""
    text = json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n"

    write_text_atomic(path, text)


def trajectory_file(run: RunResult, cfg: ScenarioConfig) -> TrajectoryFile:
    """The ``trajectory.npz`` of a run: its reported episode, its constants, what it was.

    The columns a filter has no signal for are left out of the file: ``theta_hat`` without
    adaptation, ``gp_mu``/``gp_sigma`` without a GP, ``f_bound`` if it certifies no bound.
    """
    traj = run.final.trajectory
    omitted = [*(() if run.adaptive else ("theta_hat",)),
               *(() if run.uses_gp else ("gp_mu", "gp_sigma"))]
    if not np.any(np.isfinite(traj.f_bound)):
        omitted.append("f_bound")  # the filter certifies no bound
    return TrajectoryFile(traj, dict(run.constants), float(cfg.f_limit), run.filter_name,
                          cfg.scenario, cfg.plant, tuple(omitted))


def write_trajectory(path: Path, record: TrajectoryFile) -> None:
    """Write ``trajectory.npz`` atomically."""
    arrays = record.arrays()

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]

    write_atomic(path, write)
