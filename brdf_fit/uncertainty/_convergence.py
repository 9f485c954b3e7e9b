"""MCMC diagnostics: acceptance, autocorrelation time, ESS, split R-hat, burn-in and thinning.

- **Acceptance fraction** per walker (emcee): its moves accept about 0.2 to 0.5 of their
  proposals on well-behaved posteriors; a walker far below the others is stuck.
- **Integrated autocorrelation time** ``tau`` per parameter (the estimator of
  ``emcee.autocorr.integrated_time``, Goodman & Weare 2010; Sokal's automatic window ``c = 5``).
  Its estimate is trusted only when the chain is longer than :data:`TAU_FACTOR` ``= 50`` times
  ``tau`` (emcee's default ``tol``); otherwise the warning ``chain_too_short`` says how many steps are needed.
- **Burn-in** ``= ceil(BURN_IN_TAUS * max tau)`` steps and **thinning** ``= max(1,
  floor(THIN_TAUS * min tau))``, the rule of the emcee documentation ("Autocorrelation analysis").
  The burn-in is capped at half of the chain (then ``chain_too_short`` fires anyway).
- **Effective sample size** (bulk and tail) and rank-normalised **split R-hat** (Vehtari et al.
  2021, computed as ArviZ does by :mod:`~brdf_fit.uncertainty._ess`), with each walker as one
  chain, on the chain after burn-in (unthinned). Walkers
  of an ensemble are not independent chains, so R-hat is a check of mixing between walkers; the
  limits are Vehtari's (R-hat < 1.01, ESS > 400).

References
----------
- Goodman, J. & Weare, J. 2010. "Ensemble samplers with affine invariance". CAMCoS 5(1).
- Foreman-Mackey, D. et al. 2013. "emcee: The MCMC Hammer". PASP 125(925); emcee docs,
  "Autocorrelation analysis & convergence".
- Vehtari, A., Gelman, A., Simpson, D., Carpenter, B. & Bürkner, P.-C. 2021. "Rank-normalization,
  folding, and localization: An improved R-hat for assessing convergence of MCMC". Bayesian
  Analysis 16(2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from brdf_fit.fitting import FitWarning
from brdf_fit.uncertainty._ess import ess_rhat

__all__ = [
    "BURN_IN_TAUS",
    "ESS_MIN",
    "RHAT_MAX",
    "TAU_FACTOR",
    "THIN_TAUS",
    "WINDOW_C",
    "ChainDiagnostics",
    "chain_diagnostics",
    "integrated_time",
]

TAU_FACTOR = 50.0
BURN_IN_TAUS = 2.0
THIN_TAUS = 0.5
RHAT_MAX = 1.01
ESS_MIN = 400.0
#: Mean acceptance below which the sampler is reported as hardly moving.
ACCEPTANCE_LOW = 0.15


#: Sokal's window constant ``c``: the window is the first lag ``M`` with ``M >= c tau(M)``.
WINDOW_C = 5.0


def integrated_time(chain: np.ndarray) -> np.ndarray:
    """``tau`` per parameter of a chain (n_steps, n_walkers, ndim), in steps, without tolerance check.

    The estimator of ``emcee.autocorr.integrated_time`` (Foreman-Mackey et al. 2013; Goodman &
    Weare 2010, sec. 3): each walker's normalised autocorrelation function by FFT (zero-padded to
    at least ``2 n - 1``, so that it is not circular), averaged over the walkers,
    ``tau(M) = 2 sum_{t <= M} rho(t) - 1``, read at Sokal's automatic window (the first ``M >= c
    tau(M)``, :data:`WINDOW_C`; the last lag where there is none). Written over all walkers and
    parameters at once with real FFTs; the transform being linear, each walker's power spectrum
    is divided by its lag-0 sum (``sum x^2``) and averaged over the walkers before the one
    inverse per parameter. ``tests/test_posterior_diagnostics.py`` compares it with emcee's.
    """
    from scipy import fft

    x = np.asarray(chain, dtype=float)
    n = x.shape[0]
    if n < 2:
        return np.full(x.shape[-1], np.nan)
    # a length of small prime factors >= 2 n - 1 (emcee pads to twice the next power of two:
    # the same values, on up to 1.5 times as many points)
    size = fft.next_fast_len(2 * n - 1, real=True)
    series = np.moveaxis(x, 0, -1)  # (n_walkers, ndim, n_steps)
    centred = series - series.mean(axis=-1, keepdims=True)
    f = fft.rfft(centred, n=size, axis=-1)
    # a walker that never moves has no autocorrelation function: NaN, and so is its parameter's tau
    # (its centred values are 0 only up to the rounding of its mean, which would divide 0 by 0)
    still = np.ptp(series, axis=-1) == 0
    lag0 = np.where(still, np.nan, np.sum(centred * centred, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        power = np.mean((f.real**2 + f.imag**2) / lag0[..., None], axis=0)  # (ndim, size // 2 + 1)
        rho = fft.irfft(power, n=size, axis=-1)[..., :n]  # (ndim, n_steps)
        taus = 2.0 * np.cumsum(rho, axis=-1) - 1.0
        inside = np.arange(n) < WINDOW_C * taus
    window = np.where(inside.any(axis=-1), np.argmin(inside, axis=-1), n - 1)
    tau = taus[np.arange(taus.shape[0]), window]
    # a parameter that never moves (all proposals rejected, or a constant) has no defined tau
    return np.where(np.isfinite(tau) & (tau > 0), tau, np.nan)


@dataclass(frozen=True)
class ChainDiagnostics:
    """What the chain says about its own reliability (see the module docstring)."""

    names: tuple[str, ...]
    nsteps: int
    nwalkers: int
    acceptance_fraction: np.ndarray
    tau: np.ndarray
    burn_in: int
    thin: int
    ess_bulk: np.ndarray
    ess_tail: np.ndarray
    rhat: np.ndarray
    n_samples: int
    sampling_time: float
    nan_count: int = 0
    warnings: tuple[FitWarning, ...] = field(default_factory=tuple)

    @property
    def tau_reliable(self) -> bool:
        t = np.nanmax(self.tau) if np.any(np.isfinite(self.tau)) else np.inf
        return bool(self.nsteps >= TAU_FACTOR * t)

    @property
    def ess_per_second(self) -> float:
        """Smallest bulk ESS over the parameters per second of sampling."""
        if not (self.sampling_time > 0) or not np.any(np.isfinite(self.ess_bulk)):
            return math.nan
        return float(np.nanmin(self.ess_bulk) / self.sampling_time)

    @property
    def warning_codes(self) -> tuple[str, ...]:
        return tuple(w.code for w in self.warnings)

    def table(self) -> str:
        acc = self.acceptance_fraction
        lines = [
            f"  {self.nwalkers} walkers x {self.nsteps} steps; burn-in {self.burn_in}, thin {self.thin} -> "
            f"{self.n_samples} samples; acceptance {np.mean(acc):.3f} (walkers "
            f"{np.min(acc):.3f}..{np.max(acc):.3f})",
            f"  {'parameter':<12}{'tau':>9}{'ESS bulk':>11}{'ESS tail':>11}{'R-hat':>9}",
        ]
        for i, n in enumerate(self.names):
            lines.append(
                f"  {n:<12}{self.tau[i]:>9.1f}{self.ess_bulk[i]:>11.0f}"
                f"{self.ess_tail[i]:>11.0f}{self.rhat[i]:>9.4f}"
            )
        if np.isfinite(self.ess_per_second):
            lines.append(
                f"  {self.ess_per_second:.1f} effective samples per second ({self.sampling_time:.2f} s "
                "sampling)"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        def vec(a: np.ndarray) -> dict[str, float | None]:
            return {n: (float(x) if np.isfinite(x) else None) for n, x in zip(self.names, a, strict=True)}

        return {
            "nsteps": int(self.nsteps),
            "nwalkers": int(self.nwalkers),
            "burn_in": int(self.burn_in),
            "thin": int(self.thin),
            "n_samples": int(self.n_samples),
            "acceptance_fraction": {
                "mean": float(np.mean(self.acceptance_fraction)),
                "min": float(np.min(self.acceptance_fraction)),
                "max": float(np.max(self.acceptance_fraction)),
            },
            "autocorrelation_time": vec(self.tau),
            "tau_reliable": self.tau_reliable,
            "ess_bulk": vec(self.ess_bulk),
            "ess_tail": vec(self.ess_tail),
            "rhat": vec(self.rhat),
            "sampling_time_s": round(float(self.sampling_time), 4),
            "ess_per_second": None if not np.isfinite(self.ess_per_second) else float(self.ess_per_second),
            "nan_log_prob": int(self.nan_count),
            "warnings": [w.to_dict() for w in self.warnings],
        }


def _ess_rhat(chain: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bulk ESS, tail ESS and rank-normalised split R-hat of (n_steps, n_walkers, ndim); each walker
    is a chain."""
    return ess_rhat(chain)


def chain_diagnostics(
    chain: np.ndarray,
    accepted: np.ndarray,
    names: list[str] | tuple[str, ...],
    *,
    sampling_time: float = math.nan,
    nan_count: int = 0,
    burn_in: int | None = None,
    thin: int | None = None,
) -> ChainDiagnostics:
    """Diagnostics of an ensemble chain.

    Parameters
    ----------
    chain : array (n_steps, n_walkers, ndim)
        Positions in the parameters' own units (as the summaries report them).
    accepted : array (n_walkers,)
        Number of accepted proposals per walker over the ``n_steps`` steps.
    burn_in, thin : int, optional
        Override the automatic choice.
    """
    chain = np.asarray(chain, dtype=float)
    nsteps, nwalkers, ndim = chain.shape
    acc = np.asarray(accepted, dtype=float) / max(nsteps, 1)
    tau_all = integrated_time(chain)
    tau_max = np.nanmax(tau_all) if np.any(np.isfinite(tau_all)) else np.nan
    if burn_in is None:
        burn_in = math.ceil(BURN_IN_TAUS * tau_max) if np.isfinite(tau_max) else nsteps // 2
        burn_in = min(burn_in, nsteps // 2)
    burn_in = int(np.clip(burn_in, 0, max(nsteps - 1, 0)))
    kept = chain[burn_in:]
    tau = integrated_time(kept) if kept.shape[0] >= 8 else tau_all
    if thin is None:
        tau_min = np.nanmin(tau) if np.any(np.isfinite(tau)) else 1.0
        thin = max(1, math.floor(THIN_TAUS * tau_min))
    thin = max(1, int(thin))
    ess_bulk, ess_tail, rhat = _ess_rhat(kept)
    n_samples = len(range(burn_in, nsteps, thin)) * nwalkers

    out: list[FitWarning] = []
    t_check = np.where(np.isfinite(tau), tau, tau_all)
    if np.any(np.isfinite(t_check)):
        k = int(np.nanargmax(t_check))
        t = float(t_check[k])
        if nsteps < TAU_FACTOR * t:
            need = int(math.ceil(TAU_FACTOR * t / 100.0) * 100)
            out.append(
                FitWarning(
                    "chain_too_short",
                    f"the chain has {nsteps} steps, fewer than {TAU_FACTOR:g} integrated autocorrelation "
                    f"times (tau = {t:.1f} steps for {names[k]}): tau, the burn-in and the posterior "
                    "summaries "
                    f"are not reliable yet. Run at least {need} steps (nsteps={need}, or --steps {need}; "
                    "continue a saved chain with backend_path=... and resume=True, or --resume)",
                )
            )
    else:
        out.append(FitWarning("chain_too_short", f"the chain ({nsteps} steps) is too short to estimate tau"))
    mean_acc = float(np.mean(acc)) if acc.size else math.nan
    if mean_acc < ACCEPTANCE_LOW:
        out.append(
            FitWarning(
                "low_acceptance",
                f"mean acceptance fraction {mean_acc:.3f} < {ACCEPTANCE_LOW}: the walkers hardly move; the "
                "posterior may be very narrow in some direction or multimodal. Check the trace plot",
            )
        )
    med = float(np.median(acc)) if acc.size else 0.0
    stuck = np.flatnonzero(acc < 0.2 * med) if med > ACCEPTANCE_LOW else np.zeros(0, int)
    if stuck.size:
        out.append(
            FitWarning(
                "stuck_walkers",
                f"{stuck.size} walker(s) accepted fewer than a fifth of the typical proposals (walkers "
                f"{', '.join(map(str, stuck[:8].tolist()))}{' ...' if stuck.size > 8 else ''}); they "
                "may sit in "
                "a separate mode or a corner of the prior. Look at the trace plot",
            )
        )
    bad_rhat = [names[i] for i in range(ndim) if np.isfinite(rhat[i]) and rhat[i] > RHAT_MAX]
    if bad_rhat:
        worst = float(np.nanmax(rhat))
        out.append(
            FitWarning(
                "rhat_high",
                f"split R-hat > {RHAT_MAX} for {', '.join(bad_rhat)} (up to {worst:.3f}): the walkers "
                "disagree; "
                "run longer",
            )
        )
    ess_min = np.nanmin(np.minimum(ess_bulk, ess_tail)) if np.any(np.isfinite(ess_bulk)) else np.nan
    if not (ess_min >= ESS_MIN):
        out.append(
            FitWarning(
                "ess_low",
                f"the smallest effective sample size is {ess_min:.0f} < {ESS_MIN:.0f}: the 5% and 95% "
                "quantiles are uncertain; run longer or with more walkers",
            )
        )
    if nan_count:
        out.append(
            FitWarning(
                "nan_log_prob",
                f"the log-probability was NaN at {nan_count} proposal(s), which were rejected (treated as "
                "-inf); the model or a prior is numerically unsafe somewhere in the prior's support",
            )
        )
    return ChainDiagnostics(
        names=tuple(names),
        nsteps=int(nsteps),
        nwalkers=int(nwalkers),
        acceptance_fraction=acc,
        tau=tau,
        burn_in=burn_in,
        thin=thin,
        ess_bulk=ess_bulk,
        ess_tail=ess_tail,
        rhat=rhat,
        n_samples=int(n_samples),
        sampling_time=float(sampling_time),
        nan_count=int(nan_count),
        warnings=tuple(out),
    )
