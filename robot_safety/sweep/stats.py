"""A sweep's statistics: the ``sweep.json`` summary of its ``runs.csv`` rows.

Per filter, the violating runs among the valid ones with the exact Clopper-Pearson interval
(:func:`clopper_pearson`), the diverged and invalid runs counted apart (:func:`run_validity`),
and quantiles of the violation, the margin and the bound's miss rate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from robot_safety.sweep.rows import truthy, violated
from robot_safety.sweep.study import Study


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a binomial proportion ``k / n``."""
    from scipy.stats import beta

    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2.0, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a / 2.0, k + 1, n - k))
    return lo, hi


#: Statuses of a run that tested nothing: the tool never pressed, the sampled scenario was
#: refused, or no verdict could be made.
INVALID_STATUSES: tuple[str, ...] = ("no-contact", "invalid", "unknown")


def run_validity(row: Mapping[str, Any]) -> str:
    """What a ``runs.csv`` row is worth: ``"valid"``, ``"diverged"`` or ``"invalid"``.

    Diverged: the state, a command or a sensor failed. Invalid: the run tested nothing
    (:data:`INVALID_STATUSES`).
    """
    if truthy(row.get("diverged")):
        return "diverged"
    if row.get("status") in INVALID_STATUSES:
        return "invalid"
    return "valid"


#: How ``sweep.json`` counts, written into it.
DEFINITION = ("a run violates when the true force passed f_limit in any episode (learning "
              "included); p_violation and its Clopper-Pearson interval p_violation_ci95 are over "
              "the valid runs only: diverged runs (the state, a command or a sensor failed) and "
              "invalid runs (the tool never pressed, or the sampled scenario was refused) are "
              "counted apart (diverged_runs, invalid_runs) and are neither violating nor safe")


def statistics(rows: Sequence[dict[str, Any]], study: Study) -> dict[str, Any]:
    """The ``sweep.json`` of ``rows`` (from ``runs.csv``).

    Per filter: the counts and quantiles of its runs, and for every key varied by ``choice``
    the same per value (``by_choice[key][value]``), e.g. a baseline's margin.
    """
    choices = {k: d.args for k, d in study.dists.items() if d.kind == "choice"}
    per: dict[str, Any] = {}
    for name in study.filters:
        mine = sorted((r for r in rows if r["filter"] == name and int(r["run"]) < study.runs),
                      key=lambda r: int(r["run"]))
        per[name] = _block(mine)
        if choices:
            per[name]["by_choice"] = {
                key: {f"{v:g}": _block([r for r in mine if math.isclose(float(r[key]), v,
                                                                        rel_tol=1e-12)])
                      for v in dict.fromkeys(values)}
                for key, values in choices.items()}
    return {"study": asdict(study), "filters": per, "definition": DEFINITION}


def _block(mine: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts, ``p_violation`` with its interval and quantiles of some runs of one filter.

    The interval is over the valid runs only: a diverged or invalid run says nothing about
    safety, and is counted apart (never as a non-violating run).
    """
    validity = [run_validity(r) for r in mine]
    valid = [r for r, v in zip(mine, validity, strict=True) if v == "valid"]
    n, m = len(mine), len(valid)
    k = sum(violated(r) for r in valid)
    lo, hi = clopper_pearson(k, m)
    maxv = np.array([float(r["max_violation_all_episodes_N"]) for r in valid])
    cmm = np.array([float(r["constrained_mean_margin_N"]) for r in valid])
    cmm = cmm[np.isfinite(cmm)]
    misses = np.array([float(r["bound_miss_rate"]) for r in valid
                       if r.get("bound_miss_rate", "") != ""])

    def q(values: np.ndarray) -> dict[str, float | None]:
        if not values.size:
            return {"50": None, "95": None, "100": None}
        return {p: float(np.percentile(values, float(p))) for p in ("50", "95", "100")}

    return {
        "runs": n, "valid_runs": m, "violating_runs": k,
        "p_violation": k / m if m else None, "p_violation_ci95": [lo, hi],
        "incomplete_runs": sum(not truthy(r["completed"]) for r in valid),
        "diverged_runs": validity.count("diverged"),
        "invalid_runs": validity.count("invalid"),
        # never touched the surface: not a violation, and not the task either
        "no_contact_runs": sum(r.get("status") == "no-contact" for r in mine),
        "max_violation_all_episodes_N": q(maxv),
        "constrained_mean_margin_N": q(cmm),
        # the safety layer's fallback: the runs it acted in (rows that record it)
        "fallback_runs": sum(int(r["fallback_steps"]) > 0 for r in valid
                             if r.get("fallback_steps", "") != ""),
        "bound_miss_rate": q(misses),
    }
