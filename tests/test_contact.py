import pytest

from robot_safety.contact import HuntCrossley, KelvinVoigt


def test_kelvin_voigt_force_and_clamp():
    kv = KelvinVoigt(1000.0, 10.0)
    assert kv.force(0.005, 0.1) == pytest.approx(-5.0 - 1.0)
    assert kv.force(-0.001, -1.0) == 0.0  # out of contact
    assert kv.force(0.001, -1.0) == 0.0  # fast retraction: a surface cannot pull


def test_hunt_crossley_force_matches_eq46():
    hc = HuntCrossley(1080.0, 20.0, 1.2)
    x, xd = 0.008, 0.02
    assert hc.force(x, xd) == pytest.approx(-1080.0 * x**1.2 - 20.0 * xd * x**1.2)
    assert hc.force(0.0, 1.0) == 0.0


@pytest.mark.parametrize("law", [KelvinVoigt(1000.0, 10.0), HuntCrossley(1080.0, 20.0, 1.2)])
def test_equilibrium_penetration_inverts_static_law(law):
    for f in (-0.5, -8.0, -20.0):
        x = law.equilibrium_penetration(f)
        assert law.force(x, 0.0) == pytest.approx(f, rel=1e-9)
