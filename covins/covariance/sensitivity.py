"""Sensitivities, what-if tables and budget allocation, from one budget.

Sources are independent, so every output variance is linear in the source
variances: var_o = sum_j v_j V_jo, with v_j the factor on source j's variance
(1 as specified) and V_jo its budget entry. Hence, exactly:

- elasticity  d ln sigma_o / d ln sigma_j = V_jo / var_o  (the share of variance);
- what-if     sigma_o(sigma_j x k) = sqrt(var_o + (k^2 - 1) V_jo);
- CEP and CEP rate follow from the horizontal 2 x 2 covariance, which is
  linear in v the same way (elasticities by a central difference in log v).

Allocation: given requirements on outputs, the source sigmas that meet them,
as a convex program in v (cvxpy): maximise sum_j w_j log v_j (the largest
sigmas, balanced by weights) or minimise sum_j c_j / sqrt(v_j) (least cost,
with cost proportional to 1 / sigma), subject to the linear variance
constraints. A CEP requirement is imposed through the bound
CEP <= sqrt(2 ln 2) sqrt(lambda_max(P_h)) (a circular error with the largest
axis holds less inside any radius), lambda_max being convex in v: a
conservative constraint, reported as such.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from covins.covariance.outputs import output_budget, own_variance, resolve
from covins.errors import InputError

__all__ = ["source_variances", "elasticities", "what_if", "Requirement", "Allocation",
           "allocate"]

_CEP_CIRCLE = math.sqrt(2 * math.log(2))


def source_variances(result, at: int):
    """Per-source raw contributions at output index ``at``.

    Returns (core_var (S, n_c), latlon (S,), own (S,)) as stored by the propagator.
    """
    return result.source_core_var[at], result.source_latlon[at], result.source_own_var[at]


def _output_from(result, name: str, at: int, v: np.ndarray) -> np.ndarray:
    """Output value (SI) at index ``at`` with source variance factors v (..., S):
    :func:`~covins.covariance.outputs.output_budget` with v as the combination."""
    v = np.asarray(v, dtype=float)
    values = output_budget(result, name, at, v.reshape(-1, v.shape[-1]))
    return values.reshape(v.shape[:-1])


def elasticities(result, names, at: int = -1) -> np.ndarray:
    """d ln(output) / d ln(sigma_j) for every source j and output, shape (S, outputs).

    NaN for an output that is zero (no source reaches it: its logarithm has
    no derivative)."""
    S = len(result.sources)
    out = np.empty((S, len(names)))
    for o, name in enumerate(names):
        kind = resolve(name, result.model).kind
        if kind in ("cep", "cep_rate"):
            eps = 1e-4
            up = np.ones((S, S)) + np.eye(S) * (math.exp(2 * eps) - 1)
            down = np.ones((S, S)) + np.eye(S) * (math.exp(-2 * eps) - 1)
            out[:, o] = (np.log(_output_from(result, name, at, up))
                         - np.log(_output_from(result, name, at, down))) / (2 * eps)
        else:
            total = _output_from(result, name, at, np.ones(S)) ** 2
            one = np.eye(S)
            out[:, o] = np.divide(_output_from(result, name, at, one) ** 2, total,
                                  out=np.full(S, np.nan), where=total > 0)
    return out


def what_if(result, names, factors=(0.5, 2.0), at: int = -1) -> np.ndarray:
    """Outputs (SI) with each source's sigma multiplied by each factor, shape (S, F, outputs)."""
    S = len(result.sources)
    out = np.empty((S, len(factors), len(names)))
    for f, k in enumerate(factors):
        v = np.ones((S, S)) + np.eye(S) * (k * k - 1)
        for o, name in enumerate(names):
            out[:, f, o] = _output_from(result, name, at, v)
    return out


@dataclass(frozen=True)
class Requirement:
    """output <= limit (SI) at output index ``at``."""

    output: str
    limit: float
    at: int = -1


@dataclass(frozen=True)
class Allocation:
    """Result of :func:`allocate`.

    Attributes
    ----------
    scale : ndarray (S,)
        Allowed factor on each source's sigma (sqrt of the variance factor).
    outputs : dict
        Requirement output -> value (SI) with the allocation.
    objective : str
    status : str
        The solver's status.
    conservative : bool
        True if a CEP requirement was imposed through its circular bound.
    """

    scale: np.ndarray
    outputs: dict
    objective: str
    status: str
    conservative: bool


def allocate(result, requirements, *, weights=None, costs=None, fixed=(),
             bounds=(1e-2, 1e2)) -> Allocation:
    """Largest source sigmas (or least cost) meeting output requirements.

    Parameters
    ----------
    result : CovarianceResult (with budget)
    requirements : sequence of Requirement
    weights : array_like (S,), optional
        Weights of log(variance factor) in the objective (default 1).
    costs : array_like (S,), optional
        If given, minimise sum_j c_j / scale_j instead (least cost).
    fixed : sequence of str
        Source names (or groups) whose sigma may not change.
    bounds : (float, float)
        Lowest and highest factor on a sigma.

    Raises
    ------
    InputError
        If no allocation within the bounds can meet the requirements.
    """
    import cvxpy as cp

    S = len(result.sources)
    v = cp.Variable(S)
    lo, hi = bounds[0] ** 2, bounds[1] ** 2
    is_fixed = np.array([s.name in fixed or s.group in fixed or s.state in fixed
                         for s in result.sources])
    cons = [v >= lo, v <= hi]
    if is_fixed.any():
        cons.append(v[np.nonzero(is_fixed)[0]] == 1.0)
    conservative = False
    for req in requirements:
        out = resolve(req.output, result.model)
        at = req.at
        core, latlon, _ = source_variances(result, at)
        nc = result.model.n_core
        rn = result.model.earth.radius + result.alt[at]
        re = rn * math.cos(result.lat[at])
        if out.kind == "state":
            k = result.model.layout.index(out.state)
            col = core[:, k] if k < nc else own_variance(result, at, k)
            factor = {"north": rn, "east": re}.get(out.scale, 1.0)
            cons.append((factor**2 * col / req.limit**2) @ v <= 1.0)   # scaled to O(1)
        elif out.kind == "radial":
            cons.append(((rn**2 * core[:, 1] + re**2 * core[:, 0]) / req.limit**2) @ v <= 1.0)
        else:
            limit = req.limit * (result.time[at] if out.kind == "cep_rate" else 1.0)
            bound = (limit / _CEP_CIRCLE) ** 2
            mats = [np.array([[rn**2 * core[j, 1], rn * re * latlon[j]],
                              [rn * re * latlon[j], re**2 * core[j, 0]]]) / bound
                    for j in range(S)]
            P = sum(v[j] * mats[j] for j in range(S))
            cons.append(cp.lambda_max(P) <= 1.0)
            conservative = True
    if costs is not None:
        objective = cp.Minimize(np.asarray(costs, dtype=float) @ cp.power(v, -0.5))
        label = "least cost"
    else:
        w = np.ones(S) if weights is None else np.asarray(weights, dtype=float)
        objective = cp.Maximize(w @ cp.log(v))
        label = "largest sigmas"
    problem = cp.Problem(objective, cons)
    try:
        # Clarabel: an interior-point conic solver (exponential, power and SDP
        # cones), accurate where the first-order SCS is not
        # tight tolerances: the log objective is flat near its optimum, and the
        # default 1e-8 gap leaves the factors uncertain at the 1e-4 level
        # gaps at 1e-12 are at the edge of double precision: with many factors
        # at their bounds Clarabel stops a little short of them ("almost
        # solved", optimal_inaccurate in cvxpy, which warns that the solution
        # "may be inaccurate"). Its reduced tolerances, which decide that
        # status, are set to 1e-9 (default 5e-5), so optimal_inaccurate here
        # means gaps and residuals below 1e-9; the status is kept in the
        # Allocation and cvxpy's warning, which says nothing more, is not shown.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                          tol_feas=1e-12, reduced_tol_gap_abs=1e-9, reduced_tol_gap_rel=1e-9,
                          reduced_tol_feas=1e-9, max_iter=400)
    except cp.error.SolverError as exc:  # pragma: no cover - solver failure
        raise InputError(f"the allocation could not be solved: {exc}", key="requirement") from None
    if problem.status not in ("optimal", "optimal_inaccurate"):
        raise InputError(
            f"no allocation meets the requirements within the bounds (sigma factors "
            f"{bounds[0]:g} to {bounds[1]:g}, fixed: {', '.join(fixed) or 'none'}); "
            f"solver status {problem.status}", key="requirement")
    factors = np.sqrt(np.clip(v.value, lo, hi))
    values = {r.output: float(_output_from(result, r.output, r.at, factors**2))
              for r in requirements}
    return Allocation(factors, values, label, problem.status, conservative)
