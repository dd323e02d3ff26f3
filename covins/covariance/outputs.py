"""Named outputs of a covariance result: what a navigation analyst reads.

Every output is the 1-sigma of a navigation error, or a statistic of the
horizontal error, as a function of time, in SI units (the report layer
converts). Distances use the error model's sphere, r = R + h:

    north = r dL,   east = r cos L dlon,   cov(north, east) = r^2 cos L cov(dL, dlon)

- ``radial``: the horizontal drms, sqrt(var north + var east);
- ``cep``: the circular error probable, the radius that holds the horizontal
  error with probability 1/2, computed exactly for the correlated bivariate
  Gaussian (see :func:`circular_error_probable`);
- ``cep_rate``: CEP / t, the INS figure of merit (nm/hr);
- ``azimuth``: the up tilt (heading error).

Budgets use the additive form of each output: the variance for the sigma
outputs, the radial variance for ``radial``; ``cep`` and ``cep_rate`` of one
source are those of that source alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OUTPUTS", "Output", "output_names", "core_rows", "horizontal_covariance",
           "own_variance",
           "circular_error_probable", "output_sigma", "output_budget"]


@dataclass(frozen=True)
class Output:
    """A named output: its description, report unit and how it is computed."""

    name: str
    description: str
    unit: str
    kind: str          # "state", "radial", "cep", "cep_rate"
    state: str = ""    # for kind "state"
    scale: str = ""    # "north", "east" or "" (distance scaling of angle states)


OUTPUTS: dict[str, Output] = {o.name: o for o in (
    Output("north_ft", "north position error", "ft", "state", "core.lat", "north"),
    Output("east_ft", "east position error", "ft", "state", "core.lon", "east"),
    Output("north_nm", "north position error", "nmi", "state", "core.lat", "north"),
    Output("east_nm", "east position error", "nmi", "state", "core.lon", "east"),
    Output("radial_nm", "horizontal radial error (drms)", "nmi", "radial"),
    Output("radial_ft", "horizontal radial error (drms)", "ft", "radial"),
    Output("cep_nm", "circular error probable", "nmi", "cep"),
    Output("cep_rate_nmph", "CEP rate (CEP / t)", "nmi/hr", "cep_rate"),
    Output("alt_ft", "altitude error", "ft", "state", "core.alt"),
    Output("vel_e_fps", "east velocity error", "ft/s", "state", "core.vel_e"),
    Output("vel_n_fps", "north velocity error", "ft/s", "state", "core.vel_n"),
    Output("vel_u_fps", "vertical velocity error", "ft/s", "state", "core.vel_u"),
    Output("tilt_e_arcsec", "east tilt", "arcsec", "state", "core.tilt_e"),
    Output("tilt_n_arcsec", "north tilt", "arcsec", "state", "core.tilt_n"),
    Output("azimuth_arcmin", "azimuth (up tilt) error", "arcmin", "state", "core.tilt_u"),
)}


def output_names(model) -> list[str]:
    """Built-in output names plus ``state:<name>`` for every state of the model."""
    return list(OUTPUTS) + [f"state:{n}" for n in model.layout.names]


def resolve(name: str, model) -> Output:
    """The Output for a name (``state:gyro_drift.x`` gives any state)."""
    if name in OUTPUTS:
        return OUTPUTS[name]
    if name.startswith("state:") and name[6:] in model.layout.names:
        state = model.layout.state(name[6:])
        return Output(name, f"{state.name}", state.unit or "", "state", state.name)
    raise KeyError(name)


def core_rows(names, model) -> np.ndarray:
    """The core states whose variances the outputs ``names`` are read from:
    a core state's own, latitude and longitude for the horizontal ones
    (radial, CEP, CEP rate), none for a sensor state."""
    layout, rows = model.layout, set()
    for name in names:
        out = resolve(name, model)
        if out.kind != "state":
            rows.update((layout.index("core.lat"), layout.index("core.lon")))
        elif layout.index(out.state) < model.n_core:
            rows.add(layout.index(out.state))
    return np.array(sorted(rows), dtype=np.int64)


def _distance_scale(result, scale: str) -> np.ndarray:
    r = result.model.earth.radius + result.alt
    if scale == "north":
        return r
    if scale == "east":
        return r * np.cos(result.lat)
    return np.ones_like(result.alt)


def horizontal_covariance(result, lat_var, lon_var, latlon_cov) -> np.ndarray:
    """(..., 2, 2) covariance of (north, east) in m^2 from angle (co)variances."""
    rn = _distance_scale(result, "north")
    re = _distance_scale(result, "east")
    shape = np.broadcast(lat_var, rn).shape
    out = np.empty(shape + (2, 2))
    rn = rn.reshape(rn.shape + (1,) * (len(shape) - rn.ndim))
    re = re.reshape(re.shape + (1,) * (len(shape) - re.ndim))
    out[..., 0, 0] = rn * rn * lat_var
    out[..., 1, 1] = re * re * lon_var
    out[..., 0, 1] = out[..., 1, 0] = rn * re * latlon_cov
    return out


def circular_error_probable(cov2: np.ndarray) -> np.ndarray:
    """CEP of zero-mean bivariate Gaussians with covariances (..., 2, 2).

    In principal axes (sigma_1 >= sigma_2), the probability inside radius c is

        P(c) = 1/(2 pi sigma_1 sigma_2) int_0^{2 pi} (1 - exp(-a c^2 / 2)) / a dtheta,
        a(theta) = cos^2 theta / sigma_1^2 + sin^2 theta / sigma_2^2,

    (polar integration of the density), with P'(c) = c / (2 pi sigma_1 sigma_2)
    int exp(-a c^2 / 2) dtheta. CEP solves P(c) = 1/2 by safeguarded Newton
    iterations, vectorised over all covariances, from the classical
    0.5887 (sigma_1 + sigma_2). The integrand is smooth and periodic, so the
    trapezoidal rule on 256 points is exact to rounding for axis ratios up to
    about 1:20; beyond 1:1000 the error is that of a line, 0.6745 sigma_1.
    The integrand is even and of period pi, so the 256 points are 65 distinct
    ones on [0, pi/2] (the ends with half weight). A circular error gives
    CEP = sigma sqrt(2 ln 2) = 1.1774 sigma.
    """
    cov2 = np.asarray(cov2, dtype=float)
    lam = np.linalg.eigvalsh(cov2)                          # ascending
    s1 = np.sqrt(np.maximum(lam[..., 1], 0.0)).ravel()
    s2 = np.sqrt(np.maximum(lam[..., 0], 0.0)).ravel()
    out = np.zeros_like(s1)
    line = (s1 > 0) & (s2 < 1e-3 * s1)
    out[line] = 0.6744897501960817 * s1[line]
    ok = (s1 > 0) & ~line
    a1, a2 = s1[ok][:, None], s2[ok][:, None]
    theta = np.linspace(0, np.pi / 2, 65)[None, :]
    weight = np.full(65, 1.0 / 64)
    weight[[0, -1]] = 0.5 / 64                               # the mean over the period
    a = np.cos(theta) ** 2 / a1**2 + np.sin(theta) ** 2 / a2**2
    norm = (a1 * a2)[:, 0]
    c = 0.5887 * (a1 + a2)[:, 0]
    lo, hi = 0.5 * a2[:, 0], 1.5 * a1[:, 0]
    for _ in range(50):
        e = np.exp(-a * (c * c)[:, None] / 2)
        p = ((1 - e) / a) @ weight / norm - 0.5
        dp = c * (e @ weight) / norm
        lo = np.where(p < 0, c, lo)
        hi = np.where(p > 0, c, hi)
        new = c - p / dp
        # bisect where Newton leaves the bracket (a Newton step landing on a
        # bracket end is the root to rounding, not a failure)
        new = np.where((new < lo) | (new > hi), 0.5 * (lo + hi), new)
        done = np.all(np.abs(new - c) <= 1e-15 * c)
        c = new
        if done:
            break
    out[ok] = c
    return out.reshape(lam.shape[:-1])


def output_sigma(result, name: str) -> np.ndarray:
    """Total 1-sigma (or CEP, CEP rate) of an output at every output time, SI."""
    out = resolve(name, result.model)
    layout = result.model.layout
    if out.kind == "state":
        k = layout.index(out.state)
        return np.sqrt(np.maximum(result.state_var[:, k], 0)) * _distance_scale(result, out.scale)
    cov2 = horizontal_covariance(result, result.core_cov[:, 1, 1], result.core_cov[:, 0, 0],
                                 result.core_cov[:, 1, 0])
    if out.kind == "radial":
        return np.sqrt(np.maximum(cov2[:, 0, 0] + cov2[:, 1, 1], 0))
    cep = circular_error_probable(cov2)
    if out.kind == "cep":
        return cep
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(result.time > 0, cep / np.where(result.time > 0, result.time, 1), 0.0)


def own_variance(result, at: int, k: int) -> np.ndarray:
    """Each source's contribution to the variance of non-core state k at output
    index ``at``, (S,): its own variance for the state's sources, zero for the
    others (sensor states are driven by their own sources only). A block
    source drives its states alone, so its share of each is the state's
    whole variance."""
    return np.array([(result.source_own_var[at, j] if s.size == 1 else result.state_var[at, k])
                     if s.drives(k) else 0.0 for j, s in enumerate(result.sources)])


def output_budget(result, name: str, at: int = -1, combine: np.ndarray | None = None
                  ) -> np.ndarray:
    """Each source's 1-sigma contribution to an output at output index ``at``, SI.

    For sigma outputs sqrt(var_j) (so that the squares add to the total
    variance); for cep / cep_rate the value for that source alone. With
    ``combine`` (G, S), a 0/1 membership matrix, the same for groups of
    sources (their covariances summed first).
    """
    if result.source_core_var is None:
        raise ValueError("the result has no budget (propagate with budget=True)")
    out = resolve(name, result.model)
    layout, nc = result.model.layout, result.model.n_core
    sub = _Slice(result, at)
    S = len(result.sources)
    combine = np.eye(S) if combine is None else np.asarray(combine, dtype=float)
    core_var = combine @ result.source_core_var[at]
    if out.kind == "state":
        k = layout.index(out.state)
        if k < nc:
            var = core_var[:, k]
        else:
            var = combine @ own_variance(result, at, k)
        return np.sqrt(np.maximum(var, 0)) * _distance_scale(sub, out.scale)
    cov2 = horizontal_covariance(sub, core_var[:, 1], core_var[:, 0],
                                 combine @ result.source_latlon[at])
    if out.kind == "radial":
        return np.sqrt(np.maximum(cov2[:, 0, 0] + cov2[:, 1, 1], 0))
    cep = circular_error_probable(cov2)
    if out.kind == "cep":
        return cep
    t = result.time[at]
    return cep / t if t > 0 else np.zeros_like(cep)


@dataclass(frozen=True)
class _Slice:
    """The geometry of one output time, for distance scaling."""

    result: object
    at: int

    @property
    def model(self):
        return self.result.model

    @property
    def alt(self):
        return self.result.alt[self.at]

    @property
    def lat(self):
        return self.result.lat[self.at]
