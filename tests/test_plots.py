"""The plots: one style per filter everywhere, red for the limit only, legends off the data."""

from __future__ import annotations

import colorsys

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.colors import to_rgb  # noqa: E402

from robot_safety.plots import (  # noqa: E402
    LIMIT_COLOR,
    STYLES,
    filter_style,
    filter_styles,
    force_figure,
    gp_figure,
    margin_figure,
)
from robot_safety.sweep.report import (  # noqa: E402
    distributions_figure,
    p_violation_figure,
    vs_parameters_figure,
)

BUNDLED = ["none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf", "clip", "saturate",
           "energy_tank"]


def _is_red(color: str) -> bool:
    h, _, s = colorsys.rgb_to_hls(*to_rgb(color))
    return s > 0.35 and (h < 0.04 or h > 0.96)


def _trajectory(i: int, n: int = 200, gp: bool = False) -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 2.0, n)
    f_des = -10.0 * np.sin(np.pi * t / 2.0)
    f_true = np.maximum(f_des, -8.0 - 0.3 * (i == 0)) + 0.01 * i
    tr = {"t": t, "f_des": f_des, "f_true": f_true, "margin": f_true + 8.0,
          "h": f_true + 8.0 - 0.1 * i}
    if gp:
        tr.update(gp_mu=np.sin(t) + i, gp_sigma=0.1 + 0.0 * t, f_bound=f_true - 0.1,
                  gp_slice_x=np.linspace(0.0, 0.01, 50), gp_slice_mu=np.linspace(0.0, 5.0, 50),
                  gp_slice_sigma=np.full(50, 0.2))
    return tr


def test_every_filter_has_its_own_colour_and_dashes_and_none_is_red():
    """No two filters drawn together share a (colour, dashes) pair, whatever their names;
    red is left to the limit; a bundled filter looks the same in every set."""
    names = [*BUNDLED, *(f"mine_{i}" for i in range(20))]
    styles = filter_styles(names)
    pairs = [(s.color, s.dashes) for s in styles.values()]
    assert len(set(pairs)) == len(names)
    assert all(not _is_red(s.color) for s in styles.values())
    assert _is_red(LIMIT_COLOR)
    # the bundled filters differ in colour, and in dashes where they ride the limit together
    assert len({STYLES[n].color for n in BUNDLED}) == len(BUNDLED)
    for a, b in (("gpcbf", "gpracbf"), ("acbf", "racbf"), ("cbf", "racbf")):
        assert STYLES[a].dashes != STYLES[b].dashes, (a, b)
    for name in BUNDLED:
        assert filter_style(name) == styles[name] == filter_styles([name, "mine_0"])[name]


def _lines_by_label(fig) -> dict[str, tuple]:
    out = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            if not line.get_label().startswith("_"):
                out[line.get_label()] = (matplotlib.colors.to_hex(line.get_color()),
                                         line.get_linestyle(), line.get_dashes()
                                         if hasattr(line, "get_dashes") else None)
    return out


def test_a_filter_looks_the_same_in_the_force_and_margin_plots():
    trajs = {n: _trajectory(i) for i, n in enumerate(["gpcbf", "gpracbf", "cbf", "x"])}
    force = _lines_by_label(force_figure(trajs, -8.0))
    margin = _lines_by_label(margin_figure(trajs))
    for name in trajs:
        assert force[name] == margin[name], name
        assert force[name][0] == filter_styles(list(trajs))[name].color
    # the limit is the only red line
    reds = [label for label, (c, *_) in force.items() if _is_red(c)]
    assert reds == ["limit"]
    matplotlib.pyplot.close("all")


def _overlaps(fig) -> list[str]:
    """Legends (and their entries) that lie over the area of any axes holding data."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [(ax, ax.get_window_extent(renderer)) for ax in fig.axes if ax.axison]
    found = []
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    legends += list(fig.legends)
    assert legends, "no legend drawn"
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax, area in boxes:
            if box.overlaps(area):
                found.append(f"legend {[t.get_text() for t in legend.get_texts()]} over "
                             f"axes '{ax.get_title() or ax.get_ylabel()}'")
    return found


@pytest.mark.parametrize("plot", ["force", "margin", "gp", "gp_one", "force_one",
                                  "vs_parameters"])
def test_legends_never_lie_over_data(plot):
    names = ["none", "cbf", "acbf", "racbf", "gpcbf", "gpracbf"]
    trajs = {n: _trajectory(i, gp=n.startswith("gp")) for i, n in enumerate(names)}
    if plot == "force":
        fig = force_figure(trajs, -8.0)
    elif plot == "force_one":
        fig = force_figure({"gpracbf": trajs["gpracbf"]}, -8.0)
    elif plot == "margin":
        fig = margin_figure(trajs)
    elif plot == "gp":
        fig = gp_figure(trajs, {"gpcbf": 2.0, "gpracbf": 2.0})
    elif plot == "gp_one":
        fig = gp_figure({"gpracbf": trajs["gpracbf"]}, {"gpracbf": 2.0})
    else:
        rng = np.random.default_rng(0)
        rows = [{"run": i, "filter": f, "k": float(rng.uniform(800, 1400)),
                 "max_violation_all_episodes_N": 2.0 if (f == "none" or i == 3) else 0.0,
                 "violations_all_episodes": int(f == "none" or i == 3), "completed": "True"}
                for i in range(40) for f in names]
        fig = vs_parameters_figure(rows, names, ["k"])
    assert _overlaps(fig) == []
    matplotlib.pyplot.close("all")


def test_the_only_violating_run_of_a_sweep_is_not_hidden():
    """The sweep's plots draw no legend inside an axes (one covered the only violating run),
    and P(violation) names its dashed line in the axis label instead."""
    rows = [{"run": i, "filter": f, "k": 800.0 + 10 * i,
             "max_violation_all_episodes_N": 0.05 if (f == "gpracbf" and i == 0) else 0.0,
             "violations_all_episodes": int(f == "gpracbf" and i == 0), "completed": "True",
             "constrained_mean_margin_N": 0.1}
            for i in range(30) for f in ("gpcbf", "gpracbf")]
    fig = vs_parameters_figure(rows, ["gpcbf", "gpracbf"], ["k"])
    assert _overlaps(fig) == []
    stats = {f: {"p_violation": 0.03, "p_violation_ci95": [0.0, 0.17], "violating_runs": 1,
                 "valid_runs": 30, "runs": 30} for f in ("gpcbf", "gpracbf")}
    fig = p_violation_figure(stats, ["gpcbf", "gpracbf"])
    assert all(ax.get_legend() is None for ax in fig.axes)
    assert "δ = 0.05" in fig.axes[0].get_xlabel()
    fig = distributions_figure(rows, ["gpcbf", "gpracbf"])
    assert all(ax.get_legend() is None for ax in fig.axes)
    matplotlib.pyplot.close("all")
