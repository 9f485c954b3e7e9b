"""Fresnel reflectance: the exact dielectric formula, Schlick's approximation, conductors.

All functions are pure, branch-free functions of arrays: they broadcast over leading axes and are
safe under ``jax.jit``, ``jax.vmap`` and ``jax.grad`` in float32 and float64 (:func:`conductor_f0`
is a float64 number on the host). How far Schlick's form is from the exact one over a range of
angles is measured in :mod:`brdf_fit.physics._schlick_error`.

Conventions
-----------
``cos_theta`` is the cosine of the angle between the incident direction and the normal of the
interface on the side of the medium with index ``n_i``. For a microfacet BRDF this is ``wo . h``
(``= wi . h``). Fresnel reflectance is even in ``cos_theta``, so its absolute value is used.

References
----------
- Cook, R. L. & Torrance, K. E. 1982. "A Reflectance Model for Computer Graphics". ACM TOG 1(1)
  (the Fresnel term in ``c``, ``g``); Born & Wolf, section 1.5.2 (the Fresnel formulae); and
  Westin's notes, http://www.graphics.cornell.edu/~westin/misc/fresnel.html.
- Schlick, C. 1994. "An Inexpensive BRDF Model for Physically-based Rendering". Computer Graphics
  Forum 13(3), eq. 24.
- Pharr, Jakob, Humphreys. *Physically Based Rendering*, 3rd ed., section 8.2.1 (FrConductor);
  4th ed., section 9.3.6 and pbrt-v4 ``src/pbrt/util/scattering.h`` (``FrComplex``, the same value
  in complex arithmetic).
- Born, M. & Wolf, E. *Principles of Optics*, 7th ed., section 14.2 (reflection at an absorbing
  medium, complex index ``n + i k``).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from brdf_fit.physics._numerics import cosine_floor, safe_sqrt, tiny_of

__all__ = [
    "conductor_f0",
    "fresnel_conductor",
    "fresnel_exact",
    "fresnel_schlick",
    "ior_from_r0",
    "r0_from_ior",
]


def fresnel_exact(cos_theta: ArrayLike, n_i: ArrayLike = 1.0, n_t: ArrayLike = 1.5) -> jnp.ndarray:
    """Unpolarised Fresnel reflectance of a smooth dielectric interface (Cook & Torrance 1982).

    With ``eta = n_i / n_t``, ``c = eta cos(theta)`` and ``g = sqrt(1 + c^2 - eta^2)``::

        R = 1/2 ((g - c) / (g + c))^2 (1 + ((c (g + c) - eta^2) / (c (g - c) + eta^2))^2)

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle of incidence, measured in the medium of index ``n_i``. Unitless.
    n_i, n_t : array_like
        Real refractive indices of the incident and the transmitting medium.

    Returns
    -------
    jnp.ndarray
        Reflectance in [0, 1], broadcast shape of the inputs.

    Notes
    -----
    Special cases, each tested by name in ``tests/test_fresnel.py``:

    - Total internal reflection (``n_i > n_t`` beyond the critical angle): ``1 + c^2 - eta^2 < 0``
      and the slide's formula alone gives NaN or wrong values; R = 1 there.
    - Grazing incidence (``cos_theta = 0``) gives R = 1, except for the degenerate interface
      ``n_i = n_t``, which reflects nothing at any angle (R = 0).
    """
    cos_theta = jnp.abs(jnp.asarray(cos_theta))
    eta = jnp.asarray(n_i) / jnp.asarray(n_t)
    eta2 = eta * eta
    c = eta * cos_theta
    # (1 - eta)(1 + eta) rather than 1 - eta^2: no cancellation for n -> 1 (n = 1 + 1e-6 is a
    # tested case), and an index-matched interface stays exactly non-TIR at grazing incidence.
    g2 = c * c + (1.0 - eta) * (1.0 + eta)
    # Total internal reflection: no real refracted direction. R = 1 (continuous at the critical
    # angle, where g2 = 0 and the formula itself gives 1). Strictly below 0: g2 = 0 also holds for
    # the index-matched interface at exactly grazing incidence, which must stay R = 0.
    tir = g2 < 0.0
    g = safe_sqrt(g2)
    # g + c vanishes only for n_i = n_t at grazing incidence (a 0/0 limit, g - c = 0 too); a floor
    # whose square (and the square's square, in a reverse-mode derivative) stays normal gives
    # R = 0 there, the value of the index-matched interface everywhere else. Elsewhere
    # g + c >= sqrt(|1 - eta^2|), far above the floor.
    tiny = tiny_of(g)
    gpc = jnp.maximum(g + c, cosine_floor(g))
    gmc = g - c
    # c (g - c) + eta^2 > 0 wherever a refracted direction exists (|c (g - c)| < eta^2 there);
    # the floor only keeps the TIR lanes, masked below, finite.
    den = jnp.maximum(c * gmc + eta2, tiny)
    num = c * gpc - eta2
    # The slide's 1/2 ((g-c)/(g+c))^2 (1 + (num/den)^2) over one common denominator: the same
    # value, and one division instead of two squared quotients, which lets XLA fuse the whole
    # BRDF into one loop.
    r = 0.5 * (gmc * gmc) * (den * den + num * num) / ((gpc * gpc) * (den * den))
    return jnp.where(tir, jnp.ones_like(r), jnp.clip(r, 0.0, 1.0))


def r0_from_ior(n_i: ArrayLike = 1.0, n_t: ArrayLike = 1.5) -> ArrayLike:
    """Reflectance at normal incidence, ``R0 = ((n_t - n_i) / (n_t + n_i))^2`` (Schlick 1994).

    Symmetric in ``n_i`` and ``n_t``: the same R0 holds from either side of the interface.
    Written with operators only, so that Python floats give a float, NumPy arrays NumPy arrays
    (the exporters' float64 host code) and JAX arrays JAX arrays.
    """
    r = (n_t - n_i) / (n_t + n_i)
    return r * r


def ior_from_r0(r0: ArrayLike) -> jnp.ndarray:
    """Relative index ``n = n_t / n_i > 1`` whose normal-incidence reflectance is ``r0``.

    Inverse of :func:`r0_from_ior` on ``n >= 1``: ``n = (1 + sqrt(R0)) / (1 - sqrt(R0))``. Used to
    convert Ngan et al. 2005's F0 parameter. ``r0`` must lie in [0, 1).
    """
    s = jnp.sqrt(jnp.asarray(r0))
    return (1.0 + s) / (1.0 - s)


def fresnel_schlick(cos_theta: ArrayLike, r0: ArrayLike, xp: Any = jnp) -> Any:
    """Schlick's approximation ``R(theta) = R0 + (1 - R0)(1 - cos theta)^5`` (Schlick 1994, eq. 24).

    Exact at normal incidence (R = R0) and at grazing incidence (R = 1). It has no notion of total
    internal reflection: seen from the denser side it is wrong in kind beyond the critical angle
    (the Fresnel report quantifies this).

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the angle of incidence; its absolute value is used, clipped to [0, 1].
    r0 : array_like
        Reflectance at normal incidence, in [0, 1].
    xp : module
        ``jax.numpy`` (default) or ``numpy``: the exporters evaluate glTF's Schlick term in
        float64 NumPy on the host.
    """
    # |cos| > 1 can only come from round-off in a dot product of unit vectors.
    c = xp.clip(xp.abs(xp.asarray(cos_theta)), 0.0, 1.0)
    r0 = xp.asarray(r0)
    x = 1.0 - c
    x2 = x * x
    return r0 + (1.0 - r0) * (x2 * x2 * x)


def fresnel_conductor(cos_theta: ArrayLike, eta: ArrayLike, k: ArrayLike, xp: Any = jnp) -> Any:
    """Unpolarised Fresnel reflectance of a conductor with complex relative index ``eta + i k``.

    Exact for a smooth interface between a dielectric of index ``n_i`` and a conductor of complex
    index ``n_t (1 + i kappa)``, written with the real relative quantities ``eta = Re(n_t) / n_i`` and
    ``k = Im(n_t) / n_i`` (PBRT 3rd ed., section 8.2.1, after Born & Wolf). With ``k = 0`` it reduces
    to :func:`fresnel_exact` for ``n_i = 1, n_t = eta``.

    Metals have no total internal reflection and a small Fresnel variation with angle (Born &
    Wolf, section 14.2), which is why a dielectric ``n`` fitted to a metal comes out large.
    ``xp``: ``jax.numpy`` (default) or ``numpy``, for the exporters' host code (each eager JAX
    operation on a new shape compiles a program).
    """
    c = xp.clip(xp.abs(xp.asarray(cos_theta)), 0.0, 1.0)
    eta = xp.asarray(eta)
    k = xp.asarray(k)
    c2 = c * c
    s2 = 1.0 - c2
    eta2 = eta * eta
    k2 = k * k
    t0 = eta2 - k2 - s2
    a2pb2 = safe_sqrt(t0 * t0 + 4.0 * eta2 * k2, xp)
    t1 = a2pb2 + c2
    # a2pb2 >= |t0|, so the argument is >= 0 up to round-off; safe_sqrt keeps the gradient finite
    # where it is exactly 0 (k = 0 and sin^2 > eta^2).
    a = safe_sqrt(0.5 * (a2pb2 + t0), xp)
    t2 = 2.0 * c * a
    tiny = tiny_of(c)
    rs = (t1 - t2) / xp.maximum(t1 + t2, tiny)
    t3 = c2 * a2pb2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / xp.maximum(t3 + t4, tiny)
    return xp.clip(0.5 * (rp + rs), 0.0, 1.0)


def conductor_f0(eta: float, k: float) -> float:
    """A conductor's reflectance at normal incidence, ``((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2)``:
    :func:`fresnel_conductor` at ``cos theta = 1`` (float64), the ``F0`` of Schlick's form for a
    metal (pbrt-v4, glTF 2.0's metallic workflow)."""
    with jax.enable_x64(True):  # float64's tiny in the formula's floors
        return float(fresnel_conductor(np.ones(1), float(eta), float(k), xp=np)[0])
