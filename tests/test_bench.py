import math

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
