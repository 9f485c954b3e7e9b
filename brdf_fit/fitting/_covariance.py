"""The covariance of a least-squares solution, and its conditioning.

Two Gauss-Newton covariances of the constrained parameters ``theta = [m, n, kd, ks]``, both from
the Jacobian ``J = d r / d theta`` of the M loss residuals at the solution (the chain rule through
the transform of :mod:`brdf_fit.fitting`: ``J = (d r / d u) diag(d theta / d u)^-1``) and
``p`` identified free parameters:

- ``"gauss-newton"``: ``s^2 (J^T J)^-1`` with ``s^2 = sum r^2 / (M - p)``, the inverse Fisher
  information of residuals of one common variance estimated from the fit (as
  ``scipy.optimize.curve_fit`` with ``absolute_sigma=False``);
- ``"robust"`` (the default of :func:`brdf_fit.fit`): the sandwich
  ``(J^T J)^-1 (J^T diag(r_i^2 / (1 - h_i)^2) J) (J^T J)^-1`` with ``h_i`` the leverage of sample
  ``i`` (HC3), valid when the residuals' variance differs from sample to sample. Multiplicative
  (log-normal) measurement noise under the log loss is such a case: the log residual of a dark
  diffuse sample is far less noisy than that of a bright highlight, and ``s^2 (J^T J)^-1`` then
  understates the uncertainty of m several-fold (``tests/test_fit_noise.py`` counts it).

Parameters whose Jacobian column is 0 (held ones, or m and n when Ks = 0) are left out and get an
infinite standard error when free.

The condition number is that of ``J`` with unit-norm columns: scale-free, so large values mean
that parameter combinations (not units) are undetermined.

The HC3 sandwich itself is :func:`hc3_sandwich`, shared with the posterior's width
(:mod:`brdf_fit.uncertainty`).

References
----------
- Seber, G. A. F. & Wild, C. J. 1989. *Nonlinear Regression*, ch. 2.1 (asymptotic covariance
  ``s^2 (J^T J)^-1``).
- Bates, D. M. & Watts, D. G. 1988. *Nonlinear Regression Analysis and Its Applications*, ch. 2.
- White, H. 1980. "A Heteroskedasticity-Consistent Covariance Matrix Estimator and a Direct Test
  for Heteroskedasticity". Econometrica 48(4), 817-838 (HC0, the sandwich without leverages).
- MacKinnon, J. G. & White, H. 1985. "Some Heteroskedasticity-Consistent Covariance Matrix
  Estimators with Improved Finite Sample Properties". Journal of Econometrics 29(3), 305-325: HC1
  (HC0 times ``M / (M - p)``), HC2 and HC3 (``r_i^2 / (1 - h_i)^2``, the one computed here).
- Long, J. S. & Ervin, L. H. 2000. "Using Heteroscedasticity Consistent Standard Errors in the
  Linear Regression Model". The American Statistician 54(3), 217-224: HC3 holds its coverage in
  small samples where HC0 and HC1 understate the error; they recommend it by default.
- Golub, G. H. & Van Loan, C. F. 2013. *Matrix Computations*, 4th ed.: the QR (sec. 5.2), the
  SVD through it (sec. 5.4.5), the Cholesky factorisation (sec. 4.2) of the Gram route.
- Higham, N. J. 2002. *Accuracy and Stability of Numerical Algorithms*, 2nd ed., SIAM, ch. 10
  (Cholesky) and ch. 20 (the normal equations square the condition number).
- Yamamoto, Y., Nakatsukasa, Y., Yanagisawa, Y. & Fukaya, T. 2015. "Roundoff error analysis of
  the CholeskyQR2 algorithm". Electronic Transactions on Numerical Analysis 44, 306-326.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

__all__ = [
    "COVARIANCES",
    "GRAM_CONDITION",
    "GRAM_MAX_PARAMETERS",
    "ILL_CONDITIONED",
    "GaussNewtonStats",
    "gauss_newton_stats",
    "gram_untrusted",
    "hc3_sandwich",
]

#: Scale-free condition number above which the covariance is not trusted.
ILL_CONDITIONED = 1e8
#: Scale-free condition number up to which the covariance by the Gram matrix (``gram=True`` of
#: :func:`gauss_newton_stats`) is kept: its CholeskyQR2 is backward stable while ``cond^2 eps`` is
#: well below 1 (here at most 2e-6; Yamamoto et al. 2015), and then agrees with the QR and SVD
#: route as that agrees with itself (``tests/test_fit_covariance.py``). Above it, and where the
#: condition number is not finite, the caller computes the covariance again by the QR
#: (:func:`gram_untrusted`).
GRAM_CONDITION = 1e5
#: Parameters up to which the batch solver's answers take the Gram route: its Cholesky, products
#: and Jacobi SVD are written out over P, a program that grows like P^3 where LAPACK's QR does
#: not. At P = 4 (one channel) it is the faster answer of many small tables; at P = 6 and 8 (two
#: and three channels) it ran no faster than the QR's (fit_batch of 4,096 RGB tables of 64
#: samples: 333 against 250 ms) and took 7-40 s longer to trace and compile (4,096 RGB tables:
#: the first fit_batch 49 against 16 s).
GRAM_MAX_PARAMETERS = 4
#: Kinds of covariance ``fit(covariance=...)`` computes: ``"auto"`` is ``"rings"`` where the
#: residuals are structured and ``"robust"`` elsewhere (:func:`brdf_fit.fit`); ``"rings"`` is the
#: covariance over incidence angles of :func:`brdf_fit.fitting.misfit_covariance` (one table of
#: at least three incidence angles; otherwise, and in :func:`brdf_fit.fit_batch`, ``"robust"``).
COVARIANCES = ("auto", "robust", "gauss-newton", "rings")


class GaussNewtonStats(NamedTuple):
    """Covariance and friends in the constrained space (arrays over all P parameters): what
    :func:`gauss_newton_stats` returns, a PyTree (jax arrays inside jit, NumPy after)."""

    covariance: Any
    correlation: Any
    stderr: Any
    #: of ``J`` with unit-norm columns
    condition_number: Any
    #: free parameters with a non-zero Jacobian column
    identified: Any
    #: residuals (rows of ``J`` or residuals not 0) less identified parameters, at least 1
    dof: Any
    #: ``sum r^2 / dof``
    s2: Any


def gram_untrusted(condition_number: Any) -> Any:
    """The tables whose covariance by the Gram matrix is to be computed again by the QR: a
    condition number above :data:`GRAM_CONDITION`, infinite (a singular identified block, which
    the Gram cannot tell from a merely ill-conditioned one) or NaN. NumPy or jax arrays."""
    return ~(condition_number <= GRAM_CONDITION)


def gauss_newton_stats(
    jac_theta: Any,
    residuals: Any,
    free: Any,
    kind: Any = "robust",
    lapack: bool = True,
    gram: bool = False,
) -> GaussNewtonStats:
    """Covariance from the Jacobian ``d r / d theta`` (M, P) and residuals (M,) at the solution, in
    ``jax.numpy`` (jit / vmap over tables).

    ``kind="gauss-newton"``: ``s^2 (J^T J)^-1`` (residuals of equal variance).
    ``kind="robust"`` (or a boolean array, True for robust, inside jit): the sandwich
    ``(J^T J)^-1 J^T diag(r^2 / (1 - h)^2) J (J^T J)^-1`` (White's
    heteroscedasticity-consistent estimator with MacKinnon & White's HC3 leverages), right when the
    residuals' spread varies over the samples -- as for multiplicative noise under the log loss.
    Held parameters (``free`` false) get 0 variance; free ones with a zero column get ``inf``.

    By the SVD of the column-normalised Jacobian ``Jn = U S V^T`` (Golub & Van Loan 2013, sec.
    5.3.6; from the QR of Jn): ``(Jn^T Jn)^-1 = V S^-2 V^T``, the leverages are the row norms of
    ``U = Jn V S^-1``, and the
    condition number is ``S_max / S_min`` -- resolved to ~1e16 in float64, where the eigenvalues of
    ``Jn^T Jn`` resolve it only to ~1e8 (the threshold :data:`ILL_CONDITIONED` sits there).
    Unidentified columns are zeroed: their singular values are 0 and sort last, so the first
    ``n_id`` singular triplets are those of the identified block. ``lapack``: the QR and SVD by
    LAPACK (the fastest for a batch of many tables), or by :mod:`brdf_fit.fitting` (a program
    without LAPACK, for one table: loading LAPACK costs a new process more than the factorisation
    of one Jacobian); both are backward stable and agree to rounding.

    ``gram``: the R factor of Jn by CholeskyQR2 instead, from its Gram matrix ``Jn^T Jn``
    (:func:`brdf_fit.fitting._small_linalg.cholesky_qr2`: two fused passes over the rows and P x P
    Cholesky factorisations; ``lapack`` is then not used), and from it, without the SVD's vectors:
    ``(Jn^T Jn)^-1 = R^-1 R^-T`` (the product of the two triangular inverses the passes apply), the
    leverages as the squared row norms of its orthonormal Q, the HC3 meat and the sums over the
    rows as fused reductions, and the condition number ``S_max / S_min`` from the singular values
    of R alone (:func:`~brdf_fit.fitting._small_linalg.singular_values`, the one-sided Jacobi
    sweeps without V; each value to about ``eps`` times the largest, as the QR route's, so the
    two agree to about ``cond eps``). An identified column with a zero Cholesky pivot (R exactly
    singular) gets ``cond = inf`` and an infinite covariance. A fraction of the QR's time for a
    batch of many small tables under ``vmap``. Forming the Gram squares the condition number (Higham
    2002, "Accuracy and Stability of Numerical Algorithms", ch. 20), which the second pass of
    CholeskyQR2 repairs only while ``cond^2 eps`` is well below 1 (Yamamoto et al. 2015, ETNA 44):
    the caller computes the tables that :func:`gram_untrusted` names (a condition number above
    :data:`GRAM_CONDITION` or not finite) again without it (the batch solver,
    :mod:`brdf_fit.fitting._lockstep`).
    """
    import jax.numpy as jnp

    from brdf_fit.fitting._small_linalg import cholesky_qr2, matmul, singular_values, sums, thin_svd

    j, r = jac_theta, residuals
    p = j.shape[1]
    # the columns' squared norms, the rows that are not all 0 and sum r^2
    cols = [j[:, k] for k in range(p)]
    nonzero = functools.reduce(jnp.logical_or, (c != 0 for c in cols), r != 0)
    if gram:  # in one reduction (small_linalg.sums; the count as a float, exact to 2^53 rows)
        *squares, n_rows, rr = sums([c * c for c in cols] + [nonzero.astype(j.dtype), r * r])
        squares, n_rows = jnp.stack(squares), n_rows.astype(int)
    else:  # the QR routes' sums, as fit() of one table has always summed them
        squares, n_rows, rr = jnp.sum(j * j, axis=0), jnp.sum(nonzero), jnp.sum(r * r)
    norms = jnp.sqrt(squares)
    scale = jnp.max(jnp.where(free, norms, 0.0))
    identified = free & (norms > 1e-12 * scale) & jnp.isfinite(norms)
    n_id = jnp.sum(identified)
    norms_safe = jnp.where(identified, norms, 1.0)
    jn = jnp.where(identified, j / norms_safe, 0.0)
    dof = jnp.maximum(n_rows - n_id, 1)
    m_rows = jn.shape[0]
    # fewer rows than parameters: zero rows added, so that there are P singular values (the extra
    # ones are 0 and the parameters they belong to undetermined)
    jn_rows = jnp.concatenate([jn, jnp.zeros((max(p - m_rows, 0), p), jn.dtype)]) if m_rows < p else jn
    if gram:  # Jn^T Jn is P x P whatever the rows: no padding needed
        q, r_factor, w = cholesky_qr2(jn, inverse=True)
        # a zero pivot of an identified column: R is singular, exactly (a zero row)
        singular = jnp.any(identified & (jnp.diagonal(r_factor) == 0))
        # the singular values of R, as those of R^T (whose Jacobi sweeps converge a sweep sooner:
        # 4-5 against 5-6 on the per-texel benchmark); a singular R's are not needed (cond = inf),
        # and took 11-13 sweeps, which under vmap every table of its batch waits for
        sv = singular_values(jnp.where(singular, jnp.eye(p, dtype=jn.dtype), r_factor.T))
        # unsorted: the unidentified columns of R are exactly 0 and stay so in the sweeps, and the
        # identified block's n_id values are positive where it is not singular
        positive = sv > 0
        singular = (n_id > 0) & (singular | (jnp.sum(positive) != n_id))
        s_min = jnp.min(jnp.where(positive, sv, jnp.inf))
        s_max = jnp.max(sv)
        # (Jn^T Jn)^+ = R^-1 R^-T on the identified block
        bread = matmul(w, w.T)
        # the squared row norms of the orthonormal Q: the leverages to the rounding unit (those of
        # U = Jn V S^-1 lose digits to cancellation where a leverage is near 1)
        leverages = sum(q[:, k] * q[:, k] for k in range(p))
    else:
        # The SVD of Jn through a Householder QR (Golub & Van Loan 2013, sec. 5.4.5): the singular
        # values and right vectors of the P x P factor R are those of Jn to working precision, and
        # the QR of a tall matrix costs a fraction of its SVD with U (about 1/4 at 100,000 x 4)
        if lapack:
            _, sv, vt = jnp.linalg.svd(jnp.linalg.qr(jn_rows, mode="r"))
        else:
            sv, vt = thin_svd(jn_rows)
        keep = jnp.arange(p) < n_id  # the identified block's singular values (zeros sort last)
        s_min, s_max = jnp.min(jnp.where(keep, sv, jnp.inf)), sv[0]
        inv_s2 = jnp.where(keep & (sv > 0), 1.0 / jnp.where(sv > 0, sv * sv, 1.0), 0.0)
        bread = (vt.T * inv_s2) @ vt
        singular = (n_id > 0) & ~(s_min > 0)
    ok = (n_id > 0) & ~singular
    cond = jnp.where(ok, s_max / jnp.where(ok, s_min, 1.0), jnp.inf)

    def robust_cov():
        if gram:
            return hc3_sandwich(jn, r, xp=jnp, leverages=leverages, bread=bread)
        return hc3_sandwich(jn, r, (vt, inv_s2), xp=jnp)

    if isinstance(kind, str):
        cov_n = rr / dof * bread if kind == "gauss-newton" else robust_cov()
    else:  # a traced flag: one program serves both kinds
        cov_n = jnp.where(kind, robust_cov(), rr / dof * bread)
    both = identified[:, None] & identified[None, :]
    cov_n = jnp.where(singular & both, jnp.inf, cov_n)
    cov = jnp.where(both, cov_n / jnp.outer(norms_safe, norms_safe), 0.0)
    d = jnp.sqrt(jnp.abs(jnp.diag(cov)))
    d_safe = jnp.where((d > 0) & jnp.isfinite(d), d, 1.0)
    # |rho| <= 1 in exact arithmetic; round-off of a near-singular J can break it
    corr = jnp.where(both, jnp.clip(cov / jnp.outer(d_safe, d_safe), -1.0, 1.0), jnp.nan)
    unidentified = free & ~identified
    stderr = jnp.where(unidentified, jnp.inf, jnp.where(free, d, 0.0))
    cov = jnp.where(unidentified[:, None] | unidentified[None, :], jnp.nan, cov)
    cov = jnp.where(jnp.diag(unidentified), jnp.inf, cov)
    return GaussNewtonStats(
        covariance=cov,
        correlation=corr,
        stderr=stderr,
        condition_number=cond,
        identified=identified,
        dof=dof,
        s2=rr / dof,
    )


def hc3_sandwich(
    j: Any,
    r: Any,
    svd: tuple[Any, Any] | None = None,
    xp: Any = None,
    leverages: Any = None,
    bread: Any = None,
) -> Any:
    """The HC3 sandwich ``(J^T J)^-1 (sum_g s_g s_g^T) (J^T J)^-1`` of residuals ``r`` and their
    Jacobian ``j`` (both weighted, ``sqrt(w) r`` and ``sqrt(w) J``), in ``xp`` (NumPy, or
    jax.numpy by default: under jit and vmap).

    ``j`` (M, P) with ``r`` (M,): a score per residual, ``s_i = J_i r_i / (1 - h_i)`` with the
    leverage ``h_i = J_i (J^T J)^-1 J_i^T`` (MacKinnon & White 1985, HC3; White 1980 without the
    leverages), so that the meat is ``J^T diag(r^2 / (1 - h)^2) J``. ``j`` (N, C, P) with ``r``
    (N, C): the C residuals of a sample share its noise, and its score is the sum over its
    channels, ``s_n = sum_c J_nc r_nc / (1 - h_nc)`` (the sample a cluster; for C = 1 the same).

    ``(J^T J)^-1 = V S^-2 V^T`` and the leverages (the squared row norms of ``U = J V S^-1``) come
    from the SVD ``J = U S V^T``: ``svd = (vt (P, P), inv_s2 (P,))`` when the caller has it, with
    ``inv_s2 = 1 / s^2`` for the singular triplets kept and 0 for those left out (a pseudo-inverse
    on the identified block); otherwise the thin SVD of ``j``, every non-zero singular value kept.

    ``leverages`` (M,) (jax.numpy, ``j`` (M, P)) with ``bread`` (P, P): the ``h_i`` and
    ``(J^T J)^-1`` when the caller has them (the Gram route of :func:`gauss_newton_stats`: from its
    orthonormal Q and ``R^-1 R^-T``; ``svd`` is then not used); the meat is then the weighted
    Gram of :func:`brdf_fit.fitting._small_linalg.gram` (weights ``r^2 / (1 - h)^2``), elementwise
    sums over the rows rather than matrix products: faster under ``vmap`` over many small tables.

    References
    ----------
    - MacKinnon, J. G. & White, H. 1985. "Some heteroskedasticity-consistent covariance matrix
      estimators with improved finite sample properties". Journal of Econometrics 29(3), 305-325
      (HC3, their eq. for ``HCCME`` with ``u_i^2 / (1 - h_i)^2``).
    - White, H. 1980. Econometrica 48(4), 817-838 (the sandwich).
    """
    if xp is None:
        import jax.numpy as xp
    jf = j.reshape(-1, j.shape[-1])
    rf = r.reshape(-1)
    if bread is None or leverages is None:
        if svd is None:
            _, sv, vt = xp.linalg.svd(jf, full_matrices=False)
            inv_s2 = xp.where(sv > 0, 1.0 / xp.where(sv > 0, sv * sv, 1.0), 0.0)
        else:
            vt, inv_s2 = svd
        bread = (vt.T * inv_s2) @ vt
    if leverages is None:
        us = (jf @ vt.T) * xp.sqrt(inv_s2)  # U over the kept triplets (0 in the others' columns)
        lev = xp.sum(us * us, axis=1)
    else:
        lev = leverages
    # a leverage of 1 (a residual that a parameter of its own fits exactly) would divide by 0
    lev = xp.minimum(lev, 1.0 - 1e-12)
    if leverages is not None and j.ndim == 2:
        from brdf_fit.fitting._small_linalg import gram, matmul

        return matmul(matmul(bread, gram(jf, (rf / (1.0 - lev)) ** 2)), bread)
    scores = jf * (rf / (1.0 - lev))[:, None]
    if j.ndim == 3:
        scores = scores.reshape(j.shape).sum(axis=1)
    return bread @ (scores.T @ scores) @ bread
