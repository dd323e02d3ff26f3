"""Alignment-consistent initial covariance (MODEL.md section 6).

A ground alignment at rest nulls what the system can see. Levelling drives
the horizontal velocity-error rates to zero, gyrocompassing the east tilt
rate. With every non-attitude state x_o an independent source, the tilts
phi = (phi_E, phi_N, phi_U) are the linear function of x_o that solves

    [dv_E', dv_N', phi_E']  =  A phi + B x_o  =  0,

A, B being those rows of the model's own F at rest (tilt columns and the
rest). At rest, with f^n = (0, 0, g), A = [[0, -g, 0], [g, 0, 0],
[0, Omega sin L, -Omega cos L]], so

    phi_N = (C df + dg - 2 Omega_ie x dv)_E / g,
    phi_E = -(C df + dg - 2 Omega_ie x dv)_N / g,
    phi_U = (Omega sin L phi_N - dv_N / r - (C dw)_E) / (Omega cos L):

gyrocompassing divides by the north earth rate Omega cos L (the seed's code
divides by the up one, a known error). Then x0 = T x_o and
P0 = T diag(sigma0^2) T'. Using F itself keeps the alignment consistent with
every block and sign convention of the model.

For a heading uniform on [0, 2 pi), P0 = (1/2 pi) int T(psi) S T(psi)' dpsi is
integrated exactly: the integrand is a trigonometric polynomial between the
headings where a gyro rate changes sign (the scale-factor terms use max(w, 0)),
so Gauss-Legendre quadrature on each piece is exact to rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from covins.earth import Ellipsoid, earth_rate_enu, normal_gravity
from covins.frames import dcm_body_to_enu
from covins.models.core import Drive
from covins.models.model import ErrorModel

__all__ = ["rest_drive", "alignment_map", "alignment_maps", "covariance_from_maps",
           "initial_covariance"]

_GAUSS_NODES = 24


def rest_drive(model: ErrorModel, ellipsoid: Ellipsoid, lat: float, alt: float,
               headings, pitch: float = 0.0) -> Drive:
    """The model's drive at rest, level (or at ``pitch``), for an array of headings."""
    headings = np.atleast_1d(np.asarray(headings, dtype=float))
    n = headings.size
    c_bn = dcm_body_to_enu(np.zeros(n), np.full(n, pitch), headings)
    f_n = np.zeros((n, 3))
    f_n[:, 2] = normal_gravity(ellipsoid, lat, alt)
    w_n = np.broadcast_to(earth_rate_enu(ellipsoid, lat), (n, 3))
    c_sb = model.c_sb
    c_sn = c_bn @ c_sb
    to_sensor = np.swapaxes(c_sn, 1, 2)
    return Drive(time=np.zeros(n), lat=np.full(n, lat), alt=np.full(n, alt),
                 ground_speed=np.zeros(n), vel=np.zeros((n, 3)), f_n=f_n, c_sn=c_sn,
                 f_s=np.einsum("nij,nj->ni", to_sensor, f_n),
                 w_s=np.einsum("nij,nj->ni", to_sensor, w_n))


def alignment_map(model: ErrorModel, drive: Drive) -> np.ndarray:
    """T of x0 = T x_o at each sample of a drive at rest, shape (N, n, n).

    Columns of the tilt states are zero (they are not sources); their rows
    hold the levelling and gyrocompassing relations.
    """
    F = model.evaluate(drive).dense()
    n = model.layout.size
    if "vibration" in model.layout:
        # the vibration acts in flight, not during the ground alignment (as the
        # rectified constant of fixed phases, absent from a drive at rest)
        F[:, :, model.layout["vibration"]] = 0.0
    tilt = [model.layout.index(f"core.tilt_{a}") for a in "enu"]
    rows = [model.layout.index("core.vel_e"), model.layout.index("core.vel_n"), tilt[0]]
    others = [k for k in range(n) if k not in tilt]
    A = F[:, rows][:, :, tilt]
    B = F[:, rows][:, :, others]
    T = np.zeros((len(drive), n, n))
    T[:, others, others] = 1.0
    T[:, np.array(tilt)[:, None], np.array(others)[None, :]] = -np.linalg.solve(A, B)
    return T


def alignment_maps(model: ErrorModel, traj) -> tuple[np.ndarray, np.ndarray]:
    """Alignment maps T_k and weights w_k with P0 = sum_k w_k T_k S T_k'.

    One map for a given heading (the trajectory's at t = 0 for ``"mission"``),
    the quadrature nodes of the module docstring for ``"uniform"``, and the
    identity for ``mode == "none"``. Shapes (K, n, n) and (K,).
    """
    n = model.layout.size
    if model.alignment.mode == "none":
        return np.eye(n)[None], np.ones(1)
    if traj.speed[0] != 0:
        raise ValueError("a ground alignment needs a trajectory that starts at rest")
    heading = model.alignment.heading
    lat, alt, pitch = float(traj.lat[0]), float(traj.alt[0]), float(traj.pitch[0])
    if heading == "mission":
        heading = float(traj.yaw[0])
    if heading != "uniform":
        nodes, weights = np.array([heading]), np.ones(1)
    else:
        nodes, weights = _uniform_heading_rule(model, traj.earth, lat, alt, pitch)
    return alignment_map(model, rest_drive(model, traj.earth, lat, alt, nodes, pitch)), weights


def initial_covariance(model: ErrorModel, traj) -> np.ndarray:
    """P0 of a model for a trajectory that starts at rest, shape (n, n).

    With ``model.alignment.mode == "none"`` it is diag(sigma0^2). Otherwise
    the alignment relations of the module docstring are applied at the
    alignment heading (the trajectory's at t = 0, a given angle, or the exact
    average over a uniform heading).
    """
    return covariance_from_maps(model, *alignment_maps(model, traj))


def covariance_from_maps(model: ErrorModel, T: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """P0 = sum_k w_k T_k diag(sigma0^2) T_k' from :func:`alignment_maps`."""
    s = model.layout.initial_variances
    return _symmetric(np.einsum("k,kij,j,klj->il", weights, T, s, T))


def _symmetric(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def _uniform_heading_rule(model: ErrorModel, ellipsoid: Ellipsoid, lat: float, alt: float,
                          pitch: float):
    """Gauss-Legendre nodes and weights (summing to 1) over [0, 2 pi), split where
    a sensor rate changes sign."""
    grid = np.linspace(0.0, 2 * np.pi, 721)
    w = rest_drive(model, ellipsoid, lat, alt, grid, pitch).w_s
    breaks = {0.0, 2 * np.pi}
    for axis in range(3):
        def rate(psi, axis=axis):
            return rest_drive(model, ellipsoid, lat, alt, [psi], pitch).w_s[0, axis]
        values = w[:, axis]
        for k in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
            breaks.add(brentq(rate, grid[k], grid[k + 1], xtol=1e-15))
        breaks.update(grid[np.nonzero(values == 0)[0]])
    edges = np.array(sorted(breaks))
    x, wx = np.polynomial.legendre.leggauss(_GAUSS_NODES)
    nodes, weights = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a < 1e-15:
            continue
        nodes.append(0.5 * (b - a) * x + 0.5 * (a + b))
        weights.append(0.5 * (b - a) * wx / (2 * np.pi))
    return np.concatenate(nodes), np.concatenate(weights)
