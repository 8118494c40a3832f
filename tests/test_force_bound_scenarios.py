"""The certified force bound closed loop on surfaces stiffer than modelled, through run_scenario.

"Safe" is over EVERY episode (learning ones included): the largest TRUE violation at most
0.1 N, five times the force sensor's 0.02 N noise (the goal is 0; the bound's own confidence
is beta = 2 per sample, and the filter rides it only after learning). "Completed" means
learning ended with an episode that ran the whole horizon. The model-barrier CBF on the same
surface violates (asserted alongside, so the surface really is the dangerous case).
"""

import json

import pytest

from robot_safety.config import load_config
from robot_safety.runner import run_scenario

pytestmark = pytest.mark.slow

MAX_VIOLATION_N = 0.1


def run(tmp_path, config, filters, *sets):
    cfg = load_config(config, ["replay.enabled=false", *sets])
    run_scenario(cfg, filters, tmp_path)
    return json.loads((tmp_path / "summary.json").read_text())["filters"]


def assert_certified(entry, cmm_max):
    assert entry["barrier"] == "force_bound"
    assert entry["completed"], entry["episode_log"][-1]["stop_reason"]
    assert entry["max_violation_all_episodes_N"] <= MAX_VIOLATION_N
    assert entry["infeasible_steps"] == 0
    assert 0.0 < entry["constrained_mean_margin_N"] <= cmm_max


@pytest.mark.parametrize("surface", [
    ("contact.true.n=0.9",),  # Hunt-Crossley stiffer than the model at the limit
    ("contact.true.law=kelvin_voigt", "contact.true.n=1.0", "contact.true.k=3000.0",
     "contact.true.b=30.0"),  # Kelvin-Voigt 2.8x stiffer than the model
])
def test_point_mass_stiffer_surfaces(tmp_path, surface):
    f = run(tmp_path, "paper_case2", ["cbf", "gpcbf", "gpracbf"], "filter.barrier=force_bound",
            *surface)
    assert f["cbf"]["violations"] > 1000  # the paper's model barrier is optimistic here
    for name in ("gpcbf", "gpracbf"):
        assert_certified(f[name], cmm_max=0.5)


def test_arm_stiffer_surface(tmp_path):
    f = run(tmp_path, "panda_case2", ["cbf", "gpcbf", "gpracbf"], "contact.true.n=0.9")
    assert f["cbf"]["violations"] > 1000
    for name in ("gpcbf", "gpracbf"):
        assert_certified(f[name], cmm_max=0.5)


def test_arm_stiff_workpiece(tmp_path):
    """A workpiece of 1e5 N/m^1.2 (20x the model's stiffness at the limit; 8 N at 0.39 mm,
    where the joint encoders' noise is ~7 um on the contact axis)."""
    f = run(tmp_path, "panda_case2", ["gpracbf"], "contact.true.k=1e5")
    assert_certified(f["gpracbf"], cmm_max=1.5)
