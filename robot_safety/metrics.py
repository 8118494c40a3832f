"""Summary metrics of a run, measured on the TRUE contact force (DESIGN §5)."""

from __future__ import annotations

import numpy as np

from robot_safety.sim import RunResult


def _timing(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {"median": 0.0, "p99": 0.0}
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}


def trajectory_metrics(traj: dict[str, np.ndarray], f_limit: float) -> dict[str, float | int]:
    """Safety and tracking metrics of one trajectory."""
    margin = traj["margin"]
    f_des = traj["f_des"]
    constrained = f_des < f_limit
    target = np.maximum(f_des, f_limit)
    return {
        "steps": int(len(margin)),
        "violations": int(np.sum(traj["f_true"] < f_limit)),
        "min_margin_N": float(np.min(margin)),
        "max_violation_N": float(max(0.0, -np.min(margin))),
        "constrained_mean_margin_N": float(np.mean(margin[constrained])) if np.any(constrained)
        else float("nan"),
        "force_rmse_N": float(np.sqrt(np.mean((traj["f_true"] - target) ** 2))),
        "infeasible_steps": int(np.sum(~traj["feasible"])),
    }


def summarize(run: RunResult, f_limit: float) -> dict[str, object]:
    """The ``summary.json`` entry of one filter."""
    final = run.final.trajectory
    out: dict[str, object] = dict(trajectory_metrics(final, f_limit))
    out["filter_time_us"] = _timing(final["filter_time_us"])
    out["step_time_us"] = _timing(final["step_time_us"])
    out["episodes"] = len(run.episodes)
    out["completed"] = run.final.stop_reason == "horizon"  # the reported episode ran it all
    out["diverged"] = run.diverged is not None
    if run.diverged is not None:
        out["diverged_reason"] = run.diverged.stop_reason
    out["contact_made"] = bool(np.any(final["x_true"] > 0.0))
    out["episode_log"] = [
        {"episode": ep.index + 1, "steps": ep.steps, "stop_reason": ep.stop_reason,
         "violations": int(np.sum(ep.trajectory["f_true"] < f_limit)),
         "infeasible_steps": int(np.sum(~ep.trajectory["feasible"])),
         **ep.counters, **ep.learning}
        for ep in run.episodes
    ]
    out["infeasible_steps_all_episodes"] = int(sum(np.sum(~ep.trajectory["feasible"])
                                                   for ep in run.episodes))
    out["violations_all_episodes"] = int(sum(np.sum(ep.trajectory["f_true"] < f_limit)
                                             for ep in run.episodes))
    out["max_violation_all_episodes_N"] = float(max(
        (max(0.0, -float(np.min(ep.trajectory["margin"]))) for ep in run.episodes
         if len(ep.trajectory["margin"])), default=0.0))
    out["barrier"] = run.barrier
    out.update(run.final.counters)
    if "theta_hat" in final and final["theta_hat"].ndim == 2:
        out["theta_hat_final"] = final["theta_hat"][-1].tolist()
    for key, val in run.filter_stats.items():
        out[key] = val
    if "gp_points" in run.filter_stats:
        out["gp_sigma_mean"] = float(np.mean(final["gp_sigma"]))
        constrained = final["f_des"] < f_limit
        out["gp_sigma_mean_constrained"] = (float(np.mean(final["gp_sigma"][constrained]))
                                            if np.any(constrained) else float("nan"))
    return out
