import dataclasses
import math

import numpy as np

from robot_safety.config import load_config
from robot_safety.profiles import ForceProfile


def test_the_profile_is_np_interp_bit_for_bit(rng):
    """The per-step profile (plain floats) gives ``np.interp``'s value exactly: inside, at and
    outside the knots, at repeated knots, with one knot, and for NaN."""
    base = load_config("panda_case2").profile
    checked = 0
    for trial in range(400):
        n = int(rng.integers(1, 6))
        ts = np.sort(rng.uniform(0.0, 10.0, n))
        if trial % 3 == 0 and n > 1:
            ts[1] = ts[0]
        if trial % 5 == 0 and n > 2:
            ts[-1] = ts[-2]
        fs = -rng.uniform(0.0, 20.0, n)
        prof = ForceProfile(dataclasses.replace(base, times=ts.tolist(), forces=fs.tolist(),
                                                sine_amplitude=0.0))
        for t in np.concatenate([rng.uniform(-1.0, 11.0, 50), ts, [0.0, 10.0, math.nan]]):
            got, want = prof._interp(float(t)), float(np.interp(t, ts, fs))
            assert got == want or (math.isnan(got) and math.isnan(want)), (ts, fs, t)
            checked += 1
    assert checked > 20000
