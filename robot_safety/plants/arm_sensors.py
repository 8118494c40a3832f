"""The sensors of an arm plant: joint encoders with noise and drop-outs, and the force sensor.

Each control period :meth:`ArmSensors.read_joints` draws the period's noise, one unit-variance
sample per joint position, per joint velocity and one for the force (in that order, from the
episode's generator), and returns the encoders' reading: ``q_m = q (+) sigma_q n_q`` (Pinocchio's
``integrate``: a continuous joint's reading stays on its circle; plain addition otherwise) and
``v_m = v + sigma_v n_v``. Injected encoder drop-outs (``faults.joint_nan_rate``) hold the last
reading and are counted by the guard. :meth:`ArmSensors.read_force` then passes the normal force
the plant senses (the TRUE law's on the own arm; the compensated wrist F/T reading projected on
the believed normal in MuJoCo) through the :class:`~robot_safety.sensors.ForceSensor` (its
low-pass, delay, faults and guard) with the period's force sample scaled by ``sigma_f``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robot_safety.config import SensorConfig
from robot_safety.faults import SensorFaults
from robot_safety.sensors import ForceSensor


class ArmSensors:
    """Joint encoders and the normal-force sensor of an arm, sampled once per control period.

    Args:
        model: the arm's model (its ``nq``, ``nv`` and, with continuous joints, ``integrate``).
        q_noise_std: joint position noise [rad or m].
        v_noise_std: joint velocity noise [rad/s or m/s].
        force_noise_std: force noise [N].
        faults: the plant's fault injection and sensor guard.
        sensor: the ``sensor`` section (the force signal's low-pass and delay).
        dt: control period [s].

    Attributes:
        z_m: the last reading ``[q_m, v_m]`` (nq + nv,); ``q_m`` and ``v_m`` are views of it.
        force: the force sensor.
    """

    def __init__(self, model: pin.Model, *, q_noise_std: float, v_noise_std: float,
                 force_noise_std: float, faults: SensorFaults, sensor: SensorConfig,
                 dt: float) -> None:
        self._model = model
        self._nq, self._nv = int(model.nq), int(model.nv)
        self._same = self._nq == self._nv  # no continuous joint: the reading is one addition
        self._faults = faults
        # the noise is drawn with the joints' (scaled by its std), so the sensor adds it as is
        self.force = ForceSensor(sensor, faults, 1.0, dt)
        self._noise_std = np.concatenate([np.full(self._nv, q_noise_std),
                                          np.full(self._nv, v_noise_std), [force_noise_std]])
        self._force_noise = 0.0
        self._rng = np.random.default_rng(0)
        self.z_m = np.zeros(self._nq + self._nv)
        self.q_m, self.v_m = self.z_m[:self._nq], self.z_m[self._nq:]

    def reset(self, rng: np.random.Generator, q: np.ndarray, f: float) -> None:
        """New episode at rest at ``q`` (nq,) with the sensed force ``f`` [N]; ``rng`` draws."""
        self._rng = rng
        self.z_m = np.concatenate([q, np.zeros(self._nv)])
        self.q_m, self.v_m = self.z_m[:self._nq], self.z_m[self._nq:]
        self.force.reset(f)

    def read_joints(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Draw this period's noise; the encoders' ``q_m`` (nq,) and ``v_m`` (nv,) of ``q, v``."""
        nv = self._nv
        noise = self._noise_std * self._rng.standard_normal(2 * nv + 1)
        if self._same:
            z_m = np.concatenate((q, v))
            z_m += noise[:2 * nv]
        else:
            z_m = np.concatenate((pin.integrate(self._model, q, noise[:nv]), v + noise[nv:2 * nv]))
        q_m, v_m = z_m[:self._nq], z_m[self._nq:]  # views of this step's own array
        faults = self._faults
        if faults.injects and faults.joint_dropout():  # the encoders drop out: hold
            faults.reject()
            q_m, v_m, z_m = self.q_m, self.v_m, self.z_m
        self._force_noise = float(noise[2 * nv])
        self.q_m, self.v_m, self.z_m = q_m, v_m, z_m
        return q_m, v_m

    def read_force(self, f: float) -> float:
        """The force sensor's reading [N] of the sensed force ``f`` with this period's noise."""
        return self.force.read(f, self._force_noise)


#: Gravity's acceleration [m/s^2] (MuJoCo's and Pinocchio's default, world -z).
GRAVITY_IN_WORLD: np.ndarray = np.array([0.0, 0.0, -9.81])


class WristForceTorqueCompensation:
    """The contact force from a wrist F/T sensor: the tool's weight and inertia taken out.

    A wrist sensor between the flange and a tool of mass ``m`` reads, in its own axes ``R``
    (the sensor's orientation in the world), the force the flange exerts on the tool
    ``F_s = R^T (m (a_c - g) - F_contact) + b`` (Newton on the tool; ``a_c`` the acceleration
    of its centre of mass, ``g`` gravity, ``b`` the sensor's offset). A tare in free space at
    rest, ``T = R_0^T (-m g) + b``, removes the offset and the weight at the tare's orientation;
    the weight's turn since then and the inertial part are compensated from the tool's mass
    and the controller's estimate of ``a_c``:

        ``F_contact = m a_c + m (I - R R_0^T) (-g) - R (F_s - T)``.

    The normal force is its component on the believed outward normal ``n``: ``f_c = -n .
    F_contact`` (negative when pressing; the surface's friction, tangential, drops out).

    Args:
        tool_mass: the tool's mass the controller knows [kg].
    """

    def __init__(self, tool_mass: float) -> None:
        if not tool_mass >= 0.0:
            raise ValueError(f"tool_mass must be >= 0, got {tool_mass}")
        self.tool_mass = float(tool_mass)
        self._weight_up = -self.tool_mass * GRAVITY_IN_WORLD  # m (-g) [N]
        self._tare = np.zeros(3)
        self._R_tare = np.eye(3)
        self._offset = self._weight_up.copy()
        self._torque_bias = np.zeros(3)

    def tare(self, force_in_sensor: np.ndarray, R_sensor_in_world: np.ndarray,
             torque_in_sensor: np.ndarray | None = None,
             lever_in_sensor: np.ndarray | None = None) -> None:
        """Take the reading (3,) [N] at rest in free space, at the sensor's orientation.

        With the torque [N m] and the lever ``s - c`` from the tool's centre of mass to the
        sensor, in its axes [m], the torque's offset too (:meth:`contact_torque_in_world`).
        """
        self._tare = np.array(force_in_sensor, dtype=float)
        self._R_tare = np.array(R_sensor_in_world, dtype=float)
        # R^T F_contact = R^T m (a_c - g) - (F_s - T) - R_0^T m (-g): its constant part
        self._offset = self._R_tare.T @ self._weight_up - self._tare
        if torque_in_sensor is not None and lever_in_sensor is not None:
            # at rest in free space the contacts' torque is 0: what the sensor reads beyond
            # the flange's moment of the tool's support is its offset
            self._torque_bias = (np.asarray(torque_in_sensor, dtype=float)
                                 + np.cross(lever_in_sensor, self._tare + self._offset))

    def contact_torque_in_world(self, force_in_sensor: np.ndarray,
                                torque_in_sensor: np.ndarray, R_sensor_in_world: np.ndarray,
                                lever_in_sensor: np.ndarray) -> np.ndarray:
        """The contacts' torque about the tool's centre of mass ``c`` (3,) [N m], in world.

        The tool's moment balance about ``c``, where its weight and ``m a_c`` act: the
        flange's torque there, ``tau_s + (s - c) x F_s`` (the sensor's wrench at ``s``, the
        tare's offsets taken out), and the contacts' cancel but for ``I alpha + omega x I
        omega``, which a ball's centre leaves out (isotropic, 8e-6 kg m^2 for 0.2 kg of
        r = 1 cm: 8e-5 N m at 10 rad/s^2, a friction error of 8 mN at that radius).
        """
        flange = np.asarray(force_in_sensor, dtype=float) + self._offset  # F_s less its bias
        moment = (np.asarray(torque_in_sensor, dtype=float) - self._torque_bias
                  + np.cross(lever_in_sensor, flange))
        return -(np.asarray(R_sensor_in_world) @ moment)

    def contact_force_in_world(self, force_in_sensor: np.ndarray, R_sensor_in_world: np.ndarray,
                               a_com_in_world: np.ndarray) -> np.ndarray:
        """``F_contact`` (3,) [N] of a reading, the sensor's orientation and ``a_c`` [m/s^2]."""
        R = R_sensor_in_world
        turned = self._weight_up - R @ (self._R_tare.T @ self._weight_up)
        return (self.tool_mass * np.asarray(a_com_in_world) + turned
                - R @ (np.asarray(force_in_sensor) - self._tare))

    def normal_force(self, force_in_sensor: np.ndarray, R_sensor_in_world: np.ndarray,
                     a_com_in_world: np.ndarray, normal_in_world: np.ndarray) -> float:
        """``f_c = -n . F_contact`` [N] (negative when pressing).

        In the sensor's axes (``u = R^T n``): ``f_c = u . (F_s - T + R_0^T m (-g)) - n . (m
        a_c + m (-g))``, the same as :meth:`contact_force_in_world` in fewer operations.
        """
        u = normal_in_world.dot(R_sensor_in_world)  # R^T n
        return (float(u.dot(force_in_sensor + self._offset))
                - self.tool_mass * float(normal_in_world.dot(a_com_in_world))
                - float(normal_in_world.dot(self._weight_up)))
