"""The LAPACK-free thin SVD (Householder R, then one-sided Jacobi) against NumPy's LAPACK SVD
(float64: conftest)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf_fit.fitting._small_linalg import (
    cholesky_qr2,
    cholesky_upper,
    gram,
    gram_svd,
    householder_r,
    jacobi_svd,
    thin_svd,
    upper_inverse,
)

_svd = jax.jit(thin_svd)


def _matrix(m: int, p: int, cond: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(m, p)))
    v, _ = np.linalg.qr(rng.normal(size=(p, p)))
    return (u * np.geomspace(1.0, 1.0 / cond, p)) @ v.T


@pytest.mark.parametrize(
    "m, p, cond",
    [(1439, 4, 1e2), (1439, 8, 1e8), (20000, 4, 1e12), (10, 10, 1e3), (200, 32, 1e6), (5, 1, 1.0)],
)
def test_singular_values_and_vectors_match_lapack(m, p, cond):
    a = _matrix(m, p, cond, seed=p)
    s, vt = (np.asarray(x) for x in _svd(jnp.asarray(a)))
    s_ref, vt_ref = np.linalg.svd(a, full_matrices=False)[1:]
    # each singular value to its backward-stable accuracy, eps times the largest
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=50 * np.finfo(float).eps * s_ref[0])
    assert np.all(np.diff(s) <= 0)
    # right vectors up to sign; well separated (geometric spacing) so unique
    dots = np.abs(np.sum(vt * vt_ref, axis=1))
    gaps = np.minimum(np.r_[np.inf, s_ref[:-1] / s_ref[1:]], np.r_[s_ref[:-1] / s_ref[1:], np.inf])
    assert np.all(dots[gaps > 1.5] > 1 - 1e-8)
    np.testing.assert_allclose(vt @ vt.T, np.eye(p), atol=1e-12)
    # A V = U S with orthonormal U: the factorisation reproduces A
    u = (a @ vt.T) / np.where(s > 0, s, 1.0)
    np.testing.assert_allclose(u * s @ vt, a, atol=1e-12 * s_ref[0])


def test_zero_columns_give_zero_singular_values_sorted_last():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 5))
    a[:, [1, 3]] = 0.0
    s, vt = (np.asarray(x) for x in _svd(jnp.asarray(a)))
    np.testing.assert_allclose(s, np.linalg.svd(a, compute_uv=False), atol=1e-13)
    assert s[-1] == s[-2] == 0.0
    # the vectors of the zero singular values span exactly the zero columns
    np.testing.assert_allclose(np.sort(np.sum(vt[-2:] ** 2, axis=0)), [0, 0, 0, 1, 1], atol=1e-14)


@pytest.mark.parametrize("cond", [1e2, 1e10, 1e15])
def test_householder_r_is_the_triangular_factor_of_a_backward_stable_qr(cond):
    a = _matrix(300, 6, cond, seed=1)
    r = np.asarray(jax.jit(householder_r)(jnp.asarray(a)))
    assert np.all(np.tril(r, -1) == 0)
    # R is unique up to the signs of its rows; LAPACK's QR is the reference
    r_ref = np.linalg.qr(a, mode="r")
    signs = np.sign(np.diag(r)) * np.sign(np.diag(r_ref))
    np.testing.assert_allclose(signs[:, None] * r, r_ref, rtol=0, atol=1e-13 * np.linalg.norm(a, 2))


def test_batched_under_vmap_like_one_by_one():
    mats = np.stack([_matrix(100, 4, c, seed=k) for k, c in enumerate([1.0, 1e3, 1e9])])
    s_b, vt_b = jax.jit(jax.vmap(thin_svd))(jnp.asarray(mats))
    for k in range(3):
        s, vt = _svd(jnp.asarray(mats[k]))
        np.testing.assert_allclose(np.asarray(s_b[k]), np.asarray(s), rtol=1e-14)
        np.testing.assert_allclose(np.abs(np.asarray(vt_b[k])), np.abs(np.asarray(vt)), atol=1e-12)


def test_square_jacobi_of_a_diagonal_matrix_is_exact():
    s, vt = jax.jit(jacobi_svd)(jnp.diag(jnp.array([1.0, 3.0, 2.0])))
    np.testing.assert_array_equal(np.asarray(s), [3.0, 2.0, 1.0])
    np.testing.assert_array_equal(np.abs(np.asarray(vt)), [[0, 1, 0], [0, 0, 1], [1, 0, 0]])


@pytest.mark.parametrize("cond", [1e2, 1e5])
def test_cholesky_qr2_is_a_backward_stable_qr_where_cond_squared_eps_is_small(cond):
    """CholeskyQR2's R against LAPACK's (up to the signs of its rows, which CholeskyQR2 makes
    positive) to the rounding unit of the largest singular value, and its Q orthonormal to the
    rounding unit: the second pass repairs the squared condition of the Gram matrix."""
    a = _matrix(400, 4, cond, seed=2) * np.array([1e-3, 1.0, 1e2, 1e3])
    q, r = (np.asarray(x) for x in jax.jit(cholesky_qr2)(jnp.asarray(a)))
    r_ref = np.linalg.qr(a, mode="r")
    signs = np.sign(np.diag(r_ref))
    np.testing.assert_allclose(r, signs[:, None] * r_ref, rtol=0, atol=1e-13 * np.linalg.norm(a, 2))
    np.testing.assert_allclose(q.T @ q, np.eye(4), atol=1e-14)
    np.testing.assert_allclose(q @ r, a, atol=1e-13 * np.linalg.norm(a, 2))
    s, _ = (np.asarray(x) for x in jax.jit(gram_svd)(jnp.asarray(a)))
    s_ref = np.linalg.svd(a, compute_uv=False)
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=50 * np.finfo(float).eps * s_ref[0])


def test_cholesky_upper_gives_a_zero_row_for_a_zero_or_dependent_column():
    """The zero-pivot guard: a zero column and one equal to another column give zero rows of R
    (no square root of round-off, no NaN), and the other rows are the Cholesky factor of the
    rest; upper_inverse then inverts the block of the non-zero pivots."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(30, 5))
    a[:, 1] = 0.0
    a[:, 3] = a[:, 0]
    r = np.asarray(jax.jit(lambda x: cholesky_upper(gram(x)))(jnp.asarray(a)))
    assert np.all(np.isfinite(r))
    np.testing.assert_array_equal(r[[1, 3]], 0.0)
    keep = [0, 2, 4]
    r_ref = np.linalg.cholesky(a[:, keep].T @ a[:, keep]).T
    np.testing.assert_allclose(r[np.ix_(keep, keep)], r_ref, rtol=1e-12)
    w = np.asarray(jax.jit(upper_inverse)(jnp.asarray(r)))
    np.testing.assert_allclose(w[np.ix_(keep, keep)], np.linalg.inv(r_ref), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(w[[1, 3]], 0.0)
    np.testing.assert_array_equal(w[:, [1, 3]], 0.0)
    s, _ = jax.jit(gram_svd)(jnp.asarray(a))
    assert np.sum(np.asarray(s) == 0.0) == 2


def test_gram_is_the_weighted_matrix_product():
    rng = np.random.default_rng(5)
    a, w = rng.normal(size=(40, 3)), rng.random(40)
    np.testing.assert_allclose(
        np.asarray(gram(jnp.asarray(a), jnp.asarray(w))), a.T @ (w[:, None] * a), rtol=1e-13
    )


@pytest.mark.parametrize("p", [2, 4, 8, 9])
def test_jacobi_sweeps_written_out_give_the_loops_singular_triplets(p):
    """``jacobi_svd(unrolled=True)`` (the batch answers' program) against the loop over the pairs
    (the engine's) and against LAPACK; at P above UNROLLED_PAIRS_P it is the loop itself."""
    rng = np.random.default_rng(p)
    r = np.linalg.qr(rng.normal(size=(3 * p, p)) * np.logspace(-2, 2, p), mode="r")
    s_loop, vt_loop = (np.asarray(x) for x in jax.jit(jacobi_svd)(jnp.asarray(r)))
    s_un, vt_un = (np.asarray(x) for x in jax.jit(lambda m: jacobi_svd(m, unrolled=True))(jnp.asarray(r)))
    s_ref = np.linalg.svd(r, compute_uv=False)
    for s in (s_loop, s_un):
        np.testing.assert_allclose(s, s_ref, rtol=1e-12)
    # the same right vectors up to their signs
    np.testing.assert_allclose(np.abs(np.sum(vt_un * vt_loop, axis=1)), 1.0, rtol=1e-10)
