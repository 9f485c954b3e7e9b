"""The relative measurement noise of a fitted table, from differences of neighbouring residuals.

A value ``y = f exp(s e)`` moves the fit's residual by ``g_i s e`` with ``g_i = |d r / d ln y|`` at
the model value (``f cos / (1 + f cos)`` for the log loss). The relative noise ``s_c`` is
estimated from differences of neighbouring residuals,
``s_c^2 = sum (r_i - r_j)^2 / sum (g_i^2 + g_j^2)`` over the pairs of nearest neighbours in
``(wi, wo)`` (:func:`brdf_fit.fitting.noise_scale`): a smooth misfit of the lobe nearly cancels in
a difference, noise does not (Rice 1984; Gasser, Sroka & Jennen-Steinmetz 1986, who introduced
such pseudo-residuals for the residual variance of regressions).

References
----------
- Gasser, T., Sroka, L. & Jennen-Steinmetz, C. 1986. "Residual variance and residual pattern in
  nonlinear regression". Biometrika 73(3), 625-633.
- Rice, J. 1984. "Bandwidth choice for nonparametric regression". Annals of Statistics 12(4).
"""

from __future__ import annotations

import numpy as np

from brdf_fit.fitting import linear_weights, nearest_two, noise_scale
from brdf_fit.uncertainty._likelihood import LikelihoodTerms

__all__ = ["multiplicative_noise"]


def multiplicative_noise(
    terms: LikelihoodTerms, r: np.ndarray, f: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(g (N, C), noise)``: the residuals' response ``|dr/df| f`` to a relative change of ``y`` at
    the model values ``f`` (0 where ``terms.keep`` is false), and the relative noise from the
    residuals ``r`` (N, C) of neighbouring samples (per channel (C,) where ``terms.noise`` has a
    scale per channel; module docstring)."""
    keep = terms.keep
    f_pos = np.maximum(f, 0.0)
    g = np.abs(linear_weights(terms.noise.loss, f_pos, terms.wi[:, 2], xp=np)) * f_pos
    g = np.where(keep, g, 0.0)
    return g, noise_scale(r, g, keep, nearest_two(terms.wi, terms.wo), terms.noise.per_channel)
