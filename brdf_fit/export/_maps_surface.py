"""The per-texel conversion of the map exports: exact where few materials, else a response surface.

The single-material conversion of a target (:func:`.gltf.gltf_conversions`,
:func:`.materialx.openpbr_conversions`, :func:`.materialx_conductor.conductor_conversions`) is a
search over the scene's directions, about 0.1 s per material for glTF and 1 s for MaterialX even
when many are searched together: too slow for every texel of a large map. :func:`convert_texels`
therefore

- converts every distinct texel exactly when there are at most ``samples`` of them (a map of a
  few materials);
- otherwise converts ``samples`` texels exactly and fits to them, for each converted value, a
  response surface (Box & Wilson 1951, "On the experimental attainment of optimum conditions",
  J. R. Stat. Soc. B 13(1)): a least-squares polynomial of total degree 1 to 3 in the coordinates
  below (scaled to [-1, 1] over the converged texels), or the value of the nearest sample,
  whichever has the smallest leave-one-out error (the error of predicting each sample from the
  others, exact for least squares through the hat matrix: Hastie, Tibshirani & Friedman 2009,
  *The Elements of Statistical Learning*, 2nd ed., section 7.10, eq. 7.52). The sampled texels
  keep their exact values, the others take the surface's, clipped to the value's range;
  ``held_out`` texels more, not sampled, are converted exactly to check it.

The samples. Half are spread over the coordinates by farthest-point sampling (over a random
subset of the converged texels and each coordinate's extremes); the other half go to the regimes
(below) in proportion to their texels times their first surfaces' leave-one-out error, each share
spread the same way, away from the samples so far.

The regimes. A value held at a bound of its range (the MaterialX gain at ``1 / max Ks``, which
keeps ``g Ks <= 1``) is smooth on either side of where the bound takes over, but the meeting is a
kink, which one polynomial smooths over (an error of 0.01 in the roughness there). So each texel
is placed, for each value some sample holds at a bound, below, within or above the range (where a
surface fitted to the samples within the range, extrapolated, puts it), and each regime gets its
own surfaces; the value at a bound is the bound.

The coordinates are the parameters the conversions depend on, measured on maps of random m
(0.1-0.4), n (1.4-1.6) and per-channel Kd (0.1-0.5) and Ks (0.2-0.8): log m, n, ``max Ks``, the
two smaller ratios ``Ks_c / max Ks`` (sorted: the conversions treat the channels alike), the mean
Kd, and log k for a conductor. Over those maps the glTF roughness moves by 0.2 with m, up to 0.07
with the Ks ratios (glTF's specular colour scales F0 only, so a coloured Ks changes the lobe's
shape), 0.005 with n, 0.003 with Kd and 0.002 with ``max Ks``; the colour of Kd at a given mean
changes it by less than 1e-4. The surface of 128 samples is then within 0.001 of the exact glTF
roughness on 768 such texels; for MaterialX, within 0.003 of the roughness and 0.05 of the gain
(the gain within its range is the harder part). A coordinate that does not vary over the
converged texels is left out.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from brdf_fit.export._maps import Texels

__all__ = [
    "HELD_OUT_TEXELS",
    "SURFACE_TEXELS",
    "TexelConversion",
    "convert_texels",
    "surface_coordinates",
    "value_ranges",
]

#: Texels converted exactly for the surface (and the most texels converted all exactly).
SURFACE_TEXELS = 128
#: Texels not sampled, converted exactly to check the surface, at most.
HELD_OUT_TEXELS = 32
#: Candidates of the farthest-point sampling, at most (plus each coordinate's extremes).
CANDIDATES = 20000
#: Polynomial degrees tried; a degree needs at least ``SAMPLES_PER_TERM`` samples per term.
DEGREES = (1, 2, 3)
SAMPLES_PER_TERM = 1.3
#: Samples a regime needs for a surface of its own (else the surface of all samples serves it).
MIN_REGIME_SAMPLES = 8
CHUNK = 65536  # texels evaluated at once


@dataclass(frozen=True)
class TexelConversion:
    """The converted values per texel (``values``: ``{name: (H, W)}``) and how they were obtained
    (``report``, the ``surface`` of ``conversion.json``)."""

    values: dict[str, np.ndarray]
    report: dict[str, Any]


def surface_coordinates(texels: Texels) -> tuple[list[str], np.ndarray]:
    """The coordinates of the surface (module doc): their names and the array (H, W, d)."""
    ks_max = np.max(texels.ks, axis=-1)
    safe = np.where(ks_max > 0, ks_max, 1.0)[..., None]
    ratios = np.sort(np.where(ks_max[..., None] > 0, texels.ks / safe, 1.0), axis=-1)
    coords = {
        "log m": np.log(texels.m),
        "n": texels.n,
        "max Ks": ks_max,
        "second Ks / max Ks": ratios[..., 1],
        "least Ks / max Ks": ratios[..., 0],
        "mean Kd": np.mean(texels.kd, axis=-1),
    }
    if texels.k is not None:
        coords["log k"] = np.log(np.maximum(texels.k, 1e-6))  # k = 0: a dielectric's, finite here
    return list(coords), np.stack(list(coords.values()), axis=-1)


def value_ranges(texels: Texels) -> Callable[[str, np.ndarray], tuple[Any, Any]]:
    """The ``bounds`` of :func:`convert_texels` for the targets' values: a roughness's
    :data:`.conversion.ROUGHNESS_RANGE`; the MaterialX gain's per texel, ``g Ks <= 1`` where Ks
    allows (:func:`.conversion.gain_bounds`)."""
    from brdf_fit.export._conversion import ROUGHNESS_RANGE, gain_bounds

    lo, hi = gain_bounds(np.max(texels.ks, axis=-1).reshape(-1))

    def bounds(name: str, idx: np.ndarray) -> tuple[Any, Any]:
        return (lo[idx], hi[idx]) if name == "specular_gain" else ROUGHNESS_RANGE

    return bounds


def roughness_and_gain(
    texels: Texels, scene: Any, conversions: Callable[[list], list], **surface: int
) -> tuple[np.ndarray, np.ndarray, Any]:
    """``(specular_roughness, specular_gain, the conversion)`` of every texel by ``conversions``
    (the OpenPBR or the conductor graph's, of a list of plans) through :func:`convert_texels`."""
    from brdf_fit.export._maps import texel_plans

    def convert(idx: np.ndarray) -> dict[str, np.ndarray]:
        cs = conversions(texel_plans(texels, idx, scene))
        return {
            "specular_roughness": np.array([c.specular_roughness for c in cs]),
            "specular_gain": np.array([c.specular_gain for c in cs]),
        }

    conv = convert_texels(texels, convert, value_ranges(texels), **surface)
    return conv.values["specular_roughness"], conv.values["specular_gain"], conv


def _parameters(texels: Texels) -> np.ndarray:
    """Each texel's parameters in one row, (H, W, p): equal rows convert alike."""
    stack = [texels.m[..., None], texels.n[..., None], texels.kd, texels.ks]
    if texels.k is not None:
        stack.append(texels.k[..., None])
    return np.concatenate(stack, axis=-1)


def _distinct(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)``: the index of each distinct row's first occurrence, and of each row's."""
    keys = np.ascontiguousarray(rows).view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1])))[:, 0]
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


def convert_texels(
    texels: Texels,
    convert: Callable[[np.ndarray], dict[str, np.ndarray]],
    bounds: Callable[[str, np.ndarray], tuple[np.ndarray, np.ndarray]],
    *,
    samples: int = SURFACE_TEXELS,
    held_out: int = HELD_OUT_TEXELS,
    seed: int = 0,
) -> TexelConversion:
    """Every texel's converted values (module doc).

    ``convert(idx)`` returns the exact conversion of the texels of flat indices ``idx`` (row-major),
    ``{name: values (len(idx),)}`` (the target's single-material conversion of each texel's plan,
    :func:`.maps.texel_plans`); ``bounds(name, idx)`` the range of value ``name`` at those texels
    (arrays, or floats), within which the surface's values are clipped.
    """
    height, width = texels.shape
    params = _parameters(texels).reshape(height * width, -1)
    converged = np.flatnonzero(texels.converged.reshape(-1))
    rng = np.random.default_rng(seed)
    names, coords = surface_coordinates(texels)
    coords = coords.reshape(height * width, -1)

    def exact(idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, float) for k, v in convert(np.asarray(idx, int)).items()}

    probe = rng.permutation(converged)[: 4 * samples]  # many distinct there: no need to count them all
    few = len(_distinct(params[probe])[0]) <= samples and len(_distinct(params[converged])[0]) <= samples
    values: dict[str, np.ndarray] = {}
    if few:
        # few materials: each distinct texel exactly (those not converged hold the medians)
        first, inverse = _distinct(params)
        got = exact(first)
        for k, v in got.items():
            values[k] = v[inverse].reshape(height, width)
        report = {
            "method": "exact",
            "why": f"at most {samples} distinct texels: each converted by the single-material conversion",
            "texels_converted_exactly": len(first),
            "leave_one_out_max_abs": {k: 0.0 for k in got},
            "held_out_max_abs": {k: 0.0 for k in got},
            "held_out_texels": 0,
        }
        return TexelConversion(values, report)

    varying = np.ptp(coords[converged], axis=0) > 1e-9 * np.maximum(
        1.0, np.abs(coords[converged]).max(axis=0)
    )
    used = [n for n, v in zip(names, varying, strict=True) if v]
    x = coords[:, varying]
    lo, hi = x[converged].min(axis=0), x[converged].max(axis=0)
    unit = (x - lo) / (hi - lo)  # [0, 1] over the converged texels
    z = 2.0 * unit - 1.0  # [-1, 1]: the polynomials' variable
    all_idx = np.arange(height * width)
    # first half of the samples spread over the coordinates, the second half over the regimes
    # (below) in proportion to their texels and their first surfaces' error
    first = _farthest_points(unit, converged, samples // 2, rng)
    got1 = exact(first)
    ranges = {k: tuple(np.broadcast_to(b, all_idx.shape) for b in bounds(k, all_idx)) for k in got1}
    second = _second_samples(z, unit, converged, first, got1, ranges, samples - len(first), rng)
    pick = np.concatenate([first, second])
    rest = np.setdiff1d(converged, pick, assume_unique=False)
    check = rng.choice(rest, size=min(held_out, len(rest)), replace=False) if len(rest) else rest
    got2 = (
        exact(np.concatenate([second, check])) if len(second) + len(check) else {k: np.zeros(0) for k in got1}
    )
    fit_values = {k: np.concatenate([got1[k], got2[k][: len(second)]]) for k in got1}
    check_values = {k: got2[k][len(second) :] for k in got1}
    got = got1
    texel_regime, sample_regime, bounded = _regimes(z, pick, fit_values, ranges)
    surfaces: dict[str, dict[tuple, _Surface]] = {}
    for k, v in fit_values.items():
        out = np.empty(height * width)
        surfaces[k] = {}
        for regime in sorted(set(map(tuple, texel_regime))):
            where = np.flatnonzero(np.all(texel_regime == regime, axis=1))
            state = dict(zip(bounded, regime, strict=True)).get(k, 0)
            if state:  # at a bound of its range in this regime
                out[where] = ranges[k][0 if state < 0 else 1][where]
                continue
            mine = np.all(sample_regime == regime, axis=1)
            surface = _fit(z[pick[mine]], v[mine]) if np.sum(mine) >= MIN_REGIME_SAMPLES else None
            if surface is None:  # too few samples of the regime: the surface of them all
                surface = surfaces[k].get(("all",)) or _fit(z[pick], v)
                surfaces[k][("all",)] = surface
            else:
                surfaces[k][regime] = surface
            for start in range(0, len(where), CHUNK):
                rows = where[start : start + CHUNK]
                out[rows] = surface.predict(z[rows])
        out = np.clip(out, *ranges[k])
        out[pick] = v  # the samples keep their exact values
        values[k] = out
    held = {k: float(np.max(np.abs(values[k][check] - check_values[k]))) if len(check) else None for k in got}
    for k, v in check_values.items():
        values[k][check] = v
    for k in values:
        values[k] = values[k].reshape(height, width)

    def regime_name(k: str, regime: tuple) -> str:
        if regime == ("all",):
            return "all samples"
        states = {-1: "at its lower bound", 0: "within its range", 1: "at its upper bound"}
        return "; ".join(f"{b} {states[st]}" for b, st in zip(bounded, regime, strict=True)) or "all samples"

    report = {
        "method": "response surface",
        "why": (
            f"more than {samples} distinct texels: {len(pick)} converted exactly (farthest-point samples "
            "over the coordinates), the others from a surface fitted to them (the method of the smallest "
            "leave-one-out error), one per regime of the values at a bound of their range"
        ),
        "coordinates": used,
        "coordinate_range": {n: [float(a), float(b)] for n, a, b in zip(used, lo, hi, strict=True)},
        "texels_converted_exactly": int(len(pick) + len(check)),
        "surfaces": {
            k: {regime_name(k, r): s.describe() for r, s in regs.items()} for k, regs in surfaces.items()
        },
        "leave_one_out_max_abs": {
            k: max((s.loo_max for s in regs.values()), default=0.0) for k, regs in surfaces.items()
        },
        "held_out_max_abs": held,
        "held_out_texels": len(check),
    }
    return TexelConversion(values, report)


def _second_samples(
    z: np.ndarray,
    unit: np.ndarray,
    converged: np.ndarray,
    first: np.ndarray,
    values: dict[str, np.ndarray],
    ranges: dict[str, tuple],
    k: int,
    rng,
) -> np.ndarray:
    """``k`` more samples, shared among the regimes (:func:`_regimes`) of the first samples' surfaces
    in proportion to each regime's converged texels times its surfaces' largest leave-one-out
    error (relative to the values' spread; a regime of too few samples for a surface counts as
    error 1), each share spread by farthest-point sampling away from the samples so far."""
    texel_regime, sample_regime, bounded = _regimes(z, first, values, ranges)
    regimes = sorted(set(map(tuple, texel_regime[converged])))
    weights, pools = [], []
    for regime in regimes:
        pool = converged[np.all(texel_regime[converged] == regime, axis=1)]
        mine = np.all(sample_regime == regime, axis=1)
        error = 1.0
        if np.sum(mine) >= MIN_REGIME_SAMPLES:
            error = 0.0
            states = dict(zip(bounded, regime, strict=True))
            for key, v in values.items():
                spread = np.ptp(v[mine])
                if states.get(key, 0) == 0 and spread > 0:
                    error = max(error, _fit(z[first[mine]], v[mine]).loo_max / spread)
        weights.append(len(pool) * error)
        pools.append(pool)
    total = sum(weights)
    if total <= 0:
        return _farthest_points(unit, converged, k, rng, fixed=first)
    shares = np.floor(k * np.asarray(weights) / total).astype(int)
    shares[int(np.argmax(weights))] += k - int(np.sum(shares))
    chosen = [first]
    for share, pool in zip(shares, pools, strict=True):
        chosen.append(_farthest_points(unit, pool, int(share), rng, fixed=np.concatenate(chosen)))
    left = k - sum(len(c) for c in chosen[1:])  # a regime of fewer texels than its share: to the others
    chosen.append(_farthest_points(unit, converged, left, rng, fixed=np.concatenate(chosen)))
    return np.concatenate(chosen[1:])


def _regimes(
    z: np.ndarray, pick: np.ndarray, values: dict[str, np.ndarray], ranges: dict[str, tuple]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(of each texel, of each sample, the values that reach a bound)``: the regime of a texel is,
    for each value some sample holds at a bound of its range (the MaterialX gain at ``1 / max Ks``,
    say), whether it lies below (-1), within (0) or above (1) the range; each regime is smooth,
    their meeting a kink that one polynomial smooths over. A sample's regime is its exact values';
    a texel's is that of a surface fitted to the samples within the range, extrapolated."""
    states, bounded = {}, []
    for k, v in values.items():
        lo, hi = (b[pick] for b in ranges[k])
        tol = 1e-9 * np.maximum(np.abs(v), 1.0)
        st = np.where(v <= lo + tol, -1, np.where(v >= hi - tol, 1, 0))
        if np.any(st != 0):
            states[k] = st
            bounded.append(k)
    texel = np.zeros((len(z), len(bounded)), int)
    sample = np.zeros((len(pick), len(bounded)), int)
    for j, k in enumerate(bounded):
        sample[:, j] = states[k]
        inside = states[k] == 0
        if np.sum(inside) < MIN_REGIME_SAMPLES:  # (nearly) every sample at a bound: all texels there
            texel[:, j] = np.sign(np.sum(states[k])) or 1
            continue
        surface = _fit(z[pick[inside]], values[k][inside])
        lo, hi = ranges[k]
        for start in range(0, len(z), CHUNK):
            rows = slice(start, start + CHUNK)
            free = surface.predict(z[rows])
            texel[rows, j] = np.where(free <= lo[rows], -1, np.where(free >= hi[rows], 1, 0))
        texel[pick, j] = states[k]
    return texel, sample, bounded


def _farthest_points(
    unit: np.ndarray, pool: np.ndarray, k: int, rng, fixed: np.ndarray | None = None
) -> np.ndarray:
    """``k`` distinct texels (flat indices) of ``pool`` spread over the coordinates ``unit`` (T, d),
    away from each other and from the texels ``fixed``: farthest-point sampling over a random subset
    of the pool and each coordinate's extremes."""
    if k <= 0 or len(pool) == 0:
        return np.zeros(0, int)
    extremes = np.concatenate([pool[np.argmin(unit[pool], axis=0)], pool[np.argmax(unit[pool], axis=0)]])
    candidates = np.unique(np.concatenate([extremes, rng.permutation(pool)[:CANDIDATES]]))
    points = unit[candidates]
    if fixed is None or len(fixed) == 0:
        chosen = [int(np.argmin(points[:, 0]))]
        dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    else:
        chosen = []
        dist = np.min(np.linalg.norm(points[:, None, :] - unit[fixed][None, :, :], axis=-1), axis=1)
    while len(chosen) < min(k, len(candidates)):
        j = int(np.argmax(dist))
        if dist[j] <= 0:  # the rest repeat chosen points
            break
        chosen.append(j)
        dist = np.minimum(dist, np.linalg.norm(points - points[j], axis=1))
    return candidates[np.array(chosen, int)]


class _Surface:
    """A polynomial of total degree ``degree`` in the coordinates (scaled to [-1, 1]), or the
    nearest sample's value (``degree`` None)."""

    def __init__(
        self, degree: int | None, x: np.ndarray, y: np.ndarray, coef: np.ndarray | None, loo_max: float
    ):
        self.degree, self.x, self.y, self.coef, self.loo_max = degree, x, y, coef, loo_max

    def predict(self, x: np.ndarray) -> np.ndarray:
        if self.degree is None:
            d = np.sum((x[:, None, :] - self.x[None, :, :]) ** 2, axis=-1)
            return self.y[np.argmin(d, axis=1)]
        return _terms(x, self.degree) @ self.coef

    def describe(self) -> dict[str, Any]:
        if self.degree is None:
            return {"kind": "nearest sample", "leave_one_out_max_abs": self.loo_max}
        return {
            "kind": f"polynomial of total degree {self.degree}",
            "terms": len(self.coef),
            "leave_one_out_max_abs": self.loo_max,
        }


def _terms(x: np.ndarray, degree: int) -> np.ndarray:
    """The monomials of total degree <= ``degree`` of the columns of ``x`` (T, d): (T, terms)."""
    cols = [np.ones(len(x))]
    for d in range(1, degree + 1):
        for combo in itertools.combinations_with_replacement(range(x.shape[1]), d):
            cols.append(np.prod(x[:, combo], axis=1))
    return np.stack(cols, axis=1)


def _fit(x: np.ndarray, y: np.ndarray) -> _Surface:
    """The surface of the smallest leave-one-out error over ``(x, y)`` (module doc)."""
    d = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d, np.inf)
    best = _Surface(None, x, y, None, float(np.max(np.abs(y[np.argmin(d, axis=1)] - y))))
    for degree in DEGREES:
        a = _terms(x, degree)
        if a.shape[1] * SAMPLES_PER_TERM > len(y):
            break
        q, r = np.linalg.qr(a)
        if np.min(np.abs(np.diag(r))) < 1e-10 * np.max(np.abs(np.diag(r))):
            continue  # a coordinate's samples do not determine this degree
        coef = np.linalg.solve(r, q.T @ y)
        leverage = np.sum(q * q, axis=1)
        loo = (a @ coef - y) / np.maximum(1.0 - leverage, 1e-12)
        loo_max = float(np.max(np.abs(loo)))
        if loo_max < best.loo_max:
            best = _Surface(degree, x, y, coef, loo_max)
    return best
