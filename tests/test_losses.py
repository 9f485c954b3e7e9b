"""The residual functions against their formulas, written again in NumPy, and their linearisation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf_fit.fitting._losses import (
    CAUCHY_SCALE,
    LOSSES,
    RELATIVE_FLOOR,
    cauchy_residuals,
    linear_weights,
    log_residuals,
    loss_residuals,
)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    n, c = 50, 3
    f = rng.lognormal(mean=-1.0, sigma=1.5, size=(n, c))
    y = f * rng.lognormal(sigma=0.1, size=(n, c))
    y[0, 0] = -0.01  # colour-converted measurements can be slightly negative
    cos_i = rng.uniform(0.05, 1.0, size=n)
    return f, y, cos_i


def reference(name, f, y, cos_i):
    c = cos_i[:, None]
    if name == "l2":
        return f - y
    if name == "cosine_l2":
        return (f - y) * c
    if name == "log":
        return np.log(1 + f * c) - np.log(1 + y * c)
    if name == "relative":
        delta = RELATIVE_FLOOR * np.mean(np.abs(y), axis=0)
        return (f - y) / (np.abs(y) + delta)
    if name == "cauchy":  # defined by its squares: c^2 ln(1 + l^2 / c^2), with the sign of l
        lr = np.log(1 + f * c) - np.log(1 + y * c)
        return np.sign(lr) * CAUCHY_SCALE * np.sqrt(np.log1p((lr / CAUCHY_SCALE) ** 2))
    raise AssertionError(name)


@pytest.mark.parametrize("name", LOSSES)
def test_residuals_match_the_formulas(name, data):
    f, y, cos_i = data
    got = np.asarray(loss_residuals(name, f, y, cos_i))
    np.testing.assert_allclose(got, reference(name, f, y, cos_i), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("name", LOSSES)
def test_weights_multiply_squared_residuals(name, data):
    f, y, cos_i = data
    w = np.linspace(0.0, 2.0, f.shape[0])[:, None] * np.ones_like(f)
    r = np.asarray(loss_residuals(name, f, y, cos_i, np.sqrt(w)))
    r0 = np.asarray(loss_residuals(name, f, y, cos_i))
    np.testing.assert_allclose(r * r, w * r0 * r0, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("name", LOSSES)
def test_linear_weights_are_the_derivative_at_the_data(name, data):
    _, y, cos_i = data
    y = np.abs(y)  # the derivative of the log at a negative value is not what the weight uses
    h = 1e-6 * np.maximum(y, 1e-3)
    fd = (
        np.asarray(loss_residuals(name, y + h, y, cos_i)) - np.asarray(loss_residuals(name, y - h, y, cos_i))
    ) / (2 * h)
    np.testing.assert_allclose(np.asarray(linear_weights(name, y, cos_i)), fd, rtol=1e-6)


@pytest.mark.parametrize("name", LOSSES)
def test_linear_weights_in_numpy_are_those_in_jax(name, data):
    """The host path (``xp=np``, after a fit) returns NumPy and the traced path's numbers, at
    negative values too (the log's weight of y = 0 there)."""
    _, y, cos_i = data
    y = np.concatenate([y, -np.abs(y[:3])])
    cos_i = np.concatenate([cos_i, cos_i[:3]])
    host = linear_weights(name, y, cos_i, xp=np)
    assert isinstance(host, np.ndarray) and host.shape == y.shape
    np.testing.assert_allclose(host, np.asarray(linear_weights(name, y, cos_i)), rtol=1e-14, atol=0)


@pytest.mark.parametrize("name", LOSSES)
def test_residuals_in_numpy_are_those_in_jax(name, data):
    """The host path (``xp=np``: the floor of the values <= 0 after a fit) is the formulas'
    reference and the traced path's numbers, weighted, at a model of 0, and where the Cauchy
    residual takes its series (a log residual near 0)."""
    f, y, cos_i = data
    w = np.linspace(0.0, 2.0, f.shape[0])[:, None] * np.ones_like(f)
    for model in (f, np.zeros_like(f), y * (1 + 1e-9)):
        host = loss_residuals(name, model, y, cos_i, np.sqrt(w), xp=np)
        assert isinstance(host, np.ndarray) and host.shape == y.shape
        np.testing.assert_allclose(host, np.sqrt(w) * reference(name, model, y, cos_i), rtol=1e-8, atol=1e-15)
        traced = np.asarray(loss_residuals(name, model, y, cos_i, np.sqrt(w)))
        # the two log1p of a log residual may round an ulp apart: atol a few ulp of ln(1 + x) ~ 1
        np.testing.assert_allclose(host, traced, rtol=1e-14, atol=1e-15)


def test_cauchy_is_the_log_residual_near_zero_and_bounded_beyond():
    lr = np.array([1e-9, 1e-4, CAUCHY_SCALE, 100 * CAUCHY_SCALE])
    # build data whose log residual is lr exactly: y = 0, f cos = exp(lr) - 1, cos = 1
    f = np.expm1(lr)[:, None]
    r = np.asarray(cauchy_residuals(f, np.zeros_like(f), np.ones(4)))[:, 0]
    assert r[0] == pytest.approx(lr[0], rel=1e-12)
    assert r[1] == pytest.approx(lr[1] * (1 - 0.25 * (lr[1] / CAUCHY_SCALE) ** 2), rel=1e-9)
    assert r[2] == pytest.approx(CAUCHY_SCALE * np.sqrt(np.log(2.0)), rel=1e-12)
    assert r[3] < 0.05 * lr[3]  # an outlier's pull is cut down


def test_cauchy_gradient_is_finite_and_one_at_zero_residual():
    g = jax.grad(lambda f: cauchy_residuals(f, jnp.asarray([[0.3]]), jnp.asarray([1.0]))[0, 0])(
        jnp.asarray([[0.3]])
    )
    d_log = 1.0 / (1.0 + 0.3)  # d/df ln(1 + f) at f = 0.3
    assert np.isfinite(float(g[0, 0])) and float(g[0, 0]) == pytest.approx(d_log, rel=1e-12)


def test_log_residual_is_finite_for_negative_values_and_n_dimensional_input():
    f = np.full((2, 5, 3), 0.2)
    y = np.full((2, 5, 3), -0.05)
    cos_i = np.full((2, 5), 0.5)
    r = np.asarray(log_residuals(f, y, cos_i))
    assert r.shape == (2, 5, 3) and np.all(np.isfinite(r))
    np.testing.assert_allclose(r, np.log(1.1) - np.log(1 - 0.025))


def test_nan_input_gives_nan_not_an_exception():
    r = np.asarray(log_residuals(np.array([[np.nan]]), np.array([[0.1]]), np.array([0.5])))
    assert np.isnan(r).all()


def test_unknown_loss_names_the_choices():
    with pytest.raises(ValueError, match="l2, cosine_l2, log, relative, cauchy"):
        loss_residuals("huber", np.ones((1, 1)), np.ones((1, 1)), np.ones(1))
