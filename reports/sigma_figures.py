"""Figures of a covariance run: 1-sigma histories and variance shares by group.

Every function returns a matplotlib Figure made outside pyplot
(:func:`covins.reports.document.new_figure`), with a title, axis labels with
units and a legend.
"""

from __future__ import annotations

import math

import numpy as np

from covins.reports.document import new_figure

__all__ = ["time_axis", "plot_sigma_history", "plot_variance_shares"]


def time_axis(time_s: np.ndarray) -> tuple[np.ndarray, str, float]:
    """Time in the unit a reader expects: hours beyond 2 h, minutes beyond 2 min.

    Returns (values, axis label, seconds per unit).
    """
    span = float(np.max(time_s)) if len(time_s) else 0.0
    per = 3600.0 if span > 7200 else 60.0 if span > 120 else 1.0
    unit = {3600.0: "h", 60.0: "min", 1.0: "s"}[per]
    return np.asarray(time_s) / per, f"time ({unit})", per


def plot_sigma_history(time_s: np.ndarray, curves: dict[str, np.ndarray], unit: str,
                       title: str, marks: dict[str, float] | None = None):
    """One axes: several 1-sigma (or CEP) curves in one unit against time.

    ``curves``: legend label -> values in ``unit``; ``marks``: label -> time (s)
    of a vertical marker (e.g. the budget time).
    """
    fig = new_figure(8.5, 4.2)
    ax = fig.add_subplot()
    t, label, per = time_axis(time_s)
    for name, values in curves.items():
        ax.plot(t, values, lw=1.4, label=name)
    for name, at in (marks or {}).items():
        ax.axvline(at / per, color="0.4", lw=0.8, ls=":", label=name)
    ax.set_xlabel(label)
    ax.set_ylabel(f"1 sigma ({unit})")
    ax.set_title(title)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def plot_variance_shares(time_s: np.ndarray, shares: dict[str, dict[str, np.ndarray]],
                         title: str):
    """Stacked shares of variance (%) by group over time, one panel per output.

    ``shares``: panel title -> group -> share (%) at every time; every panel
    has the same groups in the same order (one legend for all).
    """
    panels = list(shares)
    cols = 2 if len(panels) > 1 else 1
    rows = math.ceil(len(panels) / cols)
    fig = new_figure(9.5 if cols == 2 else 8.0, 1.0 + 2.6 * rows)
    t, label, _ = time_axis(time_s)
    groups = list(shares[panels[0]]) if panels else []
    colours = _colours(len(groups))
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for k, ax in enumerate(axes.flat):
        if k >= len(panels):
            ax.set_visible(False)
            continue
        panel = shares[panels[k]]
        ax.stackplot(t, [panel[g] for g in groups], labels=groups, colors=colours, lw=0)
        ax.set_title(panels[k], fontsize=9)
        ax.set_ylim(0, 100)
        ax.set_xlim(t[0], t[-1])
        ax.set_ylabel("share of variance (%)", fontsize=8)
        ax.tick_params(labelsize=8)
        if k >= len(panels) - cols:
            ax.set_xlabel(label, fontsize=8)
            ax.tick_params(labelbottom=True)     # the last panel of its column
    fig.suptitle(title)
    if groups:
        fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="outside lower center",
                   ncols=min(4, len(groups)), fontsize=8, title="source group")
    return fig


def _colours(n: int) -> list:
    from matplotlib import colormaps

    strong, light = colormaps["tab10"].colors, colormaps["tab20"].colors[1::2]
    palette = list(strong) + list(light)     # distinct hues first, then their light shades
    return [palette[k % len(palette)] for k in range(n)]
