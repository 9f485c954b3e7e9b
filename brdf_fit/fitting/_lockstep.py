"""A batch of tables as one block-diagonal least-squares problem, solved in lockstep.

:func:`brdf_fit.fit_batch` of many small tables at one geometry (the texels of a captured material,
a library measured on one instrument) is B independent problems whose unknown, stacked, is a
(B, P) block with a block-diagonal normal matrix. :func:`fit_tables` solves it with the default
solver's Levenberg-Marquardt (:class:`~brdf_fit.fitting._lm.FusedLevenbergMarquardt`: the same
damping, acceptance and MINPACK tests, per table) advancing every unfinished table together:

- one pass over the samples of all rows gives each row's normal equations ``(cost, A, g)``
  (:func:`batched_normal_equations`): the closed-form Jacobian fused into one reduction over the
  samples with the P (P + 3) / 2 sums as its outputs, never stored as a (B, M, P) array;
- the geometry (half vectors, G, the cosines) is computed once for the batch;
- each row keeps its own damping, acceptance and termination. A large batch goes through a work
  queue on the device (:func:`_queue_of`): a fixed set of row slots advances a few steps at a
  time, and the slots of the rows that have stopped take the next rows, inside one
  ``while_loop`` (a step of the slots is a step that rows need, and one dispatch serves
  thousands of rows). Its last rows, and small batches, advance in segments of
  :data:`SEGMENT_STEPS` steps, between which the rows that have stopped leave the work and the
  rest are packed into chunks of two compiled shapes. Either way a table that needs many steps
  costs its own steps only, not a whole chunk's: no ``vmap`` of a ``while_loop`` waiting for its
  slowest member;
- the damped P x P systems are solved by the block Cholesky of
  :func:`~brdf_fit.fitting._lm.solve_normal`, vector operations over the rows (no per-table LAPACK
  call in the loop).

A row's iterates depend on its own data only: permuting the tables permutes the answers, and a
hopeless table (all zeros, NaN rows, a lobe no sample sees) ends with its own status and leaves
the others unchanged (``tests/test_lockstep.py``).

The pipeline around the solve is :mod:`brdf_fit.fitting._engine`'s, step for step: the automatic
start on the init grid (for all tables in matrix products,
:func:`brdf_fit.fitting._starts.grid_starts_shared`), the best of the starts (and, for the few
tables whose starts all failed or whose n ran onto the F = 1 plateau past the grid, the next
:data:`RETRY_STARTS` grid points), the active set of ``kd, ks >= 0`` re-solved for the tables
whose bounds changed, and the answer with its covariance (:func:`brdf_fit.fitting._engine.answer`;
for few parameters by CholeskyQR2 from the Gram matrix, and by the QR for the tables too
ill-conditioned for it: :func:`_answers`).

References
----------
- Moré, J. J. 1978. "The Levenberg-Marquardt algorithm: implementation and theory". Lecture
  Notes in Mathematics 630, 105-116.
- Agarwal, S., Mierle, K. et al. Ceres Solver, "Solving Non-linear Least Squares"
  (http://ceres-solver.org/nnls_solving.html): the block structure of independent residual
  blocks, which a dense solver of each block exploits.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from brdf_fit._compiler import jit
from brdf_fit.fitting import _engine as engine
from brdf_fit.fitting._covariance import GRAM_MAX_PARAMETERS, gram_untrusted
from brdf_fit.fitting._jacobian import compact_jacobian_theta, residuals_and_jacobian_theta
from brdf_fit.fitting._lm import _State, fused_lm
from brdf_fit.fitting._losses import linear_weights
from brdf_fit.fitting._parameters import to_constrained, to_unconstrained
from brdf_fit.fitting._problem import Geometry, ModelSpec, ProblemData, geometry_terms, theta_of
from brdf_fit.fitting._solvers import FAILED, NONFINITE, _result_code
from brdf_fit.fitting._starts import N_LIMIT_COLUMN, grid_starts_shared

__all__ = ["SEGMENT_STEPS", "batched_normal_equations", "fit_tables", "solve_rows"]

#: Steps every unfinished row takes between two compactions of the work.
SEGMENT_STEPS = 4
#: Values (rows x samples x channels) per compiled call of the solver, at most.
CHUNK_VALUES = 2**17
#: Grid points a table whose automatic starts all failed (or ran to the n limit) is solved from
#: next (the next best).
RETRY_STARTS = 2
#: Grid points (tables x the init grid's points) per compiled call of the automatic start.
GRID_POINTS = 2**16


def batched_normal_equations(
    spec: ModelSpec,
    u: jax.Array,
    geom: Geometry,
    y: jax.Array,
    sqrt_w: jax.Array,
    free: jax.Array,
    fixed: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(cost (R,), A (R, P, P), g (R, P))`` of R rows at one geometry: ``1/2 r^T r``, ``J^T J``
    and ``J^T r`` in the unconstrained ``u`` of each row, from the closed-form Jacobian.

    ``u, free, fixed`` are (R, P), ``y, sqrt_w`` (R, N, C). The Jacobian in theta is taken in its
    compact form (:func:`brdf_fit.fitting._jacobian.compact_jacobian_theta`: a kd or ks column
    touches one channel), so that the normal equations are S (S + 5) / 2 + 4 sums over the
    samples of (N, C) products (S = 2 shared parameters m, n; 3 with a conductor's k) whatever the
    number of channels: one variadic reduction, into which XLA fuses the model and its Jacobian.
    (Written as ``J^T J`` of the dense Jacobian, a batch of small matrix products, the same sums
    take two to three times as long on CPU: 16,384 rows of 64 samples, 23 against 50 ms.) The
    chain rule to ``u`` scales the sums: ``A_u = D A_theta D``, ``g_u = D g_theta`` with
    ``D = d theta / d u`` (0 on held parameters).
    """
    c = spec.n_channels
    p = spec.size

    def one(u1, y1, w1, f1, x1):
        data = ProblemData(geom=geom, y=y1, sqrt_w=w1, free=f1, theta_fixed=x1)
        theta = theta_of(u1, data, spec.n_lower)
        offset = jnp.arange(p) == 1
        return compact_jacobian_theta(spec, theta, data), jnp.where(f1, theta - offset * spec.n_lower, 0.0)

    cj, d = jax.vmap(one)(u, y, sqrt_w, free, fixed)  # fields (R, [S,] N, C); d (R, P)
    n_shared = cj.shared.shape[1]
    shared = [cj.shared[:, i] for i in range(n_shared)]
    pairs = [(i, k) for i in range(n_shared) for k in range(i, n_shared)]
    terms = [shared[i] * shared[k] for i, k in pairs]
    terms += [x * cj.kd for x in shared] + [x * cj.ks for x in shared]
    terms += [cj.kd * cj.kd, cj.kd * cj.ks, cj.ks * cj.ks]
    terms += [x * cj.r for x in shared] + [cj.kd * cj.r, cj.ks * cj.r, cj.r * cj.r]
    sums = iter(_sum_over_samples(terms))  # each (R, C)
    idx = [0, 1, p - 1][:n_shared]  # m, n, a conductor's k last
    kd_idx, ks_idx = np.arange(2, 2 + c), np.arange(2 + c, 2 + 2 * c)
    a = jnp.zeros((u.shape[0], p, p), u.dtype)
    for i, k in pairs:
        v = jnp.sum(next(sums), axis=-1)
        a = a.at[:, idx[i], idx[k]].set(v).at[:, idx[k], idx[i]].set(v)
    for cols in (kd_idx, ks_idx):
        for i in range(n_shared):
            v = next(sums)
            a = a.at[:, idx[i], cols].set(v).at[:, cols, idx[i]].set(v)
    a = a.at[:, kd_idx, kd_idx].set(next(sums))
    v = next(sums)
    a = a.at[:, kd_idx, ks_idx].set(v).at[:, ks_idx, kd_idx].set(v)
    a = a.at[:, ks_idx, ks_idx].set(next(sums))
    g = jnp.zeros((u.shape[0], p), u.dtype)
    for i in range(n_shared):
        g = g.at[:, idx[i]].set(jnp.sum(next(sums), axis=-1))
    g = g.at[:, kd_idx].set(next(sums)).at[:, ks_idx].set(next(sums))
    cost = 0.5 * jnp.sum(next(sums), axis=-1)
    return cost, a * d[:, :, None] * d[:, None, :], g * d


def _sum_over_samples(terms: list[jax.Array]) -> tuple[jax.Array, ...]:
    """The sums over axis 1 of arrays (R, M), as one reduction with a tuple of outputs."""
    zeros = tuple(jnp.zeros((), t.dtype) for t in terms)
    return jax.lax.reduce(
        tuple(terms), zeros, lambda a, b: tuple(x + z for x, z in zip(a, b, strict=True)), (1,)
    )


class _Rows(NamedTuple):
    """The arrays of R rows of the lockstep problem (leading axis R)."""

    y: Any
    sqrt_w: Any
    free: Any
    fixed: Any


class _Geom(NamedTuple):
    """:class:`~brdf_fit.fitting._problem.Geometry` as a NamedTuple: the programs' arguments and
    results are NamedTuples and arrays, whose tree structure survives the pickle of
    :mod:`brdf_fit.fitting._program_cache` (an ``eqx.Module``'s does not)."""

    cos_i: Any
    tan2_h: Any
    cos2_h: Any
    o_dot_h: Any
    g_factor: Any
    valid: Any


def _geometry_of(g: _Geom) -> Geometry:
    return Geometry(**g._asdict())


class _Carry(NamedTuple):
    """The solver's state of each row between segments, less its result (returned as a code):
    the fields of :class:`brdf_fit.fitting._lm._State` but ``result``. A row whose ``pending``
    is set has not been evaluated yet; the segment starts it from the solver's own initial state
    (the host's first carry is zeros with ``pending`` set)."""

    cost: Any
    a: Any
    g: Any
    scale: Any
    mu: Any
    nu: Any
    num_steps: Any
    near: Any
    terminate: Any
    pending: Any


def _carry_of(st) -> _Carry:
    return _Carry(*(getattr(st, f) for f in _Carry._fields))


class _Programs(NamedTuple):
    """The solver's compiled programs for one spec and tolerances (:func:`_programs`)."""

    #: ``(u, carry, geom, rows, cap, steps) -> (u, carry, code)``: ``steps`` steps of the rows given
    segment: Any
    #: ``(u, geom, rows, n_rows, cap, slots) -> (u, carry, code)``: the work queue (:func:`_queue_of`)
    queue: Any
    #: ``(p, dtype) -> _Carry`` of the shapes of one row's carry
    carry_shapes: Any


@functools.lru_cache(maxsize=16)
def _programs(spec: ModelSpec, rtol: float, atol: float) -> _Programs:
    """The segment and work-queue programs, jitted for ``spec`` and the tolerances (shapes: jit's
    cache), and the shapes of their carry for ``p`` parameters (``carry_shapes(p)``)."""
    solver = fused_lm(spec, rtol, atol, step_cap=None)

    def normal(u, geom, rows):
        return batched_normal_equations(
            spec, u, _geometry_of(geom), rows.y, rows.sqrt_w, rows.free, rows.fixed
        )

    def state_of(u, carry):
        # only unfinished rows enter a segment, and a step sets the result of every row it takes
        stepped = jax.vmap(lambda c: _State(**c._asdict(), result=optx.RESULTS.successful))(carry)
        return _rows_where(carry.pending, jax.vmap(solver.pending_state)(u), stepped)

    def steps_of(capped, geom, rows, u, st, steps):
        """``steps`` steps of every row of ``(u, st)``; a row that has stopped stays as it is."""

        def one_step(_, c):
            u, st = c
            delta, ok = jax.vmap(capped.propose)(u, st)
            cost, a, g = normal(u + delta, geom, rows)
            u_next, new = jax.vmap(capped.advance)(u, st, delta, ok, cost, a, g)
            return _rows_where(st.terminate, u, u_next), _rows_where(st.terminate, st, new)

        return jax.lax.fori_loop(0, steps, one_step, (u, st))

    @jit
    def segment(u, carry, geom, rows, cap, steps):
        capped = eqx.tree_at(lambda s: s.step_cap, solver, cap)
        u, st = steps_of(capped, geom, rows, u, state_of(u, carry), steps)
        return u, _carry_of(st), _result_code(st.result)

    queue = jit(_queue_of(solver, steps_of), static_argnums=5)

    @functools.lru_cache(maxsize=8)  # a trace of the solver's init: milliseconds, every solve
    def carry_shapes(p: int, dtype) -> _Carry:
        return jax.eval_shape(lambda u: _carry_of(solver.pending_state(u)), jax.ShapeDtypeStruct((p,), dtype))

    key = f"{_spec_key(spec)}|{rtol!r}|{atol!r}"
    return _Programs(
        _cached("lockstep-segment", key, segment), _cached("lockstep-queue", key, queue), carry_shapes
    )


#: Rows per call of the work queue, in chunks (its slots); a batch's last block goes through it
#: if it holds at least :data:`QUEUE_CHUNKS` chunks of rows.
QUEUE_BLOCK = 8
QUEUE_CHUNKS = 2
#: Steps the work queue's slots take between two refills (a row that stops mid-way idles for the
#: rest of them; a refill gathers a slot's rows and scatters its answers).
QUEUE_STEPS = 2
#: The work queue hands its last rows over once at most 1 / QUEUE_HANDOVER of its slots are
#: busy: a step of the slot set costs the same with one busy row as with all of them.
QUEUE_HANDOVER = 2


def _queue_of(solver, steps_of):
    """The work-queue program: R rows solved from their starts through ``slots`` row slots.

    ``slots`` rows advance together :data:`QUEUE_STEPS` steps at a time; after each such segment
    the rows that have stopped (their own tests, or ``cap`` steps) write their answer out and their
    slots take the next rows not yet started (a cumulative sum over the free slots and a gather),
    all inside one ``while_loop``: one dispatch for a block of thousands of rows, and every step
    of a full slot set is a step some row needs. Once no row is left to start and at most
    ``1 / QUEUE_HANDOVER`` of the slots are busy (:data:`QUEUE_HANDOVER`), the program writes
    the busy rows' state out and stops; the caller finishes them in small chunks
    (:func:`solve_rows`). A row's iterates depend on its own data only, whatever slot it runs in
    and whichever rows share the segment.

    Arguments: ``u`` (R', P) starts, ``rows`` (R', ...) with R' >= R padded, ``n_rows`` = R (the
    padding is never started), ``cap`` the step limit, ``slots`` static. Returns ``(u, carry,
    code)`` of all R' rows (padding: zeros).
    """

    def queue(u_all, geom, rows_all, n_rows, cap, slots):
        capped = eqx.tree_at(lambda s: s.step_cap, solver, cap)
        r_pad, p = u_all.shape
        empty = jnp.int32(r_pad)  # the slot's row when it holds none (scatters to it are dropped)
        fresh = jax.vmap(solver.pending_state)(jnp.zeros((slots, p), u_all.dtype))
        idle = dataclasses.replace(fresh, terminate=jnp.ones(slots, bool), pending=jnp.zeros(slots, bool))
        zeros = lambda x: jnp.zeros((r_pad, *x.shape[1:]), x.dtype)  # noqa: E731
        out0 = (
            jnp.zeros_like(u_all),
            jax.tree_util.tree_map(zeros, _carry_of(idle)),
            jnp.zeros(r_pad, jnp.int32),
        )
        take = lambda a, i: jnp.take(a, i, axis=0, mode="clip")  # noqa: E731

        def write(out, row, mask, u, st):
            """Rows ``row`` of ``out`` set to the slots' ``u, st`` where ``mask``."""
            at = jnp.where(mask, row, empty)
            put = lambda o, v: o.at[at].set(v, mode="drop")  # noqa: E731
            return (
                put(out[0], u),
                jax.tree_util.tree_map(put, out[1], _carry_of(st)),
                put(out[2], _result_code(st.result)),
            )

        def refill(row, u, st, data, start):
            """The free slots take the next rows from ``start`` on."""
            free = row == empty
            new = start + jnp.cumsum(free, dtype=jnp.int32) - 1
            got = free & (new < n_rows)
            at = jnp.where(got, new, 0)
            row = jnp.where(got, new, row)
            u = _rows_where(got, take(u_all, at), u)
            data = jax.tree_util.tree_map(lambda a, d: _rows_where(got, take(a, at), d), rows_all, data)
            st = _rows_where(got, jax.vmap(solver.pending_state)(u), st)
            return row, u, st, data, jnp.minimum(start + jnp.sum(free, dtype=jnp.int32), n_rows)

        def more(c):
            row, start = c[0], c[4]
            return (start < n_rows) | (jnp.sum(row != empty) * QUEUE_HANDOVER > slots)

        def body(c):
            row, u, st, data, start, out = c
            row, u, st, data, start = refill(row, u, st, data, start)
            u, st = steps_of(capped, geom, data, u, st, QUEUE_STEPS)
            done = (row != empty) & (st.terminate | (st.num_steps >= cap))
            out = write(out, row, done, u, st)
            return jnp.where(done, empty, row), u, st, data, start, out

        data0 = jax.tree_util.tree_map(lambda a: take(a, jnp.zeros(slots, jnp.int32)), rows_all)
        init = (jnp.full(slots, empty), jnp.zeros((slots, p), u_all.dtype), idle, data0, jnp.int32(0), out0)
        row, u, st, _, _, out = jax.lax.while_loop(more, body, init)
        return write(out, row, row != empty, u, st)

    return queue


def _rows_where(mask: jax.Array, a: Any, b: Any) -> Any:
    """``a`` on the rows (leading axis) where ``mask``, else ``b`` (arrays or trees of them)."""
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(jnp.reshape(mask, mask.shape + (1,) * (x.ndim - 1)), x, y), a, b
    )


def _spec_key(spec: ModelSpec) -> str:
    return f"{spec.n_channels}|{spec.variant}"


def _cached(name: str, static: str, program):
    """``program`` through :mod:`brdf_fit.fitting._program_cache` when it is on (the CLI: a new
    process loads the compiled program instead of tracing and compiling it), else as it is;
    ``static`` names everything the program closes over."""

    def call(*args):
        from brdf_fit.fitting import _program_cache as program_cache

        if program_cache.enabled():
            return program_cache.call(name, static, program, *args)
        return program(*args)

    call.program = program  # the jitted function (its lowering and size: scripts/bench_fit.py)
    return call


#: Rows per compiled call when few are left (the other size is the full chunk): a pass over
#: them costs a few of these small calls instead of a padded full chunk, and each runs
#: :data:`SMALL_STEPS` steps (the rows left are the slow ones; a call costs more than their steps).
SMALL_CHUNK = 64
SMALL_STEPS = 4 * SEGMENT_STEPS
#: Tables per call of the start, active-set and answer programs when few are left (one table's
#: fit() among them).
SMALL_TABLES = 8


def _plan(
    rows: np.ndarray, chunk: int, small: int = SMALL_CHUNK, full_from: int | None = None
) -> list[tuple[np.ndarray, int]]:
    """``rows`` cut into ``(indices, size)`` calls of two compiled sizes: full chunks while more
    than ``full_from`` rows are left (default: ``chunk // 8``), chunks of ``small`` for the last
    few (one compilation per size, whatever the number of rows; a row's answer does not depend on
    the size of the batch it came in)."""
    full_from = chunk // 8 if full_from is None else full_from
    out = []
    k = 0
    while k < rows.size:
        left = rows.size - k
        size = chunk if left > max(full_from, small) else min(small, chunk)
        out.append((rows[k : k + size], size))
        k += size
    return out


def solve_rows(
    spec: ModelSpec,
    geom: Geometry,
    u0: np.ndarray,
    rows: dict[str, np.ndarray],
    rtol: float,
    atol: float,
    max_steps: int,
    chunk: int | None = None,
    devices: list | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Solve R independent rows from ``u0`` (R, P) in lockstep: ``(u, code, steps, cost)``.

    ``rows``: ``y, sqrt_w`` (R, N, C), ``free, fixed`` (R, P), NumPy. ``chunk`` rows (default: at
    most :data:`CHUNK_VALUES` values) advance together. Blocks of :data:`QUEUE_BLOCK` chunks of
    rows go through the work queue (:func:`_queue_of`, ``chunk`` slots; a last block only if it
    holds :data:`QUEUE_CHUNKS` chunks). The rows it hands back and those of smaller batches
    advance :data:`SEGMENT_STEPS` steps at a time in chunks; after each segment the rows that
    have stopped drop out and the rest are packed into chunks again (copies of the last row fill
    a chunk, dropped). The blocks, and the chunks of a pass, go round the ``devices`` (default:
    the default device), all dispatched before any is read.
    """
    r_count = u0.shape[0]
    n_values = rows["y"].shape[1] * rows["y"].shape[2]
    chunk = max(SMALL_CHUNK, CHUNK_VALUES // n_values) if chunk is None else max(1, int(chunk))
    devices = [jax.devices()[0]] if not devices else list(devices)
    segment, queue, carry_shapes = _programs(spec, float(rtol), float(atol))
    cap = np.asarray(max_steps, np.int32)
    u = np.array(u0)

    def gather(idx: np.ndarray, size: int, k: int):
        """The chunk's row indices (the last repeated to ``size``) and a placement on its device."""
        sel = np.concatenate([idx, np.repeat(idx[-1:], size - idx.size)])
        device = devices[k % len(devices)]
        # one device: NumPy arguments go to jit as they are (its fast path)
        place = (lambda x: x) if len(devices) == 1 else (lambda x: jax.device_put(x, device))
        return sel, place, place(_Rows(**{name: _take_rows(v, sel) for name, v in rows.items()}))

    # every row starts pending: its first step evaluates the start (FusedLevenbergMarquardt.init)
    state = _Carry(
        *(np.zeros((r_count, *v.shape), v.dtype) for v in carry_shapes(u.shape[1], u.dtype))
    )._replace(pending=np.ones(r_count, bool))
    code = np.zeros(r_count, np.int32)
    pending = np.arange(r_count)
    # blocks of QUEUE_BLOCK chunks through the work queue (one compiled shape); a last block of
    # fewer than QUEUE_CHUNKS chunks joins the queue's last rows in the chunks below
    block = QUEUE_BLOCK * chunk
    blocks = [pending[k : k + block] for k in range(0, r_count, block)]
    blocks = [b for b in blocks if b.size >= QUEUE_CHUNKS * chunk]
    calls = []
    for k, part in enumerate(blocks):
        sel, place, data = gather(part, block, k)
        calls.append((part, queue(place(u[sel]), place(geom), data, np.int32(part.size), cap, chunk)))
    for part, (u_out, carry, c) in calls:
        u[part] = np.asarray(u_out)[: part.size]
        _scatter(state, carry, part)
        code[part] = np.asarray(c)[: part.size]
    pending = pending[~state.terminate & (state.num_steps < max_steps)]
    while pending.size:
        calls = []  # the chunks of a pass, dispatched before any is read
        # a full chunk only while at least half full: a step of the small chunk's rows costs
        # little more than of a full chunk's (64 rows of 64 samples: 1.14 against 0.96 us a
        # row), a half-empty full chunk's twice
        for k, (idx, size) in enumerate(_plan(pending, chunk, full_from=chunk // 2)):
            sel, place, data = gather(idx, size, k)
            steps = np.int32(SEGMENT_STEPS if size == chunk else SMALL_STEPS)
            carry = place(jax.tree_util.tree_map(lambda v: v[sel], state))  # noqa: B023
            calls.append((idx, segment(place(u[sel]), carry, place(geom), data, cap, steps)))
        for idx, (u_out, carry, c) in calls:
            u[idx] = np.asarray(u_out)[: idx.size]
            _scatter(state, carry, idx)
            code[idx] = np.asarray(c)[: idx.size]
        pending = pending[~state.terminate[pending] & (state.num_steps[pending] < max_steps)]
    finite = np.all(np.isfinite(u), axis=1) & np.isfinite(state.cost)
    code = np.where(finite, code, int(NONFINITE))
    return u, code.astype(np.int32), state.num_steps.astype(np.int32), state.cost


def _take_rows(v: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``v[idx]``, as a view where ``idx`` is a run of consecutive rows (a batch's first solve, a
    block of the work queue, the full chunks of the start, active-set and answer programs): a copy
    of the 16,384 x 64 values of a per-texel batch, and of their weights, costs milliseconds each
    time."""
    if idx.size and idx[-1] - idx[0] == idx.size - 1 and np.all(np.diff(idx) == 1):
        return v[idx[0] : idx[-1] + 1]
    return v[idx]


def _scatter(state: Any, new: Any, idx: np.ndarray) -> None:
    """Write the first ``idx.size`` rows of the chunk's ``new`` state into rows ``idx`` of ``state``."""
    for mine, theirs in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(new), strict=True):
        mine[idx] = np.asarray(theirs)[: idx.size]


def fit_tables(
    cfg: engine.EngineConfig,
    wi: np.ndarray,
    wo: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    free_user: np.ndarray,
    fixed_vals: np.ndarray,
    m_grid: np.ndarray,
    n_grid: np.ndarray,
    robust: bool,
    theta_init: np.ndarray | None = None,
    devices: list | None = None,
    step_cap: int | None = None,
) -> engine.TableFit:
    """:func:`brdf_fit.fitting._engine.fit_table` of B tables ``y, w`` (B, N, C) at one geometry,
    solved in lockstep (module docstring); NumPy arrays with a leading axis B.

    ``theta_init`` (B, K, P): the starts when not ``cfg.grid``; ``devices``: those the solver's
    chunks go round (:func:`solve_rows`); ``step_cap``: steps per solve, at most ``cfg.max_steps``.
    """
    spec, p = cfg.spec, cfg.spec.size
    dtype = np.dtype(y.dtype)
    b = y.shape[0]
    geom = _geometry(jnp.asarray(wi, dtype), jnp.asarray(wo, dtype))
    sqrt_w = np.sqrt(w)
    free_user = np.asarray(free_user, bool)
    fixed_vals = np.asarray(fixed_vals, dtype)
    if cfg.grid:
        theta0, real = _grid_starts(cfg, geom, y, sqrt_w, free_user, fixed_vals, m_grid, n_grid)
        # the next grid points, for the tables whose every start failed
        (theta0, spare), (real, spare_real) = (
            (v[:, : cfg.k_starts], v[:, cfg.k_starts :]) for v in (theta0, real)
        )
    else:
        theta0 = np.where(free_user, np.asarray(theta_init, dtype), fixed_vals)
        real = np.ones(theta0.shape[:2], bool)
        spare, spare_real = theta0[:, :0], real[:, :0]
    k = theta0.shape[1]
    # a kd or ks that the closed-form solve put at 0 starts held at the bound (as in the engine)
    free0 = free_user[None, None, :] & ~((theta0 == 0) & (np.arange(p) >= 2))
    table_of = np.repeat(np.arange(b), k)
    max_steps = cfg.max_steps if step_cap is None else min(int(step_cap), cfg.max_steps)

    def solve(theta, free, tables):
        fixed = np.where(free, 0.0, theta).astype(dtype)
        u0 = to_unconstrained(theta, free, lower=spec.n_lower)
        rows = {
            "y": _take_rows(y, tables),
            "sqrt_w": _take_rows(sqrt_w, tables),
            "free": free,
            "fixed": fixed,
        }
        u, code, steps, cost = solve_rows(
            spec, geom, u0, rows, cfg.rtol, cfg.atol, max_steps, devices=devices
        )
        return to_constrained(u, free, fixed, lower=spec.n_lower), code, steps, cost

    th, code_k, steps_k, cost_k = solve(theta0.reshape(-1, p), free0.reshape(-1, p), table_of)
    th, code_k, steps_k, cost_k = (v.reshape(b, k, *v.shape[1:]) for v in (th, code_k, steps_k, cost_k))
    best = np.asarray(_best_starts(jnp.asarray(code_k), jnp.asarray(cost_k), jnp.asarray(real)))
    pick = np.arange(b), best
    theta, free, code = th[pick], free0[pick], code_k[pick]
    steps = np.sum(np.where(real, steps_k, 0), axis=1).astype(np.int32)
    rounds = np.zeros(b, np.int32)
    log = engine.StartLog(
        theta0=theta0, theta=th, cost=np.where(np.isfinite(cost_k), cost_k, np.inf), code=code_k, real=real
    )
    # a second chance only for the tables whose starts all failed (not those stopped at the step
    # limit, which need steps rather than starts) or slid to the n limit: the next RETRY_STARTS
    # grid points
    failed = np.isin(code, [int(FAILED), int(NONFINITE)])
    failed |= _ran_to_the_n_limit(spec, theta, free)
    again = np.flatnonzero(failed & np.any(spare_real, axis=1))
    if again.size:
        r = spare.shape[1]
        free_r = free_user[None, None, :] & ~((spare[again] == 0) & (np.arange(p) >= 2))
        th_r, code_r, steps_r, cost_r = solve(
            spare[again].reshape(-1, p), free_r.reshape(-1, p), np.repeat(again, r)
        )
        th_r, code_r, steps_r, cost_r = (
            v.reshape(again.size, r, *v.shape[1:]) for v in (th_r, code_r, steps_r, cost_r)
        )
        # the first answer competes with the new ones (it comes first, so it wins ties)
        cand = [
            np.concatenate([x[:, None], y_], axis=1)
            for x, y_ in ((theta[again], th_r), (free[again], free_r))
        ]
        c_code = np.concatenate([code[again, None], code_r], axis=1)
        c_cost = np.concatenate([cost_k[again, best[again], None], cost_r], axis=1)
        c_real = np.concatenate([np.ones((again.size, 1), bool), spare_real[again]], axis=1)
        pick_r = np.asarray(_best_starts(jnp.asarray(c_code), jnp.asarray(c_cost), jnp.asarray(c_real)))
        rows_r = np.arange(again.size), pick_r
        theta[again], free[again], code[again] = cand[0][rows_r], cand[1][rows_r], c_code[rows_r]
        steps[again] += np.sum(np.where(spare_real[again], steps_r, 0), axis=1).astype(np.int32)
    # the active set (as the engine's rounds): hold or release the bounds at each table's answer
    # and re-solve the tables whose bounds changed, up to cfg.rounds times
    rows_all = (y, sqrt_w)
    going = np.ones(b, bool)
    for i in range(cfg.rounds + 1):
        idx = np.flatnonzero(going)
        theta1, free1, changed = _by_tables(
            _active_program(spec), (theta[idx], free[idx]), rows_all, idx, geom, free_user, fixed_vals
        )
        rounds[idx] += (i < cfg.rounds) & np.all(np.isfinite(theta[idx]), axis=1)
        again = changed & (i < cfg.rounds)
        going[idx] = again
        if not again.any():
            break
        sel = idx[again]
        th2, code2, steps2, _ = solve(theta1[again], free1[again], sel)
        theta[sel], free[sel], code[sel] = th2, free1[again], code2
        steps[sel] += steps2
    ans = _answers(cfg, theta, free, code, rows_all, geom, free_user, fixed_vals, robust)
    return engine.TableFit(answer=ans, steps=steps, rounds=rounds, starts=log, capped=np.zeros(b, bool))


def _answers(cfg, theta, free, code, rows_all, geom, free_user, fixed_vals, robust) -> engine.Answer:
    """The answers of all tables (:func:`brdf_fit.fitting._engine.answer`). With few parameters
    their covariance comes from the Gram matrix (``gauss_newton_stats(gram=True)``, a fraction
    of the QR's time over many small tables); the tables whose condition number is too large for
    it (:func:`~brdf_fit.fitting._covariance.gram_untrusted`) get the answer of the QR program
    instead, which is compiled only when some table needs it. Both programs compute everything
    else alike, so only the covariance differs, to about ``cond^2 eps`` where the Gram's is kept."""
    per_table, everything = (theta, free, code), np.arange(theta.shape[0])
    extra = (geom, free_user, fixed_vals, robust)
    if cfg.spec.size > GRAM_MAX_PARAMETERS:
        return _by_tables(_answer_program(cfg), per_table, rows_all, everything, *extra)
    ans = _by_tables(
        _answer_program(dataclasses.replace(cfg, gram=True)), per_table, rows_all, everything, *extra
    )
    again = np.flatnonzero(gram_untrusted(ans.stats.condition_number))
    if again.size:
        qr = dataclasses.replace(cfg, gram=False)
        fixed = _by_tables(_answer_program(qr), tuple(v[again] for v in per_table), rows_all, again, *extra)
        for mine, theirs in zip(
            jax.tree_util.tree_leaves(ans), jax.tree_util.tree_leaves(fixed), strict=True
        ):
            mine[again] = theirs
    return ans


def _ran_to_the_n_limit(spec: ModelSpec, theta: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Tables whose free n ran past the init grid's limit column (F = 1 at every angle).

    The limit is where data whose lobe does not brighten towards grazing angles have their
    optimum, but it is also a plateau that a start near it slides onto from a basin at a finite n:
    per-texel fits of 64 samples with 2 % noise (the peer's texel recipe) stopped there at a cost
    1.02-5.3 times that at the truth for 20 of 16,384 texels, all with n between 1.6 and 2.0.
    Those tables get the retry's grid points too; their first answer still wins a tie.
    """
    if spec.conductor or spec.fresnel == "none":
        return np.zeros(theta.shape[0], bool)
    return free[:, 1] & (theta[:, 1] > 10 * N_LIMIT_COLUMN)


_best_starts = _cached("lockstep-best", "", jit(jax.vmap(engine.best_start)))


def _by_tables(program, per_table, rows_all, tables, geom, free_user, fixed_vals, *extra):
    """``program(*per_table, geom, rows, *extra)`` over the ``tables`` in chunks of one compiled
    size (at most :data:`CHUNK_VALUES` values each); NumPy outputs in the order of ``tables``."""
    y, sqrt_w = rows_all
    chunk = max(SMALL_TABLES, CHUNK_VALUES // (y.shape[1] * y.shape[2]))
    parts: list = []
    for part, size in _plan(np.arange(tables.size), chunk, SMALL_TABLES):
        sel = np.concatenate([part, np.repeat(part[-1:], size - part.size)])
        t = tables[sel]
        rows = _Rows(
            y=_take_rows(y, t),
            sqrt_w=_take_rows(sqrt_w, t),
            free=np.broadcast_to(free_user, (size, free_user.size)),
            fixed=np.broadcast_to(fixed_vals, (size, fixed_vals.size)),
        )
        out = program(*(v[sel] for v in per_table), geom, rows, *(np.asarray(e) for e in extra))
        parts.append((part.size, out))  # all dispatched before any is read
    parts = [jax.tree_util.tree_map(lambda v: np.asarray(v)[:n], out) for n, out in parts]  # noqa: B023
    return jax.tree_util.tree_map(lambda *vs: np.concatenate(vs), *parts)


_geometry = _cached(
    "lockstep-geometry",
    "",
    jit(lambda wi, wo: _Geom(**{f: getattr(geometry_terms(wi, wo), f) for f in _Geom._fields})),
)


def _grid_starts(cfg, geom, y, sqrt_w, free_user, fixed_vals, m_grid, n_grid):
    """``(theta0 (B, K, P), real (B, K))``: the best ``cfg.k_starts`` grid points of each table,
    in chunks of tables whose grids hold at most :data:`GRID_POINTS` points (a larger chunk's
    intermediate arrays leave the cache: 16,384 tables at once take several times as long)."""
    # the l2 losses' linear weights do not depend on the data: equal weights give equal sums
    shared = cfg.spec.loss in ("l2", "cosine_l2") and bool(np.all(sqrt_w == sqrt_w[:1]))
    run = _grid_program(cfg.spec, cfg.k_starts + RETRY_STARTS, shared)
    b = y.shape[0]
    chunk = max(SMALL_TABLES, GRID_POINTS // (np.size(m_grid) * len(n_grid)))
    held = [jnp.asarray(v) for v in (free_user, fixed_vals, m_grid, n_grid)]
    calls = []  # all dispatched before any is read: the host gathers the next while one runs
    for part, size in _plan(np.arange(b), chunk, SMALL_TABLES):
        sel = np.concatenate([part, np.repeat(part[-1:], size - part.size)])
        calls.append((part.size, run(geom, _take_rows(y, sel), _take_rows(sqrt_w, sel), *held)))
    theta0, real = ([np.asarray(out[i])[:n] for n, out in calls] for i in (0, 1))
    return np.concatenate(theta0), np.concatenate(real)


@functools.lru_cache(maxsize=16)
def _grid_program(spec: ModelSpec, k_starts: int, shared_weights: bool):
    @jit
    def run(geom, y, sqrt_w, free, fixed, m_grid, n_grid):
        if shared_weights:
            sqrt_w = sqrt_w[:1]
        w_lin = linear_weights(spec.loss, y[: sqrt_w.shape[0]], geom.cos_i[None, :]) * sqrt_w
        return grid_starts_shared(spec, _geometry_of(geom), y, w_lin, free, fixed, m_grid, n_grid, k_starts)

    return _cached("lockstep-grid", f"{_spec_key(spec)}|{k_starts}|{shared_weights}", run)


@functools.lru_cache(maxsize=16)
def _active_program(spec: ModelSpec):
    @jit
    def run(theta, free, geom, rows):
        def one(t, f, y1, w1, fu, fx):
            base = ProblemData(geom=_geometry_of(geom), y=y1, sqrt_w=w1, free=fu, theta_fixed=fx)
            finite = jnp.all(jnp.isfinite(t))
            r, jac = residuals_and_jacobian_theta(spec, engine._safe(t), base)
            t1, f1, changed = engine.active_set_update(t, jac, r, f, ~fu, xp=jnp)
            return t1, f1, changed & finite

        return jax.vmap(one)(theta, free, rows.y, rows.sqrt_w, rows.free, rows.fixed)

    return _cached("lockstep-active", _spec_key(spec), run)


@functools.lru_cache(maxsize=16)
def _answer_program(cfg: engine.EngineConfig):
    @jit
    def run(theta, free, code, geom, rows, robust):
        def one(t, f, cd, y1, w1, fu, fx):
            base = ProblemData(geom=_geometry_of(geom), y=y1, sqrt_w=w1, free=fu, theta_fixed=fx)
            return engine.answer(cfg, base, t, f, cd, robust)

        return jax.vmap(one)(theta, free, code, rows.y, rows.sqrt_w, rows.free, rows.fixed)

    key = f"{_spec_key(cfg.spec)}|{cfg.lapack}|{cfg.gram}|{cfg.jacobian}"
    return _cached("lockstep-answer", key, run)
