"""Plots of a run: force vs limit, barrier margin and the GP posterior (the paper's Figs. 2 and 3).

Every filter has one colour and one line style (:func:`filter_style`), the same in every plot
of a compare, of a sweep and in the report's tables; red is kept for the limit and the
violations. Legends sit outside the axes, so they never cover data. Uses matplotlib's Agg
backend (files only, no window), imported with the first plot: the styles alone need none.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The limit and the violations (nothing else is drawn in it).
LIMIT_COLOR = "#d62728"


@dataclass(frozen=True)
class LineStyle:
    """How one filter is drawn.

    Attributes:
        color: hex colour (matplotlib's tab10 without its red).
        dashes: on/off lengths in line widths (empty: solid), as matplotlib's ``(0, dashes)``.
        width: line width [pt].
        marker: matplotlib marker of its points (scatter plots).
    """

    color: str
    dashes: tuple[float, ...]
    width: float = 1.5
    marker: str = "o"

    @property
    def linestyle(self) -> Any:
        """The ``linestyle`` argument of matplotlib for it."""
        return "-" if not self.dashes else (0, self.dashes)

    def kwargs(self) -> dict[str, Any]:
        """``color``, ``linestyle``, ``linewidth`` and ``zorder`` for ``ax.plot``.

        Dashed lines are drawn over solid ones: where two filters' lines coincide, the
        dashes show the one below through their gaps.
        """
        return {"color": self.color, "linestyle": self.linestyle, "linewidth": self.width,
                "zorder": 2.5 if self.dashes else 2.0}

    def svg_dasharray(self) -> str:
        """The dashes as an SVG ``stroke-dasharray`` [px] ("" for solid)."""
        return " ".join(f"{d * self.width:g}" for d in self.dashes)


#: matplotlib's tab10 without its red, in the order unknown filters take them.
PALETTE: tuple[str, ...] = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#17becf", "#8c564b",
                            "#e377c2", "#bcbd22", "#7f7f7f")
#: Dash patterns (in line widths) unknown filters take in turn, solid first.
DASHES: tuple[tuple[float, ...], ...] = ((), (5.0, 2.0), (1.2, 1.6), (6.0, 2.0, 1.2, 2.0),
                                         (3.0, 1.5), (8.0, 2.0, 1.2, 2.0, 1.2, 2.0),
                                         (1.2, 3.0), (10.0, 3.0))

#: The bundled filters' styles: no two share a colour, and the filters that ride the limit
#: together (the GP pair, the adaptive pair) differ in dashes too, so one never hides the other.
STYLES: dict[str, LineStyle] = {
    "none": LineStyle("#7f7f7f", (), 1.6, "o"),
    "cbf": LineStyle("#1f77b4", (5.0, 2.0), 1.5, "s"),
    "acbf": LineStyle("#ff7f0e", (1.2, 1.6), 1.8, "^"),
    "racbf": LineStyle("#2ca02c", (6.0, 2.0, 1.2, 2.0), 1.5, "v"),
    "gpcbf": LineStyle("#9467bd", (3.0, 1.5), 1.8, "D"),
    "gpracbf": LineStyle("#17becf", (), 2.2, "o"),
    "clip": LineStyle("#8c564b", (8.0, 2.0, 1.2, 2.0, 1.2, 2.0), 1.5, "P"),
    "saturate": LineStyle("#bcbd22", (1.2, 3.0), 2.0, "X"),
    "energy_tank": LineStyle("#e377c2", (10.0, 3.0), 1.5, "h"),
}
#: Markers unknown filters take in turn.
MARKERS: tuple[str, ...] = ("o", "s", "^", "v", "D", "P", "X", "h", "<", ">")

#: Kept for readers of earlier versions: each bundled filter's colour.
COLORS: dict[str, str] = {name: style.color for name, style in STYLES.items()}


def filter_styles(names: Sequence[str]) -> dict[str, LineStyle]:
    """The style of each of ``names``: a bundled filter's own, others the first unused pair.

    Two names never share a (colour, dashes) pair; a bundled filter keeps its style whatever
    else is drawn, so a filter looks the same in every plot.
    """
    out: dict[str, LineStyle] = {}
    used = {(STYLES[n].color, STYLES[n].dashes) for n in names if n in STYLES}
    spare = ((c, d) for d in DASHES for c in PALETTE)
    for i, name in enumerate(names):
        if name in STYLES:
            out[name] = STYLES[name]
            continue
        color, dashes = next(pair for pair in spare if pair not in used)
        used.add((color, dashes))
        out[name] = LineStyle(color, dashes, marker=MARKERS[i % len(MARKERS)])
    return out


def filter_style(name: str) -> LineStyle:
    """One filter's style (:func:`filter_styles` of that name alone)."""
    return filter_styles([name])[name]


def legend_outside(ax: Any, **kwargs: Any) -> Any:
    """The axes' legend, right of the axes (it never covers their data)."""
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     fontsize=8, **kwargs)


def _plt() -> Any:
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")  # the outside legends included
    _plt().close(fig)
    return path


def force_figure(trajs: dict[str, dict[str, np.ndarray]], f_limit: float,
                 title: str = "") -> Any:
    """The figure of :func:`plot_force`."""
    styles = filter_styles(list(trajs))
    fig, ax = _plt().subplots(figsize=(9, 4), layout="constrained")
    first = next(iter(trajs.values()))
    ax.plot(first["t"], first["f_des"], color="k", ls=":", lw=1.2, label="desired $f_d$")
    ax.axhline(f_limit, color=LIMIT_COLOR, ls="--", lw=1.2, label="limit")
    for name, tr in trajs.items():
        ax.plot(tr["t"], tr["f_true"], label=name, **styles[name].kwargs())
    ax.set_xlabel("t [s]")
    ax.set_ylabel("true contact force $f_c$ [N]")
    ax.set_title(title or "contact force (negative = pressing)")
    legend_outside(ax)
    ax.grid(alpha=0.3)
    return fig


def plot_force(trajs: dict[str, dict[str, np.ndarray]], f_limit: float, path: Path,
               title: str = "") -> Path:
    """TRUE contact force of each filter with the desired force and the limit."""
    return _save(force_figure(trajs, f_limit, title), path)


def margin_figure(trajs: dict[str, dict[str, np.ndarray]], title: str = "") -> Any:
    """The figure of :func:`plot_margin`."""
    styles = filter_styles(list(trajs))
    fig, axes = _plt().subplots(2, 1, figsize=(9, 5.5), sharex=True, layout="constrained")
    for name, tr in trajs.items():
        axes[0].plot(tr["t"], tr["margin"], label=name, **styles[name].kwargs())
        axes[1].plot(tr["t"], tr["h"], label=name, **styles[name].kwargs())
    for ax in axes:
        ax.axhline(0.0, color=LIMIT_COLOR, ls="--", lw=1.0)
        ax.grid(alpha=0.3)
    lo = min((float(np.nanmin(tr["margin"])) for tr in trajs.values() if len(tr["margin"])),
             default=0.0)
    if lo < 0.0:  # where the true force violated: shaded in the limit's red
        axes[0].axhspan(lo * 1.05, 0.0, color=LIMIT_COLOR, alpha=0.07, lw=0, zorder=0)
    axes[0].set_ylabel("true margin $f_c - f_{limit}$ [N]")
    axes[1].set_ylabel("barrier $h$ seen by filter [N]")
    axes[1].set_xlabel("t [s]")
    legend_outside(axes[0])
    axes[0].set_title(title or "safety margin (positive = safe)")
    return fig


def plot_margin(trajs: dict[str, dict[str, np.ndarray]], path: Path, title: str = "") -> Path:
    """TRUE margin ``f_c - f_limit`` and the barrier value ``h`` each filter saw."""
    return _save(margin_figure(trajs, title), path)


def gp_figure(trajs: dict[str, dict[str, np.ndarray]], betas: dict[str, float],
              title: str = "") -> Any | None:
    """The figure of :func:`plot_gp` (``None`` without a GP filter)."""
    gp = {k: v for k, v in trajs.items() if "gp_mu" in v}
    if not gp:
        return None
    styles = filter_styles(list(trajs))
    slices = any("gp_slice_x" in v for v in gp.values())
    fig, axes = _plt().subplots(len(gp), 2 if slices else 1, figsize=(12 if slices else 9,
                             2.8 * len(gp)), squeeze=False, layout="constrained")
    for row, (name, tr) in enumerate(gp.items()):
        beta = betas.get(name, 1.0)
        style = styles[name]
        ax = axes[row, 0]
        mu, sd = tr["gp_mu"], tr["gp_sigma"]
        ax.fill_between(tr["t"], mu - beta * sd, mu + beta * sd, color=style.color,
                        alpha=0.25, label=rf"$\mu \pm \beta\sigma$ ($\beta$={beta:.3g})")
        ax.plot(tr["t"], mu, label=rf"{name} $\mu$", **style.kwargs())
        # the certified barrier's GP models the force residual [N]; the paper's the rate [N/s]
        ax.set_ylabel("force residual [N]" if "f_bound" in tr else r"$\hat\Delta$ [N/s]")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        last = ax
        if slices and "gp_slice_x" in tr:
            last = ax2 = axes[row, 1]
            x_mm = 1e3 * tr["gp_slice_x"]
            m2, s2 = tr["gp_slice_mu"], tr["gp_slice_sigma"]
            ax2.fill_between(x_mm, m2 - beta * s2, m2 + beta * s2, color=style.color,
                             alpha=0.25)
            ax2.plot(x_mm, m2, **style.kwargs())
            ax2.set_xlabel("penetration x [mm]")
            ax2.set_ylabel(ax.get_ylabel())
            ax2.grid(alpha=0.3)
        elif slices:
            last = axes[row, 1]
            last.set_axis_off()
        # one legend per row, right of the row's last axes (both axes draw the same style)
        handles, labels = ax.get_legend_handles_labels()
        last.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                    borderaxespad=0.0, fontsize=8)
    axes[0, 0].set_title(title or "GP posterior of the barrier residual along the run")
    if slices:
        axes[0, 1].set_title(r"posterior over penetration ($\dot x = 0$, static input)")
    return fig


def plot_gp(trajs: dict[str, dict[str, np.ndarray]], betas: dict[str, float], path: Path,
            title: str = "") -> Path | None:
    """GP posterior of the residual (the paper's Fig. 3).

    Left: mean and ``beta sigma`` band along the run. Right (when the trajectory holds it): the
    posterior over penetration at rest, ``Delta_hat(x, 0, u_static)``, whose slope shows how
    much of the model error the GP has to carry.
    """
    fig = gp_figure(trajs, betas, title)
    return None if fig is None else _save(fig, path)
