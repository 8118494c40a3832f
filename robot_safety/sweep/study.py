"""What a sweep is: its :class:`Study`, its ``runs.csv`` columns and each run's scenario.

A study's runs sample their varied values and noise seeds from the study's seed and the run's
index alone (:func:`sample_run`); :func:`run_config` builds a run's scenario from them, and
:func:`validate_study` checks the study, its DISTs and the first runs' scenarios before any
work.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from robot_safety.config import ScenarioConfig, load_config
from robot_safety.config.loading import INDEXED_KEY, MISSING, config_node
from robot_safety.errors import ConfigError, ScenarioError
from robot_safety.sweep.distributions import Dist, parse_dist

#: ``runs.csv`` columns before the sampled values, and after them.
LEAD_COLUMNS: tuple[str, ...] = ("run", "filter", "seed")
RESULT_COLUMNS: tuple[str, ...] = (
    "completed", "diverged", "episodes", "violations", "violations_all_episodes",
    "max_violation_all_episodes_N", "constrained_mean_margin_N", "infeasible_steps",
    "infeasible_steps_all_episodes", "status", "time_s", "node", "fallback_steps",
    "bound_miss_rate")
#: The last of :data:`RESULT_COLUMNS`, added after robot_safety 0.1.0: a ``runs.csv`` that
#: lacks some of them (a trailing run of them) is read (its rows' missing fields empty) and
#: resumed in its own columns. ``fallback_steps``: steps the safety layer's fallback acted, over
#: every episode; ``bound_miss_rate``: a certified filter's measured bound coverage miss rate
#: over every episode (empty for the others).
LATER_COLUMNS: tuple[str, ...] = ("node", "fallback_steps", "bound_miss_rate")


def study_columns(study: Study) -> list[str]:
    """The ``runs.csv`` columns of ``study``."""
    return [*LEAD_COLUMNS, *(k for k, _ in study.vary), *RESULT_COLUMNS]


@dataclass(frozen=True)
class Study:
    """What identifies a sweep (``study.json``); ``runs`` may grow on a resume."""

    config: str
    overrides: tuple[str, ...]
    vary: tuple[tuple[str, str], ...]
    filters: tuple[str, ...]
    seed: int
    runs: int

    def identity(self) -> dict[str, Any]:
        """Everything but the number of runs."""
        data = asdict(self)
        data.pop("runs")
        return json.loads(json.dumps(data))

    @property
    def dists(self) -> dict[str, Dist]:
        """The parsed DISTs, by key."""
        return {k: parse_dist(v, k) for k, v in self.vary}


def sample_run(study: Study, index: int) -> tuple[dict[str, float], int]:
    """The sampled values and the noise seed of run ``index``: a function of (seed, index) only.

    Each key draws from its own stream ``(seed, index, crc32(key))``; the noise seed from
    ``(seed, index)``. A value of an integer key is rounded to the nearest integer.
    """
    values: dict[str, float] = {}
    for key, dist in study.dists.items():
        rng = np.random.default_rng([study.seed, index, zlib.crc32(key.encode("utf-8"))])
        value = dist.sample(rng)
        values[key] = int(round(value)) if _key_type(study.config, key) is int else value
    noise_seed = int(np.random.default_rng([study.seed, index]).integers(0, 2**31 - 1))
    return values, noise_seed


def run_config(study: Study, values: dict[str, float]) -> ScenarioConfig:
    """The scenario of one run: the study's overrides, then the sampled values (``--set``).

    A key ``path[i]`` replaces item ``i`` of the list at ``path`` (e.g. ``arm.plane.normal[0]``
    tilts the plane), the other items kept from the study's scenario: ``--set`` takes it as
    it is, so a run's row is the ``--set`` items that run it again.
    """
    return load_config(study.config, [*study.overrides,
                                      *(f"{key}={value!r}" for key, value in values.items())])


@lru_cache(maxsize=256)
def _key_type(config: str, key: str) -> type | None:
    """``int`` or ``float`` for a numeric key (or list item ``path[i]``) of the scenario."""
    m = INDEXED_KEY.match(key)
    node = config_node(load_config(config), m.group(1) if m else key)
    if node is MISSING:
        return None
    if m:
        if not isinstance(node, list) or int(m.group(2)) >= len(node):
            return None
        node = node[int(m.group(2))]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        return None
    return type(node)


#: Runs whose sampled scenarios :func:`validate_study` builds before any work; later runs'
#: are built by their tasks (a refused one is an invalid run, ``status = "invalid"``).
FULL_CHECK_RUNS: int = 1000


def validate_study(study: Study, progress: Callable[[str], None] | None = None) -> None:
    """Check the study before any work: the config, every DIST, the keys and sampled values.

    A bounded DIST (uniform, loguniform, choice) is checked at its ends (all its values), so a
    DIST that can leave a key's physical range is refused whatever the runs; the sampled
    scenarios of the first :data:`FULL_CHECK_RUNS` runs are built (as ``--set`` would), so an
    unbounded DIST that leaves it is refused naming the run and the value. Later runs are
    checked by their own task. Costs about a millisecond per checked run.

    Raises:
        ConfigError: naming the key.
    """
    from robot_safety.filters import check_filter_name

    if study.runs < 1:
        raise ConfigError(f"--runs: got {study.runs}, at least 1")
    if study.seed < 0:
        raise ConfigError(f"--seed: got {study.seed}, must be >= 0")
    load_config(study.config, list(study.overrides))
    if not study.filters:
        raise ConfigError("--filters: no filter given")
    seen: set[str] = set()
    for name in study.filters:
        check_filter_name(name, "--filters")
        if name in seen:
            raise ConfigError(f"--filters: '{name}' is given twice")
        seen.add(name)
    dists = study.dists
    for key in dists:
        if _key_type(study.config, key) is None:
            raise ConfigError(f"--vary {key}: not a numeric config key")
    for key, dist in dists.items():
        for end in () if dist.kind == "normal" else dist.args:  # a bounded DIST's ends
            value = int(round(end)) if _key_type(study.config, key) is int else end
            try:
                run_config(study, {key: value})
            except (ConfigError, ScenarioError) as exc:
                raise ConfigError(f"--vary {key}: {dist} reaches {value:.3g}, which the "
                                  f"scenario refuses: {exc}") from None
    checked = min(study.runs, FULL_CHECK_RUNS)
    if progress is not None and checked > 100:
        progress(f"checking the sampled scenarios of {checked} runs"
                 + (f" (the other {study.runs - checked} are checked as they run)"
                    if study.runs > checked else ""))
    for index in range(checked):
        values, _ = sample_run(study, index)
        try:
            run_config(study, values)
        except ConfigError as exc:
            shown_values = {k: float(f"{v:.3g}") for k, v in values.items()}
            raise ConfigError(f"--vary: run {index} samples {shown_values}: {exc}") from None
