"""The registries in one shape, and one part of each kind added from outside the package.

The second half is the count of what a new part touches: a filter, a solver, a contact law, a
robot and a plant, each with what it needs (the plant, the filter and the law with config keys
of their own), all defined in this one file and run from a TOML through the CLI.
"""

import json
import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest

import robot_safety as rs
from robot_safety.cli import main
from robot_safety.config import build_config, config_reference, load_config, setting
from robot_safety.contact import ContactModel, check_integrable, make_contact_law
from robot_safety.errors import ConfigError, UnknownNameError
from robot_safety.faults import SensorFaults
from robot_safety.filters import SafetyFilter, make_filter, register_filter
from robot_safety.plants import make_plant, register_plant
from robot_safety.plants.base import AxisPlant, AxisState
from robot_safety.registry import (
    BASELINE_FILTERS,
    CONTACT_LAWS,
    FILTERS,
    PAPER_FILTERS,
    PLANTS,
    ROBOTS,
    SOLVERS,
    Registry,
)
from robot_safety.solvers import register_solver, solve_exact, solver_names

# ----------------------------------------------------------------------------- the shape


def test_register_as_a_call_or_a_decorator_and_look_up():
    reg = Registry("widget", key="widget.kind", capabilities=("fast",))
    reg.register("a", str.upper, description="upper", capabilities=["fast"])

    @reg.register("b", description="lower")
    def lower(s):
        return s.lower()

    assert lower("X") == "x"  # the decorator returns what it registers
    assert reg["a"] is str.upper and reg["b"] is lower
    assert list(reg) == ["a", "b"] and len(reg) == 2 and "a" in reg and "c" not in reg
    assert reg.entry("a").description == "upper" and reg.entry("a").has("fast")
    assert reg.names("fast") == ("a",) and reg.get("c", 0) == 0
    assert dict(reg.items()) == {"a": str.upper, "b": lower}
    reg.register("a", str.title)  # replaced in its place
    assert list(reg) == ["a", "b"] and reg["a"] is str.title
    assert reg.pop("a") is str.title and reg.pop("a", None) is None and list(reg) == ["b"]


def test_an_unknown_name_names_the_key_the_nearest_name_and_the_allowed_ones():
    reg = Registry("widget", key="widget.kind")
    reg.register("sprocket", 1)
    reg.register("gear", 2)
    with pytest.raises(UnknownNameError, match=r"^widget.kind: unknown widget 'sprockt' — did "
                                               r"you mean 'sprocket'\? \(allowed: sprocket, "
                                               r"gear\)$"):
        reg["sprockt"]
    with pytest.raises(ConfigError, match="^--flag: unknown widget 'x'"):
        reg.check("x", "--flag")
    with pytest.raises(KeyError):  # a mapping like any other
        reg["x"]
    assert reg.get("x") is None and "x" not in reg


def test_capabilities_and_sections_are_checked_when_registered():
    reg = Registry("widget", key="widget.kind", capabilities=("fast",))
    with pytest.raises(ConfigError, match="unknown capability 'fats' — did you mean 'fast'"):
        reg.register("a", 1, capabilities=["fats"])
    with pytest.raises(ConfigError, match="unknown capability"):
        reg.names("slow")

    @dataclass
    class Mutable:
        x: float = 1.0

    @dataclass(frozen=True)
    class NoDefault:
        x: float

    with pytest.raises(ConfigError, match="must be a frozen dataclass"):
        reg.register("a", 1, config=Mutable)
    with pytest.raises(ConfigError, match=r"NoDefault.x has no default"):
        reg.register("a", 1, config=NoDefault)
    with pytest.raises(ConfigError, match="must be a dataclass"):
        reg.register("a", 1, config=dict)
    with pytest.raises(ConfigError, match="needs its dataclass"):
        reg.register("a", 1, section="a")
    assert "a" not in reg


def test_the_stated_order_comes_first_then_registration_order():
    reg = Registry("widget", key="k", order=("z", "y"))
    for name in ("a", "y", "b", "z"):
        reg.register(name, name)
    assert reg.names() == ("z", "y", "a", "b")
    assert FILTERS.names()[:6] == PAPER_FILTERS
    assert FILTERS.names()[6:9] == BASELINE_FILTERS
    assert rs.ScenarioConfig().filters == list(PAPER_FILTERS)


def test_a_provider_is_imported_on_the_first_question(monkeypatch, tmp_path):
    reg = Registry("widget", key="k", provider="_widgets_for_test")
    holder = types.ModuleType("_widget_registry_for_test")
    holder.reg, holder.imported = reg, 0
    monkeypatch.setitem(sys.modules, holder.__name__, holder)
    (tmp_path / "_widgets_for_test.py").write_text(
        "import _widget_registry_for_test as h\n"
        "h.imported += 1\n"
        "h.reg.register('bundled', 1)\n"
        "h.reg.register('mine', 0)  # a bundled name registered from outside stays theirs\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "_widgets_for_test", raising=False)
    assert holder.imported == 0
    reg.register("mine", 2)  # registering loads the bundled entries first: none replaces it
    assert holder.imported == 1
    assert list(reg) == ["bundled", "mine"] and reg["mine"] == 2 and holder.imported == 1


def test_a_string_target_is_imported_on_first_use(monkeypatch):
    reg = Registry("widget", key="k")
    reg.register("lazy", "json:dumps")
    assert isinstance(reg.entry("lazy").target, str)  # listing imports nothing
    assert reg["lazy"] is json.dumps and reg.entry("lazy").target is json.dumps


def test_names_are_never_a_stale_snapshot():
    before = solver_names()
    register_solver("exact_again", lambda: solve_exact, description="the closed form, again")
    try:
        assert solver_names() == (*before, "exact_again")
        cfg = build_config({"filter": {"solver": "exact_again"}})  # the config's choices too
        assert cfg.filter.solver == "exact_again"
        assert "`exact_again`" in config_reference()
    finally:
        SOLVERS.unregister("exact_again")
    assert solver_names() == before
    with pytest.raises(ConfigError, match="filter.solver: 'exact_again' is not allowed"):
        build_config({"filter": {"solver": "exact_again"}})


@pytest.mark.parametrize("barrier", ["model", "force_bound"])
@pytest.mark.parametrize("name", FILTERS.names())
def test_a_filters_capabilities_are_what_it_builds(name, barrier):
    """An entry's learns / is_socp / certified are the built filter's (nothing built to ask)."""
    cfg = build_config({"filter": {"barrier": barrier}})
    built = make_filter(name, cfg, mass=1.0, force_noise_std=0.02)
    entry = FILTERS.entry(name)
    assert entry.has("learns") == built.learns
    assert entry.has("is_socp") == built.is_socp
    if barrier == "force_bound":
        assert entry.has("certified") == (built.barrier_name == "force_bound")


def test_the_solvers_capability_is_what_make_solver_enforces():
    from robot_safety.solvers import make_solver

    for name in SOLVERS:
        if SOLVERS.entry(name).has("is_socp"):
            continue
        with pytest.raises(ConfigError, match=f"'{name}' cannot solve the SOCP"):
            make_solver(name, is_socp=True)
    assert SOLVERS.names("is_socp") == ("exact", "clarabel", "cvxpy")


# ------------------------------------------------------- one of each, from outside the package


@dataclass(frozen=True)
class DampedMassConfig:
    """The plant's own keys: a mass pressed through a guide with viscous drag."""

    mass: float = setting(2.0, doc="moving mass [kg]", gt=0.0)
    drag: float = setting(5.0, doc="viscous drag of the guide [N s/m]", ge=0.0, le=1000.0)
    x0: float = setting(-0.002, doc="start penetration [m]", ge=-0.1, le=0.1)
    force_noise_std: float = setting(0.01, doc="force sensor noise [N]", ge=0.0)
    substeps: int = setting(10, doc="integration substeps per control period", ge=1, le=100)


class DampedMassPlant(AxisPlant):
    """``m xddot = u + f_c - drag xdot``: the paper's plant with a guide's drag."""

    def __init__(self, cfg):
        own = cfg.section("damped_mass", DampedMassConfig)
        self.dt, self.mass, self.drag = cfg.sim.dt, own.mass, own.drag
        self.force_noise_std = own.force_noise_std
        self._law = make_contact_law(cfg)
        check_integrable(self._law, cfg.f_limit, self.mass, self.dt / own.substeps,
                         "raise damped_mass.substeps by {factor}")
        self._x0, self._substeps = own.x0, own.substeps
        self._faults = SensorFaults(cfg.faults)
        self._rng = np.random.default_rng(0)
        self._x = self._xdot = 0.0
        self._meas = AxisState(0.0, 0.0, 0.0)

    def reset(self, rng):
        self._rng, self._x, self._xdot = rng, self._x0, 0.0
        self._faults.reset(rng)
        self._measure()

    def _measure(self):
        f = self._law.force(self._x, self._xdot)
        self._meas = AxisState(self._x, self._xdot,
                               f + self.force_noise_std * float(self._rng.standard_normal()))

    def measured(self):
        return self._meas

    def true_state(self):
        return AxisState(self._x, self._xdot, self._law.force(self._x, self._xdot))

    def step(self, u):
        h = self.dt / self._substeps
        for _ in range(self._substeps):
            xddot = (u + self._law.force(self._x, self._xdot) - self.drag * self._xdot) / self.mass
            self._xdot += h * xddot
            self._x += h * self._xdot
        self._measure()


@dataclass(frozen=True)
class PreloadedConfig:
    """The contact law's own key."""

    preload: float = setting(0.5, doc="force the surface pushes with at first touch [N]",
                             ge=0.0, le=100.0)


@dataclass(frozen=True)
class Preloaded(ContactModel):
    """Kelvin-Voigt plus a preload at touch: ``f_c = -preload - k x - b xdot`` in contact."""

    stiffness: float
    damping: float
    preload: float

    def force(self, x, xdot):
        return 0.0 if x <= 0.0 else min(0.0, -self.preload - self.stiffness * x
                                        - self.damping * xdot)


def build_preloaded(true, own):
    return Preloaded(true.k, true.b, own.preload)


@dataclass(frozen=True)
class ScaledConfig:
    """The filter's own key."""

    gain: float = setting(0.5, doc="fraction of the nominal command applied [-]", gt=0.0, le=1.0)


class Scaled(SafetyFilter):
    """Applies ``gain`` times the nominal command (a test filter, not a safe one)."""

    name = "scaled"

    def __init__(self, barrier, theta0, gain):
        super().__init__(barrier, theta0)
        self.gain = gain

    def filter(self, meas, u_nom):
        return super().filter(meas, self.gain * u_nom)


def build_scaled(ctx):
    return Scaled(ctx.barrier, ctx.theta0, ctx.cfg.section("scaled", ScaledConfig).gain)


SOLVES = []


def counting_solver():
    def solve(problem):
        SOLVES.append(1)
        return solve_exact(problem)
    return solve


def register_one_of_each():
    """What a user's module does: one call per part, nothing else in the package."""
    register_plant("damped_mass", DampedMassPlant, "a mass pressed through a viscous guide",
                   config=DampedMassConfig)
    rs.register_contact_law("preloaded", build_preloaded, config=PreloadedConfig,
                            description="Kelvin-Voigt with a preload at touch")
    register_filter("scaled", "the nominal command scaled by scaled.gain", build_scaled,
                    config=ScaledConfig)
    register_solver("counting", counting_solver, description="the closed form, counted")
    rs.register_robot(rs.RobotSpec("ur10", "Universal Robots UR10, contact at the flange",
                                   frame="tool0", q0=()))


@pytest.fixture
def one_of_each():
    register_one_of_each()
    SOLVES.clear()
    try:
        yield
    finally:
        for registry, name in ((PLANTS, "damped_mass"), (CONTACT_LAWS, "preloaded"),
                               (FILTERS, "scaled"), (SOLVERS, "counting"), (ROBOTS, "ur10")):
            registry.unregister(name)


TOML = """\
plant = "damped_mass"
filters = ["none", "scaled", "cbf"]

[sim]
duration = 0.6

[contact.true]
law = "preloaded"

[preloaded]
preload = 0.8

[damped_mass]
drag = 8.0
x0 = -0.001

[scaled]
gain = 0.25

[filter]
solver = "counting"

[replay]
enabled = false
"""


def test_one_of_each_runs_from_a_toml(one_of_each, tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text(TOML)
    out = tmp_path / "out"
    assert main(["compare", str(path), "--jobs", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plant"] == "damped_mass" and list(summary["filters"]) == [
        "none", "scaled", "cbf"]
    record = summary["record"]["config"]  # the record holds them as tables, like a TOML
    assert record["damped_mass"]["drag"] == 8.0 and record["preloaded"]["preload"] == 0.8
    assert record["scaled"]["gain"] == 0.25 and "extensions" not in record

    scaled = np.load(out / "scaled" / "trajectory.npz")
    np.testing.assert_array_equal(scaled["u_safe"], 0.25 * scaled["u_nom"])  # its own key
    none = np.load(out / "none" / "trajectory.npz")
    touching = none["x_true"] > 0.0
    assert touching.any()
    expected = np.minimum(0.0, -0.8 - 1000.0 * none["x_true"] - 10.0 * none["xdot_true"])
    np.testing.assert_allclose(none["f_true"][touching], expected[touching], atol=1e-12)
    assert len(SOLVES) == summary["filters"]["cbf"]["steps"]  # every cbf step, by the solver

    # the plant's own key reaches it: another drag, another motion
    assert main(["run", str(path), "--filter", "none", "--set", "damped_mass.drag=0", "--out",
                 str(tmp_path / "nodrag")]) == 0
    nodrag = np.load(tmp_path / "nodrag" / "none" / "trajectory.npz")
    assert not np.array_equal(nodrag["x_true"], none["x_true"])

    capsys.readouterr()
    assert main(["list"]) == 0
    listed = capsys.readouterr().out
    assert "damped_mass a mass pressed through a viscous guide" in listed
    assert "scaled" in listed and "ur10" in listed
    assert main(["list", "--keys"]) == 0
    keys = capsys.readouterr().out
    assert "| `damped_mass.drag` | float | `5.0` | >= 0.0, <= 1000.0 | viscous drag" in keys
    assert "`preloaded.preload`" in keys and "`scaled.gain`" in keys
    assert "`preloaded`" in keys  # a choice of contact.true.law


@pytest.mark.parametrize("data, match", [
    ({"damped_mass": {"dragg": 1.0}}, r"unknown key 'damped_mass.dragg' — did you mean "
                                      r"'damped_mass.drag'"),
    ({"damped_mass": {"drag": "thick"}}, r"damped_mass.drag: expected a number, got 'thick'"),
    ({"damped_mass": {"drag": 2000.0}}, r"damped_mass.drag \(viscous drag.*must be <= 1000"),
    ({"damped_mass": {"substeps": 1.5}}, r"damped_mass.substeps: expected an integer"),
    ({"damped_mas": {}}, r"unknown key 'damped_mas' — did you mean 'damped_mass'"),
    ({"damped_mass": 3}, r"damped_mass: expected a table"),
    ({"plant": "point_mass", "damped_mass": {"drag": 1.0}},
     r"damped_mass: this scenario's plant is 'point_mass'.*plant = 'damped_mass' only"),
    ({"plant": "damped_mass", "point_mass": {"mass": 1.0}},
     r"point_mass: this scenario's plant is 'damped_mass'"),
    ({"scaled": {"gain": 0.0}}, r"scaled.gain .*must be > 0"),
    ({"preloaded": {"preload": -1.0}}, r"preloaded.preload .*must be >= 0"),
    ({"contact": {"true": {"law": "preload"}}}, r"did you mean 'preloaded'"),
    ({"filters": ["scaledd"]}, r"unknown filter 'scaledd' — did you mean 'scaled'"),
    ({"filter": {"solver": "countin"}}, r"did you mean 'counting'"),
])
def test_registered_sections_are_checked_like_the_bundled_ones(one_of_each, data, match):
    with pytest.raises(ConfigError, match=match):
        build_config({"plant": "damped_mass", **data})


def test_a_registered_section_takes_set_and_defaults(one_of_each, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(TOML)
    cfg = load_config(str(path), ["damped_mass.mass=3.5", "scaled.gain=1"])
    assert cfg.section("damped_mass").mass == 3.5 and cfg.section("damped_mass").drag == 8.0
    assert cfg.section("scaled", ScaledConfig).gain == 1.0
    assert cfg.section("arm") is cfg.arm  # the schema's sections by name too
    bare = rs.ScenarioConfig()  # built before, or without the loader: the section's defaults
    assert bare.section("damped_mass") == DampedMassConfig()
    with pytest.raises(ConfigError, match="unknown config section 'damped_mas' — did you mean"):
        cfg.section("damped_mas")
    with pytest.raises(ConfigError, match="is a DampedMassConfig, not a ScaledConfig"):
        cfg.section("damped_mass", ScaledConfig)
    with pytest.raises(ConfigError, match="unknown key 'extensions'"):  # not a table of a TOML
        build_config({"extensions": {}})
    plant = make_plant(cfg)
    assert isinstance(plant, DampedMassPlant) and plant.mass == 3.5
    law = make_contact_law(cfg)
    assert law == Preloaded(1000.0, 10.0, 0.8)
    with pytest.raises(ConfigError, match=r"reads its section \[preloaded\]"):
        make_contact_law(cfg.contact.true)


def test_a_section_cannot_take_a_schema_name_or_two_dataclasses(one_of_each):
    from robot_safety.config import registered_sections

    @dataclass(frozen=True)
    class Other:
        gain: float = setting(1.0, doc="x")

    register_filter("clash", "a second owner of [scaled]", build_scaled, section="scaled",
                    config=Other)
    try:
        with pytest.raises(ConfigError, match="filter 'clash': section 'scaled' is owned by "
                                              "filter 'scaled' already, as ScaledConfig"):
            registered_sections()
    finally:
        FILTERS.unregister("clash")
    register_filter("clash", "a filter owning [arm]", build_scaled, section="arm", config=Other)
    try:
        with pytest.raises(ConfigError, match="section 'arm' is the schema's ArmConfig"):
            build_config({})
    finally:
        FILTERS.unregister("clash")
    register_filter("seed", "a filter owning the seed", build_scaled, config=Other)
    try:
        with pytest.raises(ConfigError, match="'seed' is a key of the scenario"):
            registered_sections()
    finally:
        FILTERS.unregister("seed")


def test_a_sweep_varies_a_registered_key(one_of_each, tmp_path):
    from robot_safety.sweep import Study, run_config, sample_run, validate_study

    path = tmp_path / "mine.toml"
    path.write_text(TOML)
    study = Study(str(path), (), (("damped_mass.drag", "uniform(1,20)"),
                                  ("damped_mass.substeps", "choice(5,20)")), ("none",), 0, 4)
    validate_study(study)
    values, _ = sample_run(study, 0)
    own = run_config(study, values).section("damped_mass")
    assert own.drag == values["damped_mass.drag"] and 1.0 <= own.drag <= 20.0
    assert own.substeps in (5, 20) and isinstance(values["damped_mass.substeps"], int)
    wide = Study(str(path), (), (("damped_mass.drag", "uniform(1,2000)"),), ("none",), 0, 4)
    with pytest.raises(ConfigError, match=r"damped_mass.drag: uniform\(1, 2000\) reaches "
                                          r"2e\+03.*must be <= 1000"):
        validate_study(wide)


def test_the_registered_robot_runs_an_arm(one_of_each):
    assert rs.ROBOTS["ur10"].frame == "tool0"
    result = rs.simulate(build_config({"plant": "arm", "arm": {"robot": "ur10"},
                                       "sim": {"duration": 0.1}, "replay": {"enabled": False}}),
                         filters=["cbf"])
    assert result.filters["cbf"].steps == 100


def test_nothing_of_the_package_knows_the_added_names():
    """Each name of the tests above lives in this file only (the count of files touched)."""
    from pathlib import Path

    package = Path(rs.__file__).parent
    for name in ("damped_mass", "preloaded", "scaled", "counting", "ur10"):
        for path in package.rglob("*.py"):
            assert f'"{name}"' not in path.read_text(encoding="utf-8"), (name, path)
