"""The TRUE world of an arm plant: the physics that moves the joints under the applied torques.

:class:`ArmWorld` is what an arm plant asks of its true physics: a state ``(q, v)`` in
Pinocchio's order, a step under held joint torques, the TCP position, whether a joint is on an
end stop, and the TRUE contact state along the contact normal (penetration, rate and the normal
force, the signs of :mod:`robot_safety.contact`). Two worlds implement it:

- :class:`PinocchioArmWorld` (here): the project's own physics. ``qdd = ABA(q, v, tau + J^T F -
  tau_fric)`` with ``tau_fric = b_v v + tau_c tanh(v / COULOMB_VELOCITY)``, integrated by
  semi-implicit Euler on the configuration manifold (``pin.integrate``) in ``substeps`` substeps
  per control period (torque held, contact recomputed every substep); the joint ranges of the
  bounded joints are perfectly inelastic end stops (a continuous joint has none); the contact is
  a point (the TCP) on a plane with a law of :mod:`robot_safety.contact`, its force
  ``F = -f_c n`` applied as joint torques ``J_lin(q)^T F`` (frame Jacobian in
  LOCAL_WORLD_ALIGNED).
- :class:`robot_safety.plants.mujoco.MujocoArmWorld`: MuJoCo's physics of the same robot
  description (:mod:`robot_safety.mujoco_world`), the engine deciding the contact force.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from robot_safety.contact import ContactModel
from robot_safety.plants.base import AxisState
from robot_safety.robot import is_continuous

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Velocity scale of the smooth Coulomb friction ``tanh(v / COULOMB_VELOCITY)`` [rad/s].
COULOMB_VELOCITY: float = 0.01


class ArmWorld(ABC):
    """The TRUE physics of an arm: joint state, dynamics, end stops and the contact.

    Joint vectors are in Pinocchio's order: ``q`` of shape (nq,), ``v`` and ``tau`` of shape
    (nv,).

    Attributes:
        dt: control period [s]; :meth:`step` advances by it.
    """

    dt: float

    @abstractmethod
    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state (``q`` (nq,), ``v`` (nv,)) and evaluate the contact."""

    @abstractmethod
    def step(self, tau: np.ndarray) -> None:
        """Advance one control period with the joint torques ``tau`` (nv,) [N m] held."""

    @property
    @abstractmethod
    def q(self) -> np.ndarray:
        """Joint configuration (nq,) (the world's own array: copy before keeping it)."""

    @property
    @abstractmethod
    def v(self) -> np.ndarray:
        """Joint velocities (nv,) (the world's own array: copy before keeping it)."""

    @property
    @abstractmethod
    def p_tcp_in_world(self) -> np.ndarray:
        """The contact frame's TRUE position (3,) [m]."""

    @property
    @abstractmethod
    def at_stop(self) -> bool:
        """Whether a bounded joint ended the last step on (or past) an end of its range."""

    @abstractmethod
    def true_state(self) -> AxisState:
        """The TRUE penetration [m], its rate [m/s] and the normal contact force [N] (<= 0)."""

    @abstractmethod
    def contact_force_in_world(self) -> np.ndarray:
        """The TRUE contact force of the surface on the tool, world axes (3,) [N]."""


class JointStops:
    """Perfectly inelastic end stops on the bounded joints of a model.

    A joint past its range is put back on it and its velocity into the stop removed. Continuous
    joints (``(cos, sin)`` pairs) have no stop.

    Args:
        model: the arm's model.
    """

    def __init__(self, model: pin.Model) -> None:
        self.q_lower = np.array(model.lowerPositionLimit, dtype=float)  # [rad or m] (nq,)
        self.q_upper = np.array(model.upperPositionLimit, dtype=float)
        bounded = [j for j in range(1, model.njoints) if not is_continuous(model, j)]
        self._iq = np.array([model.joints[j].idx_q for j in bounded], dtype=int)
        self._iv = np.array([model.joints[j].idx_v for j in bounded], dtype=int)
        # every coordinate is a bounded joint's own (nq = nv): the whole vectors at once
        self._whole = model.nq == model.nv and len(bounded) == model.nv
        self._lo, self._hi = self.q_lower[self._iq], self.q_upper[self._iq]

    def apply(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(q, v)`` with the stops applied, and whether any joint is on a stop."""
        if self._whole:
            low, high = q < self.q_lower, q > self.q_upper
            if not (np.count_nonzero(low) or np.count_nonzero(high)):
                return q, v, False
            q = np.clip(q, self.q_lower, self.q_upper)
            v = np.where((low & (v < 0.0)) | (high & (v > 0.0)), 0.0, v)
            return q, v, True
        qb = q[self._iq]
        low, high = qb < self._lo, qb > self._hi
        if not (np.count_nonzero(low) or np.count_nonzero(high)):
            return q, v, False
        q, v = q.copy(), v.copy()
        q[self._iq] = np.clip(qb, self._lo, self._hi)
        vb = v[self._iv]
        v[self._iv] = np.where((low & (vb < 0.0)) | (high & (vb > 0.0)), 0.0, vb)
        return q, v, True


class PinocchioArmWorld(ArmWorld):
    """The project's own arm physics: ABA, joint friction, end stops, a point contact on a plane.

    See the module docstring for the equations. The plane has outward unit normal ``n`` and
    ``n . p_surface = n_dot_p_surface``; the penetration of the TCP is ``x = n_dot_p_surface -
    n . p_tcp`` and ``xdot = -(J_lin^T n) . v``.

    Args:
        model: the TRUE model (not copied: the world reads it).
        frame_id: the contact frame (the TCP).
        law: the TRUE contact law.
        normal_in_world: the plane's outward unit normal (3,).
        n_dot_p_surface: ``n . p`` of the plane's points [m].
        dt: control period [s].
        substeps: integration substeps per control period (>= 1).
        viscous_friction: joint viscous friction [N m s/rad].
        coulomb_friction: joint Coulomb friction [N m].
    """

    def __init__(self, model: pin.Model, frame_id: int, law: ContactModel,
                 normal_in_world: np.ndarray, n_dot_p_surface: float, *, dt: float,
                 substeps: int = 1, viscous_friction: float = 0.0,
                 coulomb_friction: float = 0.0) -> None:
        if substeps < 1 or not dt > 0.0:
            raise ValueError(f"need dt > 0 and substeps >= 1, got {dt}, {substeps}")
        self._model = model
        self._data = model.createData()
        self._fid = int(frame_id)
        self._law = law
        self._normal_in_world = np.asarray(normal_in_world, dtype=float)
        self._n6 = np.concatenate([self._normal_in_world, np.zeros(3)])  # n6 @ J = n^T J_lin
        self._n_dot_p_true = float(n_dot_p_surface)  # [m]
        self.dt = dt
        self._substeps = int(substeps)
        self._dt_sub = dt / substeps  # [s]
        self._viscous = viscous_friction  # [N m s/rad]
        self._coulomb = coulomb_friction  # [N m]
        self.stops = JointStops(model)
        self._at_stop = False
        self.reset(pin.neutral(model), np.zeros(model.nv))

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state and evaluate the contact (copies of ``q`` and ``v`` are kept)."""
        self._q = np.array(q, dtype=float)
        self._v = np.array(v, dtype=float)
        self._at_stop = False
        self._kinematics()

    def step(self, tau: np.ndarray) -> None:
        """Advance one control period with ``tau`` (nv,) [N m] held over the substeps."""
        model, data, h = self._model, self._data, self._dt_sub
        at_stop = False
        for _ in range(self._substeps):
            v = self._v
            tau_total = tau - self._f_c * self._jn  # a new array: the in-place terms are ours
            if self._viscous:
                tau_total -= self._viscous * v
            if self._coulomb:
                tau_total -= self._coulomb * np.tanh(v / COULOMB_VELOCITY)
            a = pin.aba(model, data, self._q, v, tau_total)
            self._v = v + h * a
            self._q = pin.integrate(model, self._q, h * self._v)
            self._q, self._v, at_stop = self.stops.apply(self._q, self._v)
            self._kinematics()
        self._at_stop = at_stop

    @property
    def q(self) -> np.ndarray:
        """Joint configuration (nq,)."""
        return self._q

    @property
    def v(self) -> np.ndarray:
        """Joint velocities (nv,)."""
        return self._v

    @property
    def p_tcp_in_world(self) -> np.ndarray:
        """The TCP's position (3,) [m]."""
        return self._p_tcp_in_world

    @property
    def at_stop(self) -> bool:
        """A bounded joint ended the last substep on a stop."""
        return self._at_stop

    def true_state(self) -> AxisState:
        """Penetration, rate and the contact law's force."""
        return AxisState(self._x, self._xdot, self._f_c)

    def contact_force_in_world(self) -> np.ndarray:
        """``-f_c n`` (3,) [N]."""
        return -self._f_c * self._normal_in_world

    def _kinematics(self) -> None:
        """TCP position, penetration, rate and contact force of the state."""
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, self._q)
        jac = pin.getFrameJacobian(model, data, self._fid, LWA)  # also updates oMf[fid]
        self._jn = self._n6 @ jac  # J_lin^T n, (nv,)
        self._p_tcp_in_world = data.oMf[self._fid].translation.copy()
        self._x = self._n_dot_p_true - float(self._normal_in_world @ self._p_tcp_in_world)
        self._xdot = -float(self._jn @ self._v)
        self._f_c = self._law.force(self._x, self._xdot)
