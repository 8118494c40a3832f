"""Monte Carlo safety statistics: many randomized runs of a scenario, in parallel on Ray.

A study is a scenario, the filters to compare, ``--vary KEY=DIST`` items, a seed ``S`` and a
number of runs. Run ``i`` draws every varied value from its own stream ``(S, i, key)`` and its
noise seed from ``(S, i)``, so a run can be recomputed alone, adding a varied key does not move
the others, and two studies with the same seed sample the same values; every filter of a run
sees the same sampled scenario. One run of one filter is one Ray task (:func:`run_one`).

Outputs in the study's folder:

- ``study.json``: what identifies the study (resuming checks it);
- ``runs.csv``: one row per run and filter, appended as each task finishes (a resumed sweep runs
  only the missing rows; a partial last line, from a kill, is dropped first);
- ``sweep.json``: per filter the violating-run count, ``p_violation`` with its exact
  Clopper-Pearson 95 % interval over the valid runs, diverged and invalid runs counted apart,
  incomplete runs and quantiles, recomputed from ``runs.csv``;
- ``sweep_report.html`` (and ``plots/``): the page a user reads
  (:mod:`robot_safety.sweep_report`).
"""

from __future__ import annotations

import contextlib
import csv
import json
import logging
import math
import os
import re
import signal
import socket
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from robot_safety.config import ScenarioConfig, load_config
from robot_safety.errors import ConfigError, InputError, ScenarioError
from robot_safety.fileio import (
    held_names,
    locked_out_dir,
    shown,
    write_marker,
    write_text_atomic,
)
from robot_safety.sweep_rows import truthy, violated

log = logging.getLogger(__name__)

#: ``runs.csv`` columns before the sampled values, and after them.
LEAD_COLUMNS: tuple[str, ...] = ("run", "filter", "seed")
RESULT_COLUMNS: tuple[str, ...] = (
    "completed", "diverged", "episodes", "violations", "violations_all_episodes",
    "max_violation_all_episodes_N", "constrained_mean_margin_N", "infeasible_steps",
    "infeasible_steps_all_episodes", "status", "time_s", "node", "fallback_steps",
    "bound_miss_rate")
#: The last of :data:`RESULT_COLUMNS`, added after robot_safety 0.1.0: a ``runs.csv`` that
#: lacks some of them (a trailing run of them) is read (its rows' missing fields empty) and
#: resumed in its own columns. ``fallback_steps``: steps the safety layer's fallback acted, over
#: every episode; ``bound_miss_rate``: a certified filter's measured bound coverage miss rate
#: over every episode (empty for the others).
LATER_COLUMNS: tuple[str, ...] = ("node", "fallback_steps", "bound_miss_rate")


def _earlier_header(header: list[str] | None, columns: list[str]) -> bool:
    """``header`` is ``columns`` less a trailing run of :data:`LATER_COLUMNS`."""
    if header is None:
        return False
    later = len(LATER_COLUMNS)
    return any(header == columns[:len(columns) - j] for j in range(1, later + 1))


def study_columns(study: Study) -> list[str]:
    """The ``runs.csv`` columns of ``study``."""
    return [*LEAD_COLUMNS, *(k for k, _ in study.vary), *RESULT_COLUMNS]


def node_name() -> str:
    """Which machine runs this: the host name (a Ray task's own node's, from inside it)."""
    return socket.gethostname() or "unknown"

_DIST = re.compile(r"^\s*(uniform|loguniform|normal|choice)\s*\((.*)\)\s*$")


@dataclass(frozen=True)
class Dist:
    """A distribution of one config key.

    ``uniform(a, b)``, ``loguniform(a, b)``, ``normal(mu, sigma)`` or ``choice(v1, v2, ...)``.
    """

    kind: str
    args: tuple[float, ...]

    def sample(self, rng: np.random.Generator) -> float:
        """One value drawn with ``rng``."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        return float(a[int(rng.integers(len(a)))])

    def __str__(self) -> str:
        return f"{self.kind}({', '.join(f'{v:g}' for v in self.args)})"


def parse_dist(text: str, key: str = "") -> Dist:
    """Parse a DIST; raises :class:`ConfigError` naming ``key`` and what is wrong."""
    where = f"--vary {key}" if key else "--vary"
    m = _DIST.match(text)
    if not m:
        raise ConfigError(f"{where}: '{text}' is not a distribution (uniform(a,b), "
                          f"loguniform(a,b), normal(mu,sigma) or choice(v1,v2,...))")
    kind, body = m.group(1), m.group(2)
    try:
        args = tuple(float(v) for v in body.split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{where}: {kind}({body}) needs numbers") from None
    if not all(math.isfinite(v) for v in args):
        raise ConfigError(f"{where}: {kind}({body}) needs finite numbers")
    if kind in ("uniform", "loguniform", "normal") and len(args) != 2:
        raise ConfigError(f"{where}: {kind} takes 2 numbers, got {len(args)}")
    if kind == "choice" and not args:
        raise ConfigError(f"{where}: choice() needs at least one value")
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        raise ConfigError(f"{where}: {kind}(a, b) needs a < b, got {body}")
    if kind == "loguniform" and args[0] <= 0.0:
        raise ConfigError(f"{where}: loguniform(a, b) needs a > 0, got {body}")
    if kind == "normal" and args[1] <= 0.0:
        raise ConfigError(f"{where}: normal(mu, sigma) needs sigma > 0, got {body}")
    return Dist(kind, args)


def parse_vary(items: Iterable[str]) -> dict[str, Dist]:
    """``KEY=DIST`` items -> ordered key -> :class:`Dist` (a key given twice is an error)."""
    out: dict[str, Dist] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--vary '{item}': expected KEY=DIST, e.g. "
                              f"contact.true.n=uniform(0.9,1.5)")
        if key in out:
            raise ConfigError(f"--vary {key}: given twice")
        out[key] = parse_dist(text, key)
    return out


@dataclass(frozen=True)
class Study:
    """What identifies a sweep (``study.json``); ``runs`` may grow on a resume."""

    config: str
    overrides: tuple[str, ...]
    vary: tuple[tuple[str, str], ...]
    filters: tuple[str, ...]
    seed: int
    runs: int

    def identity(self) -> dict[str, Any]:
        """Everything but the number of runs."""
        data = asdict(self)
        data.pop("runs")
        return json.loads(json.dumps(data))

    @property
    def dists(self) -> dict[str, Dist]:
        """The parsed DISTs, by key."""
        return {k: parse_dist(v, k) for k, v in self.vary}


def sample_run(study: Study, index: int) -> tuple[dict[str, float], int]:
    """The sampled values and the noise seed of run ``index``: a function of (seed, index) only.

    Each key draws from its own stream ``(seed, index, crc32(key))``; the noise seed from
    ``(seed, index)``. A value of an integer key is rounded to the nearest integer.
    """
    values: dict[str, float] = {}
    for key, dist in study.dists.items():
        rng = np.random.default_rng([study.seed, index, zlib.crc32(key.encode("utf-8"))])
        value = dist.sample(rng)
        values[key] = int(round(value)) if _key_type(study.config, key) is int else value
    noise_seed = int(np.random.default_rng([study.seed, index]).integers(0, 2**31 - 1))
    return values, noise_seed


_INDEXED = re.compile(r"^(.*)\[(\d+)\]$")


def run_config(study: Study, values: dict[str, float]) -> ScenarioConfig:
    """The scenario of one run: the study's overrides, then the sampled values (``--set``).

    A key ``path[i]`` replaces item ``i`` of the list at ``path`` (e.g. ``arm.plane.normal[0]``
    tilts the plane), the other items kept from the study's scenario.
    """
    sampled: list[str] = []
    lists: dict[str, dict[int, float]] = {}
    for key, value in values.items():
        m = _INDEXED.match(key)
        if m:
            lists.setdefault(m.group(1), {})[int(m.group(2))] = value
        else:
            sampled.append(f"{key}={value!r}")
    if lists:
        base = load_config(study.config, list(study.overrides))
        for path, items in lists.items():
            current = list(_get(base, path))
            for i, value in items.items():
                current[i] = value
            sampled.append(f"{path}={current!r}")
    return load_config(study.config, [*study.overrides, *sampled])


def _get(cfg: Any, path: str) -> Any:
    node = cfg
    for part in path.split("."):
        node = _child(node, part)
    return node


_NONE: Any = object()


def _child(node: Any, part: str) -> Any:
    """``node.part``, a registered section of a scenario by its name included (or ``_NONE``)."""
    if isinstance(node, ScenarioConfig) and part in node.extensions:
        return node.extensions[part]
    return getattr(node, part, _NONE)


@lru_cache(maxsize=256)
def _key_type(config: str, key: str) -> type | None:
    """``int`` or ``float`` for a numeric key (or list item ``path[i]``) of the scenario."""
    m = _INDEXED.match(key)
    path = m.group(1) if m else key
    node: Any = load_config(config)
    for part in path.split("."):
        node = _child(node, part)
        if node is _NONE:
            return None
    if m:
        if not isinstance(node, list) or int(m.group(2)) >= len(node):
            return None
        node = node[int(m.group(2))]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        return None
    return type(node)


#: Runs whose sampled scenarios :func:`validate_study` builds before any work; later runs'
#: are built by their tasks (a refused one is an invalid run, ``status = "invalid"``).
FULL_CHECK_RUNS: int = 1000


def validate_study(study: Study, progress: Callable[[str], None] | None = None) -> None:
    """Check the study before any work: the config, every DIST, the keys and sampled values.

    A bounded DIST (uniform, loguniform, choice) is checked at its ends (all its values), so a
    DIST that can leave a key's physical range is refused whatever the runs; the sampled
    scenarios of the first :data:`FULL_CHECK_RUNS` runs are built (as ``--set`` would), so an
    unbounded DIST that leaves it is refused naming the run and the value. Later runs are
    checked by their own task. Costs about a millisecond per checked run.

    Raises:
        ConfigError: naming the key.
    """
    from robot_safety.filters import check_filter_name

    if study.runs < 1:
        raise ConfigError(f"--runs: got {study.runs}, at least 1")
    if study.seed < 0:
        raise ConfigError(f"--seed: got {study.seed}, must be >= 0")
    load_config(study.config, list(study.overrides))
    if not study.filters:
        raise ConfigError("--filters: no filter given")
    seen: set[str] = set()
    for name in study.filters:
        check_filter_name(name, "--filters")
        if name in seen:
            raise ConfigError(f"--filters: '{name}' is given twice")
        seen.add(name)
    dists = study.dists
    for key in dists:
        if _key_type(study.config, key) is None:
            raise ConfigError(f"--vary {key}: not a numeric config key")
    for key, dist in dists.items():
        for end in () if dist.kind == "normal" else dist.args:  # a bounded DIST's ends
            value = int(round(end)) if _key_type(study.config, key) is int else end
            try:
                run_config(study, {key: value})
            except (ConfigError, ScenarioError) as exc:
                raise ConfigError(f"--vary {key}: {dist} reaches {value:.3g}, which the "
                                  f"scenario refuses: {exc}") from None
    checked = min(study.runs, FULL_CHECK_RUNS)
    if progress is not None and checked > 100:
        progress(f"checking the sampled scenarios of {checked} runs"
                 + (f" (the other {study.runs - checked} are checked as they run)"
                    if study.runs > checked else ""))
    for index in range(checked):
        values, _ = sample_run(study, index)
        try:
            run_config(study, values)
        except ConfigError as exc:
            shown_values = {k: float(f"{v:.3g}") for k, v in values.items()}
            raise ConfigError(f"--vary: run {index} samples {shown_values}: {exc}") from None


# ------------------------------------------------------------------------------ one task


def run_one(study: Study, index: int, filter_name: str) -> dict[str, Any]:
    """Run ``filter_name`` on run ``index``'s scenario: its ``runs.csv`` row (no files).

    A sampled scenario the config refuses (only possible past :data:`FULL_CHECK_RUNS`, for an
    unbounded DIST) gives a row with ``status = "invalid"``: an invalid run, never a safe one.
    """
    from robot_safety.metrics import force_noise_std, summarize
    from robot_safety.sim import run_filter

    t0 = time.perf_counter()
    values, noise_seed = sample_run(study, index)
    row: dict[str, Any] = {"run": index, "filter": filter_name, "seed": noise_seed, **values,
                           "node": node_name()}
    try:
        cfg = run_config(study, values)
        run = run_filter(cfg, filter_name, seed=noise_seed)
    except (ConfigError, ScenarioError) as exc:
        log.warning("run %d (%s): sampled scenario refused: %s", index, filter_name, exc)
        row.update(completed=False, diverged=False, episodes=0, violations=0,
                   violations_all_episodes=0, max_violation_all_episodes_N=0.0,
                   constrained_mean_margin_N=math.nan, infeasible_steps=0,
                   infeasible_steps_all_episodes=0, status="invalid",
                   time_s=round(time.perf_counter() - t0, 3), fallback_steps=0,
                   bound_miss_rate="")
        return row
    s = summarize(run, cfg.f_limit, force_noise_std(cfg))
    row.update(completed=s.completed, diverged=s.diverged, episodes=s.episodes,
               violations=s.violations, violations_all_episodes=s.violations_all_episodes,
               max_violation_all_episodes_N=s.max_violation_all_episodes_N,
               constrained_mean_margin_N=s.constrained_mean_margin_N,
               infeasible_steps=s.infeasible_steps,
               infeasible_steps_all_episodes=s.infeasible_steps_all_episodes, status=s.status,
               time_s=round(time.perf_counter() - t0, 3), fallback_steps=s.fallback_steps,
               bound_miss_rate=("" if s.bound_miss_rate_all_episodes is None
                                else round(s.bound_miss_rate_all_episodes, 6)))
    return row


# ------------------------------------------------------------------------------ statistics


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a binomial proportion ``k / n``."""
    from scipy.stats import beta

    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2.0, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a / 2.0, k + 1, n - k))
    return lo, hi


#: Statuses of a run that tested nothing: the tool never pressed, the sampled scenario was
#: refused, or no verdict could be made.
INVALID_STATUSES: tuple[str, ...] = ("no-contact", "invalid", "unknown")


def run_validity(row: Mapping[str, Any]) -> str:
    """What a ``runs.csv`` row is worth: ``"valid"``, ``"diverged"`` or ``"invalid"``.

    Diverged: the state, a command or a sensor failed. Invalid: the run tested nothing
    (:data:`INVALID_STATUSES`).
    """
    if truthy(row.get("diverged")):
        return "diverged"
    if row.get("status") in INVALID_STATUSES:
        return "invalid"
    return "valid"


#: How ``sweep.json`` counts, written into it.
DEFINITION = ("a run violates when the true force passed f_limit in any episode (learning "
              "included); p_violation and its Clopper-Pearson interval p_violation_ci95 are over "
              "the valid runs only: diverged runs (the state, a command or a sensor failed) and "
              "invalid runs (the tool never pressed, or the sampled scenario was refused) are "
              "counted apart (diverged_runs, invalid_runs) and are neither violating nor safe")


def statistics(rows: Sequence[dict[str, Any]], study: Study) -> dict[str, Any]:
    """The ``sweep.json`` of ``rows`` (from ``runs.csv``).

    Per filter: the counts and quantiles of its runs, and for every key varied by ``choice``
    the same per value (``by_choice[key][value]``), e.g. a baseline's margin.
    """
    choices = {k: d.args for k, d in study.dists.items() if d.kind == "choice"}
    per: dict[str, Any] = {}
    for name in study.filters:
        mine = sorted((r for r in rows if r["filter"] == name and int(r["run"]) < study.runs),
                      key=lambda r: int(r["run"]))
        per[name] = _block(mine)
        if choices:
            per[name]["by_choice"] = {
                key: {f"{v:g}": _block([r for r in mine if math.isclose(float(r[key]), v,
                                                                        rel_tol=1e-12)])
                      for v in dict.fromkeys(values)}
                for key, values in choices.items()}
    return {"study": asdict(study), "filters": per, "definition": DEFINITION}


def _block(mine: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts, ``p_violation`` with its interval and quantiles of some runs of one filter.

    The interval is over the valid runs only: a diverged or invalid run says nothing about
    safety, and is counted apart (never as a non-violating run).
    """
    validity = [run_validity(r) for r in mine]
    valid = [r for r, v in zip(mine, validity, strict=True) if v == "valid"]
    n, m = len(mine), len(valid)
    k = sum(violated(r) for r in valid)
    lo, hi = clopper_pearson(k, m)
    maxv = np.array([float(r["max_violation_all_episodes_N"]) for r in valid])
    cmm = np.array([float(r["constrained_mean_margin_N"]) for r in valid])
    cmm = cmm[np.isfinite(cmm)]
    misses = np.array([float(r["bound_miss_rate"]) for r in valid
                       if r.get("bound_miss_rate", "") != ""])

    def q(values: np.ndarray) -> dict[str, float | None]:
        if not values.size:
            return {"50": None, "95": None, "100": None}
        return {p: float(np.percentile(values, float(p))) for p in ("50", "95", "100")}

    return {
        "runs": n, "valid_runs": m, "violating_runs": k,
        "p_violation": k / m if m else None, "p_violation_ci95": [lo, hi],
        "incomplete_runs": sum(not truthy(r["completed"]) for r in valid),
        "diverged_runs": validity.count("diverged"),
        "invalid_runs": validity.count("invalid"),
        # never touched the surface: not a violation, and not the task either
        "no_contact_runs": sum(r.get("status") == "no-contact" for r in mine),
        "max_violation_all_episodes_N": q(maxv),
        "constrained_mean_margin_N": q(cmm),
        # the safety layer's fallback: the runs it acted in (rows that record it)
        "fallback_runs": sum(int(r["fallback_steps"]) > 0 for r in valid
                             if r.get("fallback_steps", "") != ""),
        "bound_miss_rate": q(misses),
    }


# ------------------------------------------------------------------------------ files


_INT_COLUMNS = ("run", "seed", "episodes", "violations", "violations_all_episodes",
                "infeasible_steps", "infeasible_steps_all_episodes")
_FLOAT_COLUMNS = ("max_violation_all_episodes_N", "constrained_mean_margin_N", "time_s")
_BOOL_COLUMNS = ("completed", "diverged")


def _row_problem(row: dict[str, Any], study: Study) -> str | None:
    """What makes a ``runs.csv`` row of ``study`` unusable, or None."""
    from robot_safety.metrics import verdict_name

    for col in _INT_COLUMNS:
        try:
            if int(row[col]) < 0:
                return f"{col} = {row[col]!r:.40} is negative"
        except (TypeError, ValueError):
            return f"{col} = {row[col]!r:.40} is not an integer"
    for col in (*_FLOAT_COLUMNS, *(k for k, _ in study.vary)):
        try:
            float(row[col])
        except (TypeError, ValueError):
            return f"{col} = {row[col]!r:.40} is not a number"
    for col in _BOOL_COLUMNS:
        if row[col] not in ("True", "False"):
            return f"{col} = {row[col]!r:.40} is not True or False"
    if row.get("fallback_steps", "") != "":
        try:
            if int(row["fallback_steps"]) < 0:
                return f"fallback_steps = {row['fallback_steps']!r:.40} is negative"
        except ValueError:
            return f"fallback_steps = {row['fallback_steps']!r:.40} is not an integer"
    if row.get("bound_miss_rate", "") != "":
        try:
            rate = float(row["bound_miss_rate"])
        except ValueError:
            rate = math.nan
        if not 0.0 <= rate <= 1.0:
            return f"bound_miss_rate = {row['bound_miss_rate']!r:.40} is not in [0, 1]"
    if row["filter"] not in study.filters:
        return (f"filter = {row['filter']!r:.40} is not one of the study's "
                f"({', '.join(study.filters)})")
    if row["status"] != "invalid" and verdict_name(row["status"]) is None:
        return f"status = {row['status']!r:.40} is not a verdict"
    return None


def read_rows(path: Path, study: Study | None = None, *, repair: bool = False,
              notice: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """The rows of a ``runs.csv``, one per run and filter.

    A partial last line (a write cut short by a kill) is dropped; with ``repair`` the file is
    cut back to its last complete line, so that appending starts on a line of its own, and
    ``notice`` receives one line saying so. A run and filter written twice (two sweeps at once
    into the folder, before they were locked out of each other) counts once: a run is a
    function of the study and its index, so the copies are equal. With ``study`` every row is
    checked: the header is the study's columns, each row has them all, its numbers, flags,
    filter and status are ones a sweep writes.

    Raises:
        InputError: naming the line of a row that is not one a sweep of ``study`` writes.
    """
    if not path.is_file():
        return []
    raw = path.read_bytes()
    end = len(raw)
    if raw and not raw.endswith(b"\n"):
        end = raw.rfind(b"\n") + 1
        lineno = raw.count(b"\n", 0, end) + 1
        if repair:
            os.truncate(path, end)
        if notice is not None:
            notice(f"{path.name}: dropped a partial last line (line {lineno}, a write cut "
                   f"short); its run is run again")
    try:
        text = raw[:end].decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{shown(path)} line {line}: not UTF-8 text; it is not a runs.csv a "
                         f"sweep wrote (start a new --out)") from None
    reader = csv.reader(text.splitlines())
    header = next(_csv_lines(reader, path), None)
    if header is None:
        return []
    columns = study_columns(study) if study is not None else header
    if study is not None and _earlier_header(header, columns):
        columns = header  # an earlier version's file: its rows lack the later columns
    if study is not None and header != columns:
        raise InputError(f"{shown(path)} line 1: the columns differ from this study's "
                         f"({', '.join(columns[:4])}, ...); it is not this study's runs.csv "
                         f"(start a new --out)")
    first: dict[tuple[str, str], dict[str, Any]] = {}
    for fields in _csv_lines(reader, path):
        lineno = reader.line_num
        if not fields:
            continue
        if len(fields) != len(header):
            if study is None:
                continue
            raise InputError(f"{shown(path)} line {lineno}: {len(fields)} fields, the header "
                             f"has {len(header)}; fix or delete that line")
        row = dict(zip(header, fields, strict=True))
        for col in LATER_COLUMNS:
            row.setdefault(col, "")
        if study is None:
            if row.get("time_s") in (None, ""):
                continue
        else:
            problem = _row_problem(row, study)
            if problem is not None:
                raise InputError(f"{shown(path)} line {lineno}: {problem}; fix or delete that "
                                 f"line")
        first.setdefault((row["run"], row["filter"]), row)
    return list(first.values())


def _csv_lines(reader: Any, path: Path) -> Iterator[list[str]]:
    """The rows of ``reader``; a line the csv module cannot read is an error naming it."""
    while True:
        try:
            yield next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise InputError(f"{shown(path)} line {reader.line_num}: {exc}; fix or delete that "
                             f"line") from None


def prepare_out(out: Path, study: Study, command: Sequence[str] | None = None) -> None:
    """Take the locked ``out`` for ``study``: a new or empty folder, or the same study's.

    Raises:
        InputError: ``out`` holds another study, or files that are not a sweep's.
    """
    marker = out / "study.json"
    if marker.is_file():
        try:
            old = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"--out '{shown(out)}': its study.json is unreadable ({exc}); "
                             f"use a new folder") from None
        mine = study.identity()
        if not isinstance(old, dict) or {k: old.get(k) for k in mine} != mine:
            diff = [k for k in mine if not isinstance(old, dict) or old.get(k) != mine[k]]
            raise InputError(f"--out '{shown(out)}' holds another study (different "
                             f"{', '.join(diff)}); use a new folder")
    elif held_names(out):
        raise InputError(f"--out '{shown(out)}' is not empty and holds no sweep (no "
                         f"study.json)")
    try:
        write_marker(out, "sweep", command)
        write_text_atomic(marker, json.dumps(asdict(study), indent=1) + "\n")
    except OSError as exc:
        raise InputError(f"--out '{shown(out)}' is not writable: {exc.strerror or exc}") \
            from None


# ------------------------------------------------------------------------------ the sweep


ProgressFn = Callable[[str], None]


def run_sweep(study: Study, out: Path, *, workers: int | None = None, address: str | None = None,
              progress: ProgressFn | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None,
              validated: bool = False, command: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the missing rows of ``study`` on Ray, appending them to ``out/runs.csv``.

    Args:
        study: the sweep.
        out: its folder (new, empty, or the same study's: then only missing rows run). It is
            locked before anything in it is read or written.
        workers: CPUs of the local Ray (default: all); ignored with ``address``.
        address: an existing Ray cluster to join (``ray start --head`` prints it); without it
            the sweep starts a Ray instance of its own (never another's), stopped at the end.
        progress: callback receiving progress lines.
        on_row: callback receiving each finished row (after it is on disk).
        validated: the caller has run :func:`validate_study` on ``study`` already.
        command: the command line, for the folder's marker.

    Returns:
        The ``sweep.json`` dict (also written).

    Raises:
        InputError: the folder is unusable or busy, its ``runs.csv`` has a corrupt row, or
            ``address`` cannot be reached.
    """
    if not validated:
        validate_study(study, progress)
    if address:  # before the folder is taken: an unreachable cluster leaves nothing behind
        check_address(address)
    with locked_out_dir(out):  # one sweep at a time reads and appends a study's runs.csv
        prepare_out(out, study, command)
        csv_path = out / "runs.csv"
        rows = read_rows(csv_path, study, repair=True, notice=progress or log.warning)
        done = {(int(r["run"]), r["filter"]) for r in rows}
        todo = [(i, f) for i in range(study.runs) for f in study.filters if (i, f) not in done]
        columns = _file_columns(csv_path, study)
        if todo:
            _execute(study, todo, csv_path, columns, rows, workers, address, progress, on_row)
        rows = read_rows(csv_path, study)
        summary = statistics(rows, study)
        write_text_atomic(out / "sweep.json", json.dumps(summary, indent=1) + "\n")
        from robot_safety.sweep_report import write_sweep_report

        write_sweep_report(summary, rows, out)
    return summary


def _file_columns(path: Path, study: Study) -> list[str]:
    """The columns new rows of ``study`` are appended in: the file's own, if it has a header.

    A file of an earlier version lacks :data:`LATER_COLUMNS`; its new rows leave them out,
    so that every line of the file keeps its header's fields.
    """
    columns = study_columns(study)
    if path.is_file():
        with path.open(newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and _earlier_header(header, columns):
            return header
    return columns


#: Seconds an ``--address`` may take to answer before the sweep gives up on it.
ADDRESS_TIMEOUT_S: float = 10.0

#: The client preface of HTTP/2 and an empty SETTINGS frame: a gRPC server (a Ray head's GCS)
#: answers with a SETTINGS frame of its own.
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def check_address(address: str, timeout: float = ADDRESS_TIMEOUT_S) -> None:
    """Fail at once, in one line, when ``address`` is not a Ray head that answers.

    Ray's own connection retries an unreachable address for ever; this checks first that the
    host resolves, that something accepts a connection on the port within ``timeout`` and that
    it speaks gRPC (as a Ray head's GCS does). ``auto`` (the head started on this machine) is
    left to Ray.

    Raises:
        InputError: naming the address and what failed.
    """
    if address == "auto":
        return
    where = f"--address '{shown(address)}'"
    text = address.removeprefix("ray://")
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(f"{where}: expected HOST:PORT of a Ray head (ray start --head prints "
                         f"it), e.g. 127.0.0.1:6379")
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout) as sock:
            sock.settimeout(timeout)
            sock.sendall(_H2_PREFACE)
            answer = sock.recv(9)
    except socket.gaierror as exc:
        raise InputError(f"{where}: cannot resolve the host ({exc.strerror or exc})") from None
    except ConnectionRefusedError:
        raise InputError(f"{where}: nothing listens there (connection refused); start the "
                         f"cluster with 'ray start --head', or drop --address to run on "
                         f"this machine") from None
    except TimeoutError:
        raise InputError(f"{where}: no answer within {timeout:g} s") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot connect ({exc.strerror or exc})") from None
    if len(answer) < 9 or answer[3] != 0x04:
        raise InputError(f"{where}: something answers there, but not a Ray head (no gRPC)")


def _descendants(pid: int) -> list[int]:
    """The live processes below ``pid`` (Linux ``/proc``; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != "Z":
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, stack = [], list(children.get(pid, []))
    while stack:
        child = stack.pop()
        found.append(child)
        stack.extend(children.get(child, []))
    return found


def _end_leftovers(pid: int, grace_s: float = 5.0) -> None:
    """After Ray's shutdown, end what is left of the processes it started below ``pid``."""
    deadline = time.monotonic() + grace_s
    while _descendants(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        left = _descendants(pid)
        if not left:
            return
        for child in left:
            try:
                os.kill(child, sig)
            except ProcessLookupError:
                pass
        time.sleep(0.5)


def _execute(study: Study, todo: list[tuple[int, str]], csv_path: Path, columns: list[str],
             rows: list[dict[str, Any]], workers: int | None, address: str | None,
             progress: ProgressFn | None,
             on_row: Callable[[dict[str, Any]], None] | None) -> None:
    """Run ``todo`` on Ray, appending each row to ``csv_path`` as it finishes.

    SIGTERM and Ctrl-C only set a flag here, read between waits (an exception raised inside
    Ray's own calls can abort its core); the sweep then stops as :class:`KeyboardInterrupt`,
    cancels what is pending, shuts its Ray down with the signals held off, and ends any of the
    processes it started that outlive that.
    """
    try:
        import ray
    except ImportError:
        raise InputError("robot-safety sweep needs Ray: pip install 'robot_safety[sweep]'") \
            from None
    main = threading.current_thread() is threading.main_thread()
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    handled = (signal.SIGTERM, signal.SIGINT)
    previous = {sig: signal.getsignal(sig) for sig in handled} if main else {}
    for sig in previous:
        signal.signal(sig, on_signal)
    started_here = not ray.is_initialized()
    try:
        if started_here:
            _init_ray(ray, address, workers, keep_handler=bool(previous))
            for sig in previous:  # in case Ray replaced it after all
                signal.signal(sig, on_signal)
        _run_tasks(ray, study, todo, csv_path, columns, rows, progress, on_row, stop)
    finally:
        for sig in previous:  # no signal interrupts the cleanup
            signal.signal(sig, signal.SIG_IGN)
        try:
            if started_here:
                with _signals_ignored(tuple(previous)), contextlib.suppress(Exception):
                    ray.shutdown()  # (also after a start cut short)
                if not address:
                    _end_leftovers(os.getpid())
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@contextlib.contextmanager
def _signals_ignored(signals: tuple[int, ...]) -> Iterator[None]:
    """Keep ``signals`` ignored at the C level while inside (for ``ray.shutdown``).

    Ray's shutdown resets SIGTERM to its default action about 0.3 s in and takes a second more:
    a second SIGTERM then would kill the process before it ends its Ray's processes. A thread
    sets the action back to "ignore" every few milliseconds meanwhile (through libc: only the
    main thread may call :func:`signal.signal`); the caller restores its handlers afterwards.
    """
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        libc.signal.argtypes, libc.signal.restype = [ctypes.c_int, ctypes.c_void_p], \
            ctypes.c_void_p
    except (OSError, AttributeError):
        yield
        return
    done = threading.Event()

    def hold() -> None:
        while True:
            for sig in signals:
                libc.signal(int(sig), 1)  # SIG_IGN
            if done.wait(0.005):
                return

    keeper = threading.Thread(target=hold, name="sweep-signals", daemon=True)
    keeper.start()
    try:
        yield
    finally:
        done.set()
        keeper.join()


def _init_ray(ray: Any, address: str | None, workers: int | None, keep_handler: bool) -> None:
    """Start the sweep's own Ray instance, or join ``address``.

    ``ray.init`` replaces the SIGTERM handler with one that exits the process at once (and
    another whose exit can abort Ray's core): with ``keep_handler`` the sweep's own stays,
    through the hook Ray installs them with, so a SIGTERM during the start is read like any
    other.

    Raises:
        InputError: Ray refused to start or join.
    """
    utils = getattr(getattr(ray, "_private", None), "utils", None)
    install = getattr(utils, "set_sigterm_handler", None) if keep_handler else None
    if install is not None:
        utils.set_sigterm_handler = lambda handler: None  # type: ignore[union-attr]
    try:
        if address:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:  # always an instance of its own, never a cluster already running
            ray.init(address="local", num_cpus=workers, include_dashboard=False,
                     log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise InputError(f"{'--address ' + shown(address) if address else 'Ray'}: cannot start "
                         f"or join Ray: {' '.join(str(exc).split())}") from None
    finally:
        if install is not None:
            utils.set_sigterm_handler = install  # type: ignore[union-attr]


def sweep_progress(done: int, todo: int, before: int, violating: int, elapsed: float) -> str:
    """A sweep's progress line, with the time left for the whole sweep.

    Args:
        done: rows finished by this command.
        todo: rows this command runs.
        before: rows already in ``runs.csv`` when it started (a resumed sweep).
        violating: violating rows so far, the earlier ones included.
        elapsed: seconds since this command's first task was submitted.

    Returns:
        ``"12/300 rows (5.1/min), sweep ~56 min 10 s left, violating so far 2"``: the time
        left is the rows left at the rate this command has finished them (every worker's).
    """
    from robot_safety.runner import format_duration

    rate = done / max(elapsed, 1e-9)
    left = format_duration((todo - done) / rate) if rate > 0 else "?"
    return (f"{done + before}/{todo + before} rows ({rate * 60:.1f}/min), sweep "
            f"{'' if left.startswith('<') else '~'}{left} left, violating so far {violating}")


def _run_tasks(ray: Any, study: Study, todo: list[tuple[int, str]], csv_path: Path,
               columns: list[str], rows: list[dict[str, Any]], progress: ProgressFn | None,
               on_row: Callable[[dict[str, Any]], None] | None, stop: threading.Event) -> None:
    """Submit ``todo`` a window at a time and write the rows as they come."""
    task = ray.remote(num_cpus=1, max_retries=2)(run_one)
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    window = max(64, 4 * cpus)  # tasks in flight: enough to keep every CPU busy
    queue = iter(todo)
    pending: dict[Any, tuple[int, str]] = {}

    def submit() -> None:
        for i, f in queue:
            pending[task.remote(study, i, f)] = (i, f)
            if len(pending) >= window:
                return

    new_file = not csv_path.is_file() or csv_path.stat().st_size == 0
    t0, n_done, bad = time.perf_counter(), 0, sum(violated(r) for r in rows)
    try:
        submit()
        with csv_path.open("a", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            if new_file:
                writer.writeheader()
                fh.flush()
            while pending:
                if stop.is_set():
                    raise KeyboardInterrupt
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in ready:
                    pending.pop(ref)
                    row = ray.get(ref)
                    writer.writerow(row)
                    fh.flush()
                    n_done += 1
                    bad += violated(row)
                    if progress is not None:
                        progress(sweep_progress(n_done, len(todo), len(rows), bad,
                                                time.perf_counter() - t0))
                    if on_row is not None:
                        on_row(row)
                submit()
        if stop.is_set():
            raise KeyboardInterrupt
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
