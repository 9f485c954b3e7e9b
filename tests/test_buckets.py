"""Table sizes in buckets (brdf_fit.fitting._buckets): a table runs in the program of its bucket,
padded with rows that weigh nothing, and gets the answer it gets in a program of its own size."""

from __future__ import annotations

import numpy as np
import pytest
from references import reference_model

import brdf_fit as bf
from brdf_fit.fitting import _fit
from brdf_fit.fitting._buckets import MIN_BUCKET, bucket_size, bucketed, pad_samples
from data_loaders import synthetic


def test_a_bucket_holds_its_table_with_at_most_a_quarter_more_rows():
    sizes = set()
    for n in [*range(1, 5000), 8192, 16385, 100_000, 1_440_000]:
        size = bucket_size(n)
        assert n <= size <= max(1.25 * n, MIN_BUCKET), n
        assert bucket_size(size) == size  # a bucket's size is its own bucket
        sizes.add(size)
    # few programs: four sizes per octave above MIN_BUCKET
    assert len({s for s in sizes if s <= 4096}) == 1 + 4 * 4


def test_the_relative_loss_and_the_other_solvers_are_not_bucketed():
    assert bucketed("lm", "log") and bucketed("lm", "l2")
    assert not bucketed("lm", "relative")
    assert not bucketed("optx-lm", "log") and not bucketed("scipy-lm", "log")


def test_pad_rows_are_below_the_horizon_with_no_weight():
    wi, wo = synthetic.random_pairs(5, seed=1)
    y, w = np.ones((2, 5, 3)), np.ones((2, 5, 3))
    wi_p, wo_p, y_p, w_p = pad_samples(8, wi, wo, y, w)
    assert wi_p.shape == wo_p.shape == (8, 3) and y_p.shape == w_p.shape == (2, 8, 3)
    np.testing.assert_array_equal(wi_p[:5], wi)
    assert np.all(wi_p[5:, 2] < 0) and np.all(wo_p[5:, 2] < 0)
    assert np.all(y_p[:, 5:] == 0) and np.all(w_p[:, 5:] == 0)
    with pytest.raises(ValueError, match="do not fit"):
        pad_samples(4, wi, wo, y, w)


def test_a_fit_in_its_bucket_is_the_fit_in_a_program_of_its_own_size(monkeypatch):
    """60 samples of three channels with noise and zero-weight rows, in the program of 256 and in
    one of 60: the same status, warnings and parameters (to 1e-10), metrics, standard errors and
    covariance."""
    channels = 3
    wi, wo = synthetic.random_pairs(60, seed=7)
    truth = np.array([0.25, 1.6, *np.linspace(0.2, 0.4, channels), *np.linspace(0.5, 0.7, channels)])
    table = synthetic.measure(
        reference_model(truth, channels), wi, wo, list("RGB"[:channels]), noise={"lognormal": 0.03}, seed=2
    )
    weights = np.ones((60, channels))
    weights[::9] = 0.0
    padded = bf.fit(table, weights=weights)
    monkeypatch.setattr(_fit, "bucketed", lambda solver, loss: False)
    alone = bf.fit(table, weights=weights)
    assert padded.status == alone.status == "converged"
    assert padded.warning_codes == alone.warning_codes
    assert padded.covariance_kind == alone.covariance_kind
    np.testing.assert_allclose(padded.theta, alone.theta, rtol=1e-10)
    assert padded.cost == pytest.approx(alone.cost, rel=1e-12)
    for key, value in alone.metrics.items():
        assert padded.metrics[key] == pytest.approx(value, rel=1e-12), key
    np.testing.assert_allclose(padded.stderr_vector, alone.stderr_vector, rtol=1e-9)
    np.testing.assert_allclose(padded.covariance, alone.covariance, rtol=1e-8, atol=1e-14)
    assert padded.residuals.shape == alone.residuals.shape == (60, channels)
    np.testing.assert_allclose(padded.residuals, alone.residuals, rtol=1e-8, atol=1e-14)
    assert padded.n_samples == 60
