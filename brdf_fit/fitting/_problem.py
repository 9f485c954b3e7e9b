"""The least-squares problem of a Cook-Torrance fit: geometry precomputed once, residuals in ``u``.

Everything that depends only on the directions (the half-vector cosines, the V-cavity G and the
``1 / (4 (n.wi)(n.wo))`` factor) is computed once per table by :func:`geometry_terms`; inside the
solver loop only the Beckmann exponential, the Fresnel term and the linear part remain. The model
values equal :func:`brdf_fit.evaluate` (``tests/test_fit_problem.py`` checks them against it).

The Fresnel form, coated flag and loss are static fields of :class:`ModelSpec`: each variant
compiles its own program (cached by jit in the process, and on disk by the CLI's persistent
cache), in which XLA fuses the model, the loss and the Jacobian across the chosen branch.

The residual function the solvers call, with its explicit Jacobian, is in :mod:`brdf_fit.fitting`.

The parameter vector is the flat unconstrained ``u`` of :mod:`brdf_fit.fitting`. Parameters
that are held (fixed by the user, or at the bound ``kd = 0`` / ``ks = 0`` in the active set of the
fitter) are replaced by ``theta_fixed`` where ``free`` is false: their Jacobian columns are then
exactly 0, so one compiled solver serves every choice of held parameters.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from brdf_fit.fitting._losses import LOSSES, check_loss, loss_residuals
from brdf_fit.fitting._parameters import N_LOWER, n_lower, unconstrained_to_vector, vector_size
from brdf_fit.physics import (
    FRESNEL_FORMS,
    beckmann_ndf_tan2,
    fresnel_term,
    geometry_factor,
    half_vector_terms,
    linear_basis_terms,
)

__all__ = [
    "FRESNEL_FORMS",
    "Geometry",
    "ModelSpec",
    "ProblemData",
    "geometry_terms",
    "linear_basis",
    "model_values",
    "residuals_theta",
    "theta_of",
]


class Geometry(eqx.Module):
    """Parameter-independent terms of the model at N direction pairs (all shape (N,))."""

    cos_i: jax.Array
    tan2_h: jax.Array
    cos2_h: jax.Array
    o_dot_h: jax.Array
    #: ``G / (4 (n.wi)(n.wo))`` on valid lanes, 0 elsewhere.
    g_factor: jax.Array
    #: 1.0 where both directions are above the horizon, else 0.0.
    valid: jax.Array


def geometry_terms(wi: ArrayLike, wo: ArrayLike, geometry: str = "cook-torrance") -> Geometry:
    """Precompute :class:`Geometry` for direction pairs ``wi, wo`` of shape (N, 3)."""
    t = half_vector_terms(wi, wo)
    # V-cavity G (Cook & Torrance 1982) over 4 (n.wi)(n.wo), 0 on invalid lanes; the cosines are floored there
    g_factor = geometry_factor(t, geometry)
    valid = t["valid"]
    return Geometry(
        cos_i=jnp.where(valid, jnp.asarray(wi)[..., 2], 0.0),
        tan2_h=t["tan2_h"],
        cos2_h=t["cos2_h"],
        o_dot_h=t["o_dot_h"],
        g_factor=g_factor,
        valid=valid.astype(g_factor.dtype),
    )


class ModelSpec(eqx.Module):
    """What a fit solves: the number of channels, the model variant and the loss (all static).

    ``variant = (fresnel, coated, loss)`` as indices into :data:`FRESNEL_FORMS`, (False, True) and
    :data:`~brdf_fit.fitting.LOSSES`. Static, so every jit that receives a spec specialises on it.
    (An earlier design held the variant as data and chose it with ``lax.switch``, so that one
    compilation served every variant; the switch kept XLA from fusing across it: the residuals
    and Jacobian of 100,000 samples took 3.5 ms instead of 2.2 ms, and a first fit of a Cornell
    file compiled for 0.8 s longer, compiling every branch.)
    """

    n_channels: int = eqx.field(static=True)
    variant: tuple[int, int, int] = eqx.field(static=True)

    def __init__(self, n_channels: int, fresnel: str = "exact", coated: bool = False, loss: str = "log"):
        if fresnel not in FRESNEL_FORMS:
            raise ValueError(f"fresnel must be one of {FRESNEL_FORMS}, got {fresnel!r}")
        self.n_channels = int(n_channels)
        self.variant = (FRESNEL_FORMS.index(fresnel), int(bool(coated)), LOSSES.index(check_loss(loss)))

    @property
    def fresnel(self) -> str:
        return FRESNEL_FORMS[self.variant[0]]

    @property
    def coated(self) -> bool:
        return bool(self.variant[1])

    @property
    def loss(self) -> str:
        return LOSSES[self.variant[2]]

    @property
    def conductor(self) -> bool:
        """True for the conductor form, whose vector carries k last."""
        return self.fresnel == "conductor"

    @property
    def size(self) -> int:
        """P: ``2 + 2 C``, ``3 + 2 C`` for a conductor (:func:`brdf_fit.fitting.vector_size`)."""
        return vector_size(self.n_channels, self.fresnel)

    @property
    def n_lower(self) -> float:
        """The exclusive lower bound of n in the transform (:func:`brdf_fit.fitting.n_lower`)."""
        return n_lower(self.fresnel)

    def split(self, theta: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """``(m, n, kd, ks)`` of the constrained vector ``theta`` (shape (..., P)); k: :meth:`k_of`."""
        c = self.n_channels
        return theta[..., 0], theta[..., 1], theta[..., 2 : 2 + c], theta[..., 2 + c : 2 + 2 * c]

    def k_of(self, theta: jax.Array) -> jax.Array:
        """The extinction coefficient k of ``theta``: its last entry for a conductor, else 0."""
        if self.conductor:
            return theta[..., 2 + 2 * self.n_channels]
        return jnp.zeros_like(theta[..., 1])

    def fresnel_term(self, n: jax.Array, cos_theta: jax.Array, k: jax.Array | None = None) -> jax.Array:
        """F at ``cos_theta`` from the relative index ``n`` (``n + i k`` for a conductor), in the
        chosen form."""
        if not self.conductor:
            return fresnel_term(self.fresnel, cos_theta, jnp.asarray(n, cos_theta.dtype))
        k = jnp.zeros_like(n) if k is None else k
        return fresnel_term(
            self.fresnel, cos_theta, jnp.asarray(n, cos_theta.dtype), jnp.asarray(k, cos_theta.dtype)
        )


def linear_basis(
    spec: ModelSpec, m: jax.Array, n: jax.Array, geom: Geometry, k: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """``(a, b)`` of shape (N,) with ``f = a kd + b ks`` for fixed ``m, n`` (and k) (per channel)."""
    f = spec.fresnel_term(n, geom.o_dot_h, k)
    d = beckmann_ndf_tan2(geom.tan2_h, geom.cos2_h, m)
    return linear_basis_terms(f, d, geom.g_factor, geom.valid, spec.coated)


def model_values(spec: ModelSpec, theta: jax.Array, geom: Geometry) -> jax.Array:
    """BRDF values (N, C) in 1/sr for the constrained vector ``theta``."""
    m, n, kd, ks = spec.split(theta)
    a, b = linear_basis(spec, m, n, geom, spec.k_of(theta))
    return a[:, None] * kd + b[:, None] * ks


class ProblemData(eqx.Module):
    """The arrays of one fit: geometry, data, weights and the held parameters."""

    geom: Geometry
    #: measured values (N, C)
    y: jax.Array
    #: sqrt of the per-sample weights (N, C), or ones
    sqrt_w: jax.Array
    #: (P,) bool: True where the parameter is optimised
    free: jax.Array
    #: (P,) values used where ``free`` is False
    theta_fixed: jax.Array
    #: () int: the table's samples, the first rows of ``y``, when rows that pad it to a bucket's
    #: size follow (:mod:`brdf_fit.fitting._buckets`); None: every row is one
    n_samples: jax.Array | None = None


def theta_of(u: jax.Array, data: ProblemData, lower: float = N_LOWER) -> jax.Array:
    """The constrained vector: ``forward(u)`` on free entries, ``theta_fixed`` on held ones;
    ``lower``: the bound of n, :attr:`ModelSpec.n_lower`."""
    # Held entries of u are arbitrary (kept finite); the where makes their Jacobian column 0.
    u_safe = jnp.where(data.free, u, 0.0)
    return jnp.where(data.free, unconstrained_to_vector(u_safe, lower), data.theta_fixed)


def residuals_theta(spec: ModelSpec, theta: jax.Array, data: ProblemData) -> jax.Array:
    """Flat residual vector (N C,) of the loss at the constrained ``theta``."""
    f = model_values(spec, theta, data.geom)
    return loss_residuals(spec.loss, f, data.y, data.geom.cos_i, data.sqrt_w).reshape(-1)
