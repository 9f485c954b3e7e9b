"""Synthetic measurements: sample any model ``f(wi, wo) -> (N, C)`` at real instruments' geometries.

Geometries (each returns ``(wi, wo)``, unit vectors of shape (N, 3), local frame with +z the normal):

- :func:`cornell_geometry`: the 1439 (wi, wo) pairs of the Cornell PCG files, read from a real file
  when the shared data is found, else rebuilt from the grid described below (the two agree to the
  files' printed precision, 5e-7 rad; ``tests/test_synthetic.py`` checks it). Both come in one
  canonical order (sorted by theta_i, theta_s, phi_s), so results do not depend on the machine.
- :func:`inplane_sweep`: goniometer sweeps in the plane of incidence.
- :func:`random_pairs`: independent uniform or cosine-weighted hemisphere directions.
- :func:`merl_grid`: the MERL half/difference grid (see :mod:`data_loaders.merl`).
- :func:`half_diff_pairs`: a designed capture, every pair of a grid of half angles and one of
  difference angles (Rusinkiewicz 1998), at one azimuth.

:func:`measure` evaluates the model there and adds seeded noise (log-normal, Gaussian, outliers,
growth toward grazing angles); the true parameters and the noise travel in the metadata.

The Cornell grid (reconstructed from the files; SOURCE.md): theta_i = 10, 20, ..., 80 deg at
phi_i = 0; viewer rings theta_s = 0, 8.11, 16.26, 24.50, 32.86, 41.41, 50.21, 59.34, 68.90,
79.05 deg; ring k >= 1 has azimuths phi_s = -pi + j pi / (4k), j = 0..4k (j = 0 written as +pi,
the mirror side), i.e. half of a ring of 8k points, on one side of the plane of incidence. Left out:
every viewer direction within 16.9 deg of the light (the retro-reflection zone the source blocks:
in the files the largest gap is 16.74 deg, the closest kept point is 17.04 deg) and one point,
(theta_i, theta_s, phi_s) = (80, 79.05, -175) deg. That is 1520 - 80 - 1 = 1439 pairs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .angles import directions_from_angles
from .errors import LoaderError
from .table import BRDFTable

__all__ = [
    "CAPTURE_THETA_D_DEG",
    "CAPTURE_THETA_H_DEG",
    "CORNELL_THETA_I_DEG",
    "CORNELL_THETA_S_RAD",
    "Noise",
    "cornell_angles",
    "cornell_geometry",
    "half_diff_pairs",
    "inplane_sweep",
    "measure",
    "merl_grid",
    "random_pairs",
]

CORNELL_THETA_I_DEG = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0)
#: The viewer rings as printed in the files (radians, 6 decimals).
CORNELL_THETA_S_RAD = (
    0.0,
    0.141539,
    0.283794,
    0.427512,
    0.573513,
    0.722734,
    0.876298,
    1.035612,
    1.202528,
    1.379634,
)
_CORNELL_RETRO_GAP_DEG = 16.9
_CORNELL_MISSING_DEG = ((80.0, 9, -175.0),)  # (theta_i, ring index, phi_s) absent from the files

ModelFn = Callable[[np.ndarray, np.ndarray], Any]


def _sort_angles(a: np.ndarray) -> np.ndarray:
    # canonical order: theta_i, then theta_s, then phi_s (rounded so printed and exact values sort alike)
    r = np.round(a, 4)
    return a[np.lexsort((r[:, 3], r[:, 2], r[:, 0]))]


def _cornell_angles_embedded() -> np.ndarray:
    rows = []
    for ti_deg in CORNELL_THETA_I_DEG:
        ti = math.radians(ti_deg)
        for k, ts in enumerate(CORNELL_THETA_S_RAD):
            phis = (
                [0.0]
                if k == 0
                else [math.pi] + [-math.pi + j * math.pi / (4 * k) for j in range(1, 4 * k + 1)]
            )
            for ps in phis:
                rows.append((ti, 0.0, ts, ps))
    a = np.asarray(rows)
    wi = directions_from_angles(a[:, 0], a[:, 1])
    wo = directions_from_angles(a[:, 2], a[:, 3])
    gap = np.degrees(np.arccos(np.clip((wi * wo).sum(axis=1), -1.0, 1.0)))
    keep = gap >= _CORNELL_RETRO_GAP_DEG
    for ti_deg, ring, ps_deg in _CORNELL_MISSING_DEG:
        keep &= ~(
            np.isclose(a[:, 0], math.radians(ti_deg))
            & np.isclose(a[:, 2], CORNELL_THETA_S_RAD[ring])
            & np.isclose(a[:, 3], math.radians(ps_deg))
        )
    return _sort_angles(a[keep])


def _find_cornell_file() -> Path | None:
    from .paths import measured_data_dir

    d = measured_data_dir()
    if d is None:
        return None
    for name in ("krylon_blue.astm", "garnet_red.astm", "acryl_blue.astm"):
        p = d / "cornell-pcg" / name
        if p.is_file():
            return p
    return None


def cornell_angles(source: str | os.PathLike[str] = "auto") -> tuple[np.ndarray, str]:
    """``(theta_i, phi_i, theta_s, phi_s)`` in radians, shape (1439, 4), canonical order, and where from.

    ``source``: ``"auto"`` (a real Cornell file if the shared data is found, else the embedded
    grid), ``"embedded"``, ``"file"`` (a real file, error if not found) or a path to an ASTM file.
    """
    path: Path | None
    if source == "embedded":
        return _cornell_angles_embedded(), "embedded"
    if source in ("auto", "file"):
        path = _find_cornell_file()
        if path is None:
            if source == "file":
                from .paths import missing_data_hint

                raise LoaderError("no Cornell PCG file found", expected=missing_data_hint())
            return _cornell_angles_embedded(), "embedded"
    else:
        path = Path(source)
    from .cornell import read_astm_angles

    return _sort_angles(read_astm_angles(path)), f"file:{path.name}"


def cornell_geometry(source: str | os.PathLike[str] = "auto") -> tuple[np.ndarray, np.ndarray]:
    """The (wi, wo) pairs of the Cornell PCG gonioreflectometer files, shape (1439, 3) each.

    See :func:`cornell_angles` for ``source`` and the module docstring for the grid.
    """
    a, _ = cornell_angles(source)
    return directions_from_angles(a[:, 0], a[:, 1]), directions_from_angles(a[:, 2], a[:, 3])


def inplane_sweep(
    theta_i_deg: ArrayLike, theta_o_deg: ArrayLike, *, specular_side: str = "positive"
) -> tuple[np.ndarray, np.ndarray]:
    """Every (theta_i, theta_o) pair in the plane of incidence (wi at phi = 0), shape (len_i * len_o, 3).

    ``theta_o_deg`` is signed: with ``specular_side="positive"`` (default) theta_o > 0 lies on the
    mirror side (phi_o = 180 deg), so the mirror direction of theta_i is theta_o = +theta_i;
    theta_o < 0 is on the light's side (phi_o = 0). ``"negative"`` flips that (the convention of
    ``brdf-fit eval``'s built-in grid). Angles in [0, 90] for theta_i, [-90, 90] for theta_o.
    Rows: theta_i outer, theta_o inner.
    """
    ti = np.atleast_1d(np.asarray(theta_i_deg, dtype=float)).reshape(-1)
    to = np.atleast_1d(np.asarray(theta_o_deg, dtype=float)).reshape(-1)
    if specular_side not in ("positive", "negative"):
        raise LoaderError(f"specular_side={specular_side!r}", expected="'positive' or 'negative'")
    if not (np.isfinite(ti).all() and (ti >= 0).all() and (ti <= 90).all()):
        raise LoaderError(f"theta_i_deg {ti.tolist()}", expected="angles in [0, 90] degrees")
    if not (np.isfinite(to).all() and (np.abs(to) <= 90).all()):
        raise LoaderError(f"theta_o_deg {to.tolist()}", expected="signed angles in [-90, 90] degrees")
    tii, too = np.meshgrid(ti, to, indexing="ij")
    tii, too = tii.reshape(-1), too.reshape(-1)
    mirror = too > 0 if specular_side == "positive" else too < 0
    wi = directions_from_angles(tii, np.zeros_like(tii), degrees=True)
    wo = directions_from_angles(np.abs(too), np.where(mirror, 180.0, 0.0), degrees=True)
    return wi, wo


def _hemisphere(rng: np.random.Generator, n: int, cosine: bool) -> np.ndarray:
    u1, u2 = rng.random(n), rng.random(n)
    phi = 2 * math.pi * u2
    if cosine:  # Malley's method: pdf cos(theta)/pi
        r = np.sqrt(u1)
        z = np.sqrt(1.0 - u1)
    else:  # uniform in solid angle: pdf 1/(2 pi)
        z = u1
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))  # clamp: rounding can make 1 - z^2 slightly < 0
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def random_pairs(n: int, seed: int = 0, cosine_weighted: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``n`` independent (wi, wo) pairs on the upper hemisphere, uniform or cosine-weighted, seeded."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise LoaderError(f"n = {n!r}", expected="a positive integer")
    rng = np.random.default_rng(seed)
    wi = _hemisphere(rng, int(n), cosine_weighted)
    wo = _hemisphere(rng, int(n), cosine_weighted)
    return wi, wo


#: A capture of 64 images (:func:`half_diff_pairs`): half angles dense where a lobe of m >= 0.1
#: peaks (its width is about arctan m, 6 deg at m = 0.1) and out to where the diffuse term alone
#: is seen; difference angles from near-normal to grazing incidence, where the Fresnel factor
#: separates n from ks.
CAPTURE_THETA_H_DEG = (0, 2, 4, 6, 8, 10, 13, 16, 20, 24, 29, 35, 42, 50, 60, 72)
CAPTURE_THETA_D_DEG = (10, 40, 65, 80)


def half_diff_pairs(
    theta_h_deg: ArrayLike = CAPTURE_THETA_H_DEG,
    theta_d_deg: ArrayLike = CAPTURE_THETA_D_DEG,
    phi_d_deg: float = 90.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Every (theta_h, theta_d) pair of the two grids at one phi_d, as (wi, wo), shape (Nh Nd, 3).

    The half vector is tilted by theta_h in the plane phi = 0 and wi, wo lie at theta_d from it
    (Rusinkiewicz, S. 1998, "A New Change of Variables for Efficient BRDF Representation",
    Eurographics Workshop on Rendering, section 3; :func:`data_loaders.merl.half_diff_to_directions`).
    At phi_d = 90 deg both directions have cos theta = cos theta_h cos theta_d, so every pair
    with theta_h, theta_d < 90 deg is above the horizon; other azimuths may put one below, which
    is refused. The defaults are a 64-image capture that determines every parameter of a
    Cook-Torrance lobe of m >= 0.1 (:data:`CAPTURE_THETA_H_DEG`). Rows: theta_h outer.
    """
    from .merl import half_diff_to_directions

    th = np.atleast_1d(np.asarray(theta_h_deg, dtype=float)).reshape(-1)
    td = np.atleast_1d(np.asarray(theta_d_deg, dtype=float)).reshape(-1)
    for name, a in (("theta_h_deg", th), ("theta_d_deg", td)):
        if not (a.size and np.isfinite(a).all() and (a >= 0).all() and (a < 90).all()):
            raise LoaderError(f"{name} {a.tolist()}", expected="angles in [0, 90) degrees")
    if not math.isfinite(phi_d_deg):
        raise LoaderError(f"phi_d_deg {phi_d_deg!r}", expected="a finite angle in degrees")
    hh, dd = np.meshgrid(np.radians(th), np.radians(td), indexing="ij")
    wi, wo = half_diff_to_directions(
        hh.reshape(-1), dd.reshape(-1), np.full(hh.size, math.radians(phi_d_deg))
    )
    low = np.flatnonzero((wi[:, 2] <= 0) | (wo[:, 2] <= 0))
    if low.size:
        k = int(low[0])
        raise LoaderError(
            f"(theta_h, theta_d, phi_d) = ({th[k // td.size]:g}, {td[k % td.size]:g}, {phi_d_deg:g}) deg "
            "puts a direction at or below the horizon",
            expected="theta_h + theta_d < 90 deg, or phi_d = 90 deg",
        )
    return wi, wo


def merl_grid(step: int | Sequence[int] = 1, *, position: str = "center") -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo) at the MERL cells (every ``step``-th in theta_h, theta_d, phi_d), above the horizon.

    See :func:`data_loaders.merl.merl_directions`; ``step=1`` is the full grid (about 1.2 M pairs).
    """
    from .merl import merl_directions

    wi, wo, _ = merl_directions(step=step, position=position)
    return wi, wo


@dataclass(frozen=True)
class Noise:
    """Noise model of :func:`measure` (all parts optional, applied in this order).

    - ``lognormal``: multiplicative, ``f * exp(s z)`` with z standard normal: the median is f and
      log(value / f) has standard deviation s (about the relative error for small s).
    - ``gaussian``: additive, standard deviation in 1/sr (can make values negative; they are kept).
    - ``grazing``: both standard deviations grow as ``1 + grazing * (1 / c - 1)`` with
      ``c = max(min(cos_i, cos_o), 0.05)`` (x2 at c = 0.5 for grazing = 1).
    - ``outliers``: that fraction of rows is multiplied or divided (at random) by ``outlier_factor``.
    """

    lognormal: float = 0.0
    gaussian: float = 0.0
    grazing: float = 0.0
    outliers: float = 0.0
    outlier_factor: float = 3.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise LoaderError(f"noise {k} = {v!r}", expected="a finite number >= 0")
        if self.outliers > 1:
            raise LoaderError(f"noise outliers = {self.outliers!r}", expected="a fraction in [0, 1]")
        if self.outlier_factor < 1:
            raise LoaderError(f"noise outlier_factor = {self.outlier_factor!r}", expected=">= 1")


def _as_noise(noise: Noise | dict | None) -> Noise | None:
    if noise is None or isinstance(noise, Noise):
        return noise
    if isinstance(noise, dict):
        unknown = set(noise) - set(Noise.__dataclass_fields__)
        if unknown:
            raise LoaderError(
                f"unknown noise keys {sorted(unknown)}", expected=f"{list(Noise.__dataclass_fields__)}"
            )
        return Noise(**noise)
    raise LoaderError(
        f"noise of type {type(noise).__name__}", expected="None, a dict or data_loaders.synthetic.Noise"
    )


def measure(
    model_fn: ModelFn,
    wi: ArrayLike,
    wo: ArrayLike,
    channels: Sequence[Any],
    *,
    noise: Noise | dict | None = None,
    seed: int = 0,
    true_params: dict | None = None,
    name: str = "synthetic",
    geometry: str | None = None,
) -> BRDFTable:
    """A synthetic measurement: ``model_fn(wi, wo)`` (shape (N, C) or (N,), 1/sr) plus seeded noise.

    The table's ``sigma`` is the noise model's standard deviation per sample (first order for the
    log-normal part: ``f s``); None without noise. Metadata: ``true_params``, ``noise``, ``seed``,
    ``outlier_rows``, ``geometry``. The same arguments give the same table on every machine.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    nz = _as_noise(noise)
    f = np.asarray(model_fn(wi, wo), dtype=np.float64)
    n = wi.shape[0] if wi.ndim == 2 else -1
    if f.ndim == 1:
        f = f[:, None]
    if f.ndim != 2 or f.shape[0] != n:
        raise LoaderError(
            f"model_fn returned shape {f.shape} for {n} direction pairs", expected=f"({n}, C) or ({n},)"
        )
    if not np.isfinite(f).all():
        r, k = np.argwhere(~np.isfinite(f))[0]
        raise LoaderError(
            f"model_fn returned {float(f[r, k])!r} at row {r}, channel {k} "
            f"(wi={wi[r].tolist()}, wo={wo[r].tolist()})",
            expected="finite model values",
        )
    meta: dict[str, Any] = {
        "source": "synthetic",
        "format": "synthetic",
        "sample_name": name,
        "units": "1/sr",
        "seed": int(seed),
        "geometry": geometry or "user",
        "conversions": [],
    }
    if true_params is not None:
        meta["true_params"] = true_params
    values, sigma = f, None
    if nz is not None:
        meta["noise"] = asdict(nz)
        rng = np.random.default_rng(seed)
        c = np.maximum(
            np.minimum(wi[:, 2], wo[:, 2]), 0.05
        )  # clamp: grazing growth stays finite at the horizon
        grow = (1.0 + nz.grazing * (1.0 / c - 1.0))[:, None]
        s_ln = nz.lognormal * grow
        s_add = nz.gaussian * grow
        z1 = rng.standard_normal(f.shape)
        z2 = rng.standard_normal(f.shape)
        values = f * np.exp(s_ln * z1) + s_add * z2
        sigma = np.sqrt((np.abs(f) * s_ln) ** 2 + s_add**2)
        n_out = round(nz.outliers * n)
        rows = np.sort(rng.choice(n, size=n_out, replace=False)) if n_out else np.zeros(0, dtype=int)
        if n_out:
            up = rng.random(n_out) < 0.5
            factor = np.where(up, nz.outlier_factor, 1.0 / nz.outlier_factor)
            values[rows] *= factor[:, None]
        meta["outlier_rows"] = rows.tolist()
        if not (sigma > 0).all():  # no noise at some rows (f = 0 and no additive part): no sigma to give
            sigma = None
    return BRDFTable(wi=wi, wo=wo, values=values, channels=channels, sigma=sigma, metadata=meta)
