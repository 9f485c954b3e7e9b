"""``fit()``: least-squares Cook-Torrance fits of a BRDF table, and their :class:`FitResult`.

A fit is :mod:`brdf_fit.fitting`'s pipeline for a batch of one table -- the loss residuals of
:mod:`brdf_fit.fitting` on the unconstrained parameters of :mod:`brdf_fit.fitting`, starts from
the init grid of :mod:`brdf_fit.fitting`, the multistart solve, the active set for ``kd, ks >= 0``
and the covariance -- compiled once per configuration and bucket of table sizes
(:mod:`brdf_fit.fitting._buckets`), the program :func:`brdf_fit.fit_batch` runs for many. On a
table of more than twice :data:`brdf_fit.fitting._engine.SUBSAMPLE_SIZE` samples the init grid
and the multistart work on a subsample (:func:`~brdf_fit.fitting._engine.subsample_rows`) and the
best start is then solved on all samples.
This module checks the input and presents the answer: a status that says whether it can be used,
and named warnings (:mod:`brdf_fit.fitting`).

SciPy's solvers cannot run inside jit: they solve on the host from the engine's starts, for
comparison (:func:`_host_solves`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import jit
from brdf_fit._errors import BRDFFitError
from brdf_fit._progress import progress_bar
from brdf_fit.fitting import _engine as engine
from brdf_fit.fitting._bound_intervals import BoundProblem, bound_intervals
from brdf_fit.fitting._buckets import bucket_size, bucketed, pad_samples
from brdf_fit.fitting._covariance import ILL_CONDITIONED, GaussNewtonStats
from brdf_fit.fitting._inputs import (
    check_starts_and_values,
    held_parameters,
    init_vector,
    nonpositive_summary,
    prepare_table,
    table_colour_space,
)
from brdf_fit.fitting._inputs import parse_fixed as _parse_fixed  # noqa: F401 (the posterior sampler's import)
from brdf_fit.fitting._misfit import check_misfit
from brdf_fit.fitting._options import MODELS, FitOptions
from brdf_fit.fitting._parameters import (
    parameter_names,
    to_constrained,
    to_unconstrained,
    vector_size,
    vector_to_params,
)
from brdf_fit.fitting._problem import ModelSpec
from brdf_fit.fitting._result import FitResult, fit_status, unseen_lobe
from brdf_fit.fitting._solvers import solve
from brdf_fit.fitting._warnings import FitWarning, identifiability_warnings, resolution_check
from brdf_fit.physics import CookTorrance

__all__ = ["MODELS", "FitOptions", "FitResult", "FitSetup", "fit", "prepare_table"]


def fit(
    table: Any,
    model: str | None = None,
    *,
    options: FitOptions | None = None,
    init: Any = "auto",
    weights: Any = None,
    progress: bool = False,
    step_cap: int | None = None,
    **fields: Any,
) -> FitResult:
    """Fit the Cook-Torrance model to a BRDF table by nonlinear least squares.

    Parameters
    ----------
    table : data_loaders.BRDFTable or similar
        Anything with ``wi, wo`` (N, 3), ``values`` (N, C) in 1/sr, ``channels`` and optionally
        ``weights``.
    model : {"cook-torrance", "lambert"}, optional
        The model of :class:`~brdf_fit.FitOptions` (``"lambert"`` fits ``kd / pi`` alone, the
        baseline); given here, it replaces that of ``options``.
    options : FitOptions, optional
        How the fit is done: the model variant (``fresnel``, ``coated``), ``loss``, ``solver``,
        held parameters (``fixed``), the init grid (``n_starts``, default 3 here, ``m_grid``,
        ``n_grid``), ``max_steps``, ``rtol``, ``atol`` and ``covariance``; see
        :class:`~brdf_fit.FitOptions` for each (default ``FitOptions()``).
    **fields
        Fields of :class:`~brdf_fit.FitOptions` that replace those of ``options``:
        ``fit(table, loss="l2", fixed={"n": 1.5})``. ``fixed={"ks": 1.0}`` is a physical
        dielectric (``brdf-fit fit --physical``, for data where n and ks trade off), and
        ``{"n": 1.49}`` holds n at a known index (ks fitted).
    init : "auto", CookTorrance or dict
        ``"auto"``: the grid scan of :mod:`brdf_fit.fitting` and ``n_starts`` starts; otherwise one
        start from the given parameters (``{"m", "n", "kd", "ks"}``, and ``"k"`` for a conductor).
    weights : array (N,) or (N, C), optional
        Non-negative weights of the squared residuals (default: the table's, else 1).
    progress : bool
        Show a progress bar on stderr (it appears only when the fit takes more than 2 s).
    step_cap : int, optional
        Stop each solve of the default solver (``"lm"``) after this many steps (1 to ``max_steps``;
        other solvers ignore it). The cap is data of the compiled program, not part of it: fits
        with several caps share one compilation, which is how
        :mod:`brdf_fit.reports` measures error against run time on a table. A solve it
        stops gives the status ``max_steps``.

    Works in float64 when ``jax_enable_x64`` is on, else in float32.

    Returns
    -------
    FitResult
        ``result.ok`` is True only for ``status == "converged"``; read ``result.warnings`` too.
        Parameters held at the bound 0 by the active set have no standard error and a one-sided
        95 % interval ``result.bound_intervals`` (:func:`brdf_fit.fitting.bound_intervals`);
        measured values <= 0 are counted in ``result.nonpositive_values``
        (:func:`brdf_fit.fitting.nonpositive_summary`). ``result.options`` is the
        :class:`~brdf_fit.FitOptions` it was made with.

    Examples
    --------
    >>> import brdf_fit as bf, data_loaders
    >>> wi, wo = data_loaders.synthetic.cornell_geometry()
    >>> truth = bf.CookTorrance(m=0.2, kd=0.3, ks=0.5, n=1.5)
    >>> table = data_loaders.synthetic.measure(truth, wi, wo, ["Y"])
    >>> result = bf.fit(table)
    >>> result.status, round(float(result.params.m), 6)
    ('converged', 0.2)
    """
    t_start = time.perf_counter()
    if model is not None:
        fields["model"] = model
    opts = FitOptions.resolve(options, "fit", **fields)
    model, loss, solver, fresnel = opts.model, opts.loss, opts.solver, opts.fresnel
    covariance, max_steps = opts.covariance, opts.max_steps
    cap = int(max_steps) if step_cap is None else int(step_cap)
    if isinstance(step_cap, bool) or not 1 <= cap <= int(max_steps):
        raise BRDFFitError(
            f"fit: step_cap must be an integer from 1 to max_steps = {max_steps}, got {step_cap!r}"
        )
    wi, wo, y, w, channels = prepare_table(table, weights)
    n, c = y.shape
    p = vector_size(c, fresnel)
    names = parameter_names(c, channels, fresnel)
    dtype = np.dtype(jnp.result_type(float))
    rtol, atol = opts.tolerances(dtype)
    held_user, fixed_vals = held_parameters(opts.fixed_mapping(), channels, model, fresnel)
    free_user = ~held_user
    spec = ModelSpec(n_channels=c, fresnel=fresnel, coated=opts.coated, loss=loss)

    auto = isinstance(init, str) and init == "auto"
    if not auto and not isinstance(init, CookTorrance | Mapping):
        raise BRDFFitError(f"fit: init must be 'auto', a CookTorrance or a dict, got {init!r}")
    # The grid keeps its shape when m or n is held (grid_scan substitutes the held value), so
    # that one compiled program serves every choice of fixed parameters.
    mg, ng = opts.grids(dtype)
    k_starts = check_starts_and_values(
        opts.starts("fit"), mg.size * len(ng), int(np.sum(w > 0)), int(free_user.sum())
    )
    bar = progress_bar(progress, total=2, desc="fit", unit="stage")

    if auto:
        theta_init = np.zeros((1, p), dtype)
    else:
        theta_init = init_vector(init, c, fresnel)[None, :]
        theta_init[0, held_user] = fixed_vals[held_user]
        if not np.all(np.isfinite(theta_init)) or theta_init[0, 0] <= 0 or np.any(theta_init[0, 2:] < 0):
            raise BRDFFitError(f"fit: init {theta_init[0].tolist()} is out of range (m > 0, kd, ks >= 0)")
        if free_user[1] and theta_init[0, 1] <= spec.n_lower:
            raise BRDFFitError(
                f"fit: init n = {theta_init[0, 1]:g} must be > {spec.n_lower:g} when n is fitted"
            )
    subsample = auto and n > 2 * engine.SUBSAMPLE_SIZE
    rows = engine.subsample_rows(y, w, engine.SUBSAMPLE_SIZE) if subsample else np.zeros(1, int)
    rings = covariance in ("auto", "rings") and model == "cook-torrance"
    cfg = engine.EngineConfig(
        spec=spec,
        solver=solver,
        rtol=rtol,
        atol=atol,
        k_starts=k_starts if auto else 1,
        max_steps=engine.loop_steps(solver, int(max_steps)),
        grid=auto,
        subsample=subsample,
        lapack=subsample,  # a small table: a program without LAPACK starts faster (EngineConfig.lapack)
        # for every covariance and model: one program serves them all (the answer's covariance
        # needs the Jacobian anyway; only the rings' use it after)
        jacobian=True,
    )
    # the program of the table's bucket (one for every table of about its size), the table
    # followed by rows that weigh nothing (brdf_fit.fitting._buckets)
    size = bucket_size(n) if bucketed(solver, loss) else n
    wi_b, wo_b, y_b, w_b = pad_samples(size, wi, wo, y, w)
    # NumPy arrays handed over with device_put: jnp.asarray of a NumPy array compiles a small
    # program per shape and dtype (10-20 ms each in a fresh process, a good part of the CLI's run)
    arrays = jax.device_put(
        (
            np.asarray(wi_b, dtype),
            np.asarray(wo_b, dtype),
            np.asarray(y_b[None], dtype),
            np.asarray(w_b[None], dtype),
            np.asarray(free_user, bool),
            np.asarray(fixed_vals, dtype),
            np.asarray(mg, dtype),
            np.asarray(ng, dtype),
            np.asarray(theta_init[None], dtype),
            np.asarray(rows[None]),
            np.asarray(opts.engine_covariance == "robust"),
            np.asarray(cap, np.int32),
            np.asarray(n, np.int32),
        )
    )

    def solve(weights: np.ndarray, start: np.ndarray | None = None) -> engine.TableFit:
        # One compiled program per bucket, which the CLI's program cache serves to the next
        # process. (fit_batch's lockstep programs, run as a batch of one, would give a table the
        # answer it gets in a batch bit for bit, but they are seven programs and a dozen calls:
        # measured, the CLI's warm run took twice as long.) ``start``: a theta (P,) to start from
        # instead of the automatic start or the caller's (engine.starts).
        again = list(arrays)
        again[3] = jax.device_put(np.asarray(pad_samples(size, wi, wo, y, weights)[3][None], dtype))
        if start is not None:
            again[8] = jax.device_put(np.asarray(start, dtype).reshape(1, 1, -1))
        return engine.run_batch(cfg, *again) if solver in engine.ENGINE_SOLVERS else _host_solves(cfg, *again)

    out = jax.tree_util.tree_map(lambda v: np.asarray(v)[0], jax.block_until_ready(solve(w)))
    out = out._replace(answer=_table_rows(out.answer, n))
    bar.update(1)
    real = out.starts.real
    if not real.any():
        raise BRDFFitError(
            "fit: the model is not finite at any point of the init grid; check the data and the fixed values"
        )
    setup = FitSetup(
        spec=spec,
        model=model,
        solver=solver,
        covariance=opts.engine_covariance,
        channels=tuple(channels),
        names=tuple(names),
        held_user=held_user,
        max_steps=cap if solver == "lm" else int(max_steps),  # the steps the status message names
        dtype=dtype,
        table=(wi, wo, y, w),
        m_grid=mg,
    )
    result = _present(out, setup)
    if rings and result.params is not None:
        theta_hat = np.asarray(out.answer.theta, dtype)

        def refit(weights: np.ndarray) -> np.ndarray:
            # the same compiled program with other weights (data), no compilation; from the table's
            # answer, so that each refit finds the optimum near it that dropping a ring moves
            o = solve(weights, theta_hat)
            theta_g = np.asarray(o.answer.theta, float)[0]
            return theta_g if bool(np.asarray(o.answer.finite)[0]) else np.full_like(theta_g, np.nan)

        result = _with_ring_covariance(result, out.answer, covariance, setup, refit)
    if subsample:  # the starts' costs are on these rows
        result.extra["subsample_rows"] = int(rows.size)
    result = resolution_check(result, table)  # m_unresolved by the instrument's stated aperture
    result = check_misfit(result, wi, wo, y, w)  # diffuse_misfit: the diffuse region's colour
    bar.update(bar.total - bar.n)
    bar.close()
    return replace(
        result,
        options=opts,
        colour_space=table_colour_space(table, channels),
        wall_time=time.perf_counter() - t_start,
    )


@dataclass(frozen=True, eq=False)
class FitSetup:
    """What :func:`fit` (and :func:`brdf_fit.fit_batch`) knows of a table and its options before the
    engine runs, and what it needs besides the engine's answer to make the :class:`FitResult` (one
    table; ``values, weights`` (B, N, C) in ``table`` for a batch)."""

    spec: ModelSpec
    #: :data:`MODELS`
    model: str
    solver: str
    #: the engine's covariance, ``"robust"`` or ``"gauss-newton"`` (:attr:`FitOptions.engine_covariance`)
    covariance: str
    channels: tuple[str, ...]
    #: the parameters' names (P,)
    names: tuple[str, ...]
    #: the parameters the caller holds (P,)
    held_user: np.ndarray
    #: the steps a ``max_steps`` status names
    max_steps: int
    #: the dtype the engine ran in
    dtype: Any
    #: ``(wi, wo, values, weights)`` as the engine was given them
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    #: the init grid's lobe widths
    m_grid: np.ndarray


def _present(out: engine.TableFit, setup: FitSetup) -> FitResult:
    """The :class:`FitResult` of one table's engine output: status, warnings, the starts' log, the
    one-sided intervals of the parameters held at a bound and the count of values <= 0."""
    a, spec, names, dtype = out.answer, setup.spec, list(setup.names), setup.dtype
    c = len(setup.channels)
    held_user = setup.held_user
    free_user = ~held_user
    theta, free = a.theta.astype(float), a.free.astype(bool)
    bound = free_user & ~free
    finite = bool(a.finite)
    cond = float(a.stats.condition_number)
    cook_torrance = setup.model == "cook-torrance"
    warnings = []
    if finite and cook_torrance:
        warnings = _identifiability(a, theta, names, c, free_user, bound, a.stats, spec.fresnel)
    wi, wo, y, w = setup.table
    widths = setup.m_grid if free_user[0] else theta[:1]
    dead = cook_torrance and unseen_lobe(
        bound[2 + c : 2 + 2 * c],
        int(a.metrics.lobe_reach),
        float(a.metrics.peak_reflectance),
        lambda: engine.lobe_release_gain(spec, np.asarray(theta, dtype), wi, wo, y, w, widths),
        int(np.sum(w > 0)),
    )
    status, message = fit_status(int(a.code), finite, cond, ILL_CONDITIONED, setup.max_steps, dead)
    p = theta.size
    safe_theta = theta if finite else np.where(np.isfinite(theta), theta, 1.0 + (np.arange(p) == 1))  # n = 2
    params = (
        vector_to_params(np.asarray(safe_theta, dtype), c, fresnel=spec.fresnel, coated=spec.coated)
        if finite
        else None
    )
    log = out.starts
    start_log = tuple(
        {
            "theta0": log.theta0[k].tolist(),
            "theta": log.theta[k].tolist(),
            "cost": float(log.cost[k]),
            "code": int(log.code[k]),
        }
        for k in np.flatnonzero(log.real)
    )
    intervals = (
        bound_intervals(BoundProblem(spec, setup.table, theta, free, bound, setup.covariance, dtype), names)
        if finite
        else {}
    )
    # a held-at-bound parameter has no standard error (its estimate sits on the boundary, where the
    # Wald interval does not apply): NaN here, its one-sided interval in ``bound_intervals``
    stderr = np.where(bound, np.nan, a.stats.stderr.astype(float))
    m = a.metrics
    return FitResult(
        params=params,
        status=status,
        message=message,
        cost=float(a.cost),
        residuals=a.residuals.astype(float),
        model_values=a.model_values.astype(float),
        metrics={k: float(getattr(m, k)) for k in ("rms_loss", "relative_rms", "log_rms", "rms")},
        covariance=a.stats.covariance.astype(float),
        covariance_kind=setup.covariance,
        correlation=a.stats.correlation.astype(float),
        stderr_vector=stderr,
        condition_number=cond,
        warnings=tuple(warnings),
        steps=int(out.steps),
        wall_time=0.0,
        loss=spec.loss,
        solver=setup.solver,
        model=setup.model,
        channels=setup.channels,
        parameter_names=setup.names,
        free=free,
        held={names[i]: ("fixed" if held_user[i] else "bound") for i in np.flatnonzero(~free)},
        theta=theta,
        starts=start_log,
        active_set_rounds=int(out.rounds),
        n_samples=y.shape[0],
        bound_intervals=intervals,
        nonpositive_values=nonpositive_summary(
            spec, wi, wo, y, w, a.residuals.astype(float), float(a.cost), list(setup.channels)
        ),
    )


def _identifiability(
    a: engine.Answer,
    theta: np.ndarray,
    names: list[str],
    c: int,
    free_user: np.ndarray,
    bound: np.ndarray,
    stats: GaussNewtonStats,
    fresnel: str,
) -> list:
    """:func:`brdf_fit.fitting.identifiability_warnings` of one engine answer under ``stats``."""
    return identifiability_warnings(
        theta=theta,
        names=names,
        n_channels=c,
        free=free_user,
        bound=bound,
        stats=stats,
        fresnel=fresnel,
        specular_share=float(a.metrics.specular_share),
        lobe_samples=int(a.metrics.lobe_samples),
        max_theta_d_deg=float(a.metrics.max_theta_d_deg),
    )


def _with_ring_covariance(
    result: FitResult,
    out: engine.Answer,
    requested: str,
    setup: FitSetup,
    refit: Any,
) -> FitResult:
    """The fit's covariance over its incidence angles (:func:`brdf_fit.fitting.misfit_covariance`)
    in place of the per-sample sandwich: for ``requested == "rings"``, or ``"auto"`` where the
    residual-structure test says the misfit makes the scatter (then with the warning
    ``residuals_structured``). The identifiability warnings are those of the new covariance.
    ``refit(weights (N, C)) -> theta (P,)`` (NaN where it failed) fits the table again with other
    weights: once without each ring, for the jackknife, from the fit's answer (each delete-one
    estimate is the optimum near it that dropping the ring moves, and takes a few steps where a
    multistart from the grid took the whole fit's).

    Where the per-sample sandwich stays, ``result.extra["residual_structure"]`` records the test."""
    from brdf_fit.fitting._clusters import (
        MIN_RINGS,
        MISFIT_VARIANCE_RATIO,
        STRUCTURE_Z,
        exact_fit,
        incidence_clusters,
        misfit_covariance,
        structure_test,
        structure_text,
    )
    from brdf_fit.fitting._losses import linear_weights

    spec, held_user = setup.spec, setup.held_user
    wi, wo, y, w = setup.table
    n, c = y.shape
    theta = np.asarray(result.theta, float)
    p = theta.size
    jac = np.asarray(out.jacobian, float).reshape(n, c, p)
    r = np.asarray(out.residuals, float).reshape(n, c)
    f = np.asarray(out.model_values, float).reshape(n, c)
    free = np.asarray(result.free, bool)
    identified = np.asarray(out.stats.identified, bool)
    idx = np.flatnonzero(free & identified)
    keep = (w > 0) & ((wi[:, 2] > 0) & (wo[:, 2] > 0))[:, None]
    f_pos = np.maximum(f, 0.0)
    # the residual's response to a relative change of y, |dr/df| f, weighted as the residuals are
    dr_df = np.abs(linear_weights(result.loss, f_pos, wi[:, 2], xp=np))
    g = np.sqrt(np.maximum(w, 0.0)) * dr_df * f_pos
    st = structure_test(wi, wo, r, jac[..., idx], g, keep, c > 1)
    structure = {
        "T": float(st.z) if np.isfinite(st.z) else None,
        "variance_ratio": float(st.variance_ratio) if np.isfinite(st.variance_ratio) else None,
        "variance_threshold": MISFIT_VARIANCE_RATIO,
        "per_channel": {
            ch: {
                "T": float(z) if np.isfinite(z) else None,
                "T_raw": float(t) if np.isfinite(t) else None,
                "null_mean": float(mu),
                "null_sd": float(sd),
            }
            for ch, z, t, mu, sd in zip(
                result.channels, st.channel_z, st.raw, st.null_mean, st.null_sd, strict=True
            )
        },
        "threshold": STRUCTURE_Z,
    }
    # a table the model reproduces to rounding has no misfit to speak of, whatever its last digits do
    structured = st.structured and not exact_fit(f, y, keep)
    if not (structured or requested == "rings"):
        return replace(result, extra={**result.extra, "residual_structure": structure})
    ring, ring_theta = incidence_clusters(wi)
    mc = None
    if ring_theta.size >= MIN_RINGS:
        deltas = np.stack([refit(w * (ring != i)[:, None]) for i in range(ring_theta.size)]) - theta
        mc = misfit_covariance(jac[..., idx], r, keep, wi, st, deltas=deltas[:, idx])
    if mc is None:
        if requested == "rings":
            raise BRDFFitError(
                "fit: covariance='rings' needs at least three incidence angles (rings of theta_i); this "
                "table has fewer: use covariance='robust'"
            )
        extra = {**result.extra, "residual_structure": structure}
        # the misfit makes the scatter, but there are no incidence angles to refit without
        note = FitWarning(
            "residuals_structured",
            f"{structure_text(st)}: the model's misfit, not noise, makes most of the scatter, and with "
            f"{ring_theta.size} incidence angle(s) the standard errors cannot "
            "include it: they are the per-sample sandwich, which counts the misfit as noise of each sample",
        )
        return replace(result, warnings=(*result.warnings, note), extra=extra)
    cov = np.zeros((p, p))
    cov[np.ix_(idx, idx)] = mc.covariance
    unidentified = free & ~identified
    cov[unidentified, unidentified] = np.inf
    var = np.diag(cov).copy()
    sd = np.sqrt(np.maximum(var, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.outer(sd, sd) > 0, cov / np.outer(sd, sd), 0.0)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, np.where(free, 1.0, 0.0))
    bound = ~held_user & ~free
    stats = out.stats._replace(covariance=cov, correlation=corr, stderr=sd, identified=identified)
    c_names = list(result.parameter_names)
    warnings = _identifiability(out, theta, c_names, c, ~held_user, bound, stats, spec.fresnel)
    rings = mc.rings
    meaning = (
        f"the covariance over the {rings.n_rings} incidence angles (delete-one-angle jackknife, Student's "
        f"t, {rings.n_rings - 1} degrees of freedom, widened by its bias estimate): how far the fit would "
        "move had other angles of this material been measured, its misfit included"
    )
    if structured:
        warnings.append(
            FitWarning(
                "residuals_structured",
                f"{structure_text(st)}: the model's misfit, not noise, makes most of the scatter. The "
                f"standard errors are {meaning}",
            )
        )
    detail = {
        "kind": "rings",
        "meaning": meaning,
        "rings_theta_i_deg": [float(t) for t in rings.ring_theta_i],
        "t_factor": float(rings.factor),
        "noise_scale": [float(v) for v in st.noise_scale],
        "robust_stderr": {
            name: (float(v) if np.isfinite(v) else None)
            for name, v in zip(c_names, result.stderr_vector, strict=True)
        },
    }
    return replace(
        result,
        covariance=cov,
        covariance_kind="rings",
        correlation=corr,
        stderr_vector=np.where(bound, np.nan, sd),
        warnings=tuple(warnings),
        extra={**result.extra, "covariance_detail": detail, "residual_structure": structure},
    )


def _table_rows(a: engine.Answer, n: int) -> engine.Answer:
    """The answer's residuals, values and Jacobian of the table's ``n`` samples, without the rows
    that padded it to its bucket (:mod:`brdf_fit.fitting._buckets`)."""
    c = a.residuals.shape[-1]
    jac = None if a.jacobian is None else a.jacobian[: n * c]
    return a._replace(residuals=a.residuals[:n], model_values=a.model_values[:n], jacobian=jac)


def _host_solves(
    cfg: engine.EngineConfig,
    wi,
    wo,
    y,
    w,
    free_user,
    fixed_vals,
    mg,
    ng,
    theta_init,
    rows,
    robust,
    step_cap,
    n_samples,
):
    """The engine's pipeline with SciPy's solvers, which run on the host: the same starts, the same
    best-start choice, active set and answer (jitted), with the solves in between on the host
    (``step_cap`` is the default solver's: unused)."""
    y, w, theta_init, rows = y[0], w[0], theta_init[0], rows[0]
    base, base_starts = _problems_jit(cfg, wi, wo, y, w, free_user, fixed_vals, rows, n_samples)
    theta0, free0, real = (np.asarray(x) for x in _starts_jit(cfg, base_starts, mg, ng, theta_init))

    def run(data, theta_starts, free_starts):
        fixed_starts = np.where(free_starts, 0.0, theta_starts)
        d = engine.with_masks(data, free_starts, fixed_starts)
        lower = cfg.spec.n_lower
        u0 = to_unconstrained(theta_starts, free_starts, lower=lower)
        u, code, steps, cost, _ = solve(
            cfg.solver, cfg.spec, u0, d, rtol=cfg.rtol, atol=cfg.atol, max_steps=cfg.max_steps
        )
        return to_constrained(u, free_starts, fixed_starts, lower=lower), code, steps, cost

    theta_k, code_k, steps_k, cost_k = run(base_starts, theta0, free0)
    best = int(np.asarray(engine.best_start(jnp.asarray(code_k), jnp.asarray(cost_k), jnp.asarray(real))))
    theta, free, code = theta_k[best], free0[best], int(code_k[best])
    steps = int(np.sum(np.where(real, steps_k, 0)))
    if cfg.subsample and np.all(np.isfinite(theta)):
        t1, c1, s1, _ = run(base, theta[None], free[None])
        theta, code, steps = t1[0], int(c1[0]), steps + int(s1[0])
    rounds = 0
    for _ in range(cfg.rounds):
        if not np.all(np.isfinite(theta)):
            break
        rounds += 1
        t1, f1, changed = (
            np.asarray(x) for x in _active_set_jit(cfg, base, jnp.asarray(theta), jnp.asarray(free))
        )
        if not changed:
            break
        tk, ck, sk, _ = run(base, t1[None], f1[None])
        theta, free, code, steps = tk[0], f1, int(ck[0]), steps + int(sk[0])
    out = _answer_jit(cfg, base, jnp.asarray(theta), jnp.asarray(free), jnp.asarray(code), robust)
    log = engine.StartLog(
        theta0=theta0,
        theta=theta_k,
        cost=np.where(np.isfinite(cost_k), cost_k, np.inf),
        code=code_k,
        real=real,
    )
    out = engine.TableFit(
        answer=out, steps=np.asarray(steps), rounds=np.asarray(rounds), starts=log, capped=np.asarray(False)
    )
    return jax.tree_util.tree_map(lambda v: np.asarray(v)[None], out)  # a batch of one, as the engine's


_problems_jit = jit(engine.problems, static_argnums=0)
_starts_jit = jit(engine.starts, static_argnums=0)
_active_set_jit = jit(engine.active_set_step, static_argnums=0)
_answer_jit = jit(engine.answer, static_argnums=0)
