"""Scenario configuration: frozen dataclasses loaded in layers (defaults -> TOML -> ``--set``).

Every key is checked by its dotted path: unknown keys (with the nearest valid name), wrong types
and non-physical values raise :class:`~robot_safety.errors.ConfigError` before anything runs.

- :mod:`~robot_safety.config.fields`: :func:`setting`, a field with its documentation and rule,
  and the checks that build a section from a table;
- :mod:`~robot_safety.config.schema`: the sections and :class:`ScenarioConfig`, with the
  sections of registered plants, filters and contact laws (:meth:`ScenarioConfig.section`);
- :mod:`~robot_safety.config.loading`: :func:`load_config`, :func:`build_config`, the bundled
  configs, the upgrade of earlier names and the checks over several keys;
- :mod:`~robot_safety.config.reference`: :func:`config_reference` (``docs/configuration.md``).

A plant, filter or contact law of your own declares a section of its own when it registers
(``config=MySection``, a frozen dataclass of :func:`setting` fields): its TOML table
``[section]`` and ``--set section.key=...`` are then checked like the bundled ones, and the part
reads it with ``cfg.section("section")``.
"""

from __future__ import annotations

from robot_safety.config.fields import _f, build_section, setting
from robot_safety.config.loading import (
    MAX_CONFIG_BYTES,
    MAX_SCENARIO_NAME,
    build_config,
    bundled_configs,
    check_filter_name,
    load_config,
    resolve_config_path,
)
from robot_safety.config.reference import config_reference
from robot_safety.config.schema import (
    MAX_STEPS,
    PAPER_FILTERS,
    AdaptationConfig,
    ArmConfig,
    BaselinesConfig,
    ContactConfig,
    ContactModelConfig,
    ContactTrueConfig,
    FallbackConfig,
    FaultsConfig,
    FilterConfig,
    ForceBoundConfig,
    GPConfig,
    LearningConfig,
    ModelErrorConfig,
    MujocoBoxConfig,
    MujocoConfig,
    MujocoCylinderConfig,
    MujocoPathConfig,
    MujocoPlaneConfig,
    MujocoSphereConfig,
    MujocoToolConfig,
    NominalConfig,
    PlaneConfig,
    PointMassConfig,
    ProfileConfig,
    ReplayConfig,
    ScenarioConfig,
    SensorConfig,
    SimConfig,
    SweepConfig,
    registered_sections,
)

__all__ = [
    "MAX_CONFIG_BYTES", "MAX_SCENARIO_NAME", "MAX_STEPS", "PAPER_FILTERS", "AdaptationConfig",
    "ArmConfig", "BaselinesConfig", "ContactConfig", "ContactModelConfig", "ContactTrueConfig",
    "FallbackConfig", "FaultsConfig", "FilterConfig", "ForceBoundConfig", "GPConfig",
    "LearningConfig", "ModelErrorConfig", "MujocoBoxConfig", "MujocoConfig",
    "MujocoCylinderConfig", "MujocoPathConfig", "MujocoPlaneConfig", "MujocoSphereConfig",
    "MujocoToolConfig", "NominalConfig", "PlaneConfig", "PointMassConfig", "ProfileConfig",
    "ReplayConfig", "ScenarioConfig", "SensorConfig", "SimConfig", "SweepConfig", "_f",
    "build_config", "build_section", "bundled_configs", "check_filter_name", "config_reference",
    "load_config", "registered_sections", "resolve_config_path", "setting",
]
