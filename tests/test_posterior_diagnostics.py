"""Chain diagnostics against chains with known autocorrelation: AR(1) processes.

An AR(1) chain ``x_t = phi x_(t-1) + sqrt(1 - phi^2) e_t`` has integrated autocorrelation time
``tau = (1 + phi) / (1 - phi)`` (Sokal 1997) and unit variance, so the effective sample size of W
walkers over T steps is about ``W T / tau``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from references import ar1

from brdf_fit.uncertainty import chain_diagnostics, summarize

NAMES = ["a", "b"]


def test_tau_burn_in_thinning_and_ess_match_the_ar1_process():
    phi = 0.9
    tau_true = (1 + phi) / (1 - phi)  # 19 steps
    steps, walkers = 6000, 32
    chain = ar1(phi, steps, walkers, 2)
    d = chain_diagnostics(chain, np.full(walkers, 0.4 * steps), NAMES, sampling_time=2.0)
    np.testing.assert_allclose(d.tau, tau_true, rtol=0.15)
    assert 2 * tau_true * 0.8 <= d.burn_in <= 2 * tau_true * 1.25
    assert d.thin == math.floor(0.5 * np.min(d.tau))
    ess_true = walkers * (steps - d.burn_in) / tau_true
    np.testing.assert_allclose(d.ess_bulk, ess_true, rtol=0.25)
    assert np.all(d.rhat < 1.01)
    assert d.n_samples == len(range(d.burn_in, steps, d.thin)) * walkers
    assert d.ess_per_second == pytest.approx(np.min(d.ess_bulk) / 2.0)
    assert "chain_too_short" not in d.warning_codes and "rhat_high" not in d.warning_codes
    assert d.tau_reliable


def test_short_chain_warns_with_the_steps_needed():
    phi = 0.98  # tau = 99 steps
    d = chain_diagnostics(ar1(phi, 400, 16, 2), np.full(16, 200.0), NAMES)
    w = {x.code: x.message for x in d.warnings}
    assert "chain_too_short" in w
    need = int(w["chain_too_short"].split("Run at least ")[1].split()[0])
    # a short chain underestimates tau (here about 30 for the true 99), so the advice is a lower bound
    assert need > 400 and need >= 50 * np.nanmax(d.tau) - 100
    assert not d.tau_reliable
    assert d.burn_in <= 200  # capped at half the chain


def test_walkers_that_disagree_raise_rhat_and_stuck_walkers_are_named():
    chain = ar1(0.5, 2000, 16, 2)
    chain[:, :8, 0] += 1.0  # half of the walkers sit one sd higher in "a"
    accepted = np.full(16, 800.0)
    accepted[5] = 10.0
    d = chain_diagnostics(chain, accepted, NAMES)
    assert d.rhat[0] > 1.05 and d.rhat[1] < 1.01
    codes = d.warning_codes
    assert "rhat_high" in codes and "stuck_walkers" in codes
    assert "walkers 5" in next(w.message for w in d.warnings if w.code == "stuck_walkers")


def test_summary_of_gaussian_samples():
    rng = np.random.default_rng(1)
    cov = np.array([[1.0, 0.6], [0.6, 2.0]])
    s = rng.multivariate_normal([0.5, -1.0], cov, size=200_000)
    out = summarize(s, NAMES)
    np.testing.assert_allclose(out.mean, [0.5, -1.0], atol=0.01)
    np.testing.assert_allclose(out.sd, np.sqrt(np.diag(cov)), rtol=0.01)
    np.testing.assert_allclose(out.quantiles[:, 0], 0.5 + np.array([-1.6448536, 0.0, 1.6448536]), atol=0.02)
    assert out.corr("a", "b") == pytest.approx(0.6 / math.sqrt(2.0), abs=0.01)


@pytest.mark.parametrize("steps", [2, 3, 17, 64, 1000, 1537])
def test_integrated_time_is_emceees_estimator(steps):
    """The vectorised tau against ``emcee.autocorr.integrated_time`` itself (c = 5, no tolerance):
    AR(1) parameters of three correlations, chains of any length (powers of two or not), down to
    those too short to have an autocorrelation time."""
    from emcee.autocorr import integrated_time as emcee_time

    from brdf_fit.uncertainty._convergence import integrated_time

    rng = np.random.default_rng(steps)
    chain = np.concatenate([ar1(phi, steps, 12, 1, rng=rng) for phi in (0.0, 0.7, 0.97)], axis=2)
    chain *= np.array([1.0, 1e-3, 40.0])  # scale-free: the units of the parameters do not matter
    with np.errstate(invalid="ignore", divide="ignore"):
        want = emcee_time(chain, c=5, tol=0, quiet=True)
    # a chain too short for any autocorrelation gives emcee's tau <= 0, which is no time: NaN
    want = np.where(np.isfinite(want) & (want > 0), want, np.nan)
    np.testing.assert_allclose(integrated_time(chain), want, rtol=1e-10)


def test_integrated_time_of_a_parameter_that_never_moves_is_nan():
    from brdf_fit.uncertainty._convergence import integrated_time

    chain = ar1(0.5, 300, 8, 3)
    chain[:, :, 1] = 2.5  # a constant
    chain[:, 3, 2] = chain[0, 3, 2]  # one walker of parameter 2 stuck from the start
    tau = integrated_time(chain)
    assert np.isfinite(tau[0]) and np.isnan(tau[1]) and np.isnan(tau[2])
