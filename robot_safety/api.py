"""The Python API: build a filter and call it in your own loop, or run a scenario.

Inside your own control loop (``f`` negative when pressing, see docs/method.md §1)::

    import robot_safety as rs

    cfg = rs.load_config("paper_case2")               # or rs.build_config({...})
    filt = rs.make_filter("gpracbf", cfg, mass=1.0)
    out = filt.filter(rs.AxisState(x=0.004, xdot=0.0, f=-5.0), u_nom=9.0)
    out.u, out.feasible, out.h                         # the command to apply, ...
    filt.after_step(cfg.sim.dt)                        # once the plant has moved

A whole scenario, with typed results (no files unless ``out_dir`` is given)::

    result = rs.simulate("paper_case2", filters=["cbf", "gpracbf"])
    result.filters["gpracbf"].max_violation_all_episodes_N, result.best
"""

from __future__ import annotations

from pathlib import Path

from robot_safety import checks
from robot_safety.config import ScenarioConfig, load_config, resolve_config_path
from robot_safety.metrics import force_noise_std, summarize
from robot_safety.runner import ScenarioResult, run_scenario, validate_scenario
from robot_safety.sim import ProgressFn, run_filter

__all__ = ["ScenarioResult", "simulate"]


def simulate(config: str | ScenarioConfig = "panda_case2", filters: list[str] | None = None, *,
             overrides: list[str] | None = None, seed: int | None = None,
             out_dir: str | Path | None = None, force: bool = False,
             progress: ProgressFn | None = None, jobs: int = 1) -> ScenarioResult:
    """Run filters on a scenario and return typed results.

    Args:
        config: a bundled config name, a TOML path, or a :class:`ScenarioConfig`.
        filters: the filters to run (default: the config's ``filters``).
        overrides: ``KEY=VALUE`` items as for ``--set`` (with a name or path only).
        seed: noise seed (default: the config's).
        out_dir: write every output there, as ``robot-safety compare --out`` does.
        force: replace a non-empty ``out_dir``.
        progress: callback receiving progress lines (in worker processes only a module-level
            function is passed on).
        jobs: with ``out_dir``, run the filters in this many processes (same results).

    Raises:
        ConfigError, ScenarioError, InputError: as the CLI reports them (exit code 2).
        TypeError: an argument of the wrong type, named (a string for ``filters`` or
            ``overrides`` is refused, not read as a list of its letters).
    """
    if overrides is not None:
        overrides = checks.strings(overrides, "simulate: overrides")
    config_path: Path | None = None
    if isinstance(config, ScenarioConfig):
        if overrides:
            raise ValueError("overrides apply to a config name or path, not a ScenarioConfig")
        cfg = config
    elif isinstance(config, (str, Path)):
        cfg = load_config(str(config), overrides)
        config_path = resolve_config_path(str(config))
    else:
        raise TypeError(f"simulate: config must be a config name, a TOML path or a "
                        f"ScenarioConfig, got {type(config).__name__}")
    names = (checks.names(filters, "simulate: filters") if filters is not None
             else list(cfg.filters))
    seed = cfg.seed if seed is None else checks.whole_number(seed, "simulate: seed")
    jobs = checks.whole_number(jobs, "simulate: jobs", minimum=1)
    if progress is not None and not callable(progress):
        raise TypeError("simulate: progress must be a function taking one line (str)")
    if out_dir is not None:
        if not isinstance(out_dir, (str, Path)):
            raise TypeError(f"simulate: out_dir must be a path, got {type(out_dir).__name__}")
        return run_scenario(cfg, names, Path(out_dir), seed=seed, progress=progress,
                            force=bool(force), jobs=jobs, config_path=config_path)
    validate_scenario(cfg, names)
    runs = {name: run_filter(cfg, name, seed=seed, progress=progress) for name in names}
    noise = force_noise_std(cfg)
    return ScenarioResult(cfg, seed, {n: summarize(r, cfg.f_limit, noise)
                                      for n, r in runs.items()}, runs)
