"""Figures of a covariance vs Monte Carlo comparison.

Sigma envelopes (the covariance's +/- 1 sigma with the sample sigma, its
confidence band and the sample mean) and histograms of the final errors
against the distribution the covariance predicts. Figures are made outside
pyplot (:func:`covins.reports.document.new_figure`), each with a title, axis
labels with units and a legend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from covins.reports.document import new_figure
from covins.reports.sigma_figures import time_axis

__all__ = ["Envelope", "plot_envelopes", "plot_final_histograms"]


@dataclass(frozen=True)
class Envelope:
    """One output's envelope over time, in report units.

    ``radial`` outputs (a magnitude, not zero-mean) are drawn as RMS against
    the covariance drms, without the +/- mirror and the mean.
    """

    title: str
    unit: str
    cov_sigma: np.ndarray
    sample_sigma: np.ndarray
    sigma_lo: np.ndarray
    sigma_hi: np.ndarray
    mean: np.ndarray
    mean_lo: np.ndarray
    mean_hi: np.ndarray
    radial: bool = False


def plot_envelopes(time_s: np.ndarray, envelopes: list[Envelope], title: str, level: float):
    """One panel per output: covariance +/- sigma, sample sigma with its band, mean."""
    cols = 2 if len(envelopes) > 1 else 1
    rows = math.ceil(len(envelopes) / cols)
    fig = new_figure(9.5 if cols == 2 else 8.0, 1.2 + 2.7 * rows)
    t, label, _ = time_axis(time_s)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    pct = f"{100 * level:g} %"
    for k, ax in enumerate(axes.flat):
        if k >= len(envelopes):
            ax.set_visible(False)
            continue
        e = envelopes[k]
        signs = (1,) if e.radial else (1, -1)
        for sign in signs:
            first = sign == 1
            ax.fill_between(t, sign * e.sigma_lo, sign * e.sigma_hi, color="tab:orange",
                            alpha=0.3, lw=0, label=f"sample sigma, {pct} interval" * first)
            ax.plot(t, sign * e.cov_sigma, color="tab:blue", lw=1.6,
                    label="covariance sigma" * first)
            ax.plot(t, sign * e.sample_sigma, color="tab:orange", lw=1.0, ls="--",
                    label="sample sigma" * first)
        if not e.radial:
            ax.fill_between(t, e.mean_lo, e.mean_hi, color="tab:green", alpha=0.25, lw=0,
                            label=f"sample mean, {pct} interval")
            ax.plot(t, e.mean, color="tab:green", lw=1.0, label="sample mean")
        ax.set_title(e.title, fontsize=9)
        ax.set_ylabel(f"error ({e.unit})", fontsize=8)
        ax.set_xlim(t[0], t[-1])
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        if k >= len(envelopes) - cols:
            ax.set_xlabel(label, fontsize=8)
            ax.tick_params(labelbottom=True)     # the last panel of its column
    fig.suptitle(title)
    handles, labels = _legend_entries(axes.flat)
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=8)
    return fig


def plot_final_histograms(panels: list[dict], title: str):
    """Histograms of the per-run final errors with the predicted density.

    Each panel: ``title``, ``unit``, ``values`` (one per run), ``x`` and
    ``density`` (the covariance's predicted probability density on x, per
    unit), ``label`` (the name of the prediction).
    """
    cols = 2 if len(panels) > 1 else 1
    rows = math.ceil(len(panels) / cols)
    fig = new_figure(9.5 if cols == 2 else 8.0, 1.2 + 2.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(panels):
            ax.set_visible(False)
            continue
        p = panels[k]
        values = np.asarray(p["values"])
        bins = int(np.clip(np.sqrt(len(values)), 5, 40))
        ax.hist(values, bins=bins, density=True, color="tab:orange", alpha=0.55,
                edgecolor="white", label=f"Monte Carlo, {len(values)} runs")
        ax.plot(p["x"], p["density"], color="tab:blue", lw=1.6, label=p["label"])
        ax.set_title(p["title"], fontsize=9)
        ax.set_xlabel(f"final error ({p['unit']})", fontsize=8)
        ax.set_ylabel(f"density (1/{p['unit']})", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    return fig


def _legend_entries(axes):
    seen = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab and not lab.startswith("_"):
                seen.setdefault(lab, h)
    return list(seen.values()), list(seen)
