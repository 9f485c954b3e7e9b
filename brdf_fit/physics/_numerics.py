"""Numerical helpers shared by the physics modules: the double-where pattern, written once.

``jnp.where(x > 0, jnp.sqrt(x), 0)`` still differentiates the unsafe branch and yields NaN
gradients; these helpers replace the unsafe *input* before the unsafe operation instead.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = ["cosine_floor", "safe_sqrt", "tiny_of"]


def tiny_of(x: ArrayLike) -> float:
    """Smallest positive normal number of ``x``'s floating dtype, as a Python float.

    A Python float is weakly typed in JAX, so using it never promotes or demotes ``x``'s dtype.
    """
    # a NumPy array's dtype as JAX would make it (float64 -> float32 without x64), without the
    # transfer (and, for a cast, the small compiled program) of jnp.asarray
    if isinstance(x, np.ndarray | np.generic):
        dtype = jax.dtypes.canonicalize_dtype(x.dtype)
    else:
        dtype = jnp.asarray(x).dtype
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return float(jnp.finfo(dtype).tiny)


def cosine_floor(x: ArrayLike) -> float:
    """The smallest cosine the Cook-Torrance terms divide by, for ``x``'s floating dtype.

    ``8 tiny^(1/4)``: 2.6e-9 in float32, 1e-76 in float64. Products of two floored cosines, and
    the squares of those products that reverse-mode differentiation of a quotient forms, stay
    finite and normal; valid cosines below the floor (only in float32, below 2.6e-9) change the
    BRDF by a relative 1e-9 at most, since the lobe has a finite limit at grazing incidence.
    """
    return 8.0 * tiny_of(x) ** 0.25


def safe_sqrt(x: ArrayLike, xp: Any = jnp) -> Any:
    """``sqrt(max(x, 0))`` with a zero (not infinite or NaN) gradient where ``x <= 0``; ``xp``:
    ``jax.numpy`` (default) or ``numpy`` (host code: no eager JAX operations)."""
    x = xp.asarray(x)
    positive = x > 0
    # Double where: the sqrt never sees a non-positive input, so its derivative stays finite.
    x_safe = xp.where(positive, x, xp.ones_like(x))
    return xp.where(positive, xp.sqrt(x_safe), xp.zeros_like(x))
