"""Exception hierarchy of robot_safety: one base, specific subclasses of the matching builtins."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def did_you_mean(name: str, options: Iterable[str], prefix: str = "") -> str:
    """`` — did you mean '<prefix><closest>'?`` for the nearest valid option, or ``""``."""
    hint = difflib.get_close_matches(name, list(options), n=1)
    return f" — did you mean '{prefix}{hint[0]}'?" if hint else ""


class RobotSafetyError(Exception):
    """Base class of every error raised by robot_safety."""


class ConfigError(RobotSafetyError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or non-physical.

    The message names the key path, what was given and what is allowed.
    """


class UnknownNameError(ConfigError, KeyError):
    """A name that no registry holds (a filter, solver, plant, contact law or robot).

    A :class:`ConfigError` naming the key, the nearest name and the allowed ones, and a
    ``KeyError`` so that a registry is a mapping like any other.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class InputError(RobotSafetyError, ValueError):
    """A user-supplied file or argument (not a config key) is unusable."""


class ScenarioError(RobotSafetyError, ValueError):
    """A scenario is physically inconsistent (e.g. the start posture is inside the surface)."""


class SolverUnavailableError(RobotSafetyError, ImportError):
    """A solver backend was requested but its package is not installed."""


def require_backend(module: object, package: str) -> None:
    """Raise :class:`SolverUnavailableError` with the install command if ``module`` is None."""
    if module is None:
        raise SolverUnavailableError(f"{package} is not installed: pip install {package}")


class GammaConditionError(ConfigError):
    """The RaCBF gain makes the tightening exceed h_r0: 0.5 vartheta^T Gamma^-1 vartheta > h_r0."""
