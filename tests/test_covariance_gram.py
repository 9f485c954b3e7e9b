"""The Gram route of gauss_newton_stats (CholeskyQR2, ``(J^T J)^-1 = R^-1 R^-T``, the condition
number from the singular values of R alone) against independent references: NumPy's inverse of
the normal matrix and its SVD, the HC3 hat-matrix formula, the QR route (LAPACK), and the
previous Gram route's condition number (the Jacobi SVD of the same R with its vectors, sorted),
whose gram_untrusted decision the batch solver's QR re-run depends on."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf_fit.fitting._covariance import GRAM_CONDITION, gauss_newton_stats, gram_untrusted
from brdf_fit.fitting._small_linalg import (
    cholesky_qr2,
    jacobi_svd,
    matmul,
    singular_values,
    upper_inverse,
    upper_product,
)

EPS = np.finfo(float).eps


def jacobian(cond: float, m: int = 64, p: int = 4, seed: int = 0) -> np.ndarray:
    """An (m, p) Jacobian of the given condition number (of its unit-norm columns, near enough:
    the column scaling 1e-3..1e3 is divided out again by gauss_newton_stats)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((m, p)))
    v, _ = np.linalg.qr(rng.standard_normal((p, p)))
    return (q * np.geomspace(1.0, 1.0 / cond, p)) @ v.T * np.geomspace(1e-3, 1e3, p)


def _with_nan_rows(j: np.ndarray) -> np.ndarray:
    j = j.copy()
    j[[3, 17]] = np.nan
    return j


CASES = {
    "well-conditioned": (jacobian(10.0), np.ones(4, bool)),
    "held-parameter": (jacobian(10.0), np.array([True, False, True, True])),
    "zero-column": (np.where(np.arange(4) == 2, 0.0, jacobian(10.0)), np.ones(4, bool)),
    "nan-rows": (_with_nan_rows(jacobian(20.0)), np.ones(4, bool)),
    "condition-1e3": (jacobian(1e3, seed=1), np.ones(4, bool)),
    "condition-5e4": (jacobian(5e4, seed=2), np.ones(4, bool)),
}


def _residuals(m: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(m) * np.linspace(0.5, 2.0, m)


def _stats(j: np.ndarray, r: np.ndarray, free: np.ndarray, kind: str, gram: bool) -> dict:
    """gauss_newton_stats as the engine's answer calls it (NaN entries of J and r set to 0)."""
    with jax.enable_x64(True):
        run = jax.jit(lambda j, r, f: gauss_newton_stats(j, r, f, kind, True, gram=gram))
        out = run(jnp.nan_to_num(jnp.asarray(j)), jnp.nan_to_num(jnp.asarray(r)), jnp.asarray(free))
        return {k: np.asarray(v) for k, v in out._asdict().items()}


def _normal_equations_reference(j: np.ndarray, r: np.ndarray, free: np.ndarray, kind: str):
    """The covariance on the identified block from ``numpy.linalg.inv(Jn^T Jn)`` (Jn the
    unit-norm columns) and, for HC3, the leverages by a linear solve (MacKinnon & White 1985)."""
    j, r = np.nan_to_num(j), np.nan_to_num(r)
    norms = np.linalg.norm(j, axis=0)
    idx = np.flatnonzero(free & (norms > 0))
    jn = j[:, idx] / norms[idx]
    bread = np.linalg.inv(jn.T @ jn)
    if kind == "gauss-newton":
        dof = np.count_nonzero(np.any(j != 0, axis=1) | (r != 0)) - idx.size
        cov_n = np.sum(r * r) / dof * bread
    else:
        h = np.einsum("ik,ki->i", jn, np.linalg.solve(jn.T @ jn, jn.T))
        meat = (jn * (r / (1.0 - h))[:, None] ** 2).T @ jn
        cov_n = bread @ meat @ bread
    return idx, cov_n / np.outer(norms[idx], norms[idx]), np.linalg.cond(jn)


@pytest.mark.parametrize("kind", ["robust", "gauss-newton"])
@pytest.mark.parametrize("case", list(CASES))
def test_gram_covariance_is_the_inverse_normal_matrix_and_the_qr_routes(case, kind):
    """Every trusted case: the Gram route's covariance against NumPy's inverse of ``Jn^T Jn``
    (and the HC3 hat-matrix formula) to ``cond^2 eps`` (the normal equations' own accuracy), and
    against the QR route (LAPACK) likewise; its condition number against NumPy's SVD to
    ``cond eps``; held parameters 0, zero columns inf, NaN rows counted out of the dof as 0 rows."""
    j, free = CASES[case]
    r = _residuals(j.shape[0])
    gram, qr = (_stats(j, r, free, kind, g) for g in (True, False))
    idx, want, cond = _normal_equations_reference(j, r, free, kind)
    assert not gram_untrusted(gram["condition_number"])
    rel = max(1e-11, 50 * cond**2 * EPS)
    np.testing.assert_allclose(gram["covariance"][np.ix_(idx, idx)], want, rtol=rel, atol=0)
    np.testing.assert_allclose(
        gram["covariance"][np.ix_(idx, idx)], qr["covariance"][np.ix_(idx, idx)], rtol=rel
    )
    np.testing.assert_allclose(gram["condition_number"], cond, rtol=max(1e-13, 50 * cond * EPS))
    np.testing.assert_allclose(
        gram["condition_number"], qr["condition_number"], rtol=max(1e-13, 50 * cond * EPS)
    )
    for name in ("identified", "dof"):
        np.testing.assert_array_equal(gram[name], qr[name])
    np.testing.assert_allclose(gram["s2"], qr["s2"], rtol=1e-14)
    np.testing.assert_array_equal(np.isinf(gram["stderr"]), np.isinf(qr["stderr"]))
    assert np.all(gram["stderr"][~free] == 0)
    if case == "zero-column":
        assert np.isinf(gram["stderr"][2]) and np.isnan(gram["covariance"][0, 2])


def test_a_singular_or_short_jacobian_gets_an_infinite_condition_number_and_covariance():
    """A dependent column (an exact multiple of another) and fewer rows than parameters: the Gram
    route's R has a zero pivot, so its condition number is inf (no Jacobi sweeps on it) and its
    identified block's covariance inf; gram_untrusted names both (the QR route then answers)."""
    base = jacobian(10.0)
    dependent = base.copy()
    dependent[:, 3] = 3.0 * dependent[:, 1]
    short = np.random.default_rng(6).standard_normal((3, 4)) * np.geomspace(1e-3, 1e3, 4)  # 3 rows
    for j in (dependent, short):
        r = _residuals(j.shape[0])
        gram, qr = (_stats(j, r, np.ones(4, bool), "robust", g) for g in (True, False))
        assert gram_untrusted(gram["condition_number"]) and gram_untrusted(qr["condition_number"])
        assert np.isinf(gram["condition_number"])
        assert np.all(np.isinf(gram["stderr"]))


_previous_svd = jax.jit(lambda a: jacobi_svd(cholesky_qr2(a)[1], unrolled=True))


def _previous_gram_condition(j: np.ndarray, free: np.ndarray) -> float:
    """The condition number of the previous Gram route: the Jacobi SVD (with its vectors, sorted)
    of CholeskyQR2's R of the unit-norm identified columns, the first n_id values kept."""
    norms = np.linalg.norm(j, axis=0)
    identified = free & (norms > 1e-12 * np.max(np.where(free, norms, 0.0))) & np.isfinite(norms)
    jn = np.where(identified, j / np.where(identified, norms, 1.0), 0.0)
    with jax.enable_x64(True):
        s = np.asarray(_previous_svd(jnp.asarray(jn))[0])
    n_id = int(identified.sum())
    s_min = np.min(s[:n_id]) if n_id else np.inf
    return float(s[0] / s_min) if n_id and s_min > 0 else np.inf


def test_the_tables_named_for_the_qr_route_are_those_the_previous_gram_route_named():
    """200 Jacobians of condition 1 to 1e12 (log-uniform), some with a held parameter, a zero or
    dependent column or NaN rows, and some within 1e-3 of GRAM_CONDITION: the batch's
    gram_untrusted selection from the new condition number is that of the previous one, and the
    two condition numbers agree to ``cond eps`` where trusted."""
    rng = np.random.default_rng(11)
    tables = []
    for k in range(200):
        cond = 10.0 ** rng.uniform(0, 12) if k % 10 else GRAM_CONDITION * (1 + rng.uniform(-1e-3, 1e-3))
        j, free = jacobian(cond, seed=100 + k), np.ones(4, bool)
        if k % 7 == 1:
            free[1] = False
        if k % 11 == 2:
            j[:, 2] = 0.0
        if k % 13 == 3:
            j[:, 3] = -2.0 * j[:, 0]
        if k % 17 == 4:
            j = _with_nan_rows(j)
        tables.append((np.nan_to_num(j), free))
    jac = np.stack([t[0] for t in tables])
    free = np.stack([t[1] for t in tables])
    r = np.stack([_residuals(jac.shape[1], seed=k) for k in range(len(tables))])
    with jax.enable_x64(True):
        run = jax.jit(jax.vmap(lambda j, r, f: gauss_newton_stats(j, r, f, "robust", True, gram=True)))
        new = np.asarray(run(jnp.asarray(jac), jnp.asarray(r), jnp.asarray(free)).condition_number)
    old = np.array([_previous_gram_condition(j, f) for j, f in tables])
    np.testing.assert_array_equal(gram_untrusted(new), gram_untrusted(old))
    trusted = ~gram_untrusted(old)
    assert 50 < trusted.sum() < 200 and (~trusted).sum() > 50  # both kinds are there
    np.testing.assert_allclose(new[trusted], old[trusted], rtol=1e-10)

    # and both name every table NumPy's SVD puts clearly above the threshold
    def numpy_cond(j, f):
        cols = j[:, f & (np.linalg.norm(j, axis=0) > 0)]
        return np.linalg.cond(cols / np.linalg.norm(cols, axis=0))

    ref = np.array([numpy_cond(j, f) for j, f in tables])
    clear = np.abs(np.log(ref / GRAM_CONDITION)) > 1e-6
    np.testing.assert_array_equal(gram_untrusted(new)[clear], gram_untrusted(ref)[clear])


@pytest.mark.parametrize("p", [1, 2, 4, 8])
def test_singular_values_are_the_svds_values_and_zero_columns_stay_zero(p):
    rng = np.random.default_rng(p)
    r = np.linalg.qr(rng.standard_normal((3 * p, p)) * np.logspace(-3, 3, p), mode="r")
    with jax.enable_x64(True):
        s = np.asarray(jax.jit(singular_values)(jnp.asarray(r.T)))
        if p > 1:
            r0 = r.copy()
            r0[:, 0] = r0[0, :] = 0.0
            s0 = np.asarray(jax.jit(singular_values)(jnp.asarray(r0)))
    # each value to its backward-stable accuracy, eps times the largest
    want = np.linalg.svd(r, compute_uv=False)
    np.testing.assert_allclose(np.sort(s)[::-1], want, rtol=0, atol=50 * EPS * want[0])
    if p > 1:
        assert s0[0] == 0.0  # in the order of the columns: the zero column's, exactly
        want0 = np.linalg.svd(r0, compute_uv=False)
        np.testing.assert_allclose(np.sort(s0)[::-1], want0, rtol=0, atol=50 * EPS * want0[0])


def test_cholesky_qr2_inverse_is_the_inverse_of_its_r_on_the_nonzero_pivots():
    rng = np.random.default_rng(4)
    a = rng.standard_normal((50, 5)) * np.logspace(-2, 2, 5)
    a[:, 2] = 0.0
    with jax.enable_x64(True):
        q, r, w = (np.asarray(x) for x in jax.jit(lambda x: cholesky_qr2(x, inverse=True))(jnp.asarray(a)))
        r_only = np.asarray(jax.jit(lambda x: cholesky_qr2(x)[1])(jnp.asarray(a)))
    keep = [0, 1, 3, 4]
    np.testing.assert_array_equal(r, r_only)
    np.testing.assert_allclose(
        w[np.ix_(keep, keep)], np.linalg.inv(r[np.ix_(keep, keep)]), rtol=1e-12, atol=1e-15
    )
    np.testing.assert_array_equal(w[2], 0.0)
    np.testing.assert_array_equal(w[:, 2], 0.0)
    assert np.all(np.tril(w, -1) == 0)
    np.testing.assert_allclose(q @ r, a, atol=1e-13 * np.linalg.norm(a, 2))


def test_matmul_and_upper_product_are_the_matrix_products():
    rng = np.random.default_rng(5)
    x, y = rng.standard_normal((4, 3)), rng.standard_normal((3, 5))
    u, v = np.triu(rng.standard_normal((4, 4))), np.triu(rng.standard_normal((4, 4)))
    with jax.enable_x64(True):
        np.testing.assert_allclose(np.asarray(matmul(jnp.asarray(x), jnp.asarray(y))), x @ y, rtol=1e-14)
        np.testing.assert_allclose(
            np.asarray(upper_product(jnp.asarray(u), jnp.asarray(v))), u @ v, rtol=1e-14
        )
        w = np.asarray(upper_inverse(jnp.asarray(u)))
        np.testing.assert_allclose(
            np.asarray(upper_product(jnp.asarray(u), jnp.asarray(w))), np.eye(4), atol=1e-12
        )
