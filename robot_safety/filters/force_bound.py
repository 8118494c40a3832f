"""GPCBF and GPRaCBF on a certified lower bound of the TRUE contact force (beyond the paper).

``filter.barrier = "force_bound"``. The barrier is ``h_0 = l(x) - f_limit`` with ``l`` the
high-probability lower bound of :mod:`robot_safety.force_bound`; the filter enforces the
exponential CBF ``psi_dot + alpha_2 psi >= 0`` with ``psi = h_0 + h_0' xdot / alpha_1``. Along the
contact axis ``xddot = (u + f_meas) / m + w(s, u)``: the force is measured, and ``w`` is what the
outer loop does not realise (on the arm, the inner loop's model error ``w_r``), learned by an
ADP-kernel GP (Def. 3.1) so that the constraint is one second-order cone::

    h_0' xdot + h_0'' xdot^2 / alpha_1 + (h_0' / alpha_1) ((u + f_meas) / m + mu_w(s, u))
        - (|h_0'| / alpha_1) beta_w sigma_w(s, u) + alpha_2 psi >= 0

GPCBF keeps the trend at the model ``theta_0``. GPRaCBF adapts it within the prior box
``Theta``: after every episode ``theta_hat`` is the maximum-likelihood Kelvin-Voigt trend
within ``Theta`` (generalised least squares under the GP's covariance, fitted jointly with the
amplitudes), and the GP learns what the adapted trend leaves (the parametric part taken by
adaptation, the rest by the GP: Remark 4.1's split, with ``Theta`` as the robust prior). Both
learn episodically; an episode stops when the force sensor contradicts the bound (before the
TRUE force can cross the limit).
"""

from __future__ import annotations

import copy
import logging
import math

import numpy as np

from robot_safety.config import ForceBoundConfig
from robot_safety.filters.base import FilterOutput, SafetyFilter, StepRecord
from robot_safety.filters.windows import held_mean, trapezoid_mean
from robot_safety.force_bound import ForceLowerBound, HOCBFTerms, static_values
from robot_safety.gp import ADPGaussianProcess
from robot_safety.gp.varying import FitGrid, StiffnessSlice, VaryingCoefficientGP
from robot_safety.plants.base import AxisState
from robot_safety.solvers import ScalarSafetyProblem, SolverFn, make_solver
from robot_safety.solvers.problem import finalize

log = logging.getLogger(__name__)

#: Amplitude factors of the acceleration GP's likelihood grid (relative to its prior).
ACCEL_AMPLITUDE_FACTORS: np.ndarray = np.geomspace(0.1, 10.0, 9)


#: Half width [steps] of the neighbourhood whose mean state ranks the force samples.
SELECTION_HALF_WINDOW: int = 5


def neighbour_mean(S: np.ndarray, half: int) -> np.ndarray:
    """Mean of each row's neighbours within ``half`` steps, the row itself excluded (M, d).

    With white sensor noise this is independent of the row's own noise (and, the window being
    centred, exact for a state moving linearly).
    """
    S = np.asarray(S, dtype=float)
    n = len(S)
    csum = np.vstack([np.zeros((1, S.shape[1])), np.cumsum(S, axis=0)])
    idx = np.arange(n)
    lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, n)
    count = (hi - lo - 1).astype(float)
    total = csum[hi] - csum[lo] - S
    out = S.copy()
    ok = count > 0
    out[ok] = total[ok] / count[ok, None]
    return out


class ForceBoundFilter(SafetyFilter):
    """Exponential CBF on the force lower bound with the acceleration-residual cone.

    Args:
        f_limit: force limit [N] (negative).
        mass: outer-loop axis mass ``m`` [kg].
        theta0: model parameters ``[k, b]``, shape (2,).
        cfg: the ``force_bound`` section.
        u_min: input lower bound [N].
        u_max: input upper bound [N].
        solver: backend name (see :func:`robot_safety.solvers.make_solver`).
        theta_box: ``(theta_min, theta_max)`` to adapt the trend within (GPRaCBF), or None to
            keep it at ``theta0`` (GPCBF).
        axis_noise_std: noise of the measured penetration [m] and rate [m/s]. The barrier is
            evaluated ``beta`` of these below the measurement (``h_0 - beta sigma_x |h_0'|``,
            ``psi - beta sigma_xdot |h_0'| / alpha_1``), and the force samples carry their
            effect as per-sample noise.
        force_noise_std: the force sensor's noise [N]; the residual GP's sample noise is at
            least this (``max(force_bound.noise_std, force_noise_std)``).
    """

    is_socp = True
    has_gp = True
    learns = True
    barrier_name = "force_bound"

    def __init__(self, f_limit: float, mass: float, theta0: np.ndarray, cfg: ForceBoundConfig,
                 u_min: float, u_max: float, solver: str = "auto",
                 theta_box: tuple[np.ndarray, np.ndarray] | None = None,
                 axis_noise_std: tuple[float, float] = (0.0, 0.0),
                 force_noise_std: float = 0.0) -> None:
        super().__init__(None, theta0)
        self.sigma_x, self.sigma_v = float(axis_noise_std[0]), float(axis_noise_std[1])
        if not (self.sigma_x >= 0.0 and self.sigma_v >= 0.0):
            raise ValueError(f"axis_noise_std must be >= 0, got {axis_noise_std}")
        if not f_limit < 0.0 or not mass > 0.0:
            raise ValueError(f"need f_limit < 0 and mass > 0, got {f_limit}, {mass}")
        self.f_limit, self.mass, self.cfg = float(f_limit), float(mass), cfg
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.alpha1, self.alpha2 = cfg.alpha1, cfg.alpha2
        self._solve: SolverFn = make_solver(solver, True)
        self.theta_box = theta_box
        self.adaptive = theta_box is not None
        self.force_amplitudes = (cfg.amplitude[0], cfg.amplitude[1])
        self.accel_amplitudes = (cfg.accel_amplitude[0], cfg.accel_amplitude[1])
        self.force_gp = VaryingCoefficientGP(np.array(cfg.length_scales), self.force_amplitudes,
                                             max(cfg.noise_std, float(force_noise_std)))
        self.bound = ForceLowerBound(self.theta0, self.force_gp, cfg.beta, cfg.stiffness_floor)
        self.accel_gp = ADPGaussianProcess(np.array(cfg.accel_length_scales),
                                           self.accel_amplitudes, cfg.accel_noise_std)
        # the GP's raw force samples (targets follow the trend)
        self._force_S = np.zeros((0, 2))
        self._force_F = np.zeros(0)
        self.learning_status = "learning"
        self._previous: ForceLowerBound | None = None  # the bound before the last learning

    @property
    def theta_hat(self) -> np.ndarray:
        """The trend ``[k, b]`` (adapted between episodes by GPRaCBF)."""
        return self.bound.theta

    # -- one step -------------------------------------------------------------------------
    def choose_alpha1(self) -> float:
        """``alpha_1`` for the next episode: as fast as the damping assumption allows.

        The guarantee needs the surface's damping ``b <= |h_0'(x)| / alpha_1``; with the
        assumed bound ``force_bound.damping_bound`` the largest admissible gain is the bound's
        smallest slope over the penetrations in play (up to three times the limit force under the
        prior stiffness, or 1.2 times the deepest sample) divided by it, clipped to
        ``[alpha1, alpha1_max]``. A stiff surface then gets a fast gain: the force margin that an
        acceleration uncertainty costs in equilibrium, ``|h_0'| beta_w sigma_w / (alpha_1
        alpha_2)``, would otherwise grow with the stiffness.
        """
        cfg = self.cfg
        kappa0 = self.bound.static(0.0).kappa
        x_max = 3.0 * abs(self.f_limit) / max(kappa0, 1e-9)
        if len(self._force_F):
            x_max = max(x_max, 1.2 * float(np.max(self._force_S[:, 0])))
        slopes = [abs(self.bound.static(float(x)).dl) for x in np.linspace(0.0, x_max, 41)]
        return float(np.clip(min(slopes) / cfg.damping_bound, cfg.alpha1, cfg.alpha1_max))

    def reset_episode(self) -> None:
        """Choose the episode's ``alpha_1`` (the bound is fixed within an episode)."""
        self.alpha1 = self.choose_alpha1()

    def terms(self, meas: AxisState, sl: StiffnessSlice | None = None) -> HOCBFTerms:
        """``h_0``, its derivatives and ``psi`` at the measured state, robust to its noise.

        ``sl``: the force GP's stiffness slice at ``max(x, 0)`` if already computed.
        """
        kap = self.bound.kappa_terms(meas.x, sl)
        return HOCBFTerms(*self._terms(meas.x, meas.xdot, *kap))

    def _terms(self, x: float, v: float, kap: float, dkap: float, ddkap: float,
               ) -> tuple[float, float, float, float]:
        """:meth:`terms` in floats from ``kappa`` and its derivatives: ``(h0, h0', h0'', psi)``."""
        value, dl, ddl, _ = static_values(x, kap, dkap, ddkap)
        h0 = value - self.f_limit
        psi = h0 + dl * v / self.alpha1
        if self.sigma_x == 0.0 and self.sigma_v == 0.0:
            return h0, dl, ddl, psi
        slope = abs(dl)
        beta = self.cfg.beta
        dx = beta * self.sigma_x * slope
        return h0 - dx, dl, ddl, psi - dx - beta * self.sigma_v * slope / self.alpha1

    def build(self, meas: AxisState, u_nom: float, sl: StiffnessSlice | None = None,
              ) -> tuple[ScalarSafetyProblem, HOCBFTerms]:
        """The step's SOCP and the barrier terms it was built from.

        ``sl`` as in :meth:`terms`.
        """
        t = self._terms(meas.x, meas.xdot, *self.bound.kappa_terms(meas.x, sl))
        return self._problem(meas, u_nom, t), HOCBFTerms(*t)

    def _problem(self, meas: AxisState, u_nom: float,
                 t: tuple[float, float, float, float]) -> ScalarSafetyProblem:
        """The SOCP from the barrier terms ``(h0, h0', h0'', psi)`` (see the module docstring)."""
        _, dh0, ddh0, psi = t
        v, f, mass, alpha1, alpha2 = meas.xdot, meas.f, self.mass, self.alpha1, self.alpha2
        g = dh0 / alpha1
        m0, m1, r00, r01, r11 = self.accel_gp.predict_values(meas.x, v)
        a = dh0 * v + ddh0 * v * v / alpha1 + g * (f / mass + m0) + alpha2 * psi
        gain = 1.0 / mass + m1
        # velocity barrier xdot <= max_speed (gain alpha2) on the mean acceleration model: an
        # upper input bound. Bounded speed keeps the curvature term h_0'' xdot^2 / alpha_1 within
        # the input's reach where the learned bound bends (at the edge of the data).
        u_hi = self.u_max
        if gain > 0.0:
            u_cap = (alpha2 * (self.cfg.max_speed - v) - f / mass - m0) / gain
            u_hi = min(u_hi, max(u_cap, self.u_min))
        ag = abs(g)
        return ScalarSafetyProblem.cone(u_nom, a, g * gain, self.u_min, u_hi, self.cfg.accel_beta,
                                        ag * r00, ag * r01, 0.0, ag * r11)

    def filter(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Build and solve; never raises on solver trouble (fallback, counted by the loop)."""
        x = meas.x
        m0, m1, m2, v0, v1, v2, mu, sd = self.force_gp.query_values(x, meas.xdot)
        t = self._terms(x, meas.xdot, *self.bound.kappa_values(m0, m1, m2, v0, v1, v2))
        prob = self._problem(meas, u_nom, t)
        try:
            sol = self._solve(prob)
        except Exception as exc:  # a backend failure must not stop the robot: fall back
            log.warning("%s: solver failed (%s); applying the fallback input", self.name, exc)
            sol = finalize(prob, None, f"solver error: {type(exc).__name__}", "error", 0.0)
        f_bound = self.bound.at_state(x, meas.xdot, mu, sd) \
            - self.cfg.beta * self.sigma_x * abs(t[1])
        return FilterOutput(u=sol.u, feasible=sol.feasible, h=t[0],
                            constraint=sol.constraint, gp_mu=mu, gp_sigma=sd,
                            status=sol.status, f_bound=f_bound)

    # -- learning -------------------------------------------------------------------------
    def learning_exhausted(self) -> bool:
        """The force GP is full (``force_bound.max_points``)."""
        return self.learning_status != "learning"

    def learning_converged(self, records: list[StepRecord]) -> bool:
        """Whether learning is done after the complete episode ``records``.

        Done when the data added before that episode moved the bound, over the episode's own
        contact states, by less than ``converge_tol`` on average — or when no data can be added.
        """
        if self.learning_status != "learning":
            return True
        if self._previous is None:
            return False
        x = np.array([r.s_meas[0] for r in records])
        x = x[x > 0.0][:: self.cfg.candidate_stride]
        if len(x) == 0:
            return True
        moved = self._static_bound_at(x) - self._static_bound_at(x, self._previous)
        return float(np.mean(np.abs(moved))) < self.cfg.converge_tol

    def load_data(self, S: np.ndarray, F: np.ndarray, S_accel: np.ndarray, U_accel: np.ndarray,
                  W_accel: np.ndarray) -> None:
        """Replace both GPs' data (e.g. from an earlier session or a benchmark).

        Args:
            S: force samples' states ``[x, xdot]``, shape (N, 2).
            F: measured forces [N], shape (N,).
            S_accel: acceleration windows' mean states, shape (M, 2).
            U_accel: their mean inputs [N], shape (M,).
            W_accel: their acceleration residuals [m/s^2], shape (M,).
        """
        self._force_S = np.asarray(S, dtype=float).reshape(-1, 2)
        self._force_F = np.asarray(F, dtype=float).reshape(-1)
        self._set_force_data()
        self.accel_gp.set_data(S_accel, U_accel, W_accel)

    def _set_force_data(self) -> None:
        """Refactor the force GP on its samples, with the state noise as per-sample noise."""
        S, F = self._force_S, self._force_F
        extra = None
        if (self.sigma_x or self.sigma_v) and len(S):
            # state noise seen through the force law's slope: the data's own least-squares
            # stiffness (never below the trend's), times 1.5 for a stiffening law's local slope
            x = S[:, 0]
            k_ls = float(-(F @ x) / (x @ x)) if float(x @ x) > 0.0 else 0.0
            slope = 1.5 * max(k_ls, float(self.bound.theta[0]))
            extra = np.full(len(F), (slope * self.sigma_x) ** 2
                            + (float(self.bound.theta[1]) * self.sigma_v) ** 2)
        self.force_gp.set_data(S, self.bound.residual_targets(S, F), extra)

    def _static_bound_at(self, x: np.ndarray, bound: ForceLowerBound | None = None) -> np.ndarray:
        """``l(x)`` of ``bound`` (default: the current one) at penetrations ``x``."""
        bound = self.bound if bound is None else bound
        return bound.static_value_at(x)

    def end_episode(self, records: list[StepRecord], dt: float, rng: np.random.Generator,
                    ) -> dict[str, object]:
        """Add the episode's most informative force and acceleration samples; refit.

        Force samples: measured ``(x, xdot, f)`` in contact every ``candidate_stride`` steps,
        chosen greedily by the residual GP's posterior variance (the budget goes where the bound
        is widest). Acceleration samples: windows of ``accel_window`` steps, ``(xdot[k+W] -
        xdot[k]) / (W dt) - mean((u + f_meas) / m)``, at the window-mean state and input.
        """
        cfg = self.cfg
        stride = cfg.candidate_stride
        S_all = np.array([r.s_meas for r in records]).reshape(-1, 2)
        F_all = np.array([r.f_meas for r in records])
        U_all = np.array([r.u for r in records])
        contact = np.flatnonzero(S_all[:, 0] > 0.0)[::stride]
        x_probe = S_all[contact, 0]
        before = self._static_bound_at(x_probe) if len(x_probe) else np.zeros(0)
        self._previous = copy.deepcopy(self.bound)

        room = cfg.max_points - self.force_gp.n_points
        cand_S, cand_F = S_all[contact], F_all[contact]
        self._set_force_data()
        # select by the variance at the neighbours' mean state, not at the sample's own noisy
        # state: picking the widest-bound samples by their measured penetration would pick
        # those whose noise pushed it up, and teach the GP an optimistic force
        chosen = self.force_gp.greedy_select(neighbour_mean(S_all, SELECTION_HALF_WINDOW)[
            contact], min(cfg.points_per_episode, room))
        self._force_S = np.vstack([self._force_S, cand_S[chosen]])
        self._force_F = np.concatenate([self._force_F, cand_F[chosen]])
        self._set_force_data()
        if cfg.fit_amplitude or self.theta_box is not None:
            # hyper-parameters (and, GPRaCBF, the trend within Theta) by likelihood
            grid = FitGrid() if cfg.fit_amplitude else FitGrid((1.0,), (1.0,), (1.0,))
            self.bound.theta = self.force_gp.fit(
                self._force_F, self.force_amplitudes, np.array(cfg.length_scales), grid,
                self.bound.theta, self.theta_box)

        accel_added = self._learn_accel(S_all, F_all, U_all, dt)
        after = self._static_bound_at(x_probe) if len(x_probe) else np.zeros(0)
        # how far this episode's data moved the bound over its own contact states (none: inf)
        change = float(np.mean(np.abs(after - before))) if len(x_probe) else math.inf
        if self.force_gp.n_points >= cfg.max_points:
            self.learning_status = ("force GP data cap reached (force_bound.max_points): "
                                    "learning ended")
        return {"gp_points_added": len(chosen), "accel_points_added": accel_added,
                "bound_change_N": change,
                "theta_hat": self.bound.theta.tolist(),
                "gp_amplitude_1": self.force_gp.amplitudes[0],
                "gp_amplitude_2": self.force_gp.amplitudes[1],
                "learning_status": self.learning_status}

    def _learn_accel(self, S: np.ndarray, F: np.ndarray, U: np.ndarray, dt: float) -> int:
        cfg = self.cfg
        W = cfg.accel_window
        room = cfg.max_points - self.accel_gp.n_points
        if len(U) <= W or room <= 0:
            return 0
        starts = np.arange(0, len(U) - W, cfg.candidate_stride)
        y_mean = held_mean((U + F) / self.mass, starts, W)  # the commanded acceleration
        U_mean = held_mean(U, starts, W)
        S_mean = trapezoid_mean(S, starts, W)
        a_meas = (S[starts + W, 1] - S[starts, 1]) / (W * dt)
        z = a_meas - y_mean
        chosen = self.accel_gp.greedy_append(S_mean, U_mean, z, min(cfg.points_per_episode,
                                                                     room))
        if cfg.fit_amplitude and chosen:
            self.accel_gp.fit_amplitudes(self.accel_amplitudes, ACCEL_AMPLITUDE_FACTORS)
        return len(chosen)

    # -- outputs --------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        """The static bound over penetration: ``l(x)`` and the residual posterior at rest."""
        x_max = max(0.015, 1.2 * float(np.max(self._force_S[:, 0]))) if len(self._force_F) \
            else 0.015
        x = np.linspace(0.0, x_max, 121)
        S = np.column_stack([x, np.zeros_like(x)])
        mu, sd = self.force_gp.predict_batch(S)
        return {"gp_slice_x": x, "gp_slice_u": np.zeros_like(x), "gp_slice_mu": mu,
                "gp_slice_sigma": sd, "force_bound_x": x,
                "force_bound_static": self._static_bound_at(x)}

    def stats(self) -> dict[str, object]:
        """GP and trend numbers for the summary."""
        return {"barrier": self.barrier_name, "gp_points": self.force_gp.n_points,
                "accel_gp_points": self.accel_gp.n_points, "beta": self.cfg.beta,
                "beta_mode": "constant", "accel_beta": self.cfg.accel_beta,
                "gp_amplitudes": list(self.force_gp.amplitudes),
                "gp_length_scales": self.force_gp.length_scales.tolist(),
                "accel_gp_amplitudes": list(self.accel_gp.amplitudes),
                "theta_hat_final": self.bound.theta.tolist(), "alpha1": self.alpha1,
                "learning_status": self.learning_status}


class ForceBoundGPCBF(ForceBoundFilter):
    """GPCBF on the force bound: the trend fixed at the model ``theta_0``."""

    name = "gpcbf"


class ForceBoundGPRaCBF(ForceBoundFilter):
    """GPRaCBF on the force bound: the trend adapted within ``Theta`` between episodes."""

    name = "gpracbf"
