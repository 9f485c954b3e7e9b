"""The largest value of the Cook-Torrance lobe without F over ranges of light and view angles.

``L(wi, wo) = D(h) G / (4 (n.wi)(n.wo))`` (per unit Ks) bounds what any error in F can do to the
specular term: ``|Ks dF L| <= Ks max|dF| max L``. :func:`brdf_fit.export.plan` uses it to keep a
simplified Fresnel factor within the scene's BRDF tolerance.

The maximum over polar angles ``theta_i`` in ``light_deg``, ``theta_o`` in ``view_deg`` and every
relative azimuth ``phi`` (the lobe is isotropic, so only ``phi`` in [0, pi] matters):

- **Where it is.** At fixed ``theta_i, theta_o``, turning ``phi`` towards pi (opposite azimuths)
  lowers ``theta_h`` and raises ``theta_d`` (``cos theta_d = wo . h``); the V-cavity
  ``G = min(1, (cos_i + cos_o) min(cos_i, cos_o) / cos^2 theta_d)`` grows with ``theta_d``, and the
  Beckmann D falls with ``theta_h`` wherever ``1 + tan^2 theta_h > 2 m^2`` (always for
  ``m^2 <= 1/2``). So for ``m^2 <= 1/2`` the maximum is in the plane of incidence, ``phi = pi``.
  There, at fixed ``theta_h = (theta_o - theta_i) / 2``, the lobe grows with
  ``theta_d = (theta_i + theta_o) / 2`` (``1 / (cos_i cos_o)`` grows faster than G falls), so the
  maximum lies on the edges ``theta_i = max`` or ``theta_o = max``: a 1-D search, sampled finely
  against ``m`` and refined by golden section. For rougher lobes (and as a check for all) a
  3-D grid over ``(theta_i, theta_o, phi)`` is refined the same way; the larger value is returned.
- **When it is infinite.** At grazing mirror reflection the lobe grows as ``1 / cos^2``: with the
  V-cavity G it is unbounded when both ranges reach 90 degrees, with G = 1 when either does.

The lobe is evaluated by :meth:`brdf_fit.CookTorrance.specular_lobe` (float64): the formula is not
restated here.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit.physics._cook_torrance import CookTorrance
from brdf_fit.physics._golden import golden_max

__all__ = ["specular_lobe_max"]


@partial(jax.jit, static_argnames="geometry")
def _lobe(m, theta_i, theta_o, phi, geometry):
    wi = jnp.stack([jnp.sin(theta_i), jnp.zeros_like(theta_i), jnp.cos(theta_i)], -1)
    wo = jnp.stack([jnp.sin(theta_o) * jnp.cos(phi), jnp.sin(theta_o) * jnp.sin(phi), jnp.cos(theta_o)], -1)
    model = CookTorrance(m=m, kd=0.0, ks=1.0, geometry=geometry)
    return model.specular_lobe(wi, wo)[1]


def _eval(m: float, geometry: str, ti, to, ph) -> np.ndarray:
    ti, to, ph = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (ti, to, ph)))
    return np.asarray(_lobe(m, ti.ravel(), to.ravel(), ph.ravel(), geometry), dtype=np.float64).reshape(
        ti.shape
    )


@partial(jax.jit, static_argnames=("geometry", "axis", "iterations"))
def _line_max(m, x, a, b, geometry: str, axis: int, iterations: int):
    """``(argmax, max)`` over ``t`` in [a, b] of the lobe at the angles ``x = (theta_i, theta_o,
    phi)`` with ``x[axis] = t``, taken as unimodal there (:func:`~brdf_fit.physics._golden.golden_max`)."""

    def f(t):
        y = x.at[axis].set(t)
        return _lobe(m, y[0:1], y[1:2], y[2:3], geometry)[0]

    x1, f1, x2, f2 = golden_max(f, a, b, iterations)
    first = f1 >= f2
    return jnp.where(first, x1, x2), jnp.where(first, f1, f2)


def _golden(m: float, geometry: str, x: list[float], axis: int, a: float, b: float, iterations: int):
    """:func:`_line_max` as Python floats."""
    t, v = _line_max(m, np.asarray(x, np.float64), np.float64(a), np.float64(b), geometry, axis, iterations)
    return float(t), float(v)


def _edge_max(m, geometry, fixed: float, lo: float, hi: float, light_edge: bool) -> float:
    """In-plane (phi = pi) maximum along one edge: theta_i = fixed (light_edge) or theta_o = fixed."""
    if hi <= lo:
        t = np.array([lo])
    else:
        # Samples far finer than the lobe (its width in theta is about 2 m).
        count = int(min(200_001, max(4097, 16.0 * (hi - lo) / m)))
        t = np.linspace(lo, hi, count)
    ti, to = (np.full_like(t, fixed), t) if light_edge else (t, np.full_like(t, fixed))
    v = _eval(m, geometry, ti, to, np.full_like(t, math.pi))
    k = int(np.argmax(v))
    best = float(v[k])
    if len(t) > 1:
        a, b = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
        x, axis = ([fixed, 0.0, math.pi], 1) if light_edge else ([0.0, fixed, math.pi], 0)
        best = max(best, _golden(m, geometry, x, axis, float(a), float(b), 60)[1])
    return best


def _grid_max(m, geometry, light, view, count: int = 41) -> float:
    """3-D grid over (theta_i, theta_o, phi), the best node refined coordinate by coordinate."""
    axes = [np.linspace(*light, count), np.linspace(*view, count), np.linspace(0.0, math.pi, count)]
    grids = np.meshgrid(*axes, indexing="ij")
    v = _eval(m, geometry, *grids)
    idx = np.unravel_index(int(np.argmax(v)), v.shape)
    x = [float(axes[j][idx[j]]) for j in range(3)]
    best = float(v[idx])
    for _ in range(3):  # sweeps of golden section along each axis, within one grid cell
        for j in range(3):
            step = axes[j][1] - axes[j][0] if len(axes[j]) > 1 else 0.0
            lo, hi = (axes[j][0], axes[j][-1])
            a, b = max(lo, x[j] - step), min(hi, x[j] + step)
            if b <= a:
                continue
            t, val = _golden(m, geometry, x, j, float(a), float(b), 40)
            if val > best:
                best, x[j] = val, t
    return best


def specular_lobe_max(
    m: float, light_deg: tuple[float, float], view_deg: tuple[float, float], geometry: str = "cook-torrance"
) -> float:
    """``max D G / (4 (n.wi)(n.wo))`` in 1/sr over ``theta_i`` in ``light_deg``, ``theta_o`` in
    ``view_deg`` (degrees, within [0, 90]) and every azimuth; ``inf`` where it is unbounded.

    Parameters
    ----------
    m : float
        Beckmann RMS slope, > 0.
    light_deg, view_deg : (float, float)
        Ranges of the polar angles of ``wi`` and ``wo`` from the normal, in degrees.
    geometry : {"cook-torrance", "none"}
        The V-cavity G or G = 1, as in :class:`brdf_fit.CookTorrance`.

    Examples
    --------
    >>> round(specular_lobe_max(0.12, (0.0, 30.0), (0.0, 30.0)), 4)  # mirror at 30 deg: 1 / (4 pi m^2 cos^2)
    7.3683
    """
    m = float(m)
    if not (math.isfinite(m) and m > 0):
        raise ValueError(f"specular_lobe_max: m must be a finite number > 0, got {m!r}")
    (a, b), (c, d) = (tuple(float(x) for x in r) for r in (light_deg, view_deg))
    if not (0.0 <= a <= b <= 90.0 and 0.0 <= c <= d <= 90.0):
        raise ValueError(
            f"specular_lobe_max: ranges must satisfy 0 <= min <= max <= 90, got {light_deg}, {view_deg}"
        )
    grazing_i, grazing_o = b >= 90.0, d >= 90.0
    if (grazing_i and grazing_o) or (geometry == "none" and (grazing_i or grazing_o)):
        return math.inf  # grazing mirror reflection: the lobe grows as 1 / cos^2 (module doc)
    light, view = (math.radians(a), math.radians(b)), (math.radians(c), math.radians(d))
    with jax.enable_x64(True):
        best = max(
            _edge_max(m, geometry, light[1], *view, light_edge=True),
            _edge_max(m, geometry, view[1], *light, light_edge=False),
            _grid_max(m, geometry, light, view),
        )
    return best
