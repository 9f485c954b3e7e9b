"""The least-squares fit's first-order bias under multiplicative noise (the delta method).

A residual that is a non-linear function of ``y`` has a mean other than 0 at the truth under
multiplicative noise: with ``y = f e^(s z)``, to second order (the delta method), ``E[r(y)] - r(f) =
(s^2 / 2) (f r'(f) + f^2 r''(f))``, which for the log loss is ``-(s^2 / 2) u / (1 + u)^2``, ``u = f
cos`` (:func:`residual_noise_mean`). The fit then has the first-order bias ``delta = -H^-1 E[sum_i
w_i J_i r_i]`` (the expected Newton step from the truth; ``H`` the bread of the noise sandwich, the
objective's Hessian), computed at ``theta_hat`` with ``y = f`` and the estimated ``s_c`` by
forward-mode derivatives of the loss in ``ln y`` (:func:`noise_bias`; the score's derivative, so
that a Jacobian that depends on ``y`` counts too). It is a fixed multiple of ``s^2 N`` against an sd
of order ``s sqrt(N)``, so in sd units it grows with ``s sqrt(N)``. For the log loss on the Cornell
geometry (1439 samples, Cook-Torrance m 0.2, n 1.5, kd 0.3, ks 0.5) it predicts 0.19 sd for ``kd``
at 2 % noise and 0.47 sd at 5 %, against 0.195 +- 0.022 and 0.470 +- 0.032 measured as the mean
error of 2000 and 1000 replicate fits (m, n, ks: below 0.03 sd predicted, below 0.07 sd measured);
with noise of mean 0 in the loss's own space the measured kd bias vanishes (0.003 +- 0.022 sd), so
it is the loss's, not the model's curvature (``tests/test_posterior_bias.py`` repeats a smaller
version).

The posterior's width adds ``delta delta^T`` to the noise sandwich
(:func:`~brdf_fit.uncertainty._adjustment.sandwich_adjustment`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import jit
from brdf_fit.fitting import ModelSpec, geometry_terms, loss_residuals, model_values
from brdf_fit.uncertainty._likelihood import LikelihoodTerms
from brdf_fit.uncertainty._space import SamplingSpace

__all__ = ["BIAS_PROBE_SEED", "noise_bias", "residual_noise_mean"]

#: Seed of the random signs of :func:`noise_bias`'s probe (fixed: the same fit, the same bias).
BIAS_PROBE_SEED = 20200101


def residual_noise_mean(loss: str, f: np.ndarray, cos_i: np.ndarray, noise: np.ndarray | float) -> np.ndarray:
    """``E[r] - r(f)`` (N, C) of the loss residual ``r(y)`` at model values ``f`` (N, C) under
    ``y = f exp(s z)``, ``z ~ N(0, 1)``, ``s = noise`` (per channel, (C,) or a number), to second
    order in ``s`` (the delta method): ``(s^2 / 2) d^2 r / dt^2`` at ``y = f e^t``, ``t = 0``, which
    is ``(s^2 / 2) (f r'(f) + f^2 r''(f))`` in derivatives with respect to ``y``.

    For the ``log`` loss ``r = ln(1 + f cos) - ln(1 + y cos)`` this is ``-(s^2 / 2) u / (1 + u)^2``,
    ``u = f cos``: the residual's mean at the truth is not 0 (the fit's bias under multiplicative
    noise). Forward-over-forward derivatives of :func:`brdf_fit.fitting.loss_residuals` in float64
    along a tangent of random signs (:func:`_score_noise_mean`): exact for losses whose residual of
    a sample depends on that sample's ``y`` alone (all but ``relative``); the ``relative`` loss's
    floor follows the mean of ``y``, whose cross terms the signs average to O(1/sqrt(N)).
    """
    f = np.asarray(f, float)
    s = np.broadcast_to(np.asarray(noise, float), f.shape[-1:])
    signs = np.random.default_rng(BIAS_PROBE_SEED).choice([-1.0, 1.0], size=f.shape)
    with jax.enable_x64(True):
        f64 = jnp.asarray(f, jnp.float64)
        c = jnp.asarray(cos_i, jnp.float64)
        v = jnp.asarray(signs, jnp.float64)

        def r_of_t(t: jax.Array) -> jax.Array:
            return loss_residuals(loss, f64, f64 * jnp.exp(t), c)

        def dr(t: jax.Array) -> jax.Array:
            return jax.jvp(r_of_t, (t,), (v,))[1]

        d2 = jax.jvp(dr, (jnp.zeros_like(f64),), (v,))[1]
        return 0.5 * np.asarray(d2) * s**2


@jit(static_argnames=("spec",))
def _score_noise_mean(spec: ModelSpec, wi, wo, theta, index, weights, probe):
    """``E[score]`` (k,) of the fit's estimating equation ``sum w J r`` in ``theta[index]`` under
    ``y = f exp(t)`` with ``t`` of covariance ``diag(probe^2)``, to second order, at ``y = f``.

    ``(1/2) sum_j d^2 score / dt_j^2`` is the quadratic form of the score's Hessian in ``t`` along
    ``probe`` (N, C, random signs times the noise scale): exact where a residual depends on its own
    ``y`` alone (the cross terms are then 0), otherwise (``relative``) right to O(1/N) of the sum,
    the random signs averaging the O(1/N) cross terms of the shared floor out. The derivative of
    the score, not only of ``r``, so that a Jacobian that depends on ``y`` (``relative``) counts
    its covariance with the residual."""
    geom = geometry_terms(wi, wo)
    f0 = model_values(spec, theta, geom)
    v0 = theta[index]

    def score(t: jax.Array) -> jax.Array:
        y = f0 * jnp.exp(t)

        def objective(v: jax.Array) -> jax.Array:
            r = loss_residuals(spec.loss, model_values(spec, theta.at[index].set(v), geom), y, geom.cos_i)
            return 0.5 * jnp.sum(weights * r**2)

        return jax.grad(objective)(v0)

    def d_score(t: jax.Array) -> jax.Array:
        return jax.jvp(score, (t,), (probe,))[1]

    return 0.5 * jax.jvp(d_score, (jnp.zeros_like(f0),), (probe,))[1]


def noise_bias(
    terms: LikelihoodTerms,
    space: SamplingSpace,
    theta_hat: np.ndarray,
    index: np.ndarray,
    weights: np.ndarray,
    noise: np.ndarray,
    bread: np.ndarray,
) -> np.ndarray:
    """The fit's first-order bias (k,) in ``theta[index]`` under multiplicative noise of relative
    scale ``noise`` (C,): ``delta = -bread E[sum_i w_i J_i r_i]`` at ``theta_hat`` with ``y = f``
    (the module docstring), ``bread`` the inverse curvature of the fit's objective."""
    spec = ModelSpec(
        n_channels=space.n_channels, fresnel=space.fresnel, coated=space.coated, loss=terms.noise.loss
    )
    signs = np.random.default_rng(BIAS_PROBE_SEED).choice([-1.0, 1.0], size=terms.y.shape)
    probe = signs * np.broadcast_to(np.asarray(noise, float), terms.y.shape)
    f64 = jnp.float64
    with jax.enable_x64(True):
        score = _score_noise_mean(
            spec,
            jnp.asarray(terms.wi, f64),
            jnp.asarray(terms.wo, f64),
            jnp.asarray(theta_hat, f64),
            jnp.asarray(index, jnp.int32),
            jnp.asarray(weights, f64),
            jnp.asarray(probe, f64),
        )
    return -bread @ np.asarray(score)
