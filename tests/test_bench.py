import math

import pytest

from robot_safety.bench import format_bench, run_bench


def test_bench_runs_every_case_side_by_side():
    rows = run_bench(points=50, steps=60)
    cases = [r.case for r in rows]
    for name in ("none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf"):
        assert f"filter {name}" in cases
    assert "solve SOCP [cvxpy rebuilt every step]" in cases
    assert all(math.isfinite(r.median_us) and r.median_us > 0 for r in rows)
    text = format_bench(rows)
    assert len(text.splitlines()) == len(rows) + 1 and "naive/this" in text


def test_bench_json_records_the_machine(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "bench.json"
    r = subprocess.run([sys.executable, "-m", "robot_safety", "bench", "--points", "20",
                        "--steps", "30", "--json", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["machine"]["cores"] >= 1 and data["machine"]["cpu"]
    assert set(data["machine"]["versions"]) >= {"numpy", "pin", "proxsuite", "clarabel"}
    cases = [row["case"] for row in data["rows"]]
    assert any("rebuilt" in c for c in cases) and any("exact" in c for c in cases)
    # each row's ratio is the naive baseline's median over its own (not a constant, not the
    # inverse, not against another row), and the printed table shows the same ratios
    naive = next(row for row in data["rows"] if "rebuilt" in row["case"])
    for row in data["rows"]:
        assert row["naive_over_this"] == pytest.approx(naive["median_us"] / row["median_us"],
                                                       rel=1e-12), row["case"]
    assert len({row["median_us"] for row in data["rows"]}) > 1  # the ratios can differ
    table = {line[:line.index("  ")].strip(): line for line in r.stdout.splitlines()[1:]
             if "  " in line and not line.startswith("wrote ")}
    for row in data["rows"]:
        shown = float(table[row["case"]][len(row["case"]):].split()[2])
        assert shown == pytest.approx(row["naive_over_this"], abs=0.051), row["case"]


def test_the_arm_rows_time_the_packages_own_loop():
    """Each closed-loop row runs ClosedLoop.run_episode (no loop of its own): one row per
    filter, the whole episode run, the step times those the loop recorded."""
    import numpy as np

    from robot_safety import bench

    rows = bench._plant_rows("arm", "panda_case2", 20, np.random.default_rng(0),
                             ["sim.duration=0.05"])
    assert [r.case for r in rows] == [f"arm closed-loop step {n}" for n in bench.filter_names()]
    for r in rows:
        assert 0 < r.median_us <= r.p99_us and "0.05 s episode in" in r.note, r
