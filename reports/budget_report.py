"""The error-budget report of a covariance study, as document sections.

:func:`budget_sections` turns a :class:`covins.study.StudyResult` into
sections for :func:`covins.reports.document.write_report`:

1. a summary: the study, and the 1-sigma of every output at the end and at the
   budget time (the numbers of ``summary.json``);
2. error growth: the 1-sigma history of the outputs, grouped by quantity, with
   the CEP beside the horizontal position errors;
3. the error budget at the budget time(s): per output, the source groups sorted
   by their share of the variance, each group unfoldable into its sources;
4. the shares of the variance by group over time (stacked);
5. sensitivity: elasticities d ln(output) / d ln(sigma of the source), and
   what-if values with each source's sigma halved or doubled;
6. with requirements: the allocation of source sigmas that meets them.

Shares are of the variance, share_j = sigma_j^2 / sum_i sigma_i^2, the sum
over the independent sources (budget by linearity); the total propagated
separately is printed beside it as a check. CEP is not additive over sources:
its budget lists each source's CEP alone, and the shares are those of the
horizontal (radial) variance.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from covins.covariance.outputs import output_budget, output_sigma, resolve
from covins.reports.document import Figure, Section, Table, write_report
from covins.reports.sigma_figures import plot_sigma_history, plot_variance_shares, time_axis
from covins.study import StudyResult
from covins.units import from_si

__all__ = ["budget_sections", "budget_shares", "write_budget_report"]

_FAMILIES = (  # (family title, test on the output), in report order
    ("horizontal position", lambda o: o.kind in ("radial", "cep") or o.scale in ("north", "east")),
    ("altitude", lambda o: o.name.startswith("alt_")),
    ("velocity", lambda o: o.name.startswith("vel_")),
    ("level tilts", lambda o: o.name.startswith("tilt_")),
    ("azimuth", lambda o: o.name.startswith("azimuth")),
    ("CEP rate", lambda o: o.kind == "cep_rate"),
)
_SHARE = "share of variance (%)"


def budget_sections(run: StudyResult, outputs=None, *, budget_times=None) -> list[Section]:
    """The sections of an error-budget report for ``outputs`` (default: all).

    ``budget_times``: times (s) of the budget tables; default the study's
    budget time. Values at the study's budget time are those of
    ``run.budget`` and ``run.group_budget`` (as in ``summary.json``); other
    times are evaluated with :func:`covins.covariance.outputs.output_budget`
    at the nearest output time.
    """
    names = list(run.sigma) if outputs is None else list(outputs)
    for name in names:
        if name not in run.sigma:
            raise ValueError(f"output {name!r} is not in the study; it has "
                             f"{', '.join(run.sigma)}")
    times = [run.budget_time] if budget_times is None else [float(t) for t in budget_times]
    indices = [_index(run, t) for t in times]
    sections = [_summary(run, names), _growth(run, names)]
    sections += [_budget(run, names, k) for k in indices]
    sections.append(_shares_over_time(run, names))
    sections.append(_sensitivity(run, names))
    if run.allocation is not None:
        sections.append(_allocation(run))
    return sections


def write_budget_report(run: StudyResult, folder, outputs=None, *, budget_times=None):
    """Write the error-budget report of ``run`` into ``folder`` (see write_report)."""
    study = run.study
    origin = "" if study.source.startswith("<") else f", study file {Path(study.source).name}"
    return write_report(f"Error budget: {study.name}",
                        budget_sections(run, outputs, budget_times=budget_times), folder,
                        subtitle=f"{study.description} (model {study.model.name}, mission "
                                 f"{study.flight.mission.name}{origin})")


def _report(values, unit: str):
    """SI values in the report unit (outputs without a unit stay as they are)."""
    return from_si(values, unit) if unit else values


def _index(run: StudyResult, t: float) -> int:
    return int(np.argmin(np.abs(run.result.time - t)))


def _describe(run: StudyResult, name: str) -> str:
    return resolve(name, run.study.model).description


def _when(seconds: float) -> str:
    if seconds >= 7200:
        return f"{seconds / 3600:.4g} h ({seconds:.0f} s)"
    if seconds >= 120:
        return f"{seconds / 60:.4g} min ({seconds:.0f} s)"
    return f"{seconds:.4g} s"


# --- summary ----------------------------------------------------------------

def _summary(run: StudyResult, names) -> Section:
    study, result = run.study, run.result
    groups = list(dict.fromkeys(run.groups.values()))
    text = (f"Study **{study.name}**: {study.description or 'no description'}. Model "
            f"**{study.model.name}** ({study.model.layout.size} states), mission "
            f"**{study.flight.mission.name}**, {_when(float(result.time[-1]))} long; "
            f"{len(run.budget)} independent error sources in {len(groups)} groups. "
            f"All values are 1 sigma unless named CEP; the error budget is taken at "
            f"{_when(run.budget_time)}.")
    final = run.final
    at = _index(run, run.budget_time)
    columns = ["output", "quantity", "unit", f"at the end, {_when(float(result.time[-1]))}"]
    same = at == len(result.time) - 1
    if not same:
        columns.append(f"at the budget time, {_when(run.budget_time)}")
    rows = []
    for name in names:
        row = [name, _describe(run, name), run.units[name], final[name]]
        if not same:
            row.append(float(run.sigma[name][at]))
        rows.append(row)
    table = Table("1-sigma navigation errors", columns, rows,
                  note="From the same result as summary.json (outputs).")
    return Section("Summary", [text, table])


# --- error growth -------------------------------------------------------------

def _families(run: StudyResult, names) -> list[tuple[str, list[str]]]:
    out, left = [], list(names)
    for title, test in _FAMILIES:
        members = [n for n in left if test(resolve(n, run.study.model))]
        if members:
            out.append((title, members))
            left = [n for n in left if n not in members]
    out += [(n, [n]) for n in left]
    return out


def _growth(run: StudyResult, names) -> Section:
    blocks = ["The 1-sigma of each navigation error along the flight (CEP: the radius "
              "holding the horizontal error with probability 1/2)."]
    marks = {"budget time": run.budget_time} if run.budget_time < run.result.time[-1] else {}
    for title, members in _families(run, names):
        unit = run.units[members[0]]
        curves = {}
        for name in members:
            si = output_sigma(run.result, name) if run.units[name] != unit else None
            values = run.sigma[name] if si is None else _report(si, unit)
            curves[f"{_describe(run, name)} ({name})"] = values
        if title == "horizontal position" and not any(
                resolve(n, run.study.model).kind == "cep" for n in members):
            curves["circular error probable (CEP)"] = _report(
                output_sigma(run.result, "cep_nm"), unit)
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", title)
        blocks.append(Figure(f"sigma_{slug}", f"{title.capitalize()} errors along the flight",
                             plot_sigma_history(run.result.time, curves, unit,
                                                f"{run.study.name}: {title} errors",
                                                marks)))
    return Section("Error growth", blocks)


# --- budget -------------------------------------------------------------------

def budget_shares(run: StudyResult, name: str, at: int | None = None) -> dict[str, float]:
    """Source -> share (%) of the variance of output ``name`` at index ``at``.

    For sigma outputs sigma_j^2 / sum_i sigma_i^2 of the budget; for CEP and
    CEP rate, the shares of the horizontal (radial) variance. ``at`` None is
    the study's budget time (``run.budget``).
    """
    kind = resolve(name, run.study.model).kind
    k = _index(run, run.budget_time) if at is None else at
    if kind in ("cep", "cep_rate"):
        sigma = dict(zip((s.name for s in run.result.sources),
                         output_budget(run.result, "radial_nm", k)))
    else:
        sigma = _source_budget(run, name, k)
    var = {s: float(v) ** 2 for s, v in sigma.items()}
    total = sum(var.values())
    return {s: 100.0 * v / total if total > 0 else 0.0 for s, v in var.items()}


def _source_budget(run: StudyResult, name: str, k: int) -> dict[str, float]:
    """Source -> 1-sigma contribution to ``name`` (report units) at index k."""
    if k == _index(run, run.budget_time):
        return {s: v[name] for s, v in run.budget.items()}
    values = _report(output_budget(run.result, name, k), run.units[name])
    return {s.name: float(v) for s, v in zip(run.result.sources, values)}


def _group_budget(run: StudyResult, name: str, k: int) -> dict[str, float]:
    """Group -> 1-sigma contribution to ``name`` (report units) at index k."""
    if k == _index(run, run.budget_time):
        return {g: v[name] for g, v in run.group_budget.items()}
    groups = list(dict.fromkeys(run.groups.values()))
    values = _report(output_budget(run.result, name, k, _membership(run, groups)),
                     run.units[name])
    return {g: float(v) for g, v in zip(groups, values)}


def _membership(run: StudyResult, groups) -> np.ndarray:
    return np.array([[run.groups[s.name] == g for s in run.result.sources] for g in groups],
                    dtype=float)


def _budget(run: StudyResult, names, k: int) -> Section:
    t = float(run.result.time[k])
    members: dict[str, list[str]] = {}
    for source, group in run.groups.items():
        members.setdefault(group, []).append(source)
    overview = {n: budget_shares(run, n, k) for n in names}
    group_rows = []
    for group in members:
        group_rows.append([group, len(members[group])]
                          + [sum(overview[n][s] for s in members[group]) for n in names])
    group_rows.sort(key=lambda r: -max(r[2:]))
    blocks = [
        f"Each independent source's contribution at {_when(t)}. The variance of an "
        "output is the sum of its sources' variances, so the shares add up to 100 %. "
        "CEP is not additive: for CEP the table gives the CEP of each source alone, and "
        "the share of the horizontal (radial) variance.",
        Table(f"Share of variance (%) by source group at {_when(t)}",
              ["group", "sources"] + names, group_rows,
              note="Groups sorted by their largest share."),
    ]
    for name in names:
        blocks.append(_output_budget(run, name, k, _source_budget(run, name, k),
                                     _group_budget(run, name, k), members, overview[name]))
    return Section(f"Error budget at {_when(t)}", blocks)


def _output_budget(run, name, k, sources, groups, members, shares) -> Section:
    unit, kind = run.units[name], resolve(name, run.study.model).kind
    cep = kind in ("cep", "cep_rate")
    value = f"{'CEP alone' if cep else '1 sigma'} ({unit})"
    share = "share of radial variance (%)" if cep else _SHARE
    group_share = {g: sum(shares[s] for s in members[g]) for g in members}
    order = sorted(members, key=lambda g: -group_share[g])
    total = float(run.sigma[name][k])
    rows = [[g, groups[g], group_share[g], len(members[g])] for g in order]
    if cep:
        note = f"Total CEP {total:.4g} {unit} (all sources together)."
    else:
        rss = float(np.sqrt(sum(v * v for v in sources.values())))
        rows.append(["total (root sum of squares)", rss, sum(group_share.values()), len(sources)])
        note = (f"The total propagated separately is {total:.4g} {unit}; the root sum of "
                f"squares of the budget differs from it by {_relative(rss, total)}.")
    blocks = [Table(f"{_describe(run, name)} ({name}) at {_when(float(run.result.time[k]))}",
                    ["group", value, share, "sources"], rows, note=note)]
    for g in order:
        srcs = sorted(members[g], key=lambda s: -shares[s])
        blocks.append(Section(f"{g}: {len(srcs)} source{'s' * (len(srcs) != 1)}, "
                              f"{group_share[g]:.3g} % of the {'radial ' * cep}variance",
                              [Table(f"{name}: sources of {g}", ["source", value, share],
                                     [[s, sources[s], shares[s]] for s in srcs])],
                              folded=True))
    return Section(f"{_describe(run, name)} ({name})", blocks)


def _relative(a: float, b: float) -> str:
    if b == 0:
        return "0" if a == 0 else "100 %"
    return f"{100 * abs(a - b) / abs(b):.2g} %"


# --- shares over time -----------------------------------------------------------

def _shares_over_time(run: StudyResult, names, points: int = 240) -> Section:
    result = run.result
    groups = list(dict.fromkeys(run.groups.values()))
    membership = _membership(run, groups)
    idx = np.unique(np.linspace(0, len(result.time) - 1, points).round().astype(int))
    panels, seen = {}, set()
    for name in names:
        out = resolve(name, run.study.model)
        key = "radial_nm" if out.kind in ("cep", "cep_rate") else name
        if key in seen or (key != name and any(
                resolve(n, run.study.model).kind == "radial" for n in names)):
            continue
        seen.add(key)
        var = np.array([output_budget(result, key, k, membership) ** 2 for k in idx])
        total = var.sum(axis=1, keepdims=True)
        share = np.divide(100 * var, total, out=np.zeros_like(var), where=total > 0)
        label = ("horizontal radial variance" if key != name
                 else f"{out.description} ({name})")
        panels[label] = {g: share[:, j] for j, g in enumerate(groups)}
    _, label, _ = time_axis(result.time)
    return Section("Variance contributions over time", [
        "How the variance of each output divides among the source groups along the "
        "flight (stacked, at every time the groups add up to 100 %).",
        Figure("variance_shares", "Share of the variance by source group over time",
               plot_variance_shares(result.time[idx], panels,
                                    f"{run.study.name}: share of the variance by source "
                                    "group")),
    ])


# --- sensitivity -------------------------------------------------------------------

def _sensitivity(run: StudyResult, names, floor: float = 1e-3) -> Section:
    k = _index(run, run.budget_time)
    when = _when(run.budget_time)
    order = sorted(run.elasticity, key=lambda s: -max(abs(run.elasticity[s][n]) for n in names))
    rows = [[s, run.groups[s]] + [run.elasticity[s][n] for n in names] for s in order]
    big = [r for r in rows if max(abs(v) for v in r[2:]) >= floor]
    small = [r for r in rows if max(abs(v) for v in r[2:]) < floor]
    columns = ["source", "group"] + names
    blocks = [
        f"Elasticity at {when}: d ln(output) / d ln(sigma of the source), the relative "
        "change of the output per relative change of the source's sigma. For sigma "
        "outputs it equals the source's share of the variance as a fraction.",
        Table(f"Elasticities at {when}", columns, big,
              note=f"Sources sorted by their largest elasticity; {len(small)} sources "
                   f"below {floor:g} on every output are in the folded table below."),
    ]
    if small:
        blocks.append(Section(f"{len(small)} sources below {floor:g} on every output",
                              [Table(f"Elasticities below {floor:g}", columns, small)],
                              folded=True))
    whatif = ["What each output would be, at the budget time, with one source's sigma "
              "halved (x0.5) or doubled (x2) and all others as they are."]
    for name in names:
        unit, base = run.units[name], float(run.sigma[name][k])
        srcs = sorted(run.what_if, key=lambda s: -abs(run.what_if[s]["x2"][name] - base))
        whatif.append(Section(f"What if: {_describe(run, name)} ({name}), now {base:.4g} {unit}",
                              [Table(f"{name} with one source scaled ({unit})",
                                     ["source", "group", f"x0.5 ({unit})", f"x2 ({unit})",
                                      "change x0.5 (%)", "change x2 (%)"],
                                     [[s, run.groups[s], run.what_if[s]["x0.5"][name],
                                       run.what_if[s]["x2"][name],
                                       _change(run.what_if[s]["x0.5"][name], base),
                                       _change(run.what_if[s]["x2"][name], base)]
                                      for s in srcs])],
                              folded=True))
    return Section("Sensitivity", blocks + [Section("What if", whatif)])


def _change(value: float, base: float) -> float:
    return 100.0 * (value - base) / base if base else 0.0


# --- allocation -------------------------------------------------------------------

def _allocation(run: StudyResult) -> Section:
    alloc = run.allocation
    rows = []
    for name, limit, t in run.study.requirements:
        unit = resolve(name, run.study.model).unit
        base = float(_report(output_sigma(run.result, name)[_index(run, t)], unit))
        achieved = alloc["outputs"].get(name, float("nan"))
        rows.append([name, _when(t), float(from_si(limit, unit)), base, achieved, unit,
                     "yes" if achieved <= from_si(limit, unit) * (1 + 1e-6) else "no"])
    text = (f"The source sigmas that meet the requirements, objective "
            f"**{alloc['objective']}**: each source's sigma may be multiplied by the "
            "factor in the table (below 1: must be tightened; above 1: may be relaxed).")
    if alloc.get("conservative_cep"):
        text += " A CEP requirement was imposed through its circular bound (conservative)."
    factors = sorted(alloc["scale"].items(), key=lambda kv: kv[1])
    bounds = run.study.allocation.get("bounds")
    bounds = (f"[{float(bounds[0]):g}, {float(bounds[1]):g}]" if bounds
              else "the default [allocation] bounds")
    return Section("Allocation", [
        text,
        Table("Requirements", ["output", "at", "limit", "now", "with the allocation", "unit",
                               "met"], rows),
        Table("Allowed factor on each source's sigma", ["source", "group", "factor"],
              [[s, run.groups[s], f] for s, f in factors],
              note=f"Sorted from the tightest to the most relaxed. The factors are held "
                   f"within {bounds}: a source at the upper bound does not limit the "
                   "requirements."),
    ])
