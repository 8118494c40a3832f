"""Write ``tests/data/arm_reference.npz``: the arm plant's response to a fixed command sequence.

Recorded once with the straightforward plant (several Pinocchio passes and ``np.linalg.solve``
per step); ``tests/test_arm_reference.py`` checks that the optimised plant reproduces it to
round-off. Run from the repository root: ``python tests/make_arm_reference.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from robot_safety.config import load_config
from robot_safety.plants.arm import ArmPlant

CASES = {
    "panda": ["arm.model_error.coulomb_friction=0.2"],
    "ur5": ["arm.robot=\"ur5\"", "arm.plane.normal=[0.2, 0.0, 1.0]"],
}
STEPS = 1500


def commands(n: int) -> np.ndarray:
    """A press: a ramp to 12 N, a sine on top, and a push hard enough to saturate a joint."""
    t = np.arange(n) * 1e-3
    return np.minimum(12.0, 30.0 * t) + 3.0 * np.sin(2 * np.pi * 3.0 * t)


def record(overrides: list[str], n: int = STEPS) -> dict[str, np.ndarray]:
    cfg = load_config("panda_case2", overrides)
    plant = ArmPlant(cfg)
    plant.reset(np.random.default_rng(7))
    out: dict[str, list] = {k: [] for k in ("x_meas", "xdot_meas", "f_meas", "x", "xdot", "f_c",
                                            "q", "v", "tau")}
    for u in commands(n):
        m, tr = plant.measured(), plant.true_state()
        out["x_meas"].append(m.x)
        out["xdot_meas"].append(m.xdot)
        out["f_meas"].append(m.f)
        out["x"].append(tr.x)
        out["xdot"].append(tr.xdot)
        out["f_c"].append(tr.f)
        plant.step(float(u))
        ex = plant.extras()
        out["q"].append(ex["q"])
        out["v"].append(ex["v"])
        out["tau"].append(plant.applied()["tau"])
    return {k: np.asarray(v) for k, v in out.items()}


def main() -> None:
    arrays = {}
    for name, over in CASES.items():
        for key, value in record(over).items():
            arrays[f"{name}/{key}"] = value
    path = Path(__file__).parent / "data" / "arm_reference.npz"
    np.savez_compressed(path, **arrays)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
