"""Run one filter on a scenario's plant: build the pieces from the config, close the loop.

The loop itself, its episodes and its learning protocol are :class:`robot_safety.loop.
ClosedLoop`'s; this module assembles one from a :class:`~robot_safety.config.ScenarioConfig`.
"""

from __future__ import annotations

from robot_safety.config import ScenarioConfig
from robot_safety.filters import make_filter
from robot_safety.loop import DIVERGED, ClosedLoop, EpisodeResult, ProgressFn, RunResult
from robot_safety.nominal import NominalForceController
from robot_safety.plants import make_plant
from robot_safety.profiles import ForceProfile

__all__ = ["DIVERGED", "EpisodeResult", "ProgressFn", "RunResult", "closed_loop", "run_filter"]


def closed_loop(cfg: ScenarioConfig, filter_name: str) -> ClosedLoop:
    """The scenario's plant, ``filter_name``'s filter, nominal controller and profile, closed."""
    plant = make_plant(cfg)
    filt = make_filter(filter_name, cfg, plant.mass, plant.axis_noise_std,
                       plant.force_noise_std)
    return ClosedLoop(plant, filt, NominalForceController(cfg.nominal, cfg.sim.dt),
                      ForceProfile(cfg.profile), f_limit=cfg.f_limit, dt=cfg.sim.dt,
                      n_steps=cfg.sim.n_steps, learning=cfg.learning)


def run_filter(cfg: ScenarioConfig, filter_name: str, seed: int | None = None,
               progress: ProgressFn | None = None) -> RunResult:
    """Run one filter on the scenario's plant (all episodes).

    The run uses one BLAS thread (``threadpoolctl``): its matrices are small, so more threads
    only contend (two learning filters side by side in a compare ran 1.5x slower each), and a
    result must not depend on the thread count, which changes the round-off of the linear
    algebra. A run is then the same in a compare (serial or ``--jobs``), alone, in a sweep's
    Ray worker and on a machine with more cores.

    Args:
        cfg: the scenario.
        filter_name: one of :data:`robot_safety.filters.FILTERS`.
        seed: noise seed (default ``cfg.seed``); episode ``i`` draws its noise from
            ``(seed, i)``.
        progress: optional callback receiving progress lines.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        loop = closed_loop(cfg, filter_name)
        return loop.run(cfg.seed if seed is None else seed, progress)
