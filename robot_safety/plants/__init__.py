"""Plants driven along the contact normal: the paper's 1-D point mass and serial arms.

:data:`PLANTS` (:data:`robot_safety.registry.PLANTS`) maps a ``plant`` name of the config to its
entry: the class (here as ``"module:Class"``, so that the arm's Pinocchio and MuJoCo imports
happen only when an arm is built), a description, the config section it owns and the sections it
reads, and the keys of those it does not read. :func:`register_plant` adds one: a class taking
the :class:`~robot_safety.config.ScenarioConfig`, subclassing
:class:`~robot_safety.plants.base.AxisPlant`, with a section of its own if it has keys.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from robot_safety.config import ArmConfig, MujocoConfig, PointMassConfig
from robot_safety.registry import PLANTS

if TYPE_CHECKING:
    from robot_safety.config import ScenarioConfig
    from robot_safety.plants.base import AxisPlant


def register_plant(name: str, plant: type[AxisPlant] | str | None = None, description: str = "",
                   sections: Iterable[str] | None = None, *, section: str = "",
                   config: type | None = None, replaces: Mapping[str, str] | None = None) -> Any:
    """Make ``plant`` (a class or ``"module:Class"``) available as ``plant = name``.

    Without ``plant`` it returns a class decorator that registers the class.

    Args:
        name: the ``plant`` name.
        plant: the class, or ``"module:Class"`` imported when first built.
        description: one line for ``robot-safety list``.
        sections: the config sections it reads (default: its own); a section of a plant may be
            given only when it is the scenario's plant.
        section: the section it owns (default: ``name`` when ``config`` is given).
        config: that section's frozen dataclass (fields made with
            :func:`robot_safety.config.setting`); the plant reads it as ``cfg.section(section)``.
        replaces: keys of the sections it reads that it does not use -> what it uses instead
            (given, they are refused with that text).
    """
    return PLANTS.register(name, plant, description=description, section=section,
                           config=config, reads=tuple(sections or ()), replaces=replaces)


register_plant("point_mass", "robot_safety.plants.point_mass:PointMassPlant",
               "the paper's 1-D plant, m xddot = u + f_c (section point_mass)",
               config=PointMassConfig)
register_plant("arm", "robot_safety.plants.arm:ArmPlant",
               "a serial arm in Pinocchio with an inverse-dynamics inner loop (section arm)",
               config=ArmConfig)
register_plant("mujoco", "robot_safety.plants.mujoco:MujocoPlant",
               "the same arm and controller with MuJoCo as the TRUE world: a tool, workpieces, a "
               "wrist F/T sensor and paths along the part (sections arm, mujoco)",
               sections=("arm", "mujoco"), config=MujocoConfig, replaces={
                   "arm.plane": "its surfaces are [mujoco.plane], [mujoco.box], "
                                "[mujoco.cylinder] and [mujoco.sphere]",
                   "arm.tcp_start": "the tool starts mujoco.start_gap above mujoco.path.start",
                   "arm.substeps": "MuJoCo steps per control period are mujoco.substeps",
                   "arm.model_error.viscous_friction": "the TRUE joint friction is "
                                                       "mujoco.joint_damping",
                   "arm.model_error.coulomb_friction": "the TRUE joint friction is "
                                                       "mujoco.frictionloss",
               })


def plant_sections(name: str) -> tuple[str, ...]:
    """The config sections plant ``name`` reads."""
    return PLANTS.entry(name).sections


def plant_class(name: str) -> type[AxisPlant]:
    """The class registered as ``name`` (imported on first use)."""
    return PLANTS[name]


def make_plant(cfg: ScenarioConfig) -> AxisPlant:
    """The plant named by ``cfg.plant``, built from the scenario."""
    return plant_class(cfg.plant)(cfg)  # type: ignore[call-arg]


__all__ = ["PLANTS", "make_plant", "plant_class", "plant_sections", "register_plant"]
