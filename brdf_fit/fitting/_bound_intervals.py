"""One-sided intervals of the parameters a fit holds at their bound ``kd, ks >= 0``.

An estimate on the boundary of the parameter space is not "known exactly": its standard error
is not 0, and the Wald interval does not apply there. :func:`bound_intervals` gives the standard
one-sided answer (Self & Liang 1987).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import jit
from brdf_fit.fitting._covariance import gauss_newton_stats
from brdf_fit.fitting._jacobian import residuals_and_jacobian_theta
from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms

__all__ = ["BOUND_LEVEL", "BoundProblem", "bound_intervals", "bound_upper_limits"]


#: Level of the one-sided interval ``[0, upper]`` of a parameter held at its bound.
BOUND_LEVEL = 0.95


@dataclass(frozen=True, eq=False)
class BoundProblem:
    """A fit's solution with parameters held at the bound 0: one table (``values, weights`` (N, C),
    ``theta, free, bound`` (P,)) for :func:`bound_intervals`, or a batch at one geometry
    (``(B, N, C)`` and ``(B, P)``) for :func:`bound_upper_limits`."""

    spec: ModelSpec
    #: ``(wi, wo, values, weights)``: directions (N, 3), values in 1/sr and their weights
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    theta: np.ndarray
    #: the parameters free at the solution
    free: np.ndarray
    #: the parameters the active set held at the bound 0
    bound: np.ndarray
    #: the fit's covariance kind, ``"robust"`` (HC3) or ``"gauss-newton"``
    covariance: str
    dtype: Any


def bound_intervals(
    problem: BoundProblem, names: list[str], level: float = BOUND_LEVEL
) -> dict[str, dict[str, Any]]:
    """One-sided intervals ``[0, upper]`` of the parameters the active set held at the bound 0, of
    one table; ``names``: the parameters' (P,).

    An estimate on the boundary of the parameter space is 0 with probability 1/2 when the true
    value is 0, and the Wald interval ``theta +- z sd`` does not apply there (Self & Liang 1987,
    section 3: with one parameter on the boundary the limit law is the normal one projected onto
    the half-line ``theta >= 0``, a point mass 1/2 at 0). The standard answer is the one-sided upper limit
    ``z_level * sd`` with ``sd`` the standard error the parameter would have if it were free
    at that point. Here ``sd`` is that of the Gauss-Newton linearisation at the solution with this
    parameter released (the other free parameters re-estimated, the other held ones kept): the
    curvature of the profile cost in that parameter, from the same covariance kind as the fit's
    (``problem.covariance``: the HC3 sandwich or ``s^2 (J^T J)^-1``;
    :func:`brdf_fit.fitting.gauss_newton_stats`).
    Each bound parameter is released on its own. ``upper`` and ``sd`` are None when the data do not
    determine the parameter at that point (its Jacobian column is 0 there).

    Returns ``{name: {"value", "lower", "upper", "level", "sd", "method"}}``.

    References
    ----------
    - Self, S. G. & Liang, K.-Y. 1987. "Asymptotic properties of maximum likelihood estimators and
      likelihood ratio tests under nonstandard conditions". JASA 82(398), 605-610.
    """
    theta = problem.theta
    idx = np.flatnonzero(problem.bound)
    if idx.size == 0:
        return {}
    y, w = problem.table[2:]
    sd_all = _released_sd(problem, y[None], w[None], theta[None], np.asarray(problem.free, bool)[None])[0]
    z = statistics.NormalDist().inv_cdf(level)
    kind = "HC3 sandwich" if problem.covariance == "robust" else "s^2 (J^T J)^-1"
    out = {}
    for k in idx:
        sd = float(sd_all[k])
        ok = bool(np.isfinite(sd))  # inf: the data do not determine it there
        out[names[k]] = {
            "value": float(theta[k]),
            "lower": float(theta[k]),
            "upper": float(theta[k] + z * sd) if ok else None,
            "level": float(level),
            "sd": sd if ok else None,
            "method": (
                f"one-sided: held at the bound {theta[k]:g}; upper = value + z_{level:g} sd, sd = the "
                f"Gauss-Newton ({kind}) standard error of {names[k]} released at the bound, the other "
                "free parameters re-estimated (Self & Liang 1987)"
            ),
        }
    return out


def bound_upper_limits(problem: BoundProblem, level: float = BOUND_LEVEL) -> np.ndarray:
    """:func:`bound_intervals`' upper limits for a batch: ``(B, P)``, ``theta + z_level sd`` where
    ``problem.bound`` (B, P) holds, NaN elsewhere and where the data do not determine the parameter.

    ``values, weights`` (B, N, C) share the directions ``wi, wo`` (N, 3); one vmapped program over
    the tables that have a held-at-bound parameter.
    """
    theta, bound = problem.theta, problem.bound
    _, _, y, w = problem.table
    out = np.full(theta.shape, np.nan)
    tables = np.flatnonzero(np.any(bound, axis=1))
    if tables.size == 0:
        return out
    sd = _released_sd(problem, y[tables], w[tables], theta[tables], np.asarray(problem.free, bool)[tables])
    z = statistics.NormalDist().inv_cdf(level)
    upper = np.where(np.isfinite(sd), theta[tables] + z * sd, np.nan)
    out[tables] = np.where(bound[tables], upper, np.nan)
    return out


def _released_sd(problem: BoundProblem, y, w, theta, free) -> np.ndarray:
    """``sd (B, P)``: entry (b, k) is parameter k's standard error in table b (``y, w`` (B, N, C),
    ``theta, free`` (B, P)) with parameter k released, the free ones re-estimated (one vmapped
    program for fit() and fit_batch)."""
    # row k: the free parameters and parameter k (one fixed shape, so one compiled program)
    released = free[:, None, :] | np.eye(theta.shape[1], dtype=bool)[None]
    wi, wo = problem.table[:2]
    dtype = problem.dtype
    return np.asarray(
        _released_stderr_batch(
            problem.spec,
            problem.covariance,
            jnp.asarray(wi, dtype),
            jnp.asarray(wo, dtype),
            jnp.asarray(y, dtype),
            jnp.asarray(w, dtype),
            jnp.asarray(theta, dtype),
            jnp.asarray(released),
        ),
        float,
    )


def _released_stderr(spec: ModelSpec, kind: str, lapack: bool, wi, wo, y, w, theta, released):
    """``sd (P,)``: entry k is parameter k's standard error (of the covariance ``kind``) when the
    parameters ``released[k]`` (P, P) are free, from the Jacobian ``d r / d theta`` at ``theta``
    (``lapack``: as :func:`brdf_fit.fitting.gauss_newton_stats`)."""
    data = ProblemData(
        geom=geometry_terms(wi, wo),
        y=y,
        sqrt_w=jnp.sqrt(w),
        free=jnp.ones(theta.shape, bool),
        theta_fixed=theta,
    )
    r, jac = residuals_and_jacobian_theta(spec, theta, data)
    stderr = jax.vmap(lambda free: gauss_newton_stats(jac, r, free, kind, lapack).stderr)(released)
    return jnp.diagonal(stderr)


@jit(static_argnums=(0, 1))
def _released_stderr_batch(spec: ModelSpec, kind: str, wi, wo, y, w, theta, released):
    lapack = y.shape[0] > 1  # one table: no LAPACK, as the engine's program for one table

    def one(y1, w1, t1, r1):
        return _released_stderr(spec, kind, lapack, wi, wo, y1, w1, t1, r1)

    return jax.vmap(one)(y, w, theta, released)
