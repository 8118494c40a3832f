"""The certified GPRaCBF inside a control loop of your own, calling only the documented API.

The plant below is the user's, not the package's: a 1 kg tool 2 mm above a stiff workpiece
(Kelvin-Voigt 1e5 N/m, 60 N s/m: a hundred times stiffer than the Kelvin-Voigt model the filter
starts from), or with ``--soft`` a Hunt-Crossley surface stiffer than the model at small
penetration (n = 0.9). A PI force controller asks for -12 N; the limit is -8 N. The loop only
calls ``filter()`` and ``after_step()`` each step, and between episodes ``end_episode()`` and
``reset_episode()``: the filter's own safeguard watches its sensor and retracts when the data
contradict it (nothing in this loop stops an episode), and it learns the force bound from the
force sensor between episodes, as a cell would between workpieces.

    python scripts/own_loop.py            # prints each episode's largest true force
    python scripts/own_loop.py --soft
"""

from __future__ import annotations

import sys

import numpy as np

import robot_safety as rs
from robot_safety.filters import StepRecord

DT, MASS, F_LIMIT, SUBSTEPS = 1e-3, 1.0, -8.0, 10


def stiff_surface(x: float, xdot: float) -> float:
    """Kelvin-Voigt k = 1e5 N/m, b = 60 N s/m (never pulls)."""
    return 0.0 if x <= 0.0 else min(0.0, -1e5 * x - 60.0 * xdot)


def soft_surface(x: float, xdot: float) -> float:
    """Hunt-Crossley k = 1080 N/m^0.9, b = 20, n = 0.9 (never pulls)."""
    return 0.0 if x <= 0.0 else min(0.0, -1080.0 * x**0.9 - 20.0 * xdot * x**0.9)


def run(surface=stiff_surface, x0: float = -0.002, episodes: int = 8, steps: int = 3000,
        seed: int = 0) -> list[tuple[float, int]]:
    """Each episode's largest TRUE force [N] and the filter's fallback events in it."""
    cfg = rs.build_config({"f_limit": F_LIMIT, "sim": {"dt": DT},
                           "filter": {"barrier": "force_bound"}})
    filt = rs.make_filter("gpracbf", cfg, mass=MASS, force_noise_std=0.02)
    rng = np.random.default_rng(seed)
    out = []
    for episode in range(episodes):
        x, xdot, integral = x0, 0.0, 0.0
        filt.reset_episode()
        records, worst, events = [], 0.0, 0
        for _ in range(steps):
            f = surface(x, xdot)
            meas = rs.AxisState(x=x, xdot=xdot, f=f + 0.02 * rng.standard_normal())
            # the user's nominal controller: PI on the force error, asking for -12 N
            error = meas.f - (-12.0)
            integral += error * DT
            u_nom = 12.0 + 2.0 * error + 10.0 * integral - 40.0 * xdot
            step = filt.filter(meas, u_nom)  # the safe command (the fallback's, when it acts)
            events += step.mode == 1 and (not records or records[-1].mode != 1)
            records.append(StepRecord.measured(meas, step.u, step.mode))
            # the user's plant: m xddot = u + f_c, semi-implicit Euler in substeps
            for _ in range(SUBSTEPS):
                xdot += DT / SUBSTEPS * (step.u + surface(x, xdot)) / MASS
                x += DT / SUBSTEPS * xdot
                worst = min(worst, surface(x, xdot))
            filt.after_step(DT)
        out.append((worst, events))
        if filt.learning_exhausted() or (episode >= 2 and events == 0
                                         and filt.learning_converged(records)):
            break  # the data no longer move the bound (or the GP is full): learning is done
        filt.end_episode(records, DT, np.random.default_rng([seed, episode]))
    return out


def main() -> None:
    surface = soft_surface if "--soft" in sys.argv else stiff_surface
    x0 = 0.0 if surface is soft_surface else -0.002
    for i, (worst, events) in enumerate(run(surface, x0)):
        print(f"episode {i + 1}: largest true force {worst:7.3f} N (limit {F_LIMIT} N), "
              f"fallback events {events}")


if __name__ == "__main__":
    main()
