"""Monte Carlo safety statistics: many randomized runs of a scenario, in parallel on Ray.

A study is a scenario, the filters to compare, ``--vary KEY=DIST`` items, a seed ``S`` and a
number of runs. Run ``i`` draws every varied value from its own stream ``(S, i, key)`` and its
noise seed from ``(S, i)``, so a run can be recomputed alone, adding a varied key does not move
the others, and two studies with the same seed sample the same values; every filter of a run
sees the same sampled scenario. One run of one filter is one Ray task (:func:`run_one`).

Outputs in the study's folder:

- ``study.json``: what identifies the study (resuming checks it);
- ``runs.csv``: one row per run and filter, appended as each task finishes (a resumed sweep runs
  only the missing rows; a partial last line, from a kill, is dropped first);
- ``sweep.json``: per filter the violating-run count, ``p_violation`` with its exact
  Clopper-Pearson 95 % interval over the valid runs, diverged and invalid runs counted apart,
  incomplete runs and quantiles, recomputed from ``runs.csv``;
- ``sweep_report.html`` (and ``plots/``): the page a user reads
  (:mod:`robot_safety.sweep.report`).

The package's modules: :mod:`~robot_safety.sweep.distributions` parses and samples the DISTs,
:mod:`~robot_safety.sweep.study` defines the study, its columns and each run's scenario,
:mod:`~robot_safety.sweep.stats` computes ``sweep.json``, :mod:`~robot_safety.sweep.store`
reads and writes the folder's files, :mod:`~robot_safety.sweep.engine` runs the study on Ray,
:mod:`~robot_safety.sweep.rows` reads a row's flags and :mod:`~robot_safety.sweep.report`
writes the page.
"""

from __future__ import annotations

from robot_safety.sweep.distributions import Dist, parse_dist, parse_vary
from robot_safety.sweep.engine import (
    ADDRESS_TIMEOUT_S,
    ProgressFn,
    check_address,
    node_name,
    run_one,
    run_sweep,
    sweep_progress,
)
from robot_safety.sweep.stats import (
    DEFINITION,
    INVALID_STATUSES,
    clopper_pearson,
    run_validity,
    statistics,
)
from robot_safety.sweep.store import prepare_out, read_rows
from robot_safety.sweep.study import (
    FULL_CHECK_RUNS,
    LATER_COLUMNS,
    LEAD_COLUMNS,
    RESULT_COLUMNS,
    Study,
    run_config,
    sample_run,
    study_columns,
    validate_study,
)

__all__ = [
    "ADDRESS_TIMEOUT_S",
    "DEFINITION",
    "FULL_CHECK_RUNS",
    "INVALID_STATUSES",
    "LATER_COLUMNS",
    "LEAD_COLUMNS",
    "RESULT_COLUMNS",
    "Dist",
    "ProgressFn",
    "Study",
    "check_address",
    "clopper_pearson",
    "node_name",
    "parse_dist",
    "parse_vary",
    "prepare_out",
    "read_rows",
    "run_config",
    "run_one",
    "run_sweep",
    "run_validity",
    "sample_run",
    "statistics",
    "study_columns",
    "sweep_progress",
    "validate_study",
]
