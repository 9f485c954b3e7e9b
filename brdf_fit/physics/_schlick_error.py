"""How far Schlick's approximation is from the exact Fresnel reflectance over a range of angles.

The largest absolute and relative error of :func:`~brdf_fit.physics.fresnel_schlick` against
:func:`~brdf_fit.physics.fresnel_exact` (a dielectric, from either side) or
:func:`~brdf_fit.physics.fresnel_conductor` (a metal, from air), in float64 NumPy: the number the
exporter's plan and the Fresnel report both rest on.

References
----------
- Schlick, C. 1994. "An Inexpensive BRDF Model for Physically-based Rendering". Computer Graphics
  Forum 13(3), eq. 24.
- Kiefer, J. 1953. "Sequential minimax search for a maximum". Proc. AMS 4(3) (golden-section search).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from brdf_fit.physics._fresnel import (
    conductor_f0,
    fresnel_conductor,
    fresnel_exact,
    fresnel_schlick,
    r0_from_ior,
)
from brdf_fit.physics._golden import golden_max

__all__ = [
    "SchlickError",
    "SchlickErrorReport",
    "conductor_schlick_error",
    "conductor_schlick_error_curve",
    "schlick_error",
    "schlick_error_curve",
]

#: Samples of the dense scan that brackets the maxima before they are refined.
_SCAN_SAMPLES = 2049


@dataclass(frozen=True)
class SchlickError:
    """Largest error of Schlick's form on one side of the interface, over an angle range.

    Angles in degrees, measured from the interface normal in the incident medium ``n_i``.
    """

    side: str
    n_i: float
    n_t: float
    theta_range_deg: tuple[float, float]
    max_abs: float
    theta_max_abs_deg: float
    max_rel: float
    theta_max_rel_deg: float
    critical_angle_deg: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        lo, hi = self.theta_range_deg
        return (
            f"{self.side} (n_i={self.n_i:g}, n_t={self.n_t:g}), theta {lo:.4g}-{hi:.4g} deg: "
            f"max |R_schlick - R_exact| = {self.max_abs:.3g} at {self.theta_max_abs_deg:.4g} deg, "
            f"max relative {self.max_rel:.3g} at {self.theta_max_rel_deg:.4g} deg"
        )


@dataclass(frozen=True)
class SchlickErrorReport:
    """:class:`SchlickError` from outside (``n_i = 1``) and inside (``n_i = n``) the material."""

    n: float
    outside: SchlickError
    inside: SchlickError

    def to_dict(self) -> dict[str, Any]:
        return {"n": self.n, "outside": self.outside.to_dict(), "inside": self.inside.to_dict()}


def schlick_error_curve(
    theta_deg: ArrayLike, n_i: float, n_t: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(R_exact, R_schlick, R_schlick - R_exact)`` at incidence angles ``theta_deg`` (float64).

    The building block of the tables and plots: angles in degrees in the medium ``n_i``.
    """
    theta = np.radians(np.asarray(theta_deg, dtype=np.float64))
    with jax.enable_x64(True):
        exact, approx = (
            np.asarray(x, dtype=np.float64) for x in _curves(np.cos(theta), float(n_i), float(n_t))
        )
    return exact, approx, approx - exact


@jax.jit
def _curves(c, n_i, n_t):
    return fresnel_exact(c, n_i, n_t), fresnel_schlick(c, r0_from_ior(n_i, n_t))


def conductor_schlick_error_curve(
    theta_deg: ArrayLike, eta: float, k: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(F_conductor, F_schlick, F_schlick - F_conductor)`` at incidence angles ``theta_deg`` from
    air, Schlick's form with ``F0 = F_conductor(1)`` (:func:`conductor_f0`), float64."""
    theta = np.radians(np.asarray(theta_deg, dtype=np.float64))
    f0 = conductor_f0(eta, k)
    with jax.enable_x64(True):
        exact, approx = (
            np.asarray(x, dtype=np.float64)
            for x in _conductor_curves(np.cos(theta), float(eta), float(k), f0)
        )
    return exact, approx, approx - exact


@jax.jit
def _conductor_curves(c, eta, k, f0):
    return fresnel_conductor(c, eta, k), fresnel_schlick(c, f0)


def conductor_schlick_error(
    eta: float, k: float, theta_range_deg: tuple[float, float] = (0.0, 90.0)
) -> SchlickError:
    """Largest absolute and relative error of Schlick's form (``F0 = F_conductor(1)``) against the
    exact conductor Fresnel of ``eta + i k`` over ``theta_range_deg``, seen from air (a metal has
    no inside). The same scan and refinement as :func:`schlick_error`; ``n_t`` of the result is
    ``eta``.
    """
    eta, k = float(eta), float(k)
    lo, hi = (float(x) for x in theta_range_deg)
    if not (math.isfinite(eta) and eta > 0 and math.isfinite(k) and k >= 0):
        raise ValueError(f"conductor_schlick_error: need eta > 0 and k >= 0, got {eta!r}, {k!r}")
    if not (0.0 <= lo <= hi <= 90.0):
        raise ValueError(
            "conductor_schlick_error: theta_range_deg must satisfy 0 <= min <= max <= 90, "
            f"got {theta_range_deg}"
        )

    f0 = conductor_f0(eta, k)
    t_abs, e_abs = _maximise(_conductor_curves, (eta, k, f0), False, lo, hi)
    t_rel, e_rel = _maximise(_conductor_curves, (eta, k, f0), True, lo, hi)
    return SchlickError(
        side="outside",
        n_i=1.0,
        n_t=eta,
        theta_range_deg=(lo, hi),
        max_abs=float(e_abs),
        theta_max_abs_deg=float(t_abs),
        max_rel=float(e_rel),
        theta_max_rel_deg=float(t_rel),
        critical_angle_deg=None,
    )


def _side(n_i: float, n_t: float, side: str, lo: float, hi: float) -> SchlickError:
    t_abs, e_abs = _maximise(_curves, (float(n_i), float(n_t)), False, lo, hi)
    t_rel, e_rel = _maximise(_curves, (float(n_i), float(n_t)), True, lo, hi)
    critical = math.degrees(math.asin(n_t / n_i)) if n_i > n_t else None
    return SchlickError(
        side=side,
        n_i=float(n_i),
        n_t=float(n_t),
        theta_range_deg=(float(lo), float(hi)),
        max_abs=float(e_abs),
        theta_max_abs_deg=float(t_abs),
        max_rel=float(e_rel),
        theta_max_rel_deg=float(t_rel),
        critical_angle_deg=critical,
    )


def _error(curves, params, relative: bool, theta_deg):
    """``|R_schlick - R_exact|`` at ``theta_deg``, divided by ``R_exact`` where ``relative``
    (``R_exact > 0`` for ``n_i != n_t``; the floor only guards the degenerate index-matched case)."""
    exact, approx = curves(jnp.cos(jnp.radians(theta_deg)), *params)
    err = jnp.abs(approx - exact)
    return err / jnp.maximum(exact, jnp.finfo(exact.dtype).tiny) if relative else err


@partial(jax.jit, static_argnames=("curves", "relative"))
def _scan(curves, params, relative: bool, theta_deg):
    return _error(curves, params, relative, theta_deg)


@partial(jax.jit, static_argnames=("curves", "relative"))
def _golden(curves, params, relative: bool, a, b):
    """The error's maximum on [a, b] refined by 60 golden-section steps
    (:func:`~brdf_fit.physics._golden.golden_max`): ``(x1, f1, x2, f2)``."""
    return golden_max(lambda t: _error(curves, params, relative, t), a, b, 60)


def _maximise(curves, params: tuple[float, ...], relative: bool, lo: float, hi: float) -> tuple[float, float]:
    """Global maximum over ``[lo, hi]`` (degrees) of the piecewise-smooth error of Schlick's form
    (:func:`_error` of ``curves(cos, *params) -> (exact, schlick)``): dense scan, then golden
    section on the bracket around the best sample (the error curves have one or two bumps, and a
    kink at the critical angle, which the bracket search handles: the function is unimodal there)."""
    params = tuple(np.float64(p) for p in params)
    with jax.enable_x64(True):
        if hi <= lo:
            return lo, float(_scan(curves, params, relative, np.array([lo], np.float64))[0])
        t = np.linspace(lo, hi, _SCAN_SAMPLES)
        e = np.asarray(_scan(curves, params, relative, t))
        k = int(np.argmax(e))
        a, b = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
        best_t, best_e = float(t[k]), float(e[k])
        x1, f1, x2, f2 = (float(v) for v in _golden(curves, params, relative, np.float64(a), np.float64(b)))
    for x, f in ((x1, f1), (x2, f2)):
        if f > best_e:
            best_t, best_e = x, f
    return best_t, best_e


def schlick_error(n: float, theta_range_deg: tuple[float, float] = (0.0, 90.0)) -> SchlickErrorReport:
    """Largest absolute and relative error of Schlick's Fresnel against the exact form.

    Parameters
    ----------
    n : float
        Relative index of refraction of the material seen from air (``n_t / n_i`` outside), > 0.
    theta_range_deg : (float, float)
        Range of incidence angles in degrees, ``0 <= min <= max <= 90``, measured in the incident
        medium on each side. For a BRDF this is the range of ``theta_d`` (``cos theta_d = wo . h``),
        see :meth:`brdf_fit.export.Scene.half_angle_range_deg`.

    Returns
    -------
    SchlickErrorReport
        ``outside`` (``n_i = 1, n_t = n``) and ``inside`` (``n_i = n, n_t = 1``), each with the
        maximum absolute and relative error and the angle where it occurs. Maxima are found by a
        dense scan refined by golden-section search (accurate to about 1e-9 degrees).

    Examples
    --------
    >>> r = schlick_error(1.5, (0.0, 60.0))
    >>> print(f"{r.outside.max_abs:.4f} at {r.outside.theta_max_abs_deg:.0f} deg")  # 0.0892 vs 0.0700
    0.0192 at 60 deg
    """
    n = float(n)
    lo, hi = (float(x) for x in theta_range_deg)
    if not (math.isfinite(n) and n > 0):
        raise ValueError(f"schlick_error: n must be a finite number > 0, got {n!r}")
    if not (0.0 <= lo <= hi <= 90.0):
        raise ValueError(
            f"schlick_error: theta_range_deg must satisfy 0 <= min <= max <= 90, got {theta_range_deg}"
        )
    return SchlickErrorReport(
        n=n, outside=_side(1.0, n, "outside", lo, hi), inside=_side(n, 1.0, "inside", lo, hi)
    )
