"""Automatic starting points: a grid over (m, n) with Kd, Ks solved in closed form.

For fixed ``m`` and ``n`` the Cook-Torrance model ``f = a kd + b ks`` is linear in the per-channel
``kd`` and ``ks`` (:func:`brdf_fit.physics.linear_basis_terms`; ``b = F D g`` stays factored here). At every
point of a grid of ``m`` (log-spaced) and ``n`` the fitter solves, per channel, the two-unknown
non-negative least-squares problem

    min_{kd, ks >= 0}  sum_i  w_i^2 (a_i kd + b_i ks - y_i)^2

exactly (the unconstrained 2x2 solution if it is feasible, else the best of the one-variable
solutions on the faces kd = 0, ks = 0 and the corner), with ``w`` the loss's linearisation
(:func:`brdf_fit.fitting.linear_weights`: ``cos_i / (1 + y cos_i)`` for the log loss, so the linear
problem is the first-order expansion of the log residual around the data). Each grid point is
scored with that linearised cost, and the nonlinear solve starts from the best few local minima of
the score. Because ``b = F(n) D(m) g`` factors into a term per n, one per m and one per sample, all
the sums over the samples are a handful of matrix products (``einsum``): the whole grid costs about
as much as a few evaluations of the model. Nothing is random: the same table gives the same starts.

A conductor (``fresnel="conductor"``) has two Fresnel parameters, the complex index ``n + i k``.
Its grid keeps the same two axes: the second one runs over (n, k) pairs, an array (Nn, 2)
(:data:`DEFAULT_CONDUCTOR_GRID`, the product of :data:`CONDUCTOR_N_VALUES` and
:data:`CONDUCTOR_K_VALUES` flattened with k varying fastest), so that ``F`` is still one factor per
column and the same compiled scan serves both forms. Neighbours along that axis are neighbours in
k at one n (and, at the ends of the k runs, jumps in n): a "local minimum" of the score is then
local in m and k only, which makes more grid points candidates, never fewer.

References
----------
- Lawson, C. L. & Hanson, R. J. 1974. *Solving Least Squares Problems*, ch. 23 (NNLS: the
  solution lies on the face of the feasible set whose unconstrained optimum is feasible).
- Golub, G. & Pereyra, V. 2003. "Separable nonlinear least squares: the variable projection
  method and its applications". Inverse Problems 19(2) (eliminating the linear parameters).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit.fitting._problem import Geometry, ModelSpec, ProblemData
from brdf_fit.physics import beckmann_ndf_tan2, diffuse_basis

__all__ = [
    "CONDUCTOR_K_VALUES",
    "CONDUCTOR_N_VALUES",
    "DEFAULT_CONDUCTOR_GRID",
    "DEFAULT_M_GRID",
    "DEFAULT_N_GRID",
    "DIELECTRIC_N_VALUES",
    "N_LIMIT_COLUMN",
    "default_n_grid",
    "distinct_grid",
    "grid_cost_shared",
    "grid_scan",
    "grid_starts_shared",
    "nnls2",
    "select_starts",
    "select_starts_jax",
]

#: Beckmann m of the grid: 34 log-spaced values over 5e-4 .. 1 (10 per decade). Down to 5e-4 so
#: that a mirror-like lobe (m = 1e-3) has a grid point within a factor 1.3: with 0.005 the lowest
#: point, LM runs to max_steps with n -> 2e8 (tests/test_stability.py, mirror_m_1e-3).
DEFAULT_M_GRID = tuple(float(x) for x in np.geomspace(5e-4, 1.0, 34))
#: Relative indices n of dielectrics on the grid, from water to high-index coatings and beyond.
DIELECTRIC_N_VALUES = (1.15, 1.3, 1.5, 1.8, 2.3, 3.2, 5.0, 10.0)
#: The grid's column for the limit n -> inf, where F = 1 at every angle (1 - F ~ 4 cos / n: within
#: 0.4 % of it here). Data whose lobe does not brighten towards grazing angles have their optimum
#: there, and from the dielectric columns alone LM can settle in a local minimum near n = 4.5
#: with a cost 1.4-1.7 times higher (Cornell geometry, F = 1 data with 2 % noise).
N_LIMIT_COLUMN = 1e3
#: Relative index n of the grid.
DEFAULT_N_GRID = (*DIELECTRIC_N_VALUES, N_LIMIT_COLUMN)
#: Real part n of a conductor's complex index on the grid: metals at visible wavelengths run from
#: silver's 0.12 to chromium's 4.4 (Tungsten's ComplexIorData, as in ``brdf-fit fit --ior``).
CONDUCTOR_N_VALUES = (0.2, 0.5, 1.0, 1.5, 2.5)
#: Extinction coefficient k on the grid: 1.6 (gold, blue) to 9.2 (aluminium, red), and a weakly
#: absorbing 0.5.
CONDUCTOR_K_VALUES = (0.5, 2.0, 4.0, 8.0)
#: The (n, k) pairs of the conductor grid, shape (20, 2), k varying fastest.
DEFAULT_CONDUCTOR_GRID = tuple((n, k) for n in CONDUCTOR_N_VALUES for k in CONDUCTOR_K_VALUES)


def default_n_grid(fresnel: str) -> tuple:
    """The grid of the Fresnel axis: :data:`DEFAULT_N_GRID` (values of n) or, for a conductor,
    :data:`DEFAULT_CONDUCTOR_GRID` ((n, k) pairs)."""
    return DEFAULT_CONDUCTOR_GRID if fresnel == "conductor" else DEFAULT_N_GRID


def nnls2_from_sums(
    s_aa: jax.Array,
    s_ab: jax.Array,
    s_bb: jax.Array,
    s_ay: jax.Array,
    s_by: jax.Array,
    kd_free: jax.Array,
    ks_free: jax.Array,
    kd0: jax.Array,
    ks0: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """:func:`nnls2` from the weighted sums ``s_aa = sum w^2 a^2``, ... (any common shape).

    Returns ``(kd, ks, q)`` with ``q`` the objective without its constant ``sum w^2 y^2``.
    """
    tiny = jnp.finfo(jnp.result_type(s_aa)).tiny
    kd_hold = jnp.where(kd_free, 0.0, kd0)
    ks_hold = jnp.where(ks_free, 0.0, ks0)
    # The corner, both held: q(kd_hold, ks_hold), always a candidate.
    q_hold = kd_hold * (kd_hold * s_aa + 2 * ks_hold * s_ab - 2 * s_ay)
    q_hold = q_hold + ks_hold * (ks_hold * s_bb - 2 * s_by)
    # Both free: the 2x2 normal equations; det > 0 unless a and b are parallel on the data.
    det = s_aa * s_bb - s_ab * s_ab
    det_ok = det > 1e-12 * s_aa * s_bb + tiny
    inv_det = 1.0 / jnp.where(det_ok, det, 1.0)
    kd_a = (s_ay * s_bb - s_by * s_ab) * inv_det
    ks_a = (s_by * s_aa - s_ay * s_ab) * inv_det
    ok_a = kd_free & ks_free & det_ok & (kd_a >= 0) & (ks_a >= 0)
    # At a stationary point x = A^-1 s of q(x) = x.A x - 2 s.x the objective is -s.x: the
    # objective of each candidate costs a few operations instead of a quadratic form (the grid
    # evaluates it at every point of every table, the solutions only at the chosen few).
    q_a = -(kd_a * s_ay + ks_a * s_by)
    # Faces: one of them held (at 0 or at the user's value), the other the 1-D optimum clipped at 0,
    # where q = -kd r + q(0, ks_hold) (r the face's right-hand side) both at the optimum and at 0.
    r_b = s_ay - ks_hold * s_ab
    kd_b = jnp.maximum(r_b / jnp.maximum(s_aa, tiny), 0.0)
    q_b = ks_hold * (ks_hold * s_bb - 2 * s_by) - kd_b * r_b
    r_c = s_by - kd_hold * s_ab
    ks_c = jnp.maximum(r_c / jnp.maximum(s_bb, tiny), 0.0)
    q_c = kd_hold * (kd_hold * s_aa - 2 * s_ay) - ks_c * r_c
    best_kd = jnp.broadcast_to(kd_hold, kd_a.shape)
    best_ks = jnp.broadcast_to(ks_hold, kd_a.shape)
    best_q = jnp.broadcast_to(q_hold, kd_a.shape)
    cands = [
        (kd_a, ks_a, q_a, ok_a),
        (kd_b, ks_hold, q_b, kd_free),
        (kd_hold, ks_c, q_c, ks_free),
    ]
    for kd_c, ks_cand, q_cand, ok in cands:
        qc = jnp.where(ok, q_cand, jnp.inf)
        better = qc < best_q
        best_kd = jnp.where(better, kd_c, best_kd)
        best_ks = jnp.where(better, ks_cand, best_ks)
        best_q = jnp.minimum(qc, best_q)
    return best_kd, best_ks, best_q


def nnls2(
    a: jax.Array,
    b: jax.Array,
    y: jax.Array,
    w: jax.Array,
    kd_free: jax.Array,
    ks_free: jax.Array,
    kd0: jax.Array,
    ks0: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Per-channel ``argmin_{kd, ks >= 0} sum w^2 (a kd + b ks - y)^2`` in closed form.

    ``a, b``: (N,); ``y, w``: (N, C); ``kd_free, ks_free``: (C,) bool (a held value is ``kd0`` /
    ``ks0``, shape (C,), used as given). Returns ``(kd, ks)`` of shape (C,).
    """
    w2 = w * w
    sums = (
        jnp.sum(w2 * (a * a)[:, None], axis=0),
        jnp.sum(w2 * (a * b)[:, None], axis=0),
        jnp.sum(w2 * (b * b)[:, None], axis=0),
        jnp.sum(w2 * a[:, None] * y, axis=0),
        jnp.sum(w2 * b[:, None] * y, axis=0),
    )
    kd, ks, _ = nnls2_from_sums(*sums, kd_free, ks_free, kd0, ks0)
    return kd, ks


def grid_scan(
    spec: ModelSpec,
    data: ProblemData,
    w_lin: jax.Array,
    m_grid: jax.Array,
    n_grid: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Score every ``(m, n)`` of the grid; returns ``(cost (Nm, Nn), theta (Nm, Nn, P))``.

    ``w_lin`` (N, C) are the linearised loss weights (times ``sqrt_w``); the score is the
    linearised cost ``1/2 sum w^2 (f - y)^2`` at the grid point's kd, ks, which is what the
    closed-form solve minimises. Held m or n are taken from ``data.theta_fixed`` in place of the
    grid values. Written as a few matrix products: ``b = F(n) D(m) g`` separates into a factor
    per n, one per m and one per sample, so that every sum over the samples is an ``einsum``.

    For a conductor ``n_grid`` is (Nn, 2), (n, k) pairs (module docstring); a held n or k replaces
    its column.
    """
    m_grid, n_grid, f_n, a_n, d_m = _grid_axes(spec, data.geom, data.free, data.theta_fixed, m_grid, n_grid)
    w2 = w_lin * w_lin  # (N, C)
    g = data.geom.g_factor[:, None]
    y = data.y
    s_aa = jnp.einsum("ni,ic->nc", a_n * a_n, w2)[None]
    s_ay = jnp.einsum("ni,ic->nc", a_n, w2 * y)[None]
    s_ab = jnp.einsum("ni,mi,ic->mnc", a_n * f_n, d_m, w2 * g)
    s_bb = jnp.einsum("ni,mi,ic->mnc", f_n * f_n, d_m * d_m, w2 * g * g)
    s_by = jnp.einsum("ni,mi,ic->mnc", f_n, d_m, w2 * g * y)
    s_yy = jnp.sum(w2 * y * y, axis=0)
    sums = (s_aa, s_ab, s_bb, s_ay, s_by, s_yy)
    return _grid_points(spec, sums, data.free, data.theta_fixed, m_grid, n_grid)


def grid_starts_shared(
    spec: ModelSpec,
    geom: Geometry,
    y: jax.Array,
    w_lin: jax.Array,
    free: jax.Array,
    theta_fixed: jax.Array,
    m_grid: jax.Array,
    n_grid: jax.Array,
    k: int,
) -> tuple[jax.Array, jax.Array]:
    """The ``k`` starts of each of B tables at one geometry: ``theta0 (B, k, P), real (B, k)``.

    What :func:`grid_scan`, :func:`distinct_grid` and :func:`select_starts_jax` give each table
    (``real``: the grid point's score is finite), computed for all tables at once. ``y`` is
    (B, N, C), ``w_lin`` (B, N, C), or (1, N, C) when every table has the same weights (the ``l2``
    and ``cosine_l2`` losses of tables of equal weights): the sums that do not involve ``y`` are
    then computed once. The held parameters ``free, theta_fixed`` (P,) are the batch's.

    The factors of the grid (F per n, D per m, the geometry per sample) are the same for every
    table, so each weighted sum over the samples is one matrix product of the (Nm Nn, N) grid
    factors with the (N, B C) weighted data: a GEMM, where :func:`grid_scan` under ``vmap``
    would make B small products (measured: 1.5 s for 16,384 tables of 64 samples against tens of
    milliseconds). The grid is laid out grid-major, tables last, so that the selection's
    reductions over the grid are elementwise operations across the tables; only the score is
    evaluated at every point, kd and ks only at the chosen ones.
    """
    cost, sums = grid_cost_shared(spec, geom, y, w_lin, free, theta_fixed, m_grid, n_grid)
    nm, nn, b = cost.shape
    c = spec.n_channels
    cost = cost + distinct_grid(jnp.zeros((nm, nn)), free, n_grid)[:, :, None]
    idx = select_starts_jax(cost, k)  # (k, B)
    real = jnp.isfinite(jnp.take_along_axis(cost.reshape(nm * nn, b), idx, axis=0))

    def at_picks(v):  # (.., .., C, B or 1) -> (k, C, B)
        v = jnp.broadcast_to(v, (nm, nn, c, b)).reshape(nm * nn, c, b)
        return jnp.take_along_axis(v, idx[:, None, :], axis=0)

    held = [v[:, None] for v in _held_kd_ks(spec, free, theta_fixed)]  # (C, 1): tables last
    kd, ks, _ = nnls2_from_sums(*(at_picks(v) for v in sums[:5]), *held)  # (k, C, B)
    m_grid, n_grid = _held_axes(spec, free, theta_fixed, m_grid, n_grid)
    m0 = m_grid[idx // nn][:, None, :]  # (k, 1, B)
    n0 = n_grid[idx % nn]  # (k, B) or, for a conductor, (k, B, 2)
    if spec.conductor:
        parts = [m0, jnp.moveaxis(n0[..., :1], -1, 1), kd, ks, jnp.moveaxis(n0[..., 1:], -1, 1)]
    else:
        parts = [m0, n0[:, None, :], kd, ks]
    theta0 = jnp.concatenate(parts, axis=1)  # (k, P, B)
    return jnp.transpose(theta0, (2, 0, 1)), real.T


def grid_cost_shared(
    spec: ModelSpec,
    geom: Geometry,
    y: jax.Array,
    w_lin: jax.Array,
    free: jax.Array,
    theta_fixed: jax.Array,
    m_grid: jax.Array,
    n_grid: jax.Array,
) -> tuple[jax.Array, tuple[jax.Array, ...]]:
    """:func:`grid_scan`'s score of B tables, grid-major: ``cost (Nm, Nn, B)``, and the weighted
    sums ``(s_aa, s_ab, s_bb, s_ay, s_by, s_yy)`` it comes from, each broadcasting to
    (Nm, Nn, C, B) (see :func:`grid_starts_shared` for the arguments). The same sums as
    :func:`grid_scan`, up to the order of summation."""
    _, _, f_n, a_n, d_m = _grid_axes(spec, geom, free, theta_fixed, m_grid, n_grid)
    nm, nn = d_m.shape[0], f_n.shape[0]
    w2 = w_lin * w_lin  # (B, N, C)
    g = geom.g_factor[None, :, None]

    def per_n(k, v):  # (Nn, N) @ (N, C B) -> (1, Nn, C, B)
        return jnp.einsum("ni,bic->ncb", k, v)[None]

    def per_mn(k_n, k_m, v):  # (Nm Nn, N) @ (N, C B) -> (Nm, Nn, C, B)
        k = (k_m[:, None, :] * k_n[None, :, :]).reshape(nm * nn, -1)
        return jnp.einsum("ki,bic->kcb", k, v).reshape(nm, nn, v.shape[-1], v.shape[0])

    sums = (
        per_n(a_n * a_n, w2),
        per_mn(a_n * f_n, d_m, w2 * g),
        per_mn(f_n * f_n, d_m * d_m, w2 * g * g),
        per_n(a_n, w2 * y),
        per_mn(f_n, d_m, w2 * g * y),
        jnp.sum(w2 * y * y, axis=1).T[None, None],
    )
    held = [v[:, None] for v in _held_kd_ks(spec, free, theta_fixed)]  # (C, 1): tables last
    _, _, q = nnls2_from_sums(*sums[:5], *held)
    cost = 0.5 * jnp.sum(q + sums[5], axis=2)  # (Nm, Nn, B)
    return jnp.where(jnp.isfinite(cost), cost, jnp.inf), sums


def distinct_grid(cost: jax.Array, free: jax.Array, n_grid: jax.Array | None = None) -> jax.Array:
    """The grid score with the rows (held m) or columns (held n) that repeat the first left out
    (set to inf): held, they would make starts that are the same point.

    For a conductor's (n, k) columns (``n_grid`` of shape (Nn, 2)) a column repeats an earlier
    one when its free entries are equal to that one's (a held entry is the same in every column)."""
    nm, nn = cost.shape
    if n_grid is not None and n_grid.ndim == 2:
        nk_free = free[jnp.array([1, free.shape[0] - 1])]
        eff = jnp.where(nk_free, n_grid, 0.0)
        same = jnp.all(eff[:, None, :] == eff[None, :, :], axis=-1)  # (Nn, Nn)
        earlier = jnp.arange(nn)[None, :] < jnp.arange(nn)[:, None]
        columns = jnp.any(same & earlier, axis=1)
    else:
        columns = ~free[1] & (jnp.arange(nn) > 0)
    repeat = (~free[0] & (jnp.arange(nm) > 0))[:, None] | columns[None, :]
    return jnp.where(repeat, jnp.inf, cost)


def _held_kd_ks(spec: ModelSpec, free, theta_fixed):
    """``(kd_free, ks_free, kd0, ks0)``, each (C,): which of the linear parameters the grid solves
    for, and the values of those held."""
    c = spec.n_channels
    ks = slice(2 + c, 2 + 2 * c)
    return free[2 : 2 + c], free[ks], theta_fixed[2 : 2 + c], theta_fixed[ks]


def _held_axes(spec: ModelSpec, free, theta_fixed, m_grid, n_grid):
    """The grid's axes with held m or n (or k) in place of the grid values."""
    c = spec.n_channels
    m_grid = jnp.where(free[0], m_grid, theta_fixed[0])
    if spec.conductor:
        nk = jnp.array([1, 2 + 2 * c])
        n_grid = jnp.where(free[nk], n_grid, theta_fixed[nk])  # (Nn, 2)
    else:
        n_grid = jnp.where(free[1], n_grid, theta_fixed[1])
    return m_grid, n_grid


def _grid_axes(spec: ModelSpec, geom: Geometry, free, theta_fixed, m_grid, n_grid):
    """The grid's axes with held m or n (or k) in place, and its factors at the samples:
    ``(m_grid, n_grid, F (Nn, N), diffuse basis (Nn, N), D (Nm, N))``."""
    m_grid, n_grid = _held_axes(spec, free, theta_fixed, m_grid, n_grid)
    if spec.conductor:
        f_n = jax.vmap(lambda v: spec.fresnel_term(v[0], geom.o_dot_h, v[1]))(n_grid)  # (Nn, N)
    else:
        f_n = jax.vmap(lambda n: spec.fresnel_term(n, geom.o_dot_h))(n_grid)  # (Nn, N)
    a_n = diffuse_basis(f_n, geom.valid, spec.coated)  # (Nn, N)
    d_m = jax.vmap(lambda m: beckmann_ndf_tan2(geom.tan2_h, geom.cos2_h, m))(m_grid)  # (Nm, N)
    return m_grid, n_grid, f_n, a_n, d_m


def _grid_points(spec: ModelSpec, sums, free, theta_fixed, m_grid, n_grid):
    """``(cost (..., Nm, Nn), theta (..., Nm, Nn, P))`` of the grid from its weighted sums
    ``(s_aa, s_ab, s_bb, s_ay, s_by, s_yy)`` (shapes broadcasting to (..., Nm, Nn, C))."""
    s_aa, s_ab, s_bb, s_ay, s_by, s_yy = sums
    kd, ks, q = nnls2_from_sums(s_aa, s_ab, s_bb, s_ay, s_by, *_held_kd_ks(spec, free, theta_fixed))
    cost = 0.5 * jnp.sum(q + s_yy, axis=-1)  # (..., Nm, Nn)
    shape = (*cost.shape, 1)
    mm = jnp.broadcast_to(m_grid[:, None, None], shape)
    if spec.conductor:
        nn_ = jnp.broadcast_to(n_grid[None, :, :1], shape)
        kk = jnp.broadcast_to(n_grid[None, :, 1:], shape)
        theta = jnp.concatenate([mm, nn_, kd, ks, kk], axis=-1)
    else:
        nn_ = jnp.broadcast_to(n_grid[None, :, None], shape)
        theta = jnp.concatenate([mm, nn_, kd, ks], axis=-1)
    return jnp.where(jnp.isfinite(cost), cost, jnp.inf), theta


def _local_minima(cost, xp):
    """Grid points no worse than their (up to 8) neighbours, over the first two axes of ``cost``
    (any further axes are tables)."""
    nm, nn = cost.shape[:2]
    padded = xp.pad(cost, ((1, 1), (1, 1)) + ((0, 0),) * (cost.ndim - 2), constant_values=np.inf)
    is_min = xp.isfinite(cost)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min = is_min & (cost <= padded[1 + di : 1 + di + nm, 1 + dj : 1 + dj + nn])
    return is_min


def select_starts_jax(cost: jax.Array, k: int) -> jax.Array:
    """:func:`select_starts` inside jit: flat indices of the ``k`` starts, in the same order.

    ``cost`` is ``(Nm, Nn)`` or ``(Nm, Nn, *tables)``: the indices are then ``(k, *tables)``,
    each table's selection made along the first two axes. (It does not skip starts with equal
    parameters, which :func:`brdf_fit.fit` does when m or n is held.) The order is that of a sort by (not a
    local minimum, cost, position), taken as ``k`` passes of a minimum over one integer key per
    grid point (:func:`_start_keys`), each pass the least key above the last one picked: under
    ``vmap`` over many tables a sort of each table's grid costs more than the rest of the start
    (XLA's CPU sort: 0.95 s for 16,384 grids of 306 points), and with the tables last each pass
    is elementwise across them.
    """
    size = cost.shape[0] * cost.shape[1]
    keys, pbits = _start_keys(cost)
    flat = keys.reshape(size, *cost.shape[2:])
    top = jnp.iinfo(flat.dtype).max
    chosen, last = [], None
    for _ in range(min(k, size)):
        pick = jnp.min(flat if last is None else jnp.where(flat > last, flat, top), axis=0)
        chosen.append(pick & ((1 << pbits) - 1))
        last = pick
    return jnp.stack(chosen)


def _start_keys(cost: jax.Array) -> tuple[jax.Array, int]:
    """One integer per grid point whose order is that of (not a local minimum, cost, position),
    and the number of low bits that hold the position: ``(keys, pbits)``.

    The cost's float bits, made monotone (negative floats, which rounding can give a cost near 0,
    have their magnitude bits reversed), lose their ``pbits + 2`` lowest bits to make room for
    the position below and the group above. Costs within about 2^(pbits + 2) units in the last
    place of each other (4.5e-13 relative for 306 points in float64, 2.4e-4 in float32) are
    therefore a tie, broken by position, where :func:`select_starts` compares them exactly.
    """
    dtype = jnp.result_type(cost)
    itype = jnp.int64 if dtype == jnp.float64 else jnp.int32
    nbits = jnp.iinfo(itype).bits
    size = cost.shape[0] * cost.shape[1]
    pbits = max(1, (size - 1).bit_length())
    key = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
    bits = jax.lax.bitcast_convert_type(key, itype)
    low = jnp.iinfo(itype).min
    ordered = jnp.where(bits < 0, low - bits, bits)  # -0.0 and 0.0 both 0
    group = jnp.where(_local_minima(cost, jnp), 0, 1).astype(itype)
    position = jnp.arange(size, dtype=itype).reshape(cost.shape[:2] + (1,) * (cost.ndim - 2))
    # |ordered| < 2^(nbits - 1) = 2 R 2^(pbits + 1): shifted right by pbits + 2 it lies within
    # (-R, R), the group adds 0 or 2 R, and shifted back left by pbits the whole stays below
    # 2^(nbits - 1) with the low bits free for the position.
    top = (ordered >> (pbits + 2)) + (group << (nbits - 2 - pbits))
    return (top << pbits) | position, pbits


def select_starts(cost: np.ndarray, k: int) -> list[tuple[int, int]]:
    """Indices of up to ``k`` starts: the best local minima of the grid score, then the best rest.

    A local minimum is a grid point no worse than its (up to 8) neighbours. Deterministic: ties
    are broken by position (smaller m first, then smaller n).
    """
    cost = np.asarray(cost, dtype=float)
    nn = cost.shape[1]
    is_min = _local_minima(cost, np)
    order = np.lexsort((np.arange(cost.size), cost.ravel()))  # by cost, then by position
    flat_min = is_min.ravel()
    chosen = [int(i) for i in order if flat_min[i]][:k]
    for i in order:
        if len(chosen) >= k:
            break
        if int(i) not in chosen and np.isfinite(cost.ravel()[i]):
            chosen.append(int(i))
    return [divmod(i, nn) for i in chosen]
