"""The covariance vs Monte Carlo report, as document sections.

:func:`mc_sections` takes what a Monte Carlo run produces
(:func:`covins.montecarlo.runner.run_batches` batches, the
:func:`covins.montecarlo.compare.cross_check` result) and the covariance of
the same study at the same output times, and returns sections for
:func:`covins.reports.document.write_report`:

1. the pass/fail table at the final time: covariance sigma, sample sigma, their
   ratio with its confidence bounds, the sample mean with its bounds (the
   numbers of ``compare.csv`` and ``summary.json``);
2. sigma envelopes over time: the covariance's +/- 1 sigma, the sample sigma
   with its confidence band, the sample mean with its band;
3. histograms of the per-run final errors against the distribution the
   covariance predicts: N(0, sigma^2) for a signed error, the Hoyt
   distribution of the horizontal error magnitude for the radial error.

The radial error is a magnitude, so the Monte Carlo compares its RMS with the
covariance drms, and its mean is not expected to be zero.
"""

from __future__ import annotations

import numpy as np

from covins.covariance.outputs import horizontal_covariance, output_sigma, resolve
from covins.montecarlo.compare import merge
from covins.montecarlo.statistics import mean_interval, sigma_interval
from covins.reports.document import Figure, Section, Table, write_report
from covins.reports.mc_figures import Envelope, plot_envelopes, plot_final_histograms
from covins.units import from_si

__all__ = ["mc_sections", "write_mc_report", "horizontal_error_density"]


def mc_sections(study, cov, batches, check: dict, *, level: float = 0.95,
                kurtosis_corrected: bool = False) -> list[Section]:
    """Sections comparing a Monte Carlo with the covariance of ``study``.

    Parameters
    ----------
    study : covins.study.Study
    cov : covins.covariance.propagate.CovarianceResult
        The covariance at the Monte Carlo's output times.
    batches : list of covins.montecarlo.runner.BatchSummary
        In batch order, as ``run_batches`` returns them.
    check : dict
        ``cross_check`` of the merged batches: output name -> statistics at the
        final time, in the order of the batches' output columns.
    level, kurtosis_corrected :
        As given to ``cross_check`` (the bands over time use the same intervals).
    """
    names = list(check)
    moments = merge(batches)
    finals = np.concatenate([b.final for b in batches], axis=0)
    if moments.mean.shape != (len(cov.time), len(names)) or finals.shape[1] != len(names):
        raise ValueError(f"Monte Carlo statistics of shape {moments.mean.shape} (times x "
                         f"outputs) and finals {finals.shape} do not match {len(cov.time)} "
                         f"covariance times and the {len(names)} outputs of the check")
    outputs = [resolve(n, study.model) for n in names]
    n = moments.count
    method = ("kurtosis-corrected (normal approximation of log s)" if kurtosis_corrected
              else "chi-square")
    passed = sum(c["pass"] for c in check.values())
    intro = (f"**{n} Monte Carlo runs** of study **{study.name}** against its covariance. "
             f"At the final time ({cov.time[-1]:.0f} s) {passed} of {len(names)} outputs are "
             f"consistent with the covariance: an output passes when the covariance sigma "
             f"lies inside the {100 * level:g} % confidence interval of the sample sigma "
             f"({method}) and zero inside the Student-t interval of the sample mean. "
             "The ratio is sample sigma / covariance sigma; its bounds are the interval's, "
             "divided by the covariance sigma.")
    rows = []
    for o, c in zip(outputs, check.values()):
        rows.append([o.name, o.unit, from_si(c["cov_sigma"], o.unit), from_si(c["std"], o.unit),
                     c["ratio"], c["ratio_ci"][0], c["ratio_ci"][1],
                     from_si(c["mean"], o.unit), from_si(c["mean_ci"][0], o.unit),
                     from_si(c["mean_ci"][1], o.unit), "pass" if c["pass"] else "FAIL"])
    table = Table(f"Covariance against {n} Monte Carlo runs at the final time",
                  ["output", "unit", "covariance sigma", "sample sigma", "ratio",
                   "ratio lower", "ratio upper", "sample mean", "mean lower", "mean upper",
                   "result"], rows,
                  note="For the radial error the sample sigma is the RMS of the magnitude "
                       "and the mean is not tested.")
    return [Section("Covariance against Monte Carlo", [intro, table]),
            _envelopes(study, cov, moments, outputs, level, kurtosis_corrected),
            _histograms(study, cov, finals, outputs)]


def write_mc_report(study, cov, batches, check: dict, folder, *, level: float = 0.95,
                    kurtosis_corrected: bool = False):
    """Write the covariance vs Monte Carlo report into ``folder`` (see write_report)."""
    sections = mc_sections(study, cov, batches, check, level=level,
                           kurtosis_corrected=kurtosis_corrected)
    return write_report(f"Covariance against Monte Carlo: {study.name}", sections, folder,
                        subtitle=f"{study.description} (model {study.model.name}, mission "
                                 f"{study.flight.mission.name})")


def _envelopes(study, cov, moments, outputs, level, kurtosis_corrected) -> Section:
    n = moments.count
    rms = np.sqrt((moments.m2 + n * moments.mean**2) / n)
    kurt = moments.kurtosis if kurtosis_corrected else None
    envelopes = []
    for k, o in enumerate(outputs):
        radial = o.kind == "radial"
        s = rms[:, k] if radial else moments.std[:, k]
        lo, hi = sigma_interval(s, n, level, None if kurt is None else kurt[:, k])
        m_lo, m_hi = mean_interval(moments.mean[:, k], moments.std[:, k], n, level)
        envelopes.append(Envelope(
            f"{o.description} ({o.name})", o.unit, from_si(output_sigma(cov, o.name), o.unit),
            from_si(s, o.unit), from_si(lo, o.unit), from_si(hi, o.unit),
            from_si(moments.mean[:, k], o.unit), from_si(m_lo, o.unit), from_si(m_hi, o.unit),
            radial))
    return Section("Sigma envelopes", [
        "The covariance's +/- 1 sigma of every output over time, with the Monte Carlo "
        f"sample sigma and its {100 * level:g} % confidence band, and the sample mean with "
        "its band (which should hold zero).",
        Figure("mc_envelopes", "Covariance sigma against the Monte Carlo sample sigma and mean",
               plot_envelopes(cov.time, envelopes, f"{study.name}: covariance against "
                              f"{n} Monte Carlo runs", level)),
    ])


def _histograms(study, cov, finals, outputs) -> Section:
    panels = []
    cov2 = horizontal_covariance(cov, cov.core_cov[:, 1, 1], cov.core_cov[:, 0, 0],
                                 cov.core_cov[:, 1, 0])[-1]
    for k, o in enumerate(outputs):
        per = float(from_si(1.0, o.unit))                    # report units per SI unit
        values = from_si(finals[:, k], o.unit)
        sigma = float(from_si(output_sigma(cov, o.name)[-1], o.unit))
        span = max(4 * sigma, float(np.max(np.abs(values))) if len(values) else 0.0)
        if o.kind == "radial":
            x = np.linspace(0, span, 400)
            density = horizontal_error_density(x / per, cov2) / per
            label = "covariance: horizontal error magnitude"
        else:
            x = np.linspace(-span, span, 400)
            density = (np.exp(-0.5 * (x / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
                       if sigma > 0 else np.zeros_like(x))
            label = f"covariance: N(0, ({sigma:.4g} {o.unit})^2)"
        panels.append({"title": f"{o.description} ({o.name})", "unit": o.unit,
                       "values": values, "x": x, "density": density, "label": label})
    return Section("Final errors", [
        f"The errors of every run at the final time ({cov.time[-1]:.0f} s) against the "
        "density the covariance predicts.",
        Figure("mc_final_histograms", "Final errors of the runs against the covariance's "
               "prediction", plot_final_histograms(panels, f"{study.name}: final errors")),
    ])


def horizontal_error_density(r: np.ndarray, cov2: np.ndarray) -> np.ndarray:
    """Density of |x| for a zero-mean 2-D Gaussian x with covariance ``cov2`` (2, 2).

    The Hoyt distribution: with principal sigmas s1 >= s2 > 0 (polar
    integration of the density over the angle),

        f(r) = r / (s1 s2) exp(-r^2 (1/s1^2 + 1/s2^2) / 4) I0(r^2 (1/s2^2 - 1/s1^2) / 4)
             = r / (s1 s2) exp(-r^2 / (2 s1^2)) i0e(r^2 (1/s2^2 - 1/s1^2) / 4),

    i0e the exponentially scaled Bessel function (no overflow). s1 = s2 gives
    Rayleigh's r / s^2 exp(-r^2 / 2 s^2); s2 -> 0 the half-normal of s1.
    Units: r in the units of sqrt(cov2), f in their inverse.
    """
    from scipy.special import i0e

    r = np.asarray(r, dtype=float)
    lam = np.linalg.eigvalsh(np.asarray(cov2, dtype=float))
    s1 = float(np.sqrt(max(lam[1], 0.0)))
    s2 = float(np.sqrt(max(lam[0], 0.0)))
    if s1 == 0:
        return np.zeros_like(r)
    s2 = max(s2, 1e-9 * s1)
    b = r * r * (1 / s2**2 - 1 / s1**2) / 4
    return r / (s1 * s2) * np.exp(-r * r / (2 * s1 * s1)) * i0e(b)
