"""scripts/compare_outputs.py: equal outputs are equal, one changed value is found and named."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from robot_safety.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _script(*args: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_outputs.py"),
                           *map(str, args)], capture_output=True, text=True, timeout=120)


def test_compare_outputs_finds_one_changed_value(tmp_path):
    before = tmp_path / "before"
    assert main(["compare", "paper_case1", "--filters", "none,cbf", "--jobs", "1", "--set",
                 "sim.duration=0.3", "--out", str(before / "paper_case1")]) == 0
    after = tmp_path / "after"
    shutil.copytree(before, after)
    same = _script(before, after)
    assert same.returncode == 0 and "identical" in same.stdout
    assert "1 configs, 2 filter runs" in same.stdout

    npz = after / "paper_case1" / "cbf" / "trajectory.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["u_safe"] = arrays["u_safe"].copy()
    arrays["u_safe"][7] = np.nextafter(arrays["u_safe"][7], np.inf)  # one ulp
    np.savez_compressed(npz, **arrays)
    summary = after / "paper_case1" / "summary.json"
    data = json.loads(summary.read_text())
    data["filters"]["none"]["step_time_us"] = {"median": 1.0, "p99": 2.0}  # timings: ignored
    summary.write_text(json.dumps(data))
    changed = _script(before, after)
    assert changed.returncode == 1
    assert changed.stdout.splitlines()[1:] == ["paper_case1/cbf/u_safe: differs"]


def test_compare_outputs_refuses_roots_with_nothing_to_compare(tmp_path):
    """A wrong or empty root is an error (exit 2), never "0 configs ... identical"."""
    empty_a, empty_b = tmp_path / "a", tmp_path / "b"
    empty_a.mkdir()
    empty_b.mkdir()
    result = _script(empty_a, empty_b)
    assert result.returncode == 2
    assert "holds no run output" in result.stderr and "identical" not in result.stdout
    missing = _script(tmp_path / "absent", empty_b)
    assert missing.returncode == 2 and "is not a folder" in missing.stderr


def test_compare_outputs_names_a_config_in_one_root_only(tmp_path):
    before, after = tmp_path / "before", tmp_path / "after"
    for root, configs in ((before, ["c1"]), (after, ["c1", "c2"])):
        for config in configs:
            (root / config).mkdir(parents=True)
            (root / config / "summary.json").write_text(json.dumps({"config": config,
                                                                     "filters": {}}))
    result = _script(before, after)
    assert result.returncode == 1
    assert f"c2: no summary.json in {before}" in result.stdout
