"""Golden-section search (brdf_fit.physics._golden) against maxima known in closed form."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf_fit.physics._golden import GOLDEN, golden_max


@pytest.mark.parametrize("peak", [0.0, 0.3, 1.0])
def test_golden_section_finds_the_maximum_of_a_unimodal_function(peak):
    """-(t - peak)^2 and a skewed bump t exp(-t / peak') on [0, 1]: both points end within the
    bracket's final width GOLDEN^60 of the peak (an end of the interval included)."""
    with jax.enable_x64(True):
        x1, f1, x2, f2 = (
            float(v)
            for v in jax.jit(lambda a, b: golden_max(lambda t: -((t - peak) ** 2), a, b, 60))(
                jnp.float64(0.0), jnp.float64(1.0)
            )
        )
        width = GOLDEN**60
        assert abs(x1 - peak) <= 2 * width and abs(x2 - peak) <= 2 * width
        assert max(f1, f2) == pytest.approx(0.0, abs=4 * width**2)
        scale = 0.25  # t exp(-t / s) peaks at t = s
        x1, f1, x2, f2 = (
            float(v)
            for v in golden_max(lambda t: t * jnp.exp(-t / scale), jnp.float64(0.0), jnp.float64(1.0), 60)
        )
        best = x1 if f1 >= f2 else x2
        assert best == pytest.approx(scale, abs=1e-8)
        assert max(f1, f2) == pytest.approx(scale * math.exp(-1.0), rel=1e-15)


def test_a_nan_value_counts_as_the_smaller():
    """NaN on the left half: every comparison with it is False, so the search keeps to the right."""
    with jax.enable_x64(True):
        f = lambda t: jnp.where(t < 0.5, jnp.nan, -((t - 0.8) ** 2))  # noqa: E731
        x1, f1, x2, f2 = (float(v) for v in golden_max(f, jnp.float64(0.0), jnp.float64(1.0), 60))
    for x, v in ((x1, f1), (x2, f2)):
        assert np.isfinite(v) and x == pytest.approx(0.8, abs=1e-9)
