"""The arm's force controller below the safety filter: the outer loop and the inverse dynamics.

Outer loop (eq. 40 with ``m = m_d``): the commanded normal force ``u`` [N] (``> 0`` pushes into
the surface) and the measured contact force ``f_meas`` (``< 0`` pressing) give the penetration
acceleration ``y = (u + f_meas) / m_d``.

Inner loop, on the CONTROLLER's model of the arm (a perturbed copy: the model error ``w_r``) at
the MEASURED ``q, v``: a 6-D task acceleration of the task frame in LOCAL_WORLD_ALIGNED

    ``a_lin = -(y + c) n + P_t (kp (p_ref - p) + kd (v_ref - v_lin))``,   ``P_t = I - n n^T``,
    ``a_ang = kp log3(R_ref R^T) - kd omega``,

(``n`` the outward unit normal, ``c`` a curvature term of the task, 0 on a plane), a posture
``qdd_0 = kp_posture (q0 (-) q) - kd_posture v`` (Pinocchio's ``difference`` when the arm has
continuous joints) projected into the task's null space,

    ``qdd_cmd = qdd_0 + J^T (J J^T + lambda^2 I)^-1 (a_task - Jdot v - J qdd_0)``,
    ``tau = M_hat qdd_cmd + h_hat - J_lin^T F_hat``,   ``F_hat = -f_meas n``,

(``M_hat qdd + h_hat`` by RNEA). With zero model error and noise the penetration acceleration
is exactly ``y``. Clipping ``tau`` to the effort limits is the actuators' business (the plant's).

The task (``n``, ``p_ref``, ``R_ref``, ``v_ref``, ``c``) is fixed on a plane
(:class:`~robot_safety.plants.arm.ArmPlant`: the start pose held on the 5 other axes) and is
updated every period by :meth:`ArmController.set_task` when the tool moves along a path on a
curved or edged part (:mod:`robot_safety.plants.mujoco`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Tikhonov term lambda^2 of the damped task solve ``(J J^T + lambda^2 I)`` [mixed m^2, rad^2].
#: At the default posture sigma_min(J)^2 ~ 0.04, so the task is realised to ~2.5e-7 relative.
JACOBIAN_DAMPING: float = 1e-8


class ArmController:
    """Operational-space force control of an arm's task frame along a contact normal.

    Call :meth:`observe` with each period's measured joints, then :meth:`torque` with the
    filter's command.

    Args:
        model: the controller's model of the arm (not copied).
        frame_id: the task frame (the TCP, or a point of the tool such as a ball tip's centre).
        axis_mass: the outer loop's axis mass ``m_d`` [kg].
        kp_pose: task stiffness of the 5 axes other than the normal [1/s^2].
        kd_pose: task damping [1/s].
        kp_posture: null-space posture stiffness [1/s^2].
        kd_posture: null-space posture damping [1/s].
        q_posture: the null-space posture (nq,).
        normal_in_world: the contact's outward unit normal (3,).
        p_ref_in_world: the task frame's reference position (3,) [m] (its tangential part is
            tracked).
        R_ref_in_world: the task frame's reference orientation (3, 3).

    Raises:
        ValueError: a non-positive axis mass or a posture of the wrong size.
    """

    def __init__(self, model: pin.Model, frame_id: int, *, axis_mass: float, kp_pose: float,
                 kd_pose: float, kp_posture: float, kd_posture: float, q_posture: np.ndarray,
                 normal_in_world: np.ndarray, p_ref_in_world: np.ndarray,
                 R_ref_in_world: np.ndarray) -> None:
        if not axis_mass > 0.0:
            raise ValueError(f"axis_mass must be > 0, got {axis_mass}")
        q_posture = np.asarray(q_posture, dtype=float)
        if q_posture.shape != (model.nq,):
            raise ValueError(f"q_posture must have shape ({model.nq},), got {q_posture.shape}")
        self.model = model
        self.data = model.createData()
        self.frame_id = int(frame_id)
        self.axis_mass = float(axis_mass)
        self.kp_pose, self.kd_pose = float(kp_pose), float(kd_pose)
        self.kp_posture, self.kd_posture = float(kp_posture), float(kd_posture)
        nv = int(model.nv)
        self._nv = nv
        self._q_posture = q_posture.copy()
        self._damping_6 = JACOBIAN_DAMPING * np.eye(6)
        self._jjt = np.empty((6, 6))  # J J^T + lambda^2 I, factored in place each step
        self._jjt_diag = self._jjt.reshape(-1)[::7]  # a view of its diagonal
        self._zeros_nv = np.zeros(nv)
        self._eye3 = np.eye(3)
        self._n6 = np.zeros(6)
        self._tracking = False
        self._pd_ref = np.zeros(3)
        # g = pd_ref - K [p, v_lin] of the tracking mode
        self._K_track = np.hstack([self.kp_pose * np.eye(3), self.kd_pose * np.eye(3)])
        # the task acceleration as one product: a_task = A [p_hat, twist_hat, y, 1, e_R] with
        # e_R the orientation error, and (nq = nv) the posture's qdd_0 = B [q_m, v_m] + c
        self._A_task = np.zeros((6, 14))
        self._A_task[3:, 6:9] = -self.kd_pose * np.eye(3)
        self._A_task[3:, 11:14] = self.kp_pose * np.eye(3)
        self._z_task = np.zeros(14)
        self._z_task[10] = 1.0
        self._same = model.nq == model.nv
        self._B_posture = np.hstack([-self.kp_posture * np.eye(nv),
                                     -self.kd_posture * np.eye(nv)]) if self._same else None
        self._c_posture = self.kp_posture * self._q_posture
        self.curvature = 0.0  # c of the task [m/s^2]
        self.axis_gain = 1.0  # G of the force axis (track)
        self.projection = 1.0  # gamma of the reading (track)
        self.guards: tuple[tuple[float, np.ndarray], ...] = ()
        self.guarded = False  # a guard acted in the last torque()
        #: what moved the task frame beyond the commanded acceleration (friction, the contact's
        #: tangential force), estimated by the plant [m/s^2]; the guards count it
        self.disturbance = np.zeros(3)
        #: the guards' approach speed v_a [m/s], rate k [1/s] and gap tolerance g_0 [m]
        self.approach_speed, self.guard_rate, self.guard_tolerance = 0.001, 20.0, 0.0
        self.set_task(np.array(normal_in_world, dtype=float), p_ref_in_world,
                      np.array(R_ref_in_world, dtype=float))
        self.a_task = np.zeros(6)
        self.observe(q_posture, np.zeros(nv), np.concatenate([q_posture, np.zeros(nv)]))

    def set_task(self, normal_in_world: np.ndarray, p_ref_in_world: np.ndarray,
                 R_ref_in_world: np.ndarray, v_ref_in_world: np.ndarray | None = None,
                 curvature: float = 0.0) -> None:
        """Set the normal and the reference of the 5 other axes.

        Args:
            normal_in_world: the contact's outward unit normal (3,) (kept, not copied).
            p_ref_in_world: reference position of the task frame (3,) [m].
            R_ref_in_world: reference orientation (3, 3) (kept, not copied).
            v_ref_in_world: reference velocity (3,) [m/s] (``None``: at rest).
            curvature: ``c = ndot . v`` of the path [m/s^2]: what the normal's turning adds to
                the penetration acceleration (0 on a plane).
        """
        n = np.asarray(normal_in_world, dtype=float)
        kp, kd = self.kp_pose, self.kd_pose
        p_tangent = self._eye3 - n[:, None] * n
        A = self._A_task
        np.multiply(p_tangent, -kp, out=A[:3, 0:3])
        np.multiply(p_tangent, -kd, out=A[:3, 3:6])
        np.negative(n, out=A[:3, 9])
        A[:3, 10] = kp * (p_tangent @ np.asarray(p_ref_in_world, dtype=float))
        if v_ref_in_world is not None:
            A[:3, 10] += kd * (p_tangent @ np.asarray(v_ref_in_world, dtype=float))
        self.normal_in_world = n
        self._n6[:3] = n  # n6 @ J = n^T J_lin
        self._tracking = False
        self.R_ref_in_world = R_ref_in_world
        self.curvature = float(curvature)

    def track(self, normal_in_world: np.ndarray, pd_ref_in_world: np.ndarray,
              R_ref_in_world: np.ndarray, curvature: float = 0.0, gain: float = 1.0,
              projection: float = 1.0,
              guards: tuple[tuple[float, np.ndarray], ...] = ()) -> None:
        """Follow a moving reference: this period's normal and reference of the 5 other axes.

        The same task as :meth:`set_task` with ``v_ref``, in fewer operations (the normal
        changes every period): ``a_lin = g - (n . g + (y + c) / G) n`` with
        ``g = kp (p_ref - p) + kd (v_ref - v_lin)``, then the guards (:meth:`torque`).

        Args:
            normal_in_world: the contact's outward unit normal (3,) (kept, not copied): the
                force axis ``u`` of several parts (:func:`~robot_safety.workpiece.contact_axis`).
            pd_ref_in_world: ``kp p_ref + kd v_ref`` (3,) [m/s^2] of the reference position
                [m] and velocity [m/s].
            R_ref_in_world: reference orientation (3, 3) (kept, not copied).
            curvature: ``c`` [m/s^2]: what the axis's turning adds to the penetration's
                acceleration.
            gain: ``G``: the penetration's rate per unit of speed along ``-n`` (1 on one part).
            projection: ``gamma``: the reading ``f_meas`` is the force along ``n`` divided by
                it; the force fed forward along ``n`` is ``gamma f_meas``.
            guards: ``(gap [m], normal)`` of the parts the tool does not touch: the tangential
                task never runs into one faster than :attr:`approach_speed` plus
                :attr:`guard_rate` times its gap beyond :attr:`guard_tolerance`.
        """
        if not self._tracking:
            self._A_task[:3] = 0.0
            self._tracking = True
        self.normal_in_world = normal_in_world
        self._n6[:3] = normal_in_world
        self._pd_ref = pd_ref_in_world
        self.R_ref_in_world = R_ref_in_world
        self.curvature = float(curvature)
        self.axis_gain = float(gain)
        self.projection = float(projection)
        self.guards = guards

    def observe(self, q_m: np.ndarray, v_m: np.ndarray, z_m: np.ndarray) -> None:
        """The task frame's kinematics on the controller's model at the measured joints.

        Args:
            q_m: measured configuration (nq,).
            v_m: measured velocities (nv,).
            z_m: ``[q_m, v_m]`` (nq + nv,) (the array ``q_m`` and ``v_m`` are views of).
        """
        model, data, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(model, data, q_m, v_m, self._zeros_nv)  # a = drift (qdd = 0)
        pin.computeJointJacobians(model, data)
        self.jac = pin.getFrameJacobian(model, data, fid, LWA)
        self.drift = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        self.twist = pin.getFrameVelocity(model, data, fid, LWA).vector
        oMf = data.oMf[fid]
        self.p_in_world = oMf.translation.copy()
        self.R_in_world = oMf.rotation.copy()
        self._q_m, self._v_m, self._z_m = q_m, v_m, z_m

    def normal_rate(self) -> float:
        """``-(n . v_lin)``: the penetration rate of a flat contact at the observed state."""
        return -float(self._n6.dot(self.twist))

    def normal_acceleration(self, u: float, f_meas: float) -> float:
        """The outer loop's ``y = (u + f_meas) / m_d`` [m/s^2] (eq. 40)."""
        return (u + f_meas) / self.axis_mass

    def torque(self, u: float, f_meas: float) -> np.ndarray:
        """Inverse-dynamics torque (nv,) [N m] realising the outer loop's ``y`` for ``u`` [N].

        Also keeps the commanded task acceleration in :attr:`a_task` (6,).
        """
        y = self.normal_acceleration(u, f_meas)
        if self.curvature:
            y += self.curvature
        z = self._z_task
        z[0:3] = self.p_in_world
        z[3:9] = self.twist
        z[9] = y
        z[11:14] = pin.log3(self.R_ref_in_world.dot(self.R_in_world.T))  # orientation error
        a_task = self._A_task.dot(z)  # P_t (kp (p_ref - p) - kd v) - y n, -kd omega + kp e_R
        if self._tracking:  # the linear rows: g - (n . g + y / G) n, then the guards
            g = self._pd_ref - self._K_track.dot(z[0:6])
            n = self.normal_in_world
            a_lin = g - (float(n.dot(g)) + y / self.axis_gain) * n
            self.guarded = self._guard(a_lin, n) if self.guards else False
            a_task[:3] = a_lin
        self.a_task = a_task
        jac = self.jac
        qdd_posture = self.posture_acceleration()
        rhs = a_task - self.drift - jac.dot(qdd_posture)
        qdd = qdd_posture + jac.T.dot(self._task_solve(jac, rhs))
        tau = pin.rnea(self.model, self.data, self._q_m, self._v_m, qdd)
        tau += self.projection * f_meas * self._n6.dot(jac)  # + J_lin^T (-F_hat)
        return np.asarray(tau)

    def admitted_speed(self, gap: float) -> float:
        """The fastest approach into a part at ``gap`` [m] the guards admit [m/s].

        ``v_a + k max(g - g_0, 0)``: the feed rate's and the task guard's.
        """
        return self.approach_speed + self.guard_rate * max(gap - self.guard_tolerance, 0.0)

    def _guard(self, a_lin: np.ndarray, n: np.ndarray) -> bool:
        """Keep the tool from running into a part it does not touch; True if a guard acted.

        For a part at gap ``g = d - r`` with normal ``m``, ``gdot = m . v`` and ``gddot ~ m . a``:
        ``h = v_a + k max(g - g_0, 0) + m . v >= 0`` (the approach rate at most ``v_a`` plus
        ``k`` per metre of gap beyond the tolerance ``g_0``) is kept by ``m . a >= -2 k h - k
        m . v`` beyond ``g_0`` and ``m . a >= -2 k h`` within it (``hdot >= -2 k h``), the
        missing acceleration added along the part of ``m`` normal to the force axis ``n``
        (``a_lin`` in place): the force axis stays the filter's. The acceleration is the
        realised one, ``a_lin`` plus :attr:`disturbance` (friction would otherwise stall the
        tool at a gap). A part whose normal lies within 18 deg of ``n`` is left to it.
        """
        v = self.twist[:3]
        k, acted = self.guard_rate, False
        a_real = a_lin + self.disturbance
        for gap, m in self.guards:
            rate = float(m.dot(v))
            h = self.admitted_speed(gap) + rate
            bound = -2.0 * k * h
            if gap > self.guard_tolerance:  # beyond the tolerance the gap closes too
                bound -= k * rate
            short = bound - float(m.dot(a_real))
            if short > 0.0:
                pm = m - float(m.dot(n)) * n
                q = float(pm.dot(pm))
                if q > 0.1:
                    a_lin += (short / q) * pm
                    a_real = a_lin + self.disturbance
                    acted = True
        return acted

    def posture_acceleration(self) -> np.ndarray:
        """``qdd_0 = kp_posture (q0 (-) q_m) - kd_posture v_m`` (nv,) at the observed state.

        ``q0 (-) q_m`` is ``pin.difference(q_m, q0)``: a continuous joint's shortest turn.
        """
        if self._B_posture is not None:
            return np.asarray(self._B_posture.dot(self._z_m) + self._c_posture)
        return np.asarray(self.kp_posture * pin.difference(self.model, self._q_m,
                                                           self._q_posture)
                          - self.kd_posture * self._v_m)

    def _task_solve(self, jac: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """``(J J^T + lambda^2 I)^-1 rhs`` by Cholesky (LAPACK ``dposv``) in a kept buffer."""
        A = np.dot(jac, jac.T, out=self._jjt)
        np.add(self._jjt_diag, JACOBIAN_DAMPING, out=self._jjt_diag)
        _, sol, info = dposv(A, rhs, lower=1, overwrite_a=1)
        if info != 0:  # not positive definite (cannot happen with the damping): LU instead
            return np.linalg.solve(jac @ jac.T + self._damping_6, rhs)
        return np.asarray(sol)
