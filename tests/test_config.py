import pytest

from robot_safety.config import build_config, bundled_configs, load_config
from robot_safety.errors import ConfigError


def test_every_bundled_config_loads():
    names = bundled_configs()
    assert {"paper_case1", "paper_case2"} <= set(names)
    for name in names:
        cfg = load_config(name)
        assert cfg.scenario == name


def test_paper_values():
    c1, c2 = load_config("paper_case1"), load_config("paper_case2")
    assert (c1.contact.true.law, c1.contact.true.k, c1.contact.true.b) == ("kelvin_voigt", 1000, 10)
    assert (c1.contact.model.k, c1.contact.model.b, c1.f_limit) == (1080, 20, -8)
    assert (c2.contact.true.law, c2.contact.true.k, c2.contact.true.b, c2.contact.true.n) == (
        "hunt_crossley", 1080, 20, 1.2)


@pytest.mark.parametrize("data, match", [
    ({"contact": {"true": {"stifness": 3.0}}}, r"unknown key 'contact.true.stifness'"),
    ({"contact": {"true": {"k": "stiff"}}}, r"contact.true.k: expected a number, got 'stiff'"),
    ({"contact": {"true": {"k": -5.0}}}, r"contact.true.k .*got -5, must be > 0"),
    ({"f_limit": 8.0}, r"f_limit.*must be < 0"),
    ({"filters": ["cbf", "gpracbff"]}, r"unknown filter 'gpracbff' — did you mean 'gpracbf'"),
    ({"filter": {"barrier": "modle"}}, r"did you mean 'model'"),
    ({"plant": "arm", "arm": {"plane": {"normal": [0.0, 0.0, 0.0]}}}, r"zero length"),
    ({"arm": {"robot": "ur5"}}, r"arm: this scenario's plant is 'point_mass'.*plant = 'arm'"),
    ({"plant": "arm", "point_mass": {"mass": 2.0}}, r"point_mass: this scenario's plant is"),
    ({"contact": {"true": {"law": "kelvin_voigt", "n": 1.3}}}, r"contact.true.n is a Hunt"),
    ({"filter": {"solver": "clarabell"}}, r"did you mean 'clarabel'"),
    ({"sim": {"dt": True}}, r"sim.dt: expected a number"),
    ({"profile": {"forces": [1.0, 2.0, 3.0, 4.0, 5.0]}}, r"pressing force is negative"),
])
def test_bad_values_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        build_config({"scenario": "t", **data})


def test_unknown_key_suggests_nearest():
    with pytest.raises(ConfigError, match="did you mean 'contact.true.k'"):
        build_config({"contact": {"true": {"kk": 1.0}}})


def test_overrides_are_checked_like_the_file():
    cfg = load_config("paper_case2", ["contact.true.n=1.5", "filter.barrier=measured"])
    assert cfg.contact.true.n == 1.5 and cfg.filter.barrier == "measured"
    with pytest.raises(ConfigError, match="contact.true.n"):
        load_config("paper_case2", ["contact.true.n=-1"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        load_config("paper_case2", ["contact.true.n"])


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(str(tmp_path / "nope.toml"))
    with pytest.raises(ConfigError, match="did you mean 'paper_case1'"):
        load_config("paper_cse1")
    bad = tmp_path / "bad.toml"
    bad.write_text("plant = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(str(bad))


def test_configuration_doc_is_current():
    from pathlib import Path

    from robot_safety.config import config_reference

    doc = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
    assert doc.read_text() == config_reference(), "regenerate: robot-safety list --keys > " \
        "docs/configuration.md"
    assert "`adaptation.gamma`" in doc.read_text()


def test_set_replaces_one_item_of_a_list_and_keeps_the_others():
    """``--set path[i]=v`` (a sweep's varied list item) on the key's default, on the file's
    value and on an earlier override; a sweep's run is then its row's ``--set`` items."""
    from robot_safety.sweep import Study, run_config, sample_run

    assert load_config("surfaces_arm", ["arm.plane.normal[0]=0.2"]).arm.plane.normal == [
        0.2, 0.0, 1.0]
    assert load_config("panda_case2", ["arm.plane.normal=[0.1, 0.0, 1.0]",
                                       "arm.plane.normal[2]=0.9"]).arm.plane.normal == [
        0.1, 0.0, 0.9]
    assert load_config("panda_case2", ["arm.plane.normal[0]=0.1", "arm.plane.normal[1]=0.2"]
                       ).arm.plane.normal == [0.1, 0.2, 1.0]  # two items of one list
    study = Study(config="surfaces_arm", overrides=(), filters=("cbf",),
                  vary=(("arm.plane.normal[0]", "uniform(-0.3, 0.3)"),
                        ("contact.true.k", "loguniform(1000, 100000)")), seed=1, runs=2)
    for i in range(2):
        values, _ = sample_run(study, i)
        sets = [f"{k}={v!r}" for k, v in values.items()]
        assert load_config("surfaces_arm", sets) == run_config(study, values)


@pytest.mark.parametrize("item, match", [
    ("arm.plane.normal[3]=1.0", r"--set arm.plane.normal\[3\]: 'arm.plane.normal' has 3 items"),
    ("contact.true.k[0]=3.0", r"'contact.true.k' is not a list"),
    ("arm.plane.nope[0]=1.0", r"'arm.plane.nope' is not a key"),
])
def test_set_of_a_list_item_names_what_is_wrong(item, match):
    with pytest.raises(ConfigError, match=match):
        load_config("surfaces_arm", [item])
