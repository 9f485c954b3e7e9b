"""The curvature adjustment that makes the fit-residual likelihood's width right.

The default likelihood (``noise="loss"``) treats the fit's loss residuals ``r_i`` as independent
``N(0, sigma_c^2)``. Its mode is the least-squares optimum ``theta_hat``, but its curvature
``H / sigma^2``, ``H = sum J^T W J``, is the right precision only for residuals that are noise of
one common variance. Real gonioreflectometer residuals are neither: multiplicative noise is
heteroscedastic in the log metric, and the model's misfit dominates the scatter. The covariance
of the least-squares estimate is the sandwich ``H^-1 M H^-1`` with ``M`` the covariance of its
estimating equation ``sum_i w_i J_i r_i``. Two estimates of ``M`` are offered:

- ``"noise"`` (the default): the multiplicative-noise model, kept out of the mode. A value
  ``y = f exp(s e)`` moves the residual by ``g_i s e`` with ``g_i = |d r / d ln y|`` at the model
  value (``f cos / (1 + f cos)`` for the log loss), so ``M = s_c^2 sum_i w_i^2 g_i^2 J_i J_i^T``,
  and the bread is the objective's full Hessian, which a misfit's residual curvature changes
  (White 1982).
  The relative noise ``s_c`` is estimated from differences of neighbouring residuals
  (:mod:`~brdf_fit.uncertainty._noise_estimate`). The intervals are then those of a repeated measurement
  of the same sample on the same instrument: the spread of the fit around what it would give
  without noise, with a misfit or without. A misfit that varies from ring to ring is the block
  bootstrap's part (:mod:`~brdf_fit.uncertainty._checks`), reported beside it.
- ``"residuals"``: the fit's own residuals, ``M = sum_i s_i s_i^T`` with the HC3 score
  ``s_i = sum_c w_ic J_ic r_ic / (1 - h_ic)`` (White 1980; MacKinnon & White 1985), the robust
  covariance of :func:`brdf_fit.fit`. It counts the misfit as noise (wider intervals where the
  model misfits) and rests on the few samples of the specular peak, which carry most of the
  information: on synthetic Cornell data its 90 % intervals covered the truth in 72-92 %
  (``scripts/calibration_posterior.py``).

**The loss's bias under the noise** (``"noise"`` only):
:func:`~brdf_fit.uncertainty._bias.noise_bias` (the delta method), added to the noise sandwich.

The posterior stays centred on the fit (it describes the fit the user got); instead its width is
the root mean-squared error, ``cov_noise + delta delta^T``: a 90 % interval
``+-1.645 sqrt(sd^2 + delta^2)`` about an estimate biased by ``delta`` covers about 90 % for
``|delta| < sd`` (89.995 % at its lowest, at 0.375 sd; 90.7 % at 1 sd, 92.9 % at 1.5 sd).
Armstrong & Kolesar (2020) construct bias-aware ("honest") intervals with the exact critical
value, the 90 % quantile of ``|N(delta / sd, 1)|``; the mean-squared-error form is the simple
conservative variant, over-covering where the bias matters (above 0.47 sd) and within 0.005
points of 90 % below. Units: :attr:`Adjustment.bias` holds ``delta`` in the parameters' own
units, :attr:`Adjustment.bias_sd` in units of the fit's sd under the noise alone
(:attr:`Adjustment.noise_sd`), :attr:`Adjustment.bias_widening` the factor on that sd.

Following Chandler & Bate (2007, Sec. 3.2), the likelihood is evaluated at
``theta_hat + C (theta - theta_hat)`` with ``C = A B^-1``, ``A A^T`` the plain likelihood's
``sigma^2 H^-1`` and ``B B^T`` the chosen sandwich (Cholesky factors): the adjusted
log-likelihood keeps its maximum at ``theta_hat`` and its negative Hessian there is the inverse
sandwich. The walkers then sample a posterior whose width is the sandwich's, with the priors,
bounds and non-linearity of the model kept (Müller 2013 shows that such a posterior has lower
risk than the plain one under misspecification).

Only the sampled model parameters that the data identify and that lie inside their domain at
the fit are adjusted (a ``kd`` the fit held at 0 has no sandwich); the others see ``C = 1``.

References
----------
- Armstrong, T. B. & Kolesar, M. 2020. "Simple and honest confidence intervals in nonparametric
  regression". Quantitative Economics 11(1), 1-39 (bias-aware intervals).
- Chandler, R. E. & Bate, S. 2007. "Inference for clustered data using the independence
  loglikelihood". Biometrika 94(1), 167-183.
- Müller, U. K. 2013. "Risk of Bayesian inference in misspecified models, and the sandwich
  covariance matrix". Econometrica 81(5), 1805-1849.
- MacKinnon, J. G. & White, H. 1985. "Some heteroskedasticity-consistent covariance matrix
  estimators with improved finite sample properties". Journal of Econometrics 29(3).
- White, H. 1980. "A Heteroskedasticity-Consistent Covariance Matrix Estimator and a Direct Test
  for Heteroskedasticity". Econometrica 48(4).
- White, H. 1982. "Maximum likelihood estimation of misspecified models". Econometrica 50(1)
  (the bread of the sandwich: the objective's Hessian).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import jit
from brdf_fit.fitting import (
    MIN_RINGS,
    ModelSpec,
    StructureTest,
    exact_fit,
    geometry_terms,
    hc3_sandwich,
    incidence_clusters,
    loss_residuals,
    model_values,
    ring_covariance,
    small_cluster_factor,
    structure_test,
    structure_text,
    with_floor,
)
from brdf_fit.uncertainty._bias import noise_bias
from brdf_fit.uncertainty._likelihood import LikelihoodTerms
from brdf_fit.uncertainty._noise import ADJUSTMENTS
from brdf_fit.uncertainty._noise_estimate import multiplicative_noise
from brdf_fit.uncertainty._space import SamplingSpace

__all__ = ["ADJUSTMENTS", "Adjustment", "sandwich_adjustment"]


#: What each width answers, in one line (the headline's and the second opinions').
WIDTH_MEANING = {
    "rings": "how far the fit would move had the instrument measured other incidence angles of this "
    "material: the misfit's share and the noise's (delete-one-ring jackknife, t with G - 1 degrees of "
    "freedom; no direction narrower than the noise alone)",
    "noise": "how far the fit would move in a repeated measurement of this sample on this instrument "
    "(multiplicative noise from neighbour differences; a misfit the same in every repeat does not count)",
    "residuals": "the fit's HC3 sandwich of its own residuals, sample by sample (the misfit counted as "
    "independent noise of each sample)",
    "none": "the plain likelihood (right only for independent residuals of one variance)",
}


@dataclass(frozen=True)
class Adjustment:
    """The adjustment ``theta -> centre + C (theta - theta_hat)`` and what it is made of.

    ``centre`` is the plain likelihood's maximum (``theta_hat`` unless the channels have scales
    of their own, :func:`sandwich_adjustment`).

    ``index`` are the adjusted entries of ``theta`` (P,); ``cov_model`` (k, k) the plain
    likelihood's ``sigma^2 H^-1``; the sandwiches on them: ``cov_noise`` (widened by
    ``bias bias^T``), ``cov_residuals`` (HC3) and ``cov_rings`` (the ring jackknife of
    :func:`brdf_fit.fitting.ring_covariance` plus ``cov_noise``); ``kind`` the one ``matrix``
    adjusts to (``"auto"`` resolved: ``"rings"`` where the residual-structure test says the misfit
    makes the scatter, ``"noise"`` elsewhere), ``requested`` the kind asked for;
    ``scale_hat`` the maximum-likelihood scales of the residuals at the fit (S,), ``noise_scale``
    (C,) the relative noise from neighbour differences, ``bias`` (k,) the fit's first-order bias
    under that noise (module docstring; in the parameters' units); ``structure_share`` and
    ``structure_z`` the residual-structure test of the fit's residuals
    (:func:`brdf_fit.fitting.neighbour_structure`). The estimating equation summed per ring of
    incidence angle (``ring_theta_i`` in degrees, (G,)): ``ring_scores`` (G, k) and
    ``ring_hessians`` (G, k, k), for the ring jackknife and the block bootstrap of
    :mod:`~brdf_fit.uncertainty._checks`; ``ring_factor`` the jackknife's small-cluster t factor.
    """

    theta_hat: np.ndarray
    centre: np.ndarray
    matrix: np.ndarray
    index: np.ndarray
    names: tuple[str, ...]
    kind: str
    cov_model: np.ndarray
    cov_noise: np.ndarray
    cov_residuals: np.ndarray
    scale_hat: np.ndarray
    noise_scale: np.ndarray
    bias: np.ndarray
    ring_theta_i: np.ndarray
    ring_scores: np.ndarray
    ring_hessians: np.ndarray
    cov_rings: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    requested: str = "noise"
    structure_share: float = float("nan")
    structure_z: float = float("nan")
    ring_factor: float = float("nan")
    #: the residual-structure test of the fit's residuals (brdf_fit.fitting.structure_test)
    structure: StructureTest | None = None

    @property
    def structured(self) -> bool:
        """The residual-structure test says the misfit, not noise, makes the scatter."""
        return self.structure is not None and self.structure.structured

    def covariance(self, kind: str) -> np.ndarray:
        """The sandwich of one kind (k, k): ``"rings"``, ``"noise"``, ``"residuals"``, or ``"none"``
        (the plain likelihood's)."""
        return {
            "rings": self.cov_rings,
            "noise": self.cov_noise,
            "residuals": self.cov_residuals,
            "none": self.cov_model,
        }[kind]

    @property
    def cov_sandwich(self) -> np.ndarray:
        """The sandwich the adjustment uses (the plain likelihood's covariance for ``"none"``)."""
        return self.covariance(self.kind)

    @property
    def sd_ratio(self) -> np.ndarray:
        """Sandwich sd over the plain likelihood's sd, per adjusted parameter (> 1: wider)."""
        return np.sqrt(np.diag(self.cov_sandwich) / np.diag(self.cov_model))

    def second_opinions(self) -> dict[str, np.ndarray]:
        """The other widths' sd over the headline's, per adjusted parameter, by kind."""
        head = np.sqrt(np.diag(self.cov_sandwich))
        out = {}
        for kind in ("rings", "noise", "residuals", "none"):
            c = self.covariance(kind)
            if kind != self.kind and c.shape[0] == head.size and head.size:
                with np.errstate(divide="ignore", invalid="ignore"):
                    out[kind] = np.sqrt(np.diag(c)) / head
        return out

    @property
    def noise_sd(self) -> np.ndarray:
        """The fit's sd under the noise alone (k,): ``cov_noise`` without the bias's part."""
        return np.sqrt(np.maximum(np.diag(self.cov_noise) - self.bias**2, 0.0))

    @property
    def bias_sd(self) -> np.ndarray:
        """The loss's bias under the noise (k,) in units of :attr:`noise_sd`."""
        sd = self.noise_sd
        return np.where(sd > 0, self.bias / np.where(sd > 0, sd, 1.0), 0.0)

    @property
    def bias_widening(self) -> np.ndarray:
        """``sqrt(1 + (bias / sd)^2)`` (k,): how much the mean-squared-error width exceeds the sd."""
        return np.sqrt(1.0 + self.bias_sd**2)

    def describe_bias(self, loss: str = "log") -> str:
        """The bias and the widening, in words (empty when there is no bias to speak of)."""
        if self.kind != "noise" or not self.names or not np.any(self.bias != 0):
            return ""
        level = ", ".join(f"{100 * v:.2g} %" for v in self.noise_scale)
        b = ", ".join(f"{n} {v:+.2f} sd" for n, v in zip(self.names, self.bias_sd, strict=True))
        x = ", ".join(f"{n} x{v:.3f}" for n, v in zip(self.names, self.bias_widening, strict=True))
        return (
            f"the {loss} loss's bias under {level} multiplicative noise: {b} (of the fit's sd under that "
            f"noise), not corrected (the posterior stays centred on the fit); widened by {x} to the root "
            "mean-squared error (Armstrong & Kolesar 2020)"
        )

    def describe(self, loss: str = "log") -> str:
        """The headline width in one line, why it was chosen, and the second opinions in one line each."""
        level = ", ".join(f"{100 * v:.2g} %" for v in self.noise_scale)
        what = {
            "rings": f"the fit's covariance over its {self.ring_theta_i.size} incidence angles (misfit and "
            f"noise; t factor {self.ring_factor:.2f})",
            "noise": f"the fit's covariance under multiplicative noise of {level} (neighbour differences)",
            "residuals": "the fit's HC3 sandwich of its own residuals (its robust covariance)",
            "none": "none (the plain likelihood)",
        }[self.kind]
        lines = [f"width: {what}: {WIDTH_MEANING[self.kind]}"]
        if self.requested == "auto":
            st = self.structure
            why = (
                "the residual-structure test could not be run"
                if st is None
                else f"{structure_text(st)}: the misfit, not noise, makes the scatter"
                if self.kind == "rings"
                else f"the residuals look like noise: {structure_text(st)}"
            )
            lines.append(f"  chosen because {why}")
        opinions = self.second_opinions()
        if opinions:
            lines.append("  second opinions, sd relative to the headline's:")
            for kind, ratio in opinions.items():
                r = ", ".join(f"{n} x{v:.2g}" for n, v in zip(self.names, ratio, strict=True))
                lines.append(f"    {kind}: {r} -- {WIDTH_MEANING[kind]}")
        bias = self.describe_bias(loss)
        return "\n".join(lines) + (f"\n  {bias}" if bias else "")

    def as_pair(self) -> tuple[np.ndarray, np.ndarray]:
        """``(offset, C)`` with the model at ``offset + C theta`` (:class:`~.likelihood.LogPosterior`)."""
        return self.centre - self.matrix @ self.theta_hat, self.matrix

    def to_dict(self) -> dict[str, object]:
        sd = lambda c: {  # noqa: E731
            n: float(v) for n, v in zip(self.names, np.sqrt(np.maximum(np.diag(c), 0.0)), strict=True)
        }
        return {
            "construction": "Chandler & Bate 2007 curvature adjustment to a sandwich covariance",
            "kind": self.kind,
            "requested": self.requested,
            "meaning": WIDTH_MEANING[self.kind],
            "residual_structure_T": float(self.structure_z),
            "noise_scale": [float(v) for v in self.noise_scale],
            "adjusted": list(self.names),
            "sd_ratio_sandwich_to_plain": {
                n: float(r) for n, r in zip(self.names, self.sd_ratio, strict=True)
            },
            "sd": {
                kind: {"meaning": WIDTH_MEANING[kind], "sd": sd(self.covariance(kind))}
                for kind in ("rings", "noise", "residuals", "none")
                if self.covariance(kind).shape[0] == len(self.names)
            },
            "ring_t_factor": float(self.ring_factor),
            "noise_bias": {
                "what": "first-order bias of the fit under the multiplicative noise (delta method), "
                "added to the noise sandwich as cov + bias bias^T (kind 'noise' only; the posterior "
                "stays centred on the fit)",
                "bias": {n: float(v) for n, v in zip(self.names, self.bias, strict=True)},
                "bias_in_sd": {n: float(v) for n, v in zip(self.names, self.bias_sd, strict=True)},
                "widening": {n: float(v) for n, v in zip(self.names, self.bias_widening, strict=True)},
                "applied": self.kind in ("noise", "rings"),
            },
        }


@jit(static_argnames=("spec", "with_hessian"))
def _residual_pieces(spec: ModelSpec, wi, wo, y, theta, index, weights, with_hessian: bool):
    """Residuals (N, C), their Jacobian (N, C, k) in ``theta[index]``, the model values (N, C) and
    the full Hessian (k, k) of ``1/2 sum weights r^2``: the Gauss-Newton ``J^T W J`` plus
    ``sum w r d^2 r``, which a misfit's residuals make count (an empty array unless
    ``with_hessian``). Jitted: traced once per shape."""
    geom = geometry_terms(wi, wo)

    def res(v: jax.Array) -> jax.Array:
        return loss_residuals(spec.loss, model_values(spec, theta.at[index].set(v), geom), y, geom.cos_i)

    v0 = theta[index]
    hessian = jax.hessian(lambda v: 0.5 * jnp.sum(weights * res(v) ** 2))(v0) if with_hessian else v0[:0]
    return res(v0), jax.jacfwd(res)(v0), model_values(spec, theta, geom), hessian


def _pieces(
    terms: LikelihoodTerms,
    space: SamplingSpace,
    theta: np.ndarray,
    index: np.ndarray,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, ...]:
    """:func:`_residual_pieces` at ``theta`` in float64 NumPy; the Hessian with ``weights``."""
    spec = ModelSpec(
        n_channels=space.n_channels, fresnel=space.fresnel, coated=space.coated, loss=terms.noise.loss
    )
    f64 = jnp.float64
    with jax.enable_x64(True):
        w = np.ones_like(terms.y) if weights is None else weights
        out = _residual_pieces(
            spec,
            jnp.asarray(terms.wi, f64),
            jnp.asarray(terms.wo, f64),
            jnp.asarray(terms.y, f64),
            jnp.asarray(theta, f64),
            jnp.asarray(index, jnp.int32),
            jnp.asarray(w, f64),
            weights is not None,
        )
        return tuple(np.asarray(x) for x in out)


def _residual_jacobian(terms: LikelihoodTerms, space: SamplingSpace, theta: np.ndarray, index: np.ndarray):
    """Residuals (N, C), their Jacobian (N, C, k) in ``theta[index]`` and the model values (N, C)."""
    return _pieces(terms, space, theta, index)[:3]


def _objective_hessian(
    terms: LikelihoodTerms, space: SamplingSpace, theta: np.ndarray, index: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """The full Hessian (k, k) of ``1/2 sum weights r^2`` in ``theta[index]`` at ``theta``."""
    return _pieces(terms, space, theta, index, weights)[3]


def _positive_definite(a: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(0.5 * (a + a.T))
    except np.linalg.LinAlgError:
        return False
    return bool(np.all(np.isfinite(a)))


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
        r, jac, _ = _residual_jacobian(terms, space, theta, index)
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
    kind: str = "auto",
    rings_covariance: np.ndarray | None = None,
) -> Adjustment:
    """The curvature adjustment at the least-squares ``theta_hat`` (P,) for the ``loss`` likelihood.

    ``rings_covariance`` (P, P): the fit's covariance over its incidence angles from its refits
    without each ring (:func:`brdf_fit.fit` with ``covariance="rings"`` or ``"auto"``, whose
    ``FitResult.covariance`` it is when ``covariance_kind == "rings"``), the ``"rings"`` width;
    without it, the one-step linearisation of those refits from the rings' scores and curvatures
    (:func:`brdf_fit.fitting.ring_covariance`) plus the noise sandwich. Where the sampled
    parameters are fewer than the fit's (held in the posterior, free in the fit), the block is
    conditioned on the held ones.

    ``kind``: one of :data:`ADJUSTMENTS` (module docstring); ``"auto"`` (the default) is
    ``"rings"`` where the residual-structure test of the fit's residuals says the misfit makes the
    scatter (``T >`` :data:`brdf_fit.fitting.STRUCTURE_Z`, and at least
    :data:`brdf_fit.fitting.MIN_RINGS` incidence angles), ``"noise"`` elsewhere. ``at_bound``
    (P,) marks parameters the fit held at a bound (not adjusted). The same pieces serve the block
    bootstrap of the fit for every noise model, and every kind's sandwich is computed, for the
    second opinions.

    With one residual scale per channel, the plain likelihood weights channel ``c`` by
    ``1 / sigma_c^2`` and its maximum ``theta_w`` is not the fit's (which weights the channels
    equally). The adjustment then maps ``theta_hat`` to ``theta_w``: the model sees
    ``theta_w + C (theta - theta_hat)``, so that the sampled posterior's mode stays the fit, and
    ``C = A B^-1`` with ``A A^T`` the weighted likelihood's covariance at ``theta_w`` and ``B B^T``
    the sandwich of the fit itself.
    """
    if kind not in ADJUSTMENTS:
        raise ValueError(f"adjustment kind must be one of {ADJUSTMENTS}, got {kind!r}")
    requested = kind
    theta_hat = np.asarray(theta_hat, float)
    p = theta_hat.size
    names_all = space.theta_names
    lower = np.zeros(p)
    lower[1] = space.n_lower  # inside the domain: n above its bound, the others (k too) above 0
    candidates = space.free & (theta_hat > lower)
    if at_bound is not None:
        candidates &= ~np.asarray(at_bound, bool)
    index = np.flatnonzero(candidates)
    keep = terms.keep
    w = np.where(keep, terms.w, 0.0)
    r, jac, f = _residual_jacobian(terms, space, theta_hat, index)
    r, jac = np.where(keep, r, 0.0), np.where(keep[..., None], jac, 0.0)
    if terms.noise.per_channel:
        s2 = np.sum(w * r * r, axis=0) / np.maximum(w.sum(axis=0), 1e-300)
    else:
        s2 = np.full(r.shape[1], np.sum(w * r * r) / max(float(w.sum()), 1e-300))
    s2 = np.maximum(s2, 1e-300)
    scale_hat = np.sqrt(s2 if terms.noise.per_channel else s2[:1])
    g, noise = multiplicative_noise(terms, r, f)
    # m and n are not identified when every ks is 0: leave columns of (numerically) zero out
    norms = np.sqrt(np.einsum("nck,nck->k", jac, jac))
    ok = norms > 1e-10 * max(float(norms.max(initial=0.0)), 1e-300)
    index, jac = index[ok], jac[..., ok]
    k = index.size
    sw = np.sqrt(w)  # the fit's weighted residuals, as fit() tests them
    st = structure_test(
        terms.wi, terms.wo, r * sw, jac * sw[..., None], g * sw, keep & (w > 0), terms.noise.per_channel
    )
    structure_share, structure_z = st.share, st.z
    ring, ring_theta = incidence_clusters(terms.wi)
    n_rings = ring_theta.size
    if kind == "auto":
        # a table the model reproduces to rounding has no misfit, whatever its last digits do
        structured = st.structured and not exact_fit(f, terms.y, keep)
        kind = "rings" if structured and n_rings >= MIN_RINGS else "noise"
    elif kind == "rings" and n_rings < MIN_RINGS:
        raise ValueError(
            f"the width over incidence rings needs at least {MIN_RINGS} incidence angles; the table has "
            f"{n_rings}"
        )
    matrix = np.eye(p)
    centre = theta_hat.copy()
    cov_model = cov_noise = cov_res = cov_rings = np.zeros((0, 0))
    bias = np.zeros(0)
    factor = float("nan")
    ring_scores, ring_h = np.zeros((n_rings, k)), np.zeros((n_rings, k, k))
    if k:
        # the fit's own estimating equation (equal channel weights): its sandwiches and ring pieces
        jw = jac * w[..., None]  # (N, C, k)
        h = np.einsum("nck,ncl->kl", jw, jac)
        np.add.at(ring_scores, ring, np.einsum("nck,nc->nk", jw, r))
        np.add.at(ring_h, ring, np.einsum("nck,ncl->nkl", jw, jac))
        ring_h = _full_ring_hessians(terms, space, theta_hat, index, w, ring, ring_h)
        try:
            bread = np.linalg.inv(h)
            # HC3, the fit's robust covariance; per sample: its channels share the noise
            cov_res = hc3_sandwich(jac * sw[..., None], r * sw, xp=np)
            # The noise sandwich takes the objective's full Hessian as its bread (White 1982): with a
            # misfit the residuals' curvature changes it, and the adjusted likelihood, whose
            # curvature is the full one, then has the sandwich's width (Gauss-Newton where the
            # full Hessian is not positive definite).
            meat = np.einsum("nck,ncl->kl", jw * ((g * noise) ** 2)[..., None], jw)
            full = _objective_hessian(terms, space, theta_hat, index, w)
            bread_noise = np.linalg.inv(full) if _positive_definite(full) else bread
            cov_noise = bread_noise @ meat @ bread_noise
            # the loss's bias under the same noise, and the mean-squared-error width (docstring)
            bias = noise_bias(terms, space, theta_hat, index, w, noise, bread_noise)
            cov_noise = cov_noise + np.outer(bias, bias)
            cov_res, cov_noise = 0.5 * (cov_res + cov_res.T), 0.5 * (cov_noise + cov_noise.T)
            if n_rings >= MIN_RINGS:
                factor = small_cluster_factor(n_rings)
                if rings_covariance is not None:
                    cov_rings = _conditioned(np.asarray(rings_covariance, float), index, space.free)
                else:
                    cov_rings = ring_covariance(ring_scores, ring_h, ring_theta).covariance + cov_noise
                cov_rings = with_floor(_finite_rings(cov_rings, theta_hat[index]), cov_noise)
            centre = _weighted_optimum(terms, space, theta_hat, index, s2)
            _, jac_w, _ = _residual_jacobian(terms, space, centre, index)
            jac_w = np.where(keep[..., None], jac_w, 0.0)
            h_w = np.einsum("nck,ncl->kl", jac_w * (w / s2)[..., None], jac_w)
            if kind in ("noise", "rings"):
                # the objective's own curvature: along a curved ridge (n and ks without grazing
                # data) J^T J is nearly flat where the objective is not, and C would carry the model
                # far along the ridge's tangent
                full_w = _objective_hessian(terms, space, centre, index, w / s2)
                h_w = full_w if _positive_definite(full_w) else h_w
            cov_model = np.linalg.inv(h_w)
            if kind != "none":
                a = np.linalg.cholesky(cov_model)
                b = np.linalg.cholesky({"rings": cov_rings, "residuals": cov_res, "noise": cov_noise}[kind])
                matrix[np.ix_(index, index)] = a @ np.linalg.inv(b)
            else:
                centre = theta_hat.copy()
        except np.linalg.LinAlgError:  # a singular H or sandwich: no adjustment, the plain likelihood
            index = index[:0]
            centre = theta_hat.copy()
            cov_model = cov_noise = cov_res = cov_rings = np.zeros((0, 0))
            bias = np.zeros(0)
            ring_scores, ring_h = ring_scores[:, :0], ring_h[:, :0, :0]
    return Adjustment(
        theta_hat=theta_hat,
        centre=centre,
        matrix=matrix,
        index=index,
        names=tuple(names_all[i] for i in index),
        kind=kind,
        cov_model=cov_model,
        cov_noise=cov_noise,
        cov_residuals=cov_res,
        scale_hat=scale_hat,
        noise_scale=noise,
        bias=bias,
        ring_theta_i=ring_theta,
        ring_scores=ring_scores,
        ring_hessians=ring_h,
        cov_rings=cov_rings,
        requested=requested,
        structure_share=float(structure_share),
        structure_z=float(structure_z),
        structure=st,
        ring_factor=factor,
    )


def _full_ring_hessians(
    terms: LikelihoodTerms,
    space: SamplingSpace,
    theta_hat: np.ndarray,
    index: np.ndarray,
    w: np.ndarray,
    ring: np.ndarray,
    gauss_newton: np.ndarray,
) -> np.ndarray:
    """The objective's full Hessian of each ring (G, k, k) at ``theta_hat`` (one jitted program, the
    ring's weights as data), where the sum over the rings is positive definite; else the
    Gauss-Newton pieces ``gauss_newton`` (G, k, k). With a misfit the residuals' own curvature
    changes how the optimum moves when rings are resampled (White 1982), most along a curved ridge
    of parameters, where ``J^T J`` is nearly flat."""
    full = np.stack(
        [
            _objective_hessian(terms, space, theta_hat, index, w * (ring == g)[:, None])
            for g in range(ring.max() + 1)
        ]
    )
    full = 0.5 * (full + np.swapaxes(full, 1, 2))
    return full if _positive_definite(full.sum(axis=0)) and np.all(np.isfinite(full)) else gauss_newton


def _conditioned(cov: np.ndarray, index: np.ndarray, sampled: np.ndarray) -> np.ndarray:
    """The block ``cov[index, index]`` of the fit's covariance (P, P), conditioned on the entries
    the fit let vary but the posterior holds (free in the fit's covariance, not ``sampled``)."""
    var = np.diag(cov)
    other = np.flatnonzero(~np.asarray(sampled, bool) & np.isfinite(var) & (var > 0))
    a = cov[np.ix_(index, index)]
    if other.size == 0:
        return a
    b = cov[np.ix_(index, other)]
    return a - b @ np.linalg.solve(cov[np.ix_(other, other)], b.T)


#: The sd, in units of ``max(|theta|, 1)``, that stands for "not pinned at all" where the ring
#: jackknife's variance is infinite (a ring alone pins the parameter): the adjusted likelihood is
#: then flat over any prior's range, and the posterior is the prior there.
UNPINNED_SD = 1e6


def _finite_rings(cov: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """``cov`` with the rows and columns of infinite variance replaced by :data:`UNPINNED_SD`
    (uncorrelated), which a Cholesky factor can take."""
    bad = ~np.isfinite(np.diag(cov))
    if not bad.any():
        return cov
    out = np.where(bad[:, None] | bad[None, :], 0.0, cov)
    out[bad, bad] = (UNPINNED_SD * np.maximum(np.abs(theta[bad]), 1.0)) ** 2
    return out
