"""The curvature adjustment that makes the fit-residual likelihood's width right.

The default likelihood (``noise="loss"``) treats the fit's loss residuals ``r_i`` as independent
``N(0, sigma_c^2)``. Its mode is the least-squares optimum ``theta_hat``, but its curvature
``H = sum_c J_c^T W J_c / sigma_c^2`` is the right precision only for residuals of one common
variance that are noise alone. Real gonioreflectometer residuals are neither: multiplicative
noise is heteroscedastic in the log metric, and the model's misfit dominates the scatter. The
asymptotic covariance of the least-squares estimate is then the sandwich
``H^-1 M H^-1``, ``M = sum_i s_i s_i^T`` with ``s_i = sum_c w_ic J_ic r_ic / (sigma_c^2 (1 - h_ic))``
the score of sample ``i`` (White 1980, with the HC3 leverages ``h_ic`` of MacKinnon & White 1985,
as :func:`brdf_fit.fit`'s robust covariance; Müller 2013 shows that a posterior with this
covariance has lower risk than the plain one under misspecification).

Following Chandler & Bate (2007, Sec. 3.2), the likelihood is evaluated at
``theta_hat + C (theta - theta_hat)`` with ``C = A B^-1``, ``A A^T = H^-1`` and ``B B^T`` the
sandwich (Cholesky factors): the adjusted log-likelihood keeps its maximum at ``theta_hat`` and
its negative Hessian there is ``C^T H C = (H^-1 M H^-1)^-1``. The walkers then sample a
posterior whose width is the sandwich's, with the priors, bounds and non-linearity of the model
kept (which the Gaussian of the fit's covariance alone would not).

Only the sampled model parameters that the data identify and that lie inside their domain at
the fit are adjusted (a ``kd`` the fit held at 0 has no sandwich); the others see ``C = 1``.

References
----------
- Chandler, R. E. & Bate, S. 2007. "Inference for clustered data using the independence
  loglikelihood". Biometrika 94(1), 167-183.
- Ribatet, M., Cooley, D. & Davison, A. C. 2012. "Bayesian inference from composite
  likelihoods, with an application to spatial extremes". Statistica Sinica 22, 813-845.
- Müller, U. K. 2013. "Risk of Bayesian inference in misspecified models, and the sandwich
  covariance matrix". Econometrica 81(5), 1805-1849.
- MacKinnon, J. G. & White, H. 1985. "Some heteroskedasticity-consistent covariance matrix
  estimators with improved finite sample properties". Journal of Econometrics 29(3).
- White, H. 1980. "A Heteroskedasticity-Consistent Covariance Matrix Estimator and a Direct Test
  for Heteroskedasticity". Econometrica 48(4).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..losses import loss_residuals
from ..problem import ModelSpec, geometry_terms, model_values
from .likelihood import LikelihoodTerms
from .space import SamplingSpace

__all__ = ["Adjustment", "sandwich_adjustment"]


@dataclass(frozen=True)
class Adjustment:
    """The adjustment ``theta -> centre + C (theta - theta_hat)`` and what it is made of.

    ``centre`` is the plain likelihood's maximum (``theta_hat`` unless the channels have scales
    of their own, :func:`sandwich_adjustment`).

    ``index`` are the adjusted entries of ``theta`` (P,); ``cov_model`` (k, k) the plain
    likelihood's ``H^-1`` and ``cov_sandwich`` (k, k) the sandwich on them; ``scale_hat`` the
    maximum-likelihood noise scales at the fit (S,). The estimating equation summed per ring of
    incidence angle (``ring_theta_i`` in degrees, (G,)): ``ring_scores`` (G, k) and
    ``ring_hessians`` (G, k, k), for the block bootstrap of :mod:`~brdf_fit.posterior.checks`.
    """

    theta_hat: np.ndarray
    centre: np.ndarray
    matrix: np.ndarray
    index: np.ndarray
    names: tuple[str, ...]
    cov_model: np.ndarray
    cov_sandwich: np.ndarray
    scale_hat: np.ndarray
    ring_theta_i: np.ndarray
    ring_scores: np.ndarray
    ring_hessians: np.ndarray

    @property
    def sd_ratio(self) -> np.ndarray:
        """Sandwich sd over the plain likelihood's sd, per adjusted parameter (> 1: wider)."""
        return np.sqrt(np.diag(self.cov_sandwich) / np.diag(self.cov_model))

    def as_pair(self) -> tuple[np.ndarray, np.ndarray]:
        """``(offset, C)`` with the model at ``offset + C theta`` (:class:`~.likelihood.LogPosterior`)."""
        return self.centre - self.matrix @ self.theta_hat, self.matrix

    def to_dict(self) -> dict[str, object]:
        return {
            "construction": "Chandler & Bate 2007 curvature adjustment to the HC1 sandwich",
            "adjusted": list(self.names),
            "sd_ratio_sandwich_to_plain": {
                n: float(r) for n, r in zip(self.names, self.sd_ratio, strict=True)
            },
        }


def _residual_jacobian(
    terms: LikelihoodTerms, space: SamplingSpace, theta_hat: np.ndarray, index: np.ndarray
):
    """Residuals (N, C) and their Jacobian (N, C, k) in ``theta[index]`` at ``theta_hat``, float64."""
    spec = ModelSpec(
        n_channels=space.n_channels, fresnel=space.fresnel, coated=space.coated, loss=terms.noise.loss
    )
    with jax.enable_x64(True):
        geom = geometry_terms(jnp.asarray(terms.wi, jnp.float64), jnp.asarray(terms.wo, jnp.float64))
        y = jnp.asarray(terms.y, jnp.float64)
        base = jnp.asarray(theta_hat, jnp.float64)
        idx = jnp.asarray(index)

        def res(v: jax.Array) -> jax.Array:
            f = model_values(spec, base.at[idx].set(v), geom)
            return loss_residuals(spec.loss, f, y, geom.cos_i)

        v0 = base[idx]
        return np.asarray(res(v0)), np.asarray(jax.jacfwd(res)(v0))


#: Width of the bins of theta_i that make the rings of incidence (degrees).
RING_BIN_DEG = 0.5


def incidence_rings(wi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ring index (N,), ring theta_i in degrees (G,))``: samples grouped by their incidence
    angle, binned to :data:`RING_BIN_DEG` (a gonioreflectometer's fixed light positions)."""
    theta_i = np.degrees(np.arccos(np.clip(np.asarray(wi, float)[:, 2], -1.0, 1.0)))
    bins = np.round(theta_i / RING_BIN_DEG).astype(int)
    uniq, ring = np.unique(bins, return_inverse=True)
    return ring.reshape(-1), uniq * RING_BIN_DEG


def _weighted_optimum(
    terms: LikelihoodTerms, space: SamplingSpace, theta_hat: np.ndarray, index: np.ndarray, s2: np.ndarray
) -> np.ndarray:
    """The maximum of the plain likelihood with the scales held at ``s2`` (C,): Gauss-Newton steps
    from ``theta_hat`` on the residuals weighted by ``1 / s2`` per channel (``theta_hat`` itself
    when every channel has the same scale)."""
    theta = theta_hat.copy()
    if np.allclose(s2, s2[0], rtol=1e-12):
        return theta
    w = np.where(terms.keep, terms.w, 0.0) / s2
    for _ in range(GAUSS_NEWTON_STEPS):
        r, jac = _residual_jacobian(terms, space, theta, index)
        r, jac = np.where(terms.keep, r, 0.0), np.where(terms.keep[..., None], jac, 0.0)
        jw = jac * w[..., None]
        try:
            step = np.linalg.solve(np.einsum("nck,ncl->kl", jw, jac), np.einsum("nck,nc->k", jw, r))
        except np.linalg.LinAlgError:
            return theta_hat.copy()
        theta[index] -= step
        if np.max(np.abs(step) / np.maximum(np.abs(theta[index]), 1e-12)) < 1e-10:
            break
    return theta


#: Gauss-Newton steps to the per-channel weighted optimum (3-4 suffice from the fit).
GAUSS_NEWTON_STEPS = 8


def sandwich_adjustment(
    terms: LikelihoodTerms,
    space: SamplingSpace,
    theta_hat: np.ndarray,
    at_bound: np.ndarray | None = None,
) -> Adjustment:
    """The curvature adjustment at the least-squares ``theta_hat`` (P,) for the ``loss`` likelihood.

    ``at_bound`` (P,) marks parameters the fit held at a bound (not adjusted). The same pieces
    serve the block bootstrap of the fit for every noise model.

    With one noise scale per channel, the plain likelihood weights channel ``c`` by
    ``1 / sigma_c^2`` and its maximum ``theta_w`` is not the fit's (which weights the channels
    equally). The adjustment then maps ``theta_hat`` to ``theta_w``: the model sees
    ``theta_w + C (theta - theta_hat)``, so that the sampled posterior's mode stays the fit, and
    ``C = A B^-1`` with ``A A^T`` the weighted likelihood's ``H^-1`` at ``theta_w`` and ``B B^T``
    the sandwich of the fit itself.
    """
    theta_hat = np.asarray(theta_hat, float)
    p = theta_hat.size
    names_all = space.theta_names
    candidates = space.free & (theta_hat > np.array([0.0, 1.0] + [0.0] * (p - 2)))
    if at_bound is not None:
        candidates &= ~np.asarray(at_bound, bool)
    index = np.flatnonzero(candidates)
    keep = terms.keep
    w = np.where(keep, terms.w, 0.0)
    r, jac = _residual_jacobian(terms, space, theta_hat, index)
    r, jac = np.where(keep, r, 0.0), np.where(keep[..., None], jac, 0.0)
    if terms.noise.per_channel:
        s2 = np.sum(w * r * r, axis=0) / np.maximum(w.sum(axis=0), 1e-300)
    else:
        s2 = np.full(r.shape[1], np.sum(w * r * r) / max(float(w.sum()), 1e-300))
    s2 = np.maximum(s2, 1e-300)
    scale_hat = np.sqrt(s2 if terms.noise.per_channel else s2[:1])
    # m and n are not identified when every ks is 0: leave columns of (numerically) zero out
    norms = np.sqrt(np.einsum("nck,nck->k", jac, jac))
    ok = norms > 1e-10 * max(float(norms.max(initial=0.0)), 1e-300)
    index, jac = index[ok], jac[..., ok]
    k = index.size
    matrix = np.eye(p)
    centre = theta_hat.copy()
    cov_model = cov_sand = np.zeros((0, 0))
    ring, ring_theta = incidence_rings(terms.wi)
    g = ring_theta.size
    ring_scores, ring_h = np.zeros((g, k)), np.zeros((g, k, k))
    if k:
        # the fit's own estimating equation (equal channel weights): its sandwich and ring pieces
        jw = jac * w[..., None]  # (N, C, k)
        h = np.einsum("nck,ncl->kl", jw, jac)
        np.add.at(ring_scores, ring, np.einsum("nck,nc->nk", jw, r))
        np.add.at(ring_h, ring, np.einsum("nck,ncl->nkl", jw, jac))
        try:
            bread = np.linalg.inv(h)
            # HC3: each residual inflated by 1 / (1 - h), h its leverage (the fit's robust covariance)
            lev = np.minimum(np.einsum("nck,kl,ncl->nc", jw, bread, jac), 1.0 - 1e-12)
            scores = np.einsum("nck,nc->nk", jw, r / (1.0 - lev))  # per sample: its channels share the noise
            cov_sand = bread @ (scores.T @ scores) @ bread
            cov_sand = 0.5 * (cov_sand + cov_sand.T)
            centre = _weighted_optimum(terms, space, theta_hat, index, s2)
            _, jac_w = _residual_jacobian(terms, space, centre, index)
            jac_w = np.where(keep[..., None], jac_w, 0.0)
            cov_model = np.linalg.inv(np.einsum("nck,ncl->kl", jac_w * (w / s2)[..., None], jac_w))
            a = np.linalg.cholesky(cov_model)
            b = np.linalg.cholesky(cov_sand)
            matrix[np.ix_(index, index)] = a @ np.linalg.inv(b)
        except np.linalg.LinAlgError:  # a singular H or sandwich: no adjustment, the plain likelihood
            index = index[:0]
            centre = theta_hat.copy()
            cov_model = cov_sand = np.zeros((0, 0))
            ring_scores, ring_h = ring_scores[:, :0], ring_h[:, :0, :0]
    return Adjustment(
        theta_hat=theta_hat,
        centre=centre,
        matrix=matrix,
        index=index,
        names=tuple(names_all[i] for i in index),
        cov_model=cov_model,
        cov_sandwich=cov_sand,
        scale_hat=scale_hat,
        ring_theta_i=ring_theta,
        ring_scores=ring_scores,
        ring_hessians=ring_h,
    )
