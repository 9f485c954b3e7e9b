"""The vectorised differential-evolution move samples its target: a correlated Gaussian whose mean
and covariance are known, against emcee's own DEMove on the same target."""

from __future__ import annotations

import emcee
import numpy as np
import pytest

from brdf_fit.posterior.moves import DifferentialEvolution

MEAN = np.array([1.0, -2.0, 0.5])
COV = np.array([[1.0, 0.8, 0.1], [0.8, 2.0, -0.3], [0.1, -0.3, 0.5]])
PREC = np.linalg.inv(COV)


def log_prob(x: np.ndarray) -> np.ndarray:
    d = x - MEAN
    return -0.5 * np.einsum("ki,ij,kj->k", d, PREC, d)


@pytest.mark.parametrize("move", [DifferentialEvolution(), emcee.moves.DEMove()], ids=["vectorised", "emcee"])
def test_differential_evolution_samples_a_correlated_gaussian(move):
    rng = np.random.default_rng(1)
    nwalkers, nsteps = 32, 6000
    sampler = emcee.EnsembleSampler(nwalkers, 3, log_prob, vectorize=True, moves=move)
    sampler.random_state = np.random.RandomState(2).get_state()
    sampler.run_mcmc(MEAN + 0.1 * rng.standard_normal((nwalkers, 3)), nsteps)
    x = sampler.get_chain(discard=500, flat=True)
    tau = float(np.max(sampler.get_autocorr_time(discard=500, quiet=True)))
    n_eff = x.shape[0] / tau
    sd = np.sqrt(np.diag(COV))
    # means within 5 Monte Carlo standard errors, covariances within 10 %
    assert np.all(np.abs(x.mean(axis=0) - MEAN) < 5 * sd / np.sqrt(n_eff))
    np.testing.assert_allclose(np.cov(x, rowvar=False), COV, atol=0.1 * np.max(np.abs(COV)))
    assert 0.2 < np.mean(sampler.acceptance_fraction) < 0.5
    assert tau < 30  # a Gaussian: DE decorrelates in a few dozen steps


def test_vectorised_move_draws_distinct_pairs():
    move = DifferentialEvolution()
    move.setup(np.zeros((10, 3)))
    rng = np.random.RandomState(0)
    c = [np.arange(5.0)[:, None] * np.ones((1, 3))]
    q, factors = move.get_proposal(np.zeros((4000, 3)), c, rng)
    assert np.all(factors == 0)
    diffs = q[:, 0] / move.g0  # x_b - x_a with gamma ~ g0: never 0, and every ordered pair occurs
    assert np.all(np.abs(diffs) > 0.5)
    assert set(np.round(diffs).astype(int)) == {-4, -3, -2, -1, 1, 2, 3, 4}
