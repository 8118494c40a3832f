"""The cross-check of the own arm plant against MuJoCo (docs/method.md): table and figure.

Runs ``none`` and ``cbf`` on the matched pair of :func:`robot_safety.crosscheck.
cross_check_configs` (the idealised worlds), then on the two worlds with their own default
differences, prints a Markdown table and writes ``docs/cross_check_mujoco.png``.
Run from the repository root: ``python scripts/cross_check_mujoco.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from robot_safety.crosscheck import cross_check  # noqa: E402

#: Each world's own differences from the controller's model, back on.
ARM_DEFAULTS = ["arm.model_error.viscous_friction=0.2", "arm.model_error.coulomb_friction=0.1"]
MUJOCO_DEFAULTS = ["mujoco.armature=0.1", "mujoco.joint_damping=1.0", "mujoco.frictionloss=0.1",
                   "mujoco.tool.mass=0.2", "mujoco.friction=0.3"]


def main() -> None:
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    rows = []
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for col, (label, arm_over, mj_over) in enumerate((
            ("idealised worlds", [], []),
            ("each world's defaults", ARM_DEFAULTS, MUJOCO_DEFAULTS))):
        for name, style in (("none", "-"), ("cbf", "--")):
            c = cross_check(name, duration, arm_overrides=arm_over, mujoco_overrides=mj_over)
            rows.append((label, c))
            ax = axes[0, col]
            ax.plot(c.t, c.f_arm, style, color="tab:blue", lw=1.0, label=f"{name}: own plant")
            ax.plot(c.t, c.f_mujoco, style, color="tab:orange", lw=1.0,
                    label=f"{name}: MuJoCo")
            axes[1, col].plot(c.t, 1e3 * (c.f_mujoco - c.f_arm), style, lw=1.0,
                              label=f"{name}: MuJoCo - own")
        axes[0, col].axhline(-8.0, color="red", lw=0.8)
        axes[0, col].set_title(f"Panda press, {label}")
        axes[0, col].set_ylabel("TRUE force f_c [N]")
        axes[1, col].set_ylabel("difference [mN]")
        axes[1, col].set_xlabel("t [s]")
        for ax in axes[:, col]:
            ax.legend(loc="lower right", fontsize=8)
            ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path("docs/cross_check_mujoco.png")
    fig.savefig(out, dpi=110)
    print("| worlds | filter | RMS [mN] | max [mN] (at t [s]) | last 1 s mean [mN] | "
          "min margin own / MuJoCo [N] | violating steps own / MuJoCo |")
    print("|---|---|---|---|---|---|---|")
    for label, c in rows:
        print(f"| {label} | {c.filter_name} | {1e3 * c.rms_N:.3g} | {1e3 * c.max_N:.3g} "
              f"({c.max_time_s:.3f}) | {1e3 * c.steady_N:+.3g} | {c.min_margin_arm_N:.3f} / "
              f"{c.min_margin_mujoco_N:.3f} | {c.violations_arm} / {c.violations_mujoco} |")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
