"""Residual functions of the fits: what "close to the measurement" means.

Every loss is a residual function ``r(f, y, cos_i) -> (N, C)`` of the model values ``f``, the
measured values ``y`` (both BRDF values in 1/sr, shape ``(N, C)``) and ``cos_i = n . wi`` (shape
``(N,)``); the fit minimises ``1/2 sum(w r^2)`` over samples and channels, with optional
non-negative per-sample weights ``w`` (``r`` is multiplied by ``sqrt(w)``).

=============  ==========================================================  ==========================
name           residual                                                    source
=============  ==========================================================  ==========================
``l2``         ``f - y``                                                   plain least squares
``cosine_l2``  ``(f - y) cos_i``                                           Ngan et al. 2005
``log``        ``ln(1 + f cos_i) - ln(1 + y cos_i)``                       Löw et al. 2012
``relative``   ``(f - y) / (|y| + delta)``                                 relative error
``cauchy``     ``c sign(l) sqrt(ln(1 + (l / c)^2))``, ``l`` the log residual  Cauchy / Lorentzian loss
=============  ==========================================================  ==========================

- ``cosine_l2`` weights the BRDF by the cosine of the light direction, i.e. compares reflected
  radiance under unit irradiance, which damps the grazing samples that dominate plain L2.
- ``log`` compresses the dynamic range of specular peaks; ``ln(1 + x)`` keeps dark samples
  (``x -> 0``) linear, so that the diffuse part still counts.
- ``relative`` uses ``delta = RELATIVE_FLOOR * mean_N |y|`` per channel so that samples with
  ``y ~ 0`` (or slightly negative, as in colour-converted measurements) cannot dominate.
  It suits multiplicative (log-normal) noise: with ``y = f exp(s e)``, ``r = -s e + O(s^2)``.
- ``cauchy`` (``rho(l) = c^2 ln(1 + l^2 / c^2)``) is the ``log`` residual made robust: it behaves
  like ``l`` for ``|l| << c`` and grows only logarithmically beyond, so outliers (a specular glint
  of the sample holder, a dead detector channel) lose their pull. ``c = CAUCHY_SCALE`` by default,
  in units of ``ln(1 + f cos)``.

``linear_weights`` gives, per loss, the weight a linear least-squares problem in ``f`` should use
so that it approximates the loss near the data: ``dr/df`` at ``f = y``. The initialisation
(:mod:`brdf_fit.fitting`) uses it to solve for Kd and Ks in closed form.

References
----------
- Ngan, A., Durand, F. & Matusik, W. 2005. "Experimental Analysis of BRDF Models". EGSR
  (fitting metric: the cosine-weighted difference of BRDF values).
- Löw, J., Kronander, J., Ynnerman, A. & Unger, J. 2012. "BRDF Models for Accurate and Efficient
  Rendering of Glossy Surfaces". ACM TOG 31(1) (fitting metric on the log-compressed
  reflected radiance ``ln(1 + rho cos theta_i)``).
- Triggs, B., McLauchlan, P., Hartley, R. & Fitzgibbon, A. 2000. "Bundle Adjustment -- A Modern
  Synthesis". Vision Algorithms (robust cost functions, the Cauchy / Lorentzian).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = [
    "CAUCHY_SCALE",
    "LOSSES",
    "RELATIVE_FLOOR",
    "cauchy_residuals",
    "cosine_l2_residuals",
    "l2_residuals",
    "linear_weights",
    "log_difference",
    "log_residuals",
    "loss_residuals",
    "relative_residuals",
]

#: Names accepted by ``fit(loss=...)`` and ``brdf-fit fit --loss``.
LOSSES = ("l2", "cosine_l2", "log", "relative", "cauchy")
#: Default Cauchy scale c, in units of ``ln(1 + f cos theta_i)``.
CAUCHY_SCALE = 0.02
#: ``delta`` of the relative loss, as a fraction of the mean ``|y|`` of each channel.
RELATIVE_FLOOR = 0.01


def _cos(cos_i: ArrayLike, like: jax.Array, xp: Any = jnp) -> jax.Array:
    return xp.asarray(cos_i, dtype=like.dtype)[..., None]


def l2_residuals(f: ArrayLike, y: ArrayLike, cos_i: ArrayLike | None = None, xp: Any = jnp) -> jax.Array:
    """``f - y`` in 1/sr (``cos_i`` unused)."""
    return xp.asarray(f) - xp.asarray(y)


def cosine_l2_residuals(f: ArrayLike, y: ArrayLike, cos_i: ArrayLike, xp: Any = jnp) -> jax.Array:
    """``(f - y) cos theta_i`` (Ngan et al. 2005): reflected radiance per unit irradiance."""
    f = xp.asarray(f)
    return (f - xp.asarray(y)) * _cos(cos_i, f, xp)


def _log1p_cos(v: jax.Array, c: jax.Array, xp: Any = jnp) -> jax.Array:
    # Measured values can be slightly negative; v cos > -1 always holds for them, but a clamp at
    # -1 + eps keeps a wild model value from producing log(<= 0) during a line search.
    x = xp.maximum(v * c, -1.0 + xp.finfo(v.dtype).eps)
    return xp.log1p(x)


def log_residuals(f: ArrayLike, y: ArrayLike, cos_i: ArrayLike, xp: Any = jnp) -> jax.Array:
    """``ln(1 + f cos theta_i) - ln(1 + y cos theta_i)`` (Löw et al. 2012)."""
    f = xp.asarray(f)
    return log_difference(f, xp.asarray(y, dtype=f.dtype), _cos(cos_i, f, xp), xp)


def log_difference(f: jax.Array, y: jax.Array, c: jax.Array, xp: Any = jnp) -> jax.Array:
    """:func:`log_residuals` of values ``f, y`` and cosines ``c`` of one shape, element by element
    (any shape: the caller's, e.g. the flattened ``(N C,)`` values with their cosines repeated)."""
    return _log1p_cos(f, c, xp) - _log1p_cos(y, c, xp)


def _relative_delta(y: jax.Array, xp: Any = jnp) -> jax.Array:
    return RELATIVE_FLOOR * xp.mean(xp.abs(y), axis=-2, keepdims=True) + xp.finfo(y.dtype).tiny


def relative_residuals(
    f: ArrayLike, y: ArrayLike, cos_i: ArrayLike | None = None, xp: Any = jnp
) -> jax.Array:
    """``(f - y) / (|y| + delta)``, ``delta = RELATIVE_FLOOR * mean |y|`` per channel."""
    f = xp.asarray(f)
    y = xp.asarray(y, dtype=f.dtype)
    return (f - y) / (xp.abs(y) + _relative_delta(y, xp))


def _cauchy(r: jax.Array, scale: float, xp: Any = jnp) -> jax.Array:
    """``c sign(r) sqrt(ln(1 + (r/c)^2))``, written as ``r sqrt(h(z))``, ``h(z) = ln(1 + z)/z``.

    ``h`` is smooth at ``z = 0`` (``h = 1 - z/2 + ...``) but ``log1p(z)/z`` is 0/0 there: the
    double where keeps the division (and its gradient) away from z = 0.
    """
    z = (r / scale) ** 2
    small = z < 1e-6
    z_safe = xp.where(small, xp.ones_like(z), z)
    h = xp.where(small, 1.0 - 0.5 * z, xp.log1p(z_safe) / z_safe)
    return r * xp.sqrt(h)


def cauchy_residuals(
    f: ArrayLike, y: ArrayLike, cos_i: ArrayLike, scale: float = CAUCHY_SCALE, xp: Any = jnp
) -> jax.Array:
    """Robust log residual: ``sum r^2 = sum c^2 ln(1 + l^2 / c^2)`` with ``l`` the ``log`` residual."""
    return _cauchy(log_residuals(f, y, cos_i, xp), scale, xp)


_RESIDUALS: dict[str, Callable[..., jax.Array]] = {
    "l2": l2_residuals,
    "cosine_l2": cosine_l2_residuals,
    "log": log_residuals,
    "relative": relative_residuals,
    "cauchy": cauchy_residuals,
}


def check_loss(loss: str) -> str:
    """``loss`` if it names a loss, else a ``ValueError`` listing the names."""
    if loss not in _RESIDUALS:
        raise ValueError(f"unknown loss {loss!r}; expected one of {', '.join(LOSSES)}")
    return loss


def loss_residuals(
    loss: str,
    f: ArrayLike,
    y: ArrayLike,
    cos_i: ArrayLike,
    sqrt_weights: ArrayLike | None = None,
    xp: Any = jnp,
) -> jax.Array:
    """Residuals of the named loss, times ``sqrt(weights)`` when given; shape ``(N, C)``. ``xp``:
    ``jax.numpy`` (traceable), or ``numpy`` for host code after a fit (no eager jax operation, each
    a program to compile or load in a new process)."""
    r = _RESIDUALS[check_loss(loss)](f, y, cos_i, xp=xp)
    if sqrt_weights is not None:
        r = r * xp.asarray(sqrt_weights, dtype=r.dtype)
    return r


def linear_weights(loss: str, y: ArrayLike, cos_i: ArrayLike, xp: Any = jnp) -> jax.Array:
    """``dr/df`` of the loss at ``f = y``, shape ``(N, C)``: the weights of the linearised loss.

    ``l2``: 1; ``cosine_l2``: ``cos_i``; ``log`` and ``cauchy``: ``cos_i / (1 + y cos_i)``;
    ``relative``: ``1 / (|y| + delta)``. ``xp``: ``jax.numpy`` (traceable), or ``numpy`` for
    host code after a fit (no eager jax operations, each a program to lower in a new process).
    """
    check_loss(loss)
    y = xp.asarray(y)
    c = _cos(cos_i, y, xp)
    if loss == "l2":
        return xp.ones_like(y)
    if loss == "cosine_l2":
        return xp.broadcast_to(c, y.shape)
    if loss in ("log", "cauchy"):
        # Negative measured values: the weight of y = 0 (1 + y cos stays near 1 anyway).
        return c / (1.0 + xp.maximum(y, 0.0) * c)
    return 1.0 / (xp.abs(y) + _relative_delta(y, xp))
