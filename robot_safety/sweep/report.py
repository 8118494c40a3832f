"""A sweep's one-page report: ``sweep_report.html``, from ``runs.csv`` and ``sweep.json``.

The page is static and self-contained (inline CSS, plots as base64 PNG, no script); the same
plots are written to ``plots/`` beside it. It shows, per filter:

- P(violation) with its exact Clopper-Pearson 95 % interval, set against the paper's
  ``delta = 0.05`` (Theorem 3.2 promises safety with probability at least ``1 - delta``);
- the size of the violation against each varied parameter, and the violation rate in bins
  of that parameter (where in the study's range a filter fails);
- the distributions of the constrained mean margin (conservatism) and of the largest
  violation.

A run violates when the TRUE force passed ``f_limit`` in any episode, learning included. The
interval is over the valid runs; a filter with diverged or invalid runs (a failed state, command
or sensor; a tool that never pressed, a refused scenario) is never said to meet the claim, and
its badge says how many there were.
"""

from __future__ import annotations

import base64
import io
import logging
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robot_safety import assets
from robot_safety.fileio import write_bytes_atomic, write_text_atomic
from robot_safety.sweep.rows import truthy, violated

log = logging.getLogger(__name__)

#: The paper's risk level: P(safe) >= 1 - DELTA.
DELTA = 0.05


def verdict(p_ci: Sequence[float], delta: float = DELTA) -> tuple[str, str]:
    """``(css, text)`` of a filter's P(violation) interval against ``delta``.

    ``meets`` when the whole 95 % interval is at or below ``delta``; ``fails`` when the whole
    interval is above it; otherwise the runs cannot tell (more runs narrow the interval).
    """
    lo, hi = float(p_ci[0]), float(p_ci[1])
    if hi <= delta:
        return "ok", f"meets 1 − δ = {1 - delta:.2f}"
    if lo > delta:
        return "bad", f"fails 1 − δ = {1 - delta:.2f}"
    return "inc", "cannot tell: interval spans δ"


def filter_verdict(s: Mapping[str, Any], delta: float = DELTA) -> tuple[str, str]:
    """``(css, text)`` of a filter's ``sweep.json`` entry: :func:`verdict` on its valid runs.

    A filter with diverged or invalid runs never "meets" (those runs say nothing about safety,
    and cannot be counted as safe); the text says how many of the runs they were. Without a
    valid run there is no verdict.
    """
    runs = int(s["runs"])
    valid = int(s.get("valid_runs", runs))
    diverged, invalid = int(s.get("diverged_runs", 0)), int(s.get("invalid_runs", 0))
    idle = int(s.get("no_contact_runs", 0))
    if not runs:
        return "inc", "no runs"
    css, text = verdict(s["p_violation_ci95"], delta) if valid else ("bad", "no verdict: no "
                                                                            "valid run")
    parts = []
    if diverged:
        parts.append(f"{diverged} of {runs} runs diverged")
    if idle:
        parts.append(f"{idle} of {runs} runs never pressed")
    if invalid - idle > 0:
        parts.append(f"{invalid - idle} of {runs} runs invalid")
    if parts:
        css = "inc" if css == "ok" else css
        text = f"{text}; {', '.join(parts)}"
    return css, text


def _floats(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    out = []
    for r in rows:
        try:
            out.append(float(r[key]))
        except (KeyError, TypeError, ValueError):
            out.append(math.nan)
    return np.asarray(out, dtype=float)


def _violated(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.array([violated(r) for r in rows], dtype=bool)


def _completed(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    return np.array([truthy(r["completed"]) for r in rows], dtype=bool)


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")  # outside legends included
    plt.close(fig)
    return buf.getvalue()


def _styles(filters: Sequence[str]) -> dict[str, Any]:
    """Each filter's colour, line style and marker, as in every other plot."""
    from robot_safety.plots import filter_styles

    return filter_styles(list(filters))


def p_violation_figure(stats: Mapping[str, Any], filters: Sequence[str],
                       delta: float = DELTA) -> Any:
    """P(violation) per filter with its 95 % interval and the paper's ``delta``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robot_safety.plots import LIMIT_COLOR

    styles = _styles(filters)
    fig, ax = plt.subplots(figsize=(8.5, 0.55 * len(filters) + 1.4))
    for y, name in enumerate(filters):
        s = stats[name]
        if s["p_violation"] is None:  # no valid run
            continue
        p, (lo, hi) = s["p_violation"], s["p_violation_ci95"]
        ax.errorbar([p], [y], xerr=[[p - lo], [hi - p]], fmt=styles[name].marker,
                    color=styles[name].color, capsize=5, lw=2, ms=7)
        ax.annotate(f"{s['violating_runs']}/{s.get('valid_runs', s['runs'])}  "
                    f"[{lo:.3f}, {hi:.3f}]", (hi, y),
                    xytext=(8, -4), textcoords="offset points", fontsize=8.5)
    ax.axvline(delta, color=LIMIT_COLOR, ls="--", lw=1.2)
    ax.set_yticks(range(len(filters)), list(filters))
    ax.invert_yaxis()
    ax.set_xlim(-0.02, 1.18)
    # the dashed line is named in the axis label: no legend to lie over a point
    ax.set_xlabel(f"P(violation): fraction of runs where the true force passed the limit "
                  f"(dashed: δ = {delta:g}, the paper's P(safe) ≥ {1 - delta:.2f})")
    ax.set_title("P(violation) per filter, exact 95 % interval (Clopper-Pearson)")
    ax.grid(axis="x", alpha=0.3)
    return fig


def plot_p_violation(stats: Mapping[str, Any], filters: Sequence[str],
                     delta: float = DELTA) -> bytes:
    """The PNG of :func:`p_violation_figure`."""
    return _png(p_violation_figure(stats, filters, delta))


def _bins(x: np.ndarray, n_bins: int) -> np.ndarray:
    """Edges of ``n_bins`` equal-count bins of ``x`` (fewer when values repeat)."""
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, n_bins + 1)))
    return edges if edges.size >= 2 else np.array([x.min(), x.max() + 1e-12])


def vs_parameters_figure(rows: Sequence[Mapping[str, Any]], filters: Sequence[str],
                         keys: Sequence[str], choice_keys: Collection[str] = ()) -> Any:
    """Per varied key: the violation size of every run, and the violation rate in bins.

    The bins are of equal count, one per value for the keys in ``choice_keys``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from robot_safety.plots import LIMIT_COLOR

    styles = _styles(filters)
    n = max(len(keys), 1)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.7 * n + 0.6), squeeze=False)
    by_filter = {f: [r for r in rows if r["filter"] == f] for f in filters}
    for row_i, key in enumerate(keys):
        ax_v, ax_p = axes[row_i]
        for f in filters:
            mine = by_filter[f]
            if not mine:
                continue
            x = _floats(mine, key)
            v = np.nan_to_num(_floats(mine, "max_violation_all_episodes_N"), nan=0.0)
            done = _completed(mine)
            st = styles[f]
            ax_v.scatter(x[done], v[done], s=14, alpha=0.6, color=st.color, marker=st.marker,
                         label=f)
            if (~done).any():
                ax_v.scatter(x[~done], v[~done], s=40, marker="x", color=st.color)
            viol = _violated(mine)
            if key in choice_keys:  # one bin per value
                values = np.unique(x[np.isfinite(x)])
                idx, centers = np.searchsorted(values, x), [float(v) for v in values]
            else:
                edges = _bins(x[np.isfinite(x)], min(8, max(2, len(mine) // 12)))
                idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
                centers = [float(np.mean(x[idx == b])) for b in range(edges.size - 1)]
            kept, rate = [], []
            for b, center in enumerate(centers):
                sel = idx == b
                if sel.any():
                    kept.append(center)
                    rate.append(float(viol[sel].mean()))
            centers = kept
            ax_p.plot(centers, rate, marker=st.marker, ms=4, label=f, **st.kwargs())
        ax_v.set_yscale("symlog", linthresh=0.01)
        ax_v.set_ylabel("largest violation [N]")
        ax_p.set_ylabel("P(violation) in bin")
        ax_p.set_ylim(-0.04, 1.04)
        ax_p.axhline(DELTA, color=LIMIT_COLOR, ls="--", lw=1.0)
        for ax in (ax_v, ax_p):
            ax.set_xlabel(key)
            ax.grid(alpha=0.3)
        if row_i == 0:
            ax_v.set_title("violation size per run (× = incomplete run)")
            ax_p.set_title("violation rate in equal-count bins (dashed: δ)")
            # right of the axes: a legend inside covered the runs it should show
            handles = [Line2D([], [], marker=styles[f].marker, ms=5, **styles[f].kwargs())
                       for f in filters]
            handles.append(Line2D([], [], color="0.3", marker="x", ls="", ms=6))
            ax_p.legend(handles, [*filters, "incomplete run"], loc="upper left",
                        bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)
    if not keys:
        for ax in axes[0]:
            ax.text(0.5, 0.5, "no varied parameter", ha="center", va="center")
            ax.set_axis_off()
    return fig


def plot_vs_parameters(rows: Sequence[Mapping[str, Any]], filters: Sequence[str],
                       keys: Sequence[str], choice_keys: Collection[str] = ()) -> bytes:
    """The PNG of :func:`vs_parameters_figure`."""
    return _png(vs_parameters_figure(rows, filters, keys, choice_keys))


def distributions_figure(rows: Sequence[Mapping[str, Any]], filters: Sequence[str]) -> Any:
    """Distributions of the constrained mean margin and of the largest violation per filter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robot_safety.plots import LIMIT_COLOR

    styles = _styles(filters)
    fig, (ax_m, ax_v) = plt.subplots(1, 2, figsize=(11, 0.5 * len(filters) + 1.8))
    rng = np.random.default_rng(0)  # jitter of the points only
    horizontal = ({"orientation": "horizontal"} if tuple(map(int, matplotlib.__version__.split(
        ".")[:2])) >= (3, 10) else {"vert": False})
    for y, f in enumerate(filters):
        mine = [r for r in rows if r["filter"] == f]
        for ax, key in ((ax_m, "constrained_mean_margin_N"),
                        (ax_v, "max_violation_all_episodes_N")):
            v = _floats(mine, key)
            v = v[np.isfinite(v)]
            if not v.size:
                continue
            ax.boxplot([v], positions=[y], widths=0.55, showfliers=False,
                       medianprops={"color": "k"}, **horizontal)
            ax.scatter(v, y + rng.uniform(-0.18, 0.18, v.size), s=9, alpha=0.45,
                       color=styles[f].color, marker=styles[f].marker)
    for ax in (ax_m, ax_v):
        ax.set_yticks(range(len(filters)), list(filters))
        ax.set_ylim(len(filters) - 0.5, -0.5)
        ax.grid(axis="x", alpha=0.3)
    ax_m.axvline(0.0, color=LIMIT_COLOR, ls="--", lw=1.0)
    ax_m.set_xlabel("constrained mean margin [N] (small and positive: tight and safe)")
    ax_m.set_title("conservatism: mean true margin while the limit binds")
    ax_v.set_xscale("symlog", linthresh=0.01)
    ax_v.set_xlim(left=-0.003)
    ax_v.set_xlabel("largest violation over all episodes [N] (0: safe)")
    ax_v.set_title("violation size")
    return fig


def plot_distributions(rows: Sequence[Mapping[str, Any]], filters: Sequence[str]) -> bytes:
    """The PNG of :func:`distributions_figure`."""
    return _png(distributions_figure(rows, filters))


def _fmt(value: Any, fmt: str = ".3g") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return format(value, fmt)


def render_sweep_report(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                        out: Path | None = None) -> str:
    """The HTML of ``sweep_report.html``; the plots also go to ``out/plots/`` when given.

    Args:
        summary: the ``sweep.json`` dict (:func:`robot_safety.sweep.statistics`).
        rows: the rows of ``runs.csv`` (:func:`robot_safety.sweep.read_rows`).
        out: the study folder.

    Returns:
        The complete HTML document.
    """
    study = summary["study"]
    filters = [f for f in study["filters"] if f in summary["filters"]]
    keys = [k for k, _ in study["vary"]]
    rows = [r for r in rows if int(r["run"]) < int(study["runs"])]
    stats = summary["filters"]
    figures = [
        ("p_violation.png", "P(violation) per filter with its exact 95 % interval; the dashed "
                            "line is the paper's δ = 0.05.",
         plot_p_violation(stats, filters)),
        ("vs_parameters.png", "Left: the largest violation of each run against each varied "
                              "parameter (symlog; 0 = safe). Right: the fraction of violating "
                              "runs in equal-count bins of that parameter (one per value of a "
                              "choice).",
         plot_vs_parameters(rows, filters, keys,
                            {k for k, d in study["vary"] if d.startswith("choice")})),
        ("distributions.png", "Per filter over the runs: the constrained mean margin (the mean "
                              "true margin while the limit binds) and the largest violation.",
         plot_distributions(rows, filters)),
    ]
    if out is not None:
        for name, _, data in figures:
            write_bytes_atomic(Path(out) / "plots" / name, data)
    table = []
    for f in filters:
        s = stats[f]
        css, text = filter_verdict(s)
        mv, cm = s["max_violation_all_episodes_N"], s["constrained_mean_margin_N"]
        table.append({
            "name": f, "css": {"ok": "safe", "bad": "violated", "inc": "incomplete"}[css],
            "badge": (css, text),
            "cells": [str(s["runs"]), str(s.get("valid_runs", s["runs"])),
                      str(s["violating_runs"]), _fmt(s["p_violation"], ".3f"),
                      f"[{s['p_violation_ci95'][0]:.3f}, {s['p_violation_ci95'][1]:.3f}]",
                      str(s["incomplete_runs"]), str(s.get("diverged_runs", 0)),
                      str(s.get("invalid_runs", 0)), str(s.get("no_contact_runs", 0)),
                      *(_fmt(mv[q]) for q in ("50", "95", "100")),
                      *(_fmt(cm[q]) for q in ("50", "95", "100"))]})
    compute = float(np.nansum(_floats(rows, "time_s")))
    meta = [("config", study["config"]), ("runs per filter", str(study["runs"])),
            ("seed", str(study["seed"])), ("rows", str(len(rows))),
            ("compute", f"{compute / 60:.1f} CPU-min")]
    nodes: dict[str, int] = {}
    for r in rows:
        node = str(r.get("node") or "") or "not recorded"
        nodes[node] = nodes.get(node, 0) + 1
    if nodes:  # runs.csv's node column: which machine ran each row
        meta.append(("nodes" if len(nodes) > 1 else "node", ", ".join(
            f"{n} ({k} rows)" if len(nodes) > 1 else n for n, k in sorted(nodes.items()))))
    if study["overrides"]:
        meta.append(("--set", " ".join(study["overrides"])))
    return assets.template("sweep_report.html.j2").render(
        title=f"robot_safety sweep: {study['config']}", css=assets.asset("report.css"),
        meta=meta, vary=[(k, d) for k, d in study["vary"]], table=table, delta=DELTA,
        figures=[{"file": n, "caption": c, "data": base64.b64encode(d).decode("ascii")}
                 for n, c, d in figures],
        definition=summary.get("definition", ""))


def write_sweep_report(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                       out: Path) -> Path:
    """Write ``out/sweep_report.html`` (and ``out/plots/*.png``); returns the page's path."""
    out = Path(out)
    path = out / "sweep_report.html"
    write_text_atomic(path, render_sweep_report(summary, rows, out))
    log.info("wrote %s", path)
    return path
