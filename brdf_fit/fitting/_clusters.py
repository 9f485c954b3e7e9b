"""Is the scatter of a fit's residuals noise or misfit, and what does the misfit do to the parameters?

A gonioreflectometer measures in **rings**: for each light position (incidence angle) a set of
outgoing directions. Where the model misfits, neighbouring residuals share their sign and the
residuals of one ring move together (a calibration of that light position, a lobe shape the
model lacks), so that no per-sample covariance (:mod:`brdf_fit.fitting`) sees what the misfit
does to the estimate. This module holds the two tools that see it, for :func:`brdf_fit.fit` and
the posterior alike:

- **Residual structure**: a sign test on the residuals of each sample and its
  :data:`STRUCTURE_NEIGHBOURS` nearest samples in ``(wi, wo)``. Independent noise, symmetric but
  of any spread, gives neighbours of the same sign half the time; a smooth misfit gives them more
  often. ``T = (n_same - n / 2) / sqrt(n / 4)`` over the n unique pairs is about N(0, 1) for
  independent residuals (a runs test, Wald & Wolfowitz 1940, over more neighbours than the next
  one). A fit's residuals are not independent noise even where the model is right: under
  heteroscedastic noise the fit's shift makes quiet neighbours share signs, so
  :func:`structure_test` standardises ``T`` against fitted residuals of noise alone, and ``z >``
  :data:`STRUCTURE_Z` says the misfit, not noise, makes most of the scatter
  (``residuals_structured``).
- **The noise level** from pseudo-residuals of neighbours, ``e_i = r_i - (r_j + r_k) / 2`` with
  ``j, k`` the two nearest samples: a misfit that is linear across them cancels (Gasser, Sroka &
  Jennen-Steinmetz 1986; Rice 1984), noise does not (:func:`noise_scale`).
- **The cluster-robust covariance over rings**: the rings are the clusters of Liang & Zeger
  (1986), and the sandwich's meat is the spread of the rings' scores. With the few rings of a
  gonioreflectometer (8 on the Cornell instrument) the plain cluster sandwich is biased low; the
  jackknife form CV3 of MacKinnon, Nielsen & Webb (2023), from the delete-one-ring estimates
  ``theta_(g)``, ``V = (G - 1) / G sum_g (theta_(g) - theta_hat)(theta_(g) - theta_hat)^T``, is
  the one they recommend there, and its intervals take Student's t with ``G - 1`` degrees of freedom
  (Cameron & Miller 2015, sec. VI): :func:`small_cluster_factor` folds that quantile into the
  covariance, so that ``+-z sd`` intervals are the t intervals. It answers: how much would the
  estimate move if the instrument had measured other incidence angles of the same material -- the
  misfit's share of the uncertainty, with the noise's. :func:`brdf_fit.fit` refits the table
  without each ring (the same compiled program, the ring's weights 0, from the fit's answer): where
  the misfit drives a parameter along a curved ridge (n and ks of a surface seen without grazing
  angles) the linearisation ``theta_(g) = theta_hat + (H - H_g)^-1 s_g`` (one Gauss-Newton step
  without ring g, from the ring's score ``s_g = sum_{i in g} J_i^T r_i`` and curvature
  ``H_g = sum_{i in g} J_i^T J_i``, :func:`ring_covariance`) follows the ridge's tangent far past
  where the objective turns up: on acryl_blue (Cornell, luminance) it gives n an sd of 230, the
  refits 3.5.

References
----------
- Abramowitz, M. & Stegun, I. A. 1964. *Handbook of Mathematical Functions*. NBS, eq. 26.7.5
  (Student's t quantiles).
- Cameron, A. C. & Miller, D. L. 2015. "A practitioner's guide to cluster-robust inference".
  Journal of Human Resources 50(2), 317-372.
- Efron, B. & Tibshirani, R. J. 1993. *An Introduction to the Bootstrap*. Chapman & Hall, ch. 10
  (the jackknife estimate of bias) and ch. 11.
- Gasser, T., Sroka, L. & Jennen-Steinmetz, C. 1986. "Residual variance and residual pattern in
  nonlinear regression". Biometrika 73(3), 625-633.
- Liang, K.-Y. & Zeger, S. L. 1986. "Longitudinal data analysis using generalized linear models".
  Biometrika 73(1), 13-22.
- MacKinnon, J. G., Nielsen, M. O. & Webb, M. D. 2023. "Cluster-robust inference: A guide to
  empirical practice". Journal of Econometrics 232(2), 272-299 (CV3, the jackknife variance).
- Quenouille, M. H. 1956. "Notes on bias in estimation". Biometrika 43(3/4), 353-360.
- Rice, J. 1984. "Bandwidth choice for nonparametric regression". Annals of Statistics 12(4).
- Wald, A. & Wolfowitz, J. 1940. "On a test whether two samples are from the same population".
  Annals of Mathematical Statistics 11(2), 147-162 (the runs test).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "CHI2_1_MEDIAN",
    "MIN_RINGS",
    "MISFIT_VARIANCE_RATIO",
    "RING_BIN_DEG",
    "STRUCTURE_NEIGHBOURS",
    "STRUCTURE_Z",
    "MisfitCovariance",
    "RingCovariance",
    "StructureTest",
    "exact_fit",
    "incidence_clusters",
    "incidence_rings",
    "jackknife_covariance",
    "misfit_covariance",
    "nearest_neighbours",
    "nearest_two",
    "neighbour_pairs",
    "neighbour_structure",
    "noise_scale",
    "ring_covariance",
    "ring_pieces",
    "small_cluster_factor",
    "structure_test",
    "structure_text",
    "student_t_quantile",
    "with_floor",
]

#: Width of the bins of theta_i that make the rings of incidence (degrees).
RING_BIN_DEG = 0.5
#: ``T`` above which the residuals are called structured.
STRUCTURE_Z = 4.0
#: Neighbours in ``(wi, wo)`` each sample is paired with in the residual-structure test: with 8
#: instead of 1, T doubles for a smooth misfit (GGX data fitted with Beckmann, Cornell geometry, 5 %
#: noise: median T 7.6 instead of 3.5) and stays near 0 for noise.
STRUCTURE_NEIGHBOURS = 8
#: Relative RMS ``|f - y| / |y|`` below which a fit reproduces its table to rounding (noise-free
#: synthetic data): its residuals are the solver's last digits, smooth but no misfit, and the
#: structure test is not asked.
EXACT_FIT = 1e-6
#: Fewest rings a cluster covariance is computed from (with two, each delete-one estimate rests on
#: a single ring).
MIN_RINGS = 3
#: Samples the structure test pairs at most (a seeded subsample above it: the kd-tree of a 100,000
#: sample table would cost the fit more than its solve).
STRUCTURE_MAX_SAMPLES = 20_000
#: Condition number of ``H - H_g`` above which the table without ring g no longer pins the
#: parameters: the delete-one estimate is then undefined, and the variance infinite.
SINGULAR_COND = 1e12
#: The two-sided level whose t quantile :func:`small_cluster_factor` matches.
LEVEL = 0.90


def incidence_rings(wi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ring index (N,), ring theta_i in degrees (G,))``: samples grouped by their incidence
    angle, binned to :data:`RING_BIN_DEG` (a gonioreflectometer's fixed light positions)."""
    theta_i = np.degrees(np.arccos(np.clip(np.asarray(wi, float)[:, 2], -1.0, 1.0)))
    bins = np.round(theta_i / RING_BIN_DEG).astype(int)
    uniq, ring = np.unique(bins, return_inverse=True)
    return ring.reshape(-1), uniq * RING_BIN_DEG


#: Most clusters the jackknife refits: a table of more incidence angles than this (a MERL table, a
#: random geometry: every 0.5-degree bin a ring) has its neighbouring rings merged into this many
#: bands of about equal size, so that the refits cost a bounded multiple of the fit.
MAX_CLUSTERS = 16


def incidence_clusters(wi: np.ndarray, max_clusters: int = MAX_CLUSTERS) -> tuple[np.ndarray, np.ndarray]:
    """``(cluster index (N,), cluster theta_i in degrees (G,))``: the rings of
    :func:`incidence_rings`, or, where there are more than ``max_clusters``, bands of neighbouring
    rings holding about equal numbers of samples (their theta_i the samples' mean)."""
    ring, ring_theta = incidence_rings(wi)
    if ring_theta.size <= max_clusters:
        return ring, ring_theta
    counts = np.bincount(ring, minlength=ring_theta.size)
    edges = np.cumsum(counts) / counts.sum()
    band = np.minimum((edges * max_clusters - 1e-9).astype(int), max_clusters - 1)
    _, band = np.unique(band, return_inverse=True)
    cluster = band[ring]
    theta_i = np.degrees(np.arccos(np.clip(np.asarray(wi, float)[:, 2], -1.0, 1.0)))
    theta = np.bincount(cluster, weights=theta_i) / np.bincount(cluster)
    return cluster, theta


def _points(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    return np.concatenate([np.asarray(wi, float), np.asarray(wo, float)], axis=1)


#: Up to this many points the nearest neighbours are found by brute force in NumPy, blocks of rows
#: at a time (the CLI then never imports scipy.spatial, half a second of a fit); above it by a
#: kd-tree.
BRUTE_FORCE_POINTS = 4096


#: Neighbour lists and pairs kept, by the content of their points: one fit asks for those of its
#: geometry several times (the structure test's pairs and nearest two, the noise scale's), and a
#: session of fits of one instrument's tables for the same ones again; each costs a search.
_NEIGHBOURS_KEPT = 8
_neighbours: dict[tuple, np.ndarray] = {}


def nearest_neighbours(points: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` nearest other points (N, k) of each of ``points`` (N, D), nearest first (Euclidean
    distance). NumPy for up to :data:`BRUTE_FORCE_POINTS` points, ``scipy.spatial.cKDTree`` above.
    The answer is read-only: it is kept for the next call with the same points and ``k``."""
    x = np.ascontiguousarray(points, float)
    n = x.shape[0]
    k = min(int(k), n - 1)
    if k < 1:
        return np.zeros((n, 0), int)
    return _kept(("neighbours", k), x, lambda: _search_neighbours(x, k))


def _kept(what: tuple, x: np.ndarray, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """``compute()`` for the points ``x``, kept read-only under ``what`` and their content."""
    # SHA-256 over the buffer itself: the CPU's SHA instructions hash the 4.8 MB of a 100,000-sample
    # table's points in 3 ms, against 5 ms for BLAKE2b of a copy
    key = (*what, x.shape, hashlib.sha256(memoryview(x).cast("B")).digest())
    return _remembered(_neighbours, _NEIGHBOURS_KEPT, key, compute)


def _remembered(store: dict, kept: int, key: tuple, compute: Callable[[], Any]) -> Any:
    """``store[key]``, or ``compute()`` stored there, its arrays made read-only; the oldest entry
    leaves once ``store`` holds ``kept``."""
    found = store.get(key)
    if found is None:
        found = compute()
        for a in found if isinstance(found, tuple) else (found,):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
        if len(store) >= kept:
            store.pop(next(iter(store)))  # the oldest
        store[key] = found
    return found


def _search_neighbours(x: np.ndarray, k: int) -> np.ndarray:
    """:func:`nearest_neighbours` of ``x`` (N, D), ``1 <= k < N``, searched."""
    n = x.shape[0]
    if n > BRUTE_FORCE_POINTS:
        from scipy.spatial import cKDTree

        # the queries split over the cores (exact, the same answer): 0.33 -> 0.16 s for the
        # nearest two of 100,000 pairs on two cores
        return cKDTree(x).query(x, k=k + 1, workers=-1)[1][:, 1:]
    xt = x.T.copy()
    out = np.empty((n, k), int)
    # Squared distances coordinate by coordinate (a matrix product would take BLAS threads, which
    # cost a loaded machine more than this loop), into two buffers of a block of rows that stay in
    # the core's cache: 1,439 points in 15 instead of 30 ms with a new array per operation. Each
    # row's distances, and so its neighbours, do not depend on the block.
    block = 32
    d2_buf, tmp_buf = np.empty((block, n)), np.empty((block, n))
    for s in range(0, n, block):
        rows = x[s : s + block]
        d2, tmp = d2_buf[: rows.shape[0]], tmp_buf[: rows.shape[0]]
        for c in range(x.shape[1]):
            np.subtract(rows[:, c, None], xt[c][None, :], out=tmp if c else d2)
            if c:
                d2 += np.multiply(tmp, tmp, out=tmp)
            else:
                np.multiply(d2, d2, out=d2)
        d2[np.arange(rows.shape[0]), np.arange(s, s + rows.shape[0])] = np.inf  # not oneself
        part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < n - 1 else np.argsort(d2, axis=1)[:, :k]
        order = np.argsort(np.take_along_axis(d2, part, axis=1), axis=1, kind="stable")
        out[s : s + rows.shape[0]] = np.take_along_axis(part, order, axis=1)
    return out


def neighbour_pairs(wi: np.ndarray, wo: np.ndarray, k: int = 1) -> np.ndarray:
    """Unique pairs (P, 2) of each sample with its ``k`` nearest other samples in ``(wi, wo)``.

    On a gonioreflectometer the nearest sample shares the light direction (its ring) and has the
    next outgoing direction. A pair found from both ends counts once.
    """
    x = np.ascontiguousarray(_points(wi, wo))
    return _kept(("pairs", k), x, lambda: _pairs(x, k))


def _pairs(x: np.ndarray, k: int) -> np.ndarray:
    nn = nearest_neighbours(x, k)
    if nn.shape[1] == 0:
        return np.zeros((0, 2), int)
    n = x.shape[0]
    i = np.repeat(np.arange(n, dtype=np.int64), nn.shape[1])
    j = nn.ravel().astype(np.int64)
    # each pair as one integer (smaller index first), so that the unique pairs are a 1-D unique,
    # in the order of np.unique(pairs, axis=0), at a tenth of its time
    key = np.unique(np.minimum(i, j) * n + np.maximum(i, j))
    return np.stack([key // n, key % n], axis=1)


def nearest_two(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The two nearest other samples (N, 2) of each sample in ``(wi, wo)``."""
    x = _points(wi, wo)
    if x.shape[0] < 3:
        return np.zeros((0, 2), int)
    return nearest_neighbours(x, 2)


def exact_fit(f: np.ndarray, y: np.ndarray, keep: np.ndarray) -> bool:
    """True when the model values ``f`` reproduce the measured ``y`` (N, C, where ``keep``) within
    :data:`EXACT_FIT` in relative RMS."""
    keep = np.broadcast_to(np.asarray(keep, bool), np.shape(y))
    d = np.where(keep, np.asarray(f, float) - np.asarray(y, float), 0.0)
    norm = float(np.linalg.norm(np.where(keep, y, 0.0)))
    return bool(norm > 0 and float(np.linalg.norm(d)) <= EXACT_FIT * norm)


def _structure_rows(n: int) -> np.ndarray | None:
    """The seeded subsample of a table above :data:`STRUCTURE_MAX_SAMPLES` samples (None: all)."""
    if n <= STRUCTURE_MAX_SAMPLES:
        return None
    return np.sort(np.random.default_rng(0).choice(n, STRUCTURE_MAX_SAMPLES, replace=False))


def _sign_counts(residuals: np.ndarray, keep: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(same, n)``, each (D, C): of the ``pairs`` (P, 2) of two kept, non-zero residuals
    (residuals (D, N, C), ``keep`` (N, C)), those of the same sign and all of them, per replicate
    and channel. A residual that is 0 or NaN has no sign, and no pair uses it."""
    d, c = residuals.shape[0], residuals.shape[2]
    if pairs.shape[0] == 0:
        return np.zeros((d, c), int), np.zeros((d, c), int)
    # one bit per replicate, packed 8 to a byte: each end of a pair gathers D / 8 bytes (the 32
    # null replicates of 100,000 pairs in a fifth of the time of a gather per replicate)
    r = np.ascontiguousarray(np.moveaxis(np.asarray(residuals, float), 0, -1))  # (N, C, D)
    positive = np.packbits(r > 0, axis=-1)
    signed = np.packbits((r != 0) & ~np.isnan(r) & keep[..., None], axis=-1)
    a, b = pairs[:, 0], pairs[:, 1]
    # np.take, not fancy indexing: 0.1 against 2.7 ms for 100,000 rows of four bytes
    used = np.take(signed, a, axis=0) & np.take(signed, b, axis=0)
    same = used & ~(np.take(positive, a, axis=0) ^ np.take(positive, b, axis=0))
    return _bit_sums(same, d), _bit_sums(used, d)


#: The bits of each byte value (256, 8), the most significant first (:func:`numpy.packbits`'s order).
_BYTE_BITS = np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1).astype(np.int64)


def _bit_sums(x: np.ndarray, d: int) -> np.ndarray:
    """How many of the P rows of ``x`` (P, C, B), bytes of packed bits, have each of the first
    ``d`` bits set: (d, C). A histogram of each byte's 256 values, times their bits."""
    c, nb = x.shape[1], x.shape[2]
    out = np.zeros((c, 8 * nb), np.int64)
    for i in range(c):
        for j in range(nb):
            out[i, 8 * j : 8 * j + 8] = np.bincount(x[:, i, j], minlength=256) @ _BYTE_BITS
    return out[:, :d].T


def _t_of(same: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The sign statistic ``T = (same - n / 2) / sqrt(n / 4)`` of the counts, NaN where n = 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (same - 0.5 * n) / np.sqrt(0.25 * n)
    return np.where(n > 0, t, np.nan)


def _sign_statistic(residual: np.ndarray, keep: np.ndarray, pairs: np.ndarray) -> tuple[float, float]:
    """``(share of the pairs of the same sign, T)`` of residuals (N, C) over ``pairs`` (P, 2), all
    channels pooled (:func:`_sign_counts`); NaN for both when no pair is used."""
    return _pooled(*(v[0] for v in _sign_counts(residual[None], keep, pairs)))


def _pooled(same: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """:func:`_sign_statistic` from the counts (C,) of each channel."""
    same, n = int(np.sum(same)), int(np.sum(n))
    if n == 0:
        return float("nan"), float("nan")
    return same / n, float(_t_of(np.asarray(same), np.asarray(n)))


def _channel_t(residuals: np.ndarray, keep: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``T`` of each replicate and channel: residuals (D, N, C), ``keep`` (N, C) -> (D, C), NaN
    where a channel has no pair of two non-zero residuals (:func:`_sign_counts`)."""
    return _t_of(*_sign_counts(residuals, keep, pairs))


def neighbour_structure(
    wi: np.ndarray, wo: np.ndarray, residual: np.ndarray, keep: np.ndarray
) -> tuple[float, float]:
    """``(share of neighbour pairs of the same sign, T)`` of residuals (N, C) where ``keep`` (N, C),
    each sample paired with its :data:`STRUCTURE_NEIGHBOURS` nearest samples in ``(wi, wo)``;
    NaN for both when no pair has two non-zero residuals. Tables above
    :data:`STRUCTURE_MAX_SAMPLES` samples are tested on a seeded subsample of that size."""
    residual = np.asarray(residual, float).reshape(np.shape(wi)[0], -1)
    keep = np.broadcast_to(np.asarray(keep, bool).reshape(residual.shape[0], -1), residual.shape)
    rows = _structure_rows(residual.shape[0])
    if rows is not None:
        wi, wo, residual, keep = np.asarray(wi)[rows], np.asarray(wo)[rows], residual[rows], keep[rows]
    return _sign_statistic(residual, keep, neighbour_pairs(wi, wo, STRUCTURE_NEIGHBOURS))


#: Replicates of the fitted residuals under noise alone behind :func:`structure_test`'s null.
NULL_DRAWS = 32


@dataclass(frozen=True)
class StructureTest:
    """:func:`structure_test`: per channel (C,), the sign statistic ``raw`` of the fit's residuals
    and its mean and sd ``null_mean``, ``null_sd`` over fitted residuals of noise alone; ``z`` the
    largest standardised statistic, which the threshold :data:`STRUCTURE_Z` applies to; ``share``
    of neighbour pairs of the same sign (all channels); the relative noise level ``noise_scale``
    (C,) behind the null."""

    share: float
    raw: np.ndarray
    null_mean: np.ndarray
    null_sd: np.ndarray
    noise_scale: np.ndarray
    #: the fit's sum of squared residuals over its mean under fitted noise alone
    variance_ratio: float = float("nan")

    @property
    def channel_z(self) -> np.ndarray:
        """The standardised statistic of each channel (C,), NaN where it has no pairs."""
        with np.errstate(invalid="ignore"):
            return (np.asarray(self.raw, float) - self.null_mean) / self.null_sd

    @property
    def z(self) -> float:
        z = self.channel_z
        return float(np.nanmax(z)) if np.any(np.isfinite(z)) else float("nan")

    @property
    def structured(self) -> bool:
        """Neighbours share their sign more than fitted noise makes them (``z >``
        :data:`STRUCTURE_Z`), or the residuals' variance is more than :data:`MISFIT_VARIANCE_RATIO`
        times that of fitted noise: either way the misfit, not noise, makes most of the scatter."""
        z, v = self.z, self.variance_ratio
        return bool((np.isfinite(z) and z > STRUCTURE_Z) or (np.isfinite(v) and v > MISFIT_VARIANCE_RATIO))


#: The residuals' variance over that of fitted noise above which the misfit makes most of the
#: scatter (a misfit of the noise's own variance doubles it). An effect size, not a test: the noise
#: level is an estimate (neighbour differences), which a sum over 1439 samples would otherwise
#: judge against far too sharply.
MISFIT_VARIANCE_RATIO = 2.0


def structure_text(st: StructureTest) -> str:
    """What :func:`structure_test` found, in words (the start of ``residuals_structured``)."""
    return (
        f"{100 * st.share:.0f} % of the fit's residuals have the sign of their neighbours' (T = {st.z:.1f} "
        f"against fitted noise, threshold {STRUCTURE_Z:g}), and their variance is {st.variance_ratio:.3g} "
        f"times that of fitted noise (threshold {MISFIT_VARIANCE_RATIO:g})"
    )


#: Seed of the null replicates' normals: the test's null is the same for the same fit.
NULL_SEED = 20261223
#: Standard normals of the null replicates kept, by their shape, up to this many values each: a
#: seeded draw is the same for every table of that size, and drawing it is most of the null's
#: time (7 ms of the 640,000 normals a 100,000-sample table is tested on, a tenth of its fit).
_NORMALS_KEPT, _NORMALS_MAX_VALUES = 2, 2**21
_normals: dict[tuple[int, int], tuple[np.ndarray, dict]] = {}


def _null_normals(draws: int, size: int, extra: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Z (draws, size), Z_s (draws, extra))``: the standard normals of a generator seeded with
    :data:`NULL_SEED`, ``Z`` first and ``Z_s`` next. ``Z`` is read-only: kept, with the generator's
    state after it, for the next call of its shape (:data:`_NORMALS_MAX_VALUES`)."""

    def draw():
        rng = np.random.default_rng(NULL_SEED)
        return rng.standard_normal((draws, size)), rng.bit_generator.state

    if draws * size <= _NORMALS_MAX_VALUES:
        z, state = _remembered(_normals, _NORMALS_KEPT, (draws, size), draw)
    else:
        z, state = draw()
        z.flags.writeable = False
    rest = np.random.Generator(np.random.PCG64())
    rest.bit_generator.state = state
    return z, rest.standard_normal((draws, extra))


def _fitted_noise(
    q: np.ndarray, d: np.ndarray, n: int, c: int, rows: np.ndarray | None, draws: int
) -> np.ndarray:
    """``draws`` replicates (D, R, C) of the fitted residuals ``(I - Q Q^T) e`` of noise
    ``e ~ N(0, diag(d^2))`` (``q`` (N C, k) orthonormal, ``d`` (N C,)) on the tested ``rows``
    (None: all N), from a fixed seed.

    Only the tested rows R are drawn: with S the rest, ``Q^T e = Q_R^T e_R + Q_S^T e_S``, and
    ``Q_S^T e_S`` is a k-vector of law ``N(0, Q_S^T diag(d_S^2) Q_S)``, independent of ``e_R``,
    drawn from k normals. The same law as drawing all N samples (a 100,000-sample table tested
    on 20,000 draws a fifth of the normals), without the N x D draws. The normals are those of
    :func:`_null_normals`."""
    k = q.shape[1]
    if rows is None:
        z, _ = _null_normals(draws, n * c, 0)
        e = z * d
        return (e - (e @ q) @ q.T).reshape(draws, n, c)
    idx = (rows[:, None] * c + np.arange(c)[None, :]).ravel()
    q_r, d_r = np.take(q, idx, axis=0), np.take(d, idx)
    z, z_s = _null_normals(draws, idx.size, k)
    e = z * d_r
    # Q_S^T D_S^2 Q_S as the whole table's less the tested rows'
    cov_s = (q * (d * d)[:, None]).T @ q - (q_r * (d_r * d_r)[:, None]).T @ q_r
    vals, vecs = np.linalg.eigh(0.5 * (cov_s + cov_s.T))
    root = vecs * np.sqrt(np.maximum(vals, 0.0))  # a square root of a semi-definite k x k matrix
    z = e @ q_r + z_s @ root.T
    return (e - z @ q_r.T).reshape(draws, rows.size, c)


def structure_test(
    wi: np.ndarray,
    wo: np.ndarray,
    r: np.ndarray,
    jac: np.ndarray,
    g: np.ndarray,
    keep: np.ndarray,
    per_channel: bool,
    draws: int = NULL_DRAWS,
) -> StructureTest:
    """The residual-structure test of a fit, calibrated for what fitting does to noise.

    Residuals at the truth of independent noise give ``T`` about N(0, 1). A fit's residuals are not
    those: ``r_hat = (I - J (J^T J)^-1 J^T) e``, and where the noise is heteroscedastic (the log
    loss's multiplicative noise: ``sd_i = s g_i``, large in the lobe, tiny on the dark diffuse
    floor) the shift the noisy samples pull the fit by is large against the quiet samples' own
    noise, and smooth, so that quiet neighbours share its sign: on a well-specified conductor
    (Cornell geometry, gold, 2 % noise) ``T`` of the fit's residuals was 1.4-18 in six replicates
    where it is -1.1-2.3 at the truth. The null distribution is drawn instead: ``draws``
    replicates of ``r_hat`` from noise ``g_i s_c Z`` (``s_c`` from :func:`noise_scale`, ``Z``
    standard normal, a fixed seed), and each channel's ``T`` is standardised against their mean
    and sd, the sd at least 1 (that of independent residuals): ``z = (T - mean) / sd``. Channel by
    channel, because a dark channel (the red of a blue paint, near 0) makes a fitted shift that
    swamps the null of the others. The residuals' variance under fitted noise, against which the
    fit's is compared, is the exact ``E |r_hat|^2 = sum_i d_i^2 (1 - h_i)`` (``d_i = g_i s_c``,
    ``h_i`` the leverages) (:attr:`StructureTest.variance_ratio`): with very uneven
    noise the sign test's null is wide (on the Cornell RGB files an sd of 14-24 about a mean of
    13-28), and a misfit many times the noise shows there first. ``r`` (N, C), ``jac`` (N, C, k),
    ``g`` (N, C): the weighted residuals, their Jacobian in the free parameters and the residuals'
    response to a relative change of the measured value (``sqrt(w) |d r / d ln y|``); ``keep`` (N, C).
    """
    r = np.asarray(r, float)
    n, c = r.shape
    keep = np.broadcast_to(np.asarray(keep, bool).reshape(n, -1), r.shape)
    jac = np.where(keep[..., None], np.asarray(jac, float), 0.0)
    g = np.where(keep, np.asarray(g, float), 0.0)
    r = np.where(keep, r, 0.0)
    s = noise_scale(r, g, keep, nearest_two(wi, wo), per_channel)
    rows = _structure_rows(n)
    pw, po = (wi, wo) if rows is None else (np.asarray(wi)[rows], np.asarray(wo)[rows])
    pairs = neighbour_pairs(pw, po, STRUCTURE_NEIGHBOURS)
    sub = (lambda x: x) if rows is None else (lambda x: x[rows])

    same, used = (v[0] for v in _sign_counts(sub(r)[None], sub(keep), pairs))  # counted once for both
    share, _ = _pooled(same, used)
    raw = _t_of(same, used)
    k = jac.shape[-1]
    null, ss_null = np.zeros((0, c)), 0.0
    if k and np.any(np.isfinite(raw)) and draws > 0:
        d = (g * s).reshape(n * c)  # the noise's sd of each residual
        q, _ = np.linalg.qr(jac.reshape(n * c, k))
        # E |(I - Q Q^T) e|^2 = sum_i d_i^2 (1 - h_i), h_i = |Q_i|^2 the leverages: exact, no draws
        ss_null = float(np.sum(d * d * (1.0 - np.einsum("ij,ij->i", q, q))))
        null = _channel_t(_fitted_noise(q, d, n, c, rows, int(draws)), sub(keep), pairs)
    mean, sd = np.zeros(c), np.ones(c)
    for i in range(c):
        t = null[np.isfinite(null[:, i]), i]
        if t.size > 1:
            mean[i], sd[i] = float(t.mean()), float(t.std(ddof=1))
    ratio = float(np.sum(r * r)) / ss_null if ss_null > 0 else float("nan")
    # the sd at least that of T of independent residuals: the draws estimate it to about 12 %
    return StructureTest(
        share=share, raw=raw, null_mean=mean, null_sd=np.maximum(sd, 1.0), noise_scale=s, variance_ratio=ratio
    )


def ring_pieces(jac: np.ndarray, r: np.ndarray, ring: np.ndarray, n_rings: int) -> tuple[np.ndarray, ...]:
    """``(scores (G, k), curvatures (G, k, k))`` of the rings: ``s_g = sum J^T r`` and
    ``H_g = sum J^T J`` over the residuals of ring ``g``.

    ``jac`` (N, C, k) and ``r`` (N, C) are the weighted residuals' (``sqrt(w) r``) and their
    Jacobian, 0 where a sample is left out; ``ring`` (N,) from :func:`incidence_rings`.
    """
    jac = np.asarray(jac, float)
    r = np.asarray(r, float)
    k = jac.shape[-1]
    scores, hessians = np.zeros((n_rings, k)), np.zeros((n_rings, k, k))
    np.add.at(scores, ring, np.einsum("nck,nc->nk", jac, r))
    np.add.at(hessians, ring, np.einsum("nck,ncl->nkl", jac, jac))
    return scores, hessians


def student_t_quantile(p: float, nu: float) -> float:
    """The ``p`` quantile of Student's t with ``nu`` degrees of freedom, by the Cornish-Fisher
    expansion in ``1 / nu`` about the normal quantile (Abramowitz & Stegun 1964, eq. 26.7.5): within
    4e-5 of the tables at ``nu = 7``, 0.3 % at ``nu = 2``. Without SciPy, whose ``stats`` module
    takes a second to import (most of a CLI fit)."""
    from statistics import NormalDist

    x = NormalDist().inv_cdf(p)
    g1 = (x**3 + x) / 4.0
    g2 = (5 * x**5 + 16 * x**3 + 3 * x) / 96.0
    g3 = (3 * x**7 + 19 * x**5 + 17 * x**3 - 15 * x) / 384.0
    g4 = (79 * x**9 + 776 * x**7 + 1482 * x**5 - 1920 * x**3 - 945 * x) / 92160.0
    return x + g1 / nu + g2 / nu**2 + g3 / nu**3 + g4 / nu**4


def small_cluster_factor(n_rings: int, level: float = LEVEL) -> float:
    """``(t_{G-1} / z)^2`` at the two-sided ``level``: the variance factor that makes normal
    intervals of the cluster covariance the Student-t intervals with ``G - 1`` degrees of freedom
    (Cameron & Miller 2015, sec. VI.C); 1.33 for the Cornell instrument's 8 rings at 90 %."""
    from statistics import NormalDist

    if n_rings < 2:
        return float("inf")
    q = 0.5 + 0.5 * level
    return float((student_t_quantile(q, n_rings - 1) / NormalDist().inv_cdf(q)) ** 2)


@dataclass(frozen=True)
class RingCovariance:
    """The delete-one-ring jackknife covariance (CV3) of :func:`ring_covariance`.

    ``covariance`` (k, k) includes :attr:`factor`, the small-cluster t factor; ``deltas`` (G, k)
    are the delete-one estimates' moves ``theta_(g) - theta_hat``; ``pinning`` (G,) marks the
    rings without which the rest no longer pins the parameters (their parameters' variance is then
    infinite: ``covariance`` holds inf on those rows and columns).
    """

    covariance: np.ndarray
    deltas: np.ndarray
    ring_theta_i: np.ndarray
    factor: float
    pinning: np.ndarray

    @property
    def n_rings(self) -> int:
        return int(self.ring_theta_i.size)


def jackknife_covariance(deltas: np.ndarray, ring_theta_i: np.ndarray) -> RingCovariance:
    """The CV3 covariance (module docstring) from the delete-one-ring estimates' moves
    ``d_g = theta_(g) - theta_hat`` (G, k), with the t factor of :func:`small_cluster_factor`,
    plus ``b b^T`` with ``b = (G - 1) mean_g d_g`` the jackknife's estimate of the fit's bias
    (Quenouille 1956; Efron & Tibshirani 1993, ch. 10): the root mean-squared error's width,
    centred on the fit. With few rings the fit of a misfitting model is biased against the
    optimum of every angle the instrument could measure (a curved ridge, the grazing rings pulling
    n up); on the misspecified case of ``scripts/calibration_posterior.py`` the widening moves the
    pooled 90 % coverage of 40 replicates from 90.0 to 91.3 % (n from 85 to 90 %). A row of NaN (a
    refit that failed) counts as a ring that pins the parameters: their variance is then
    infinite."""
    deltas = np.asarray(deltas, float)
    g = deltas.shape[0]
    pinning = ~np.all(np.isfinite(deltas), axis=1)
    d = np.where(pinning[:, None], 0.0, deltas)
    factor = small_cluster_factor(g)
    # the jackknife's estimate of the fit's bias, (G - 1) times the mean move (Quenouille 1956),
    # widens the covariance to the mean-squared error, as the noise's bias does in the posterior
    bias = (g - 1) * d.mean(axis=0)
    cov = factor * (g - 1) / g * (d.T @ d) + np.outer(bias, bias)
    if pinning.any():
        cov[:, :] = np.inf
    return RingCovariance(
        covariance=cov,
        deltas=deltas,
        ring_theta_i=np.asarray(ring_theta_i, float),
        factor=factor,
        pinning=pinning,
    )


def ring_covariance(scores: np.ndarray, hessians: np.ndarray, ring_theta_i: np.ndarray) -> RingCovariance:
    """:func:`jackknife_covariance` of the delete-one-ring estimates in their one-step form, from
    the rings' scores (G, k) and curvatures (G, k, k) at the least-squares optimum.

    ``theta_(g) = theta_hat + (H - H_g)^-1 s_g``: at the optimum ``sum_g s_g = 0``, so the table
    without ring g has the score ``-s_g`` there and one Gauss-Newton step moves it by that much.
    """
    scores = np.asarray(scores, float)
    hessians = np.asarray(hessians, float)
    g, k = scores.shape
    h = hessians.sum(axis=0)
    rest = h[None] - hessians
    deltas = np.full((g, k), np.nan)
    for i in range(g):
        # without a ring that alone pins a parameter the rest cannot be refitted: NaN, which the
        # jackknife counts as an infinite variance
        if np.all(np.isfinite(rest[i])) and np.linalg.cond(rest[i]) <= SINGULAR_COND:
            deltas[i] = np.linalg.solve(rest[i], scores[i])
    return jackknife_covariance(deltas, ring_theta_i)


#: The median of a chi-squared variable with one degree of freedom.
CHI2_1_MEDIAN = 0.454936423119572


def noise_scale(
    r: np.ndarray, g: np.ndarray, keep: np.ndarray, nn: np.ndarray, per_channel: bool
) -> np.ndarray:
    """Relative noise ``s`` (C,) from pseudo-residuals of ``r`` (N, C) with ``Var r = s^2 g^2``.

    The pseudo-residual ``e_i = r_i - (r_j + r_k) / 2`` of a sample and its two nearest
    neighbours ``nn`` (N, 2) (:func:`nearest_two`) cancels a misfit that is linear across them,
    and ``E e_i^2 = s^2 (g_i^2 + (g_j^2 + g_k^2) / 4)``. The median of the ratios over the samples,
    over :data:`CHI2_1_MEDIAN`: the few samples where the misfit bends sharply (the specular peak)
    do not move it, and dividing the sums rather than each ``e_i`` by its ``g`` would let the
    darkest samples, whose ``g`` is near 0, decide.
    """
    i = np.arange(r.shape[0])[: nn.shape[0]]
    j, k = nn[:, 0], nn[:, 1]
    both = keep[i] & keep[j] & keep[k]
    d2 = (r[i] - 0.5 * (r[j] + r[k])) ** 2
    gg = g[i] ** 2 + 0.25 * (g[j] ** 2 + g[k] ** 2)
    # a sample whose value barely moves its residual (g near 0: a dark value under the log loss)
    # says nothing of the noise, and its ratio overflows: only those within 1e12 of the largest g^2
    use = both & (gg > 1e-12 * float(np.max(gg, initial=0.0)))
    q = np.where(use, d2 / np.where(use, gg, 1.0), np.nan)
    if per_channel:
        med = np.array([np.median(q[use[:, c], c]) if use[:, c].any() else 0.0 for c in range(q.shape[1])])
    else:
        med = np.full(q.shape[1], np.median(q[use]) if use.any() else 0.0)
    return np.sqrt(np.where(np.isfinite(med), med, 0.0) / CHI2_1_MEDIAN)


def with_floor(cov: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``cov`` (k, k) made no narrower than ``floor`` (k, k, positive definite) in any direction:
    in the basis where ``floor`` is the identity (``L^-1 cov L^-T``, ``floor = L L^T``), the
    eigenvalues of ``cov`` below 1 are raised to 1. The jackknife of G rings pins at most G
    directions and holds the noise in each: where it comes out narrower than the noise alone (a
    direction it cannot see, with 8 rings and 8 RGB parameters), the noise's width stands."""
    if not np.all(np.isfinite(cov)):
        return cov
    try:
        low = np.linalg.cholesky(0.5 * (floor + floor.T))
    except np.linalg.LinAlgError:
        return cov
    m = np.linalg.solve(low, np.linalg.solve(low, cov).T)
    vals, vecs = np.linalg.eigh(0.5 * (m + m.T))
    if np.all(vals >= 1.0):
        return cov
    b = low @ vecs
    return (b * np.maximum(vals, 1.0)) @ b.T


@dataclass(frozen=True)
class MisfitCovariance:
    """What :func:`misfit_covariance` found: ``covariance`` (k, k) the ring jackknife, ``rings``
    how it was made, and the residual-structure test ``structure`` (:func:`structure_test`)."""

    covariance: np.ndarray
    rings: RingCovariance
    structure: StructureTest


def misfit_covariance(
    jac: np.ndarray,
    r: np.ndarray,
    keep: np.ndarray,
    wi: np.ndarray,
    structure: StructureTest,
    deltas: np.ndarray | None = None,
) -> MisfitCovariance | None:
    """The covariance of a least-squares fit that includes what its misfit does: the delete-one-ring
    jackknife.

    ``deltas`` (G, k): the refits without each ring, ``theta_(g) - theta_hat``, in the order of
    :func:`incidence_clusters` (:func:`jackknife_covariance`); None: their one-step linearisation
    (:func:`ring_covariance`) from ``jac`` (N, C, k) and ``r`` (N, C), the weighted residuals
    ``sqrt(w) r`` and their Jacobian in the k identified free parameters, where ``keep`` (N, C).
    ``structure``: the test of :func:`structure_test` that asked for it. G rings pin at most G
    directions: with 8 rings and 8 RGB parameters the covariance can be singular (its marginal
    variances stay right; the posterior gives its degenerate directions the noise's width,
    :func:`with_floor`). None when the table has fewer than :data:`MIN_RINGS` rings or no parameter.
    """
    ring, ring_theta = incidence_clusters(wi)
    if ring_theta.size < MIN_RINGS or np.shape(jac)[-1] == 0:
        return None
    if deltas is None:
        jac = np.where(keep[..., None], np.asarray(jac, float), 0.0)
        r = np.where(keep, np.asarray(r, float), 0.0)
        scores, hessians = ring_pieces(jac, r, ring, ring_theta.size)
        rings = ring_covariance(scores, hessians, ring_theta)
    else:
        rings = jackknife_covariance(deltas, ring_theta)
    return MisfitCovariance(covariance=rings.covariance, rings=rings, structure=structure)
