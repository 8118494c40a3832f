"""Compare two folders of run outputs exactly, timings aside (a refactor's before and after).

    python scripts/compare_outputs.py BEFORE AFTER

``BEFORE`` and ``AFTER`` each hold one ``robot-safety compare`` output folder per config
(``BEFORE/<config>/summary.json``, ``BEFORE/<config>/<filter>/trajectory.npz``). Every array of
every trajectory (dtype, shape, values, NaN in place) and every value of every filter's
``summary.json`` entry must be equal, but the per-step timings (``filter_time_us``,
``step_time_us``) and the run record. A config in one root only is a difference. Prints what
was compared and each difference; exits 1 if there is one, 2 when a root is not a folder of run
outputs (nothing to compare is never reported as identical).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

TIMING = {"filter_time_us", "step_time_us"}
RECORD = {"record", "duration_s"}


def compare(before: Path, after: Path) -> tuple[list[str], dict[str, int]]:
    """The differences between two output roots, and how much was compared."""
    diffs: list[str] = []
    counts = {"configs": 0, "filter runs": 0, "arrays": 0, "summary values": 0}
    only_after = sorted({p.parent.name for p in after.glob("*/summary.json")}
                        - {p.parent.name for p in before.glob("*/summary.json")})
    diffs += [f"{config}: no summary.json in {before}" for config in only_after]
    for path in sorted(before.glob("*/summary.json")):
        config = path.parent.name
        other = after / config / "summary.json"
        if not other.is_file():
            diffs.append(f"{config}: no summary.json in {after}")
            continue
        counts["configs"] += 1
        a, b = json.loads(path.read_text()), json.loads(other.read_text())
        top_a = {k: v for k, v in a.items() if k not in RECORD | {"filters"}}
        top_b = {k: v for k, v in b.items() if k not in RECORD | {"filters"}}
        diffs += [f"{config}: '{k}' differs" for k in sorted(set(top_a) | set(top_b))
                  if top_a.get(k) != top_b.get(k)]
        if list(a["filters"]) != list(b["filters"]):
            diffs.append(f"{config}: filters {list(a['filters'])} against {list(b['filters'])}")
        for name, entry in a["filters"].items():
            if name not in b["filters"]:
                continue
            counts["filter runs"] += 1
            other_entry = b["filters"][name]
            keys = sorted((set(entry) | set(other_entry)) - TIMING)
            counts["summary values"] += len(keys)
            diffs += [f"{config}/{name}: '{k}' {entry.get(k)!r} against {other_entry.get(k)!r}"
                      for k in keys if entry.get(k) != other_entry.get(k)]
            with np.load(path.parent / name / "trajectory.npz") as za, \
                    np.load(other.parent / name / "trajectory.npz") as zb:
                if set(za.files) != set(zb.files):
                    diffs.append(f"{config}/{name}: arrays {sorted(set(za.files) ^ set(zb.files))}"
                                 f" in one file only")
                for key in sorted((set(za.files) & set(zb.files)) - TIMING):
                    x, y = za[key], zb[key]
                    counts["arrays"] += 1
                    if x.dtype != y.dtype or x.shape != y.shape or not np.array_equal(
                            x, y, equal_nan=x.dtype.kind in "fc"):
                        diffs.append(f"{config}/{name}/{key}: differs")
    return diffs, counts


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    before, after = map(Path, argv)
    for root in (before, after):
        if not root.is_dir():
            print(f"error: {root} is not a folder", file=sys.stderr)
            return 2
        if not any(root.glob("*/summary.json")):
            print(f"error: {root} holds no run output (no {root}/<config>/summary.json): "
                  "nothing to compare", file=sys.stderr)
            return 2
    diffs, counts = compare(before, after)
    print(", ".join(f"{n} {what}" for what, n in counts.items()) + " compared exactly "
          "(timings aside)")
    print("\n".join(diffs) if diffs else "identical")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
