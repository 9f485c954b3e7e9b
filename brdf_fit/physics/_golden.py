"""Golden-section search for the maximum of a unimodal function, traceable by JAX.

Kiefer, J. 1953. "Sequential minimax search for a maximum". Proceedings of the American
Mathematical Society 4(3), 502-506. Each step keeps the sub-interval that holds the larger of two
interior values and shrinks the bracket by the golden ratio; its steps run in one ``fori_loop``, so
that a refinement inside ``jit`` is one call rather than one per trial point.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = ["golden_max"]

#: The golden ratio's conjugate, (sqrt(5) - 1) / 2: the fraction of the bracket each step keeps.
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def golden_max(
    f: Callable[[jax.Array], jax.Array], a: jax.Array, b: jax.Array, iterations: int
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """``(x1, f(x1), x2, f(x2))``: the two interior points after ``iterations`` steps on [a, b]
    (scalars), for a ``f`` unimodal there; the caller takes the larger. A NaN ``f(x1)`` counts as
    the smaller value."""

    def step(_, s):
        a, b, x1, x2, f1, f2 = s
        # f1 >= f2: the maximum lies in [a, x2], where x2 becomes x1 and a new x1 is tried; else in
        # [x1, b], where x1 becomes x2 and a new x2 is tried
        left = f1 >= f2
        b, a = jnp.where(left, x2, b), jnp.where(left, a, x1)
        new = jnp.where(left, b - GOLDEN * (b - a), a + GOLDEN * (b - a))
        f_new = f(new)
        x1, x2 = jnp.where(left, new, x2), jnp.where(left, x1, new)
        return a, b, x1, x2, jnp.where(left, f_new, f2), jnp.where(left, f1, f_new)

    x1, x2 = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
    _, _, x1, x2, f1, f2 = jax.lax.fori_loop(0, iterations, step, (a, b, x1, x2, f(x1), f(x2)))
    return x1, f1, x2, f2
