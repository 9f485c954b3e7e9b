"""The fit's covariance (brdf_fit.fitting.gauss_newton_stats, JAX) against a NumPy
implementation of the same estimators (tests/references.py), on Jacobians whose answer is known:
well conditioned, a held parameter, a zero column, and near-singular ones up to a condition number
of 1e12 (which the normal equations of an earlier version could not resolve past ~1e8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import gauss_newton_stats_svd

from brdf_fit.fitting._covariance import GRAM_CONDITION, ILL_CONDITIONED, gauss_newton_stats, gram_untrusted


def jacobian(cond: float, m: int = 400, p: int = 4, seed: int = 0) -> np.ndarray:
    """An (m, p) Jacobian with unit-norm columns and the given condition number, column scales 1e-3..1e3."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((m, p)))
    v, _ = np.linalg.qr(rng.standard_normal((p, p)))
    s = np.geomspace(1.0, 1.0 / cond, p)
    return (q * s) @ v.T * np.geomspace(1e-3, 1e3, p)


CASES = {
    "well-conditioned": (jacobian(10.0), np.ones(4, bool)),
    "held-parameter": (jacobian(10.0), np.array([True, False, True, True])),
    "zero-column": (np.where(np.arange(4) == 1, 0.0, jacobian(10.0)), np.ones(4, bool)),
    "condition-1e6": (jacobian(1e6), np.ones(4, bool)),
    "condition-1e12": (jacobian(1e12), np.ones(4, bool)),
}


@pytest.mark.parametrize("kind", ["robust", "gauss-newton"])
@pytest.mark.parametrize("case", list(CASES))
def test_covariance_matches_the_numpy_svd_reference(case, kind):
    j, free = CASES[case]
    r = np.random.default_rng(1).standard_normal(j.shape[0]) * np.linspace(0.5, 2.0, j.shape[0])
    with jax.enable_x64(True):
        stats = gauss_newton_stats(jnp.asarray(j), jnp.asarray(r), jnp.asarray(free), kind)
        got = {k: np.asarray(v) for k, v in stats._asdict().items()}
    want = gauss_newton_stats_svd(j, r, free, kind)
    np.testing.assert_array_equal(got["identified"], want["identified"])
    # two backward-stable routes agree to about cond^2 times the rounding unit on the covariance
    rel = max(1e-9, 10 * want["condition_number"] ** 2 * np.finfo(float).eps)
    # the smallest singular value is resolved to about cond times the rounding unit
    rel_cond = max(1e-9, 100 * want["condition_number"] * np.finfo(float).eps)
    np.testing.assert_allclose(got["condition_number"], want["condition_number"], rtol=rel_cond)
    finite = np.isfinite(want["stderr"])
    if rel < 0.1:
        np.testing.assert_allclose(got["stderr"][finite], want["stderr"][finite], rtol=rel)
    np.testing.assert_array_equal(np.isinf(got["stderr"]), np.isinf(want["stderr"]))
    assert np.all(got["stderr"][~free] == 0)


def test_a_condition_number_beyond_the_threshold_is_seen_as_such():
    j, free = CASES["condition-1e12"]
    with jax.enable_x64(True):
        cond = float(
            gauss_newton_stats(jnp.asarray(j), jnp.ones(j.shape[0]), jnp.asarray(free)).condition_number
        )
    jn = j / np.linalg.norm(j, axis=0)  # the condition number is scale-free: of unit-norm columns
    assert cond == pytest.approx(np.linalg.cond(jn), rel=1e-3) and cond > 1e3 * ILL_CONDITIONED


def hc3_by_hat_matrix(j: np.ndarray, r: np.ndarray) -> np.ndarray:
    """HC3 written out (MacKinnon & White 1985): ``(X^T X)^-1 X^T diag(e^2 / (1 - h)^2) X (X^T X)^-1``
    with the leverages ``h`` the diagonal of the hat matrix ``X (X^T X)^-1 X^T`` by a linear solve;
    for ``j`` (N, C, P) the C residuals of a sample are one cluster (their scores summed)."""
    x = j.reshape(-1, j.shape[-1])
    e = r.reshape(-1)
    xtx = x.T @ x
    h = np.einsum("ik,ki->i", x, np.linalg.solve(xtx, x.T))
    scores = x * (e / (1.0 - h))[:, None]
    if j.ndim == 3:
        scores = scores.reshape(j.shape).sum(axis=1)
    bread = np.linalg.inv(xtx)
    return bread @ (scores.T @ scores) @ bread


@pytest.mark.parametrize("shape", [(300, 4), (100, 3, 4)], ids=["per-residual", "per-sample"])
def test_hc3_sandwich_matches_the_hat_matrix_formula(shape):
    from brdf_fit.fitting import hc3_sandwich

    rng = np.random.default_rng(7)
    j = rng.standard_normal(shape) * np.array([1e-2, 1.0, 10.0, 1e3])
    j[:5] *= 20.0  # a few high-leverage rows, where HC3 differs from HC0
    r = rng.standard_normal(shape[:-1]) * np.linspace(0.1, 3.0, shape[0]).reshape(
        (-1,) + (1,) * (len(shape) - 2)
    )
    want = hc3_by_hat_matrix(j, r)
    np.testing.assert_allclose(hc3_sandwich(j, r, xp=np), want, rtol=1e-10)
    with jax.enable_x64(True):
        got = np.asarray(hc3_sandwich(jnp.asarray(j), jnp.asarray(r)))
        robust = gauss_newton_stats(
            jnp.asarray(j.reshape(-1, 4)), jnp.asarray(r.reshape(-1)), jnp.ones(4, bool)
        )
    np.testing.assert_allclose(got, want, rtol=1e-10)
    if len(shape) == 2:  # the engine's robust covariance is this HC3, one residual per row
        np.testing.assert_allclose(np.asarray(robust.covariance), want, rtol=1e-10)


GRAM_CASES = {
    "well-conditioned": (jacobian(10.0), np.ones(4, bool)),
    "held-parameter": (jacobian(10.0), np.array([True, False, True, True])),
    "zero-column": (np.where(np.arange(4) == 1, 0.0, jacobian(10.0)), np.ones(4, bool)),
    "condition-1e4": (jacobian(1e4), np.ones(4, bool)),
    "few-rows": (jacobian(30.0, m=6), np.ones(4, bool)),
}


@pytest.mark.parametrize("kind", ["robust", "gauss-newton"])
def test_the_gram_route_matches_the_qr_route_where_it_is_trusted(kind):
    """gauss_newton_stats(gram=True) (CholeskyQR2) against the QR and SVD by LAPACK, a batch of
    tables under vmap as the batch solver runs it: every field to a relative 1e-9 (cond up to
    1e4, cond^2 eps ~ 1e-8 on the covariance), the held parameter's 0 and the zero column's inf
    standard error alike, and none of these tables named for the QR by gram_untrusted.

    Two backward-stable routes agree on the covariance to about cond^2 eps (as in
    test_covariance_matches_the_numpy_svd_reference): 1e-10 for the tables of condition
    <= 30, a few 1e-8 for the one of 1e4."""
    cases = list(GRAM_CASES.values())
    rng = np.random.default_rng(2)
    m = max(j.shape[0] for j, _ in cases)
    # tables of m rows: the short one padded with zero rows (no residual, no Jacobian), as a
    # table with fewer valid samples is in a batch
    j = np.stack([np.pad(j, ((0, m - j.shape[0]), (0, 0))) for j, _ in cases])
    r = rng.standard_normal(j.shape[:2]) * (np.abs(j).sum(axis=2) > 0)
    free = np.stack([f for _, f in cases])
    with jax.enable_x64(True):
        run = jax.jit(
            jax.vmap(lambda j, r, f, g: gauss_newton_stats(j, r, f, kind, gram=g), (0, 0, 0, None)),
            static_argnums=3,
        )
        qr, gr = (run(jnp.asarray(j), jnp.asarray(r), jnp.asarray(free), g) for g in (False, True))
        qr, gr = ({k: np.asarray(v) for k, v in s._asdict().items()} for s in (qr, gr))
    assert not np.any(gram_untrusted(gr["condition_number"]))
    rel = np.maximum(1e-10, 10 * qr["condition_number"] ** 2 * np.finfo(float).eps)
    for name in ("covariance", "correlation", "stderr", "condition_number", "s2"):
        for k in range(len(cases)):
            np.testing.assert_allclose(gr[name][k], qr[name][k], rtol=rel[k], atol=1e-300, err_msg=name)
    for name in ("identified", "dof"):
        np.testing.assert_array_equal(gr[name], qr[name])
    assert np.isinf(gr["stderr"][2, 1]) and gr["stderr"][1, 1] == 0.0


def test_an_ill_conditioned_table_is_named_for_the_qr_route():
    """cond 1e9 (cond^2 eps > 1: the Gram route cannot resolve it) and a singular identified block:
    gram_untrusted names both, so the batch solver gives them the QR route's answer
    (tests/test_lockstep.py), and the Gram route's own figures for them are never shown."""
    j_ill = jacobian(1e9)
    j_singular = np.stack([j_ill[:, 0], 2.0 * j_ill[:, 0], j_ill[:, 2], j_ill[:, 3]], axis=1)
    r = np.random.default_rng(3).standard_normal(j_ill.shape[0])
    with jax.enable_x64(True):
        for j in (j_ill, j_singular):
            stats = gauss_newton_stats(jnp.asarray(j), jnp.asarray(r), jnp.ones(4, bool), gram=True)
            assert gram_untrusted(np.asarray(stats.condition_number))
    assert gram_untrusted(np.array([np.nan, np.inf, 2 * GRAM_CONDITION])).all()
    assert not gram_untrusted(np.array([1.0, GRAM_CONDITION])).any()
