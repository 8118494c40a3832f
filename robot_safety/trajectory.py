"""A run's data, typed: an episode's :class:`Trajectory` and the file ``trajectory.npz``.

The closed loop (:class:`~robot_safety.loop.ClosedLoop`) records each control step as one row
and builds a :class:`Trajectory` at the end of the episode: a named, typed array per signal of
:data:`COLUMNS` (the same for every plant), plus the plant's own per-step signals (``q``,
``p_tcp``, ... for an arm) in :attr:`Trajectory.signals`. The metrics, the summaries, the Python
API and the bench read the fields by name; the run's reported episode, its constants and what
it was (filter, scenario, plant, limit) make the :class:`TrajectoryFile` that is written as
``trajectory.npz``, whose arrays (:meth:`TrajectoryFile.arrays`) are the file contract that
``replay``, ``export`` and a user's own scripts read (README.md, docs/outputs.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The per-step signals of every episode, in the order the loop records them (and the file
#: holds them).
COLUMNS: tuple[str, ...] = (
    "t", "f_true", "f_meas", "f_des", "u_nom", "u_safe", "margin", "feasible", "h", "x_true",
    "xdot_true", "x_meas", "xdot_meas", "theta_hat", "gp_mu", "gp_sigma", "f_bound", "fallback",
    "filter_time_us", "step_time_us")

#: The columns whose values depend on the machine's speed, not on the simulation.
TIMING_COLUMNS: tuple[str, ...] = ("filter_time_us", "step_time_us")

#: Keys of ``trajectory.npz`` that say what the run was (0-d arrays).
FILE_KEYS: tuple[str, ...] = ("f_limit", "filter", "scenario", "plant")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode's per-step signals (SI units; forces negative when pressing).

    Each field is an array of one entry per control step run (``len(trajectory)``), the state
    and measurement at the start of the step and the commands applied over it.

    Attributes:
        t: time [s].
        f_true: the TRUE contact force along the normal [N].
        f_meas: the force the filter saw (the sensor's reading) [N].
        f_des: the scenario's desired force [N] (a filter that shapes the reference, e.g.
            ``clip``, does not change it).
        u_nom, u_safe: the nominal and the filtered command along the normal [N].
        margin: ``f_true - f_limit`` [N] (negative: violated).
        feasible: whether the step's safety problem had a solution (bool).
        h: the barrier's value.
        x_true, xdot_true: the TRUE position [m] and velocity [m/s] along the normal.
        x_meas, xdot_meas: their measurements.
        theta_hat: the adapted ``[k, b]`` per step, shape ``(N, 2)``.
        gp_mu, gp_sigma: the GP's posterior mean and standard deviation at the step (NaN
            without a GP).
        f_bound: the certified lower bound on the force [N] (NaN if the filter certifies none).
        fallback: the safeguard's mode (0 filter, 1 retract, 2 hold; int8).
        filter_time_us, step_time_us: the filter's and the whole step's wall time [us].
        signals: the plant's own per-step signals by name (an arm: ``q``, ``p_tcp``, ...).
    """

    t: np.ndarray
    f_true: np.ndarray
    f_meas: np.ndarray
    f_des: np.ndarray
    u_nom: np.ndarray
    u_safe: np.ndarray
    margin: np.ndarray
    feasible: np.ndarray
    h: np.ndarray
    x_true: np.ndarray
    xdot_true: np.ndarray
    x_meas: np.ndarray
    xdot_meas: np.ndarray
    theta_hat: np.ndarray
    gp_mu: np.ndarray
    gp_sigma: np.ndarray
    f_bound: np.ndarray
    fallback: np.ndarray
    filter_time_us: np.ndarray
    step_time_us: np.ndarray
    signals: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[Any]],
                  signals: Mapping[str, Sequence[Any]] | None = None) -> Trajectory:
        """From one row per step, its values in the order of :data:`COLUMNS`.

        Args:
            rows: the recorded steps (none: every column is empty).
            signals: the plant's own signals, one value per step each.

        Raises:
            ValueError: a row of the wrong length, or a signal of another length than the rows.
        """
        # strict: every row as long as the first, and that one value per column
        columns = list(zip(*rows, strict=True)) if rows else [()] * len(COLUMNS)
        arrays = {name: np.asarray(v) for name, v in zip(COLUMNS, columns, strict=True)}
        arrays["feasible"] = arrays["feasible"].astype(bool)
        arrays["fallback"] = arrays["fallback"].astype(np.int8)
        own = {name: np.asarray(v) for name, v in (signals or {}).items()}
        for name, values in own.items():
            if len(values) != len(rows):
                raise ValueError(f"plant signal '{name}' has {len(values)} values for "
                                 f"{len(rows)} steps")
            if name in arrays or name in FILE_KEYS:
                raise ValueError(f"plant signal '{name}' has the name of a column")
        return cls(**arrays, signals=own)

    def __len__(self) -> int:
        """Control steps recorded."""
        return len(self.t)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column (in the order of :data:`COLUMNS`), then the plant's signals."""
        return {**{name: getattr(self, name) for name in COLUMNS}, **self.signals}


@dataclass(frozen=True, eq=False)
class TrajectoryFile:
    """What ``<filter>/trajectory.npz`` holds: a run's reported episode and what the run was.

    Attributes:
        trajectory: the reported episode.
        constants: the run's per-run arrays (the plant's, e.g. the plane ``normal``, the
            robot's identity and the parts; the filter's, e.g. a GP posterior slice).
        f_limit: the force limit [N].
        filter, scenario, plant: the filter's, the scenario's and the plant's names.
        omitted: the columns the file leaves out because the filter has no such signal
            (``theta_hat`` without adaptation, ``gp_mu``/``gp_sigma`` without a GP,
            ``f_bound`` without a certified bound).
    """

    trajectory: Trajectory
    constants: Mapping[str, np.ndarray]
    f_limit: float
    filter: str
    scenario: str
    plant: str
    omitted: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = [name for name in self.omitted if name not in COLUMNS]
        if unknown:
            raise ValueError(f"omitted {unknown}: not columns of a trajectory")

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's named arrays, in this order.

        The columns kept, the plant's signals, the constants, then ``f_limit``, ``filter``,
        ``scenario`` and ``plant`` (0-d).
        """
        out = {name: arr for name, arr in self.trajectory.arrays().items()
               if name not in self.omitted}
        out.update(self.constants)
        out.update(f_limit=np.array(self.f_limit), filter=np.array(self.filter),
                   scenario=np.array(self.scenario), plant=np.array(self.plant))
        return out

