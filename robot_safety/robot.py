"""The Franka Panda arm from example-robot-data, reduced to its 7 arm joints (fingers locked)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from robot_safety.errors import ConfigError, did_you_mean

ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")


@dataclass(frozen=True)
class PandaArm:
    """Pinocchio models of the 7-DoF arm.

    Attributes:
        model: kinematic/dynamic model, ``nq = nv = 7``.
        visual_model: visual geometry (meshes) attached to ``model``'s joints.
        collision_model: collision geometry.
    """

    model: pin.Model
    visual_model: pin.GeometryModel
    collision_model: pin.GeometryModel

    def frame_id(self, name: str) -> int:
        """Id of frame ``name``; raises :class:`ConfigError` naming close matches."""
        if not self.model.existFrame(name):
            names = [f.name for f in self.model.frames]
            raise ConfigError(f"panda.frame: frame '{name}' does not exist in the Panda "
                              f"model{did_you_mean(name, names)}")
        return int(self.model.getFrameId(name))


@lru_cache(maxsize=1)
def _load_full() -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel, np.ndarray]:
    import example_robot_data

    robot = example_robot_data.load("panda")
    return robot.model, robot.visual_model, robot.collision_model, robot.q0.copy()


def load_panda_arm() -> PandaArm:
    """Load the Panda and lock both finger joints at their neutral position.

    Returns:
        A fresh :class:`PandaArm` (models are copies: callers may perturb them).
    """
    full, visual, collision, q_ref = _load_full()
    lock = [full.getJointId(name) for name in FINGER_JOINTS]
    q_lock = pin.neutral(full)
    model, (vis, col) = pin.buildReducedModel(full, [visual, collision], lock, q_lock)
    if model.nq != 7:
        raise RuntimeError(f"reduced Panda has nq = {model.nq}, expected 7")
    return PandaArm(model=model, visual_model=vis, collision_model=col)
