"""A compare's one-page report: ``report.html`` and the plain-text summary table.

Reads only the ``summary.json`` dict written by :func:`robot_safety.runner.run_scenario` and the
files beside it in the output folder. The page is static and self-contained: inline CSS, no
script, no network; the compare plots are embedded as base64 PNG, and the per-filter outputs
(``<filter>/trajectory.npz``, ``<filter>/*.png``, ``<filter>/replay.html``, ``replay.html``)
are linked relatively, so the folder can be moved or archived as a whole.

Every metric is measured on the TRUE contact force (forces negative when pressing; safe means
``f_c >= f_limit``, margin ``f_c - f_limit``). Missing keys, ``None`` and NaN are shown as "—".
"""

from __future__ import annotations

import base64
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from robot_safety import assets
from robot_safety.fileio import write_text_atomic
from robot_safety.metrics import best_filter, safety_status, status_label
from robot_safety.plots import filter_styles

log = logging.getLogger(__name__)

MISSING = "—"
"""Shown for a missing, ``None`` or non-finite value."""

COMPARE_PLOTS = (
    ("compare_force.png", "True contact force of every filter, with the desired force and the "
                          "limit (negative = pressing)."),
    ("compare_margin.png", "True safety margin f_c − f_limit (top; below 0 = violated) and the "
                           "barrier value h each filter saw (bottom)."),
    ("compare_gp_posterior.png", "GP residual posterior of the GP filters: mean ± β·σ over "
                                 "time."),
)
"""Compare plots embedded in the page, in order, with their captions."""

FILTER_FILES = (
    ("trajectory.npz", "trajectory"),
    ("force.png", "force"),
    ("margin.png", "margin"),
    ("gp_posterior.png", "GP posterior"),
    ("replay.html", "3-D replay"),
)
"""Per-filter files linked from the outputs table (when they exist), with their link texts."""

LEGEND = (
    "All metrics use the TRUE simulated contact force f_c, not the noisy measurement, over the "
    "reported (last) episode; forces are negative when pressing and the filter must keep "
    "f_c ≥ f_limit, i.e. margin = f_c − f_limit ≥ 0. "
    "<b>status</b>: SAFE (no violation in any episode, the full horizon, contact made), "
    "VIOLATED (in the reported episode), VIOLATED-IN-LEARNING (only in an earlier learning "
    "episode), INCOMPLETE (the reported episode stopped early), DIVERGED (the state, a command "
    "or a sensor became unusable), NO-CONTACT (the tool never pressed: the run tested "
    "nothing); summary.json holds the same words in lower case. "
    "<b>violations</b>: control steps with f_c < f_limit. "
    "<b>max violation</b>: the largest amount by which f_c went below f_limit [N] (0 if "
    "never), in the reported episode and over every episode, learning ones included. "
    "<b>min margin</b>: the smallest margin over the episode [N]; negative means violated. "
    "<b>constrained mean margin</b>: the mean margin over the steps where the desired force f_d "
    "is beyond the limit (f_d < f_limit), i.e. how far from the limit the filter holds the "
    "force when the limit matters — smaller is less conservative, below 0 is unsafe; among the "
    "safe filters the smallest is highlighted. "
    "<b>force RMSE</b>: RMS error of f_c against the best safe target max(f_d, f_limit) [N]. "
    "<b>infeasible</b>: steps where the filter's optimisation had no solution (in brackets: "
    "over all episodes, when different). "
    "<b>episodes</b>: episodes run; learning filters collect GP data in earlier episodes and "
    "report the last one. "
    "<b>fallback</b>: over every episode, the filter's switches into its fallback (events), "
    "the steps the fallback acted and the largest violation while it acted [N]. "
    "<b>bound miss rate</b> (certified filters): the fraction of windows of readings in "
    "contact whose mean fell below the certified lower bound, in the reported episode and over "
    "every episode. "
    "<b>assumptions</b> (certified filters): how many of the guarantee's assumptions the "
    "online checks found held, FAILED or could not check (details below the tables). "
    "<b>barrier</b>: what the filter's barrier is on: <i>model</i> (the paper's model force), "
    "<i>measured</i> (the sensed force) or <i>force_bound</i> (a learned high-probability lower "
    "bound of the true force). <b>learning</b>: the filter's learning state at the end. "
    "<b>GP points</b>, <b>GP mean σ</b>, <b>β</b>: size of the GP data set, mean posterior "
    "standard deviation along the reported episode of what the GP learns — the barrier-rate "
    "residual [N/s] (model / measured barrier) or the force residual [N] (force bound) — and "
    "the multiplier β of σ in the filter's robust GP bound. "
    "<b>adapted [k, b]</b>: the contact parameters the filter believes at the end. "
    "<b>torque-sat.</b> / <b>vel.-lim.</b> / <b>joint-lim.</b> (arm only): steps where the "
    "joint torques saturated, a joint velocity exceeded its limit or a joint sat on an end stop "
    "of its range; <b>sensor faults</b>: readings the fault monitor rejected. Amber: a non-zero "
    "count of infeasible, fallback, saturated, limited or faulty steps, or a failed "
    "assumption. "
    "<b>timing</b>: wall-clock time of the safety filter alone and of a whole control step "
    "[µs], median and 99th percentile (machine dependent)."
)
"""The metric legend, as HTML (every piece of it is literal text written here)."""

@dataclass(frozen=True)
class Column:
    """One column of a summary table (HTML and text).

    Attributes:
        key: dotted path into a filter's summary entry, e.g. ``"filter_time_us.median"``.
        label: HTML column heading.
        unit: HTML unit line under the heading ("" for none).
        text: plain-text column heading.
        fmt: format spec of a float value, e.g. ``".3f"``.
        optional: shown only if at least one filter has the key.
        group: HTML heading spanning consecutive columns of the same group ("" for none).
        in_text: also shown by :func:`format_table`.
        table: the table it is in (a key of :data:`TABLES`).
    """

    key: str
    label: str
    unit: str
    text: str
    fmt: str
    optional: bool = False
    group: str = ""
    in_text: bool = True
    table: str = "safety"


#: The report's tables, in order: key, heading, note under it. Each fits a 1400 px window.
TABLES: tuple[tuple[str, str, str], ...] = (
    ("safety", "Safety and tracking",
     "Red rows: a violation (in the reported episode, or in a learning one); green: none; "
     "amber: no contact or an incomplete horizon. Highlighted cell: the smallest constrained "
     "mean margin among the safe filters. Infeasible in brackets: over all episodes."),
    ("filter", "Filter, learning and plant", ""),
    ("timing", "Timing", "Wall-clock time per control step on this machine (machine "
                         "dependent; median and 99th percentile)."),
)

COLUMNS = (
    Column("violations", "violations", "steps", "viol", "d"),
    Column("max_violation_N", "reported", "N", "max_viol_N", ".3f",
           group="max violation"),
    Column("max_violation_all_episodes_N", "all episodes", "N", "max_viol_all_N", ".3f",
           optional=True, group="max violation"),
    Column("min_margin_N", "min margin", "N", "min_margin_N", ".3f"),
    Column("constrained_mean_margin_N", "constrained mean margin", "N", "constr_margin_N",
           ".3f"),
    Column("force_rmse_N", "force RMSE", "N", "rmse_N", ".3f"),
    Column("infeasible_steps", "infeasible", "steps", "infeas", "d"),
    Column("episodes", "episodes", "", "ep", "d"),
    Column("fallback_events", "events", "", "fb_events", "d", optional=True, group="fallback"),
    Column("fallback_steps", "steps", "", "fb_steps", "d", optional=True, group="fallback",
           in_text=False),
    Column("max_violation_in_fallback_N", "max violation", "N", "fb_max_viol_N", ".3f",
           optional=True, group="fallback", in_text=False),
    Column("bound_miss_rate", "reported", "", "bound_miss", ".3g", optional=True,
           group="bound miss rate"),
    Column("bound_miss_rate_all_episodes", "all episodes", "", "bound_miss_all", ".3g",
           optional=True, group="bound miss rate", in_text=False),
    Column("barrier", "barrier", "", "barrier", "s", optional=True, table="filter"),
    Column("learning_status", "learning", "", "learning", "s", optional=True, table="filter",
           in_text=False),
    Column("assumptions", "assumptions", "", "assumptions", "s", optional=True,
           table="filter"),
    Column("gp_points", "points", "", "gp_pts", "d", optional=True, group="GP", table="filter"),
    Column("gp_sigma_mean", "mean σ", "", "gp_sigma", ".3f", optional=True, group="GP",
           table="filter"),
    Column("beta", "β", "", "beta", ".3g", optional=True, group="GP", table="filter"),
    Column("theta_hat_final", "adapted [k, b]", "N/m, N s/m", "theta_hat", ".4g",
           optional=True, table="filter", in_text=False),
    Column("torque_saturated_steps", "torque-sat.", "steps", "tau_sat", "d", optional=True,
           group="arm", table="filter"),
    Column("velocity_limit_steps", "vel.-lim.", "steps", "vel_lim", "d", optional=True,
           group="arm", table="filter"),
    Column("position_limit_steps", "joint-lim.", "steps", "q_lim", "d", optional=True,
           group="arm", table="filter"),
    Column("sensor_faults", "sensor faults", "", "sensor_faults", "d", optional=True,
           table="filter", in_text=False),
    Column("filter_time_us.median", "median", "µs", "filter_us", ".1f", group="filter",
           table="timing"),
    Column("filter_time_us.p99", "p99", "µs", "filter_p99", ".1f", group="filter",
           table="timing", in_text=False),
    Column("step_time_us.median", "median", "µs", "step_us", ".1f", group="whole step",
           table="timing"),
    Column("step_time_us.p99", "p99", "µs", "step_p99", ".1f", group="whole step",
           table="timing", in_text=False),
)
"""The summary tables' columns, in order."""

_WARN_KEYS = {
    "infeasible_steps": "infeasible_steps_all_episodes",
    "torque_saturated_steps": "torque_saturated_steps",
    "velocity_limit_steps": "velocity_limit_steps",
    "position_limit_steps": "position_limit_steps",
    "fallback_events": "fallback_events",
    "max_violation_in_fallback_N": "max_violation_in_fallback_N",
    "sensor_faults": "sensor_faults",
}
"""Summary cells shown in amber when their count (or the paired count) is non-zero."""

_LOG_LABELS = {
    "episode": "episode", "steps": "steps", "stop_reason": "stop reason",
    "violations": "violations", "infeasible_steps": "infeasible",
    "torque_saturated_steps": "torque-sat.", "velocity_limit_steps": "vel.-lim.",
    "position_limit_steps": "joint-lim.", "fallback_events": "fallback events",
    "fallback_steps": "fallback steps", "outcome": "outcome",
    "gp_points_added": "GP points added", "gp_sigma_mean": "σ after learning [N/s]",
    "gp_amplitude_1": "GP amplitude 1", "gp_amplitude_2": "GP amplitude 2",
}
"""Headings of known episode-log keys; other keys are shown under their own name."""


def lookup(entry: Mapping[str, Any], key: str) -> Any:
    """The value at dotted path ``key`` in ``entry``, or ``None`` where any part is missing.

    Args:
        entry: a filter's summary entry.
        key: dotted path, e.g. ``"filter_time_us.median"``.

    Returns:
        The value, or ``None``.
    """
    value: Any = entry
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value


def format_value(value: Any, fmt: str = ".3g") -> str:
    """A table cell's text: numbers formatted, missing/None/non-finite as :data:`MISSING`.

    Args:
        value: the value (number, string, anything else).
        fmt: format spec for floats; ``"d"`` shows integral values as integers.

    Returns:
        The text (not HTML-escaped).
    """
    if value is None or isinstance(value, bool):
        return MISSING if value is None else str(value)
    if isinstance(value, int):
        return str(value) if fmt == "d" else format(value, fmt)
    if isinstance(value, float):
        if not math.isfinite(value):
            return MISSING
        if fmt == "d":
            return str(int(value)) if value.is_integer() else format(value, ".3g")
        return format(value, fmt)
    if isinstance(value, (list, tuple)):
        return ", ".join(format_value(v, fmt) for v in value) if value else MISSING
    text = str(value)
    return text if text else MISSING


def _number(value: Any) -> float | None:
    """``value`` as a finite float, or ``None``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _filters(summary: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """The summary's filter entries that are mappings, by name."""
    filters = summary.get("filters")
    if not isinstance(filters, Mapping):
        return {}
    return {str(k): v for k, v in filters.items() if isinstance(v, Mapping)}


def _columns(filters: Mapping[str, Mapping[str, Any]]) -> list[Column]:
    """The columns to show: every core column, optional ones only if some filter has them."""
    return [c for c in COLUMNS
            if not c.optional or any(lookup(e, c.key) is not None for e in filters.values())]


#: How a table shows each assumption state of a certified filter (``held``: true, false, None).
ASSUMPTION_STATES = {True: "held", False: "FAILED", None: "not checked"}


def _assumptions(entry: Mapping[str, Any]) -> list[Mapping[str, Any]] | None:
    """The certified filter's checked assumptions (``{name, held, detail, action}``), or None."""
    items = entry.get("assumptions")
    if not isinstance(items, list):
        return None
    return [a for a in items if isinstance(a, Mapping)]


def assumptions_text(entry: Mapping[str, Any]) -> str:
    """A filter's assumptions in a few words: ``"1 FAILED, 3 held, 1 not checked"``."""
    items = _assumptions(entry)
    if not items:
        return MISSING
    counts = {state: sum(1 for a in items if a.get("held") is state)
              for state in ASSUMPTION_STATES}
    return ", ".join(f"{n} {ASSUMPTION_STATES[state]}" for state, n in
                     sorted(counts.items(), key=lambda kv: (kv[0] is not False, kv[0] is None))
                     if n)


def _infeasible_text(entry: Mapping[str, Any]) -> str:
    """Infeasible steps of the reported episode, with the all-episode count when different."""
    text = format_value(entry.get("infeasible_steps"), "d")
    every = _number(entry.get("infeasible_steps_all_episodes"))
    if every is not None and every != _number(entry.get("infeasible_steps")):
        text += f" ({format_value(every, 'd')})"
    return text


def _cell_text(entry: Mapping[str, Any], col: Column) -> str:
    if col.key == "infeasible_steps":
        return _infeasible_text(entry)
    if col.key == "assumptions":
        return assumptions_text(entry)
    return format_value(lookup(entry, col.key), col.fmt)


def _warn(entry: Mapping[str, Any], col: Column) -> bool:
    """Whether the cell is amber: a non-zero count of trouble, or a failed assumption."""
    if col.key == "assumptions":
        return any(a.get("held") is False for a in _assumptions(entry) or [])
    return col.key in _WARN_KEYS and bool(_number(entry.get(col.key))
                                           or _number(entry.get(_WARN_KEYS[col.key])))


def format_table(summary: Mapping[str, Any]) -> str:
    """The summary as aligned plain-text tables, one line per filter under a header.

    The first table is safety and tracking: its first line is the header (``summary.json`` key
    names, shortened), the second a rule, then one line per filter, in the summary's order.
    The ``status`` column is the filter's verdict upper-case (:func:`status_label`: ``SAFE``,
    ``VIOLATED``, ``VIOLATED-IN-LEARNING``, ...); ``*`` marks the least conservative safe filter
    (see :func:`best_filter`), explained by a footnote line that is present only then.
    Infeasible steps over all episodes follow in brackets when they differ from the reported
    episode's. After a blank line a second table has the filter, plant and timing columns.
    Columns are those of the HTML report marked ``in_text``; optional ones (fallback,
    certified, GP, arm) only when some filter has them.

    Args:
        summary: the ``summary.json`` dict (missing keys and ``None`` are shown as "—").

    Returns:
        The tables, without a trailing newline.
    """
    filters = _filters(summary)
    cols = [c for c in _columns(filters) if c.in_text]
    safety = [c for c in cols if c.table == "safety"]
    rest = [c for c in cols if c.table != "safety"]
    best = best_filter(filters)
    rows = []
    for name, entry in filters.items():
        status = status_label(safety_status(entry))
        if name == best:
            status += " *"
        rows.append([name, status, *(_cell_text(entry, c) for c in safety)])
    lines = _text_table(["filter", "status", *(c.text for c in safety)], rows, left=2)
    if best is not None:
        lines.append("* least conservative safe filter: smallest constr_margin_N with viol 0 over "
                     "the full horizon")
    if rest and filters:
        lines.append("")
        lines += _text_table(["filter", *(c.text for c in rest)],
                             [[name, *(_cell_text(e, c) for c in rest)]
                              for name, e in filters.items()], left=1)
    return "\n".join(lines)


def _text_table(header: list[str], rows: list[list[str]], left: int) -> list[str]:
    """Aligned lines: the header, a rule, the rows; the first ``left`` columns left-aligned."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        parts = [c.ljust(w) for c, w in zip(cells[:left], widths[:left], strict=True)]
        parts += [c.rjust(w) for c, w in zip(cells[left:], widths[left:], strict=True)]
        return "  ".join(parts).rstrip()

    return [line(header), "  ".join("-" * w for w in widths), *(line(r) for r in rows)]


def _href(*parts: str) -> str:
    """A relative link to ``parts`` joined by "/", URL-quoted (the template escapes it)."""
    return "/".join(quote(p) for p in parts)


def _meta(summary: Mapping[str, Any], filters: Mapping[str, Mapping[str, Any]],
          ) -> list[tuple[str, str]]:
    f_limit = _number(summary.get("f_limit_N"))
    meta = [
        ("scenario", format_value(summary.get("scenario"))),
        ("plant", format_value(summary.get("plant"))),
    ]
    if summary.get("robot"):
        meta.append(("robot", format_value(summary.get("robot"))))
    meta += [
        ("f_limit", MISSING if f_limit is None else f"{f_limit:g} N"),
        ("seed", format_value(summary.get("seed"), "d")),
        ("barrier", format_value(summary.get("barrier"))),
        ("GP data", format_value(summary.get("gp_data"))),
        ("steps", format_value(_common(filters, "steps"), "d")),
        ("version", format_value(summary.get("version"))),
    ]
    record = summary.get("record") or {}
    if isinstance(record, Mapping):
        overrides = record.get("overrides") or []
        meta += [("overrides", " ".join(map(str, overrides)) if overrides else "none"),
                 ("started", format_value(record.get("started"))),
                 ("duration", format_value(record.get("duration_s"), ".1f") + " s"),
                 ("git", format_value(record.get("git_commit")))]
    return meta


def _common(filters: Mapping[str, Mapping[str, Any]], key: str) -> Any:
    """The value of ``key`` if every filter has the same one, else ``None``."""
    values = {repr(e.get(key)) for e in filters.values()}
    if len(values) != 1:
        return None
    return next(iter(filters.values())).get(key)


def _part(lead: str = "", strong: str = "", text: str = "",
          items: list[tuple[str, str]] | None = None) -> dict[str, Any]:
    """One clause of the verdict: lead text, a bold phrase, text, then bold names (details)."""
    return {"lead": lead, "strong": strong, "text": text,
            "names": [{"name": n, "detail": d} for n, d in items or []]}


def _verdict(summary: Mapping[str, Any], filters: Mapping[str, Mapping[str, Any]],
             ) -> list[dict[str, Any]]:
    by_status: dict[str, list[str]] = {}
    for n, e in filters.items():
        by_status.setdefault(safety_status(e), []).append(n)
    bad, unknown, short, learned, broken, idle = (
        by_status.get(k, []) for k in ("violated", "unknown", "incomplete",
                                       "violated-in-learning", "diverged", "no-contact"))
    safe = len(by_status.get("safe", []))
    parts = [_part(strong=f"{safe} of {len(filters)}",
                   text=" filters kept f_c ≥ f_limit at every step")]
    if bad:
        parts.append(_part("violated: ", items=[
            (n, f"{format_value(filters[n].get('violations'), 'd')} steps, up to "
                f"{format_value(filters[n].get('max_violation_N'), '.3f')} N") for n in bad]))
    if broken:
        parts.append(_part("the simulation DIVERGED (nothing can be said about safety): ",
                           items=[(n, str(filters[n].get("diverged_reason", "")))
                                  for n in broken]))
    if idle:
        parts.append(_part("the tool never touched the surface (the run tested nothing): ",
                           items=[(n, "") for n in idle]))
    if learned:
        parts.append(_part("violated in a learning episode (not in the reported one): ", items=[
            (n, f"up to {format_value(filters[n].get('max_violation_all_episodes_N'), '.3f')} N")
            for n in learned]))
    if short:
        parts.append(_part("no violation but the reported episode stopped before the horizon "
                           "(learning did not finish): ", items=[(n, "") for n in short]))
    if unknown:
        parts.append(_part("no violation count: " + ", ".join(unknown)))
    fell_back = [n for n, e in filters.items() if (_number(e.get("fallback_events")) or 0) > 0]
    if fell_back:
        parts.append(_part("the fallback acted: ", items=[
            (n, f"{format_value(filters[n].get('fallback_events'), 'd')} events, "
                f"{format_value(filters[n].get('fallback_steps'), 'd')} steps, largest "
                f"violation meanwhile "
                f"{format_value(filters[n].get('max_violation_in_fallback_N'), '.3f')} N")
            for n in fell_back]))
    failed = [(n, [str(a.get("name")) for a in _assumptions(e) or [] if a.get("held") is False])
              for n, e in filters.items()]
    failed = [(n, names) for n, names in failed if names]
    if failed:
        parts.append(_part("an assumption of the certificate FAILED: ", items=[
            (n, ", ".join(names)) for n, names in failed]))
    if summary.get("interrupted"):
        parts.insert(0, _part(strong="INTERRUPTED", text=": the run was stopped before it "
                              "finished; only the filters below ran to the end"))
    best = best_filter(filters)
    if best is not None:
        margin = format_value(filters[best].get("constrained_mean_margin_N"), ".3f")
        parts.append(_part("least conservative safe filter: ", items=[
            (best, f"constrained mean margin {margin} N")]))
    return parts


def _head(cols: list[Column]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Two heading rows: grouped columns share a spanning heading over their own labels."""
    top: list[dict[str, Any]] = []
    sub: list[dict[str, Any]] = []
    i = 0
    while i < len(cols):
        c = cols[i]
        if not c.group:
            top.append({"label": c.label, "unit": c.unit, "css": "text" if c.fmt == "s" else "",
                        "rowspan": 2, "colspan": 0})
            i += 1
            continue
        n = 1
        while i + n < len(cols) and cols[i + n].group == c.group:
            n += 1
        top.append({"label": c.group, "unit": None, "css": "group", "rowspan": 0,
                    "colspan": n})
        sub += [{"label": g.label, "unit": g.unit} for g in cols[i:i + n]]
        i += n
    return top, sub


#: Badge style of each verdict (the badge's text is the verdict, :func:`status_label`).
_BADGES = {"violated": "bad", "violated-in-learning": "bad", "diverged": "bad",
           "no-contact": "inc", "safe": "ok", "incomplete": "inc"}


def _rows(filters: Mapping[str, Mapping[str, Any]], cols: list[Column], *,
          badges: bool) -> list[dict[str, Any]]:
    """One table's rows: per filter its classes (verdict, best), badges and cells."""
    best = best_filter(filters)
    styles = filter_styles(list(filters))
    rows = []
    for name, entry in filters.items():
        status = safety_status(entry)
        style = styles[name]
        marks: list[tuple[str, str]] = []
        if badges and status in _BADGES:
            marks.append((_BADGES[status], status_label(status)))
        if badges and name == best:
            marks.append(("best", "least conservative"))
        cells = []
        for c in cols:
            css = {"violations": "viol", "constrained_mean_margin_N": "constrained",
                   "barrier": "text", "learning_status": "text",
                   "assumptions": "text"}.get(c.key, "")
            if _warn(entry, c):
                css = "warn"
            cells.append((css, _cell_text(entry, c)))
        classes = [status] + (["best"] if name == best else []) if badges else ["plain"]
        rows.append({"name": name, "classes": " ".join(classes), "badges": marks,
                     "cells": cells, "swatch": {"color": style.color, "width": style.width,
                                                "dashes": style.svg_dasharray()}})
    return rows


def _tables(filters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The report's tables (:data:`TABLES`) that have a column to show."""
    cols = _columns(filters)
    out = []
    for key, heading, note in TABLES:
        mine = [c for c in cols if c.table == key]
        if not mine or not filters:
            continue
        top, sub = _head(mine)
        out.append({"key": key, "heading": heading, "note": note, "head_top": top,
                    "head_sub": sub, "rows": _rows(filters, mine, badges=key == "safety")})
    return out


def _assumption_blocks(filters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per certified filter, its assumptions: state (held, FAILED, not checked) and details."""
    css = {True: "ok", False: "bad", None: "inc"}
    blocks = []
    for name, entry in filters.items():
        items = _assumptions(entry)
        if not items:
            continue
        held = [a.get("held") if a.get("held") in (True, False) else None for a in items]
        blocks.append({"name": name, "summary": assumptions_text(entry), "rows": [
            {"css": css[h], "state": ASSUMPTION_STATES[h], "name": format_value(a.get("name")),
             "detail": format_value(a.get("detail")), "action": format_value(a.get("action"))}
            for a, h in zip(items, held, strict=True)]})
    return blocks


def _is_learning(entry: Mapping[str, Any]) -> bool:
    """Whether a filter learned across episodes (GP data, or more than one episode)."""
    log_ = entry.get("episode_log")
    n_episodes = _number(entry.get("episodes")) or (len(log_) if isinstance(log_, list) else 0)
    return "gp_points" in entry or n_episodes > 1


def _logs(filters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    logs = []
    for name, entry in filters.items():
        if not _is_learning(entry):
            continue
        log_ = entry.get("episode_log")
        records = [r for r in log_ if isinstance(r, Mapping)] if isinstance(log_, list) else []
        keys: list[str] = []
        for r in records:
            keys += [str(k) for k in r if str(k) not in keys]
        head = [("name" if k == "stop_reason" else "", _LOG_LABELS.get(k, k)) for k in keys]
        rows = []
        for r in records:
            cells = []
            for k in keys:
                value = r.get(k)
                fmt = ("d" if k in ("episode", "steps", "violations", "infeasible_steps",
                                    "gp_points_added") or k.endswith("_steps") else ".4g")
                css = "text" if isinstance(value, str) else ""
                if (k == "violations" or k in _WARN_KEYS) and (_number(value) or 0) > 0:
                    css = "warn"
                cells.append((css, format_value(value, fmt)))
            rows.append(cells)
        logs.append({"name": name, "head": head, "rows": rows})
    return logs


#: The plots of a single-filter run, in ``<filter>/``, with their captions.
SINGLE_PLOTS = (
    ("force.png", "True contact force with the desired force and the limit."),
    ("margin.png", "True safety margin f_c − f_limit and the barrier value h the filter saw."),
    ("gp_posterior.png", "GP residual posterior: mean ± β·σ over time, and over penetration."),
)


def _figures(out_dir: Path, filters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, str]]:
    plots = list(COMPARE_PLOTS)
    if len(filters) == 1:  # a single run: its own plots
        name = next(iter(filters))
        plots = [(f"{name}/{f}", c) for f, c in SINGLE_PLOTS]
    return [{"file": file, "caption": caption,
             "data": base64.b64encode((out_dir / file).read_bytes()).decode("ascii")}
            for file, caption in plots if (out_dir / file).is_file()]


def _files(out_dir: Path, filters: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [{"name": name, "links": [(_href(name, file), text) for file, text in FILTER_FILES
                                     if (out_dir / name / file).is_file()]}
            for name in filters]


def render_report(summary: Mapping[str, Any], out_dir: Path) -> str:
    """The report page's HTML for ``summary``, with plots and links from ``out_dir``.

    The page is ``web/report.html.j2`` (jinja2, autoescaped) with ``web/report.css`` inlined.

    Args:
        summary: the ``summary.json`` dict of a run or compare.
        out_dir: the run's output folder (where the plots and per-filter folders are).

    Returns:
        The complete HTML document.
    """
    out_dir = Path(out_dir)
    filters = _filters(summary)
    return assets.template("report.html.j2").render(
        title=f"robot_safety report: {format_value(summary.get('scenario'))}",
        css=assets.asset("report.css"),
        kind="comparison" if len(filters) > 1 else "run",
        scenario=format_value(summary.get("scenario")), n_filters=len(filters),
        meta=_meta(summary, filters), verdict=_verdict(summary, filters) if filters else [],
        tables=_tables(filters), assumptions=_assumption_blocks(filters), legend=LEGEND,
        figures=_figures(out_dir, filters),
        plots_heading="Compare plots" if len(filters) > 1 else "Plots",
        logs=_logs(filters), files=_files(out_dir, filters) if filters else [],
        compare_replay=_href("replay.html") if (out_dir / "replay.html").is_file() else "",
        missing=MISSING, version=format_value(summary.get("version")))


def write_report(summary: Mapping[str, Any], out_dir: Path) -> Path:
    """Write ``out_dir/report.html``, the self-contained report of a run or compare.

    Args:
        summary: the ``summary.json`` dict (as returned by
            :func:`robot_safety.runner.run_scenario` or read back from the file).
        out_dir: the run's output folder; created if missing.

    Returns:
        The path of the written ``report.html``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "report.html"
    write_text_atomic(path, render_report(summary, out_dir))
    log.info("wrote %s", path)
    return path

