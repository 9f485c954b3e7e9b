"""Table sizes in buckets: a table of N samples runs in the compiled program of a bucket's size.

A fit's program is compiled per configuration and shape, and the shape is the table's number of
samples N: every table size would compile its own. :func:`brdf_fit.fit` runs a table of N samples
in the program of :func:`bucket_size` ``(N)`` samples instead, the table followed by rows that
weigh nothing (:func:`pad_samples`): weight 0 and both directions below the horizon, so that their
residuals, Jacobian rows and values are exactly 0 and the geometry marks them invalid. What counts
samples counts them by weight or by validity (the cost, the grid's sums, the covariance's
degrees of freedom, the metrics but ``rms_loss``) or is told the table's own N
(``ProblemData.n_samples``: ``rms_loss`` and the active set's floor), so that the answer is the
table's own up to the order of the sums over the samples.

Not bucketed (:func:`bucketed`): the ``relative`` loss, whose ``delta`` is a mean over all rows of
the table (:func:`brdf_fit.fitting._losses.relative_residuals`); the solvers other than the default
``"lm"``, whose termination tests are optimistix's, jaxopt's and SciPy's (not checked here for
norms that count residuals); and :func:`brdf_fit.fit_batch`, whose batch shares one compilation
over its tables and whose run time the padding would lengthen.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_BUCKET", "PAD_DIRECTION", "bucket_size", "bucketed", "pad_samples"]

#: The smallest bucket: a fit of a few hundred samples costs little more than one of a few, and
#: small tables then share one program.
MIN_BUCKET = 256
#: Steps per octave of the bucket sizes (``2^e (1 + k / 4)``): at most 25 % padding.
STEPS_PER_OCTAVE = 4
#: ``wi`` and ``wo`` of a pad row: both straight down, below the horizon.
PAD_DIRECTION = (0.0, 0.0, -1.0)


def bucket_size(n: int) -> int:
    """The bucket of a table of ``n`` samples: the smallest ``2^e (1 + k / 4)`` (``k`` = 0..3) that
    is at least ``n`` and :data:`MIN_BUCKET`."""
    n = max(int(n), MIN_BUCKET)
    e = (n - 1).bit_length() - 1  # 2^e < n <= 2^(e + 1)
    step = max(1, 2**e // STEPS_PER_OCTAVE)
    return -(-n // step) * step


def bucketed(solver: str, loss: str) -> bool:
    """Whether a fit with ``solver`` and ``loss`` runs in a bucket's program (module docstring)."""
    return solver == "lm" and loss != "relative"


def pad_samples(
    size: int, wi: np.ndarray, wo: np.ndarray, y: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``wi, wo`` (N, 3) and ``y, w`` (..., N, C) followed by ``size - N`` pad rows (module
    docstring): directions :data:`PAD_DIRECTION`, values and weights 0."""
    pad = size - wi.shape[0]
    if pad < 0:
        raise ValueError(f"pad_samples: {wi.shape[0]} samples do not fit in {size}")
    if pad == 0:
        return wi, wo, y, w
    down = np.broadcast_to(np.asarray(PAD_DIRECTION, wi.dtype), (pad, 3))
    widths = [(0, 0)] * (y.ndim - 2) + [(0, pad), (0, 0)]
    return (
        np.concatenate([wi, down]),
        np.concatenate([wo, down]),
        np.pad(y, widths),
        np.pad(w, widths),
    )
