"""The project's own arm physics against MuJoCo's on one scenario: the same press, two worlds.

:func:`cross_check_configs` builds a pair of scenarios that differ only in their TRUE world: the
Panda at its spec posture pressing a frictionless Kelvin-Voigt plane 2 mm below its TCP, with
the same controller (gains, model error, seed), the same sensor noise samples and the same
force profile, once on ``plant = "arm"`` (Pinocchio's ABA, the law evaluated at the TCP) and
once on ``plant = "mujoco"`` (MuJoCo's soft contact calibrated to the same ``k`` and ``b``, a
massless ball tip whose lowest point is the TCP, the wrist F/T sensor). Everything the MuJoCo
world adds by default is switched off on both sides: joint armature, damping and friction
(MuJoCo's ``armature``, ``joint_damping``, ``frictionloss``; the own plant's unmodelled joint
friction), the tool's mass and the surface's friction. :func:`cross_check` runs a filter on
both and measures how far the TRUE force trajectories are apart (docs/method.md, "Cross-check:
the own arm plant against MuJoCo").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot_safety.config import ScenarioConfig, load_config

#: The own plant's start: the Panda's spec posture, the plane 2 mm below the TCP.
GAP_M: float = 0.002

#: Tool radius of the MuJoCo side [m] (the own plant's contact point is the TCP: the ball's
#: lowest point).
TOOL_RADIUS_M: float = 0.01


def cross_check_configs(duration: float = 10.0, seed: int = 0,
                        overrides: list[str] | None = None,
                        arm_overrides: list[str] | None = None,
                        mujoco_overrides: list[str] | None = None,
                        ) -> tuple[ScenarioConfig, ScenarioConfig]:
    """The own-plant and the MuJoCo scenario of the cross-check.

    Args:
        duration: episode length [s].
        seed: noise seed (both draw the same samples).
        overrides: ``--set`` items applied to both (e.g. ``contact.true.k=5000``).
        arm_overrides: applied to the own plant's only (e.g. its joint friction back on).
        mujoco_overrides: applied to MuJoCo's only.

    Returns:
        ``(arm, mujoco)`` configs.
    """
    common = [f"sim.duration={duration}", f"seed={seed}", "contact.true.law=\"kelvin_voigt\"",
              "contact.true.n=1.0", "contact.true.k=1000.0", "contact.true.b=10.0"]
    arm = load_config("panda_case2", [*common, "arm.model_error.viscous_friction=0.0",
                                      "arm.model_error.coulomb_friction=0.0",
                                      f"arm.plane.gap={GAP_M}", *(overrides or []),
                                      *(arm_overrides or [])])
    from robot_safety.plants.arm import ArmPlant

    plant = ArmPlant(arm)
    p_tcp = plant.extras()["p_tcp"]
    surface = [float(p_tcp[0]), float(p_tcp[1]), float(p_tcp[2]) - GAP_M]
    q0 = "[" + ", ".join(f"{a:.17g}" for a in plant.world.q) + "]"
    point = "[" + ", ".join(f"{c:.17g}" for c in surface) + "]"
    mujoco = load_config("panda_mj_press", [
        *common, f"arm.q0={q0}", f"mujoco.plane.point={point}",
        "mujoco.plane.normal=[0.0, 0.0, 1.0]", f"mujoco.path.start={point}",
        f"mujoco.start_gap={GAP_M}", "mujoco.friction=0.0", "mujoco.armature=0.0",
        "mujoco.joint_damping=0.0", "mujoco.frictionloss=0.0", "mujoco.tool.mass=0.0",
        f"mujoco.tool.radius={TOOL_RADIUS_M}", *(overrides or []), *(mujoco_overrides or [])])
    return arm, mujoco


@dataclass(frozen=True)
class CrossCheck:
    """The TRUE force of one filter on both worlds, and how far apart they are.

    Attributes:
        filter_name: the filter.
        t: times (N,) [s].
        f_arm: the own plant's TRUE force (N,) [N].
        f_mujoco: MuJoCo's (the engine's summed normal force) (N,) [N].
        rms_N: RMS of the difference over the episode [N].
        max_N: largest difference [N].
        max_time_s: when it is largest [s].
        steady_N: mean difference over the last second [N].
        min_margin_arm_N: the own plant's smallest margin [N].
        min_margin_mujoco_N: MuJoCo's [N].
        violations_arm: steps past the limit on the own plant.
        violations_mujoco: on MuJoCo.
    """

    filter_name: str
    t: np.ndarray
    f_arm: np.ndarray
    f_mujoco: np.ndarray
    rms_N: float
    max_N: float
    max_time_s: float
    steady_N: float
    min_margin_arm_N: float
    min_margin_mujoco_N: float
    violations_arm: int
    violations_mujoco: int


def cross_check(filter_name: str, duration: float = 10.0, seed: int = 0,
                overrides: list[str] | None = None, arm_overrides: list[str] | None = None,
                mujoco_overrides: list[str] | None = None) -> CrossCheck:
    """Run ``filter_name`` on both worlds of :func:`cross_check_configs` and compare."""
    from robot_safety.sim import run_filter

    arm_cfg, mj_cfg = cross_check_configs(duration, seed, overrides, arm_overrides,
                                          mujoco_overrides)
    a = run_filter(arm_cfg, filter_name).final.trajectory
    m = run_filter(mj_cfg, filter_name).final.trajectory
    n = min(len(a), len(m))
    t, fa, fm = a.t[:n], a.f_true[:n], m.f_true[:n]
    diff = fm - fa
    last = t >= t[-1] - 1.0
    k = int(np.argmax(np.abs(diff)))
    return CrossCheck(filter_name, t, fa, fm, rms_N=float(math.sqrt(np.mean(diff**2))),
                      max_N=float(abs(diff[k])), max_time_s=float(t[k]),
                      steady_N=float(np.mean(diff[last])),
                      min_margin_arm_N=float(np.min(a.margin[:n])),
                      min_margin_mujoco_N=float(np.min(m.margin[:n])),
                      violations_arm=int(np.sum(fa < arm_cfg.f_limit)),
                      violations_mujoco=int(np.sum(fm < mj_cfg.f_limit)))
