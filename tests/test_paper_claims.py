"""The paper's claims on its own 1-D plant, through the CLI's code path (run_scenario).

Where a claim does not hold in this simulation the test asserts what does happen and why
(see docs/method.md, 'Results'), rather than being bent to pass.
"""

import json

import numpy as np
import pytest

from robot_safety.config import load_config
from robot_safety.runner import run_scenario

pytestmark = pytest.mark.slow

#: What the GP filters' SOCP solutions resolve of a force [N]: Clarabel's default tolerances
#: (1e-8, relative) on forces of about 10 N, with room to spare.
SOLVER_TOL_N = 1e-6


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1")
    run_scenario(load_config("paper_case1"), list(load_config("paper_case1").filters), out)
    return json.loads((out / "summary.json").read_text())["filters"]


@pytest.fixture(scope="module")
def case2(tmp_path_factory):
    out = tmp_path_factory.mktemp("case2")
    run_scenario(load_config("paper_case2"), list(load_config("paper_case2").filters), out)
    return json.loads((out / "summary.json").read_text())["filters"], out


def test_case1_nominal_violates_racbf_does_not(case1):
    assert case1["none"]["violations"] > 1000
    assert case1["none"]["max_violation_N"] > 3.0
    assert case1["racbf"]["violations"] == 0 and case1["racbf"]["status"] == "safe"


def test_case1_acbf_never_presses(case1):
    """aCBF's alpha = 0 condition at rest on the surface admits no push: it never touches the
    surface, so its zero violations test nothing (NO-CONTACT, never safe, never best); its
    margin is the whole limit. RaCBF does the task inside the limit."""
    f_limit = load_config("paper_case1").f_limit
    acbf = case1["acbf"]
    assert acbf["status"] == "no-contact" and acbf["contact_made"] is False
    assert acbf["violations"] == 0 and acbf["min_margin_N"] == pytest.approx(-f_limit)
    assert 0.0 < case1["racbf"]["constrained_mean_margin_N"] < 1.0


def test_case1_gpracbf_less_conservative_than_gpcbf(case1):
    assert case1["gpracbf"]["violations"] == 0 and case1["gpcbf"]["violations"] == 0
    assert case1["gpracbf"]["constrained_mean_margin_N"] < case1["gpcbf"][
        "constrained_mean_margin_N"]


def test_case2_gp_filters_safe_after_learning(case2):
    s, _ = case2
    assert s["none"]["violations"] > 1000
    for name in ("gpcbf", "gpracbf"):
        assert s[name]["violations"] == 0 and s[name]["violations_all_episodes"] == 0
        assert s[name]["infeasible_steps_all_episodes"] == 0
        assert s[name]["episodes"] >= 2 and s[name]["gp_points"] > 0
        assert s[name]["completed"]  # the reported episode ran the whole horizon
    # Fig. 3: smaller posterior sigma for GPRaCBF (its residual's fitted amplitude is smaller)
    assert s["gpracbf"]["gp_sigma_mean"] < s["gpcbf"]["gp_sigma_mean"]
    assert s["gpracbf"]["gp_amplitudes"][0] < s["gpcbf"]["gp_amplitudes"][0]
    # The paper's "GPRaCBF less conservative than GPCBF" holds, narrowly (4.96 vs 5.01 N): both
    # sit inside the model barrier's own conservative set; RaCBF's tightening is 1.25 N with the
    # per-parameter Gamma. See docs/method.md §8. The gap must be resolved by the computation:
    # larger than three standard errors of the difference of the two means (batch means over
    # the constrained steps, which are correlated in time) plus the solver's tolerance.
    _, out = case2
    f_limit = load_config("paper_case2").f_limit
    means, errors = {}, {}
    for name in ("gpcbf", "gpracbf"):
        tr = np.load(out / name / "trajectory.npz")
        margin = tr["margin"][tr["f_des"] < f_limit]
        batches = np.array([b.mean() for b in np.array_split(margin, 20)])
        means[name], errors[name] = float(margin.mean()), float(batches.std(ddof=1) / 20 ** 0.5)
        assert means[name] == pytest.approx(s[name]["constrained_mean_margin_N"], rel=1e-12)
    gap = means["gpcbf"] - means["gpracbf"]
    tolerance = 3.0 * float(np.hypot(errors["gpcbf"], errors["gpracbf"])) + SOLVER_TOL_N
    assert gap > tolerance, (means, errors)


def test_case2_acbf_presses_and_violates_only_when_perturbed(case2, tmp_path):
    """Taylor & Ames' condition (alpha = 0) at rest on the surface admits no push: hdot >= 0
    forbids the force to grow. With exact arithmetic and a noise-free penetration sensor the
    closed-form QP keeps u <= 0 and aCBF never touches the surface (NO-CONTACT, not safe). Any
    perturbation grows: with 1 um of position noise (or ProxQP's 1e-13 N of slack) it presses,
    the update law (26) drives k_hat to the bottom of Theta, and the TRUE force crosses the
    limit (the composite barrier protects h(x, theta_hat) only)."""
    s, _ = case2
    assert s["acbf"]["status"] == "no-contact" and s["acbf"]["violations"] == 0
    for over in (["point_mass.position_noise_std=1e-6"], ['filter.solver="proxsuite"']):
        out = tmp_path / over[0].split("=")[0]
        run_scenario(load_config("paper_case2", over), ["acbf"], out)
        perturbed = json.loads((out / "summary.json").read_text())["filters"]["acbf"]
        assert perturbed["status"] == "violated" and perturbed["violations"] > 100, over


def test_case2_model_barrier_is_conservative_for_cbf_and_racbf(case2):
    """Paper: CBF and RaCBF violate in case 2. Here they do not: with x in metres the
    Hunt-Crossley surface is weaker than the Kelvin-Voigt model at these penetrations
    (1080 x^1.2 < 1080 x), so h = model force - limit >= 0 keeps the TRUE force well inside."""
    s, out = case2
    tr = np.load(out / "cbf" / "trajectory.npz")
    assert s["cbf"]["violations"] == 0 and s["racbf"]["violations"] == 0
    # the CBF works at its own (model) limit while the TRUE force keeps > 2 N of margin: the
    # gap between the two is the model's error at the limit, not the filter's choice
    constrained = tr["f_des"] < -8.0
    riding = constrained & (tr["h"] < 0.5)
    assert riding.mean() > 0.3  # the model barrier is active for much of the constrained time
    assert np.mean(tr["margin"][riding] - tr["h"][riding]) > 2.0
    assert s["cbf"]["constrained_mean_margin_N"] > 2.0


def test_case2_residual_slope_lower_for_gpracbf(case2):
    """Fig. 3: the learned non-parametric error grows more slowly with penetration for GPRaCBF
    (its adaptation changes the barrier it learns the residual of; docs/method.md §8)."""
    _, out = case2
    slope = {}
    for name in ("gpcbf", "gpracbf"):
        tr = np.load(out / name / "trajectory.npz")
        x, mu = tr["gp_slice_x"], tr["gp_slice_mu"]
        inside = x <= 0.008  # where the data are (the run sits near 7-8 mm)
        slope[name] = abs(np.polyfit(x[inside], mu[inside], 1)[0])
    assert slope["gpracbf"] < 0.5 * slope["gpcbf"]
    # ... and why: the update law (26) slides b_hat to the lower face of Theta (the model
    # barrier's residual scales with b_hat), smoothly now (no jump of more than 5 N s/m)
    s, _ = case2
    assert s["gpracbf"]["theta_hat_final"][1] == pytest.approx(5.0)
    th = np.load(out / "gpracbf" / "trajectory.npz")["theta_hat"]
    assert np.max(np.abs(np.diff(th[:, 1]))) < 5.0
