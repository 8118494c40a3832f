"""A sweep's files: reading, checking and repairing ``runs.csv``, and taking its folder.

:func:`read_rows` reads the rows (dropping a torn last line, counting a duplicated row once,
checking each row against the study), a ``runs.csv`` of an earlier version whose header lacks
the later columns included; :func:`prepare_out` takes the study's folder.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from robot_safety.errors import InputError
from robot_safety.fileio import held_names, shown, write_marker, write_text_atomic
from robot_safety.sweep.study import LATER_COLUMNS, Study, study_columns


def _earlier_header(header: list[str] | None, columns: list[str]) -> bool:
    """``header`` is ``columns`` less a trailing run of :data:`LATER_COLUMNS`."""
    if header is None:
        return False
    later = len(LATER_COLUMNS)
    return any(header == columns[:len(columns) - j] for j in range(1, later + 1))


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
