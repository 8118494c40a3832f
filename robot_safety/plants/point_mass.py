"""The paper's 1-D contact plant (eqs. 44, 47): a pressed mass, ``m xddot = u + f_c``."""

from __future__ import annotations

import numpy as np

from robot_safety.config import ScenarioConfig
from robot_safety.contact import check_integrable, make_contact_law
from robot_safety.faults import SensorFaults
from robot_safety.plants.base import AxisPlant, AxisState


class PointMassPlant(AxisPlant):
    """Mass on a surface along the penetration axis.

    The TRUE force ``f_c(x, xdot)`` comes from the configured law (Kelvin-Voigt in case 1,
    Hunt-Crossley in case 2); the robot's commanded force ``u`` acts directly on the mass.
    Integrated with semi-implicit Euler in ``substeps`` sub-steps per control period.
    """

    def __init__(self, cfg: ScenarioConfig) -> None:
        pm = cfg.point_mass
        self.dt = cfg.sim.dt
        self.mass = pm.mass
        self._law = make_contact_law(cfg.contact.true)
        check_integrable(self._law, cfg.f_limit, self.mass, self.dt / pm.substeps,
                         "raise point_mass.substeps by a factor of at least {factor}")
        self._x0, self._xdot0 = pm.x0, pm.xdot0
        self._substeps = pm.substeps
        self._noise = (pm.position_noise_std, pm.velocity_noise_std, pm.force_noise_std)
        self.force_noise_std = pm.force_noise_std
        self.axis_noise_std = (pm.position_noise_std, pm.velocity_noise_std)
        self._rng = np.random.default_rng(0)
        self._faults = SensorFaults(cfg.faults)
        self._x, self._xdot = self._x0, self._xdot0
        self._meas = AxisState(0.0, 0.0, 0.0)
        self._u = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        """Start state, fresh noise stream."""
        self._rng = rng
        self._faults.reset(rng)
        self._x, self._xdot = self._x0, self._xdot0
        self._meas = AxisState(self._x0, self._xdot0, 0.0)
        self._u = 0.0
        self._measure()

    def _measure(self) -> None:
        sx, sv, sf = self._noise
        f = self._law.force(self._x, self._xdot)
        n = self._rng.standard_normal(3)
        faults = self._faults
        x_m, v_m = self._x + sx * n[0], self._xdot + sv * n[1]
        if faults.injects and faults.joint_dropout():  # the penetration sensor drops out
            faults.reject()
            x_m, v_m = self._meas.x, self._meas.xdot
        f_m = faults.guard_force(faults.corrupt_force(f + sf * n[2]))
        self._meas = AxisState(x_m, v_m, f_m)

    def measured(self) -> AxisState:
        """Noisy penetration, rate and force."""
        return self._meas

    def true_state(self) -> AxisState:
        """TRUE penetration, rate and force."""
        return AxisState(self._x, self._xdot, self._law.force(self._x, self._xdot))

    def counters(self) -> dict[str, int]:
        """Rejected sensor readings of the episode."""
        return {"sensor_faults": self._faults.count}

    def step(self, u: float) -> None:
        """Apply ``u`` [N] for one control period (times ``faults.torque_scale``)."""
        u = u * self._faults.torque_scale
        self._u = u
        h = self.dt / self._substeps
        x, xdot = self._x, self._xdot
        for _ in range(self._substeps):
            xddot = (u + self._law.force(x, xdot)) / self.mass
            xdot += h * xddot
            x += h * xdot
        self._x, self._xdot = x, xdot
        self._measure()
