"""The likelihood of a table under a noise model, and the jitted log-probability emcee evaluates
for all walkers at once (the noise models are those of :mod:`brdf_fit.uncertainty`).

The model values are :func:`brdf_fit.fitting.model_values` and, for the default ``loss`` model,
the residuals :func:`brdf_fit.fitting.loss_residuals`: the functions the least-squares fit
evaluates, so that the likelihood's mode is the fit's optimum. The model parameters enter through
the curvature adjustment ``theta_hat + C (theta - theta_hat)`` of
:mod:`brdf_fit.uncertainty` (``C`` the identity for the measurement-noise models).

Samples enter the likelihood with their table weight as an exponent: weight 0 leaves a sample out
(a selection), weight 1 is the ordinary likelihood; other weights give a tempered ("power")
likelihood whose credible intervals are no longer calibrated. Samples with a direction at or below
the horizon, and for the two log models samples with ``y <= 0`` (a log-normal model cannot produce
them), are left out and counted in :attr:`LogPosterior.excluded`.

The log-likelihood is a normalised density of the data (including ``-sum ln y`` for the log
models), so values can be compared between model variants on the same data.

References
----------
- Foreman-Mackey, D. et al. 2013. "emcee: The MCMC Hammer". PASP 125(925) (``vectorize=True``:
  the log-probability receives all walkers of a half-ensemble at once).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import JitWithFallback
from brdf_fit._errors import BRDFFitError
from brdf_fit.fitting import Geometry, ModelSpec, geometry_terms, loss_residuals, model_values, prepare_table
from brdf_fit.uncertainty._distributions import Prior
from brdf_fit.uncertainty._noise import NoiseModel
from brdf_fit.uncertainty._space import SamplingSpace

__all__ = ["LikelihoodData", "LikelihoodTerms", "LogPosterior", "prepare_likelihood"]

_LOG_2PI = math.log(2.0 * math.pi)


class LikelihoodData(eqx.Module):
    """The arrays of one problem (a pytree argument, so one compilation serves equal shapes)."""

    geom: Geometry
    #: ln y (log models) or y (gaussian, loss), (N, C); arbitrary but finite where ``w == 0``
    y_term: jax.Array
    #: 1 / s_i (N, C); 0 where ``w == 0``
    inv_s: jax.Array
    #: likelihood weights (N, C), 0 for samples left out
    w: jax.Array
    #: sum of w per channel (C,)
    w_c: jax.Array
    #: parameter-free part of the log-likelihood
    const: jax.Array
    #: values of the held model parameters (P,)
    theta_fixed: jax.Array
    #: the noise scale per channel when it is not sampled (C,)
    scale_fixed: jax.Array
    #: numbers of the built-in prior families, one row per sampled parameter (ndim, 2)
    prior_params: jax.Array
    #: the curvature adjustment: the model sees ``adjust_offset + adjust @ theta`` (P,) and (P, P)
    adjust_offset: jax.Array
    adjust: jax.Array


_model_values = eqx.filter_jit(model_values)

#: Compiler options of the log-probability: no YNNPACK fusion. XLA's CPU backend (jaxlib 0.10)
#: hands the logarithm, square and sum over the samples to a YNNPACK kernel, which here is slower
#: than its own fused loop: 16 walkers x 1439 samples take 0.30 ms instead of 0.49 ms
#: (``scripts/bench_posterior.py``). Fits are not affected (measured: no gain), so the option is
#: set for this one function rather than globally. The MLIR fusion emitters are asked for by
#: name: this program runs millions of times per compilation (unlike the fit's,
#: :data:`brdf_fit._compiler.PROGRAM_OPTIONS`), and a process whose ``XLA_FLAGS`` turn them off
#: (the test suite's) still gets the program that was measured.
LOG_PROB_COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "", "xla_cpu_use_fusion_emitters": True}


@functools.lru_cache(maxsize=32)
def _compiled(
    n_channels: int,
    free: tuple[bool, ...],
    n_scales: int,
    prior_keys: tuple[Any, ...],
    kind: str,
    nu: float,
    fresnel: str,
    coated: bool,
    masked: bool = True,
    unit_weights: bool = False,
    loss: str = "log",
    linear: bool = False,
):
    """Jitted ``components(u (K, ndim), data) -> (log_prior_terms (K, ndim), log_jac (K,), log_lik (K,))``
    and ``total(u, data) -> log_prob (K,)``, their sum (emcee's calls).

    ``unit_weights``: every kept weight is 1 (no multiplication; ``masked`` is kept for the cache
    key only). Cached on everything static (built-in priors by family
    only: their numbers are data), so
    repeated posteriors of the same layout share the compiled code (jit then caches per shape of
    ``u`` and of the data).
    """
    space = SamplingSpace(
        channels=tuple(str(i) for i in range(n_channels)),
        free=np.asarray(free),
        theta_fixed=np.zeros(len(free)),
        scale_names=tuple(f"s{i}" for i in range(n_scales)),
        fresnel=fresnel,
        coated=coated,
        linear=linear,
    )
    half_nu1 = 0.5 * (nu + 1.0)
    spec = ModelSpec(n_channels=n_channels, fresnel=fresnel, coated=coated, loss=loss)
    # any point of the domain of every Fresnel form with f > 0: m 0.5, n 1.5, kd, ks (and k) 0.1
    safe_theta = jnp.full(space.size, 0.1).at[0].set(0.5).at[1].set(1.5)

    def log_lik_one(theta: jax.Array, scale: jax.Array, d: LikelihoodData) -> jax.Array:
        theta = d.adjust_offset + d.adjust @ theta  # the curvature adjustment
        # The model is smooth and finite at an adjusted kd, ks < 0, n < 1 or a conductor's k < 0
        # (the log residual clamps f cos > -1; Fresnel at n < 1 is internal reflection, the
        # conductor's depends on k^2 alone), which the walkers' theta
        # never reach: no cut there, which the sampler would see as a hard wall in a rotated
        # direction. m <= 0 or n <= 0 have no model (D divides by m^2): likelihood 0, with the
        # double where keeping the model and its gradient finite.
        inside = (theta[0] > 0) & (theta[1] > 0)
        theta = jnp.where(inside, theta, safe_theta.astype(theta.dtype))
        f = model_values(spec, theta, d.geom)  # (N, C), the fit's model
        if kind == "loss":
            r = loss_residuals(loss, f, d.y_term, d.geom.cos_i)  # the fit's residuals
        elif kind == "gaussian":
            r = d.y_term - f
        else:
            # double where: ln f only on kept values (elsewhere ln 1 = 0 = y_term, and inv_s = 0,
            # so left-out values add exactly 0); a kept f = 0, which the model cannot produce
            # under multiplicative noise, gives r = inf and the likelihood 0, as it should.
            # (The where also makes XLA's loop twice as fast as a bare log here.)
            r = d.y_term - jnp.log(jnp.where(d.w > 0, f, 1.0))
        z = r * (d.inv_s / scale)
        q = jnp.log1p(z * z / nu) if kind == "student-t" else z * z
        core = jnp.sum(q) if unit_weights else jnp.sum(d.w * q)
        core = -half_nu1 * core if kind == "student-t" else -0.5 * core
        return jnp.where(inside, core - jnp.sum(d.w_c * jnp.log(scale)) + d.const, -jnp.inf)

    def components(u: jax.Array, d: LikelihoodData):
        values = space.constrained(u)  # (K, ndim)
        terms = jnp.stack(
            [
                key.family_log_density(values[:, k], d.prior_params[k, 0], d.prior_params[k, 1])
                if isinstance(key, type)
                else key.log_density(values[:, k])
                for k, key in enumerate(prior_keys)
            ],
            axis=-1,
        )
        log_jac = space.log_det_jacobian(u)
        theta = space.theta(u, d.theta_fixed)
        if n_scales:
            scales = space.scales(u)
            scales = jnp.broadcast_to(scales, (u.shape[0], n_channels)) if n_scales == 1 else scales
        else:
            scales = jnp.broadcast_to(d.scale_fixed, (u.shape[0], n_channels))
        ll = jax.vmap(log_lik_one, in_axes=(0, 0, None))(theta, scales, d)
        return terms, log_jac, ll

    def total(u: jax.Array, d: LikelihoodData) -> jax.Array:
        terms, log_jac, ll = components(u, d)
        return jnp.sum(terms, axis=-1) + log_jac + ll

    # emcee's calls get the sum alone: one array back from the device instead of three
    return JitWithFallback(components, LOG_PROB_COMPILER_OPTIONS), JitWithFallback(
        total, LOG_PROB_COMPILER_OPTIONS
    )


@dataclass(frozen=True, eq=False)
class LikelihoodTerms:
    """The table prepared for one noise model (NumPy arrays; see :func:`prepare_likelihood`).

    ``keep`` (N, C) marks the values in the likelihood; ``w`` their weights (0 elsewhere);
    ``inv_s`` ``1 / s_i``; ``y_term`` ``ln y`` or ``y``; ``const`` the parameter-free part.
    """

    wi: np.ndarray
    wo: np.ndarray
    y: np.ndarray
    channels: tuple[str, ...]
    noise: NoiseModel
    keep: np.ndarray
    w: np.ndarray
    inv_s: np.ndarray
    y_term: np.ndarray
    const: float
    excluded: dict[str, int]

    def residuals(self, f: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """The likelihood's residuals at scale 1 (N, C) for model values ``f``, 0 where not kept.

        ``loss``: the fit's loss residuals; ``gaussian``: ``(y - f) / s_i``; log models:
        ``(ln y - ln f) / s_i`` (where ``f > 0``). ``rows``: the rows ``f`` belongs to.
        """
        f = np.asarray(f, dtype=float)
        sel = slice(None) if rows is None else rows
        y, keep, inv_s = self.y[sel], self.keep[sel], self.inv_s[sel]
        if self.noise.kind == "loss":
            cos_i = np.asarray(self.wi, float)[sel, 2]
            with jax.enable_x64(True):
                r = np.asarray(loss_residuals(self.noise.loss, jnp.asarray(f), jnp.asarray(y), cos_i))
        elif self.noise.log_space:
            keep = keep & (f > 0)
            r = np.log(np.where(keep, y, 1.0)) - np.log(np.where(keep, f, 1.0))
        else:
            r = y - f
        return np.where(keep, r * inv_s, 0.0)

    def scale_estimate(self, f: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Maximum-likelihood noise scale(s) for model values ``f`` (N, C): one, or one per channel.

        ``sqrt(sum w z^2 / sum w)`` with ``z`` the standardised residual at scale 1 (for Student-t
        the same value, a start only: the likelihood itself decides). ``rows``: the rows of the
        table ``f`` belongs to (all by default).
        """
        f = np.asarray(f, dtype=float)
        sel = slice(None) if rows is None else rows
        keep = self.keep[sel] & (f > 0) if self.noise.log_space else self.keep[sel]
        z2 = self.residuals(f, rows) ** 2
        w = np.where(keep, self.w[sel], 0.0)
        if self.noise.per_channel:
            return np.sqrt(np.sum(w * z2, axis=0) / np.maximum(w.sum(axis=0), 1e-300) + 1e-300)
        return np.atleast_1d(np.sqrt(np.sum(w * z2) / max(float(np.sum(w)), 1e-300) + 1e-300))


def prepare_likelihood(table: Any, noise: NoiseModel) -> LikelihoodTerms:
    """Validate the table and precompute the likelihood's arrays for a resolved noise model."""
    wi, wo, y, w, channels = prepare_table(table)
    sigma = getattr(table, "sigma", None) if noise.use_table_sigma and noise.measurement else None
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    keep = (w > 0) & valid[:, None]
    nonpositive = keep & (y <= 0) if noise.log_space else np.zeros_like(keep)
    keep &= ~nonpositive
    excluded = {
        "below_horizon": int(np.sum(~valid)),
        "zero_weight": int(np.sum(w <= 0)),
        "nonpositive_values": int(np.sum(nonpositive)),
        "used_values": int(np.sum(keep)),
    }
    if not keep.any():
        raise BRDFFitError(
            "posterior: no value is left for the likelihood (every one is at a direction below the horizon, "
            "has weight 0"
            + (", or is <= 0, which multiplicative noise cannot produce" if noise.log_space else "")
            + ")"
        )
    w = np.where(keep, w, 0.0)
    if sigma is not None:
        s = np.asarray(sigma, dtype=float)
        if noise.log_space:
            s = s / np.where(keep, y, 1.0)  # sd of ln y to first order; y > 0 where kept
    else:
        s = np.ones_like(y)
    inv_s = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    y_term = np.log(np.where(keep, y, 1.0)) if noise.log_space else np.where(keep, y, 0.0)
    if noise.kind == "student-t":
        nu = float(noise.nu)
        c0 = math.lgamma(0.5 * (nu + 1)) - math.lgamma(0.5 * nu) - 0.5 * math.log(nu * math.pi)
    else:
        c0 = -0.5 * _LOG_2PI
    const = float(np.sum(w * (c0 + np.log(np.where(keep, inv_s, 1.0)))))
    if noise.log_space:
        const -= float(np.sum(w * y_term))  # a density of y, not of ln y
    return LikelihoodTerms(
        wi=wi,
        wo=wo,
        y=y,
        channels=tuple(channels),
        noise=noise,
        keep=keep,
        w=w,
        inv_s=inv_s,
        y_term=y_term,
        const=const,
        excluded=excluded,
    )


class LogPosterior:
    """``log p(u | data)`` on the sampling space, for a batch of walkers, in float64.

    Calling it with a NumPy array ``u`` of shape (K, ndim) returns K log-probabilities (what
    emcee's ``vectorize=True`` expects); NaN is returned as ``-inf`` and counted in
    :attr:`nan_count` (the initial state is checked for NaN before sampling starts).

    Parameters
    ----------
    terms : LikelihoodTerms
        The table prepared by :func:`prepare_likelihood`.
    space : SamplingSpace
    priors : list of Prior
        One per sampled name (``space.names``), already resolved.
    adjustment : (offset (P,), C (P, P)), optional
        The curvature adjustment of :mod:`~brdf_fit.uncertainty._adjustment`: the model is evaluated
        at ``offset + C theta`` (default: none, ``theta`` itself).
    """

    def __init__(
        self,
        terms: LikelihoodTerms,
        space: SamplingSpace,
        priors: list[Prior],
        adjustment: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        if len(priors) != space.ndim:
            raise ValueError(f"LogPosterior: {len(priors)} priors for {space.ndim} sampled parameters")
        if tuple(terms.channels) != tuple(space.channels):
            raise ValueError(f"LogPosterior: channels {terms.channels} differ from {space.channels}")
        self.terms = terms
        self.space = space
        self.priors = list(priors)
        self.noise = noise = terms.noise
        self.excluded = dict(terms.excluded)
        self.nan_count = 0
        self.n_calls = 0
        self.n_evaluations = 0
        keys, prior_params = [], []
        for p in self.priors:
            fam = p.family()
            keys.append(p if fam is None else fam[0])
            nums = [] if fam is None else list(fam[1])
            prior_params.append([*nums, 0.0, 0.0][:2])
        # only the rows with a value in the likelihood (no direction below the horizon is left)
        self.rows = rows = np.flatnonzero(terms.keep.any(axis=1))
        keep, w = terms.keep[rows], terms.w[rows]
        masked = not bool(keep.all())
        unit_weights = bool(np.all(w[keep] == 1.0))
        p = space.size
        offset, adjust = (np.zeros(p), np.eye(p)) if adjustment is None else adjustment
        self.adjustment = (np.asarray(offset, float), np.asarray(adjust, float))
        with jax.enable_x64(True):
            f64 = jnp.float64
            scale_fixed = np.full(space.n_channels, 1.0 if noise.sampled else float(noise.scale))
            self.data = LikelihoodData(
                geom=geometry_terms(jnp.asarray(terms.wi[rows], f64), jnp.asarray(terms.wo[rows], f64)),
                y_term=jnp.asarray(terms.y_term[rows], f64),
                inv_s=jnp.asarray(terms.inv_s[rows], f64),
                w=jnp.asarray(w, f64),
                w_c=jnp.asarray(terms.w.sum(axis=0), f64),
                const=jnp.asarray(terms.const, f64),
                theta_fixed=jnp.asarray(space.theta_fixed, f64),
                scale_fixed=jnp.asarray(scale_fixed, f64),
                prior_params=jnp.asarray(prior_params, f64).reshape(space.ndim, 2),
                adjust_offset=jnp.asarray(self.adjustment[0], f64),
                adjust=jnp.asarray(self.adjustment[1], f64),
            )
        self._fn, self._total = _compiled(
            space.n_channels,
            tuple(bool(x) for x in space.free),
            len(space.scale_names),
            tuple(keys),
            noise.kind,
            float(noise.nu),
            space.fresnel,
            space.coated,
            masked,
            unit_weights,
            noise.loss,
            space.linear,
        )
        self.spec = ModelSpec(
            n_channels=space.n_channels, fresnel=space.fresnel, coated=space.coated, loss=noise.loss
        )

    @property
    def ndim(self) -> int:
        return self.space.ndim

    @property
    def jax_log_prob(self) -> Any:
        """The traceable ``log_prob(u (K, ndim), data) -> (K,)`` that :meth:`__call__` jits (NaN
        included), with :attr:`data` its second argument: for samplers that fuse it into a step."""
        return self._total.fn

    def components(self, u: np.ndarray, chunk: int | None = None) -> dict[str, np.ndarray]:
        """``log_prior_terms`` (K, ndim), ``log_jacobian``, ``log_likelihood`` and ``log_prob`` (K,).

        ``chunk``: evaluate in batches of that many walkers (emcee's half-ensembles), so that no
        new batch shape is compiled.
        """
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        step = u.shape[0] if not chunk else int(chunk)
        parts = []
        with jax.enable_x64(True):
            for i in range(0, u.shape[0], step):
                parts.append([np.asarray(x) for x in self._fn(u[i : i + step], self.data)])
        terms, log_jac, ll = (np.concatenate([p[k] for p in parts]) for k in range(3))
        log_prior = terms.sum(axis=-1)
        with np.errstate(invalid="ignore"):
            total = log_prior + log_jac + ll
        lp = np.where(np.isnan(total), np.nan, np.where(np.isfinite(log_prior), total, -np.inf))
        return {"log_prior_terms": terms, "log_jacobian": log_jac, "log_likelihood": ll, "log_prob": lp}

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        with jax.enable_x64(True):
            lp = np.asarray(self._total(u, self.data))
        self.n_calls += 1
        self.n_evaluations += u.shape[0]
        bad = np.isnan(lp)
        if bad.any():
            self.nan_count += int(bad.sum())
            lp = np.where(bad, -np.inf, lp)
        return lp

    def log_density_constrained(self, values: np.ndarray) -> np.ndarray:
        """``log p(values | data)`` in the parameters' own units (no Jacobian), batched (K, ndim)."""
        values = np.atleast_2d(np.asarray(values, dtype=float))
        c = self.components(self.space.unconstrained(values))
        return c["log_prior_terms"].sum(axis=-1) + c["log_likelihood"]

    def model_values(self, theta: np.ndarray) -> np.ndarray:
        """Model values (rows, C) in 1/sr at the full model vector ``theta`` (P,), for :attr:`rows`
        (the model's own ``theta``, without the curvature adjustment)."""
        with jax.enable_x64(True):
            return np.asarray(_model_values(self.spec, jnp.asarray(theta, jnp.float64), self.data.geom))

    def scale_estimate(self, theta: np.ndarray) -> np.ndarray:
        """Maximum-likelihood noise scale(s) at the full model vector ``theta`` (P,)."""
        return self.terms.scale_estimate(self.model_values(theta), self.rows)
