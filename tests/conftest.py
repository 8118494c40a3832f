import numpy as np
import pytest

from robot_safety.config import build_config


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def point_mass_cfg(**sections):
    data = {"scenario": "test", "plant": "point_mass"}
    data.update(sections)
    return build_config(data)
