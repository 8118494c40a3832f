"""Tests of robot_safety.report: the self-contained report.html and the plain-text table."""

from __future__ import annotations

import base64
import json
import math
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

from robot_safety.config import load_config
from robot_safety.report import (
    COMPARE_PLOTS,
    MISSING,
    best_filter,
    format_table,
    format_value,
    write_report,
)
from robot_safety.runner import run_scenario

FILTERS = ["none", "cbf", "gpracbf"]


class _Page(HTMLParser):
    """Collects what the tests look at: attributes, images and the summary table's rows."""

    def __init__(self) -> None:
        super().__init__()
        self.attrs: list[tuple[str, str, str]] = []  # (tag, attribute, value)
        self.imgs: list[str] = []
        self.tags: list[str] = []
        self.rows: dict[str, dict] = {}  # filter -> {"classes", "cells": [(class, text)]}
        self.headings: list[str] = []
        self._table: str | None = None
        self._row: str | None = None
        self._cell: list | None = None
        self._heading: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        self.tags.append(tag)
        self.attrs += [(tag, k, v) for k, v in a.items()]
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "table":
            self._table = a.get("class", "")
        if tag == "tr" and self._table == "summary safety" and "data-filter" in a:
            self._row = a["data-filter"]
            self.rows[self._row] = {"classes": a.get("class", "").split(), "cells": []}
        if tag == "td" and self._row is not None:
            self._cell = [a.get("class", ""), ""]
        if tag in ("h2", "h3"):
            self._heading = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None and self._row is not None:
            self.rows[self._row]["cells"].append((self._cell[0], self._cell[1].strip()))
            self._cell = None
        if tag == "tr":
            self._row = None
        if tag == "table":
            self._table = None
        if tag in ("h2", "h3") and self._heading is not None:
            self.headings.append("".join(self._heading).strip())
            self._heading = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[1] += data
        if self._heading is not None:
            self._heading.append(data)


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


def cell(page: _Page, name: str, css: str) -> str:
    """Text of the summary cell of class ``css`` in the row of filter ``name``."""
    texts = [t for c, t in page.rows[name]["cells"] if css in c.split()]
    assert len(texts) == 1, (name, css, page.rows[name])
    return texts[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A real 1.5 s compare of three filters on the paper's case 1 (a few seconds)."""
    out = tmp_path_factory.mktemp("compare")
    cfg = load_config("paper_case1", ["sim.duration=1.5"])
    run_scenario(cfg, FILTERS, out)
    return out


@pytest.fixture(scope="module")
def summary(run_dir) -> dict:
    return json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def report(run_dir, summary) -> Path:
    return write_report(summary, run_dir)


@pytest.mark.slow
def test_report_is_written_in_the_run_folder(report, run_dir):
    assert report == run_dir / "report.html"
    assert report.is_file()
    text = report.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert text.rstrip().endswith("</html>")


@pytest.mark.slow
def test_report_is_self_contained(report, run_dir):
    page = parse(report)
    assert "script" not in page.tags and "link" not in page.tags and "iframe" not in page.tags
    text = report.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text and "url(" not in text
    for tag, attr, value in page.attrs:
        if attr == "src":
            assert value.startswith("data:image/png;base64,"), (tag, value[:60])
        if attr == "href":
            assert "://" not in value and not value.startswith("/"), value
            assert (run_dir / value).is_file(), f"dangling relative link {value}"


@pytest.mark.slow
def test_header_names_the_scenario_settings(report, summary):
    text = report.read_text(encoding="utf-8")
    for key in ("scenario", "plant", "barrier", "gp_data"):
        assert f">{summary[key]}<" in text, key
    assert f">{summary['f_limit_N']:g} N<" in text
    assert f">{summary['seed']}<" in text
    assert "constrained mean margin" in text and "smaller is less conservative" in text


@pytest.mark.slow
def test_every_filter_row_shows_its_violation_count(report, summary):
    page = parse(report)
    assert list(page.rows) == FILTERS == list(summary["filters"])
    for name, entry in summary["filters"].items():
        assert cell(page, name, "viol") == str(entry["violations"])
        assert cell(page, name, "name").startswith(name)


@pytest.mark.slow
def test_rows_are_marked_violated_or_safe(report, summary):
    entries = summary["filters"]
    assert entries["none"]["violations"] > 0, "the unfiltered run must violate for this test"
    page = parse(report)
    for name, entry in entries.items():
        classes = page.rows[name]["classes"]
        if entry["violations"] > 0:
            assert "violated" in classes and "safe" not in classes
        else:
            assert "safe" in classes and "violated" not in classes


@pytest.mark.slow
def test_least_conservative_safe_filter_is_highlighted(report, summary):
    safe = {n: e["constrained_mean_margin_N"] for n, e in summary["filters"].items()
            if e["violations"] == 0 and e["constrained_mean_margin_N"] is not None}
    assert safe
    expected = min(safe, key=safe.get)
    assert best_filter(summary) == expected
    page = parse(report)
    assert [n for n, r in page.rows.items() if "best" in r["classes"]] == [expected]


@pytest.mark.slow
def test_one_embedded_image_per_compare_plot(report, run_dir):
    present = [f for f, _ in COMPARE_PLOTS if (run_dir / f).is_file()]
    assert "compare_force.png" in present and "compare_gp_posterior.png" in present
    page = parse(report)
    assert len(page.imgs) == len(present)
    for src, file in zip(page.imgs, present, strict=True):
        data = base64.b64decode(src.split(",", 1)[1])
        assert data == (run_dir / file).read_bytes()


@pytest.mark.slow
def test_missing_plot_means_one_image_fewer(run_dir, summary, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    (copy / "compare_margin.png").unlink()
    page = parse(write_report(summary, copy))
    present = [f for f, _ in COMPARE_PLOTS if (copy / f).is_file()]
    assert len(page.imgs) == len(present) == len(COMPARE_PLOTS) - 1


@pytest.mark.slow
def test_episode_log_only_for_learning_filters(report, summary):
    page = parse(report)
    assert "gpracbf" in page.headings
    assert "none" not in page.headings and "cbf" not in page.headings
    log = summary["filters"]["gpracbf"]["episode_log"]
    text = report.read_text(encoding="utf-8")
    assert len(log) > 1
    assert all(entry["stop_reason"] in text for entry in log)


@pytest.mark.slow
def test_links_to_trajectories_and_replays(run_dir, summary, tmp_path, report):
    hrefs = {v for t, a, v in parse(report).attrs if a == "href"}
    assert {f"{n}/trajectory.npz" for n in FILTERS} <= hrefs
    assert not any(h.endswith("replay.html") for h in hrefs)  # point mass: no replays
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    for path in (copy / "replay.html", copy / "cbf" / "replay.html"):
        path.write_text("<html></html>", encoding="utf-8")
    hrefs = {v for t, a, v in parse(write_report(summary, copy)).attrs if a == "href"}
    assert {"replay.html", "cbf/replay.html"} <= hrefs
    assert "none/replay.html" not in hrefs


def test_sparse_summary_does_not_crash(tmp_path):
    summary = {
        "scenario": "<odd & name>",
        "filters": {
            "a<b": {"violations": 3, "min_margin_N": None, "filter_time_us": {}},
            "empty": {},
            "nan": {"violations": 0, "constrained_mean_margin_N": float("nan"),
                    "episodes": 2, "episode_log": [{"episode": 1, "stop_reason": None}]},
            "not-a-dict": 5,
        },
    }
    path = write_report(summary, tmp_path / "new")
    text = path.read_text(encoding="utf-8")
    page = parse(path)
    assert "<odd & name>" not in text and "&lt;odd &amp; name&gt;" in text
    assert list(page.rows) == ["a<b", "empty", "nan"]
    assert "violated" in page.rows["a<b"]["classes"]
    assert "safe" not in page.rows["empty"]["classes"]  # unknown count: neither red nor green
    assert cell(page, "a<b", "viol") == "3"
    assert cell(page, "nan", "constrained") == MISSING
    assert page.imgs == []
    assert best_filter(summary) is None
    assert write_report({}, tmp_path / "empty").is_file()


def test_format_value_missing_and_numbers():
    for value in (None, float("nan"), float("inf"), "", []):
        assert format_value(value) == MISSING
    assert format_value(80.0, "d") == "80"
    assert format_value(3, "d") == "3"
    assert format_value(0.12345, ".3f") == "0.123"
    assert format_value("horizon") == "horizon"


@pytest.mark.slow
def test_format_table_has_a_header_and_one_line_per_filter(summary):
    lines = format_table(summary).splitlines()
    assert lines[0].split()[:3] == ["filter", "status", "viol"]
    assert set(lines[1]) <= {"-", " "}
    rows = lines[2:2 + len(FILTERS)]
    assert [r.split()[0] for r in rows] == FILTERS
    for row, name in zip(rows, FILTERS, strict=True):
        entry = summary["filters"][name]
        status = "VIOLATED" if entry["violations"] > 0 else "SAFE"
        assert row.split()[1] == status
        assert str(entry["violations"]) in row.split()
    extra = lines[2 + len(FILTERS):lines.index("")]
    assert len(extra) == (best_filter(summary) is not None)  # the '*' footnote
    assert len({len(line) for line in lines[:2]}) == 1  # header and rule aligned
    # after a blank line: the filter, plant and timing table, one line per filter
    second = lines[lines.index("") + 1:]
    assert second[0].split()[:2] == ["filter", "barrier"] and "filter_us" in second[0]
    assert [r.split()[0] for r in second[2:]] == FILTERS


def test_format_table_survives_missing_keys_and_none():
    summary = {"filters": {"x": {"violations": None, "min_margin_N": math.nan},
                           "y": {"violations": 0, "filter_time_us": None}, "z": {}}}
    lines = format_table(summary).splitlines()
    lines = lines[:lines.index("")]  # the safety table
    assert len(lines) == 2 + 3  # header, rule, one line per filter (no best: no footnote)
    assert [line.split()[0] for line in lines[2:]] == ["x", "y", "z"]
    assert MISSING in lines[2]
    assert format_table({}).splitlines()[0].startswith("filter")


def test_incomplete_final_episode_is_not_called_safe(tmp_path):
    from robot_safety.report import best_filter, format_table, safety_status, write_report

    summary = {"scenario": "t", "plant": "point_mass", "f_limit_N": -8.0, "filters": {
        "gpcbf": {"violations": 0, "completed": False, "constrained_mean_margin_N": 0.01,
                  "max_violation_N": 0.0},
        "cbf": {"violations": 0, "completed": True, "constrained_mean_margin_N": 0.5,
                "max_violation_N": 0.0},
    }}
    assert safety_status(summary["filters"]["gpcbf"]) == "incomplete"
    assert best_filter(summary) == "cbf"  # the truncated run's small margin does not count
    assert "INCOMPLETE" in format_table(summary)
    html = write_report(summary, tmp_path).read_text()
    assert "incomplete" in html and "stopped before the horizon" in html


def test_a_violation_in_a_learning_episode_is_not_called_safe(tmp_path):
    from robot_safety.report import safety_status

    clean = {"violations": 0, "violations_all_episodes": 0, "completed": True,
             "constrained_mean_margin_N": 0.5}
    learned = {"violations": 0, "violations_all_episodes": 7, "completed": True,
               "max_violation_all_episodes_N": 0.4, "constrained_mean_margin_N": 0.1}
    summary = {"scenario": "t", "f_limit_N": -8.0, "filters": {"cbf": clean, "gpcbf": learned}}
    assert safety_status(learned) == "violated-in-learning"
    assert best_filter(summary) == "cbf"  # its smaller margin was bought with a violation
    assert "VIOLATED-IN-LEARNING" in format_table(summary)
    write_report(summary, tmp_path)
    page = (tmp_path / "report.html").read_text()
    assert "VIOLATED-IN-LEARNING" in page and "up to 0.400 N" in page


def test_single_run_report_is_a_run_with_its_own_plots(tmp_path):
    from robot_safety.cli import main

    out = tmp_path / "one"
    assert main(["run", "paper_case1", "--filter", "cbf", "--set", "sim.duration=0.3",
                 "--out", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "Safety-filter run: paper_case1" in page and "comparison" not in page.split("</h1>")[0]
    assert page.count("<img src=\"data:image/png;base64,") == 2  # force and margin (no GP)


def _certified_entry(**extra) -> dict:
    """A certified filter's summary entry with every block the report shows."""
    entry = {
        "status": "violated", "steps": 1000, "violations": 4, "min_margin_N": -0.3,
        "max_violation_N": 0.3, "max_violation_all_episodes_N": 0.5,
        "constrained_mean_margin_N": 0.1, "force_rmse_N": 0.2, "infeasible_steps": 0,
        "infeasible_steps_all_episodes": 2, "episodes": 3, "completed": True,
        "diverged": False, "contact_made": True, "violations_all_episodes": 9,
        "fallback_events": 2, "fallback_steps": 37, "max_violation_in_fallback_N": 0.25,
        "bound_miss_rate": 0.0125, "bound_miss_rate_all_episodes": 0.0375,
        "barrier": "force_bound", "learning_status": "converged", "gp_points": 80,
        "gp_sigma_mean": 0.02, "beta": 2.0, "theta_hat_final": [900.0, 5.0],
        "torque_saturated_steps": 0, "velocity_limit_steps": 3, "position_limit_steps": 0,
        "sensor_faults": 1,
        "filter_time_us": {"median": 101.5, "p99": 4123.4},
        "step_time_us": {"median": 240.25, "p99": 4333.75},
        "assumptions": [
            {"name": "surface position", "held": True, "detail": "onset 0.1 mm closer",
             "action": "the bound starts at the onset"},
            {"name": "damping within bound", "held": False, "detail": "estimated 900 N s/m",
             "action": "the filter holds instead of pressing"},
            {"name": "the bound holds", "held": None, "detail": "checked every step",
             "action": "the safeguard falls back"},
        ],
    }
    entry.update(extra)
    return entry


def _all_cells(path: Path) -> dict[str, list[str]]:
    """Every table row with a data-filter, by table class and filter: its cells' texts."""
    class Cells(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.rows: dict[tuple[str, str], list[str]] = {}
            self.table, self.row, self.cell = "", None, None

        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            if tag == "table":
                self.table = a.get("class") or ""
            if tag == "tr" and "data-filter" in a:
                self.row = (self.table, a["data-filter"])
                self.rows[self.row] = []
            if tag == "td" and self.row is not None:
                self.cell = ""

        def handle_endtag(self, tag):
            if tag == "td" and self.cell is not None and self.row is not None:
                self.rows[self.row].append(self.cell.strip())
                self.cell = None
            if tag == "tr":
                self.row = None

        def handle_data(self, data):
            if self.cell is not None:
                self.cell += data

    parser = Cells()
    parser.feed(path.read_text(encoding="utf-8"))
    return {f"{t}/{n}": cells for (t, n), cells in parser.rows.items()}


def test_every_number_of_the_summary_is_in_one_of_the_tables(tmp_path):
    """The safety table, the filter table and the timing table together show every number
    the columns name, the fallback and certified ones included."""
    from robot_safety.report import COLUMNS, lookup

    summary = {"scenario": "t", "f_limit_N": -8.0, "filters": {"gpracbf": _certified_entry()}}
    cells = _all_cells(write_report(summary, tmp_path))
    safety = cells["summary safety/gpracbf"]
    plant = cells["summary filter/gpracbf"]
    timing = cells["summary timing/gpracbf"]
    assert safety[0].startswith("gpracbf") and "VIOLATED" in safety[0]
    shown = safety[1:] + plant[1:] + timing[1:]
    assert len(shown) == len(COLUMNS)  # each column once, in one of the three tables
    for text, col in zip(shown, [c for t in ("safety", "filter", "timing")
                                 for c in COLUMNS if c.table == t], strict=True):
        value = lookup(summary["filters"]["gpracbf"], col.key)
        if col.key == "infeasible_steps":
            assert text == "0 (2)"
        elif col.key == "assumptions":
            assert text == "1 FAILED, 1 held, 1 not checked"
        else:
            assert text == format_value(value, col.fmt), col.key
    assert "37" in safety and "0.250" in safety and "0.0125" in safety and "0.0375" in safety
    assert "4123.4" in timing and "4333.8" in timing


def test_assumptions_block_says_held_failed_and_not_checked(tmp_path):
    summary = {"scenario": "t", "f_limit_N": -8.0, "filters": {
        "gpracbf": _certified_entry(), "cbf": {"violations": 0, "completed": True}}}
    path = write_report(summary, tmp_path)
    text = path.read_text(encoding="utf-8")
    block = text.split("Assumptions of the certified filters", 1)[1].split("<h2>", 1)[0]
    assert "gpracbf" in block and "cbf<" not in block  # only the certified filter has one
    for state, name in (("held", "surface position"), ("FAILED", "damping within bound"),
                        ("not checked", "the bound holds")):
        row = next(r for r in block.split("<tr>") if name in r)
        assert f">{state}</span>" in row, row
    assert "the filter holds instead of pressing" in block and "estimated 900 N s/m" in block
    verdict = text.split('class="verdict">', 1)[1].split("</p>", 1)[0]
    assert "FAILED" in verdict and "damping within bound" in verdict
    assert "the fallback acted" in verdict and "37 steps" in verdict
    assert "1 FAILED, 1 held, 1 not checked" in format_table(summary)


@pytest.mark.parametrize(("entry", "status"), [
    ({"violations": 0, "completed": True, "contact_made": True}, "safe"),
    ({"violations": 2}, "violated"),
    ({"violations": 0, "violations_all_episodes": 5}, "violated-in-learning"),
    ({"violations": 0, "completed": False}, "incomplete"),
    ({"violations": 0, "diverged": True, "diverged_reason": "diverged at step 3"}, "diverged"),
    ({"violations": 0, "contact_made": False}, "no-contact"),
])
def test_one_spelling_of_each_status(tmp_path, entry, status):
    """summary.json, the text table and the report spell a verdict with the same word
    (upper-case in the tables); files of 0.1.0 spelled two of them differently."""
    from robot_safety.metrics import LEGACY_VERDICTS, VERDICTS, safety_status, verdict_name

    assert safety_status(entry) == status and status in VERDICTS
    summary = {"scenario": "t", "filters": {"f": entry}}
    row = format_table(summary).splitlines()[2].split()
    assert row[:2] == ["f", status.upper()]
    page = parse(write_report(summary, tmp_path))
    assert status in page.rows["f"]["classes"]
    assert page.rows["f"]["cells"][0][1] == f"f{status.upper()}"  # the name and its badge
    assert verdict_name(status) == status
    assert {verdict_name(old) for old in LEGACY_VERDICTS} <= set(VERDICTS)
    assert verdict_name("violating") == "violated" and verdict_name("nonsense") is None


@pytest.mark.browser
def test_report_tables_fit_a_1400px_window(tmp_path):
    """Every table of a compare with every optional column (arm, GP, fallback, certified)
    fits a 1400 px wide window: no table scrolls sideways."""
    from _browser import table_overflow

    names = ["none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf", "energy_tank"]
    summary = {"scenario": "panda_case2", "plant": "arm", "robot": "panda", "f_limit_N": -8.0,
               "filters": {n: _certified_entry(violations=4794 + i,
                                               constrained_mean_margin_N=-2.536)
                           for i, n in enumerate(names)}}
    overflow = table_overflow(write_report(summary, tmp_path / "out"), tmp_path)
    assert len(overflow) == 3 and all(v <= 0 for v in overflow), overflow
