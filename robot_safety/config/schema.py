"""The scenario schema: one frozen dataclass per config section, ``ScenarioConfig`` the whole.

Every field carries its default, its documentation and its rule (:func:`~robot_safety.config.
fields.setting`); plants, filters and contact laws registered with a section of their own add
theirs (:meth:`ScenarioConfig.section`, :func:`registered_sections`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, TypeVar

from robot_safety.config.fields import _f
from robot_safety.errors import ConfigError, did_you_mean
from robot_safety.registry import CONTACT_LAWS, PAPER_FILTERS, SECTION_REGISTRIES, SOLVERS

#: Most control steps one episode may take (an hour at 1 kHz).
MAX_STEPS: int = 3_600_000


@dataclass(frozen=True)
class SimConfig:
    """Simulation timing."""

    dt: float = _f(0.001, doc="control period [s]", ge=1e-5, le=0.05)
    duration: float = _f(10.0, doc="episode horizon [s]", gt=0.0, le=600.0)

    @property
    def n_steps(self) -> int:
        """Control steps in one episode."""
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class ContactTrueConfig:
    """The TRUE contact law of the simulated surface."""

    law: str = _f("kelvin_voigt", choices=CONTACT_LAWS.names,
                  doc="TRUE contact law (eq. 43 or 46; robot_safety.contact.CONTACT_LAWS)")
    k: float = _f(1000.0, doc="stiffness [N/m] (Hunt-Crossley: [N/m^n])", gt=0.0)
    b: float = _f(10.0, doc="damping [N s/m]", ge=0.0)
    n: float = _f(1.0, doc="Hunt-Crossley exponent [-]", gt=0.0, le=3.0)
    layer_depth: float = _f(0.005, doc="layered law: depth of the soft top layer (stiffness k, "
                            "damping b) [m]", gt=0.0, le=0.1)
    k_deep: float = _f(20000.0, doc="layered law: stiffness of the substrate below the layer "
                       "[N/m]", gt=0.0)


@dataclass(frozen=True)
class ContactModelConfig:
    """The Kelvin-Voigt model every controller believes (eq. 42): theta_hat(0) = [k, b]."""

    k: float = _f(1080.0, doc="model stiffness [N/m]", gt=0.0)
    b: float = _f(20.0, doc="model damping [N s/m]", gt=0.0)


@dataclass(frozen=True)
class ContactConfig:
    """True contact law and the controllers' model of it."""

    true: ContactTrueConfig = field(default_factory=ContactTrueConfig)
    model: ContactModelConfig = field(default_factory=ContactModelConfig)
    surface_offset: float = _f(0.0, doc="the TRUE surface lies this far closer along the normal "
                               "than the controllers believe (negative: farther) [m]",
                               ge=-0.01, le=0.01)


@dataclass(frozen=True)
class PointMassConfig:
    """The paper's 1-D plant (eq. 44): ``m xddot = u + f_c``."""

    mass: float = _f(1.0, doc="axis mass m [kg]", gt=0.0)
    x0: float = _f(0.0, doc="initial penetration [m]", ge=-0.1, le=0.1)
    xdot0: float = _f(0.0, doc="initial penetration rate [m/s]")
    force_noise_std: float = _f(0.02, doc="force sensor noise [N]", ge=0.0)
    position_noise_std: float = _f(0.0, doc="penetration sensor noise [m]", ge=0.0)
    velocity_noise_std: float = _f(0.0, doc="penetration-rate sensor noise [m/s]", ge=0.0)
    substeps: int = _f(10, doc="integration substeps per control period", ge=1, le=1000)


@dataclass(frozen=True)
class ProfileConfig:
    """Desired force ``f_d(t)``: piecewise-linear through (times, forces), plus a sinusoid."""

    times: list[float] = _f([0.0, 1.0, 3.0, 4.0, 10.0], doc="knot times [s]")
    forces: list[float] = _f([-1.0, -12.0, -12.0, -6.5, -6.5], doc="knot forces [N]")
    sine_amplitude: float = _f(3.0, doc="sinusoid amplitude added after sine_start [N]", ge=0.0)
    sine_frequency: float = _f(0.4, doc="sinusoid frequency [Hz]", ge=0.0)
    sine_start: float = _f(5.0, doc="sinusoid start time [s]", ge=0.0)


@dataclass(frozen=True)
class NominalConfig:
    """Nominal force controller: ``u = -f_d + kp e + ki int(e) - kd xdot``, ``e = f_meas - f_d``."""

    kp: float = _f(2.0, doc="proportional gain [-]", ge=0.0)
    ki: float = _f(10.0, doc="integral gain [1/s]", ge=0.0)
    kd: float = _f(40.0, doc="rate damping [N s/m]", ge=0.0)


@dataclass(frozen=True)
class FilterConfig:
    """Settings shared by every safety filter."""

    barrier: str = _f("model", choices=("model", "measured", "force_bound"),
                      doc="h on the model force (paper), on the measured force, or (gpcbf, "
                      "gpracbf) on a certified lower bound of the true force")
    alpha: float = _f(50.0, doc="linear class-K gain alpha(h) = alpha h [1/s]", gt=0.0)
    acbf_alpha: float = _f(0.0, doc="aCBF class-K gain; 0 is Taylor & Ames' condition [1/s]",
                           ge=0.0)
    u_min: float = _f(-50.0, doc="input lower bound [N]")
    u_max: float = _f(50.0, doc="input upper bound [N]")
    solver: str = _f("auto", choices=lambda: ("auto", *SOLVERS.names()),
                     doc="auto: the exact closed form (QP and SOCP); proxsuite (QP only), "
                     "clarabel and cvxpy are cross-checked alternatives "
                     "(robot_safety.solvers.SOLVERS)")


@dataclass(frozen=True)
class AdaptationConfig:
    """Parameter adaptation (eq. 26) and the RaCBF tightening (eq. 9, 27)."""

    gamma: list[float] = _f([6.0e4, 625.0], doc="diagonal of Gamma (per parameter: the "
                            "tightening 0.5 vartheta^T Gamma^-1 vartheta must be <= h_r0)",
                            length=2)
    theta_min: list[float] = _f([900.0, 5.0], doc="lower corner of the parameter box Theta",
                                length=2)
    theta_max: list[float] = _f([1200.0, 30.0], doc="upper corner of the parameter box Theta",
                                length=2)
    h_r0: float = _f(2.0, doc="h_r level of condition (27) [N]", gt=0.0)
    smid: bool = _f(False, doc="set-membership identification shrinking Theta (and vartheta)")
    smid_tolerance: float = _f(0.1, doc="SMID bound on |f_meas - model force| [N]", gt=0.0)
    smid_period: int = _f(250, doc="control steps between SMID updates", ge=10)


@dataclass(frozen=True)
class GPConfig:
    """GP on the barrier residual with the ADP compound kernel (Def. 3.1)."""

    length_scales: list[float] = _f([0.004, 0.05], doc="SE length scales on [x, xdot]", gt=0.0,
                                    length=2)
    amplitude: list[float] = _f([20.0, 0.5], doc="SE std-devs of k_1 (bias) and k_2 (u)", gt=0.0,
                                length=2)
    fit_amplitude: bool = _f(True, doc="fit the amplitudes by marginal likelihood per episode")
    noise_std: float = _f(1.0, doc="observation noise sigma_n of the residual [N/s]", ge=1e-6)
    beta_mode: str = _f("constant", choices=("constant", "theorem"),
                        doc="gp.beta, or Theorem 3.2 from rkhs_bound, delta and the data")
    beta: float = _f(2.0, doc="constant beta", gt=0.0, le=1e4)
    rkhs_bound: float = _f(1.0, doc="B of Theorem 3.2", gt=0.0)
    delta: float = _f(0.05, doc="failure probability of Theorem 3.2", gt=0.0, lt=1.0)
    max_points: int = _f(300, doc="maximum number of GP data points", ge=1, le=5000)
    data: str = _f("measured", choices=("measured", "oracle"),
                   doc="residual from measured signals or the paper's oracle Delta + eps")
    rate_window: int = _f(20, doc="window [steps] of the measured barrier-rate difference",
                          ge=1, le=10000)
    candidate_stride: int = _f(5, doc="steps between candidate data windows", ge=1)


@dataclass(frozen=True)
class ForceBoundConfig:
    """The certified barrier on a lower bound of the TRUE force (``filter.barrier = force_bound``).

    A Kelvin-Voigt trend plus a GP on the force residual (stiffness and damping errors varying
    over the state) learned from the force sensor, an exponential CBF of relative degree two on
    the bound, and an ADP-kernel GP on the outer loop's acceleration residual ``w(s, u)`` (the
    cone of the SOCP).
    """

    alpha1: float = _f(2.0, doc="smallest exponential-CBF gain of h_0 the damping may ask "
                       "for; below it the damping check fails [1/s]", gt=0.0)
    alpha1_max: float = _f(200.0, doc="largest gain of h_0: per episode alpha_1 = min |h_0'| / "
                           "b over the bound (b: the damping's upper confidence value from the "
                           "force GP, read at the rate the gain admits), at most alpha1_max "
                           "[1/s]", gt=0.0)
    damping_bound: float = _f(500.0, doc="largest surface damping the filter accepts: an upper "
                              "estimate beyond it fails the damping check (the filter holds) "
                              "[N s/m]", gt=0.0)
    speed_gain: float = _f(400.0, doc="gain of the speed envelope's velocity barrier: an "
                           "unlearned acceleration error d leaves d / speed_gain of overspeed "
                           "[1/s]", gt=0.0, le=1000.0)
    alpha2: float = _f(50.0, doc="exponential-CBF gain of psi [1/s]", gt=0.0)
    max_speed: float = _f(0.05, doc="largest penetration rate the filter admits (a velocity "
                          "barrier with gain alpha2; bounds the curvature term of the CBF) "
                          "[m/s]", gt=0.0)
    explore_speed: float = _f(0.005, doc="largest penetration rate where the bound goes beyond "
                              "its data by more than explore_margin, and on first contact "
                              "[m/s]", gt=0.0)
    explore_margin: float = _f(0.0, doc="force beyond the deepest sample the bound is trusted "
                               "at full speed (0: up to the data) [N]", ge=0.0)
    extrapolation_margin: float = _f(0.5, doc="force beyond the most negative force sample up "
                                     "to which the bound alone sets the rate in contact; "
                                     "further (where the bound extrapolates its data) the "
                                     "force reading caps it too, as measured_cap does (a "
                                     "margin beyond the part's forces: never) [N]", ge=0.0)
    measured_cap: bool = _f(True, doc="in contact, also cap the penetration rate on the force "
                            "sensor: xdot <= alpha_1 (f_meas - f_limit - beta sigma_f - 4 s) / "
                            "kappa with s the TRUE force's jitter (the readings' spread beyond "
                            "the noise) and kappa twice the steepest slope of the bound, where "
                            "the penetration's noise through kappa exceeds the reading's (a "
                            "stiff part's limit held on the reading, not on its noisy "
                            "penetration)")
    reading_robust: bool = _f(True, doc="where the reading caps the rate (measured_cap), the "
                              "barrier is robust to the reading's noise (beta sigma_f) instead "
                              "of the penetration's seen through the bound's slope (beta "
                              "sigma_x |h_0'|), if smaller: a stiff part is pressed to the "
                              "reading's resolution, not the joints'")
    impact_budget: float = _f(1.0, doc="force a contact may overshoot its detection by where "
                              "the data know the contact point: the contact speed keeps k v tau "
                              "+ b v within it (explore_speed where they do not) [N]", gt=0.0)
    brake_accel: float = _f(5.0, doc="deceleration of the speed envelope from max_speed down "
                            "to explore_speed [m/s^2]", gt=0.0)
    surface_uncertainty: float = _f(2e-4, doc="how much closer than believed the surface may "
                                    "be before any data (the bound starts that early) [m]",
                                    ge=0.0, le=0.01)
    beta: float = _f(2.0, doc="confidence scale of the force bound", gt=0.0, le=10.0)
    length_scales: list[float] = _f([0.01, 0.05], doc="SE length scales of the force residual "
                                    "[m, m/s]: the stiffness error varies over x alone, the "
                                    "damping error over [x, xdot]; x's is also at most three "
                                    "times the data's depth, and fitted at 0.1x, 0.3x, 1x of "
                                    "that",
                                    length=2, gt=0.0)
    amplitude: list[float] = _f([1000.0, 20.0], doc="prior std of the stiffness error [N/m] and "
                                "the damping error [N s/m]", length=2, gt=0.0)
    noise_std: float = _f(0.03, doc="force-sample noise of the residual GP [N] (at least the "
                          "force sensor's)", ge=1e-6)
    stiffness_floor: float = _f(0.0, doc="floor of the stiffness error's posterior std [N/m]",
                                ge=0.0)
    force_floor: float = _f(0.02, doc="floor of the force bound's std, reached beyond "
                            "force_floor_onset [N]", ge=0.0)
    force_floor_onset: float = _f(0.5, doc="force over which the floor sets in from the contact "
                                  "point (none there), at the data's stiffness [N]", gt=0.0)
    fit_amplitude: bool = _f(True, doc="fit both GPs' amplitudes by marginal likelihood per "
                             "episode (grid amplitude_floor-100x of the prior)")
    amplitude_floor: float = _f(0.1, doc="smallest fitted stiffness-error amplitude, as a "
                                "fraction of the prior's: beyond the data the bound widens at "
                                "least this fast [-]", gt=0.0, le=1.0)
    accel_length_scales: list[float] = _f([0.004, 0.05], doc="SE length scales of the "
                                          "acceleration-residual GP [m, m/s]", length=2, gt=0.0)
    accel_amplitude: list[float] = _f([0.5, 0.01], doc="prior std of w's bias [m/s^2] and of "
                                      "its input gain [m/s^2/N]", length=2, gt=0.0)
    accel_noise_std: float = _f(0.05, doc="noise of the windowed acceleration samples [m/s^2]",
                                gt=0.0)
    accel_beta: float = _f(2.0, doc="confidence scale of the acceleration residual", ge=0.0,
                           le=10.0)
    accel_window: int = _f(20, doc="window [steps] of the measured acceleration difference",
                           ge=1, le=1000)
    candidate_stride: int = _f(5, doc="steps between candidate data points", ge=1)
    max_points: int = _f(400, doc="maximum data points of each GP", ge=1, le=5000)
    points_per_episode: int = _f(40, doc="data points each GP adds per episode (an online "
                                 "re-fit a quarter of it)", ge=1)
    converge_tol: float = _f(0.02, doc="learning has converged when an episode's data moved "
                             "the bound by less than this (mean over its contact states) [N]",
                             gt=0.0)


@dataclass(frozen=True)
class BaselinesConfig:
    """The practitioner baselines ``clip``, ``saturate`` and ``energy_tank``: one margin each.

    Each margin is how far inside the limit the baseline aims, in newtons, so the three compare
    at equal margins. The default 0.5 N is about 6 % of the paper's 8 N limit and 25 times the
    force sensor's noise (0.02 N).
    """

    clip_margin: float = _f(0.5, doc="clip: the nominal controller's force reference is clipped "
                            "at f_limit + clip_margin [N]", ge=0.0)
    saturate_margin: float = _f(0.5, doc="saturate: the commanded normal force is limited to "
                                "-f_limit - saturate_margin [N]", ge=0.0)
    tank_margin: float = _f(0.5, doc="energy_tank: the tank holds (-f_limit - tank_margin)^2 / "
                            "(2 contact.model.k), the model spring's energy at that force [N]",
                            ge=0.0)


@dataclass(frozen=True)
class LearningConfig:
    """Episodic safe learning (Remark 4.1)."""

    max_episodes: int = _f(12, doc="episode cap", ge=1, le=200)
    min_episodes: int = _f(3, doc="episodes run before a complete one may end learning",
                           ge=1, le=200)
    points_per_episode: int = _f(40, doc="data points added after each episode", ge=1)


@dataclass(frozen=True)
class FallbackConfig:
    """The safety layer's own monitor and fallback (learning filters; every loop gets it).

    A learning filter watches its sensor every step. When the mean of the last ``window``
    measured margins ``f_meas - f_limit`` falls below ``guard_margin`` plus ``sigmas`` noise
    std-devs of that mean (a certified filter: below ``guard_margin`` minus them, i.e. a crossing
    beyond the noise), when the force sensor reads below the filter's certified bound by more
    than that, or when one of its assumption checks fails, it retracts along the normal with
    ``retract_authority`` of the input range until the measured force is back above
    ``release_fraction`` of the limit and the tool moves out, then holds still until its bound
    is re-learned (the next episode). No episode is cut off.
    """

    enabled: bool = _f(True, doc="learning filters retract and hold when their sensor "
                       "contradicts them or an assumption check fails")
    window: int = _f(10, doc="steps averaged by the monitor's tests", ge=1, le=1000)
    sigmas: float = _f(4.0, doc="noise std-devs of a window mean in the monitor's tests [-]",
                       ge=0.0, le=20.0)
    instant_sigmas: float = _f(6.0, doc="noise std-devs of a single reading beyond which the "
                               "guard or the contradiction test acts at once [-]", gt=0.0,
                               le=100.0)
    guard_margin: float = _f(0.0, doc="measured-margin level of the guard (paper filters: "
                             "act before the window mean of f_meas - f_limit falls below it) "
                             "[N]")
    retract_authority: float = _f(1.0, doc="fraction of the input range (towards filter.u_min) "
                                  "commanded while retracting [-]", gt=0.0, le=1.0)
    release_fraction: float = _f(0.5, doc="retract until the measured force is above this "
                                 "fraction of f_limit and the tool moves out [-]", ge=0.0,
                                 lt=1.0)
    hold_gain: float = _f(200.0, doc="velocity gain of the hold after a retraction: the hold's "
                          "damping m hold_gain, enough for a 1e5 N/m part on the arm's 2 kg "
                          "axis with one control period of sensor lag [1/s]", gt=0.0)
    hold_speed: float = _f(0.005, doc="fastest the hold moves in (back into contact) [m/s]",
                           gt=0.0)
    hold_kp: float = _f(0.0, doc="the hold's proportional gain on its force error (0: the "
                        "surface's own stiffness closes the loop, stable on any part) [-]",
                        ge=0.0)
    hold_ki: float = _f(20.0, doc="the hold's integral gain on its force error [1/s]", ge=0.0)
    relearn_after: float = _f(0.2, doc="a filter that learns online re-fits its bound on the "
                              "episode's data after this long in the hold, and takes over "
                              "again when the data then agree with it [s]", gt=0.0)
    max_resumes: int = _f(3, doc="take-overs after a re-fit per episode (0: hold until the "
                          "episode ends)", ge=0, le=100)


@dataclass(frozen=True)
class SensorConfig:
    """The force sensor's dynamics (every plant): anti-aliasing low-pass and latency."""

    force_lowpass_hz: float = _f(0.0, doc="first-order low-pass cut-off of the force signal "
                                 "(0: none) [Hz]", ge=0.0)
    force_delay_steps: int = _f(0, doc="latency of the force signal [control periods]", ge=0,
                                le=1000)
    tare_steps: int = _f(50, doc="free-space samples a certified filter averages to tare the "
                         "force sensor at the start of each episode (0: no tare)", ge=0,
                         le=100000)


@dataclass(frozen=True)
class PlaneConfig:
    """Contact plane for the arm."""

    point: list[float] = _f([0.0, 0.0, 0.0], doc="offset of the plane point from the start "
                            "TCP projection [m]", length=3)
    normal: list[float] = _f([0.0, 0.0, 1.0], doc="outward unit normal (normalised)", length=3)
    gap: float = _f(0.002, doc="initial TCP distance above the plane [m]", ge=0.0, le=0.2)


@dataclass(frozen=True)
class ModelErrorConfig:
    """Model error w_r of the inner loop (all zero-able)."""

    mass_scale: float = _f(0.05, doc="relative link-mass error (std, per link)", ge=0.0, lt=0.9)
    inertia_scale: float = _f(0.05, doc="relative inertia error (std)", ge=0.0, lt=0.9)
    com_offset: float = _f(0.005, doc="COM offset error (std) [m]", ge=0.0, le=0.1)
    viscous_friction: float = _f(0.2, doc="unmodelled joint viscous friction [N m s/rad]",
                                 ge=0.0)
    coulomb_friction: float = _f(0.1, doc="unmodelled joint Coulomb friction [N m]", ge=0.0)
    q_noise_std: float = _f(1e-5, doc="joint position noise [rad]", ge=0.0)
    v_noise_std: float = _f(1e-4, doc="joint velocity noise [rad/s]", ge=0.0)
    force_noise_std: float = _f(0.02, doc="force sensor noise [N]", ge=0.0)


@dataclass(frozen=True)
class ArmConfig:
    """A serial arm simulated in Pinocchio (``plant = "arm"``): which robot, and its loops."""

    robot: str = _f("panda", doc="robot: a bundled spec (panda, ur5, xarm7, kinova; robot-safety "
                    "list --robots) or any example-robot-data name with arm.frame")
    urdf: str = _f("", doc="a URDF file to use instead of arm.robot (needs arm.frame)")
    package_dirs: list[str] = _f([], doc="folders package:// mesh paths of arm.urdf resolve "
                                 "against (default: the URDF's folder)")
    locked_joints: list[str] = _f([], doc="joints held at their neutral position (default: "
                                  "the robot spec's, e.g. the Panda's fingers)")
    frame: str = _f("", doc="contact frame, its z axis the tool axis (default: the spec's)")
    q0: list[float] = _f([], doc="start posture, one value per kept joint [rad] (default: "
                         "the spec's; without one, found by inverse kinematics)")
    tcp_start: list[float] = _f([], doc="start position of the contact frame in the world [m], "
                                "3 values, the plane arm.plane.gap below it: inverse kinematics "
                                "finds the posture (tool axis along -arm.plane.normal) instead "
                                "of arm.q0 (default: 0.5 of the arm's reach in front of its "
                                "first joint, at its height)")
    axis_mass: float = _f(2.0, doc="outer-loop axis mass m_d [kg]", gt=0.0)
    kp_pose: float = _f(400.0, doc="task PD stiffness of the 5 held axes [1/s^2]", ge=0.0)
    kd_pose: float = _f(40.0, doc="task PD damping of the 5 held axes [1/s]", ge=0.0)
    kp_posture: float = _f(25.0, doc="null-space posture stiffness [1/s^2]", ge=0.0)
    kd_posture: float = _f(10.0, doc="null-space posture damping [1/s]", ge=0.0)
    substeps: int = _f(1, doc="plant substeps per control period", ge=1, le=100)
    model_error_seed: int = _f(7, doc="seed of the perturbed controller model", ge=0)
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    model_error: ModelErrorConfig = field(default_factory=ModelErrorConfig)


@dataclass(frozen=True)
class FaultsConfig:
    """Injected sensor and actuator faults (all off by default) and the sensor guard's limit."""

    force_nan_rate: float = _f(0.0, doc="probability per sample that the force reads NaN",
                               ge=0.0, le=1.0)
    force_spike_rate: float = _f(0.0, doc="probability per sample of a force spike", ge=0.0,
                                 le=1.0)
    force_spike_N: float = _f(20.0, doc="size of a force spike (random sign) [N]", ge=0.0,
                              le=1e4)
    force_bias_N: float = _f(0.0, doc="constant bias of the force sensor [N]", ge=-100.0,
                             le=100.0)
    joint_nan_rate: float = _f(0.0, doc="probability per sample that the joint encoders (point "
                               "mass: the penetration sensor) read NaN", ge=0.0, le=1.0)
    torque_scale: float = _f(1.0, doc="actuator gain: applied = torque_scale x commanded "
                             "(point mass: the force)", gt=0.0, le=2.0)
    max_force_jump_N: float = _f(0.0, doc="sensor guard: a force sample that jumps further "
                                 "from the last accepted one is rejected [N]; 0: no spike test "
                                 "(non-finite readings are always rejected)", ge=0.0)


@dataclass(frozen=True)
class MujocoToolConfig:
    """The tool on the contact frame (its z axis into the part) in the MuJoCo world."""

    shape: str = _f("sphere", choices=("sphere", "disc"), doc="a ball tip whose lowest point is "
                    "the TCP, or a flat disc whose face is centred at the TCP (not with "
                    "mujoco.box: its rim meets the edges unseen)")
    radius: float = _f(0.01, doc="ball or disc radius [m]", gt=0.0, le=0.2)
    thickness: float = _f(0.005, doc="disc thickness along the tool axis [m]", gt=0.0, le=0.2)
    mass: float = _f(0.2, doc="tool mass [kg] (a solid of its shape; the wrist sensor weighs it, "
                     "the controller knows it)", ge=0.0, le=20.0)


@dataclass(frozen=True)
class MujocoPlaneConfig:
    """A table: the half-space below a plane (TRUE pose, world frame)."""

    enabled: bool = _f(True, doc="put the plane in the world")
    point: list[float] = _f([0.5, 0.0, 0.15], doc="a point of the surface [m]", length=3)
    normal: list[float] = _f([0.0, 0.0, 1.0], doc="outward normal (normalised)", length=3)


@dataclass(frozen=True)
class MujocoBoxConfig:
    """A box (TRUE pose, world frame): a plate whose edge a path crosses."""

    enabled: bool = _f(False, doc="put the box in the world")
    center: list[float] = _f([0.5, 0.05, 0.1515], doc="centre [m]", length=3)
    half_sizes: list[float] = _f([0.1, 0.05, 0.0015], doc="half extents along the box axes [m]",
                                 length=3, gt=0.0)
    rpy: list[float] = _f([0.0, 0.0, 0.0], doc="roll, pitch, yaw of the box axes [rad]",
                          length=3)


@dataclass(frozen=True)
class MujocoCylinderConfig:
    """A solid capped cylinder (TRUE pose, world frame): a curved part."""

    enabled: bool = _f(False, doc="put the cylinder in the world")
    center: list[float] = _f([0.5, 0.0, 0.05], doc="centre [m]", length=3)
    axis: list[float] = _f([0.0, 1.0, 0.0], doc="axis direction (normalised)", length=3)
    radius: float = _f(0.1, doc="radius [m]", gt=0.0)
    half_length: float = _f(0.15, doc="half length along the axis [m]", gt=0.0)


@dataclass(frozen=True)
class MujocoSphereConfig:
    """A solid ball (TRUE pose, world frame): a doubly curved part."""

    enabled: bool = _f(False, doc="put the sphere in the world")
    center: list[float] = _f([0.5, 0.0, 0.05], doc="centre [m]", length=3)
    radius: float = _f(0.1, doc="radius [m]", gt=0.0)


@dataclass(frozen=True)
class MujocoPathConfig:
    """The tool's task along the part: approach and press at ``start``, then follow the path.

    The reference of the tool's centre moves along the believed surface (offset by the tool's
    radius) with a trapezoidal speed profile; the tool axis follows the believed normal at the
    tool.
    """

    kind: str = _f("none", choices=("none", "line", "arc"), doc="none: press at start; line: "
                   "from start to end; arc: about the axis through center, length along it")
    start: list[float] = _f([0.5, 0.0, 0.15], doc="surface point the tool starts above "
                            "(mujoco.start_gap) and presses at; the path's start [m]", length=3)
    end: list[float] = _f([0.5, 0.1, 0.15], doc="line: the path's end on the surface [m]",
                          length=3)
    center: list[float] = _f([0.5, 0.0, 0.05], doc="arc: a point of its axis [m]", length=3)
    axis: list[float] = _f([0.0, 1.0, 0.0], doc="arc: its axis (right-hand rotation from "
                           "start) [-]", length=3)
    length: float = _f(0.1, doc="arc: length along the surface [m]", gt=0.0, le=10.0)
    speed: float = _f(0.05, doc="tangential speed [m/s]", gt=0.0, le=1.0)
    accel: float = _f(0.5, doc="tangential acceleration of the speed profile [m/s^2]", gt=0.0)
    start_time: float = _f(4.0, doc="time the motion starts [s]", ge=0.0)
    normal_smoothing: float = _f(0.05, doc="time constant of the low-pass on the believed normal "
                                 "at the tool that the tool axis follows [s] (0: none)", ge=0.0,
                                 le=10.0)
    axis_rate: float = _f(1.0, doc="the fastest the tool axis turns towards that normal "
                          "[rad/s] (0: no limit): the wrist realises a turn only as fast as its "
                          "joints' unmodelled armature, damping and dry friction let it, and the "
                          "rest of a faster one spills into the tool's position (a plate's "
                          "edge)", ge=0.0, le=100.0)
    guard_hold: bool = _f(True, doc="while a guard holds the tool back from a part it does "
                          "not touch, the path moves at approach_speed at most: a reference that "
                          "runs on at the path's speed builds a lead the tangential PD throws "
                          "the tool through when the guard lets go (off a plate's far edge, at "
                          "over 100 mm/s)")
    approach_speed: float = _f(0.001, doc="the fastest the path runs the tool into a part it "
                               "does not touch yet (a plate's edge, a wall) [m/s]: the force's "
                               "jump at that impact is about contact.true.b times it", gt=0.0,
                               le=1.0)
    guard_rate: float = _f(20.0, doc="how fast the admitted approach speed grows with the gap "
                           "to such a part [1/s] (the feed rate and the task's guard)", gt=0.0,
                           le=1000.0)
    friction_bound: float = _f(1.0, doc="the largest friction coefficient the controller "
                               "allows the tool's contacts [-]: with several parts touched, "
                               "friction can hide this much of their force from the wrist's "
                               "reading, and the reading's bound counts it; raised to the "
                               "largest ratio the wrist measures on one part where that is "
                               "more", ge=0.0, le=5.0)
    crease_ramp: float = _f(0.001, doc="the gap to a part the tool does not touch yet over "
                            "which the reading's bound on the summed force phases in the corner "
                            "it will make [m] (0: at contact, a jump)", ge=0.0, le=0.05)
    part_tolerance: float = _f(2e-5, doc="how much closer than believed a part may lie [m]: "
                               "the guards count the gap from it", ge=0.0, le=0.01)
    wrench_bound: bool = _f(False, doc="with several parts within reach of a ball tool, also "
                            "bound their summed force by the wrist's whole wrench (its torque "
                            "about the ball's centre is friction's alone) and take the tighter "
                            "bound: exact beside an edge, where the projection reads up to "
                            "twice the force; off by default (docs/method.md, the MuJoCo "
                            "section: a heavy tool on a stiff convex edge then rides the limit)")


@dataclass(frozen=True)
class MujocoConfig:
    """The TRUE world in MuJoCo (``plant = "mujoco"``): the same arm as ``[arm]``, a tool, parts.

    The arm's robot, gains, axis mass, model error (of the controller's model) and sensor noise
    are ``[arm]``'s; its joints' friction here replaces ``arm.model_error``'s; the contact is
    calibrated to ``contact.true.k`` and ``contact.true.b`` per contact point. The workpieces'
    poses are the TRUE ones; the controller believes them ``contact.surface_offset`` farther
    (each surface moved that far inward).
    """

    friction: float = _f(0.3, doc="Coulomb friction coefficient mu of the tool on the parts "
                         "[-] (0: frictionless)", ge=0.0, le=2.0)
    armature: float = _f(0.1, doc="joint armature (reflected rotor inertia) [kg m^2] (MuJoCo "
                         "Menagerie's Panda)", ge=0.0)
    joint_damping: float = _f(1.0, doc="joint viscous damping [N m s/rad] (Menagerie's Panda)",
                              ge=0.0)
    frictionloss: float = _f(0.1, doc="joint dry friction [N m]", ge=0.0)
    substeps: int = _f(1, doc="MuJoCo steps per control period", ge=1, le=100)
    start_gap: float = _f(0.005, doc="start distance of the tool above the believed surface at "
                          "mujoco.path.start, along its normal [m]", ge=0.0, le=0.2)
    accel_lowpass_hz: float = _f(0.0, doc="cut-off of the low-pass on the tool's acceleration "
                                 "(the measured velocity of its centre differenced) that the "
                                 "wrist F/T sensor's inertia compensation uses (0: none) [Hz]",
                                 ge=0.0)
    tool: MujocoToolConfig = field(default_factory=MujocoToolConfig)
    plane: MujocoPlaneConfig = field(default_factory=MujocoPlaneConfig)
    box: MujocoBoxConfig = field(default_factory=MujocoBoxConfig)
    cylinder: MujocoCylinderConfig = field(default_factory=MujocoCylinderConfig)
    sphere: MujocoSphereConfig = field(default_factory=MujocoSphereConfig)
    path: MujocoPathConfig = field(default_factory=MujocoPathConfig)


@dataclass(frozen=True)
class ReplayConfig:
    """Meshcat replay export."""

    fps: float = _f(50.0, doc="playback frame rate [1/s]", gt=0.0, le=1000.0)
    enabled: bool = _f(True, doc="write replay.html on the arm")
    per_filter: bool = _f(False, doc="compare: also write each filter's own replay (a run "
                          "always writes its one); the combined replay holds every filter")


@dataclass(frozen=True)
class SweepConfig:
    """A Monte Carlo study of the scenario (``robot-safety sweep``; the CLI's flags add to it)."""

    runs: int = _f(0, doc="randomized runs per filter (0: give --runs)", ge=0, le=1_000_000)
    seed: int = _f(0, doc="study seed: run i draws from (seed, i)", ge=0)
    vary: list[str] = _f([], doc="KEY=DIST items: uniform(a,b), loguniform(a,b), "
                         "normal(mu,sigma), choice(v1,...); --vary adds or replaces keys")


@dataclass(frozen=True)
class ScenarioConfig:
    """A whole scenario."""

    scenario: str = _f("unnamed", doc="name in outputs (default: the file's stem)")
    plant: str = _f("point_mass", doc="the paper's 1-D plant (point_mass), a serial arm in "
                    "Pinocchio (arm) or in MuJoCo (mujoco); robot_safety.plants.PLANTS")
    seed: int = _f(0, doc="noise seed; episode i uses (seed, i)", ge=0)
    f_limit: float = _f(-8.0, doc="force limit [N]; safe means f_c >= f_limit", lt=0.0)
    filters: list[str] = field(default_factory=lambda: list(PAPER_FILTERS),
                               metadata={"doc": "filters run by compare and sweep (default: "
                                         "the paper's six; robot-safety list names every "
                                         "registered filter)"})
    sim: SimConfig = field(default_factory=SimConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    point_mass: PointMassConfig = field(default_factory=PointMassConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)
    profile: ProfileConfig = field(default_factory=ProfileConfig)
    nominal: NominalConfig = field(default_factory=NominalConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    adaptation: AdaptationConfig = field(default_factory=AdaptationConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    force_bound: ForceBoundConfig = field(default_factory=ForceBoundConfig)
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    extensions: dict[str, Any] = field(default_factory=dict, metadata={
        "registered": True, "doc": "the sections of registered plants, filters and contact laws "
        "that the schema does not hold, by section name (a TOML table each, like the others)"})

    def section(self, name: str, kind: type[S] | None = None) -> Any:
        """The config section ``name``, of the schema or of a registered plant, filter or law.

        ``cfg.section("arm") is cfg.arm``; a registered section is the one built from the TOML
        (its defaults if this config was built before it registered).

        Args:
            name: the section's name, its TOML table ``[name]``.
            kind: when given, the section's dataclass, checked (and the return type for mypy).

        Raises:
            ConfigError: no such section, or one of another dataclass than ``kind``.
        """
        if name in self.extensions:
            value = self.extensions[name]
        elif name in _SCHEMA_SECTIONS:
            value = getattr(self, name)
        else:
            sections = registered_sections()
            if name not in sections:
                known = [*_SCHEMA_SECTIONS, *sections]
                raise ConfigError(f"unknown config section '{name}'{did_you_mean(name, known)} "
                                  f"(sections: {', '.join(known)})")
            value = sections[name]()
        if kind is not None and not isinstance(value, kind):
            raise ConfigError(f"section '{name}' is a {type(value).__name__}, not a "
                              f"{kind.__name__}")
        return value

    def to_dict(self) -> dict[str, Any]:
        """Every key as nested dicts, registered sections as top-level tables: a loadable config."""
        data = dataclasses.asdict(self)
        data.update(data.pop("extensions"))
        return data


S = TypeVar("S")

#: The schema's own sections: ``ScenarioConfig`` fields that are dataclasses.
_SCHEMA_SECTIONS: dict[str, type] = {
    f.name: f.default_factory for f in dataclasses.fields(ScenarioConfig)  # type: ignore[misc]
    if isinstance(f.default_factory, type) and dataclasses.is_dataclass(f.default_factory)}


def registered_sections() -> dict[str, type]:
    """The sections registered plants, filters and contact laws own beyond the schema's.

    A registered section named like a schema section must be that section's dataclass (a
    bundled plant owns ``[arm]``); a name two entries own must have one dataclass.

    Raises:
        ConfigError: a section named like a schema key that is not a section (``plant``), like a
            schema section with another dataclass, or owned twice with two dataclasses.
    """
    out: dict[str, type] = {}
    owner: dict[str, str] = {}
    for registry in SECTION_REGISTRIES:
        for entry in registry.entries():
            if entry.config is None:
                continue
            name, who = entry.section, f"{registry.kind} '{entry.name}'"
            if name in _SCHEMA_SECTIONS:
                if entry.config is not _SCHEMA_SECTIONS[name]:
                    raise ConfigError(f"{who}: section '{name}' is the schema's "
                                      f"{_SCHEMA_SECTIONS[name].__name__}, not "
                                      f"{entry.config.__name__}")
                continue
            if name in ScenarioConfig.__dataclass_fields__:
                raise ConfigError(f"{who}: '{name}' is a key of the scenario, not a free "
                                  f"section name")
            if name in out and out[name] is not entry.config:
                raise ConfigError(f"{who}: section '{name}' is owned by {owner[name]} "
                                  f"already, as {out[name].__name__} (one section, one "
                                  f"dataclass: not {entry.config.__name__})")
            out.setdefault(name, entry.config)
            owner.setdefault(name, who)
    return out
