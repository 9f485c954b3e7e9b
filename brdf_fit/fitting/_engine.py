"""The fitting engine: the whole least-squares pipeline of one table as one pure JAX function.

:func:`fit_table` runs, for one table and inside one trace:

1. the problem data (:mod:`brdf_fit.fitting`) and, for the automatic start, the init grid over
   (m, n) with kd, ks in closed form (:func:`brdf_fit.fitting.grid_scan`), on a subsample of the
   rows when the caller gives one (:func:`subsample_rows`);
2. the best ``k_starts`` grid points (:func:`brdf_fit.fitting.select_starts_jax`; grid rows that a
   held m or n makes equal are scored once), solved at once (``vmap``) by an optimistix solver
   (or jaxopt's, for comparison); the best converged one is kept, and with a subsample it is
   solved again on every row;
3. an active set for the bounds ``kd, ks >= 0`` (:func:`active_set_update`): up
   to :data:`MAX_ACTIVE_SET_ROUNDS` rounds of hold / release and re-solve, in a ``while_loop``;
4. the residuals, Jacobian, metrics and covariance at the answer
   (:func:`diagnose`, :func:`brdf_fit.fitting.gauss_newton_stats`).

:func:`brdf_fit.fit` calls this program with a batch of one (one program per bucket of table
sizes, :mod:`brdf_fit.fitting._buckets`, which the CLI's program cache serves to the next
process). :func:`brdf_fit.fit_batch` runs the
default solver's steps in lockstep over the batch instead (:mod:`brdf_fit.fitting._lockstep`,
with :func:`best_start`, :func:`active_set_update` and :func:`answer` from here), and ``vmap``-s
this pipeline over the tables for the other solvers and for tables large enough for the
subsampled start (a share of them on each device); what they add is
the presentation of the result (statuses, named warnings). A table's answer does not depend on
the tables beside it (under ``vmap`` a finished table's loops stop changing it), up to the order
in which XLA sums over the samples for another batch size: a solver may then stop a step apart,
within its tolerance.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import jit
from brdf_fit.fitting._covariance import GaussNewtonStats, gauss_newton_stats
from brdf_fit.fitting._jacobian import ResidualFn, residuals_and_jacobian_theta
from brdf_fit.fitting._losses import linear_weights, log_difference
from brdf_fit.fitting._parameters import N_LOWER, to_constrained, to_unconstrained
from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms, linear_basis, residuals_theta
from brdf_fit.fitting._small_linalg import sums
from brdf_fit.fitting._solvers import MAX_STEPS, NONFINITE, SUCCESS, make_optx_solver, optx_solve_one
from brdf_fit.fitting._starts import distinct_grid, grid_scan, select_starts_jax
from brdf_fit.physics import BECKMANN_REACH, beckmann_exponent

__all__ = [
    "ENGINE_SOLVERS",
    "LM_LOOP_STEPS",
    "MAX_ACTIVE_SET_ROUNDS",
    "SUBSAMPLE_SIZE",
    "Answer",
    "Diagnosis",
    "EngineConfig",
    "Metrics",
    "StartLog",
    "TableFit",
    "active_set_step",
    "active_set_update",
    "answer",
    "best_start",
    "compiled",
    "diagnose",
    "fit_table",
    "lobe_release_gain",
    "loop_steps",
    "problems",
    "residual_count",
    "run_batch",
    "starts",
    "subsample_rows",
    "with_masks",
]

#: Rounds of the active set (solve, hold / release bounds) after the multistart solve.
MAX_ACTIVE_SET_ROUNDS = 3
#: Samples the automatic init and the multistart use on a table of more than twice as many; the
#: best start is then solved on all samples (measured on 100,000 random pairs: the same optimum,
#: and the multistart's share of the time falls from 70 % to a few per cent).
SUBSAMPLE_SIZE = 8192
#: The solvers that run inside the engine (inside jit); scipy's run on the host.
ENGINE_SOLVERS = ("lm", "optx-lm", "gauss-newton", "dogleg", "bfgs", "jaxopt-lm")
#: The default solver's static step bound, at least (:func:`loop_steps`; FitOptions' default
#: ``max_steps``).
LM_LOOP_STEPS = 512


def loop_steps(solver: str, max_steps: int) -> int:
    """``EngineConfig.max_steps`` of a fit with ``max_steps``: the default solver's solves stop at
    their ``step_cap`` (data, at most ``max_steps``) before a larger static bound, so that its fits
    with any ``max_steps`` up to :data:`LM_LOOP_STEPS` share one program; for the other solvers
    the bound is their limit, ``max_steps`` itself."""
    return max(int(max_steps), LM_LOOP_STEPS) if solver == "lm" else int(max_steps)


class EngineConfig(eqx.Module):
    """Everything static about a fit (hashable: one compilation per configuration and shape)."""

    spec: ModelSpec
    solver: str = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    k_starts: int = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    #: the automatic start (grid scan) or the caller's starts
    grid: bool = eqx.field(static=True, default=True)
    #: the grid and the multistart run on the rows the caller gives, then a polish on all rows
    subsample: bool = eqx.field(static=True, default=False)
    rounds: int = eqx.field(static=True, default=MAX_ACTIVE_SET_ROUNDS)
    #: the covariance's QR and SVD by LAPACK (batches of tables, large tables) or without it (one
    #: small table: a program that a new process runs without loading LAPACK, which costs it more
    #: than the factorisation; brdf_fit.fitting.gauss_newton_stats)
    lapack: bool = eqx.field(static=True, default=True)
    #: the covariance by the Gram matrix (gauss_newton_stats' ``gram``): the batch solver's answers
    #: of few parameters, which computes the tables that ``gram_untrusted`` names again without it
    gram: bool = eqx.field(static=True, default=False)
    #: the answer carries the Jacobian (M, P) of the weighted residuals in theta: fit() of one
    #: table, for the covariance over incidence rings (brdf_fit.fitting._clusters); not for batches, whose
    #: Jacobians would cost memory (B, M, P)
    jacobian: bool = eqx.field(static=True, default=False)


class Metrics(NamedTuple):
    """Scalar diagnostics of one answer (arrays of shape () per table; (B,) for a batch)."""

    #: RMS of the weighted loss residuals
    rms_loss: Any
    #: ``|f - y| / |y|`` over the valid samples
    relative_rms: Any
    #: RMS of ``ln(1 + f cos) - ln(1 + y cos)``
    log_rms: Any
    #: RMS of ``f - y`` (1/sr)
    rms: Any
    #: the lobe's share of the model's signal
    specular_share: Any
    #: samples on the lobe's flanks where it is at least a tenth of the diffuse term
    lobe_samples: Any
    #: samples where the lobe's shape at this m is above e^-4 of its peak, whatever ks is
    lobe_reach: Any
    #: the specular reflectance at normal incidence, ks F(0), largest over the channels
    peak_reflectance: Any
    #: the largest angle between wo and h in the data (degrees)
    max_theta_d_deg: Any


class Diagnosis(NamedTuple):
    """:func:`diagnose` at one ``theta``: the weighted residuals ``r`` (M,), their Jacobian ``jac``
    (M, P) in theta, the model values ``f`` (N, C) and the :class:`Metrics`."""

    r: Any
    jac: Any
    f: Any
    metrics: Metrics


class Answer(NamedTuple):
    """One table's answer (:func:`answer`): the parameters, how the solve ended, the fit's residuals
    and values, its :class:`Metrics` and covariance (:func:`brdf_fit.fitting.gauss_newton_stats`).
    Arrays in a ``NamedTuple``, a PyTree: it leaves the jitted program as it is, with a leading
    batch axis per leaf, and its tree structure pickles with a program of
    :mod:`brdf_fit.fitting._program_cache` (an ``eqx.Module``'s does not: its sentinel for missing
    fields loses its identity in the pickle)."""

    #: the constrained parameters (P,)
    theta: Any
    #: the parameters left free at the end (the active set's and the caller's) (P,)
    free: Any
    #: the solver's :class:`~brdf_fit.fitting.SolverCode` (NONFINITE where theta or the cost is not finite)
    code: Any
    finite: Any
    #: ``1/2 sum r^2``
    cost: Any
    #: weighted loss residuals (N, C)
    residuals: Any
    #: model values (N, C) in 1/sr
    model_values: Any
    metrics: Metrics
    #: the covariance of the kind ``robust`` asks for
    stats: GaussNewtonStats
    #: the Jacobian (M, P) of the weighted residuals in theta (``EngineConfig.jacobian``), else None
    jacobian: Any = None


class StartLog(NamedTuple):
    """The first solve from each start (K,): where it began and ended, its cost (inf where not
    finite) and code, and which starts are real (:func:`starts`)."""

    theta0: Any
    theta: Any
    cost: Any
    code: Any
    real: Any


class TableFit(NamedTuple):
    """What :func:`fit_table` returns for one table: the :class:`Answer`, the solver steps and
    active-set rounds it took, the :class:`StartLog`, and ``capped``: a solve stopped at
    ``step_cap`` (the table is to be solved again with a larger one)."""

    answer: Answer
    steps: Any
    rounds: Any
    starts: StartLog
    capped: Any


def diagnose(
    spec: ModelSpec, theta: jax.Array, data: ProblemData, r_jac: tuple[jax.Array, jax.Array] | None = None
) -> Diagnosis:
    """Residuals, Jacobian d r / d theta, model values and lobe coverage at ``theta``; jit/vmap-able.
    ``r_jac``: :func:`brdf_fit.fitting.residuals_and_jacobian_theta` at ``theta`` when the caller
    has it."""
    geom = data.geom
    r, jac = residuals_and_jacobian_theta(spec, theta, data) if r_jac is None else r_jac
    m, n, kd, ks = spec.split(theta)
    k = spec.k_of(theta)
    a, b = linear_basis(spec, m, n, geom, k)
    f = a[:, None] * kd + b[:, None] * ks
    valid = geom.valid > 0
    tiny = jnp.finfo(a.dtype).tiny

    def flat(x):  # an (N, 1) or (N, C) array as the (N C,) values of f
        return jnp.broadcast_to(x, f.shape).reshape(-1)

    # The values on their flattened form, and each group of sums over them as one reduction
    # (small_linalg.sums): XLA's CPU loops vectorise along the minor axis, and one of size C = 1
    # left the log residuals' log1p a scalar loop; a jnp.sum over the samples goes to YNNPACK
    # with its summand written out first. (Under vmap over 2,048 tables of 64 samples the
    # diagnosis took 8-15 ms so, 2-3 ms now, most of it the residuals and Jacobian.) The sum of
    # the log residuals is the exception: inside that reduction their two log1p made it the
    # program's longest operation (1.5 ms); written out first (a loop of its own, 1.0 ms, which
    # XLA runs beside the covariance's), then summed, the answer's program took 1 ms less.
    valid_m, f_m, y_m = flat(valid[:, None]), f.reshape(-1), data.y.reshape(-1)
    log_r = jnp.where(valid_m, log_difference(f_m, y_m, flat(geom.cos_i[:, None])), 0.0)
    diff = jnp.where(valid_m, f_m - y_m, 0.0)
    y_valid = jnp.where(valid_m, y_m, 0.0)
    spec_part = jnp.abs(b[:, None] * ks)
    diff_part = jnp.abs(a[:, None] * kd)
    rr, dd, yy, s_spec, s_all = sums(
        [r * r, diff * diff, y_valid * y_valid, flat(spec_part), flat(spec_part + diff_part)]
    )
    ll = jnp.sum(log_r * log_r)
    x = beckmann_exponent(geom.tan2_h, m)
    # the lobe above a tenth of the diffuse term in some channel (written out over the channels)
    above = [spec_part[:, c] > 0.1 * diff_part[:, c] for c in range(spec.n_channels)]
    above = functools.reduce(jnp.logical_or, above)
    in_lobe = (x >= 0.05) & (x <= BECKMANN_REACH) & valid & above
    counts = [jnp.asarray(v, dtype=int) for v in (valid, in_lobe, (x <= BECKMANN_REACH) & valid)]
    n_valid, lobe_samples, lobe_reach = sums(counts)
    n_valid = jnp.maximum(n_valid * spec.n_channels, 1)
    cos_d = jnp.clip(jnp.where(valid, geom.o_dot_h, 1.0), 0.0, 1.0)
    metrics = Metrics(
        rms_loss=jnp.sqrt(rr / residual_count(spec, data)),
        relative_rms=jnp.sqrt(dd) / jnp.maximum(jnp.sqrt(yy), tiny),
        log_rms=jnp.sqrt(ll / n_valid),
        rms=jnp.sqrt(dd / n_valid),
        specular_share=s_spec / jnp.maximum(s_all, tiny),
        lobe_samples=lobe_samples,
        lobe_reach=lobe_reach,
        peak_reflectance=jnp.max(ks * spec.fresnel_term(n, jnp.ones((), a.dtype), k)),
        max_theta_d_deg=jnp.degrees(jnp.arccos(jnp.min(cos_d))),
    )
    return Diagnosis(r=r, jac=jac, f=f, metrics=metrics)


def residual_count(spec: ModelSpec, data: ProblemData) -> Any:
    """M, the table's residuals: ``N C`` with N its samples (``data.n_samples``, else the rows)."""
    return (data.y.shape[0] if data.n_samples is None else data.n_samples) * spec.n_channels


def active_set_update(
    theta: Any, jac: Any, r: Any, free: Any, held_user: Any, xp: Any = np, m: Any = None
) -> tuple[Any, Any, Any]:
    """One active-set pass for ``kd, ks >= 0`` (and a conductor's ``k >= 0``, the last entry) at a
    solution (numpy, or jax.numpy inside jit).

    With ``g = J^T r`` the gradient of the cost and ``h = |J_k|^2`` its Gauss-Newton curvature:

    - a free kd/ks is held at 0 when removing it changes the cost by no more than ``1e-6`` of the
      cost (predicted ``-theta_k g_k + theta_k^2 h_k / 2``): the exp transform would otherwise chase
      it towards ``u = -inf`` until ``max_steps``. Such a change is statistically nothing (a
      ``chi^2`` change of ``1e-6 M / 2`` for M residuals).
    - a held-at-0 one is released when ``g_k < 0`` and the predicted decrease ``g^2 / (2 h)`` is not
      negligible, i.e. when the KKT conditions of the bound fail; it restarts at the
      one-dimensional Newton step ``-g / h``.

    ``m``: the table's residuals (:func:`residual_count`; default: those of ``r``), whose number
    scales the floor of both tests. Returns ``(theta, free, changed)``.
    """
    p = theta.shape[-1]
    g = jac.T @ r
    h = xp.sum(jac * jac, axis=0)
    cost = 0.5 * xp.sum(r * r)
    floor = 1e-30 * (r.shape[0] if m is None else m)
    kdks = (xp.arange(p) >= 2) & ~held_user
    removal = -theta * g + 0.5 * theta * theta * h
    bind = free & kdks & (removal <= 1e-6 * cost + floor)
    h_safe = xp.where(h > 0, h, 1.0)
    gain = g * g / (2 * h_safe)
    release = ~free & kdks & (theta == 0) & (g < 0) & (h > 0) & (gain > 1e-9 * cost + floor)
    new_free = (free & ~bind) | release
    new_theta = xp.where(bind, 0.0, xp.where(release, -g / h_safe, theta))
    return new_theta, new_free, xp.any(bind | release)


@jit(static_argnums=0)
def _release_gains(spec: ModelSpec, theta: jax.Array, data: ProblemData, m_values: jax.Array) -> jax.Array:
    cs = slice(2 + spec.n_channels, 2 + 2 * spec.n_channels)

    def gain(m):
        th = theta.at[0].set(m)
        r = residuals_theta(spec, th, data)
        jac = jax.jacfwd(lambda ks: residuals_theta(spec, th.at[cs].set(ks), data))(th[cs])
        g, h = jac.T @ r, jnp.sum(jac * jac, axis=0)
        return jnp.sum(jnp.where((g < 0) & (h > 0), g * g / (2 * jnp.where(h > 0, h, 1.0)), 0.0))

    return jax.lax.map(gain, m_values)


def lobe_release_gain(
    spec: ModelSpec,
    theta: np.ndarray,
    wi: np.ndarray,
    wo: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    m_values: np.ndarray,
) -> tuple[float, float]:
    """``(gain, cost)``: the largest predicted decrease of the cost over lobe widths ``m_values``
    from releasing every ks held at 0, and the cost at ``theta``.

    The active set's release test (:func:`active_set_update`: the one-dimensional Gauss-Newton
    gain ``g^2 / (2 h)`` of each ks with ``g < 0``) at each width in turn; at ks = 0 the residuals
    do not depend on m or n, so every width is the same point of the model. Used only when the
    lobe at the fit's own m reaches no sample, where the test at that width passes for want of
    data.
    """
    dtype = theta.dtype
    data = ProblemData(
        geom=geometry_terms(jnp.asarray(wi, dtype), jnp.asarray(wo, dtype)),
        y=jnp.asarray(y, dtype),
        sqrt_w=jnp.sqrt(jnp.asarray(w, dtype)),
        free=jnp.ones(theta.size, bool),
        theta_fixed=jnp.zeros(theta.size, dtype),
    )
    th = jnp.asarray(theta, dtype)
    r = residuals_theta(spec, th, data)
    gains = _release_gains(spec, th, data, jnp.asarray(m_values, dtype))
    return float(jnp.max(gains)), float(0.5 * jnp.sum(r * r))


def subsample_rows(y: np.ndarray, w: np.ndarray, size: int) -> np.ndarray:
    """Sorted row indices of a deterministic subsample of ``size`` rows with a weight > 0.

    The automatic start only has to land in the basin of the optimum; a few thousand samples
    locate it as well as all of them, as long as they include the specular peak. A quarter of
    the subsample is the brightest rows (largest value over the channels, weighted rows only),
    which hold the peak even when it covers a tiny share of the table; the rest are the remaining
    rows with the smallest keys of a hash of their values, a pseudo-random choice that does not
    depend on the order of the table. Both selections are partitions, O(N) (a sort of 100,000
    rows cost more than the multistart it serves); which of several rows of exactly equal
    brightness at the cut is taken follows their order.
    """
    rows = np.flatnonzero(np.any(w > 0, axis=1))
    if rows.size <= size:
        return rows
    brightness = np.max(np.where(w > 0, y, -np.inf), axis=1)[rows]  # no copy of y[rows]
    n_bright = size // 4
    part = np.argpartition(-brightness, n_bright - 1) if n_bright > 0 else np.arange(rows.size)
    bright, rest = rows[part[:n_bright]], rows[part[n_bright:]]
    key = _value_hash(y[rest])
    picked = rest[np.argpartition(key, size - n_bright - 1)[: size - n_bright]]
    return np.sort(np.concatenate([bright, picked]))


def _value_hash(values: np.ndarray) -> np.ndarray:
    """A 64-bit hash per row of float values (splitmix64 finaliser over the channels' bits;
    Steele, Lea & Flood 2014, "Fast splittable pseudorandom number generators", OOPSLA)."""
    bits = np.ascontiguousarray(values, dtype=np.float64).reshape(values.shape[0], -1).view(np.uint64)
    h = np.zeros(bits.shape[0], np.uint64)
    with np.errstate(over="ignore"):
        for c in range(bits.shape[1]):
            z = (h ^ bits[:, c]) + np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = z ^ (z >> np.uint64(31))
    return h


def with_masks(data: ProblemData, free: Any, fixed: Any) -> ProblemData:
    """``data`` with other held-parameter masks (shape (P,) or (K, P))."""
    dtype = data.y.dtype
    return eqx.tree_at(
        lambda x: (x.free, x.theta_fixed), data, (jnp.asarray(free), jnp.asarray(fixed, dtype=dtype))
    )


def _solver_one(
    cfg: EngineConfig, step_cap: jax.Array
) -> Callable[[jax.Array, ProblemData], tuple[jax.Array, ...]]:
    """``solve(u0 (P,), data) -> (u, code, steps, cost)`` for one start, pure and vmap-able.
    ``step_cap`` (traced): the default solver's :attr:`~brdf_fit.fitting._lm.FusedLevenbergMarquardt.step_cap`
    (the others stop at ``cfg.max_steps`` only)."""
    fn = ResidualFn(cfg.spec)
    if cfg.solver == "jaxopt-lm":
        from brdf_fit.fitting._solvers import jaxopt_solve_one

        return functools.partial(jaxopt_solve_one, fn, max_steps=cfg.max_steps, xtol=cfg.rtol, gtol=cfg.atol)
    if cfg.solver == "lm":
        from brdf_fit.fitting._lm import fused_lm

        solver = fused_lm(cfg.spec, cfg.rtol, cfg.atol, step_cap)
    else:
        solver = make_optx_solver(cfg.solver, cfg.rtol, cfg.atol, cfg.spec)
    return lambda u0, data: optx_solve_one(solver, fn, u0, data, cfg.max_steps)


def _solve_from(solve, base: ProblemData, theta: jax.Array, free: jax.Array, lower: float = N_LOWER):
    """Solve from ``theta`` with ``free`` (held entries at their value); in theta space. ``lower``:
    the bound of n (:attr:`~brdf_fit.fitting.ModelSpec.n_lower`)."""
    fixed = jnp.where(free, 0.0, theta)
    data = eqx.tree_at(lambda d: (d.free, d.theta_fixed), base, (free, fixed))
    u, code, steps, cost = solve(to_unconstrained(theta, free, xp=jnp, lower=lower), data)
    return to_constrained(u, free, fixed, xp=jnp, lower=lower), code, steps, cost


#: Costs of two starts' answers within this relative difference are a tie (the solvers agree on
#: a final cost to about 1e-9 of it): the earlier start, the better grid point, is kept.
COST_TIE = 1e-10


def best_start(code: jax.Array, cost: jax.Array, real: jax.Array) -> jax.Array:
    """Index of the best start: converged ones first, then the lowest cost, and among costs that
    tie to :data:`COST_TIE` the first by position.

    Without the tie a flat direction would pick its answer by rounding: two starts reaching the
    same minimum cost on either side of an undetermined n (1.52 and 169, costs 5e-13 apart) swap
    their order with the order of a sum over the samples.
    """
    ok = (code == SUCCESS) & real
    key = jnp.where(real & jnp.isfinite(cost), cost, jnp.inf)
    pool = jnp.where(jnp.any(ok), ok, real)
    least = jnp.min(jnp.where(pool, key, jnp.inf))
    near = pool & (key <= least + COST_TIE * jnp.abs(jnp.where(jnp.isfinite(least), least, 0.0)))
    return jnp.argmax(near)  # the first that ties (0 when none is real)


def problems(
    cfg: EngineConfig, wi, wo, y, w, free_user, fixed_vals, rows, n_samples=None
) -> tuple[ProblemData, ProblemData]:
    """The problem data of all rows (the first ``n_samples`` the table's, when given:
    :mod:`brdf_fit.fitting._buckets`), and of the rows the starts are found on."""
    base = ProblemData(
        geom=geometry_terms(wi, wo),
        y=y,
        sqrt_w=jnp.sqrt(w),
        free=free_user,
        theta_fixed=fixed_vals,
        n_samples=n_samples,
    )
    if not cfg.subsample:
        return base, base
    sub = ProblemData(
        geom=geometry_terms(wi[rows], wo[rows]),
        y=y[rows],
        sqrt_w=jnp.sqrt(w[rows]),
        free=free_user,
        theta_fixed=fixed_vals,
    )
    return base, sub


def starts(
    cfg: EngineConfig, base_starts: ProblemData, m_grid: jax.Array, n_grid: jax.Array, theta_init: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(theta0 (K, P), free0 (K, P), real (K,))``: the starts, the parameters each lets vary, and
    which are real (a grid point with a finite score, or the caller's start).

    With the automatic start (``cfg.grid``) a ``theta_init`` whose first row has ``m > 0`` is a
    start of the caller's in place of the grid's, in the same program: :func:`brdf_fit.fit`
    refits a table without each of its rings from the table's own answer, for the jackknife. The
    K starts are then copies of it, the first of them real (the copies take the same steps, so
    that they cost no waiting under ``vmap``); ``theta_init`` of zeros asks for the grid."""
    spec, p = cfg.spec, cfg.spec.size
    free_user, fixed_vals = base_starts.free, base_starts.theta_fixed
    if cfg.grid:
        w_lin = linear_weights(spec.loss, base_starts.y, base_starts.geom.cos_i) * base_starts.sqrt_w
        grid_cost, grid_theta = grid_scan(spec, base_starts, w_lin, m_grid, n_grid)
        grid_cost = distinct_grid(grid_cost, free_user, n_grid)
        idx = select_starts_jax(grid_cost, cfg.k_starts)
        theta0 = grid_theta.reshape(-1, p)[idx]
        real = jnp.isfinite(grid_cost.reshape(-1)[idx])
        given = theta_init[0, 0] > 0
        mine = jnp.broadcast_to(jnp.where(free_user, theta_init[0], fixed_vals), theta0.shape)
        theta0 = jnp.where(given, mine, theta0)
        real = jnp.where(given, jnp.arange(real.shape[0]) == 0, real)
    else:
        theta0 = jnp.where(free_user, theta_init, fixed_vals)
        real = jnp.ones(theta0.shape[0], bool)
    # a kd or ks that the closed-form solve put at 0 starts held at the bound
    free0 = free_user[None, :] & ~((theta0 == 0) & (jnp.arange(p) >= 2))
    return theta0, free0, real


def active_set_step(cfg: EngineConfig, base: ProblemData, theta: jax.Array, free: jax.Array):
    """``(theta, free, changed)`` after one hold / release pass at ``theta`` (no change if not finite)."""
    finite = jnp.all(jnp.isfinite(theta))
    r, jac = residuals_and_jacobian_theta(cfg.spec, _safe(theta), base)
    m = residual_count(cfg.spec, base)
    theta1, free1, changed = active_set_update(theta, jac, r, free, ~base.free, xp=jnp, m=m)
    return theta1, free1, changed & finite


def _safe(theta: jax.Array) -> jax.Array:
    """``theta`` with non-finite entries replaced by a point of the domain (m = kd = ks = 1, n = 2)."""
    return jnp.where(jnp.isfinite(theta), theta, 1.0 + (jnp.arange(theta.shape[-1]) == 1))


def answer(
    cfg: EngineConfig,
    base: ProblemData,
    theta: jax.Array,
    free: jax.Array,
    code: jax.Array,
    robust: jax.Array,
    dg: Diagnosis | None = None,
) -> Answer:
    """Residuals, model values, metrics and covariance (``robust``: True for the sandwich, False for
    ``s^2 (J^T J)^-1``) at ``theta``; ``dg``: :func:`diagnose` at ``theta`` when the caller has it."""
    finite = jnp.all(jnp.isfinite(theta))
    if dg is None:
        dg = diagnose(cfg.spec, _safe(theta), base)
    r = dg.r
    cost = 0.5 * jnp.sum(r * r)
    stats = gauss_newton_stats(
        jnp.nan_to_num(dg.jac), jnp.nan_to_num(r), free, robust, cfg.lapack, gram=cfg.gram
    )
    return Answer(
        theta=theta,
        free=free,
        code=jnp.where(finite & jnp.isfinite(cost), code, NONFINITE),
        finite=finite & jnp.isfinite(cost),
        cost=cost,
        residuals=r.reshape(base.y.shape),
        model_values=dg.f,
        metrics=dg.metrics,
        stats=stats,
        jacobian=jnp.nan_to_num(dg.jac) if cfg.jacobian else None,
    )


def _rounds(
    cfg: EngineConfig, solve, base: ProblemData, theta_k: jax.Array, free_k: jax.Array, real: jax.Array
):
    """Solve from K starts and keep the best; then hold / release the bounds and re-solve (from K
    copies of the new start) up to ``cfg.rounds`` times. One ``while_loop`` whose body holds the
    one solver of the program, traced once (two solvers would double the compile time).

    Returns ``(theta, free, code, steps, rounds, dg, log, capped)``: ``dg`` is
    :func:`diagnose` at ``theta``, ``log`` the first solve's (theta, code, cost) per start,
    ``capped`` whether any solve stopped at its step limit.
    The loop carries the residuals and Jacobian of each round's answer (what the active set
    needs); the metrics of :func:`diagnose` are computed once, at the last.
    """
    spec, k = cfg.spec, theta_k.shape[0]

    def iteration(theta_k, free_k, real_k):
        th, code, steps, cost = jax.vmap(lambda t, f: _solve_from(solve, base, t, f, spec.n_lower))(
            theta_k, free_k
        )
        best = best_start(code, cost, real_k)
        theta, free = th[best], free_k[best]
        rj = residuals_and_jacobian_theta(spec, _safe(theta), base)
        m = residual_count(spec, base)
        theta1, free1, changed = active_set_update(theta, rj[1], rj[0], free, ~base.free, xp=jnp, m=m)
        finite = jnp.all(jnp.isfinite(theta))
        steps = jnp.sum(jnp.where(real_k, steps, 0))
        code = code.astype(jnp.int32)
        capped = jnp.any((code == MAX_STEPS) & real_k)
        out = (th, code, cost), theta, free, code[best], steps, rj, theta1, free1, changed & finite, finite
        return *out, capped

    # the carry's first values (overwritten by the first iteration; shapes only, no second trace of
    # the solver: tracing optimistix is a good part of the compile time)
    int0 = jnp.zeros((), jnp.int32)
    dg0 = jax.tree_util.tree_map(
        lambda x: jnp.zeros(x.shape, x.dtype),
        jax.eval_shape(lambda t: residuals_and_jacobian_theta(spec, t, base), theta_k[0]),
    )
    log0 = (jnp.zeros_like(theta_k), jnp.zeros(k, jnp.int32), jnp.zeros(k, theta_k.dtype))
    init = (int0, theta_k, free_k, real, int0, theta_k[0], free_k[0], int0, dg0, jnp.array(True), log0, int0)
    init = (*init, jnp.array(False))

    def more(st):
        i, changed = st[0], st[9]
        return (i == 0) | (changed & (i <= cfg.rounds))

    def body(st):
        i, theta_k, free_k, real_k, steps, _, _, _, _, _, log, rounds, capped = st
        log1, theta, free, code, s, dg, theta1, free1, changed, finite, cap = iteration(
            theta_k, free_k, real_k
        )
        log = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), log1, log)
        counted = (i < cfg.rounds) & finite  # the pass after the last re-solve is not a round
        copies = (jnp.broadcast_to(theta1, (k, theta1.size)), jnp.broadcast_to(free1, (k, free1.size)))
        real_next = jnp.arange(k) == 0  # the copies count once
        return (
            i + 1,
            *copies,
            real_next,
            steps + s.astype(jnp.int32),
            theta,
            free,
            code,
            dg,
            changed & (i < cfg.rounds),
            log,
            rounds + counted.astype(jnp.int32),
            capped | cap,
        )

    st = jax.lax.while_loop(more, body, init)
    _, _, _, _, steps, theta, free, code, rj, _, log, rounds, capped = st
    return theta, free, code, steps, rounds, diagnose(spec, _safe(theta), base, rj), log, capped


def fit_table(
    cfg: EngineConfig,
    wi: jax.Array,
    wo: jax.Array,
    y: jax.Array,
    w: jax.Array,
    free_user: jax.Array,
    fixed_vals: jax.Array,
    m_grid: jax.Array,
    n_grid: jax.Array,
    theta_init: jax.Array,
    rows: jax.Array,
    robust: jax.Array,
    step_cap: jax.Array,
    n_samples: jax.Array | None = None,
) -> TableFit:
    """The fit of one table (pure; ``vmap`` over ``y, w, theta_init, rows`` for a batch).

    Parameters
    ----------
    cfg : EngineConfig
    wi, wo : (N, 3)
        Directions (unit vectors, z the normal).
    y, w : (N, C)
        Values in 1/sr and weights (0 leaves a value out).
    free_user, fixed_vals : (P,)
        The parameters the caller lets vary, and the values of the others.
    m_grid, n_grid : (Nm,), (Nn,)
        The init grid (used when ``cfg.grid``); for a conductor ``n_grid`` is (Nn, 2), (n, k) pairs
        (:mod:`brdf_fit.fitting`).
    theta_init : (K, P)
        The starts when not ``cfg.grid`` (ignored otherwise).
    rows : (S,) int
        The subsample of ``cfg.subsample`` (ignored otherwise).
    robust : () bool
        The covariance: the sandwich (True) or ``s^2 (J^T J)^-1``, data so that one program
        serves both.
    step_cap : () int
        Steps per solve of the default solver (at most ``cfg.max_steps``; data, as ``robust``).
    n_samples : () int, optional
        The table's samples, the first rows of ``wi, wo, y, w``, when rows of weight 0 below the
        horizon pad it to a bucket's size (:mod:`brdf_fit.fitting._buckets`; data, so that one
        program serves every table of the bucket). Default: every row.

    Returns
    -------
    TableFit
        The :class:`Answer`, ``steps`` and ``rounds``, the :class:`StartLog`, and ``capped``.
    """
    solve = _solver_one(cfg, step_cap)
    base, base_starts = problems(cfg, wi, wo, y, w, free_user, fixed_vals, rows, n_samples)
    theta0, free0, real = starts(cfg, base_starts, m_grid, n_grid, theta_init)
    if cfg.subsample:
        # the multistart on the subsample; its best start, solved on every row, enters the rounds
        th, code_k, steps_k, cost_k = jax.vmap(
            lambda t, f: _solve_from(solve, base_starts, t, f, cfg.spec.n_lower)
        )(theta0, free0)
        best = best_start(code_k, cost_k, real)
        start = jnp.where(jnp.all(jnp.isfinite(th[best])), th[best], theta0[best])
        theta, free, code, steps, rounds, dg, _, capped = _rounds(
            cfg, solve, base, start[None], free0[best][None], jnp.ones(1, bool)
        )
        steps = steps + jnp.sum(jnp.where(real, steps_k, 0)).astype(jnp.int32)
        capped = capped | jnp.any((code_k == MAX_STEPS) & real)
        log = (th, code_k, cost_k)
    else:
        theta, free, code, steps, rounds, dg, log, capped = _rounds(cfg, solve, base, theta0, free0, real)
    th, code_k, cost_k = log
    log = StartLog(
        theta0=theta0, theta=th, cost=jnp.where(jnp.isfinite(cost_k), cost_k, jnp.inf), code=code_k, real=real
    )
    return TableFit(
        answer=answer(cfg, base, theta, free, code, robust, dg),
        steps=steps,
        rounds=rounds,
        starts=log,
        capped=capped,
    )


def _batched(cfg: EngineConfig) -> Callable[..., TableFit]:
    """:func:`fit_table` over a batch: ``y, w (B, N, C), theta_init (B, K, P), rows (B, S)``; the
    directions, masks, grid, ``robust``, ``step_cap`` and ``n_samples`` are shared."""

    def run(
        wi, wo, y, w, free_user, fixed_vals, m_grid, n_grid, theta_init, rows, robust, step_cap, n_samples
    ):
        def one(y1, w1, t1, r1):
            return fit_table(
                cfg,
                wi,
                wo,
                y1,
                w1,
                free_user,
                fixed_vals,
                m_grid,
                n_grid,
                t1,
                r1,
                robust,
                step_cap,
                n_samples,
            )

        if y.shape[0] == 1:
            # fit() of one table: no batch axis to trace through (vmap's rule for a while_loop
            # traces its body again until the batched carries settle, and the rounds' loop holds
            # the solver's: a batch of one traced with vmap took twice as long)
            return jax.tree_util.tree_map(lambda x: x[None], one(y[0], w[0], theta_init[0], rows[0]))
        return jax.vmap(one)(y, w, theta_init, rows)

    return run


@functools.lru_cache(maxsize=32)
def compiled(cfg: EngineConfig) -> Callable[..., TableFit]:
    """The jitted batch program of ``cfg`` (cached per configuration; jit caches per shape and
    device: :func:`brdf_fit.fit_batch` runs it on each device's share of the tables), compiled
    with the fit programs' options (:data:`brdf_fit._compiler.PROGRAM_OPTIONS`)."""
    return jit(_batched(cfg))


def run_batch(cfg: EngineConfig, *arrays: jax.Array) -> TableFit:
    """Run the compiled batch program (through :mod:`brdf_fit.fitting` when that is on)."""
    from brdf_fit.fitting import _program_cache as program_cache

    if program_cache.enabled():
        key = f"{cfg.solver}|{cfg.rtol!r}|{cfg.atol!r}|{cfg.k_starts}|{cfg.max_steps}|"
        key += f"{cfg.grid}|{cfg.subsample}|{cfg.rounds}|{cfg.lapack}|{cfg.gram}|{cfg.jacobian}"
        return program_cache.call("engine", key, lambda spec, *a: _batched(cfg)(*a), cfg.spec, *arrays)
    return compiled(cfg)(*arrays)
