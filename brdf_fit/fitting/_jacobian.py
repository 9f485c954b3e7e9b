"""The residual function the solvers call, ``r(u)``, with an explicit, closed-form Jacobian.

optimistix's Gauss-Newton family linearises ``r`` at every step (``jax.linearize``) and then
applies the linearisation and its transpose several times (the damped solve, the trust region's
predicted reduction). For a model of a few parameters and many residuals it is much cheaper to
form the Jacobian ``J = d r / d u`` (M, P) once per step and let every later product be a small
matrix product: :func:`residuals_u` is a ``jax.custom_jvp`` whose rule returns ``J @ du``.

J is written from the structure of the model rather than by pushing P tangents through it
(``jax.jacfwd``, about five times the cost of the residuals): with ``f = a kd + b ks`` per channel,
``a = w(F) / pi``, ``b = F D g`` (:func:`brdf_fit.physics.linear_basis_terms`),

- ``df/dkd_c = a``, ``df/dks_c = b`` (channel c only),
- ``df/dm = ks F g dD/dm`` (:func:`brdf_fit.physics.beckmann_ndf_dm`),
- ``df/dn = ks D g dF/dn + kd da/dn``, ``dF/dn`` from one forward-mode pass through the Fresnel
  term alone, ``da/dn`` from it (:func:`brdf_fit.physics.diffuse_basis_derivative`); for a conductor the same
  for k (the last column), from a second pass,

then ``dr/df`` of the (elementwise) loss, also by one forward-mode pass, and the chain rule through
the transform, ``d theta/d u = theta`` (``n - 1`` for n) on free parameters and 0 on held ones.
``tests/test_fit_problem.py`` compares J with ``jax.jacfwd`` for every loss and model variant.
Derivatives with respect to the data (``jax.jvp`` in ``data``) stay exact, by the generic route.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from brdf_fit.fitting._losses import loss_residuals
from brdf_fit.fitting._problem import ModelSpec, ProblemData, residuals_theta, theta_of
from brdf_fit.physics import beckmann_ndf_dm, beckmann_ndf_tan2, diffuse_basis_derivative, linear_basis_terms

__all__ = [
    "CompactJacobian",
    "ResidualFn",
    "compact_jacobian_theta",
    "residuals_and_jacobian",
    "residuals_and_jacobian_theta",
    "residuals_u",
]


def residuals_and_jacobian(spec: ModelSpec, u: jax.Array, data: ProblemData) -> tuple[jax.Array, jax.Array]:
    """``(r (M,), J (M, P))`` at the unconstrained ``u``, J in closed form (see the module docstring)."""
    theta = theta_of(u, data, spec.n_lower)
    r, jac_theta = residuals_and_jacobian_theta(spec, theta, data)
    # chain rule through theta = exp(u) (+ the bound for n) on free entries; held entries do not move
    offset = jnp.arange(theta.shape[-1]) == 1
    dtheta_du = jnp.where(data.free, theta - offset * spec.n_lower, 0.0)
    return r, jac_theta * dtheta_du


class CompactJacobian(NamedTuple):
    """The Jacobian of the residuals (N, C) in theta, column by column in the shape of the residuals.

    A kd or ks moves only the residuals of its own channel, so that its C columns of the dense
    (N C, P) Jacobian are one (N, C) array; m, n (and a conductor's k) move every channel. The
    normal equations of a fit are then sums over the samples of products of these arrays
    (:func:`brdf_fit.fitting._lockstep.batched_normal_equations`): as many whatever C is.
    """

    #: the weighted loss residuals (N, C)
    r: jax.Array
    #: d r / d(m, n[, k]), (S, N, C) with S = 2 (3 for a conductor)
    shared: jax.Array
    #: d r_c / d kd_c and d r_c / d ks_c, (N, C) each
    kd: jax.Array
    ks: jax.Array


def compact_jacobian_theta(spec: ModelSpec, theta: jax.Array, data: ProblemData) -> CompactJacobian:
    """The residuals and their Jacobian in the constrained ``theta``, in closed form
    (:class:`CompactJacobian`; the derivatives of the module docstring)."""
    geom = data.geom
    m, n, kd, ks = spec.split(theta)
    k = spec.k_of(theta)
    f_term, df_dn = jax.jvp(lambda eta: spec.fresnel_term(eta, geom.o_dot_h, k), (n,), (jnp.ones_like(n),))
    d = beckmann_ndf_tan2(geom.tan2_h, geom.cos2_h, m)
    dd_dm = beckmann_ndf_dm(d, geom.tan2_h, m)
    a, b = linear_basis_terms(f_term, d, geom.g_factor, geom.valid, spec.coated)
    da_dn = diffuse_basis_derivative(df_dn, geom.valid, spec.coated)
    f = a[:, None] * kd + b[:, None] * ks

    def loss(fv):
        return loss_residuals(spec.loss, fv, data.y, geom.cos_i, data.sqrt_w)

    r, dr_df = jax.jvp(loss, (f,), (jnp.ones_like(f),))  # the losses are elementwise in f
    df_dm = (f_term * dd_dm * geom.g_factor)[:, None] * ks
    df_dn_all = (df_dn * d * geom.g_factor)[:, None] * ks + da_dn[:, None] * kd
    shared = [dr_df * df_dm, dr_df * df_dn_all]
    if spec.conductor:
        df_dk = jax.jvp(lambda kk: spec.fresnel_term(n, geom.o_dot_h, kk), (k,), (jnp.ones_like(k),))[1]
        da_dk = diffuse_basis_derivative(df_dk, geom.valid, spec.coated)
        shared.append(dr_df * ((df_dk * d * geom.g_factor)[:, None] * ks + da_dk[:, None] * kd))
    return CompactJacobian(r=r, shared=jnp.stack(shared), kd=dr_df * a[:, None], ks=dr_df * b[:, None])


def residuals_and_jacobian_theta(
    spec: ModelSpec, theta: jax.Array, data: ProblemData
) -> tuple[jax.Array, jax.Array]:
    """``(r (M,), d r / d theta (M, P))`` at the constrained ``theta``, in closed form: the
    Jacobian in every parameter, held or not (what ``jax.jacfwd`` of
    :func:`~brdf_fit.fitting.residuals_theta` gives, at a fifth of its cost), the dense form of
    :func:`compact_jacobian_theta`."""
    cj = compact_jacobian_theta(spec, theta, data)
    c = spec.n_channels
    eye = jnp.eye(c, dtype=cj.r.dtype)
    jac_kd = cj.kd[:, :, None] * eye  # (N, C, C): channel c moves only residual c
    jac_ks = cj.ks[:, :, None] * eye
    columns = [
        cj.shared[0][:, :, None],
        cj.shared[1][:, :, None],
        jac_kd,
        jac_ks,
        *(x[:, :, None] for x in cj.shared[2:]),
    ]
    jac_theta = jnp.concatenate(columns, axis=2)
    return cj.r.reshape(-1), jac_theta.reshape(-1, theta.shape[-1])


def _residuals_u(spec: ModelSpec, u: jax.Array, data: ProblemData) -> jax.Array:
    return residuals_theta(spec, theta_of(u, data, spec.n_lower), data)


@jax.custom_jvp
def residuals_u(spec: ModelSpec, u: jax.Array, data: ProblemData) -> jax.Array:
    """Flat residuals (M,) at the unconstrained ``u``; forward derivative ``J @ du`` with J explicit."""
    return _residuals_u(spec, u, data)


def _is_zero(x) -> bool:
    return isinstance(x, SymbolicZero)


def _instantiate(t, x):
    if not isinstance(t, SymbolicZero):
        return t
    if jnp.issubdtype(jnp.result_type(x), jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(jnp.shape(x), dtype=jax.dtypes.float0)


def _residuals_u_jvp(primals, tangents):
    spec, u, data = primals
    _, du, ddata = tangents  # spec holds integers only: no tangent
    r, jac = residuals_and_jacobian(spec, u, data)
    out = jnp.zeros_like(r) if isinstance(du, SymbolicZero) else jac @ du
    if not all(_is_zero(t) for t in jax.tree_util.tree_leaves(ddata, is_leaf=_is_zero)):
        d_full = jax.tree_util.tree_map(_instantiate, ddata, data, is_leaf=_is_zero)
        out = out + jax.jvp(lambda dd: _residuals_u(spec, u, dd), (data,), (d_full,))[1]
    return r, out


residuals_u.defjvp(_residuals_u_jvp, symbolic_zeros=True)


class ResidualFn(eqx.Module):
    """``fn(u, data)``: the residual function in the form optimistix expects."""

    spec: ModelSpec

    def __call__(self, u: jax.Array, data: ProblemData) -> jax.Array:
        return residuals_u(self.spec, u, data)
