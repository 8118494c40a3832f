"""Timing benchmark: per-step filter time for every filter and solver backend, side by side.

All cases run in one process on the same inputs, so the ratios are meaningful; medians and
99th percentiles are reported (never asserted). The naive baseline rebuilds a cvxpy problem
every step.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from robot_safety.config import ScenarioConfig, load_config
from robot_safety.filters import BarrierFilter, ForceBoundFilter, filter_names, make_filter
from robot_safety.plants.base import AxisState
from robot_safety.solvers import ScalarSafetyProblem, make_solver
from robot_safety.solvers.socp_cvxpy import solve_cvxpy_rebuilt


@dataclass(frozen=True)
class BenchRow:
    """One benchmark case."""

    case: str
    median_us: float
    p99_us: float
    note: str = ""


def _time(fn: Callable[[int], Any], n: int, warmup: int = 50) -> tuple[float, float]:
    for i in range(warmup):
        fn(i)
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        out[i] = time.perf_counter() - t0
    return float(np.median(out) * 1e6), float(np.percentile(out, 99) * 1e6)


def _states(n: int, rng: np.random.Generator) -> list[AxisState]:
    x = rng.uniform(0.002, 0.012, n)
    xd = rng.normal(0.0, 0.02, n)
    return [AxisState(float(a), float(b), float(-1000.0 * a)) for a, b in zip(x, xd, strict=True)]


def _load_gp(filt: object, points: int, rng: np.random.Generator) -> None:
    if isinstance(filt, ForceBoundFilter):
        S, F, S_a, U_a, W_a = _force_bound_data(points, rng)
        filt.load_data(S, F, S_a, U_a, W_a)
        return
    res = getattr(filt, "residual", None)
    if res is None or points <= 0:
        return
    S = np.column_stack([rng.uniform(0.0, 0.014, points), rng.normal(0.0, 0.02, points)])
    U = rng.uniform(0.0, 14.0, points)
    dphi = rng.normal(0.0, [2e-5, 5e-4], (points, 2))  # 20-step windows of a slow press
    df = rng.normal(0.0, 0.1, points)
    res.set_windows(S, U, dphi, df, np.full(points, 0.02), filt.theta_hat)  # type: ignore[attr-defined]


def _force_bound_data(points: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Force samples of a Hunt-Crossley press and acceleration windows, ``points`` of each."""
    S = np.column_stack([rng.uniform(0.0, 0.014, points), rng.normal(0.0, 0.02, points)])
    F = -1080.0 * S[:, 0] ** 1.2 - 20.0 * S[:, 1] * S[:, 0] ** 1.2 + rng.normal(0, 0.02, points)
    U = rng.uniform(0.0, 14.0, points)
    W = rng.normal(0.0, 0.05, points)
    return S, F, S.copy(), U, W


def run_bench(points: int = 300, steps: int = 2000, arm: bool = False,
              cfg: ScenarioConfig | None = None) -> list[BenchRow]:
    """Run the benchmark and return its rows (on one BLAS thread, as a filter's run is)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _run_bench(points, steps, arm, cfg)


def _run_bench(points: int, steps: int, arm: bool, cfg: ScenarioConfig | None,
               ) -> list[BenchRow]:
    cfg = cfg or load_config("paper_case2")
    rng = np.random.default_rng(0)
    states = _states(steps, rng)
    u_noms = rng.uniform(0.0, 15.0, steps)
    rows: list[BenchRow] = []
    problems: list[ScalarSafetyProblem] = []
    for name in filter_names():
        filt = make_filter(name, cfg, 1.0)
        _load_gp(filt, points, rng)
        def step(i: int, f: Any = filt) -> Any:
            return f.filter(states[i % steps], float(u_noms[i % steps]))

        med, p99 = _time(step, steps)
        solver = "exact" if name != "none" else "-"
        rows.append(BenchRow(f"filter {name}", med, p99,
                             f"solver {solver}" + (f", {points} GP points" if filt.is_socp
                                                   else "")))
        if name == "cbf":  # the QP on proxsuite, the selectable cross-checked backend
            cfg_px = replace(cfg, filter=replace(cfg.filter, solver="proxsuite"))
            f_px = make_filter(name, cfg_px, 1.0)
            med, p99 = _time(partial(step, f=f_px), steps)
            rows.append(BenchRow("filter cbf [proxsuite]", med, p99, "solver proxsuite"))
        if name == "gpracbf" and isinstance(filt, BarrierFilter):
            problems = [filt.build(states[i], float(u_noms[i])) for i in range(steps)]
            for backend in ("clarabel", "cvxpy"):
                cfg2 = replace(cfg, filter=replace(cfg.filter, solver=backend))
                f2 = make_filter(name, cfg2, 1.0)
                f2.residual = filt.residual  # type: ignore[attr-defined]
                n = steps if backend == "clarabel" else min(steps, 300)
                med, p99 = _time(partial(step, f=f2), n, 10)
                rows.append(BenchRow(f"filter gpracbf [{backend}]", med, p99,
                                     f"{points} GP points"))
    # the certified barrier (force bound), same GP sizes
    fb_cfg = replace(cfg, filter=replace(cfg.filter, barrier="force_bound"))
    for name in ("gpcbf", "gpracbf"):
        filt = make_filter(name, fb_cfg, 1.0)
        _load_gp(filt, points, rng)
        med, p99 = _time(lambda i, f=filt: f.filter(states[i % steps],  # type: ignore[misc]
                                                     float(u_noms[i % steps])), steps)
        rows.append(BenchRow(f"filter {name} [force_bound]", med, p99,
                             f"solver exact, {points} force + {points} acceleration GP points"))
    # solver backends alone, on the same gpracbf SOCP instances
    for backend in ("exact", "clarabel", "cvxpy"):
        solve = make_solver(backend, is_socp=True)
        n = steps if backend != "cvxpy" else min(steps, 300)
        med, p99 = _time(lambda i, s=solve: s(problems[i % len(problems)]), n,  # type: ignore[misc]
                         10)
        rows.append(BenchRow(f"solve SOCP [{backend}]", med, p99))
    med, p99 = _time(lambda i: solve_cvxpy_rebuilt(problems[i % len(problems)]),
                     min(steps, 200), 5)
    rows.append(BenchRow("solve SOCP [cvxpy rebuilt every step]", med, p99, "naive baseline"))
    if arm:
        rows.extend(_arm_rows(points, steps, rng))
    return rows


#: The scenarios of the arm rows: (row label, bundled config).
ARM_BENCH_SCENARIOS: tuple[tuple[str, str], ...] = (("arm", "panda_case2"),
                                                   ("mujoco", "panda_mj_wipe"))


def _arm_rows(points: int, steps: int, rng: np.random.Generator) -> list[BenchRow]:
    rows = []
    for label, scenario in ARM_BENCH_SCENARIOS:
        if label == "mujoco":
            try:
                import mujoco  # noqa: F401
            except ImportError:  # pragma: no cover - mujoco is a dependency
                continue
        rows.extend(_plant_rows(label, scenario, points, rng))
    return rows


def _plant_rows(label: str, scenario: str, points: int, rng: np.random.Generator,
                overrides: list[str] | None = None) -> list[BenchRow]:
    from robot_safety.sim import closed_loop

    # The package's one loop (ClosedLoop.run_episode, its recording included), one episode with
    # the GP loaded as after learning; each step's time is the loop's own step_time_us.
    cfg = load_config(scenario, overrides)
    rows = []
    for name in filter_names():
        loop = closed_loop(cfg, name)
        _load_gp(loop.filt, points, rng)
        t_start = time.perf_counter()
        episode, _ = loop.run_episode(0, np.random.default_rng(1))
        wall = time.perf_counter() - t_start
        times = episode.trajectory.step_time_us
        simulated = episode.steps * cfg.sim.dt
        rows.append(BenchRow(f"{label} closed-loop step {name}", float(np.median(times)),
                             float(np.percentile(times, 99)),
                             f"{scenario}: {simulated:g} s episode in {wall:.2f} s, "
                             f"real-time factor {simulated / wall:.1f}x"))
    return rows


def format_bench(rows: list[BenchRow]) -> str:
    """A table with each case's median, p99 and its ratio to the naive cvxpy baseline."""
    naive = next((r.median_us for r in rows if "rebuilt" in r.case), float("nan"))
    w = max(len(r.case) for r in rows)
    lines = [f"{'case':<{w}}  {'median_us':>10}  {'p99_us':>10}  {'naive/this':>10}  note"]
    for r in rows:
        lines.append(f"{r.case:<{w}}  {r.median_us:>10.1f}  {r.p99_us:>10.1f}  "
                     f"{naive / r.median_us:>10.1f}  {r.note}")
    return "\n".join(lines)


def machine_info() -> dict[str, object]:
    """What a timing depends on: the CPU, its cores, Python and the numeric libraries."""
    import os
    import platform

    from robot_safety.runner import library_versions

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh
                        if line.startswith("model name")), cpu)
    except OSError:
        pass
    versions = library_versions(("numpy", "pin", "proxsuite", "clarabel", "cvxpy", "scipy"))
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "versions": versions}


def bench_json(rows: list[BenchRow]) -> dict[str, object]:
    """The rows with their ratio to the naive cvxpy baseline, and :func:`machine_info`."""
    naive = next((r.median_us for r in rows if "rebuilt" in r.case), float("nan"))
    return {"machine": machine_info(),
            "rows": [{"case": r.case, "median_us": r.median_us, "p99_us": r.p99_us,
                      "naive_over_this": naive / r.median_us if r.median_us > 0 else None,
                      "note": r.note} for r in rows]}
