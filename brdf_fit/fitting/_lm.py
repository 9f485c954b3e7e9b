"""The default least-squares solver: Levenberg-Marquardt on fused normal equations, as an
optimistix solver.

optimistix's stock :class:`optimistix.LevenbergMarquardt` is general: it linearises the residual
function at every step, solves the damped system through lineax, and stops on a Cauchy test that
compares the change of every residual with that residual (``|dr_i| <= atol + rtol |r_i|``). For a
BRDF fit of a few parameters and thousands of residuals that costs in two places:

- every step handles the (M, P) Jacobian several times (linearise, transpose, solve), where the
  step needs only the P x P normal matrix ``A = J^T J`` and the gradient ``g = J^T r``;
- the residual-wise test waits for the residuals that are near 0 to stop moving in absolute terms,
  which Gauss-Newton, converging linearly when the model misfits, reaches only after many steps
  that no longer change the cost.

:class:`FusedLevenbergMarquardt` is an :class:`optimistix.AbstractLeastSquaresSolver` that gets
``(cost, A, g)`` in one pass over the samples from the closed-form Jacobian
(:func:`normal_equations`; no linear operator over the (M, P) Jacobian is built). It solves the
damped P x P system by a Cholesky factorisation that follows the system's structure, one 2 x 2
block per channel and m, n (and k) coupled to all (:func:`solve_normal`), written as vector
operations over a batch of fits (where a batched LAPACK call would loop). Each step evaluates the
model once: the first only evaluates the start (:meth:`FusedLevenbergMarquardt.init`). It
stops on the tests of MINPACK's ``lmder``
(Moré 1978), asked of the undamped Gauss-Newton step ``-A^-1 g`` at each accepted point rather
than of the damped step just taken (a damped step is small also where the damping holds it back):

- ``ftol``: the Gauss-Newton decrement ``g^T A^-1 g / 2``, what the model could still gain, is at
  most ``FTOL_FACTOR * rtol`` of the cost;
- ``xtol``: that step moves every entry of ``u`` by at most ``rtol (1 + |u|)`` (``u`` is the
  unconstrained vector: log m, log kd, log ks, log(n - 1), so this is a relative change);
- ``gtol``: the cosine of the angle between the residual vector and every column of the
  Jacobian is at most ``atol`` (first-order optimality, independent of scale).

The damping is Marquardt's (``A + mu diag(A)``, Marquardt 1963) with Nielsen's update of ``mu``
from the gain ratio (Nielsen 1999; Madsen, Nielsen & Tingleff 2004, Sec. 3.2), and no step moves
an entry of ``u`` by more than :data:`MAX_STEP` (a box trust region: from a far start, a direction
whose curvature vanishes would otherwise send the iterate to a plateau such as ``n -> inf``).
Parameters that are held have zero Jacobian columns and stay where they are (their row of the
damped system is the identity), as do a kd or ks on their way to the bound ``0``, which the
engine's active set then holds there.

The stock solver stays selectable (``solver="optx-lm"``) and is the reference of the tests: the
same final cost to a relative ``1e-9`` over the recovery grid (``tests/test_lm.py``).

References
----------
- Marquardt, D. W. 1963. "An algorithm for least-squares estimation of nonlinear parameters".
  SIAM J. Appl. Math. 11(2), 431-441.
- Moré, J. J. 1978. "The Levenberg-Marquardt algorithm: implementation and theory". Numerical
  Analysis, Lecture Notes in Mathematics 630, 105-116 (the scaled damping, the convergence tests).
- Nielsen, H. B. 1999. "Damping parameter in Marquardt's method". Report IMM-REP-1999-05, DTU.
- Madsen, K., Nielsen, H. B. & Tingleff, O. 2004. "Methods for non-linear least squares
  problems", 2nd ed., IMM, DTU, Sec. 3.2 (Algorithm 3.16).
- Kidger, P. & Garcia, J. 2024. optimistix (``AbstractLeastSquaresSolver``),
  https://docs.kidger.site/optimistix/.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import PyTree

from brdf_fit.fitting._jacobian import residuals_and_jacobian
from brdf_fit.fitting._problem import ModelSpec, ProblemData

__all__ = ["FusedLevenbergMarquardt", "normal_equations", "solve_normal", "solve_spd"]

#: Nielsen's starting damping, relative to the scale ``D`` (``mu = 1e-3`` in Madsen et al. 2004).
MU_START = 1e-3
#: A damping above this finds no descent in the floating-point precision (MINPACK's
#: ``info = 6, 7``): converged where the Gauss-Newton step is small, else failed (stagnation).
MU_MAX = 1e16
#: The ``ftol`` test asks for a Gauss-Newton decrement below this share of ``rtol`` times the
#: cost, so that the final cost is within a relative ``1e-9`` of the optimum at ``rtol = 1e-8``.
FTOL_FACTOR = 0.01
#: Largest move of one entry of ``u`` in one step: a factor ``e^2 ~ 7.4`` in m, kd, ks or n - 1.
MAX_STEP = 2.0
#: Gain ratio above which a step is accepted (MINPACK's ``1e-4``).
ACCEPT_RATIO = 1e-4
#: Margin over the bound of the rounding error of the cost's slope along the ``n -> 1`` valley
#: (:meth:`FusedLevenbergMarquardt._n_to_one`).
N_ROUNDING = 4.0


def normal_equations(
    spec: ModelSpec, u: jax.Array, data: ProblemData
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(cost, A, g)`` at the unconstrained ``u``: ``1/2 r^T r``, ``J^T J`` (P, P) and ``J^T r`` (P,).

    The (M, P) Jacobian is the closed form (:func:`brdf_fit.fitting.residuals_and_jacobian`);
    the reductions are matrix products, which XLA's CPU backend runs faster than the same sums
    written as elementwise products (measured: 6 against 10 ms for 1,024 tables of 1,439 samples,
    equal at 100,000 samples and at 64).
    """
    r, jac = residuals_and_jacobian(spec, u, data)
    return 0.5 * jnp.dot(r, r), jac.T @ jac, jac.T @ r


def solve_spd(m: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(x, ok)`` with ``m x = b`` for a small symmetric positive-definite ``m`` (P, P).

    Cholesky factorisation (Golub & Van Loan 2013, "Matrix Computations", 4th ed., Sec. 4.2),
    unrolled over the static size P, so that under ``vmap`` every operation is one vector
    operation over the batch, where a batched LAPACK call would loop over the fits. The program
    grows like P^3: meant for the few parameters that couple to everything (m, n, a conductor's
    k; :func:`solve_normal` reduces a fit's system to those). ``ok`` is False when a pivot is not
    positive (``m`` not positive definite to working precision); the solve then goes on with that
    pivot taken as 1.
    """
    p = b.shape[-1]
    low: list[list[Any]] = [[None] * p for _ in range(p)]
    ok = jnp.array(True)
    for j in range(p):
        s = m[j, j] - sum((low[j][k] ** 2 for k in range(j)), start=jnp.zeros_like(m[j, j]))
        ok = ok & (s > 0)
        d = jnp.sqrt(jnp.where(s > 0, s, 1.0))
        low[j][j] = d
        for i in range(j + 1, p):
            t = m[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), start=jnp.zeros_like(d))
            low[i][j] = t / d
    z: list[Any] = []
    for i in range(p):
        t = b[i] - sum((low[i][k] * z[k] for k in range(i)), start=jnp.zeros_like(b[i]))
        z.append(t / low[i][i])
    x: list[Any] = [None] * p
    for i in reversed(range(p)):
        t = z[i] - sum((low[k][i] * x[k] for k in range(i + 1, p)), start=jnp.zeros_like(z[i]))
        x[i] = t / low[i][i]
    return jnp.stack(x), ok


def solve_normal(m: jax.Array, b: jax.Array, channels: int) -> tuple[jax.Array, jax.Array]:
    """``(x, ok)`` with ``m x = b`` for the normal matrix of a fit of ``channels`` channels.

    The vector is ``(m, n, kd_1..C, ks_1..C[, k])`` (:class:`~brdf_fit.fitting.ModelSpec`). A kd
    or ks column of the Jacobian touches its own channel's residuals only, so the matrix is an
    arrow: a 2 x 2 block per channel, the "head" (m, n and a conductor's k, H of them) coupled to
    every block, and no coupling between channels. Ordered blocks first, head last, its Cholesky
    factor keeps that shape (no fill-in), and the factorisation is a block elimination
    (Golub & Van Loan 2013, Sec. 4.2 and 4.5.4, the Schur complement):

    - each block ``A_c = L_c L_c^T`` (2 x 2 Cholesky), ``W_c = L_c^-1 A_cH``, ``z_c = L_c^-1 b_c``;
    - the head's Schur complement ``S = A_HH - sum_c W_c^T W_c`` is solved by :func:`solve_spd`
      for ``x_H`` with ``b_H - sum_c W_c^T z_c``;
    - ``x_c = L_c^-T (z_c - W_c x_H)``.

    The channel blocks are vector operations over C, so the program's size does not depend on the
    number of channels (a 31-band spectral fit has P = 64, whose dense factorisation unrolled is
    ~90,000 operations), and the work is O(C H^2) instead of O(P^3). ``ok`` is False when a pivot
    is not positive; as in :func:`solve_spd` the solve goes on with that pivot taken as 1.
    A held parameter's identity row keeps the structure.
    """
    c = channels
    p = b.shape[-1]
    if c == 1:  # P = 4 or 5: the dense factorisation is the smaller program (no gathers)
        return solve_spd(m, b)
    head = np.r_[0, 1, 2 + 2 * c : p]  # m, n (and k)
    kd, ks = np.arange(2, 2 + c), np.arange(2 + c, 2 + 2 * c)
    # the blocks' Cholesky factors [[l11, 0], [l21, l22]], one per channel (C,)
    a11, a21, a22 = m[kd, kd], m[ks, kd], m[ks, ks]
    ok1 = a11 > 0
    l11 = jnp.sqrt(jnp.where(ok1, a11, 1.0))
    l21 = a21 / l11
    s22 = a22 - l21 * l21
    ok2 = s22 > 0
    l22 = jnp.sqrt(jnp.where(ok2, s22, 1.0))

    def lower_solve(top, bottom):  # L_c^-1 [top; bottom], entry by entry over C (top: (C,) or (C, H))
        e = (slice(None),) + (None,) * (top.ndim - 1)
        first = top / l11[e]
        return first, (bottom - l21[e] * first) / l22[e]

    w_kd, w_ks = lower_solve(m[kd][:, head], m[ks][:, head])  # (C, H) each
    z_kd, z_ks = lower_solve(b[kd], b[ks])  # (C,) each
    # sums over the channels written out, not as dot products: XLA fuses them with the rest
    outer = w_kd[:, :, None] * w_kd[:, None, :] + w_ks[:, :, None] * w_ks[:, None, :]
    schur = m[head][:, head] - jnp.sum(outer, axis=0)
    rhs = b[head] - jnp.sum(w_kd * z_kd[:, None] + w_ks * z_ks[:, None], axis=0)
    x_head, ok_head = solve_spd(schur, rhs)
    # L_c^-T [t1; t2]: the second entry first
    t_kd, t_ks = z_kd - jnp.sum(w_kd * x_head, axis=1), z_ks - jnp.sum(w_ks * x_head, axis=1)
    x_ks = t_ks / l22
    x_kd = (t_kd - l21 * x_ks) / l11
    x = jnp.concatenate([x_head[:2], x_kd, x_ks, x_head[2:]])
    return x, jnp.all(ok1) & jnp.all(ok2) & ok_head


class _State(eqx.Module):
    cost: jax.Array
    a: jax.Array
    g: jax.Array
    scale: jax.Array
    mu: jax.Array
    nu: jax.Array
    num_steps: jax.Array
    #: the Gauss-Newton step at the current point is within sqrt(rtol) of the scale
    near: jax.Array
    terminate: jax.Array
    result: optx.RESULTS
    #: no evaluation yet (:meth:`FusedLevenbergMarquardt.init`): the next step evaluates the start
    pending: jax.Array


class FusedLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg-Marquardt for the BRDF fit's residuals (module docstring).

    ``normal`` is ``(u, args) -> (cost, A, g)`` for the problem (:func:`normal_equations` with the
    model bound); ``rtol`` is MINPACK's ``ftol`` and ``xtol``, ``atol`` its ``gtol``. The residual
    function handed to :func:`optimistix.least_squares` is not evaluated: ``normal`` computes what
    a step needs from the same model.
    """

    rtol: float
    atol: float
    normal: Callable[[jax.Array, Any], tuple[jax.Array, jax.Array, jax.Array]] = eqx.field(static=True)
    #: the channels C of the vector ``(m, n, kd_1..C, ks_1..C[, k])``, whose normal matrix
    #: :func:`solve_normal` factorises by blocks
    channels: int = eqx.field(static=True)
    #: entries from this index on are ``log`` of a quantity >= 0 (kd, ks), whose bound the tests know
    first_bounded: int = eqx.field(static=True, default=2)
    #: entries that are ``log`` of a quantity whose limit ``+inf`` the model reaches smoothly
    #: (n, a conductor's k: F -> 1), so that a fit can run away towards it
    upper_limits: tuple[int, ...] = eqx.field(static=True, default=())
    #: whether n's lower limit ``n -> 1`` makes F vanish (the exact dielectric Fresnel), so that a
    #: fit can run down the valley where ks grows like ``1 / F0`` (:meth:`_at_bound`)
    vanishing_fresnel: bool = eqx.field(static=True, default=False)
    norm: Callable[[PyTree], jax.Array] = eqx.field(static=True, default=optx.max_norm)
    #: steps after which the solve stops with ``nonlinear_max_steps_reached`` (an array, traced:
    #: one compiled program serves every cap; None: optimistix's ``max_steps`` alone).
    #: :func:`brdf_fit.fit_batch` runs its tables with a small cap first and solves the few that
    #: reach it again with the full one, so that they do not hold a whole vmap-ed chunk.
    step_cap: Any = None

    #: optimistix steps that are not solver steps: the first :meth:`step` only evaluates the
    #: start (:func:`brdf_fit.fitting._solvers.optx_solve_one` adds them to ``max_steps``)
    evaluation_steps = 1

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> _State:
        """A pending state: the first :meth:`step` evaluates ``(cost, A, g)`` at ``y`` and starts
        there (:meth:`start`). Evaluating here instead would put a second copy of the model, its
        Jacobian and the tests into every program, beside the step's (a third of the solve's
        compiled size)."""
        del fn, args, options, f_struct, aux_struct, tags
        return self.pending_state(y)

    def pending_state(self, y: jax.Array) -> _State:
        """The state at ``y`` before any evaluation (:meth:`init`; the lockstep's first rows)."""
        p, dtype = y.shape[-1], y.dtype
        return _State(
            cost=jnp.zeros((), dtype),
            a=jnp.zeros((p, p), dtype),
            g=jnp.zeros(p, dtype),
            scale=jnp.zeros(p, dtype),  # no active column: the first proposal is delta = 0
            mu=jnp.asarray(MU_START, dtype),
            nu=jnp.asarray(2.0, dtype),
            num_steps=jnp.array(0),
            near=jnp.array(False),
            terminate=jnp.array(False),
            result=optx.RESULTS.successful,
            pending=jnp.array(True),
        )

    def start(self, y: jax.Array, cost: jax.Array, a: jax.Array, g: jax.Array, tests: tuple) -> _State:
        """The state at ``y`` given ``(cost, A, g)`` there and :meth:`_tests` there.

        A start that already passes the ``gtol`` test (a zero gradient; MINPACK's ``lmder`` tests
        it before the first step, ``info = 4``) stops there: every step from it predicts no
        reduction and would be rejected until the damping overflows, a false "stagnation".
        """
        finite = jnp.isfinite(cost) & jnp.all(jnp.isfinite(a)) & jnp.all(jnp.isfinite(g))
        _, _, g_conv, near = tests
        return _State(
            cost=cost,
            a=a,
            g=g,
            scale=jnp.diagonal(a),
            mu=jnp.asarray(MU_START, y.dtype),
            nu=jnp.asarray(2.0, y.dtype),
            num_steps=jnp.array(0),
            near=finite & near,
            terminate=~finite | g_conv,
            result=optx.RESULTS.where(finite, optx.RESULTS.successful, optx.RESULTS.nonfinite),
            pending=jnp.array(False),
        )

    def _at_bound(self, a, g, cost, y):
        """The entries the steps and tests leave where they are, heading for a limit:

        - a kd or ks whose removal changes the cost by at most 1e-6 of it (the test of
          :func:`brdf_fit.fitting._engine.active_set_update`, in ``u``: ``theta g_theta = g_u``,
          ``theta^2 h_theta = A_u``). It is on its way to ``u -> -inf``, where no step converges
          and its vanishing curvature would make the damped system singular; the engine's active
          set then holds it at 0.
        - an n (or k) on its way to ``+inf`` with at most ``FTOL_FACTOR * rtol`` of the cost left to
          gain there: the ``ftol`` test asked of the rest of the way. F is smooth in ``v = 1/q``
          (``q = e^u``: ``1 - F ~ 4 cos / n``), so the quadratic model in ``v`` predicts the change
          of jumping to ``v = 0`` as ``g_u + A_u / 2`` (``dv/du = -v``). The Gauss-Newton model
          in ``u`` never passes the tests there: the column's scale falls like ``v`` and its
          step grows like ``1/v``, so such a fit would wander on the plateau until ``max_steps``
          (a table whose data prefer F = 1 everywhere, reached at n ~ 1e4..1e15).
        - a dielectric's n on its way to ``1`` with at most ``FTOL_FACTOR * rtol`` of the cost left
          to gain there, or no more than the arithmetic resolves (:meth:`_n_to_one`).
        """
        p = g.shape[-1]
        idx = jnp.arange(p)
        removal = -g + 0.5 * jnp.diagonal(a)
        lower = (idx >= self.first_bounded) & (removal <= 1e-6 * cost + 1e-30)
        if self.upper_limits:
            to_limit = -(g + 0.5 * jnp.diagonal(a))
            runaway = (g < 0) & (to_limit >= 0) & (to_limit <= FTOL_FACTOR * self.rtol * cost + 1e-30)
            lower = lower | (jnp.isin(idx, jnp.array(self.upper_limits)) & runaway)
        if self.vanishing_fresnel:
            lower = lower | ((idx == 1) & self._n_to_one(a, g, cost, y))
        return lower

    def _n_to_one(self, a, g, cost, y):
        """Whether n runs to its limit 1 with no more of the cost left to gain on the way than the
        ``ftol`` test allows, or than the arithmetic resolves.

        As ``eps = n - 1 -> 0`` the exact Fresnel term vanishes with a fixed angular shape:
        ``F(c, 1 + eps) = F0 (phi(c) + O(eps / c^2))`` with ``F0 = (eps / (2 + eps))^2`` and
        ``phi(c) = 1 / (2 c^4) + 2 (1 - 1 / (2 c^2))^2`` (the Fresnel formulae of Born & Wolf
        1999, "Principles of Optics", 7th ed., Sec. 1.5.2, expanded about ``n = 1``). Data whose
        lobe rises towards grazing angles more steeply than any index makes it pull the fit down
        a valley on which ``w = log(ks F0)`` stays put while ``ks -> inf``; in ``u`` (``log eps``,
        ``log ks``) the valley is curved, and Levenberg-Marquardt walks down it in many short
        steps. At fixed ``w`` the model is smooth in ``eps``, so, as for ``v`` at n's upper
        limit, the quadratic model in ``eps`` predicts the change of jumping to ``eps = 0`` as
        ``-g_d + A_d / 2``, with ``g_d`` and ``A_d`` the slope and curvature of the cost along the
        valley's direction ``d`` in ``u`` (``+1`` in ``log eps``, ``-d log F0 / d log eps =
        -4 / (2 + eps)`` in each ``log ks``). n is then held where it is; ks carries the lobe's
        strength at that n, and the rest converges.

        The model computes F from ``n = 1 + eps``, whose ``eps`` carries a relative rounding error
        ``delta = ulp / eps``, and so does n's Jacobian column; ``g_n = sum_i r_i J_in`` is then
        uncertain by up to ``delta sum_i |r_i J_in| <= delta |r| |J_n| = delta sqrt(2 cost A_nn)``
        (Cauchy-Schwarz), and ``g_d`` with it (measured: ``g_d`` falls like ``eps`` down to
        ``eps ~ 1e-8``, then stays put while the steps stagnate). A change of the cost below that
        resolution, either way, counts as none: the fit stops where the arithmetic can no longer
        tell the rest of the way from rounding. Measured on the 11 of the per-texel benchmark's
        16,384 tables that run there: they stop at ``eps`` of 3e-7 to 1.4e-6, with 6e-9 to 4e-7
        of the cost left on the way (against the limit model ``F0 phi(c)`` fitted on its own,
        ``tests/test_fit_edge.py``).
        """
        c = self.channels
        ks = slice(2 + c, 2 + 2 * c)
        eps = jnp.exp(y[1])
        s = 4.0 / (2.0 + eps)
        g_d = g[1] - s * jnp.sum(g[ks])
        a_d = a[1, 1] - 2.0 * s * jnp.sum(a[1, ks]) + s * s * jnp.sum(a[ks, ks])
        to_one = g_d - 0.5 * a_d
        resolution = jnp.finfo(y.dtype).eps / eps * jnp.sqrt(2.0 * cost * jnp.maximum(a[1, 1], 0.0))
        enough = jnp.maximum(FTOL_FACTOR * self.rtol * cost, N_ROUNDING * resolution) + 1e-30
        return (g_d > 0) & (jnp.abs(to_one) <= enough)

    def _tests(self, a, g, cost, y):
        """MINPACK's ``(ftol, xtol, gtol)`` tests at a point, and whether it is near a minimum.

        They look at the undamped Gauss-Newton step there, not at the damped step just taken: a
        damped step is small also where the damping, not the optimum, holds it back (a parameter
        running away to a limit, n -> inf making F -> 1, has tiny damped steps and a huge
        Gauss-Newton step).
        """
        p = y.shape[-1]
        tiny = jnp.finfo(y.dtype).tiny
        diag = jnp.diagonal(a)
        live = (diag > 0) & ~self._at_bound(a, g, cost, y)
        gn_matrix = jnp.where(live[:, None] & live[None, :], a, jnp.eye(p, dtype=y.dtype))
        gn_step, gn_ok = solve_normal(gn_matrix, -jnp.where(live, g, 0.0), self.channels)
        gn_step = jnp.where(live, gn_step, 0.0)
        scale = 1.0 + jnp.abs(y)
        # ftol: the decrement g^T A^-1 g / 2 (what Gauss-Newton could still gain) against the cost
        f_conv = gn_ok & (-0.5 * (g @ gn_step) <= FTOL_FACTOR * self.rtol * jnp.maximum(cost, tiny))
        # xtol: the Gauss-Newton step moves every parameter by less than rtol of its scale
        x_conv = gn_ok & jnp.all(jnp.abs(gn_step) <= self.rtol * scale)
        near = gn_ok & jnp.all(jnp.abs(gn_step) <= jnp.sqrt(self.rtol) * scale)
        # gtol: the cosine between r and each Jacobian column, |g_k| / (|J_k| |r|), |r| = sqrt(2 cost)
        col = jnp.sqrt(jnp.where(diag > 0, diag, 1.0))
        cosine = jnp.where(live, jnp.abs(g) / (col * jnp.sqrt(jnp.maximum(2.0 * cost, tiny))), 0.0)
        g_conv = jnp.all(cosine <= self.atol) | (cost <= tiny)
        return f_conv, x_conv, g_conv, near

    def step(self, fn, y, args, options, state: _State, tags):
        """Propose, evaluate at ``y + delta``, then accept or reject; from the pending state of
        :meth:`init` the proposal is 0 and the evaluation starts the solve (:meth:`start`)."""
        del fn, options, tags
        delta, ok = self.propose(y, state)
        y_next, new_state = self.advance(y, state, delta, ok, *self.normal(y + delta, args))
        return y_next, new_state, None

    def advance(
        self,
        y: jax.Array,
        state: _State,
        delta: jax.Array,
        ok: jax.Array,
        cost: jax.Array,
        a: jax.Array,
        g: jax.Array,
    ) -> tuple[jax.Array, _State]:
        """``(y, state)`` after the evaluation ``(cost, A, g)`` at ``y + delta``: the start there
        from a pending state (:meth:`start`), else the step's acceptance (:meth:`update`).

        :meth:`step` is :meth:`propose`, the normal equations at ``y + delta``, then this; the
        lockstep batch solver (:mod:`brdf_fit.fitting._lockstep`) calls the two halves around
        normal equations of its own, accumulated for a whole batch at once.
        """
        tests = self._tests(a, g, cost, y + delta)
        y_next, updated, _ = self.update(y, state, delta, ok, cost, a, g, tests)
        started = self.start(y, cost, a, g, tests)
        new_state = jax.tree_util.tree_map(lambda s, u: jnp.where(state.pending, s, u), started, updated)
        return jnp.where(state.pending, y, y_next), new_state

    def propose(self, y: jax.Array, state: _State) -> tuple[jax.Array, jax.Array]:
        """``(delta, ok)``: the damped step from ``y`` (``ok``: its system was positive definite;
        ``delta = 0`` from a pending state, which has no active column)."""
        p = y.shape[-1]
        # held parameters have zero columns; those heading for a bound stay where they are
        active = (state.scale > 0) & ~self._at_bound(state.a, state.g, state.cost, y)
        both = active[:, None] & active[None, :]
        # Marquardt's scaling by the current diagonal (a column that vanished here falls back
        # to its largest value so far, so that the damped system stays regular)
        diag = jnp.diagonal(state.a)
        damped = state.a + jnp.diag(state.mu * jnp.where(diag > 0, diag, state.scale))
        damped = jnp.where(both, damped, jnp.eye(p, dtype=y.dtype))
        delta, ok = solve_normal(damped, -jnp.where(active, state.g, 0.0), self.channels)
        delta = jnp.where(active, delta, 0.0)
        # A step moves no entry of u by more than MAX_STEP: where a column's curvature vanishes
        # (a lobe no sample sees, n -> inf) the damped step would otherwise leap to a far
        # plateau it never returns from. The scaled step keeps its direction, so it still descends.
        big = jnp.max(jnp.abs(delta))
        return delta * jnp.minimum(1.0, MAX_STEP / jnp.where(big > 0, big, 1.0)), ok

    def update(
        self,
        y: jax.Array,
        state: _State,
        delta: jax.Array,
        ok: jax.Array,
        cost: jax.Array,
        a: jax.Array,
        g: jax.Array,
        tests: tuple,
    ) -> tuple[jax.Array, _State, None]:
        """Accept or reject the step ``delta`` (from :meth:`propose`) given ``(cost, A, g)`` and
        :meth:`_tests` at ``y + delta``: the gain ratio, Nielsen's damping update and the
        convergence tests."""
        y_new = y + delta
        finite = ok & jnp.isfinite(cost) & jnp.all(jnp.isfinite(a)) & jnp.all(jnp.isfinite(g))
        # predicted reduction of the Gauss-Newton model: -delta.g - delta.A.delta / 2
        predicted = -(delta @ state.g) - 0.5 * (delta @ (state.a @ delta))
        actual = state.cost - cost
        ratio = actual / jnp.where(predicted > 0, predicted, 1.0)
        accept = finite & (predicted > 0) & (ratio > ACCEPT_RATIO)
        # Nielsen's damping update
        mu_accept = state.mu * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
        mu = jnp.where(accept, mu_accept, state.mu * state.nu)
        nu = jnp.where(accept, 2.0, 2.0 * state.nu)

        f_conv, x_conv, g_conv, near = tests
        converged = accept & (f_conv | x_conv | g_conv)
        # A damping this large finds no descent in the arithmetic (MINPACK's info 6-7): the point
        # is a minimum to working precision where Gauss-Newton agrees, and otherwise a dead end
        # (a start where no sample sees the lobe), reported as a failure ("stagnation") so that a
        # multistart drops it instead of waiting for max_steps.
        stuck = ~accept & (mu > MU_MAX)
        result = optx.RESULTS.where(stuck & ~state.near, optx.RESULTS.stagnation, optx.RESULTS.successful)
        capped = jnp.array(False) if self.step_cap is None else state.num_steps + 1 >= self.step_cap
        capped = capped & ~converged & ~stuck
        result = optx.RESULTS.where(capped, optx.RESULTS.nonlinear_max_steps_reached, result)
        mu = jnp.minimum(mu, MU_MAX)

        pick = lambda new, old: jnp.where(accept, new, old)  # noqa: E731
        new_state = _State(
            cost=pick(cost, state.cost),
            a=pick(a, state.a),
            g=pick(g, state.g),
            scale=pick(jnp.maximum(state.scale, jnp.diagonal(a)), state.scale),
            mu=mu,
            nu=nu,
            num_steps=state.num_steps + 1,
            near=pick(near, state.near),
            terminate=converged | stuck | capped,
            result=result,
            pending=jnp.array(False),
        )
        return jnp.where(accept, y_new, y), new_state, None

    def terminate(self, fn, y, args, options, state: _State, tags):
        del fn, y, args, options, tags
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state: _State, tags, result):
        del fn, args, options, tags, result
        return y, aux, {"num_steps": state.num_steps}


def fused_lm(spec: ModelSpec, rtol: float, atol: float, step_cap: Any = None) -> FusedLevenbergMarquardt:
    """The solver for ``spec``'s residuals (``step_cap``: :attr:`FusedLevenbergMarquardt.step_cap`)."""
    upper = () if spec.fresnel == "none" else (1, spec.size - 1) if spec.conductor else (1,)
    return FusedLevenbergMarquardt(
        rtol=rtol,
        atol=atol,
        normal=_Normal(spec),
        channels=spec.n_channels,
        upper_limits=upper,
        vanishing_fresnel=spec.fresnel == "exact",
        step_cap=step_cap,
    )


class _Normal(eqx.Module):
    """:func:`normal_equations` with the model bound (hashable, so compiled programs are shared)."""

    spec: ModelSpec = eqx.field(static=True)

    def __call__(self, u: jax.Array, data: ProblemData):
        return normal_equations(self.spec, u, data)
