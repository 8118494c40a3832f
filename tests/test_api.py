"""The Python API: the README example as written, typed results, registries, the scripts."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robot_safety as rs
from robot_safety.config import build_config, load_config
from robot_safety.contact import CONTACT_LAWS, KelvinVoigt
from robot_safety.errors import ConfigError
from robot_safety.filters import CBF, FILTERS, SafetyFilter

ROOT = Path(__file__).resolve().parents[1]


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S)
    assert found, "README has no Python API example"
    return found.group(1)


def test_readme_example_runs_as_written(tmp_path):
    script = tmp_path / "example.py"
    script.write_text(_readme_example())
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("apply ") and "feasible True" in lines[0]
    assert re.fullmatch(r"cbf safe 0 [0-9.]+", lines[1]) and lines[2].startswith("racbf safe 0")
    assert lines[3] == "least conservative safe filter: cbf"
    assert re.fullmatch(r"largest TRUE force -[0-9.]+ N over 2000 steps", lines[4]), lines[4]
    assert not list(tmp_path.glob("runs"))  # no files without out_dir


def test_simulate_matches_the_written_summary(tmp_path):
    overrides = ["sim.duration=1.5"]
    written = rs.simulate("paper_case1", filters=["cbf", "racbf"], overrides=overrides,
                          out_dir=tmp_path / "out")
    memory = rs.simulate("paper_case1", filters=["cbf", "racbf"], overrides=overrides)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    for name in ("cbf", "racbf"):
        entry, typed = summary["filters"][name], memory.filters[name]
        assert isinstance(typed, rs.FilterSummary)
        timings = ("filter_time_us", "step_time_us")
        assert ({k: v for k, v in written.filters[name].to_dict().items() if k not in timings}
                == {k: v for k, v in typed.to_dict().items() if k not in timings})
        for key in ("violations", "min_margin_N", "constrained_mean_margin_N", "status"):
            assert entry[key] == getattr(typed, key)
        tr = memory.trajectory(name)
        on_disk = np.load(tmp_path / "out" / name / "trajectory.npz")
        np.testing.assert_array_equal(tr.f_true, on_disk["f_true"])
    assert summary["best_filter"] == memory.best == written.best
    assert typed.theta_hat_final is not None and typed.gp is None


def test_explicit_parameters_build_the_same_filter():
    cfg = load_config("paper_case1")
    from_config = rs.make_filter("cbf", cfg, mass=1.0)
    barrier = rs.ContactForceBarrier(f_limit=-8.0, mass=1.0)
    explicit = CBF(barrier, np.array([1080.0, 20.0]), 50.0, u_min=-50.0, u_max=50.0)
    for x, xdot, f, u in [(0.005, 0.01, -5.0, 9.0), (0.007, -0.02, -7.5, 20.0), (0.0, 0.0, 0, 3)]:
        meas = rs.AxisState(x=x, xdot=xdot, f=f)
        a, b = from_config.filter(meas, u), explicit.filter(meas, u)
        # the same class with the same parameters: the same operations, the same floats
        assert a.u == b.u and a.feasible == b.feasible


def test_a_registered_contact_law_and_filter_run_in_a_scenario():
    """A user's contact law and filter, registered from outside the package, run end to end."""

    class Stiffening(KelvinVoigt):
        """Kelvin-Voigt whose stiffness doubles (a test law)."""

    calls = []

    class Halving(SafetyFilter):
        name = "halving"

        def filter(self, meas, u_nom):  # type: ignore[no-untyped-def]
            calls.append(u_nom)
            return super().filter(meas, 0.5 * u_nom)

    rs.register_contact_law("stiffening", lambda c: Stiffening(stiffness=2.0 * c.k, damping=c.b))
    rs.register_filter("halving", "half the nominal command")(
        lambda ctx: Halving(ctx.barrier, ctx.theta0))
    try:
        cfg = build_config({"plant": "point_mass", "sim": {"duration": 0.5},
                            "contact": {"true": {"law": "stiffening"}}})
        result = rs.simulate(cfg, filters=["none", "halving"])
        assert calls and result.filters["halving"].steps == 500
        halving = result.trajectory("halving")
        np.testing.assert_allclose(halving.u_safe, 0.5 * halving.u_nom)
        # the law is the registered one: twice the stiffness at the same penetration
        none = result.trajectory("none")
        contact = none.x_true > 1e-4
        np.testing.assert_allclose(none.f_true[contact], np.minimum(
            0.0, -2.0 * 1000.0 * none.x_true[contact]
            - 10.0 * none.xdot_true[contact]), atol=1e-9)
        with pytest.raises(ConfigError, match="contact.true.law: 'stiffenin' is not allowed"):
            build_config({"contact": {"true": {"law": "stiffenin"}}})
        with pytest.raises(ConfigError, match="unknown filter 'halvin'.*halving"):
            build_config({"filters": ["halvin"]})
    finally:
        CONTACT_LAWS.pop("stiffening", None)
        FILTERS.pop("halving", None)


def test_plot_script_writes_a_figure(tmp_path):
    rs.simulate("paper_case2", filters=["gpracbf"], out_dir=tmp_path / "run",
                overrides=["sim.duration=1", "filter.barrier=force_bound",
                           "learning.max_episodes=1"])
    png = tmp_path / "force.png"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "plot_trajectory.py"),
                        str(tmp_path / "run" / "gpracbf" / "trajectory.npz"), str(png)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 10_000 and "samples below the limit" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("surface, x0", [("stiff_surface", -0.002), ("soft_surface", 0.0)])
def test_own_loop_script_stays_within_the_limit(surface, x0):
    """A loop of the user's own (only the documented API): no episode cut off, none stopped.

    Approaching a Kelvin-Voigt 1e5 N/m part from 2 mm above it (a hundred times stiffer than the
    filter's model), and a Hunt-Crossley surface stiffer than the model at small penetration:
    every episode's largest TRUE force within the sensor's noise (0.02 N) of the -8 N limit
    — the filter's own safeguard retracts when its sensor contradicts it — and learning
    presses close to the limit in the end.
    """
    import importlib.util

    spec = importlib.util.spec_from_file_location("own_loop", ROOT / "scripts" / "own_loop.py")
    own = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(own)
    episodes = own.run(getattr(own, surface), x0)
    worst = [w for w, _ in episodes]
    assert len(worst) >= 3
    assert min(worst) >= own.F_LIMIT - 0.02
    assert worst[-1] < own.F_LIMIT + 0.5  # it learned to work near the limit
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "own_loop.py")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "largest true force" in r.stdout, r.stderr


def test_the_api_checks_its_arguments_at_the_boundary():
    cfg = load_config("paper_case2")
    for mass, error, needle in [(-1.0, ValueError, "mass [kg]: must be > 0, got -1"),
                                (float("nan"), ValueError, "expected a finite number"),
                                ("1", TypeError, "mass [kg]: expected a number, got str"),
                                (True, TypeError, "expected a number, got bool")]:
        with pytest.raises(error, match=re.escape(needle)):
            rs.make_filter("cbf", cfg, mass=mass)
    with pytest.raises(ValueError, match=re.escape("force_noise_std [N]: must be >= 0")):
        rs.make_filter("gpracbf", cfg, mass=1.0, force_noise_std=-1)
    with pytest.raises(TypeError, match="axis_noise_std"):
        rs.make_filter("gpracbf", cfg, mass=1.0, axis_noise_std="0")
    with pytest.raises(TypeError, match="cfg must be a ScenarioConfig"):
        rs.make_filter("cbf", {"plant": "point_mass"}, mass=1.0)
    with pytest.raises(TypeError, match="AxisState.x: expected a number, got str 'a'"):
        rs.AxisState(x="a", xdot=0.0, f=0.0)
    assert type(rs.AxisState(x=np.float32(0.5), xdot=1, f=0.0).xdot) is float
    # a string is not a list of its letters
    with pytest.raises(TypeError, match=r"filters: expected a list of names, got the string "
                                        r"'cbf' \(write \['cbf'\]\)"):
        rs.simulate("paper_case2", filters="cbf")
    with pytest.raises(TypeError, match="overrides: expected a list of strings"):
        rs.simulate("paper_case2", overrides="sim.duration=1")
    with pytest.raises(ValueError, match="'cbf' is given twice"):
        rs.simulate("paper_case2", filters=["cbf", "cbf"])
    with pytest.raises(ValueError, match="the list is empty"):
        rs.simulate("paper_case2", filters=[])
    with pytest.raises(TypeError, match="seed: expected an integer"):
        rs.simulate("paper_case2", filters=["cbf"], seed=1.5)


@pytest.mark.parametrize("name, barrier", [
    *((n, "model") for n in ("none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf")),
    ("gpcbf", "force_bound"), ("gpracbf", "force_bound")])
def test_a_step_on_an_unusable_input_is_flagged_and_most_safe(name, barrier):
    """A non-finite state or command, or a state so large the arithmetic overflows: the step
    never raises, never passes silently: feasible False, a status saying why, the least
    pressing command."""
    cfg = load_config("paper_case2", [f"filter.barrier={barrier}"])
    filt = rs.make_filter(name, cfg, mass=1.0)
    safest = cfg.filter.u_min if name != "none" else 0.0
    ok = rs.AxisState(x=0.001, xdot=0.0, f=-1.0)
    for meas, u_nom, why in [(ok, math.nan, "u_nom = nan"), (ok, math.inf, "u_nom = inf"),
                             (rs.AxisState(x=math.nan, xdot=0.0, f=-1.0), 9.0, "x = nan"),
                             (rs.AxisState(x=0.001, xdot=0.0, f=-math.inf), 9.0, "f = -inf")]:
        out = filt.filter(meas, u_nom)
        assert not out.feasible and out.u == safest and why in out.status, (name, out)
    huge = filt.filter(rs.AxisState(x=1e300, xdot=1e300, f=-1e300), 9.0)  # must not raise
    assert math.isfinite(huge.u)
    if name != "none":  # the pass-through filters nothing, by definition
        assert not huge.feasible and huge.u == safest
    assert filt.filter(ok, 9.0).feasible  # and a usable step is untouched
