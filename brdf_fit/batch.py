"""``fit_batch()``: many tables of one geometry in one ``vmap``-ed solve, sharded across devices.

A material library measured on one instrument, or the texels of a spatially varying material, is
B tables that share the direction pairs. ``fit_batch`` runs the whole pipeline of :func:`brdf_fit.fit`
-- init grid, Levenberg-Marquardt from the best starts, one active-set round for ``kd, ks >= 0``,
covariance -- as one compiled program ``vmap``-ed over the tables, and splits the batch over the
available devices: the stacked values are placed with a :class:`jax.sharding.NamedSharding` over a
one-axis :class:`jax.sharding.Mesh` (``"batch"``) and the jitted program is partitioned by XLA along
that axis. The program is the same for one CPU, several GPUs or several hosts, and the answer for a
table does not depend on how many devices share the batch: under ``vmap`` a table that has
converged stops changing while others iterate (``tests/test_batch.py`` checks two forced host
devices against one).

Differences from :func:`brdf_fit.fit`, for speed: one active-set round (``fit`` does up to three;
its re-solve runs only when some table's bounds changed), ``n_starts=1`` by default, optimistix
solvers only, and the covariance from the normal equations
(:func:`brdf_fit.diagnostics.gauss_newton_stats_jax`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .diagnostics import (
    COVARIANCES,
    ILL_CONDITIONED,
    GaussNewtonStats,
    gauss_newton_stats_jax,
    identifiability_warnings,
)
from .errors import BRDFFitError
from .init import DEFAULT_M_GRID, DEFAULT_N_GRID, select_starts_jax
from .inputs import check_starts_and_values, default_tolerances, held_parameters, stack_tables
from .jacobian import ResidualFn
from .losses import LOSSES
from .problem import ModelSpec, ProblemData, geometry_terms
from .result import BatchFitResult, fit_status
from .solvers import OPTX_SOLVERS, SUCCESS, make_optx_solver, optx_solve_one
from .stages import active_set_update, diagnose, prepare, progress_bar, to_theta, to_u
from .transforms import parameter_names

__all__ = ["DEFAULT_CHUNK_PER_DEVICE", "BatchFitResult", "fit_batch"]

#: Tables per device and compiled call when ``chunk_size`` is not given.
DEFAULT_CHUNK_PER_DEVICE = 64

_SUMMARY_KEYS = (
    "rms_loss",
    "relative_rms",
    "log_rms",
    "rms",
    "specular_share",
    "lobe_samples",
    "max_theta_d_deg",
)


def _base(spec: ModelSpec, wi, wo, y, w, free_user, fixed_vals) -> ProblemData:
    geom = geometry_terms(wi, wo)
    return ProblemData(geom=geom, y=y, sqrt_w=jnp.sqrt(w), free=free_user, theta_fixed=fixed_vals)


def _solve_from(spec, solver, max_steps, base, theta_start, free, fixed):
    d = eqx.tree_at(lambda x: (x.free, x.theta_fixed), base, (free, fixed))
    u, code, steps, cost = optx_solve_one(
        solver, ResidualFn(spec), to_u(theta_start, free, xp=jnp), d, max_steps
    )
    return to_theta(u, free, fixed, xp=jnp), code, steps, cost


def _first_solve(spec, solver, k_starts, max_steps, wi, wo, y, w, free_user, fixed_vals, mg, ng):
    """Init grid, the best ``k_starts`` starts, their solves, and the active-set update (one table)."""
    p = spec.size
    base, grid_cost, grid_theta = prepare(spec, wi, wo, y, w, free_user, fixed_vals, mg, ng)
    idx = select_starts_jax(grid_cost, k_starts)  # as fit() chooses them
    theta0 = grid_theta.reshape(-1, p)[idx]
    free0 = free_user[None, :] & ~((theta0 == 0) & (jnp.arange(p) >= 2))
    fixed0 = jnp.where(free0, 0.0, theta0)
    theta_k, code_k, steps_k, cost_k = jax.vmap(
        lambda t, f, x: _solve_from(spec, solver, max_steps, base, t, f, x)
    )(theta0, free0, fixed0)
    rank = jnp.where(code_k == SUCCESS, cost_k, jnp.inf)
    best = jnp.where(jnp.isfinite(jnp.min(rank)), jnp.argmin(rank), jnp.argmin(cost_k))
    theta, free = theta_k[best], free0[best]
    dg = diagnose(spec, jnp.where(jnp.isfinite(theta), theta, 1.0), base)
    theta1, free1, changed = active_set_update(theta, dg["jac"], dg["r"], free, ~free_user, xp=jnp)
    return {
        "theta": theta,
        "free": free,
        "code": code_k[best],
        "steps": jnp.sum(steps_k),
        "theta1": theta1,
        "free1": free1,
        "changed": changed,
    }


def _finish(spec, kind, wi, wo, y, w, free_user, fixed_vals, theta, free):
    """Diagnostics and covariance at the answer (one table)."""
    base = _base(spec, wi, wo, y, w, free_user, fixed_vals)
    finite = jnp.all(jnp.isfinite(theta))
    safe = jnp.where(jnp.isfinite(theta), theta, 1.0 + (jnp.arange(spec.size) == 1))
    dg = diagnose(spec, safe, base)
    stats = gauss_newton_stats_jax(jnp.nan_to_num(dg["jac"]), jnp.nan_to_num(dg["r"]), free, kind)
    out = {k: dg[k] for k in _SUMMARY_KEYS}
    out.update(stats)
    out.update(
        finite=finite,
        cost=0.5 * jnp.sum(dg["r"] * dg["r"]),
        residuals=dg["r"].reshape(y.shape),
        model_values=dg["f"],
    )
    return out


def _pipeline(spec, solver, kind, k_starts, max_steps, wi, wo, y, w, free_user, fixed_vals, mg, ng):
    """The whole batch: vmap-ed stages; the active-set re-solve runs only if some table needs it."""
    first = jax.vmap(
        lambda y1, w1: _first_solve(
            spec, solver, k_starts, max_steps, wi, wo, y1, w1, free_user, fixed_vals, mg, ng
        )
    )(y, w)

    def resolve(_):
        def one(y1, w1, t1, f1):
            base = _base(spec, wi, wo, y1, w1, free_user, fixed_vals)
            theta2, code2, steps2, _ = _solve_from(
                spec, solver, max_steps, base, t1, f1, jnp.where(f1, 0.0, t1)
            )
            return theta2, code2, steps2

        return jax.vmap(one)(y, w, first["theta1"], first["free1"])

    def keep(_):
        return first["theta"], first["code"], jnp.zeros_like(first["steps"])

    theta2, code2, steps2 = jax.lax.cond(jnp.any(first["changed"]), resolve, keep, None)
    ch = first["changed"]
    theta = jnp.where(ch[:, None], theta2, first["theta"])
    free = jnp.where(ch[:, None], first["free1"], first["free"])
    out = jax.vmap(lambda y1, w1, t, f: _finish(spec, kind, wi, wo, y1, w1, free_user, fixed_vals, t, f))(
        y, w, theta, free
    )
    out.update(
        theta=theta,
        free=free,
        code=jnp.where(ch, code2, first["code"]),
        steps=first["steps"] + jnp.where(ch, steps2, 0),
    )
    return out


def fit_batch(
    tables: Any,
    wi: Any = None,
    wo: Any = None,
    *,
    channels: Sequence[str] | None = None,
    loss: str = "log",
    solver: str = "lm",
    fresnel: str = "exact",
    coated: bool = False,
    fixed: Mapping[str, Any] | None = None,
    weights: Any = None,
    n_starts: int = 1,
    m_grid: Any = None,
    n_grid: Any = None,
    max_steps: int = 512,
    rtol: float | None = None,
    atol: float | None = None,
    covariance: str = "robust",
    devices: Sequence[Any] | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
) -> BatchFitResult:
    """Fit B tables of one geometry in one compiled, vmap-ed and device-sharded solve.

    Parameters
    ----------
    tables : sequence of BRDFTable, or array (B, N, C)
        Tables with identical ``wi, wo`` (checked), or stacked values with ``wi, wo`` given.
    wi, wo : array (N, 3), optional
        The shared directions when ``tables`` is an array.
    devices : sequence of jax devices, optional
        Devices to shard the batch over (default: all of ``jax.devices()``). The batch is padded
        to a multiple of their number.
    chunk_size : int, optional
        Tables per compiled call (default :data:`DEFAULT_CHUNK_PER_DEVICE` per device): one
        compilation serves all chunks; ``progress`` shows a bar over them.
    Other parameters
        As in :func:`brdf_fit.fit` (``n_starts`` defaults to 1 here).

    Returns
    -------
    BatchFitResult
    """
    t_start = time.perf_counter()
    for what, value, allowed in (
        ("loss", loss, LOSSES),
        ("solver", solver, OPTX_SOLVERS),
        ("fresnel", fresnel, ("exact", "schlick", "none")),
        ("covariance", covariance, COVARIANCES),
    ):
        if value not in allowed:
            raise BRDFFitError(f"fit_batch: unknown {what} {value!r}; expected one of {', '.join(allowed)}")
    wi, wo, y, w, chans = stack_tables(tables, wi, wo, weights, channels)
    b, _, c = y.shape
    names = parameter_names(c, chans)
    dtype = np.dtype(jnp.result_type(float))
    d_rtol, d_atol = default_tolerances(dtype)
    rtol = d_rtol if rtol is None else float(rtol)
    atol = d_atol if atol is None else float(atol)
    held_user, fixed_vals = held_parameters(fixed, chans, "cook-torrance", fresnel)
    spec = ModelSpec(n_channels=c, fresnel=fresnel, coated=bool(coated), loss=loss)
    mg = np.asarray(DEFAULT_M_GRID if m_grid is None else m_grid, dtype).ravel()
    ng = np.asarray(DEFAULT_N_GRID if n_grid is None else n_grid, dtype).ravel()
    n_values = int(np.min(np.sum(w > 0, axis=(1, 2))))  # the table with the fewest values
    k_starts = check_starts_and_values(n_starts, mg.size * ng.size, n_values, int((~held_user).sum()))

    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    # vmap-ed solves run as long as their slowest table; on CPU, chunks of ~64 tables per device
    # are faster than one big batch (measured: 1024 tables in chunks of 64 take ~2/3 of the time
    # of chunks of 256). Give a larger chunk_size on accelerators.
    chunk = DEFAULT_CHUNK_PER_DEVICE * n_dev if chunk_size is None else max(int(chunk_size), 1)
    chunk = min(chunk, b)
    chunk = -(-chunk // n_dev) * n_dev  # a multiple of the device count
    n_chunks = -(-b // chunk)
    mesh = Mesh(np.asarray(devices), ("batch",))
    run = _compiled_chunk(spec, solver, rtol, atol, covariance, k_starts, max_steps, mesh)
    shared = [jnp.asarray(x, dtype) for x in (wi, wo)]
    shared_after = [jnp.asarray(~held_user), jnp.asarray(fixed_vals, dtype), jnp.asarray(mg), jnp.asarray(ng)]
    batch_sharding = NamedSharding(mesh, P("batch"))
    bar = progress_bar(progress, total=b, desc="fit_batch", unit="table")
    parts = []
    for k in range(n_chunks):
        sl = slice(k * chunk, min((k + 1) * chunk, b))
        y_k, w_k = y[sl], w[sl]
        pad = chunk - y_k.shape[0]
        if pad:  # repeat the last table; its copies are dropped below
            y_k = np.concatenate([y_k, np.repeat(y_k[-1:], pad, 0)])
            w_k = np.concatenate([w_k, np.repeat(w_k[-1:], pad, 0)])
        y_d = jax.device_put(jnp.asarray(y_k, dtype), batch_sharding)
        w_d = jax.device_put(jnp.asarray(w_k, dtype), batch_sharding)
        out = run(*shared, y_d, w_d, *shared_after)
        parts.append({key: np.asarray(v)[: chunk - pad] for key, v in out.items()})
        bar.update(chunk - pad)
    bar.close()
    res = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    return _assemble(res, spec, held_user, names, chans, loss, solver, max_steps, t_start, n_dev)


@functools.lru_cache(maxsize=16)
def _compiled_chunk(
    spec: ModelSpec,
    solver_name: str,
    rtol: float,
    atol: float,
    kind: str,
    k_starts: int,
    max_steps: int,
    mesh: Mesh,
):
    """The jitted, sharded pipeline for one configuration (cached: compiled once per shape)."""
    solver = make_optx_solver(solver_name, rtol, atol)

    def per_shard(wi, wo, y, w, free_user, fixed_vals, mg, ng):
        return _pipeline(spec, solver, kind, k_starts, max_steps, wi, wo, y, w, free_user, fixed_vals, mg, ng)

    # GSPMD partitions the vmap-ed program along the batch axis of y and w; the directions and the
    # grid are replicated. (jax.shard_map would let each device stop on its own, but optimistix's
    # internal linearisation does not yet carry shard_map's varying-axis types.)
    rep, batch = NamedSharding(mesh, P()), NamedSharding(mesh, P("batch"))
    return jax.jit(
        per_shard,
        in_shardings=(rep, rep, batch, batch, rep, rep, rep, rep),
        out_shardings=batch,
    )


def _assemble(res, spec, held_user, names, chans, loss, solver, max_steps, t_start, n_dev) -> BatchFitResult:
    b = res["theta"].shape[0]
    statuses, messages, warns = [], [], []
    free_user = ~held_user
    for i in range(b):
        finite = bool(res["finite"][i]) and bool(np.isfinite(res["cost"][i]))
        status, message = fit_status(
            int(res["code"][i]), finite, float(res["condition_number"][i]), ILL_CONDITIONED, max_steps
        )
        statuses.append(status)
        messages.append(message)
        if finite:
            stats = GaussNewtonStats(
                covariance=res["covariance"][i],
                correlation=res["correlation"][i],
                stderr=res["stderr"][i],
                condition_number=float(res["condition_number"][i]),
                identified=res["identified"][i],
                dof=0,
                s2=float("nan"),
            )
            warns.append(
                tuple(
                    identifiability_warnings(
                        theta=res["theta"][i],
                        names=names,
                        n_channels=spec.n_channels,
                        free=free_user,
                        bound=free_user & ~res["free"][i],
                        stats=stats,
                        fresnel=spec.fresnel,
                        specular_share=float(res["specular_share"][i]),
                        lobe_samples=int(res["lobe_samples"][i]),
                        max_theta_d_deg=float(res["max_theta_d_deg"][i]),
                    )
                )
            )
        else:
            warns.append(())
    return BatchFitResult(
        theta=res["theta"],
        stderr_vector=res["stderr"],
        covariance=res["covariance"],
        correlation=res["correlation"],
        condition_number=res["condition_number"],
        cost=res["cost"],
        metrics={k: res[k] for k in ("rms_loss", "relative_rms", "log_rms", "rms")},
        status=tuple(statuses),
        messages=tuple(messages),
        warnings=tuple(warns),
        steps=res["steps"],
        free=res["free"],
        residuals=res["residuals"],
        model_values=res["model_values"],
        channels=tuple(chans),
        parameter_names=tuple(names),
        loss=loss,
        solver=solver,
        fresnel=spec.fresnel,
        coated=spec.coated,
        wall_time=time.perf_counter() - t_start,
        n_devices=n_dev,
    )
