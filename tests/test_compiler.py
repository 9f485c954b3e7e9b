"""The fit programs' compiler options (:mod:`brdf_fit._compiler`): taken by this jaxlib, and the
same numbers as plain ``jax.jit``; an option a jaxlib does not know falls back to plain jit."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._compiler import PROGRAM_OPTIONS, JitWithFallback, compile_lowered, jit
from brdf_fit.fitting import _lockstep
from brdf_fit.fitting._problem import ModelSpec, geometry_terms
from data_loaders import synthetic


def test_the_fit_programs_options_are_taken_and_change_no_number():
    """The lockstep normal equations (the model, its closed-form Jacobian and the fused sums over
    the samples) compiled with the options and by plain jit: the options are this jaxlib's (no
    fallback, or the compile-time saving they exist for is gone) and the sums agree to rounding."""
    wi, wo = synthetic.random_pairs(40, seed=3)
    geom = geometry_terms(jnp.asarray(wi), jnp.asarray(wo))
    spec = ModelSpec(3, "exact", False, "log")
    rng = np.random.default_rng(1)
    rows, p = 6, spec.size
    u = jnp.asarray(rng.normal(-1, 0.5, (rows, p)))
    y, w = jnp.asarray(rng.random((rows, 40, 3))), jnp.asarray(rng.random((rows, 40, 3)))
    free = jnp.ones((rows, p), bool)
    fixed = jnp.zeros((rows, p))

    def f(u, geom, y, w, free, fixed):
        return _lockstep.batched_normal_equations(spec, u, geom, y, w, free, fixed)

    with_options = jit(f)
    assert with_options.options == PROGRAM_OPTIONS
    got = with_options(u, geom, y, w, free, fixed)
    assert with_options._fn is not with_options._plain  # compiled with the options, no fallback
    want = jax.jit(f)(u, geom, y, w, free, fixed)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-15)


def test_an_option_this_jaxlib_does_not_know_falls_back_to_plain_jit():
    def f(x):
        return jnp.sum(jnp.log1p(x * x), axis=-1)

    x = jnp.linspace(0.0, 3.0, 4000).reshape(4, 1000)
    want = np.log1p(np.asarray(x) ** 2).sum(axis=-1)
    unknown = JitWithFallback(f, {"xla_cpu_no_such_option_for_brdf_fit": 1})
    np.testing.assert_allclose(np.asarray(unknown(x)), want, rtol=1e-12)
    assert unknown._fn is unknown._plain
    # inside another transformation (compiler options are refused there): the plain jit
    g = jax.grad(lambda a: jnp.sum(jit(f)(a)))(x)
    np.testing.assert_allclose(np.asarray(g), 2 * np.asarray(x) / (1 + np.asarray(x) ** 2), rtol=1e-12)


def test_a_lowered_program_compiles_with_the_options_or_without_one_this_jaxlib_does_not_know():
    def f(x):
        return jnp.cumsum(jnp.exp(-x * x))

    x = jnp.linspace(-2.0, 2.0, 300)
    want = np.cumsum(np.exp(-(np.asarray(x) ** 2)))
    lowered = jax.jit(f).lower(x)
    for options in (None, {"xla_cpu_no_such_option_for_brdf_fit": 1}):
        np.testing.assert_allclose(np.asarray(compile_lowered(lowered, options)(x)), want, rtol=1e-12)
