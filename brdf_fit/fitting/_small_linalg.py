"""The SVD of a tall, thin matrix in ``jax.numpy`` loops, without LAPACK.

The covariance of a fit needs the singular values and right singular vectors of the Jacobian
(M, P), with M up to 10^5 rows and P a few parameters. XLA's CPU backend runs ``jnp.linalg.qr`` and
``jnp.linalg.svd`` as LAPACK calls, and a process pays for loading SciPy's LAPACK the first time it
needs one (0.2-0.25 s, a fifth of what ``brdf-fit fit`` spends above ``import jax`` on a warm
cache). These routines are plain XLA operations instead, vectorised over a batch under ``vmap``;
LAPACK stays the faster choice for a batch of many tables
(:func:`brdf_fit.fitting.gauss_newton_stats` chooses):

- :func:`householder_r`: the triangular factor R of the Householder QR (Golub & Van Loan 2013,
  "Matrix Computations", 4th ed., Algorithm 5.2.1), backward stable: the singular values of R are
  those of the matrix to working precision. (Under ``vmap`` over many tables it makes three
  passes over the Jacobians per column where LAPACK works in cache, about twice LAPACK's time for
  1,024 tables; for one table the difference is a millisecond, and the loop compiles to less code
  than the shifted CholeskyQR3 of Fukaya et al. 2020, which was tried.)
- :func:`jacobi_svd`: the one-sided Jacobi SVD of the small square R (Hestenes 1958; Demmel &
  Veselić 1992, "Jacobi's method is more accurate than QR", SIAM J. Matrix Anal. Appl. 13(4)),
  whose small singular values keep their relative accuracy when the columns are scaled alike.
- :func:`gram_svd`: the same ``(s, vt)`` through CholeskyQR2 (Fukaya et al. 2014; Yamamoto et
  al. 2015): the Cholesky factor ``R1`` of the Gram matrix ``A^T A`` (:func:`cholesky_upper`),
  ``Q1 = A R1^-1``, then once more on ``Q1``: ``R = R2 R1``, then :func:`jacobi_svd` of ``R``.
  Two passes over the rows, each fused into a single reduction, where the Householder QR makes
  ``3 P``: under ``vmap`` over many small tables, faster than LAPACK too. Forming ``A^T A``
  squares the condition number (Higham 2002, "Accuracy and Stability of Numerical Algorithms",
  2nd ed., SIAM, ch. 20 on the normal equations; the Cholesky factor is backward stable for the
  Gram it is given, ch. 10), so ``R1`` alone carries relative errors of ``cond(A)^2 eps`` and
  ``Q1`` is orthonormal only to that; the second pass, on a ``Q1`` of condition near 1, restores
  a backward-stable ``R`` as long as ``cond(A)^2 eps`` is well below 1 (Yamamoto et al. 2015): a
  caller uses it only where it checks the condition number it returns
  (:func:`brdf_fit.fitting.gauss_newton_stats` with ``gram=True``, which takes ``R^-1`` from the
  two passes, ``cholesky_qr2(inverse=True)``, and of the SVD of ``R`` only its values,
  :func:`singular_values`).

References
----------
- Golub, G. H. & Van Loan, C. F. 2013. *Matrix Computations*, 4th ed., Johns Hopkins.
- Higham, N. J. 2002. *Accuracy and Stability of Numerical Algorithms*, 2nd ed., SIAM.
- Fukaya, T., Nakatsukasa, Y., Yanagisawa, Y. & Yamamoto, Y. 2014. "CholeskyQR2: a simple and
  communication-avoiding algorithm for computing a tall-skinny QR factorization on a large-scale
  parallel system". ScalA '14, 31-38.
- Yamamoto, Y., Nakatsukasa, Y., Yanagisawa, Y. & Fukaya, T. 2015. "Roundoff error analysis of
  the CholeskyQR2 algorithm". Electronic Transactions on Numerical Analysis 44, 306-326.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "cholesky_qr2",
    "cholesky_upper",
    "gram",
    "gram_svd",
    "householder_r",
    "jacobi_svd",
    "matmul",
    "singular_values",
    "sums",
    "thin_svd",
    "upper_inverse",
    "upper_product",
]

#: Sweeps of the one-sided Jacobi method at most; it converges quadratically, in 5-10 sweeps to
#: working precision for the matrices of a fit (P <= 64).
MAX_SWEEPS = 30
#: A Cholesky pivot at most this many rounding units of the largest diagonal entry is taken as 0
#: (its row of R set to 0): the column is dependent on the ones before it to working precision of
#: the Gram matrix, whose rounding alone leaves pivots of this size (Higham 2002, ch. 10).
PIVOT_EPS = 64
#: Up to this size the Jacobi sweeps are unrolled over their P (P - 1) / 2 column pairs: the
#: P of the batch answers' Gram route (:data:`brdf_fit.fitting._covariance.GRAM_MAX_PARAMETERS`);
#: at P = 8 the unrolled sweeps alone took 5 s to compile.
UNROLLED_PAIRS_P = 4


def householder_r(a: jax.Array) -> jax.Array:
    """The upper-triangular factor R (P, P) of ``a = Q R``, ``a`` (M, P) with M >= P.

    Golub & Van Loan 2013, Algorithm 5.2.1, one reflector per column in a ``fori_loop`` (a program
    of a few kernels whatever P is). R's diagonal may be negative (each reflector maps its column
    to ``-sign(x_k) ||x|| e_k``, which avoids cancellation); a zero column gives a zero row of R.
    """
    m, p = a.shape
    rows = jnp.arange(m)
    cols = jnp.arange(p)

    def reflect(k, a):
        x = jnp.where(rows >= k, a[:, k], 0.0)
        norm = jnp.sqrt(jnp.sum(x * x))
        alpha = -jnp.where(x[k] < 0, -1.0, 1.0) * norm
        v = x - jnp.where(rows == k, alpha, 0.0)
        vv = jnp.sum(v * v)
        beta = jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)
        # H = I - beta v v^T on the columns k.. (those before k are already reduced)
        w = jnp.where(cols >= k, v @ a, 0.0)
        return a - beta * v[:, None] * w[None, :]

    a = jax.lax.fori_loop(0, p, reflect, a)
    return jnp.triu(a[:p])


def _pairs(p: int) -> tuple[np.ndarray, np.ndarray]:
    ij = np.array(list(itertools.combinations(range(p), 2)), dtype=np.int32).reshape(-1, 2)
    return ij[:, 0], ij[:, 1]


def jacobi_svd(
    r: jax.Array, unrolled: bool = False, vectors: bool = True, order: bool = True
) -> tuple[jax.Array, jax.Array | None]:
    """``(s, vt)`` of a square ``r`` (P, P): singular values in descending order and the right
    singular vectors as rows, ``r = U diag(s) vt``; ``vt`` is None when not ``vectors``.

    Cyclic one-sided Jacobi: each rotation of a column pair (i, j) makes ``r_i . r_j = 0``; the
    sweeps stop when every pair is orthogonal to ``eps sqrt(|r_i|^2 |r_j|^2)`` or after
    :data:`MAX_SWEEPS`. The singular values are then the column norms, V the product of the
    rotations. Zero columns stay zero (singular value 0, sorted last).

    ``vectors=False``: the singular values only (:func:`singular_values`): the same rotations,
    without V's (with ``unrolled`` V is then not carried at all); ``order=False``: in the order
    of the columns, not sorted.

    ``unrolled`` (for P up to :data:`UNROLLED_PAIRS_P`): each sweep written out entry by entry,
    the faster program under ``vmap`` over many small matrices (the batch solver's answers), but
    a larger one: inside the engine's program for one table it added 5-9 s to its compilation
    (measured on a Cornell RGB table, P = 8), so that program keeps the loop over the pairs.
    """
    p = r.shape[-1]
    if p == 1:
        s = jnp.abs(r[0])
        return s, jnp.ones((1, 1), r.dtype) if vectors else None
    ii, jj = _pairs(p)
    eps = jnp.finfo(r.dtype).eps

    def turn(ai, aj, vi, vj, off, dot, comb):
        """The rotation of the column pair ``(ai, aj)`` (and of V's ``(vi, vj)``) that makes them
        orthogonal, and ``off`` updated with their cosine before it; ``dot(x, y)`` and
        ``comb(a, x, b, y) = a x + b y`` of the columns' representation."""
        alpha, beta, gamma = dot(ai, ai), dot(aj, aj), dot(ai, aj)
        scale = jnp.sqrt(alpha * beta)
        # a pair already orthogonal to working precision is left as it is (no division by ~0)
        on = jnp.abs(gamma) > eps * scale
        g = jnp.where(on, gamma, 1.0)
        zeta = (beta - alpha) / (2.0 * g)
        t = jnp.where(zeta >= 0, 1.0, -1.0) / (jnp.abs(zeta) + jnp.sqrt(1.0 + zeta * zeta))
        c = jnp.where(on, 1.0 / jnp.sqrt(1.0 + t * t), 1.0)
        s = jnp.where(on, c * t, 0.0)
        rel = jnp.abs(gamma) / jnp.where(scale > 0, scale, 1.0)
        off = jnp.maximum(off, jnp.where(scale > 0, rel, 0.0))
        if vi is None:  # the singular values only: V is not accumulated
            return comb(c, ai, -s, aj), comb(s, ai, c, aj), None, None, off
        return comb(c, ai, -s, aj), comb(s, ai, c, aj), comb(c, vi, -s, vj), comb(s, vi, c, vj), off

    def unfinished(state):
        return (state[-2] > eps) & (state[-1] < MAX_SWEEPS)

    zero, inf, eye = jnp.zeros((), r.dtype), jnp.asarray(jnp.inf, r.dtype), jnp.eye(p, dtype=r.dtype)
    if unrolled and p <= UNROLLED_PAIRS_P:
        # Entry by entry, the pairs at static indices: every entry a scalar, so that under vmap
        # over many small matrices each operation is one vector operation over the batch (on the
        # (P, P) arrays, the rotations' short reductions and updates at dynamic indices ran
        # 4 x 4 matrices several times slower).
        def dot(x, y):
            return sum((xk * yk for xk, yk in zip(x, y, strict=True)), start=zero)

        def comb(a, x, b, y):
            return tuple(a * xk + b * yk for xk, yk in zip(x, y, strict=True))

        def sweep_entries(state):
            ac, vc, _, n = state
            ac, vc, off = list(ac), list(vc), zero
            for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
                ac[i], ac[j], vc[i], vc[j], off = turn(ac[i], ac[j], vc[i], vc[j], off, dot, comb)
            return tuple(ac), tuple(vc), off, n + 1

        columns = lambda m: tuple(tuple(m[k, c] for k in range(p)) for c in range(p))  # noqa: E731
        init = (columns(r), columns(eye) if vectors else (None,) * p, inf, jnp.asarray(0))
        ac, vc, _, _ = jax.lax.while_loop(unfinished, sweep_entries, init)
        a = jnp.stack([jnp.stack(col) for col in ac], axis=1)
        v = jnp.stack([jnp.stack(col) for col in vc], axis=1) if vectors else None
    else:

        def sweep(state):
            def rotate(k, inner):
                a, v, off = inner
                i, j = jnp.asarray(ii)[k], jnp.asarray(jj)[k]
                ai, aj, vi, vj, off = turn(
                    a[:, i], a[:, j], v[:, i], v[:, j], off, lambda x, y: jnp.sum(x * y), _comb
                )
                return a.at[:, i].set(ai).at[:, j].set(aj), v.at[:, i].set(vi).at[:, j].set(vj), off

            a, v, _, n = state
            return *jax.lax.fori_loop(0, ii.size, rotate, (a, v, zero)), n + 1

        a, v, _, _ = jax.lax.while_loop(unfinished, sweep, (r, eye, inf, jnp.asarray(0)))
    s = jnp.sqrt(jnp.sum(a * a, axis=0))  # the column norms
    if not order:
        return s, v.T if vectors else None
    idx = jnp.argsort(-s)
    return s[idx], v[:, idx].T if vectors else None


def singular_values(r: jax.Array) -> jax.Array:
    """The singular values (P,) of a square ``r`` in no particular order (the column norms after
    the sweeps; a caller that wants the largest and smallest takes ``max`` and ``min``: a sort is
    an operation of its own under ``vmap``): :func:`jacobi_svd` without the vectors, its sweeps
    written out for P up to :data:`UNROLLED_PAIRS_P`. Each to its backward-stable accuracy, about
    ``eps`` times the largest (Demmel & Veselić 1992); a zero column of ``r`` stays a zero."""
    return jacobi_svd(r, unrolled=True, vectors=False, order=False)[0]


def _comb(a: jax.Array, x: jax.Array, b: jax.Array, y: jax.Array) -> jax.Array:
    return a * x + b * y


def thin_svd(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(s, vt)`` of a tall ``a`` (M, P), M >= P: :func:`jacobi_svd` of :func:`householder_r`."""
    return jacobi_svd(householder_r(a))


def sums(terms: list[jax.Array] | tuple[jax.Array, ...]) -> tuple[jax.Array, ...]:
    """The sums over their axis 0 of arrays (M, ...) of one dtype, as one variadic reduction: under
    ``vmap`` a single loop over the rows of the batch, into which XLA fuses the terms' products.
    (XLA's CPU backend of jaxlib 0.10 hands a ``jnp.sum`` over the rows to its YNNPACK library
    instead, with the summand written out first: under ``vmap`` over 2,048 tables of 64 rows the
    leverages and weights of the HC3 meat took 2-4 ms so, the whole answer 7-10 ms.)"""
    terms = tuple(terms)
    zeros = tuple(jnp.zeros((), t.dtype) for t in terms)
    return jax.lax.reduce(terms, zeros, lambda x, y: tuple(u + v for u, v in zip(x, y, strict=True)), (0,))


def gram(a: jax.Array, weights: jax.Array | None = None) -> jax.Array:
    """``a^T diag(weights) a`` (P, P) of ``a`` (M, P): the ``P (P + 1) / 2`` sums over the rows as
    one variadic reduction (:func:`sums`; a batch of small matrix products runs several times
    slower on CPU)."""
    p = a.shape[-1]
    b = a if weights is None else a * weights[:, None]
    pairs = [(i, k) for i in range(p) for k in range(i, p)]
    out = sums([b[:, i] * a[:, k] for i, k in pairs])
    entries: list[list[jax.Array]] = [[jnp.zeros((), a.dtype)] * p for _ in range(p)]
    for (i, k), v in zip(pairs, out, strict=True):
        entries[i][k] = entries[k][i] = v
    return jnp.stack([jnp.stack(row) for row in entries])


def cholesky_upper(g: jax.Array) -> jax.Array:
    """The upper-triangular ``r`` (P, P) with ``g = r^T r`` for a symmetric positive semi-definite
    ``g``: the Cholesky factorisation (Golub & Van Loan 2013, Algorithm 4.2.1), unrolled over the
    static P (under ``vmap`` each operation is one vector operation over the batch).

    A pivot at most :data:`PIVOT_EPS` rounding units of the largest diagonal entry (from a zero
    column of the matrix whose Gram ``g`` is, or from one dependent on the columns before it)
    gives a zero row of ``r`` instead of a square root of round-off or of a negative number: ``r``
    then has a zero singular value, which :func:`jacobi_svd` sorts last.
    """
    p = g.shape[-1]
    top = jnp.max(jnp.diagonal(g))
    tiny = PIVOT_EPS * jnp.finfo(g.dtype).eps * jnp.where(top > 0, top, 1.0)
    zero = jnp.zeros((), g.dtype)
    r: list[list[jax.Array]] = [[zero] * p for _ in range(p)]
    for k in range(p):
        s = g[k, k] - sum((r[i][k] ** 2 for i in range(k)), start=zero)
        ok = s > tiny
        d = jnp.sqrt(jnp.where(ok, s, 1.0))
        r[k][k] = jnp.where(ok, d, 0.0)
        for j in range(k + 1, p):
            t = g[k, j] - sum((r[i][k] * r[i][j] for i in range(k)), start=zero)
            r[k][j] = jnp.where(ok, t / d, 0.0)
    return jnp.stack([jnp.stack(row) for row in r])


def upper_inverse(r: jax.Array) -> jax.Array:
    """The inverse of an upper-triangular ``r`` (P, P) by back substitution, unrolled over P, with
    the zero rows of :func:`cholesky_upper` (a zero pivot) mapped to zero rows and columns: the
    inverse of the block of the non-zero pivots, the others left out."""
    p = r.shape[-1]
    zero = jnp.zeros((), r.dtype)
    ok = [r[k, k] != 0 for k in range(p)]
    inv_d = [jnp.where(ok[k], 1.0 / jnp.where(ok[k], r[k, k], 1.0), 0.0) for k in range(p)]
    w: list[list[jax.Array]] = [[zero] * p for _ in range(p)]
    for j in range(p):
        w[j][j] = inv_d[j]
        for i in reversed(range(j)):  # row i of r times column j of w is 0
            t = sum((r[i, k] * w[k][j] for k in range(i + 1, j + 1)), start=zero)
            w[i][j] = -t * inv_d[i]
    return jnp.stack([jnp.stack(row) for row in w])


def cholesky_qr2(a: jax.Array, inverse: bool = False) -> tuple[jax.Array, ...]:
    """``(q, r)`` with ``a = q r`` for ``a`` (M, P) by CholeskyQR2 (module docstring): R1 of the
    Gram of ``a``, then R2 of the Gram of ``Q1 = a R1^-1``; ``r = R2 R1`` (P, P) and
    ``q = Q1 R2^-1`` (M, P), orthonormal to working precision where ``cond(a)^2 eps`` is well below
    1. A zero or dependent column gives a zero row of R1 (:func:`cholesky_upper`) and zero columns
    of ``Q1`` and ``q`` (:func:`upper_inverse`), so ``r`` keeps that zero row.

    ``inverse``: ``(q, r, w)`` with ``w = R1^-1 R2^-1 = r^-1`` (P, P), the product of the two
    inverses the passes apply (no third one): upper triangular, with zero rows and columns at the
    zero pivots (the inverse of the block of the others, as :func:`upper_inverse`)."""

    def times_upper(x, w):  # x R^-1 column by column, written out: fused into the reductions
        return jnp.stack([sum(x[:, i] * w[i, j] for i in range(j + 1)) for j in range(p)], axis=1)

    p = a.shape[-1]
    r1 = cholesky_upper(gram(a))
    w1 = upper_inverse(r1)
    q1 = times_upper(a, w1)
    r2 = cholesky_upper(gram(q1))
    w2 = upper_inverse(r2)
    q = times_upper(q1, w2)
    if inverse:
        return q, upper_product(r2, r1), upper_product(w1, w2)
    return q, upper_product(r2, r1)


def matmul(x: jax.Array, y: jax.Array) -> jax.Array:
    """``x @ y`` of small (P, K) and (K, Q) matrices written out entry by entry: under ``vmap``
    over many tables one vector operation per term (XLA's batched dot of 2,048 4 x 4 products
    took 3-4 times as long on CPU)."""
    zero = jnp.zeros((), x.dtype)
    rows = [
        [sum((x[i, k] * y[k, j] for k in range(x.shape[1])), start=zero) for j in range(y.shape[1])]
        for i in range(x.shape[0])
    ]
    return jnp.stack([jnp.stack(row) for row in rows])


def upper_product(x: jax.Array, y: jax.Array) -> jax.Array:
    """``x @ y`` of two upper-triangular (P, P), written out over their ``P (P + 1) (P + 2) / 6``
    non-zero terms (under ``vmap`` one vector operation each over the batch)."""
    p = x.shape[-1]
    zero = jnp.zeros((), x.dtype)
    rows = [
        [sum((x[i, k] * y[k, j] for k in range(i, j + 1)), start=zero) if j >= i else zero for j in range(p)]
        for i in range(p)
    ]
    return jnp.stack([jnp.stack(row) for row in rows])


def gram_svd(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(s, vt)`` of ``a`` (M, P): :func:`jacobi_svd` of the R of :func:`cholesky_qr2`. Backward
    stable where ``cond(a)^2 eps`` is well below 1 (module docstring), which the caller checks on
    the condition number ``s[0] / s[-1]`` it gets."""
    return jacobi_svd(cholesky_qr2(a)[1], unrolled=True)
