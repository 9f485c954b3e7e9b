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
    "grid_scan",
    "grid_scan_shared",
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

    def q(kd, ks):
        return -2 * (kd * s_ay + ks * s_by) + kd * kd * s_aa + 2 * kd * ks * s_ab + ks * ks * s_bb

    kd_hold = jnp.where(kd_free, 0.0, kd0)
    ks_hold = jnp.where(ks_free, 0.0, ks0)
    # Both free: the 2x2 normal equations; det > 0 unless a and b are parallel on the data.
    det = s_aa * s_bb - s_ab * s_ab
    det_ok = det > 1e-12 * s_aa * s_bb + tiny
    det_safe = jnp.where(det_ok, det, 1.0)
    kd_a = (s_ay * s_bb - s_by * s_ab) / det_safe
    ks_a = (s_by * s_aa - s_ay * s_ab) / det_safe
    ok_a = kd_free & ks_free & det_ok & (kd_a >= 0) & (ks_a >= 0)
    # Faces: one of them held (at 0 or at the user's value), the other clipped at 0.
    kd_b = jnp.maximum((s_ay - ks_hold * s_ab) / jnp.maximum(s_aa, tiny), 0.0)
    ks_c = jnp.maximum((s_by - kd_hold * s_ab) / jnp.maximum(s_bb, tiny), 0.0)
    cands = [
        (jnp.where(ok_a, kd_a, 0.0), jnp.where(ok_a, ks_a, 0.0), ok_a),
        (kd_b, jnp.broadcast_to(ks_hold, kd_b.shape), jnp.broadcast_to(kd_free, kd_b.shape)),
        (jnp.broadcast_to(kd_hold, ks_c.shape), ks_c, jnp.broadcast_to(ks_free, ks_c.shape)),
    ]
    best_kd = jnp.broadcast_to(kd_hold, kd_a.shape)
    best_ks = jnp.broadcast_to(ks_hold, kd_a.shape)
    best_q = q(best_kd, best_ks)
    for kd_c, ks_cand, ok in cands:
        qc = jnp.where(ok, q(kd_c, ks_cand), jnp.inf)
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


def grid_scan_shared(
    spec: ModelSpec,
    geom: Geometry,
    y: jax.Array,
    w_lin: jax.Array,
    free: jax.Array,
    theta_fixed: jax.Array,
    m_grid: jax.Array,
    n_grid: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """:func:`grid_scan` of B tables at one geometry: ``cost (B, Nm, Nn), theta (B, Nm, Nn, P)``.

    ``y`` is (B, N, C), ``w_lin`` (B, N, C), or (1, N, C) when every table has the same weights
    (the ``l2`` and ``cosine_l2`` losses of tables of equal weights): the sums that do not involve
    ``y`` are then computed once. The held parameters ``free, theta_fixed`` (P,) are the batch's.
    The factors of the grid (F per n, D per m, the geometry per sample) are the same for every
    table, so each weighted sum over the samples is one matrix product of the (Nm Nn, N) grid
    factors with the (N, B C) weighted data: a GEMM, where :func:`grid_scan` under ``vmap``
    would make B small products (measured: 1.5 s for 16,384 tables of 64 samples against tens of
    milliseconds). The same sums as :func:`grid_scan`, up to the order of summation.
    """
    m_grid, n_grid, f_n, a_n, d_m = _grid_axes(spec, geom, free, theta_fixed, m_grid, n_grid)
    nm, nn = d_m.shape[0], f_n.shape[0]
    w2 = w_lin * w_lin  # (B, N, C)
    g = geom.g_factor[None, :, None]

    def per_n(k, v):  # (Nn, N) @ (N, B C) -> (B, 1, Nn, C)
        return jnp.einsum("ni,bic->bnc", k, v)[:, None]

    def per_mn(k_n, k_m, v):  # (Nm Nn, N) @ (N, B C) -> (B, Nm, Nn, C)
        k = (k_m[:, None, :] * k_n[None, :, :]).reshape(nm * nn, -1)
        return jnp.einsum("ki,bic->bkc", k, v).reshape(v.shape[0], nm, nn, v.shape[-1])

    sums = (
        per_n(a_n * a_n, w2),
        per_mn(a_n * f_n, d_m, w2 * g),
        per_mn(f_n * f_n, d_m * d_m, w2 * g * g),
        per_n(a_n, w2 * y),
        per_mn(f_n, d_m, w2 * g * y),
        jnp.sum(w2 * y * y, axis=1)[:, None, None, :],
    )
    return _grid_points(spec, sums, free, theta_fixed, m_grid, n_grid)


def _grid_axes(spec: ModelSpec, geom: Geometry, free, theta_fixed, m_grid, n_grid):
    """The grid's axes with held m or n (or k) in place, and its factors at the samples:
    ``(m_grid, n_grid, F (Nn, N), diffuse basis (Nn, N), D (Nm, N))``."""
    c = spec.n_channels
    m_grid = jnp.where(free[0], m_grid, theta_fixed[0])
    if spec.conductor:
        nk = jnp.array([1, 2 + 2 * c])
        n_grid = jnp.where(free[nk], n_grid, theta_fixed[nk])  # (Nn, 2)
        f_n = jax.vmap(lambda v: spec.fresnel_term(v[0], geom.o_dot_h, v[1]))(n_grid)  # (Nn, N)
    else:
        n_grid = jnp.where(free[1], n_grid, theta_fixed[1])
        f_n = jax.vmap(lambda n: spec.fresnel_term(n, geom.o_dot_h))(n_grid)  # (Nn, N)
    a_n = diffuse_basis(f_n, geom.valid, spec.coated)  # (Nn, N)
    d_m = jax.vmap(lambda m: beckmann_ndf_tan2(geom.tan2_h, geom.cos2_h, m))(m_grid)  # (Nm, N)
    return m_grid, n_grid, f_n, a_n, d_m


def _grid_points(spec: ModelSpec, sums, free, theta_fixed, m_grid, n_grid):
    """``(cost (..., Nm, Nn), theta (..., Nm, Nn, P))`` of the grid from its weighted sums
    ``(s_aa, s_ab, s_bb, s_ay, s_by, s_yy)`` (shapes broadcasting to (..., Nm, Nn, C))."""
    c = spec.n_channels
    ks_slice = slice(2 + c, 2 + 2 * c)
    s_aa, s_ab, s_bb, s_ay, s_by, s_yy = sums
    held = (free[2 : 2 + c], free[ks_slice], theta_fixed[2 : 2 + c], theta_fixed[ks_slice])
    kd, ks, q = nnls2_from_sums(s_aa, s_ab, s_bb, s_ay, s_by, *held)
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
    nm, nn = cost.shape
    padded = xp.pad(cost, 1, constant_values=np.inf)
    is_min = xp.isfinite(cost)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                is_min = is_min & (cost <= padded[1 + di : 1 + di + nm, 1 + dj : 1 + dj + nn])
    return is_min


def select_starts_jax(cost: jax.Array, k: int) -> jax.Array:
    """:func:`select_starts` inside jit: flat indices of the ``k`` starts, in the same order.

    (It does not skip starts with equal parameters, which :func:`brdf_fit.fit` does when m or n
    is held.) The order is that of a sort by (not a local minimum, cost, position), taken as
    ``k`` passes of ``argmin``: under ``vmap`` over many tables a sort of each table's grid costs
    more than the rest of the start (XLA's CPU sort: 0.95 s for 16,384 grids of 306 points).
    """
    flat = cost.reshape(-1)
    key = jnp.where(jnp.isfinite(flat), flat, jnp.inf)
    group = jnp.where(_local_minima(cost, jnp).reshape(-1), 0, 1)
    position = jnp.arange(flat.size)
    taken = jnp.zeros(flat.size, bool)
    chosen = []
    for _ in range(min(k, flat.size)):
        first_group = jnp.min(jnp.where(taken, 2, group))
        candidate = ~taken & (group == first_group)
        least = jnp.min(jnp.where(candidate, key, jnp.inf))
        pick = jnp.min(jnp.where(candidate & (key == least), position, flat.size))
        chosen.append(pick)
        taken = taken | (position == pick)
    return jnp.stack(chosen)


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
