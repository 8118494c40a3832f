"""A broken run is never reported safe: divergence, no contact, limits (through the CLI)."""

import json
import re

import numpy as np
import pytest

from robot_safety.cli import main
from robot_safety.report import safety_status


def compare(tmp_path, *args):
    out = tmp_path / "out"
    code = main(["compare", *args, "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    return code, summary["filters"]


@pytest.mark.parametrize("args", [
    ("panda_case1", "--set", "panda.model_error.q_noise_std=1e308"),
    ("panda_case1", "--set", "panda.model_error.force_noise_std=1e308"),
    ("paper_case1", "--set", "point_mass.xdot0=1e308"),
    ("paper_case1", "--set", "point_mass.force_noise_std=1e300"),
])
def test_diverging_configs_end_as_diverged_never_safe(tmp_path, capsys, args):
    code, filters = compare(tmp_path, *args, "--filters", "none,cbf", "--set",
                            "sim.duration=0.05", "--set", "replay.enabled=false")
    assert code == 1
    for name, e in filters.items():
        assert e["diverged"] and not e["completed"], name
        assert safety_status(e) == "diverged"
        assert any(w in e["diverged_reason"] for w in ("non-finite", "beyond", "outside"))
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("robot-safety: error:") and "diverged at step" in last
    assert "Traceback" not in err and "Warning" not in err


def test_unreachable_plane_is_flagged_not_safe(tmp_path):
    code, filters = compare(tmp_path, "panda_case1", "--filters", "none", "--set",
                            "sim.duration=1.0", "--set", "replay.enabled=false", "--set",
                            "arm.plane.point=[0,0,-1]")
    e = filters["none"]
    assert code == 0
    assert e["contact_made"] is False and safety_status(e) == "no-contact"
    # the arm, reaching for a table 1 m below, saturates and runs into its end stops: counted,
    # and the stops hold (a real arm cannot pass them)
    assert e["torque_saturated_steps"] > 0 and e["position_limit_steps"] > 0
    from robot_safety.robot import load_panda_arm

    model = load_panda_arm().model
    q = np.load(tmp_path / "out" / "none" / "trajectory.npz")["q"]
    assert np.all(q >= model.lowerPositionLimit - 1e-12)
    assert np.all(q <= model.upperPositionLimit + 1e-12)


def test_unresolvable_stiffness_is_bad_input(tmp_path, capsys):
    code = main(["run", "paper_case1", "--set", "contact.true.k=1e308", "--out",
                 str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too stiff" in err[0] and "point_mass.substeps" in err[0]
    # the key to change, and plain numbers (no 150-digit factor)
    assert "lower contact.true.k" in err[0] and "3.33e+150" in err[0], err[0]
    assert not re.search(r"\d{6}", err[0]), err[0]
    assert not (tmp_path / "o" / "summary.json").exists()


@pytest.mark.parametrize("override", ["faults.torque_scale=1e-300", "contact.true.k=1e-300"])
def test_a_run_that_never_pressed_is_no_contact_never_safe_never_best(tmp_path, capsys, override):
    """A tool that never presses (an actuator giving 1e-300 of its command rests at 1e-298 m;
    on a surface of 1e-300 N/m the model barriers hold it where the true force is ~6 mN, below
    the sensor's noise): that is not contact, so no filter is safe there and none is best."""
    code, filters = compare(tmp_path, "paper_case2", "--filters", "none,cbf,racbf", "--set",
                            override, "--set", "sim.duration=1")
    assert code == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["best_filter"] is None
    # the nominal controller sinks into the soft surface until its damping pushes back
    pressing = {"none"} if override.startswith("contact") else set()
    for name, e in filters.items():
        assert e["contact_threshold_N"] > 0.0
        if name in pressing:
            assert e["contact_made"] is True and safety_status(e) == "violated", name
        else:
            assert e["contact_made"] is False and e["status"] == "no-contact", name
            assert safety_status(e) == "no-contact"
    assert "NO-CONTACT" in capsys.readouterr().out
    assert "no-contact" in (tmp_path / "out" / "report.html").read_text()


def test_contact_is_a_force_beyond_the_sensor_noise_for_a_while():
    from robot_safety.metrics import CONTACT_MIN_STEPS, contact_threshold, made_contact

    threshold = contact_threshold(-8.0, 0.02)
    assert threshold == pytest.approx(0.06)  # 3 sigma of a 0.02 N sensor
    assert contact_threshold(-8.0, 0.0) == pytest.approx(0.008)  # a noise-free one: 1e-3 f_limit
    touch = np.zeros(1000)
    touch[:CONTACT_MIN_STEPS - 1] = -1.0
    assert not made_contact(touch, threshold)  # a tap of a few steps is not contact
    touch[CONTACT_MIN_STEPS - 1] = -1.0
    assert made_contact(touch, threshold)
    assert not made_contact(np.full(1000, -1e-295), threshold)


@pytest.mark.parametrize("config", ["paper_case2", "panda_case2"])
def test_a_dead_position_sensor_ends_the_run_as_not_valid(tmp_path, capsys, config):
    """Every encoder reading drops out: 50 in a row are a failed sensor, although every force
    reading is accepted (each sensor counts its own rejections)."""
    code, filters = compare(tmp_path, config, "--filters", "cbf", "--set",
                            "faults.joint_nan_rate=1.0", "--set", "sim.duration=0.2", "--set",
                            "replay.enabled=false")
    assert code == 1
    e = filters["cbf"]
    assert e["diverged"] and safety_status(e) == "diverged"
    assert "50 consecutive position sensor readings rejected" in e["diverged_reason"]
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "not valid" in last and "failed sensor" in last


def test_a_command_that_overflows_the_plant_is_diverged_not_a_traceback(tmp_path, capsys):
    code, filters = compare(tmp_path, "paper_case2", "--filters", "none", "--set",
                            "nominal.kp=1e300", "--set", "sim.duration=0.2")
    assert code == 1 and filters["none"]["diverged"]
    err = capsys.readouterr().err
    assert "Traceback" not in err and "diverged at step" in err.strip().splitlines()[-1]
