"""``fit_batch()``: many tables of one geometry, solved together.

A material library measured on one instrument, or the texels of a spatially varying material, is
B tables that share the direction pairs. With the default solver (``"lm"``) the batch is one
block-diagonal least-squares problem solved in lockstep (:mod:`brdf_fit.fitting._lockstep`): the
pipeline :func:`brdf_fit.fit` runs for a single table -- init grid, the best starts, the active
set for ``kd, ks >= 0``, covariance -- with the geometry computed once, every table's
Levenberg-Marquardt state advancing together, and the tables that have stopped leaving the work.
A table's answer is the one it gets alone (``tests/test_lockstep.py``), and that of ``fit()``
(the engine's program, the same algorithm) within the solver's tolerance; the chunks of the solve
go round ``devices``.

The other solvers that run inside jit (:data:`brdf_fit.fitting._engine.ENGINE_SOLVERS`) run the
engine's pipeline ``vmap``-ed over the tables, each chunk split evenly over the devices (each
device runs the same jitted program on its share, all dispatched before any result is read; a
GSPMD-partitioned program hung XLA's CPU runtime on two forced host devices). So do the default
solver's tables of more than twice :data:`brdf_fit.fitting._engine.SUBSAMPLE_SIZE` samples, whose
start is found on a subsample; since under ``vmap`` a chunk's solve runs as long as its slowest
table, that solver first runs every table with at most :data:`FIRST_PASS_STEPS` steps and solves
the tables that reached it again.

The one difference from :func:`brdf_fit.fit` is the default ``n_starts=1`` (for speed). The
statuses come from array tests where a table has nothing to report, and the named warnings of a
table are made when it is first read (:class:`_TableWarnings`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit._progress import progress_bar
from brdf_fit.fitting import _engine as engine
from brdf_fit.fitting._bound_intervals import BoundProblem, bound_upper_limits
from brdf_fit.fitting._covariance import ILL_CONDITIONED
from brdf_fit.fitting._fit import FitSetup
from brdf_fit.fitting._inputs import check_starts_and_values, held_parameters, stack_tables
from brdf_fit.fitting._options import FitOptions
from brdf_fit.fitting._parameters import parameter_names
from brdf_fit.fitting._problem import ModelSpec
from brdf_fit.fitting._result import BatchFitResult, fit_status, unseen_lobe
from brdf_fit.fitting._solvers import SUCCESS
from brdf_fit.fitting._warnings import (
    DIELECTRIC_N_MAX,
    HIGH_CORRELATION,
    N_AT_ONE,
    OPTICAL_UNBOUNDED,
    TRADEOFF_CORRELATION,
    FitWarning,
    identifiability_warnings,
)

__all__ = ["DEFAULT_CHUNK_PER_DEVICE", "BatchFitResult", "fit_batch"]

#: Tables per device and compiled call when ``chunk_size`` is not given (at most).
DEFAULT_CHUNK_PER_DEVICE = 256
#: Values (samples x channels) per device and compiled call, at most, when ``chunk_size`` is not
#: given (a chunk holds the (N C, P) Jacobian of each of its tables).
CHUNK_VALUES = 2**19
#: Steps per solve of the first pass over the tables (module docstring); the tables that reach
#: it are solved again with ``max_steps``.
FIRST_PASS_STEPS = 16


def fit_batch(
    tables: Any,
    wi: Any = None,
    wo: Any = None,
    *,
    channels: Sequence[str] | None = None,
    options: FitOptions | None = None,
    weights: Any = None,
    devices: Sequence[Any] | None = None,
    chunk_size: int | None = None,
    progress: bool = False,
    **fields: Any,
) -> BatchFitResult:
    """Fit B tables of one geometry in one compiled, vmap-ed and device-sharded solve.

    Parameters
    ----------
    tables : sequence of BRDFTable, or array (B, N, C)
        Tables with identical ``wi, wo`` (checked), or stacked values with ``wi, wo`` given.
    wi, wo : array (N, 3), optional
        The shared directions when ``tables`` is an array.
    options : FitOptions, optional
        How each table is fitted, as for :func:`brdf_fit.fit` (``n_starts`` defaults to 1 here;
        the solvers are those that run inside jit, :data:`brdf_fit.fitting._engine.ENGINE_SOLVERS`).
    **fields
        Fields of :class:`~brdf_fit.FitOptions` that replace those of ``options``.
    weights : array broadcastable to (B, N, C), optional
        Non-negative weights of the squared residuals (default: the tables', else 1).
    devices : sequence of jax devices, optional
        Devices to shard the batch over (default: all of ``jax.devices()``). The batch is padded
        to a multiple of their number.
    chunk_size : int, optional
        Tables per compiled call of the engine's path (the solvers other than ``"lm"``, and
        tables of more than twice :data:`brdf_fit.fitting._engine.SUBSAMPLE_SIZE` samples;
        default :data:`DEFAULT_CHUNK_PER_DEVICE` per device, fewer for tables of more than
        :data:`CHUNK_VALUES` / 256 values): one compilation serves all chunks; ``progress``
        shows a bar over them. The default solver's lockstep sizes its own calls
        (:data:`brdf_fit.fitting._lockstep.CHUNK_VALUES` values each).

    Returns
    -------
    BatchFitResult
    """
    t_start = time.perf_counter()
    opts = FitOptions.resolve(options, "fit_batch", **fields)
    if opts.solver not in engine.ENGINE_SOLVERS:
        raise BRDFFitError(
            f"fit_batch: solver {opts.solver!r} does not run inside jit; expected one of "
            f"{', '.join(engine.ENGINE_SOLVERS)} (fit the tables one by one with fit() for the others)"
        )
    if opts.model != "cook-torrance":
        raise BRDFFitError(f"fit_batch: model {opts.model!r}; fit_batch fits 'cook-torrance' only")
    loss, solver, fresnel = opts.loss, opts.solver, opts.fresnel
    covariance, max_steps = opts.engine_covariance, opts.max_steps
    wi, wo, y, w, chans = stack_tables(tables, wi, wo, weights, channels)
    b, _, c = y.shape
    names = parameter_names(c, chans, fresnel)
    dtype = np.dtype(jnp.result_type(float))
    rtol, atol = opts.tolerances(dtype)
    held_user, fixed_vals = held_parameters(opts.fixed_mapping(), chans, "cook-torrance", fresnel)
    spec = ModelSpec(n_channels=c, fresnel=fresnel, coated=opts.coated, loss=loss)
    mg, ng = opts.grids(dtype)
    n_values = int(np.min(np.sum(w > 0, axis=(1, 2))))  # the table with the fewest values
    k_starts = check_starts_and_values(
        opts.starts("fit_batch"), mg.size * len(ng), n_values, int((~held_user).sum())
    )

    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    # With the two passes (module docstring) a chunk of 256 tables per device beats 64 and 1,024 on
    # CPU (per-texel tables of 64 samples: 1.46 s against 1.81 s for 128 and 1.37-1.84 s for 512;
    # 1,024 Cornell tables: 0.66 s against 0.71 s for 64); the values in a chunk are capped so that
    # its Jacobians stay within some tens of MB. Give a larger chunk_size on accelerators.
    per_device = max(1, min(DEFAULT_CHUNK_PER_DEVICE, CHUNK_VALUES // (y.shape[1] * y.shape[2])))
    chunk = per_device * n_dev if chunk_size is None else max(int(chunk_size), 1)
    chunk = min(chunk, b)
    chunk = -(-chunk // n_dev) * n_dev  # a multiple of the device count
    n = y.shape[1]
    subsample = n > 2 * engine.SUBSAMPLE_SIZE
    cfg = engine.EngineConfig(
        spec=spec,
        solver=solver,
        rtol=rtol,
        atol=atol,
        k_starts=k_starts,
        max_steps=int(max_steps),
        grid=True,
        subsample=subsample,
        lapack=chunk // n_dev > 1 or subsample,  # one small table at a time: no LAPACK (as in fit)
    )
    run = engine.compiled(cfg)
    shared = [jnp.asarray(x, dtype) for x in (wi, wo)]
    shared_after = [jnp.asarray(~held_user), jnp.asarray(fixed_vals, dtype), jnp.asarray(mg), jnp.asarray(ng)]
    robust = jnp.asarray(covariance == "robust")
    p = spec.size
    bar = progress_bar(progress, total=b, desc="fit_batch", unit="table")

    def solve_tables(index: np.ndarray, cap: int, on_chunk) -> engine.TableFit:
        parts = []
        for k in range(0, index.size, chunk):
            sel = index[k : k + chunk]
            pad = chunk - sel.size
            sel = np.concatenate([sel, np.repeat(sel[-1:], pad)])  # copies of the last, dropped below
            y_k, w_k = y[sel], w[sel]
            if subsample:
                rows_k = np.stack(
                    [
                        engine.subsample_rows(yt, wt, engine.SUBSAMPLE_SIZE)
                        for yt, wt in zip(y_k, w_k, strict=True)
                    ]
                )
            else:
                rows_k = np.zeros((chunk, 1), int)
            per_table = [
                jnp.asarray(y_k, dtype),
                jnp.asarray(w_k, dtype),
                jnp.zeros((chunk, 1, p), dtype),  # the starts come from the grid
                jnp.asarray(rows_k),
            ]
            after = [robust, jnp.asarray(cap, jnp.int32), jnp.asarray(n, jnp.int32)]
            out = _per_device(run, devices, shared, shared_after, per_table, after)
            parts.append(jax.tree_util.tree_map(lambda v: v[: chunk - pad], out))  # noqa: B023
            on_chunk(chunk - pad)
        return jax.tree_util.tree_map(lambda *vs: np.concatenate(vs), *parts)

    if solver == "lm" and not subsample:
        # the default solver: the batch as one block-diagonal problem, solved in lockstep
        yd, wd = np.asarray(y, dtype), np.asarray(w, dtype)
        robust_cov = covariance == "robust"
        # imported here: it loads optimistix, which a process that only runs fit() from the
        # program cache never needs (0.2 s of the CLI's start)
        from brdf_fit.fitting import _lockstep as lockstep

        res = lockstep.fit_tables(
            cfg, wi, wo, yd, wd, ~held_user, fixed_vals, mg, ng, robust_cov, devices=devices
        )
        bar.update(b)
        bar.close()
        return _assemble(res, _setup(cfg, opts, chans, names, held_user, (wi, wo, y, w), mg), t_start, n_dev)
    # A vmap-ed solve runs as long as its slowest table: the default solver first runs every table
    # with at most FIRST_PASS_STEPS steps per solve, then solves the few that reached that again,
    # from their start, with max_steps (the same program; a table's answer is that of one pass).
    first_cap = min(FIRST_PASS_STEPS, int(max_steps)) if solver == "lm" else int(max_steps)
    res = solve_tables(np.arange(b), first_cap, bar.update)
    again = np.flatnonzero(res.capped) if first_cap < int(max_steps) else np.zeros(0, int)
    if again.size:
        redo = solve_tables(again, int(max_steps), lambda _: None)
        for mine, v in zip(jax.tree_util.tree_leaves(res), jax.tree_util.tree_leaves(redo), strict=True):
            mine[again] = v
    bar.close()
    return _assemble(res, _setup(cfg, opts, chans, names, held_user, (wi, wo, y, w), mg), t_start, n_dev)


def _setup(cfg: engine.EngineConfig, opts: FitOptions, chans, names, held_user, table, m_grid) -> FitSetup:
    return FitSetup(
        spec=cfg.spec,
        model="cook-torrance",
        solver=cfg.solver,
        covariance=opts.engine_covariance,
        channels=tuple(chans),
        names=tuple(names),
        held_user=held_user,
        max_steps=cfg.max_steps,
        dtype=np.dtype(jnp.result_type(float)),
        table=table,
        m_grid=m_grid,
    )


def _per_device(run, devices, shared, shared_after, per_table, after) -> engine.TableFit:
    """One chunk split evenly over ``devices``: each runs the program on its share (module
    docstring); the outputs in the order of the tables."""
    n_dev = len(devices)
    size = per_table[0].shape[0] // n_dev
    outs = []
    for d, device in enumerate(devices):
        put = lambda x, device=device: jax.device_put(x, device)  # noqa: E731
        share = [put(x[d * size : (d + 1) * size]) for x in per_table]
        outs.append(run(*map(put, shared), *share[:2], *map(put, shared_after), *share[2:], *map(put, after)))
    return jax.tree_util.tree_map(lambda *vs: np.concatenate([np.asarray(v) for v in vs]), *outs)


def _table_status(res: engine.TableFit, setup: FitSetup, i: int) -> tuple[str, str]:
    """``(status, message)`` of table ``i`` of the engine's answers."""
    spec, free_user = setup.spec, ~setup.held_user
    wi, wo, y, w = setup.table
    a, m = res.answer, res.answer.metrics
    finite = bool(a.finite[i]) and bool(np.isfinite(a.cost[i]))
    c, theta = spec.n_channels, a.theta[i]
    widths = setup.m_grid if free_user[0] else theta[:1]
    dead = unseen_lobe(
        (free_user & ~a.free[i])[2 + c : 2 + 2 * c],
        int(m.lobe_reach[i]),
        float(m.peak_reflectance[i]),
        lambda: engine.lobe_release_gain(spec, theta, wi, wo, y[i], w[i], widths),
        int(np.sum(w[i] > 0)),
    )
    return fit_status(
        int(a.code[i]), finite, float(a.stats.condition_number[i]), ILL_CONDITIONED, setup.max_steps, dead
    )


class _TableWarnings(Sequence):
    """The named warnings of each table (a sequence of tuples of :class:`FitWarning`), made when a
    table's are first read: on per-texel batches the reports of thousands of tables cost more
    than their fits, and most callers read the arrays only."""

    def __init__(self, res: engine.TableFit, setup: FitSetup, plain: np.ndarray):
        self._res, self._setup, self._plain = res, setup, plain
        self._made: dict[int, tuple[FitWarning, ...]] = {}

    def __len__(self) -> int:
        return int(self._plain.size)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self[k] for k in range(*i.indices(len(self))))
        k = range(len(self))[i]  # the IndexError and negative indices of a tuple
        if k not in self._made:
            self._made[k] = () if self._plain[k] else _table_warnings(self._res, self._setup, k)
        return self._made[k]

    def __eq__(self, other) -> bool:
        return isinstance(other, Sequence) and tuple(self) == tuple(other)

    __hash__ = None

    def __repr__(self) -> str:
        return f"<warnings of {len(self)} tables>"


def _table_warnings(res: engine.TableFit, setup: FitSetup, i: int) -> tuple[FitWarning, ...]:
    """:func:`identifiability_warnings` of table ``i`` (none where its answer is not finite)."""
    spec, free_user = setup.spec, ~setup.held_user
    a, m = res.answer, res.answer.metrics
    if not (bool(a.finite[i]) and bool(np.isfinite(a.cost[i]))):
        return ()
    stats = jax.tree_util.tree_map(lambda v: v[i], a.stats)
    warning = identifiability_warnings(
        theta=a.theta[i],
        names=list(setup.names),
        n_channels=spec.n_channels,
        free=free_user,
        bound=free_user & ~a.free[i],
        stats=stats,
        fresnel=spec.fresnel,
        specular_share=float(m.specular_share[i]),
        lobe_samples=int(m.lobe_samples[i]),
        max_theta_d_deg=float(m.max_theta_d_deg[i]),
    )
    return tuple(warning)


def _plain_tables(res: engine.TableFit, setup: FitSetup, warnings: bool = False) -> np.ndarray:
    """(B,) bool: the tables whose status is "converged" with no warning, found by array tests that
    cover every condition of :func:`fit_status`, :func:`unseen_lobe` and
    :func:`identifiability_warnings` (each a superset of the condition it stands for; the
    others get the per-table report, and ``tests/test_lockstep.py`` checks both agree)."""
    a, m, st = res.answer, res.answer.metrics, res.answer.stats
    free_user = ~setup.held_user
    b, p = a.theta.shape
    ok = np.asarray(a.finite, bool) & np.isfinite(a.cost) & (a.code == int(SUCCESS))
    ok &= np.isfinite(st.condition_number) & (st.condition_number <= ILL_CONDITIONED)
    ok &= np.asarray(m.lobe_reach) > 0  # unseen_lobe is False
    if not warnings:
        return ok
    ok &= ~np.any(free_user[None, :] & ~np.asarray(a.free, bool), axis=1)  # nothing at a bound
    if setup.spec.fresnel == "conductor":
        return np.zeros(b, bool)  # its trade-off test is left to the per-table report
    ok &= np.asarray(m.specular_share) >= 1e-4
    # n_implausible and n_unbounded; n_at_one
    ok &= ~free_user[1] | (a.theta[:, 1] <= min(DIELECTRIC_N_MAX, OPTICAL_UNBOUNDED))
    if setup.spec.fresnel == "exact":
        ok &= ~free_user[1] | (a.theta[:, 1] - 1.0 > N_AT_ONE)
    ok &= ~free_user[0] | (np.asarray(m.lobe_samples) >= 3)
    # n_ks_tradeoff and high_correlation: a pair of identified parameters correlated beyond the
    # lower threshold, one of them with a relative standard error above the smaller limit
    corr = np.where(np.eye(p, dtype=bool)[None], 0.0, np.nan_to_num(np.abs(st.correlation), nan=0.0))
    ident = np.asarray(st.identified, bool)
    scale = np.where(np.arange(p) == 1, np.abs(a.theta - 1.0), np.abs(a.theta))  # n's test: se > 0.1 (n - 1)
    loose = np.asarray(st.stderr) > 0.05 * np.maximum(scale, 1e-300)
    pair = ident[:, :, None] & ident[:, None, :] & (loose[:, :, None] | loose[:, None, :])
    ok &= np.max(np.where(pair, corr, 0.0), axis=(1, 2)) <= min(TRADEOFF_CORRELATION, HIGH_CORRELATION)
    return ok


def _assemble(res: engine.TableFit, setup: FitSetup, t_start: float, n_dev: int) -> BatchFitResult:
    """The :class:`BatchFitResult` of the engine's answers (the tables' ``values, weights`` (B, N, C)
    in ``setup.table``): statuses, warnings and the upper limits of the parameters held at a bound."""
    spec, held_user, max_steps, covariance = setup.spec, setup.held_user, setup.max_steps, setup.covariance
    wi, wo, y, w = setup.table
    a, m = res.answer, res.answer.metrics
    b = a.theta.shape[0]
    # converged, well conditioned, a lobe that samples see: no per-table work
    status, message = fit_status(int(SUCCESS), True, 1.0, ILL_CONDITIONED, max_steps)
    statuses, messages = [status] * b, [message] * b
    for i in np.flatnonzero(~_plain_tables(res, setup)):
        statuses[i], messages[i] = _table_status(res, setup, i)
    free_user = ~held_user
    # a held-at-bound parameter has no standard error (NaN) but a one-sided upper limit, as in fit()
    bound = free_user[None, :] & ~a.free.astype(bool)
    finite_rows = np.asarray(a.finite, bool)[:, None]
    upper = bound_upper_limits(
        BoundProblem(spec, (wi, wo, y, w), a.theta, a.free, bound & finite_rows, covariance, a.theta.dtype)
    )
    return BatchFitResult(
        theta=a.theta,
        stderr_vector=np.where(bound, np.nan, a.stats.stderr),
        bound_upper=upper,
        nonpositive_values=np.sum((y <= 0) & (w > 0), axis=1),
        covariance=a.stats.covariance,
        correlation=a.stats.correlation,
        condition_number=a.stats.condition_number,
        cost=a.cost,
        metrics={k: getattr(m, k) for k in ("rms_loss", "relative_rms", "log_rms", "rms")},
        status=tuple(statuses),
        messages=tuple(messages),
        warnings=_TableWarnings(res, setup, _plain_tables(res, setup, warnings=True)),
        steps=res.steps,
        free=a.free,
        residuals=a.residuals,
        model_values=a.model_values,
        channels=setup.channels,
        parameter_names=setup.names,
        loss=spec.loss,
        solver=setup.solver,
        fresnel=spec.fresnel,
        coated=spec.coated,
        wall_time=time.perf_counter() - t_start,
        n_devices=n_dev,
    )
