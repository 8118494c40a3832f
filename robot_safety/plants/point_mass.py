"""The paper's 1-D contact plant (eqs. 44, 47): a pressed mass, ``m xddot = u + f_c``."""

from __future__ import annotations

import numpy as np

from robot_safety.config import ScenarioConfig
from robot_safety.contact import check_integrable, make_contact_law
from robot_safety.faults import SensorFaults
from robot_safety.plants.base import AxisPlant, AxisState
from robot_safety.sensors import ForceSensor


class PointMassPlant(AxisPlant):
    """Mass on a surface along the penetration axis.

    The TRUE force ``f_c(x, xdot)`` comes from the configured law (Kelvin-Voigt in case 1,
    Hunt-Crossley in case 2); the robot's commanded force ``u`` acts directly on the mass.
    Integrated with semi-implicit Euler in ``substeps`` sub-steps per control period.

    The mass's coordinate ``x`` is its penetration of the surface the controllers believe in
    (what the position sensor measures); the TRUE surface lies ``contact.surface_offset``
    closer, so the TRUE penetration is ``x + offset``, and the force follows it.
    """

    def __init__(self, cfg: ScenarioConfig) -> None:
        pm = cfg.point_mass
        self.dt = cfg.sim.dt
        self.mass = pm.mass
        self._law = make_contact_law(cfg)
        check_integrable(self._law, cfg.f_limit, self.mass, self.dt / pm.substeps,
                         "raise point_mass.substeps by a factor of at least {factor}")
        self._x0, self._xdot0 = pm.x0, pm.xdot0
        self._substeps = pm.substeps
        self._noise = (pm.position_noise_std, pm.velocity_noise_std, pm.force_noise_std)
        self.force_noise_std = pm.force_noise_std
        self.axis_noise_std = (pm.position_noise_std, pm.velocity_noise_std)
        self._rng = np.random.default_rng(0)
        self._faults = SensorFaults(cfg.faults)
        self._sensor = ForceSensor(cfg.sensor, self._faults, pm.force_noise_std, self.dt)
        self._offset = cfg.contact.surface_offset  # [m]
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
        self._sensor.reset(self._law.force(self._x0 + self._offset, self._xdot0))
        self._measure()

    def _measure(self) -> None:
        sx, sv, _ = self._noise
        f = self._law.force(self._x + self._offset, self._xdot)
        n = self._rng.standard_normal(3)
        faults = self._faults
        x_m, v_m = self._x + sx * n[0], self._xdot + sv * n[1]
        if faults.injects and faults.joint_dropout():  # the penetration sensor drops out
            faults.reject()
            x_m, v_m = self._meas.x, self._meas.xdot
        self._meas = AxisState(x_m, v_m, self._sensor.read(f, float(n[2])))

    def measured(self) -> AxisState:
        """Noisy penetration, rate and force."""
        return self._meas

    def true_state(self) -> AxisState:
        """TRUE penetration (of the TRUE surface), rate and force."""
        x = self._x + self._offset
        return AxisState(x, self._xdot, self._law.force(x, self._xdot))

    def counters(self) -> dict[str, int]:
        """Rejected sensor readings of the episode."""
        return {"sensor_faults": self._faults.count}

    def step(self, u: float) -> None:
        """Apply ``u`` [N] for one control period (times ``faults.torque_scale``)."""
        u = u * self._faults.torque_scale
        self._u = u
        h = self.dt / self._substeps
        x, xdot, offset = self._x, self._xdot, self._offset
        for _ in range(self._substeps):
            xddot = (u + self._law.force(x + offset, xdot)) / self.mass
            xdot += h * xddot
            x += h * xdot
        self._x, self._xdot = x, xdot
        self._measure()
