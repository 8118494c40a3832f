"""GPCBF and GPRaCBF on a certified lower bound of the TRUE contact force (beyond the paper).

``filter.barrier = "force_bound"``. The barrier is ``h_0 = l(x') - f_limit`` with ``l`` the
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
adaptation, the rest by the GP: Remark 4.1's split, with ``Theta`` as the robust prior).

What the guarantee assumes is checked on the running system (docs/method.md §14):

* **where the surface is**: the bound lives on ``x' = x + shift``, ``x`` the penetration of
  the surface the controller believes in. Before any data ``shift`` is
  ``force_bound.surface_uncertainty`` (the surface may be that much closer); afterwards it is
  the contact onset the force samples show, with its uncertainty. A force seen where even
  ``x'`` says free space fails the check;
* **how far the bound is trusted**: at full speed only up to ``force_bound.explore_margin``
  beyond the deepest force sample; past that (and on first contact) a speed envelope brakes
  the tool to ``force_bound.explore_speed``, so that a bound the data then contradict is
  caught before the force can run away; more than ``force_bound.extrapolation_margin`` of
  force past the data the rate is also capped on the force reading, which holds the limit
  whatever the extrapolated bound's value;
* **the damping**: ``alpha_1 <= |h_0'| / b`` with ``b`` the upper confidence estimate of the
  surface's damping from the force samples (``force_bound.damping_bound`` before any);
* **the sensor**: its bias tared in free space at the start of every episode
  (``sensor.tare_steps``), its low-pass and delay applied to the states the force samples
  are paired with (the force of a linear law through a linear filter is the law of the
  filtered state);
* **the bound itself**: the safeguard compares the sensor with it every step
  (:mod:`robot_safety.filters.safeguard`) and takes over when they disagree; where the
  penetration is the noisier reading of the force (a stiff part on an arm's joints), the rate
  in contact is also capped on the force sensor (:meth:`ForceBoundFilter.measured_speed`), so
  that a bound too optimistic at its data's edge cannot carry the tool over the limit; there
  the barrier carries the reading's noise, not the joints' (``force_bound.reading_robust``),
  and the cap stays four measured jitter std-devs of the TRUE force inside the limit.
"""

from __future__ import annotations

import bisect
import copy
import logging
import math
from collections import deque
from dataclasses import dataclass
from types import EllipsisType

import numpy as np

from robot_safety.config import ForceBoundConfig
from robot_safety.filters.base import FilterOutput, SafetyFilter, StepRecord
from robot_safety.filters.safeguard import Mode
from robot_safety.filters.windows import held_mean, trapezoid_mean
from robot_safety.force_bound import ForceLowerBound, HOCBFTerms
from robot_safety.gp import ADPGaussianProcess
from robot_safety.gp.varying import FitGrid, StiffnessSlice, VaryingCoefficientGP
from robot_safety.plants.base import AxisState
from robot_safety.sensors import SensorModel
from robot_safety.solvers import ScalarSafetyProblem, SolverFn, make_solver
from robot_safety.solvers.problem import finalize

log = logging.getLogger(__name__)

#: Amplitude factors of the acceleration GP's likelihood grid (relative to its prior).
ACCEL_AMPLITUDE_FACTORS: np.ndarray = np.geomspace(0.1, 10.0, 9)

#: Half width [steps] of the neighbourhood whose mean state ranks the force samples.
SELECTION_HALF_WINDOW: int = 5

#: Noise std-devs of the force beyond which a sample is surely in contact (the onset's test).
ONSET_SIGMAS: float = 4.0

#: Consecutive samples beyond that level that make an onset (a spike is not one).
ONSET_RUN: int = 5

#: Largest force [N] of the samples the contact onset is fitted on (near the onset).
ONSET_FIT_FORCE: float = 2.0

#: A windowed acceleration residual beyond this many prior std-devs is not learned.
ACCEL_OUTLIER: float = 10.0

#: Smallest input gain of the axis model, as a fraction of ``1 / m``.
MIN_INPUT_GAIN: float = 0.5

#: Onset estimates this many times wider than the sharpest are not taken (the earliest of the
#: others is).
ONSET_SD_RATIO: float = 2.0

#: Factor on the bound's steepest slope that the measured rate cap takes as the force's.
SLOPE_FACTOR: float = 2.0

#: Readings [steps] over which the rate cap measures the TRUE force's own jitter in contact:
#: the spread of the readings beyond the sensor's noise (the loop's response to the
#: joints' velocity noise: ~0.03 N std-dev at the limit of a 1e5 N/m part on the Panda).
JITTER_WINDOW: int = 50

#: The rate cap keeps its fixed point this many jitter std-devs inside the limit (a Gaussian
#: jitter passes it in 3e-5 of the steps).
JITTER_SIGMAS: float = 4.0

#: The tare's noise estimate beyond this many times the declared std-dev fails the check [-].
#: From 50 readings of white noise the estimate's relative std-dev is 0.16 and it exceeds 1.5
#: in 0.16 % of tares, 1.75 and 2 in none of 50,000 simulated ones.
NOISE_TEST_FACTOR: float = 2.0

#: The mode recorded for a step that is no sample of the axis's models (``AxisState.law_sample``
#: False: a bound on several contacts' summed force, or another part within the guards' reach):
#: neither a force nor an acceleration sample is taken from it, nor a window across it.
NOT_A_SAMPLE: int = -1

#: Confidence (std-devs) of the onset's and the damping's estimates.
ESTIMATE_SIGMAS: float = 3.0

#: Rates, geometric from a tenth of ``explore_speed`` to ``max_speed``, at which the damping
#: is read (:meth:`ForceBoundFilter.damping_table`).
RATE_PROBES: int = 5


def sample_mode(mode: int, law_sample: bool) -> int:
    """The mode a step is learned under: its safeguard mode, or :data:`NOT_A_SAMPLE`."""
    return mode if law_sample else NOT_A_SAMPLE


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


def sensed(S: np.ndarray, sensor: SensorModel | None) -> np.ndarray:
    """The rows of ``S`` (N, d) passed through the sensor's dynamics, column by column."""
    if sensor is None or sensor.identity or len(S) == 0:
        return S
    out = np.empty_like(S)
    for j in range(S.shape[1]):
        sensor.reset(float(S[0, j]))
        out[:, j] = [sensor(float(v)) for v in S[:, j]]
    return out


def approach_window(x: np.ndarray, f: np.ndarray, xdot: np.ndarray, usable: np.ndarray,
                    noise_std: float) -> tuple[int, int] | None:
    """The first contact entered from free space: the samples ``first:stop`` of the onset fit.

    A contact is :data:`ONSET_RUN` consecutive samples beyond :data:`ONSET_SIGMAS` noise
    std-devs, entered from as many free samples further out; the window runs while the tool
    presses in and the force is below :data:`ONSET_FIT_FORCE`. None without such an approach.
    """
    level = -ONSET_SIGMAS * max(noise_std, 1e-6)
    pressed = (f < level) & usable
    run = np.convolve(pressed.astype(int), np.ones(ONSET_RUN, dtype=int), mode="valid")
    starts = np.flatnonzero(run == ONSET_RUN)
    if not len(starts):
        return None
    first = int(starts[0])
    # an approach from free space: free samples right before the contact, further out
    before = slice(max(first - ONSET_RUN, 0), first)
    if (first < ONSET_RUN or np.any(f[before] < level) or not np.all(usable[before])
            or not float(np.max(x[before])) <= float(x[first])):
        return None
    stop = first
    while stop < len(f) and pressed[stop] and f[stop] > -ONSET_FIT_FORCE and xdot[stop] > 0.0:
        stop += 1
    return first, stop


def onset_jump(x: np.ndarray, f: np.ndarray, xdot: np.ndarray, usable: np.ndarray,
               noise_std: float, x0: float, sd_x0: float
               ) -> tuple[float, float, float] | None:
    """The damping where contact starts, from the approach's first contact samples.

    On the approach's window (:func:`approach_window`) a damped part's force is ``-(k (x -
    x0) + b xdot)`` with ``x0`` the onset (:func:`contact_onset`): the jump ``b xdot`` at the
    onset. Fitted by least squares with ``x0`` fixed: ``b`` [N s/m], its standard error (the
    residual's, never below the sensor's noise, and the onset's own uncertainty ``k sd_x0``
    of force over the window's mean rate) and the entry rate (the mean of the window's first
    :data:`ONSET_RUN` rates) [m/s]. The states as sampled, not smoothed: a centred mean lags
    a rate that changes at the impact and biases ``b`` low. None without an approach, or with
    fewer than four samples in it.
    """
    window = approach_window(x, f, xdot, usable, noise_std)
    if window is None:
        return None
    first, stop = window
    xs, fs, vs = x[first:stop], f[first:stop], xdot[first:stop]
    v = float(np.mean(vs)) if len(vs) else 0.0
    if len(xs) < 4 or not v > 0.0:
        return None
    A = np.column_stack([np.maximum(xs - x0, 0.0), vs])
    coef, *_ = np.linalg.lstsq(A, -fs, rcond=None)
    resid = -fs - A @ coef
    s2 = max(float(resid @ resid) / max(len(xs) - 2, 1), max(noise_std, 1e-6) ** 2)
    cov = s2 * np.linalg.pinv(A.T @ A)
    k = max(float(coef[0]), 0.0)
    se = math.sqrt(max(float(cov[1, 1]), 0.0) + (k * sd_x0 / v) ** 2)
    return float(coef[1]), se, float(np.mean(vs[:ONSET_RUN]))


def jump_upper(x: np.ndarray, f: np.ndarray, xdot: np.ndarray, usable: np.ndarray,
               noise_std: float, rate_std: float) -> float | None:
    """An upper value of the damping where contact starts that needs no onset [N s/m].

    A Kelvin-Voigt part's force in contact is ``-(k (x - x0) + b xdot)`` with ``k (x - x0) >=
    0``: each contact sample bounds ``b <= -f / xdot``. The smallest of these bounds over the
    approach's first :data:`ONSET_RUN` contact samples (:func:`approach_window`), each with
    the reading raised and the rate lowered by :data:`ONSET_SIGMAS` of their noise, holds
    whatever the onset's position; on a stiff part, where the position's noise leaves the
    least-squares fit of :func:`onset_jump` unsure of how much of the force is the spring's,
    it is the tighter. (A Hunt-Crossley part's damping force ``b d^n xdot`` is bounded the
    same way.) None without an approach or a sample whose lowered rate is positive.
    """
    window = approach_window(x, f, xdot, usable, noise_std)
    if window is None:
        return None
    first, stop = window
    fs = f[first:min(stop, first + ONSET_RUN)]
    vs = xdot[first:min(stop, first + ONSET_RUN)] - ONSET_SIGMAS * rate_std
    ok = vs > 0.0
    if not np.any(ok):
        return None
    return float(np.min((-fs[ok] + ONSET_SIGMAS * max(noise_std, 1e-6)) / vs[ok]))


def contact_onset(x: np.ndarray, f: np.ndarray, xdot: np.ndarray, usable: np.ndarray,
                  noise_std: float, sigma_x: float) -> tuple[float, float] | None:
    """Where contact starts along ``x`` (believed coordinates) and that estimate's std [m].

    The samples ``(x, f)`` (N,) of an episode in order, ``x`` smoothed, ``f`` tared, with the
    rate ``xdot`` and which samples may be used (``usable``: not in the fallback's
    retraction). A contact is :data:`ONSET_RUN` consecutive samples beyond
    :data:`ONSET_SIGMAS` noise std-devs, entered from as many free samples further out (an
    approach from free space); the line through that approach's samples up to
    :data:`ONSET_FIT_FORCE` crosses zero force at the onset (exact for Kelvin-Voigt; a
    softening law's onset looks later than it is), never after the first contact sample, and
    never among the free samples before it where the line predicts a press the sensor did not
    read (a damped surface's jump). None without such an approach.
    """
    window = approach_window(x, f, xdot, usable, noise_std)
    if window is None:
        return None
    first, stop = window
    before = slice(max(first - ONSET_RUN, 0), first)
    xs, fs, vs = x[first:stop], f[first:stop], xdot[first:stop]
    x_first = float(x[first])
    if len(xs) < 4 or float(np.ptp(xs)) <= 0.0:
        return x_first, float(sigma_x)
    # f = -k (x - x0) - b xdot: with the rate when it varies enough to tell damping from
    # the onset (a press at one speed cannot), else the line in x alone
    cols = [xs, np.ones_like(xs)]
    if float(np.std(vs)) > 0.2 * abs(float(np.mean(vs))):
        cols.append(vs)
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, fs, rcond=None)
    slope, intercept = float(coef[0]), float(coef[1])
    resid = fs - A @ coef
    s2 = float(resid @ resid) / max(len(xs) - A.shape[1], 1)
    cov = s2 * np.linalg.pinv(A.T @ A)
    if not slope < -3.0 * math.sqrt(max(float(cov[0, 0]), 0.0)):  # no clear rise: no line
        return x_first, float(sigma_x)
    # the onset lies before the first contact sample, by no more than the fit's own span
    span = float(np.ptp(xs))
    x0 = min(max(-intercept / slope, x_first - 2.0 * span), x_first)
    # ... and not among the free samples right before it: where the line predicts a press
    # and the sensor read significantly less (their mean gap beyond ONSET_SIGMAS standard
    # errors), the line is wrong there (a damped surface entered at one speed jumps to b xdot
    # at its onset, which the line reads as an onset b xdot / k earlier), so the onset lies
    # beyond the last of them
    free = np.column_stack([x[before], np.ones(first - before.start), xdot[before]])
    predicted = free[:, :A.shape[1]] @ coef
    pressed_by_line = predicted < 0.0
    if np.any(pressed_by_line):
        gap = f[before][pressed_by_line] - predicted[pressed_by_line]  # > 0: read less pressed
        n_gap = int(np.count_nonzero(pressed_by_line))
        x_wrong = float(np.max(x[before][pressed_by_line]))
        if (float(np.mean(gap)) > ONSET_SIGMAS * max(noise_std, 1e-6) / math.sqrt(n_gap)
                and x_wrong > x0):
            return x_wrong, math.sqrt((x_first - x_wrong) ** 2 + sigma_x**2)
    cov = cov[:2, :2]
    g = np.array([intercept / slope**2, -1.0 / slope])  # x0 = -c / a: the delta method
    sd = math.sqrt(max(float(g @ cov @ g), 0.0) + sigma_x**2)
    return x0, sd


def earliest_onset(onsets: list[tuple[float, float]]) -> tuple[float, float]:
    """Of the approaches' onset estimates ``(x_0, sd)`` the one whose ``x_0 - 3 sd`` is earliest.

    Only among those determined about as well as the sharpest (``sd`` within
    :data:`ONSET_SD_RATIO` of it): an approach that decelerated through its onset leaves the
    onset and the damping collinear in the fit, and its wide estimate is no evidence of an
    earlier surface (taken, it had moved a 1e5 N/m part's onset 92 um early on the arm).
    """
    sharpest = min(sd for _, sd in onsets)
    return min((o for o in onsets if o[1] <= ONSET_SD_RATIO * sharpest),
               key=lambda o: o[0] - ESTIMATE_SIGMAS * o[1])


@dataclass(frozen=True)
class Assumption:
    """One assumption of the guarantee, as the running filter found it.

    Attributes:
        name: what is assumed.
        held: whether the checks found it true (``None``: it could not be checked).
        detail: what was measured.
        action: what the filter did about it.
    """

    name: str
    held: bool | None
    detail: str
    action: str

    def to_dict(self) -> dict[str, object]:
        """Its ``assumptions`` entry in ``summary.json``."""
        return {"name": self.name, "held": self.held, "detail": self.detail,
                "action": self.action}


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
        sensor: the force sensor's low-pass and delay (``None``: none).
        tare_steps: free-space samples averaged to tare the force at the start of an episode
            (0: no tare).
        dt: control period [s] (the online re-fit's acceleration windows).
    """

    is_socp = True
    has_gp = True
    learns = True
    barrier_name = "force_bound"

    def __init__(self, f_limit: float, mass: float, theta0: np.ndarray, cfg: ForceBoundConfig,
                 u_min: float, u_max: float, solver: str = "auto",
                 theta_box: tuple[np.ndarray, np.ndarray] | None = None,
                 axis_noise_std: tuple[float, float] = (0.0, 0.0),
                 force_noise_std: float = 0.0, sensor: SensorModel | None = None,
                 tare_steps: int = 0, dt: float = 1e-3) -> None:
        super().__init__(None, theta0)
        self.sigma_x, self.sigma_v = float(axis_noise_std[0]), float(axis_noise_std[1])
        if not (self.sigma_x >= 0.0 and self.sigma_v >= 0.0):
            raise ValueError(f"axis_noise_std must be >= 0, got {axis_noise_std}")
        if not f_limit < 0.0 or not mass > 0.0:
            raise ValueError(f"need f_limit < 0 and mass > 0, got {f_limit}, {mass}")
        if tare_steps < 0 or not dt > 0.0:
            raise ValueError(f"need tare_steps >= 0 and dt > 0, got {tare_steps}, {dt}")
        self.f_limit, self.mass, self.cfg = float(f_limit), float(mass), cfg
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.alpha1, self.alpha2 = cfg.alpha1, cfg.alpha2
        self._solve: SolverFn = make_solver(solver, True)
        self.theta_box = theta_box
        self.adaptive = theta_box is not None
        self.force_noise_std = float(force_noise_std)
        # the declared noise; the tare's measured std-dev, the tares that found more
        self.declared_noise_std = self.force_noise_std
        self.tare_noise_std: float | None = None
        self.noise_events = 0
        self.force_amplitudes = (cfg.amplitude[0], cfg.amplitude[1])
        self.accel_amplitudes = (cfg.accel_amplitude[0], cfg.accel_amplitude[1])
        self.force_gp = VaryingCoefficientGP(np.array(cfg.length_scales), self.force_amplitudes,
                                             max(cfg.noise_std, self.force_noise_std))
        self.bound = ForceLowerBound(self.theta0, self.force_gp, cfg.beta, cfg.stiffness_floor,
                                     cfg.force_floor, self._floor_depth())
        self.accel_gp = ADPGaussianProcess(np.array(cfg.accel_length_scales),
                                           self.accel_amplitudes, cfg.accel_noise_std)
        self.sensor = sensor
        self.tare_steps = int(tare_steps)
        # the force samples: states in the believed coordinates (sensor-aligned), tared forces
        self._raw_S = np.zeros((0, 2))
        self._force_F = np.zeros(0)
        self.shift = cfg.surface_uncertainty  # x' = x + shift [m]
        self.damping = 0.0  # the largest damping alpha_1 is consistent with [N s/m]
        self.x_trust = 0.0  # full speed up to here (x' coordinates) [m]
        self.x_reach = 0.0  # the bound alone sets the rate in contact up to here [m]
        self.contact_speed = cfg.explore_speed  # the rate a contact may start at [m/s]
        self.learning_status = "learning"
        self._previous: ForceLowerBound | None = None  # the bound before the last learning
        self._previous_shift = self.shift
        self._estimates: dict[str, object] = {}
        # the tare of the current episode
        self._tare_values: list[float] = []  # the free-space readings of the tare
        self.bias = 0.0
        self.tare_history: list[float | None] = []
        self._tare_logged = False  # the current episode's tare is in tare_history
        # free-space readings (x' < 0) for the surface check
        self._free: deque[float] = deque(maxlen=10)
        self._recent: deque[float] = deque(maxlen=JITTER_WINDOW)
        self._recent_sum = self._recent_sq = 0.0
        self.surface_events = 0
        # steps (over every episode) the reading's rate cap set the speed, the reading was a
        # bound on several contacts (AxisState.projection < 1), and its smallest projection
        self.cap_steps, self.bound_readings, self.min_projection = 0, 0, 1.0
        self.off_model_steps = 0  # steps the plant marked off the axis's models
        # what the episode applied, for learning online; how much of it is learned
        self._episode: list[tuple[float, float, float, float, int]] = []
        self._learned_upto = 0
        self.online_refits = 0
        self.damping_ok = True
        self._felt: float | None = None  # x' where this contact was first felt
        self._onsets: list[tuple[float, float]] = []  # each approach's onset and its std
        self._jump_fits: list[tuple[float, float]] = []  # each approach's onset damping, se
        self._jump_uppers: list[float] = []  # each approach's onset-free upper value
        self._onset_damping = 0.0  # the damping's upper value there [N s/m] (0: no approach)
        # believed x below which samples are free: the onset of a jump that stood clear of
        # the sensor's noise (-inf: no such jump yet)
        self._free_below = -math.inf
        self._dt = float(dt)
        # the force reading's age [s]: the sensor's delay and its low-pass's lag
        self._lag = 0.0 if sensor is None or sensor.identity else sensor.lag * self._dt
        self._steepest = 0.0  # the bound's steepest slope over the data [N/m]
        self._damping_profile: tuple[list[float], list[list[float]]] = ([0.0], [[0.0]])
        self._rates: list[float] = [self.cfg.explore_speed]
        self._online_budget = max(1, cfg.points_per_episode // 2)
        self._settle()

    @property
    def theta_hat(self) -> np.ndarray:
        """The trend ``[k, b]`` (adapted between episodes by GPRaCBF)."""
        return self.bound.theta

    # -- the episode's settings ----------------------------------------------------------
    def damping_upper_at(self, x: np.ndarray) -> np.ndarray:
        """The damping's upper confidence value at penetrations ``x'`` (M,) [N s/m].

        ``b_trend - m_2 + beta sd_2`` of the damping error ``g_2`` at ``(x', explore_speed)``
        (:meth:`VaryingCoefficientGP.damping_mean_var`), never below :attr:`prior_damping`
        and, where contact starts (:meth:`_onset_zone`), never below the damping the onsets'
        jumps measured (:func:`onset_jump`, pooled over the approaches).
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        S = np.column_stack([x, np.full_like(x, self.cfg.explore_speed)])
        m2, v2 = self.force_gp.damping_mean_var(S)
        upper = np.maximum(float(self.bound.theta[1]) - m2 + self.cfg.beta * np.sqrt(v2), 0.0)
        floor = max(self.prior_damping, self._onset_damping)
        return np.where(x <= self._onset_zone(), np.maximum(upper, floor), upper)

    def rate_columns(self) -> np.ndarray:
        """The rates at which the damping is read [m/s].

        :data:`RATE_PROBES` of them, geometric from a tenth of ``explore_speed`` to
        ``max_speed``.
        """
        cfg = self.cfg
        top = max(cfg.max_speed, cfg.explore_speed)
        return np.geomspace(0.1 * cfg.explore_speed, top, RATE_PROBES)

    def damping_table(self, x: np.ndarray) -> np.ndarray:
        """The damping's upper value at penetrations ``x'`` (M,) and rates (R,) [N s/m].

        Shape (M, R), the rates :meth:`rate_columns`'s, non-decreasing along the rate: the
        damping error's upper value (:meth:`damping_upper_at`), and in contact at least the
        damping the bound itself implies at that rate, ``(l(x') - l(x', xdot)) / xdot`` with
        ``l(x', xdot)`` the full-state bound (:meth:`ForceLowerBound.at_states`). Met at one
        rate, the data pin the force there, not how it grows with the rate (a surface placed
        early by the onset's uncertainty reads at one approach rate as a smaller damping), and
        the GP's width at rates it has not seen says so.
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        rates = self.rate_columns()
        table = np.repeat(self.damping_upper_at(x)[:, None], len(rates), axis=1)
        if len(self._force_F):
            static = self.bound.static_value_at(x)
            for j, v in enumerate(rates.tolist()):
                implied = (static - self.bound.at_states(
                    np.column_stack([x, np.full_like(x, v)]))) / v
                table[:, j] = np.where(x > 0.0, np.maximum(table[:, j], implied), table[:, j])
        return np.maximum.accumulate(table, axis=1)

    def _onset_zone(self) -> float:
        """``x'`` up to which contact is met at its start: a tenth of the data's depth [m]."""
        if not len(self._force_F):
            return math.inf
        return 0.1 * float(np.max(self.force_gp.S[:, 0]))

    @property
    def prior_damping(self) -> float:
        """The prior's upper damping, ``b_0 + beta a_2`` [N s/m]: the floor where contact starts.

        Where contact starts the data only ever raise the damping: met at one approach speed,
        the force's damping share and the contact onset are the same line's intercept, and an
        estimate below the prior's there could be that confusion, so it is not taken. Deeper,
        where the press and its oscillation vary the rate, the data decide.
        """
        return float(self.theta0[1]) + self.cfg.beta * self.force_amplitudes[1]

    def damping_at(self, x: float, v: float = 0.0) -> float:
        """The damping's upper value at ``x'`` and the rate ``v`` from the episode's table."""
        return self.damping_slope_at(x, v)[0]

    def damping_slope_at(self, x: float, v: float = 0.0) -> tuple[float, float]:
        """The damping's upper value at ``(x', v)`` and its slope along ``x'`` (0 outside).

        Linear in ``x'`` between the profile's penetrations and in the rate between
        :meth:`rate_columns` (a rate below the first is read at the first, one beyond the last
        at the last).
        """
        xs, table = self._damping_profile
        rates = self._rates
        if v <= rates[0] or len(rates) == 1:
            j, w_v = 0, 0.0
        elif v >= rates[-1]:
            j, w_v = len(rates) - 2, 1.0
        else:
            j = bisect.bisect_right(rates, v) - 1
            w_v = (v - rates[j]) / (rates[j + 1] - rates[j])

        def column(row: list[float]) -> float:
            if w_v == 0.0:
                return row[j]
            return row[j] + w_v * (row[j + 1] - row[j])

        if x <= xs[0]:
            return column(table[0]), 0.0
        if x >= xs[-1]:
            return column(table[-1]), 0.0
        i = bisect.bisect_right(xs, x)
        b0, b1 = column(table[i - 1]), column(table[i])
        slope = (b1 - b0) / (xs[i] - xs[i - 1])
        w = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
        return b0 + w * (b1 - b0), slope

    def choose_alpha1(self) -> float:
        """``alpha_1`` for the next episode: as fast as the damping allows.

        Along ``xdot > 0`` the TRUE force keeps ``f_c >= l(x') - b(x') xdot``, and ``psi >= 0``
        admits ``xdot <= alpha_1 h_0 / |h_0'|``: the limit holds where ``b xdot <= h_0`` for
        every admitted rate. That needs ``alpha_1 <= |h_0'(x')| / b(x', v_a)`` wherever the
        speed envelope lets ``b v_max`` exceed ``h_0`` (near the limit; far from it the envelope
        alone keeps the damping force inside the margin, and at first contact the tool
        arrives at ``explore_speed``), with ``b`` the damping's upper value read at the rate
        ``v_a = min(v_max, alpha_1 h_0 / |h_0'|)`` the gain admits there
        (:meth:`damping_table`). That rate falls with the gain, and so does ``b``: the gain is
        the largest that meets the condition (bisection) over the penetrations in play (up to
        three times the limit force under the prior stiffness, or 1.2 times the deepest sample;
        41 evenly spaced penetrations, the first at the contact point: between them, and
        wherever the bound is flat or rises, the speed cap ``xdot <= h_0 / b`` of
        :meth:`_problem` keeps ``b xdot`` within ``h_0``), at most ``alpha1_max``. Below
        ``force_bound.alpha1``, or for a damping beyond ``force_bound.damping_bound`` where the
        data are (:attr:`damping`: up to the deepest sample; beyond it only the prior's width
        speaks, and the tool is braked there), the damping check fails (:attr:`damping_ok`): the
        formulation cannot carry it. A stiff surface gets a fast gain: the force margin that
        an acceleration uncertainty costs in equilibrium, ``|h_0'| beta_w sigma_w / (alpha_1
        alpha_2)``, would otherwise grow with the stiffness.
        """
        cfg = self.cfg
        kappa0 = self.bound.static(0.0).kappa
        x_max = 3.0 * abs(self.f_limit) / max(kappa0, 1e-9)
        if len(self._force_F):
            x_max = max(x_max, 1.2 * float(np.max(self.force_gp.S[:, 0])))
        x = np.linspace(0.0, x_max, 41)
        self._rates = self.rate_columns().tolist()
        self._damping_profile = (x.tolist(), self.damping_table(x).tolist())
        # per penetration: its margin h_0, slope |h_0'| and the envelope's rate
        rows = []
        for xi in x.tolist():
            sb = self.bound.static(xi)
            rows.append((xi, sb.value - self.f_limit, abs(sb.dl),
                         self.speed_envelope(xi, felt=0.0)[0]))

        def rate(a: float, h0: float, dl: float, v_e: float) -> float:
            """The rate psi >= 0 admits at ``x'`` with the gain ``a`` (at most the envelope's)."""
            return v_e if not (h0 > 0.0 and dl > 0.0) else min(v_e, a * h0 / dl)

        # the penetrations where the envelope's rate lets the damping's force reach h_0: the
        # only ones that bound the gain
        limiting = [row for row in rows
                    if row[1] > 0.0 and self.damping_at(row[0], row[3]) * row[3] > row[1]]

        def feasible(a: float) -> bool:
            return all(a * self.damping_at(xi, rate(a, h0, dl, v_e)) <= dl
                       for xi, h0, dl, v_e in limiting)

        # the largest gain whose admitted rates keep b(x', xdot) xdot within h_0: the damping
        # read at the rate the gain admits there, which falls with the gain (bisection)
        alpha1 = cfg.alpha1_max
        if not feasible(alpha1):
            lo, hi = math.log(1e-3), math.log(alpha1)
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if feasible(math.exp(mid)) else (lo, mid)
            alpha1 = math.exp(lo)
        # the damping the data show, up to their depth, at the rates the gain admits: beyond
        # it the prior's width alone (the tool is braked to explore_speed there, which the
        # gain accounts for)
        depth = float(np.max(self.force_gp.S[:, 0])) if len(self._force_F) else 0.0
        self.damping = max(self.damping_at(xi, rate(alpha1, h0, dl, v_e))
                           for xi, h0, dl, v_e in rows if xi <= depth)
        self.damping_ok = alpha1 >= cfg.alpha1 and self.damping <= cfg.damping_bound
        return float(max(alpha1, 1e-3))

    def trusted_depth(self) -> float:
        """``x'`` up to which the bound is trusted at full speed [m].

        The deepest force sample's; with ``force_bound.explore_margin`` > 0, where the bound
        reaches that much force beyond the most negative sample. 0 without samples (nothing in
        contact is trusted). A margin lets the tool in at full speed where the bound only
        extrapolates: a stiffer layer there is met at speed.
        """
        if not len(self._force_F):
            return 0.0
        return self._depth_beyond_data(self.cfg.explore_margin)

    def reach_depth(self) -> float:
        """``x'`` up to which the bound alone sets the rate in contact [m].

        Where the bound reaches ``force_bound.extrapolation_margin`` of force beyond the most
        negative sample (0 without samples): further, the bound is the prior's extrapolation of
        data it has not seen, and the force reading caps the rate too (:meth:`reading_cap`).
        """
        if not len(self._force_F):
            return 0.0
        return self._depth_beyond_data(self.cfg.extrapolation_margin)

    def _depth_beyond_data(self, margin: float) -> float:
        """``x'`` where the static bound reaches ``margin`` [N] beyond the most negative sample.

        The deepest sample's penetration for ``margin <= 0``.
        """
        x_deep = float(np.max(self.force_gp.S[:, 0]))
        if margin <= 0.0:
            return max(x_deep, 0.0)
        target = float(np.min(self._force_F)) - margin
        lo, hi = 0.0, max(1e-4, 1.5 * x_deep)
        for _ in range(60):  # the bound falls with x: grow the bracket, then bisect
            if float(self.bound.static_value_at(np.array([hi]))[0]) <= target:
                break
            lo, hi = hi, 2.0 * hi
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if float(self.bound.static_value_at(np.array([mid]))[0]) > target:
                lo = mid
            else:
                hi = mid
        return max(lo, x_deep)

    def _floor_depth(self) -> float:
        """``c`` of the force floor: ``force_floor_onset`` over the data's stiffness [m].

        The stiffness is the trend's, or the secant ``|f| / x'`` of the deepest sample if
        larger: on a stiff part the floor sets in within microns, on a soft one over
        millimetres.
        """
        k = float(self.theta0[0]) if not hasattr(self, "bound") else float(self.bound.theta[0])
        if len(getattr(self, "_force_F", ())):
            i = int(np.argmax(self.force_gp.S[:, 0]))
            x_deep = float(self.force_gp.S[i, 0])
            if x_deep > 0.0:
                k = max(k, abs(float(self._force_F[i])) / x_deep)
        return self.cfg.force_floor_onset / max(k, 1.0)

    def _settle(self) -> None:
        """The settings that follow from the bound: the floor's depth, the trust, the speeds."""
        self.bound.set_floor_depth(self._floor_depth())
        self.x_trust = self.trusted_depth()
        self.x_reach = self.reach_depth()
        self.contact_speed = self.choose_contact_speed()
        self.alpha1 = self.choose_alpha1()
        self._steepest = self.steepest_slope()

    def steepest_slope(self) -> float:
        """The bound's steepest slope ``max |l'(x')|`` over the data's depth [N/m] (0: none)."""
        if not len(self._force_F):
            return 0.0
        x_deep = float(np.max(self.force_gp.S[:, 0]))
        if not x_deep > 0.0:
            return 0.0
        return max(abs(self.bound.static(float(xi)).dl)
                   for xi in np.linspace(0.0, x_deep, 21)[1:])

    def choose_contact_speed(self) -> float:
        """The rate at which a contact may start: ``explore_speed`` before the data know it.

        A contact met at ``v`` overshoots a detection by about ``k v tau + b v`` (§10.5 of
        docs/method.md: ``tau`` two control periods and the sensor's lag); where the data
        cover the contact point the filter admits the ``v`` that keeps this within
        ``force_bound.impact_budget``, with ``k`` the bound's steepest slope over the first
        tenth of the data's depth and ``b`` the damping's upper value, between
        ``explore_speed`` and ``max_speed``.
        """
        cfg = self.cfg
        if not len(self._force_F) or cfg.explore_speed >= cfg.max_speed:
            return cfg.explore_speed
        x_deep = float(np.max(self.force_gp.S[:, 0]))
        x = np.linspace(0.0, 0.1 * x_deep, 11)
        k = max(abs(self.bound.static(float(xi)).dl) for xi in x)
        lag = self.sensor.lag if self.sensor is not None else 0.0
        tau = (2.0 + lag) * self._dt
        b = float(self.damping_upper_at(np.zeros(1))[0])
        v = cfg.impact_budget / max(k * tau + b, 1e-9)
        return float(min(max(v, cfg.explore_speed), cfg.max_speed))

    def reset_episode(self) -> None:
        """Choose the episode's ``alpha_1`` and trusted depth (the bound is fixed within it)."""
        super().reset_episode()
        self._settle()
        self._tare_values = []
        self.bias = 0.0
        self._tare_logged = False
        self._free.clear()
        self._recent.clear()
        self._recent_sum = self._recent_sq = 0.0
        self._episode.clear()
        self._learned_upto = 0
        self._felt = None
        # the points online re-fits may add this episode (half an episode's budget): a long
        # hold re-fits every fallback.relearn_after, and must not fill the GP with it
        self._online_budget = max(1, self.cfg.points_per_episode // 2)

    # -- one step -------------------------------------------------------------------------
    def sense(self, meas: AxisState) -> AxisState:
        """The tared measurement: the first ``tare_steps`` free-space readings set the bias.

        Free space is ``x' < -3 sigma_x`` (even the closest surface the filter admits is
        further away than the position noise); until the tare is complete the reading is used
        as it is.
        """
        values = self._tare_values
        if len(values) < self.tare_steps:
            if meas.x + self.shift < -3.0 * self.sigma_x and math.isfinite(meas.f):
                values.append(meas.f)
                if len(values) == self.tare_steps:
                    self.bias = sum(values) / len(values)
                    self._check_noise()
            if len(values) < self.tare_steps:
                return meas
        if self.bias == 0.0:
            return meas
        return AxisState(meas.x, meas.xdot, meas.f - self.bias, meas.projection,
                         meas.off_model)

    def _check_noise(self) -> None:
        """The tare's readings against the declared noise (:data:`NOISE_TEST_FACTOR`).

        At rest in free space the std-dev of the readings is estimated by the median absolute
        deviation of their residuals from a line (its slope between the two halves' medians),
        ``1.4826 MAD``: a slow drift of the tare (the arm settling) and a fault's rare spikes do
        not count; white noise and the inertia compensation's differenced velocity noise (whose
        successive differences would overstate it) do. Beyond :data:`NOISE_TEST_FACTOR` times
        the declared std-dev the sensor is noisier than declared: from then on the filter and
        its safeguard count the measured std-dev (the residual GP's sample noise stays as
        built).
        """
        values = np.asarray(self._tare_values, dtype=float)
        if len(values) < 3:
            return
        # a robust line: the slope between the two halves' medians (a spike moves neither)
        half = len(values) // 2
        t = np.arange(len(values), dtype=float)
        slope = ((np.median(values[half:]) - np.median(values[:half]))
                 / (np.median(t[half:]) - np.median(t[:half])))
        residual = values - slope * t
        std = float(1.4826 * np.median(np.abs(residual - np.median(residual))))
        self.tare_noise_std = std
        if std > NOISE_TEST_FACTOR * self.declared_noise_std:
            self.noise_events += 1
            if std > self.force_noise_std:
                self.force_noise_std = std
                if self.safeguard is not None:
                    self.safeguard.set_noise(std)

    def taring(self, x: float) -> bool:
        """The tare is pending and possible at ``x'``: the tool waits in free space."""
        return 0 < self.tare_steps > len(self._tare_values) and x < -3.0 * self.sigma_x

    @property
    def tared(self) -> bool:
        """The current episode's tare is complete."""
        return self.tare_steps > 0 and len(self._tare_values) >= self.tare_steps

    def speed_envelope(self, x: float, felt: float | None = math.nan,
                       ) -> tuple[float, float]:
        """The admitted penetration rate at ``x'`` and its slope: ``(v_max, dv_max/dx)``.

        ``max_speed`` well inside the trusted depth, ``explore_speed`` beyond it and into
        contact, and between the braking curve ``v^2 = v_e^2 + 2 a d`` (``a =
        force_bound.brake_accel``, ``d`` the distance to the nearer of the two). In contact
        the tool speeds up from ``explore_speed`` no faster than it brakes, from where the
        contact was ``felt`` (``x'`` of the episode's first clear reading; the current one by
        default; ``None``: not felt yet, the tool stays at ``explore_speed``): a surface the
        bound places too early is still met slowly.
        """
        cfg = self.cfg
        v_e, v_m = cfg.explore_speed, cfg.max_speed
        if v_e >= v_m:
            return v_m, 0.0
        if felt is not None and math.isnan(felt):
            felt = self._felt
        # brake before the trusted depth, and into the contact point: every contact starts at
        # the contact speed (explore_speed where the data do not know it: the impact's damping
        # force b v, and the bound's bend at contact)
        gap, sign = self.x_trust - x, -1.0
        if x < 0.0:
            if -x < gap:
                gap, sign = -x, -1.0
                v_e = self.contact_speed
        else:
            rise = 0.0 if felt is None else max(x - felt, 0.0)
            if rise < gap:
                gap, sign = rise, 1.0
                v_e = self.contact_speed
        if gap <= 0.0:
            return v_e, 0.0
        v2 = v_e * v_e + 2.0 * cfg.brake_accel * gap
        if v2 >= v_m * v_m:
            return v_m, 0.0
        v = math.sqrt(v2)
        return v, sign * cfg.brake_accel / v

    def terms(self, meas: AxisState, sl: StiffnessSlice | None = None) -> HOCBFTerms:
        """``h_0``, its derivatives and ``psi`` at the measured state, robust to its noise.

        ``sl``: the force GP's stiffness slice at ``max(x', 0)`` if already computed.
        """
        return self._terms_and_cap(meas, sl)[0]

    def _terms_and_cap(self, meas: AxisState, sl: StiffnessSlice | None,
                       ) -> tuple[HOCBFTerms, tuple[float, float] | None]:
        """:meth:`terms` and the reading's rate cap they were lowered for (:meth:`reading_cap`)."""
        x = meas.x + self.shift
        if sl is None:
            sl = self.force_gp.stiffness_slice(max(x, 0.0))
        m, v = sl.mean.tolist(), sl.var.tolist()
        value, dl, ddl = self.bound.values(x, *m, *v)
        cap = self.reading_cap(x, meas.f, dl, meas.projection)
        terms = self._terms(x, meas.xdot, value, dl, ddl, cap, meas.projection)
        return HOCBFTerms(*terms), cap

    def _terms(self, x: float, v: float, value: float, dl: float, ddl: float,
               cap: tuple[float, float] | None = None, projection: float = 1.0,
               ) -> tuple[float, float, float, float]:
        """``(h0, h0', h0'', psi)`` at ``x'`` from the bound's value and derivatives.

        Both lowered by ``beta`` of the penetration's noise seen through the slope, ``sigma_x
        |h_0'|``; where the reading caps the rate (``cap``, :meth:`reading_cap`) by ``beta``
        of the reading's noise instead, if that is smaller: there the reading holds the limit
        whatever the bound's value, and the joints' noise is not the barrier's to carry.
        """
        h0 = value - self.f_limit
        psi = h0 + dl * v / self.alpha1
        if self.sigma_x == 0.0 and self.sigma_v == 0.0:
            return h0, dl, ddl, psi
        slope = abs(dl)
        beta = self.cfg.beta
        noise = self.sigma_x * slope
        if cap is not None and self.cfg.reading_robust:
            noise = min(noise, self._reading_noise(projection))
        dx = beta * noise
        return h0 - dx, dl, ddl, psi - dx - beta * self.sigma_v * slope / self.alpha1

    def _reading_noise(self, projection: float) -> float:
        """The reading's noise std-dev [N], ``1 / projection`` times the sensor's for a bound."""
        sigma_f = max(self.force_noise_std, 1e-6)
        return sigma_f / projection if projection < 1.0 else sigma_f

    def reading_cap(self, x: float, f: float, dh0: float, projection: float = 1.0,
                    ) -> tuple[float, float] | None:
        """The reading's rate cap at ``x'`` with the reading ``f``, or None where it does not act.

        :meth:`measured_speed` in contact (``x' > 0``) once the tare is taken, with
        ``force_bound.measured_cap``; beyond the bound's reach (:meth:`reach_depth`) wherever
        the reading is in contact.
        """
        if not (self.cfg.measured_cap and x > 0.0) or self.taring(x):
            return None
        return self.measured_speed(f, dh0, projection, beyond=x > self.x_reach)

    def build(self, meas: AxisState, u_nom: float, sl: StiffnessSlice | None = None,
              ) -> tuple[ScalarSafetyProblem, HOCBFTerms]:
        """The step's SOCP and the barrier terms it was built from (``sl`` as in :meth:`terms`)."""
        t, cap = self._terms_and_cap(meas, sl)
        terms = (t.h0, t.dh0, t.ddh0, t.psi)
        return self._problem(meas, meas.x + self.shift, u_nom, terms, cap), t

    def _problem(self, meas: AxisState, x: float, u_nom: float,
                 t: tuple[float, float, float, float],
                 cap: tuple[float, float] | None | EllipsisType = ...) -> ScalarSafetyProblem:
        """The SOCP from the barrier terms ``(h0, h0', h0'', psi)`` (see the module docstring).

        ``cap``: the reading's rate cap if already found (:meth:`reading_cap`; found here by
        default).
        """
        _, dh0, ddh0, psi = t
        v, f, mass, alpha1, alpha2 = meas.xdot, meas.f, self.mass, self.alpha1, self.alpha2
        waiting = self.taring(x)
        if waiting:  # in free space with the sensor's zero not known yet: no force acts there
            f = 0.0
        g = dh0 / alpha1
        m0, m1, r00, r01, r11 = self.accel_gp.predict_values(meas.x, v)
        a = dh0 * v + ddh0 * v * v / alpha1 + g * (f / mass + m0) + alpha2 * psi
        # a commanded force accelerates the axis its own way: a learned input gain that would
        # reverse it (data the axis model does not describe, e.g. a normal that jumped at an
        # edge) is held to half the nominal gain
        gain = max(1.0 / mass + m1, MIN_INPUT_GAIN / mass)
        # the speed envelope xdot <= v_max(x') (a velocity barrier of gain speed_gain on the
        # acceleration model): an upper input bound. It keeps the curvature term h_0'' xdot^2 /
        # alpha_1 within the input's reach where the learned bound bends, and the tool slow
        # where the bound is not trusted yet
        u_hi = self.u_max
        if gain > 0.0:
            # with a fast gain, so that what the inner loop does not realise yet (the mean of w
            # before it is learned) costs little speed: an acceleration error d leaves the
            # rate d / speed_gain above the envelope. Until the tare is taken the tool waits in
            # free space (no approach on an untared sensor)
            v_max, dv_max = (0.0, 0.0) if waiting else self.speed_envelope(x)
            if x > 0.0:
                # the damping's share of the TRUE force, b(x', xdot) xdot, within the margin
                # h_0 wherever the bound is (psi's gain keeps it there only where h_0 falls);
                # b read at the measured rate: it falls as the cap brakes the tool
                b, db = self.damping_slope_at(x, v)
                if b > 0.0:
                    h0 = max(t[0], 0.0)
                    v_d = h0 / b
                    if v_d < v_max:
                        v_max, dv_max = v_d, (dh0 if t[0] > 0.0 else 0.0) / b - h0 * db / (b * b)
            push = 0.0
            v_f = self.reading_cap(x, f, dh0, meas.projection) if cap is ... else cap
            if v_f is not None and v_f[0] < v_max:
                v_max, dv_max = v_f
                self.cap_steps += 1
                # what pushes the axis in beyond its model right now (the GP's mean is
                # learned between episodes): a velocity barrier leaves it as overspeed
                # d / speed_gain, which at the limit of a stiff part is force
                push = max(self.recent_residual(m0, m1), 0.0)
            u_cap = (self.cfg.speed_gain * (v_max - v) + dv_max * v - f / mass - m0 - push) / gain
            u_hi = min(u_hi, max(u_cap, self.u_min))
        ag = abs(g)
        return ScalarSafetyProblem.cone(u_nom, a, g * gain, self.u_min, u_hi, self.cfg.accel_beta,
                                        ag * r00, ag * r01, 0.0, ag * r11)

    def recent_residual(self, m0: float, m1: float) -> float:
        """The axis's acceleration beyond its model over the last ``accel_window`` steps.

        ``(xdot_k - xdot_{k-W}) / (W dt)`` less the model's mean over the window, ``(u + f) /
        m + m0 + m1 u`` with the GP's mean ``m0, m1`` at this step [m/s^2]; 0 with fewer steps
        or a switch of the fallback in the window.
        """
        W = self.cfg.accel_window
        rows = self._episode
        if len(rows) <= W:
            return 0.0
        last = rows[-W - 1:]
        if any(r[4] != last[-1][4] for r in last):
            return 0.0
        mean_u = sum(r[3] for r in last[:-1]) / W
        mean_f = sum(r[2] for r in last[:-1]) / W
        a_meas = (last[-1][1] - last[0][1]) / (W * self._dt)
        return a_meas - ((mean_u + mean_f) / self.mass + m0 + m1 * mean_u)

    def measured_speed(self, f: float, dh0: float, projection: float = 1.0,
                       beyond: bool = False) -> tuple[float, float] | None:
        """The rate the force sensor admits in contact, and its slope along ``x`` [m/s, 1/s].

        With ``kappa`` an upper value of the force's slope ``|df/dx|`` (:data:`SLOPE_FACTOR`
        times the steeper of the bound's slope here and its steepest over the data) the
        reading is at least ``d = (f - f_limit - beta sigma_f - 4 s) / kappa`` from the limit
        in penetration, ``s`` the TRUE force's own jitter (:meth:`force_jitter`,
        :data:`JITTER_SIGMAS`): the cap's fixed point is that far inside the limit, so that
        the force's motion about it, which the loop's noise drives, stays inside too. The
        rate ``xdot <= alpha_1 d / (1 + alpha_1 tau)`` (``tau`` the sensor's lag: the reading
        is that old) makes ``d`` decay at most exponentially: the TRUE force
        stays inside the limit as long as the slope is within ``kappa``, whatever the bound's
        value. Its slope along ``x`` is ``-alpha_1 / (1 + alpha_1 tau)`` (``d`` falls at most
        as fast as the tool moves in). On a stiff part the reading knows the penetration far
        better than the joints (0.02 N is 0.2 um on 1e5 N/m), and the bound's value at the
        data's deep edge, regressed on noisy penetrations, can read less force than there is.
        None out of contact (the reading within :data:`ONSET_SIGMAS` of its noise) and where
        the penetration's noise seen through ``kappa``, ``sigma_x kappa``, is within the
        reading's ``sigma_f`` (a soft part, or a plant without position noise): there the bound
        at the measured state reads the force about as well as the sensor, and the cap would
        only slow the barrier's own approach to the limit (``psi >= 0`` admits ``alpha_1 h_0 /
        |h_0'|``). A reading that only bounds several contacts' summed force (``projection <
        1``: a ball in a concave corner, the reading the axis's force divided by it) is capped
        on wherever it is in contact, its slope and its noise ``1 / projection`` times the
        law's and the sensor's. So is a reading ``beyond`` the bound's reach (more than
        ``force_bound.extrapolation_margin`` of force past the deepest sample): there the bound
        extrapolates, and an error it makes there hides behind the damping's allowance
        ``b xdot`` in the safeguard's test until the tool slows at the limit.
        """
        sigma_f = max(self.force_noise_std, 1e-6)
        if not f < -ONSET_SIGMAS * sigma_f:
            return None
        kappa = SLOPE_FACTOR * max(abs(dh0), self._steepest)
        if not kappa > 0.0:  # a bound flat here and no data: no slope to read a distance by
            return None
        if projection < 1.0:
            kappa /= projection
        elif not (beyond or self.sigma_x * kappa > sigma_f):
            return None
        a = self.alpha1 / (1.0 + self.alpha1 * self._lag)
        # the jitter of the readings as they come (a corner's: of its bound)
        offset = (self.cfg.beta * self._reading_noise(projection)
                  + JITTER_SIGMAS * self.force_jitter())
        return a * (f - self.f_limit - offset) / kappa, -a

    def solve(self, meas: AxisState, u_nom: float) -> FilterOutput:
        """Build and solve; never raises on solver trouble (fallback, counted by the loop)."""
        x = meas.x + self.shift
        v = meas.xdot
        # the contact felt (a clear reading) and lost again (the reading back in the noise,
        # out by then)
        sigma_f = max(self.force_noise_std, 1e-6)
        if self._felt is None:
            if meas.f < -ONSET_SIGMAS * sigma_f:
                self._felt = x
        elif meas.f > -sigma_f and x < self._felt:
            self._felt = None
        m0, m1, m2, v0, v1, v2, mu, sd = self.force_gp.query_values(x, v)
        value, dl, ddl = self.bound.values(x, m0, m1, m2, v0, v1, v2)
        cap = self.reading_cap(x, meas.f, dl, meas.projection)
        t = self._terms(x, v, value, dl, ddl, cap, meas.projection)
        prob = self._problem(meas, x, u_nom, t, cap)
        try:
            sol = self._solve(prob)
        except Exception as exc:  # a backend failure must not stop the robot: fall back
            log.warning("%s: solver failed (%s); applying the fallback input", self.name, exc)
            sol = finalize(prob, None, f"solver error: {type(exc).__name__}", "error", 0.0)
        # while the tool waits in free space for the tare, the reading still carries the
        # sensor's bias: nothing is certified against it until its zero is known
        f_bound = math.nan if self.taring(x) else self.certified_force(x, v, value, dl)
        return FilterOutput(u=sol.u, feasible=sol.feasible, h=t[0],
                            constraint=sol.constraint, gp_mu=mu, gp_sigma=sd,
                            status=sol.status, f_bound=f_bound,
                            f_bound_noise=math.hypot(self.sigma_x * dl,
                                                     self.damping_at(x, v) * self.sigma_v))

    def certified_force(self, x: float, v: float, value: float, dl: float) -> float:
        """The force the guarantee promises at ``(x', xdot)``: what the sensor is checked against.

        ``l(x') - b(x', xdot) max(xdot, 0)``, with ``b`` the damping ``alpha_1`` is consistent
        with (read at the state's rate, :meth:`damping_table`), and both lowered by ``beta`` of
        the state's noise seen through their slopes: exactly the two assumptions the guarantee
        rests on (the static bound and the damping), so a reading below it means one of them
        fails. 0 out of contact (``x' <= 0``).
        """
        if not x > 0.0:
            return 0.0
        beta, b = self.cfg.beta, self.damping_at(x, v)
        out = value - beta * self.sigma_x * abs(dl)
        if v > 0.0:
            out -= b * (v + beta * self.sigma_v)
        return out if out < 0.0 else 0.0

    def check_assumptions(self, meas: AxisState, out: FilterOutput) -> str | None:
        """The damping and the surface checks.

        Damping: the episode's ``alpha_1`` is below what the filter accepts (``choose_alpha1``).
        Surface: the mean of the last readings taken at ``x' < -3 sigma_x`` beyond four noise
        std-devs of that mean: a force where the surface cannot be, closer than the filter
        admits (``surface_uncertainty`` before any data, the onset the data showed after).
        """
        if not self.damping_ok:
            return (f"the surface's damping (up to {self.damping:.3g} N s/m) asks for alpha_1 = "
                    f"{self.alpha1:.3g} 1/s, beyond what the filter accepts "
                    f"(force_bound.alpha1, force_bound.damping_bound)")
        x = meas.x + self.shift
        if x >= -3.0 * self.sigma_x or not self.tared and self.tare_steps:
            self._free.clear()
            return None
        self._free.append(meas.f)
        w = len(self._free)
        if w < self._free.maxlen:  # type: ignore[operator]
            return None
        mean = sum(self._free) / w
        if mean < -4.0 * max(self.force_noise_std, 1e-6) / math.sqrt(w):
            self.surface_events += 1
            return (f"force {mean:.3f} N where the surface cannot be (x' = {x * 1e3:.3f} mm): "
                    f"the surface is closer than force_bound.surface_uncertainty admits")
        return None

    # -- learning -------------------------------------------------------------------------
    def learning_exhausted(self) -> bool:
        """The force GP is full (``force_bound.max_points``)."""
        return self.learning_status != "learning"

    def learning_converged(self, records: list[StepRecord]) -> bool:
        """Whether learning is done after the complete episode ``records``.

        Done when the data added before that episode moved the bound, over the episode's own
        contact states, by less than ``converge_tol`` on average — or when no data can be added.
        An episode without a contact state ends learning too (more episodes of the same add
        nothing), and :attr:`convergence` says "no contact": it shows no convergence.
        """
        self.convergence = "converged"
        if self.learning_status != "learning":
            return True
        if self._previous is None:
            return False
        x = np.array([r.s_meas[0] for r in records])
        x = x[x + self.shift > 0.0][:: self.cfg.candidate_stride]
        if len(x) == 0:
            self.convergence = "no contact"
            return True
        moved = (self.bound.static_value_at(x + self.shift)
                 - self._previous.static_value_at(x + self._previous_shift))
        return float(np.mean(np.abs(moved))) < self.cfg.converge_tol

    def load_data(self, S: np.ndarray, F: np.ndarray, S_accel: np.ndarray, U_accel: np.ndarray,
                  W_accel: np.ndarray, shift: float | None = None) -> None:
        """Replace both GPs' data (e.g. from an earlier session or a benchmark).

        Args:
            S: force samples' states ``[x, xdot]`` (believed coordinates), shape (N, 2).
            F: measured (tared) forces [N], shape (N,).
            S_accel: acceleration windows' mean states, shape (M, 2).
            U_accel: their mean inputs [N], shape (M,).
            W_accel: their acceleration residuals [m/s^2], shape (M,).
            shift: the contact onset's offset ``x' - x`` [m] (default: as it is).
        """
        if shift is not None:
            self.shift = float(shift)
        self._raw_S = np.asarray(S, dtype=float).reshape(-1, 2)
        self._force_F = np.asarray(F, dtype=float).reshape(-1)
        self._set_force_data()
        self.accel_gp.set_data(S_accel, U_accel, W_accel)

    def _gp_states(self, S_raw: np.ndarray) -> np.ndarray:
        """Believed-coordinate states -> the bound's ``[x', xdot]``."""
        return S_raw + np.array([self.shift, 0.0])

    def _set_force_data(self) -> None:
        """Refactor the force GP on its samples, with the state noise as per-sample noise."""
        S, F = self._gp_states(self._raw_S), self._force_F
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

    def _base_length_scales(self) -> np.ndarray:
        """The length scales the fit's grid scales: ``x``'s at most three times the data's depth.

        A stiff part's whole range is a tenth of a millimetre: a residual that changes within
        it (a farther surface's onset, a layer) needs a length scale of that order, while a
        soft part's spans millimetres.
        """
        ls = np.array(self.cfg.length_scales, dtype=float)
        if len(self._force_F):
            ls[0] = min(ls[0], 3.0 * max(float(np.max(self.force_gp.S[:, 0])), 1e-5))
        return ls

    def _estimate_shift(self, S: np.ndarray, F: np.ndarray, usable: np.ndarray) -> None:
        """The contact onset from the episode's samples: ``shift`` for the next episode.

        ``shift = max(-x_onset + 3 sd, 0)`` of the earliest of every approach's estimates: the
        surface is taken that early, never later than believed. Kept as it is without a contact. A
        surface found closer than the declared ``surface_uncertainty`` is reported.
        """
        half = SELECTION_HALF_WINDOW
        smooth = neighbour_mean(S, half)
        onset = contact_onset(smooth[:, 0], F, smooth[:, 1], usable, self.force_noise_std,
                              self.sigma_x / math.sqrt(2 * half))
        if onset is None:
            return
        # the onset is the workpiece's: of every approach's estimate the earliest stands (a
        # fit's own error understates how the next approach's differs), and only ever earlier
        # than believed: a surface found farther is left to the GP (its zero force there is
        # learned, conservatively), and a softening law's onset looks later than it is
        self._onsets.append(onset)
        hi = jump_upper(S[:, 0], F, S[:, 1], usable, self.force_noise_std, self.sigma_v)
        if hi is not None:
            self._jump_uppers.append(hi)
        jump = onset_jump(S[:, 0], F, S[:, 1], usable, self.force_noise_std, *onset)
        if jump is not None:
            b_i, se_i, v_in = jump
            self._jump_fits.append((b_i, se_i))
            # one part, one damping at its onset: every approach's estimate pooled by its
            # inverse variance, and the pool's upper value taken
            w = np.array([1.0 / se**2 for _, se in self._jump_fits])
            b_hat = float(np.dot(w, [b for b, _ in self._jump_fits]) / np.sum(w))
            b_up = max(b_hat + ESTIMATE_SIGMAS / math.sqrt(float(np.sum(w))), 0.0)
            # ... or, tighter where the onset's own uncertainty dominates (a stiff part), the
            # smallest of the approaches' onset-free bounds
            self._onset_damping = min([b_up, *self._jump_uppers])
            self._estimates["onset_damping_upper_Ns_per_m"] = self._onset_damping
            if (b_i - ESTIMATE_SIGMAS * se_i) * v_in > ONSET_SIGMAS * max(self.force_noise_std,
                                                                         1e-6):
                # a jump the sensor reads clearly (a damped part met at speed): the samples
                # before this onset are free space, whatever the bound's coordinates say, and
                # so are those before the approach's first clear contact reading (a reading
                # in the noise where the jump has not come yet is no contact sample: within
                # the onset's uncertainty it would put a step of b xdot into the data, which
                # a residual smooth in x' reads as a vast stiffness error)
                window = approach_window(S[:, 0], F, S[:, 1], usable, self.force_noise_std)
                first = (float(smooth[window[0], 0]) - ESTIMATE_SIGMAS * self.sigma_x
                         / math.sqrt(2 * half)) if window is not None else -math.inf
                self._free_below = max(self._free_below, onset[0], first)
        x0, sd = earliest_onset(self._onsets)
        self.shift = max(-x0 + ESTIMATE_SIGMAS * sd, 0.0)
        self._estimates["contact_onset_m"] = x0
        self._estimates["contact_onset_sd_m"] = sd

    def _estimate_damping(self) -> None:
        """The damping's upper confidence value where the tool moved in: :attr:`damping`.

        The effective damping is ``b(s) = b_trend - g_2(s)``; its upper value ``b_trend - m_2
        + beta sd_2`` (:meth:`VaryingCoefficientGP.damping_mean_var`) at the force samples
        taken while pressing in (``xdot > 0``, where damping costs margin), the largest of
        them, never below :attr:`prior_damping`.
        """
        S = self.force_gp.S
        moving = S[S[:, 1] > 0.0] if len(S) else S
        beta, b0 = self.cfg.beta, float(self.bound.theta[1])
        if not len(moving):
            return
        m2, v2 = self.force_gp.damping_mean_var(moving)
        b = b0 - m2
        upper = b + beta * np.sqrt(v2)
        i = int(np.argmax(upper))
        self._estimates["damping_estimate_Ns_per_m"] = float(b[i])
        self._estimates["damping_se_Ns_per_m"] = float(math.sqrt(v2[i]))

    def observe(self, meas: AxisState, out: FilterOutput) -> None:
        """Keep what the step applied (the tared reading, the command, the safeguard's mode)."""
        if meas.projection < 1.0:
            self.bound_readings += 1
            self.min_projection = min(self.min_projection, meas.projection)
        if meas.off_model:
            self.off_model_steps += 1
        self._episode.append((meas.x, meas.xdot, meas.f, out.u,
                              sample_mode(out.mode, meas.law_sample)))
        recent = self._recent
        if out.mode == Mode.NORMAL and meas.f < -ONSET_SIGMAS * self.force_noise_std:
            if len(recent) == JITTER_WINDOW:  # the oldest leaves the sums
                old = recent[0]
                self._recent_sum -= old
                self._recent_sq -= old * old
            f = meas.f
            recent.append(f)
            self._recent_sum += f
            self._recent_sq += f * f
        elif recent:
            recent.clear()
            self._recent_sum = self._recent_sq = 0.0

    def force_jitter(self) -> float:
        """The TRUE force's own spread in contact [N]: what the readings vary beyond the noise.

        ``sqrt(var - sigma_f^2)`` over the last :data:`JITTER_WINDOW` readings in contact under
        the filter's own command (a ramp counts too: conservative while the force changes);
        ``sigma_f`` until the window is full (nothing measured yet: as large as the noise).
        """
        n = len(self._recent)
        sigma_f = max(self.force_noise_std, 1e-6)
        if n < JITTER_WINDOW:
            return sigma_f
        mean = self._recent_sum / n
        var = max(self._recent_sq / n - mean * mean, 0.0) * n / (n - 1)
        return math.sqrt(max(var - sigma_f * sigma_f, 0.0))

    def relearn_online(self, meas: AxisState) -> bool:
        """Re-fit on the episode's data so far while the safeguard holds; True to take over.

        The same learning step as :meth:`end_episode`, on the steps not learned yet. The filter
        takes over again when the re-fitted bound agrees with the sensor where the tool rests
        (the window mean of the reading at or above the certified force, less the safeguard's
        threshold) with its barrier positive there. The re-fits of one episode add at most half
        of ``points_per_episode`` (a quarter each): a long hold does not fill the GP with its
        own, nearly static, data. With that budget spent (or learning ended) the check is still
        made, on the bound as it is, at every ``relearn_after`` of the hold: a bound that missed
        the agreement once by the reading's noise does not hold the tool for the rest of the
        episode (at most ``fallback.max_resumes`` take-overs an episode).
        """
        if self.learning_status == "learning" and self._online_budget > 0:
            rows = np.array(self._episode[self._learned_upto:], dtype=float)
            self._learned_upto = len(self._episode)
            if len(rows) < 2 * self.cfg.accel_window:
                return False
            budget = min(max(1, self.cfg.points_per_episode // 4), self._online_budget)
            added = self._learn(rows[:, :2], rows[:, 2], rows[:, 3], rows[:, 4].astype(int),
                                self._dt, budget=budget)
            n_added = added["gp_points_added"]
            self._online_budget -= max(n_added if isinstance(n_added, int) else 0, 1)
            self._settle()
            self.online_refits += 1
        guard = self.safeguard
        x = meas.x + self.shift
        sl = self.force_gp.stiffness_slice(max(x, 0.0))
        m, var = sl.mean.tolist(), sl.var.tolist()
        value, dl, _ = self.bound.values(x, *m, *var)
        cap = self.reading_cap(x, meas.f, dl, meas.projection)
        h0 = self._terms(x, meas.xdot, value, dl, 0.0, cap, meas.projection)[0]
        f_mean = guard.f_mean if guard is not None else meas.f
        threshold = guard.threshold if guard is not None else 0.0
        return (h0 > 0.0 and self.damping_ok
                and f_mean >= self.certified_force(x, meas.xdot, value, dl) - threshold)

    def end_episode(self, records: list[StepRecord], dt: float, rng: np.random.Generator,
                    ) -> dict[str, object]:
        """Add the episode's most informative force and acceleration samples; refit.

        Force samples: measured ``(x, xdot, f)`` in contact every ``candidate_stride`` steps
        (the force tared, the states passed through the sensor's dynamics), chosen greedily by
        the residual GP's posterior variance (the budget goes where the bound is widest).
        Acceleration samples: windows of ``accel_window`` steps, ``(xdot[k+W] - xdot[k]) / (W
        dt) - mean((u + f_meas) / m)``, at the window-mean state and input, none across a
        switch of the fallback. Then the contact onset (``shift``) and the damping are
        re-estimated. Steps already learned online (:meth:`relearn_online`) are not added
        again.
        """
        if self._learned_upto and len(records) == len(self._episode):
            records = records[self._learned_upto:]
        self._learned_upto = len(self._episode)
        self.tare_history.append(self.bias if self.tared else None)
        self._tare_logged = True
        if not records:
            return {"gp_points_added": 0, "learning_status": self.learning_status}
        S_all = np.array([r.s_meas for r in records]).reshape(-1, 2)
        F_all = np.array([r.f_meas for r in records]) - self.bias
        U_all = np.array([r.u for r in records])
        modes = np.array([sample_mode(r.mode, r.law_sample) for r in records], dtype=int)
        return self._learn(S_all, F_all, U_all, modes, dt)

    def _learn(self, S_all: np.ndarray, F_all: np.ndarray, U_all: np.ndarray,
               modes: np.ndarray, dt: float, budget: int | None = None) -> dict[str, object]:
        """One learning step on samples of states (believed), tared forces, inputs, modes.

        ``budget``: data points each GP may add (default ``points_per_episode``; an online
        re-fit adds a quarter of it, so that the GPs' capacity lasts the episodes).
        """
        cfg = self.cfg
        budget = cfg.points_per_episode if budget is None else budget
        stride = cfg.candidate_stride
        S_force = sensed(S_all, self.sensor)  # the states the readings belong to
        self._previous = copy.deepcopy(self.bound)
        self._previous_shift = self.shift
        x_probe = S_all[S_all[:, 0] + self.shift > 0.0, 0][::stride] + self.shift
        before = self.bound.static_value_at(x_probe) if len(x_probe) else np.zeros(0)
        # samples of the retraction are left out: pulled away at full authority, a surface
        # clamps at 0 N, which the residual's model (linear in xdot) does not describe
        usable = (modes != int(Mode.RETRACT)) & (modes != NOT_A_SAMPLE)
        self._estimate_shift(S_force, F_all, usable)
        self._set_force_data()  # the old samples in the new coordinates
        # the samples before a jumped onset read free space where the bound's coordinates
        # already begin (the onset taken early by its uncertainty): they are not contact data
        contact = np.flatnonzero((S_force[:, 0] + self.shift > 0.0) & usable
                                 & (S_force[:, 0] >= self._free_below))[::stride]
        room = cfg.max_points - self.force_gp.n_points
        cand_S, cand_F = S_force[contact], F_all[contact]
        # select by the variance at the neighbours' mean state, not at the sample's own noisy
        # state: picking the widest-bound samples by their measured penetration would pick
        # those whose noise pushed it up, and teach the GP an optimistic force
        ranked = self._gp_states(neighbour_mean(S_force, SELECTION_HALF_WINDOW)[contact])
        chosen = self.force_gp.greedy_select(ranked, min(budget, room))
        self._raw_S = np.vstack([self._raw_S, cand_S[chosen]])
        self._force_F = np.concatenate([self._force_F, cand_F[chosen]])
        self._set_force_data()
        if cfg.fit_amplitude or self.theta_box is not None:
            # hyper-parameters (and, GPRaCBF, the trend within Theta) by likelihood
            grid = (FitGrid(tuple(np.geomspace(cfg.amplitude_floor, 100.0, 13).tolist()))
                    if cfg.fit_amplitude else FitGrid((1.0,), (1.0,), (1.0,)))
            if math.isfinite(self._free_below) and cfg.fit_amplitude:
                # a damping measured by an onset's jump that stood clear of the noise (which
                # set _free_below): where the data cannot tell damping
                # from stiffness the damping's upper value is its amplitude's, which must then
                # reach what was measured
                b_trend = float((self.theta_box[0] if self.theta_box is not None
                                 else self.bound.theta)[1])
                need = (self._onset_damping - b_trend) / cfg.beta / self.force_amplitudes[1]
                if need > grid.amplitude_2[0]:
                    grid = FitGrid(grid.amplitude_1, tuple(sorted(
                        {need, *(f for f in grid.amplitude_2 if f > need)})), grid.length_x)
            self.bound.theta = self.force_gp.fit(
                self._force_F, self.force_amplitudes, self._base_length_scales(), grid,
                self.bound.theta, self.theta_box)
        self._estimate_damping()
        accel_added = self._learn_accel(S_all, F_all, U_all, modes, dt, budget)
        after = self.bound.static_value_at(x_probe) if len(x_probe) else np.zeros(0)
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
                "shift_m": self.shift, "damping_Ns_per_m": self.damping,
                "tare_N": self.bias if self.tared else None,
                "learning_status": self.learning_status}

    def _learn_accel(self, S: np.ndarray, F: np.ndarray, U: np.ndarray, modes: np.ndarray,
                     dt: float, budget: int) -> int:
        cfg = self.cfg
        W = cfg.accel_window
        room = cfg.max_points - self.accel_gp.n_points
        if len(U) <= W or room <= 0:
            return 0
        starts = np.arange(0, len(U) - W, cfg.candidate_stride)
        # windows inside one mode only: the fallback's switches are not the model's
        switches = np.concatenate([[0], np.cumsum(modes[1:] != modes[:-1])])
        starts = starts[(switches[starts] == switches[starts + W])
                        & (modes[starts] != NOT_A_SAMPLE)]
        if not len(starts):
            return 0
        y_mean = held_mean((U + F) / self.mass, starts, W)  # the commanded acceleration
        U_mean = held_mean(U, starts, W)
        S_mean = trapezoid_mean(S, starts, W)
        a_meas = (S[starts + W, 1] - S[starts, 1]) / (W * dt)
        z = a_meas - y_mean
        # a residual far beyond the prior's reach is not the inner loop's error but a jump of
        # the axis itself (the normal turning at an edge, a mode switch): not learned
        plausible = np.abs(z) <= ACCEL_OUTLIER * np.hypot(self.accel_amplitudes[0],
                                                          self.accel_amplitudes[1] * np.abs(U_mean))
        S_mean, U_mean, z = S_mean[plausible], U_mean[plausible], z[plausible]
        if not len(z):
            return 0
        chosen = self.accel_gp.greedy_append(S_mean, U_mean, z, min(budget, room))
        if cfg.fit_amplitude and chosen:
            self.accel_gp.fit_amplitudes(self.accel_amplitudes, ACCEL_AMPLITUDE_FACTORS)
        return len(chosen)

    # -- outputs --------------------------------------------------------------------------
    def assumptions(self) -> list[Assumption]:
        """Each assumption of the guarantee with what the checks found and what was done."""
        est = self._estimates
        out = []
        onset = est.get("contact_onset_m")
        declared = self.cfg.surface_uncertainty
        if onset is None:
            out.append(Assumption(
                "surface position", None if not self.surface_events else False,
                "no contact onset in the data", "the bound starts force_bound."
                "surface_uncertainty early" + (f"; {self.surface_events} readings of a "
                                               f"closer surface" if self.surface_events else "")))
        else:
            closer = -float(onset)  # type: ignore[arg-type]
            out.append(Assumption(
                "surface position", closer <= declared and not self.surface_events,
                f"contact onset {closer * 1e3:+.4f} mm closer than believed (declared at most "
                f"{declared * 1e3:.3f} mm), {self.surface_events} readings in free space",
                f"the bound starts at the onset: shift {self.shift * 1e3:.4f} mm"))
        b = est.get("damping_estimate_Ns_per_m")
        se = est.get("damping_se_Ns_per_m")
        out.append(Assumption(
            "damping within |h_0'| / alpha_1", self.damping_ok,
            "the prior only (no force samples)" if b is None else
            f"estimated {float(b):.3g} +- {float(se):.3g} N s/m, upper value "  # type: ignore[arg-type]
            f"{self.damping:.3g} (accepted up to {self.cfg.damping_bound:g})",
            f"alpha_1 = {self.alpha1:.3g} 1/s for a damping of {self.damping:.3g} N s/m"
            + ("" if self.damping_ok else "; the filter holds instead of pressing")))
        if self.tare_noise_std is None:
            out.append(Assumption(
                "force sensor noise as declared", None, "no tare: no free-space samples",
                "the declared std-dev is used"))
        else:
            out.append(Assumption(
                "force sensor noise as declared", self.noise_events == 0,
                f"the last tare's readings {self.tare_noise_std:.4g} N std-dev (declared "
                f"{self.declared_noise_std:.4g} N); {self.noise_events} tares beyond "
                f"{NOISE_TEST_FACTOR:g} times it",
                f"the filter and its safeguard count {self.force_noise_std:.4g} N"))
        history = list(self.tare_history)
        if self._episode and not self._tare_logged:  # the episode under way (or reported)
            history.append(self.bias if self.tared else None)
        tares = [t for t in history if t is not None]
        out.append(Assumption(
            "force sensor unbiased", None if not tares else True,
            f"tared in free space in {len(tares)} of {len(history)} episodes"
            + (f", bias {tares[-1]:+.4f} N" if tares else ""),
            "the tare is subtracted from every reading" if tares else
            "not checked: no free-space samples at the start (give the start a gap)"))
        sensor = self.sensor
        out.append(Assumption(
            "force sensor dynamics modelled", True,
            "none" if sensor is None or sensor.identity else
            f"low-pass gain {sensor.gain:.3g} per step, delay {sensor.delay_steps} steps",
            "the samples' states and the bound pass through the same dynamics"))
        out.append(Assumption(
            "force slope within the rate cap's kappa", None,
            f"not checked: the TRUE slope is taken within {SLOPE_FACTOR:g} times the bound's "
            f"steepest ({self._steepest:.4g} N/m over the data); the cap acts where the "
            f"penetration is the noisier sensor, and on any plant beyond the bound's reach "
            f"(x' > {self.x_reach * 1e3:.4g} mm, force_bound.extrapolation_margin)",
            f"the reading's rate cap set the speed in {self.cap_steps} steps over every "
            f"episode" if self.cfg.measured_cap else "the rate cap is off "
            "(force_bound.measured_cap)"))
        if self.bound_readings:
            out.append(Assumption(
                "one contact on the axis", False,
                f"{self.bound_readings} readings over every episode bounded several contacts' "
                f"summed force (smallest projection {self.min_projection:.3f})",
                "not learned; judged by the guard alone and capped on the reading, its noise "
                "and slope 1 / projection times the sensor's and the law's"))
        if self.off_model_steps:
            out.append(Assumption(
                "the axis's models are the axis's alone", None,
                f"{self.off_model_steps} steps over every episode were marked off the axis's "
                f"models (AxisState.off_model; on MuJoCo: another part within the guards' "
                f"reach, where the guards act on the tool and the axis may switch parts)",
                "not learned: neither a force nor an acceleration sample, nor a window "
                "across them"))
        out.append(Assumption(
            "the bound holds", None, "checked every step against the sensor",
            "the safeguard falls back on a contradiction (fallback_events)"))
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The static bound over penetration (believed coordinates) and the residual at rest."""
        x_max = max(0.015, 1.2 * float(np.max(self._raw_S[:, 0]))) if len(self._force_F) \
            else 0.015
        x = np.linspace(-self.shift, x_max, 121)
        xp = x + self.shift
        S = np.column_stack([xp, np.zeros_like(x)])
        mu, sd = self.force_gp.predict_batch(S)
        return {"gp_slice_x": x, "gp_slice_u": np.zeros_like(x), "gp_slice_mu": mu,
                "gp_slice_sigma": sd, "force_bound_x": x,
                "force_bound_static": self.bound.static_value_at(xp)}

    def stats(self) -> dict[str, object]:
        """GP and trend numbers for the summary, and the assumptions as checked."""
        return {"gp_points": self.force_gp.n_points,
                "accel_gp_points": self.accel_gp.n_points, "beta": self.cfg.beta,
                "beta_mode": "constant", "accel_beta": self.cfg.accel_beta,
                "gp_amplitudes": list(self.force_gp.amplitudes),
                "gp_length_scales": self.force_gp.length_scales.tolist(),
                "accel_gp_amplitudes": list(self.accel_gp.amplitudes),
                "theta_hat_final": self.bound.theta.tolist(), "alpha1": self.alpha1,
                "shift_m": self.shift, "damping_Ns_per_m": self.damping,
                "trusted_depth_m": self.x_trust, "reach_depth_m": self.x_reach,
                "rate_cap_steps": self.cap_steps,
                "off_model_steps": self.off_model_steps, "learning_status": self.learning_status,
                "assumptions": [a.to_dict() for a in self.assumptions()]}


class ForceBoundGPCBF(ForceBoundFilter):
    """GPCBF on the force bound: the trend fixed at the model ``theta_0``."""

    name = "gpcbf"


class ForceBoundGPRaCBF(ForceBoundFilter):
    """GPRaCBF on the force bound: the trend adapted within ``Theta`` between episodes."""

    name = "gpracbf"
