"""Fitting another shading model's roughness to the plan's lobe, and what the conversion costs.

The machinery every target that cannot hold a Beckmann / V-cavity lobe shares (glTF 2.0 in
:mod:`.gltf`, OpenPBR Surface in :mod:`.materialx` and :mod:`.usd`): the directions the conversion
is judged on (:func:`conversion_grid`), the plan's own BRDF there (:func:`fitted_values`), the
one-dimensional search for the roughness (:func:`search_log`) and the reported errors
(:func:`conversion_errors`).

The metric is the fits' log metric (Löw et al. 2012, "BRDF models for accurate and efficient
rendering of glossy surfaces", ACM TOG 31(1), eq. 9): the RMS over the grid and the channels of
``ln(1 + f_target cos_i) - ln(1 + f_fit cos_i)``, f in 1/sr.

``conversion_grid``: Rusinkiewicz angles ``theta_h = 90 deg (k / 32)^2`` (k = 0..31, dense near the
peak), ``theta_d = 90 deg (j + 0.5) / 32`` (j = 0..31), ``phi_d = 180 deg l / 16`` (l = 0..16),
``h`` in the x-z plane, ``wi`` the rotation of ``d(theta_d, phi_d)`` by ``theta_h`` about +y and
``wo = 2 (wi.h) h - wi``; only pairs with ``theta_i`` in the scene's light range and ``theta_o`` in
its view range are kept.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit.export._plan_terms import Plan
from brdf_fit.export._scene import Scene
from brdf_fit.export._verdict import judge, verdict_line
from brdf_fit.fitting import log_residuals
from brdf_fit.physics import CookTorrance

__all__ = [
    "GAIN_RANGE",
    "ROUGHNESS_RANGE",
    "LogMetric",
    "best_gain",
    "conversion_errors",
    "conversion_grid",
    "conversion_text",
    "fitted_values",
    "fitted_values_batch",
    "gain_bounds",
    "judge",
    "log_rms",
    "search_log",
]

#: The roughness range the exporters search (glTF / OpenPBR roughness, MaterialX's sqrt of GGX alpha).
ROUGHNESS_RANGE = (0.01, 1.0)
#: The range of the gain on Ks that the MaterialX conversions fit along with the roughness.
GAIN_RANGE = (0.25, 4.0)


def conversion_grid(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """``(wi, wo)`` of shape (N, 3): the directions a conversion is fitted over (module doc)."""
    th = np.radians(90.0 * (np.arange(32) / 32.0) ** 2)
    td = np.radians(90.0 * (np.arange(32) + 0.5) / 32.0)
    pd = np.radians(180.0 * np.arange(17) / 16.0)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    TH, TD, PD = TH.ravel(), TD.ravel(), PD.ravel()
    d = np.stack([np.sin(TD) * np.cos(PD), np.sin(TD) * np.sin(PD), np.cos(TD)], axis=-1)
    c, s = np.cos(TH), np.sin(TH)
    wi = np.stack([c * d[:, 0] + s * d[:, 2], d[:, 1], -s * d[:, 0] + c * d[:, 2]], axis=-1)
    h = np.stack([s, np.zeros_like(s), c], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    ti = np.degrees(np.arccos(np.clip(wi[:, 2], -1.0, 1.0)))
    to = np.degrees(np.arccos(np.clip(wo[:, 2], -1.0, 1.0)))
    (li0, li1), (vo0, vo1) = scene.light_deg, scene.view_deg
    keep = (wi[:, 2] > 0) & (wo[:, 2] > 0) & (ti >= li0) & (ti <= li1) & (to >= vo0) & (to <= vo1)
    if not np.any(keep):
        raise BRDFFitError(
            f"{scene.source}: angles: no direction pair lies in the scene's view and light ranges"
        )
    return wi[keep], wo[keep]


def fitted_values(plan: Plan, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The plan's fitted BRDF (``plan.model``, float64) at ``(wi, wo)``, shape (N, 3), 1/sr, no cosine."""
    return fitted_values_batch([plan.model], wi, wo)[0]


def fitted_values_batch(models: Sequence[CookTorrance], wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """Each fitted model's BRDF (float64) at ``(wi, wo)``, shape (B, N, 3) (one channel as grey): one
    evaluation for all models of the same form (Fresnel, coating, geometry, channels)."""
    out = np.empty((len(models), len(wi), 3))
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(models):
        groups.setdefault((m.fresnel, m.coated, m.geometry, m.n_channels), []).append(i)
    # one compiled program per size class: the models padded to a power of two (copies of the
    # last) and the directions to a multiple of SIZE_STEP (copies of the last), cut off after; the
    # arrays handed over as NumPy (jnp.asarray would compile a conversion per shape)
    n_dirs = len(wi)
    size = -(-n_dirs // SIZE_STEP) * SIZE_STEP
    wi_p, wo_p = (np.concatenate([v, np.repeat(v[-1:], size - n_dirs, axis=0)]) for v in (wi, wo))
    with jax.enable_x64(True):
        for (fresnel, coated, geometry, _), rows in groups.items():
            group = [models[i] for i in rows]
            group += group[-1:] * ((1 << (len(group) - 1).bit_length()) - len(group))
            m, n, k = (np.asarray([float(getattr(x, a)) for x in group]) for a in ("m", "n", "k"))
            kd = np.stack([np.asarray(x.kd, float) for x in group])
            ks = np.stack([np.asarray(x.ks, float) for x in group])
            f = np.asarray(_batch_brdf(fresnel, coated, geometry)(m, kd, ks, n, k, wi_p, wo_p), dtype=float)
            out[rows] = np.broadcast_to(f[: len(rows), :n_dirs], (len(rows), n_dirs, 3))
    return out


#: The directions of :func:`fitted_values_batch` are padded to a multiple of this many.
SIZE_STEP = 512


@functools.cache
def _batch_brdf(fresnel: str, coated: bool, geometry: str) -> Callable[..., jax.Array]:
    def one(m, kd, ks, n, k, wi, wo):
        model = CookTorrance(m=m, kd=kd, ks=ks, n=n, fresnel=fresnel, coated=coated, geometry=geometry, k=k)
        return model(wi, wo)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None, None)))


def log_rms(f: np.ndarray, target: np.ndarray, cos_i: np.ndarray) -> Any:
    """RMS of ``ln(1 + f cos_i) - ln(1 + target cos_i)`` over the samples and channels (unitless):
    the fits' log metric, :func:`brdf_fit.fitting.log_residuals` (Löw et al. 2012), in float64.
    A float for ``(N, C)`` values; for a batch ``(B, N, C)``, one value per material, shape (B,)."""
    return LogMetric(target, cos_i).rms(f)


class LogMetric:
    """:func:`log_rms` against fixed ``target`` values (``(N, C)`` or a batch ``(B, N, C)``) at
    ``cos_i`` (N,): ``ln(1 + target cos_i)`` is computed once for the many trial values of a search
    (:func:`brdf_fit.fitting.log_residuals` against 0 is ``ln(1 + f cos_i)`` itself, exactly)."""

    def __init__(self, target: np.ndarray, cos_i: np.ndarray):
        self.cos_i = np.asarray(cos_i, float).reshape(-1)
        with jax.enable_x64(True):
            self._ln_target = _ln1p_cos(np.asarray(target, float), self.cos_i)

    def rms(self, f: np.ndarray) -> Any:
        """The metric of ``f`` (shape of the target, or a batch of it broadcasting against it)."""
        with jax.enable_x64(True):
            r = np.asarray(_rms_of(np.asarray(f, float), self._ln_target, self.cos_i))
        return float(r) if r.ndim == 0 else r

    def gain_slopes(
        self, g: np.ndarray, spec: np.ndarray, diffuse: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(sum r J, sum J^2)`` per material of the residuals ``r`` of ``g spec + diffuse`` (batch
        (B, N, C), g (B,)) and their derivatives ``J = dr/dg``: the gradient and the Gauss-Newton
        curvature of half the sum of squares."""
        with jax.enable_x64(True):
            a, b = _gain_slopes(np.asarray(g, float), spec, diffuse, self._ln_target, self.cos_i)
        return np.asarray(a), np.asarray(b)


@jax.jit
def _ln1p_cos(f, cos_i):
    return log_residuals(f, jnp.zeros((), f.dtype), cos_i)


@jax.jit
def _gain_slopes(g, spec, diffuse, ln_target, cos_i):
    def residuals(g):
        return _ln1p_cos(g[:, None, None] * spec + diffuse, cos_i) - ln_target

    r, j = jax.jvp(residuals, (g,), (jnp.ones_like(g),))
    return jnp.sum(r * j, axis=(-2, -1)), jnp.sum(j * j, axis=(-2, -1))


@jax.jit
def _rms_of(f, ln_target, cos_i):
    r = _ln1p_cos(f, cos_i) - ln_target
    return jnp.sqrt(jnp.mean(r * r, axis=(-2, -1)))


def search_log(
    cost: Callable[[np.ndarray], np.ndarray],
    bounds: tuple[Any, Any],
    *,
    batch: int | None = None,
    scan: int = 61,
    steps: int = 40,
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, cost(x))``, each shape (B,), minimising each material's ``cost`` over ``bounds`` (both
    > 0; floats, or arrays (B,) of bounds per material), for a roughness or a gain: a ``scan``-point
    scan in log x, then ``steps`` golden-section steps around the best sample (the cost is smooth
    but need not be convex over the whole range, hence the scan). ``cost`` maps x of shape (B,)
    to the B materials' costs; B is ``batch``, else the length of array bounds, else 1. One
    material's search is the same whatever the batch it is searched in."""
    lo, hi = (np.log(np.asarray(b, float)) for b in bounds)
    size = batch if batch is not None else max(lo.size, hi.size)
    lo, hi = np.broadcast_to(lo, (size,)), np.broadcast_to(hi, (size,))
    rows = np.arange(size)
    xs = np.linspace(lo, hi, scan, axis=-1)  # (B, scan)
    cs = np.stack([np.asarray(cost(np.exp(xs[:, j])), float) for j in range(scan)], axis=-1)
    k = np.argmin(cs, axis=-1)
    a, b = xs[rows, np.maximum(k - 1, 0)], xs[rows, np.minimum(k + 1, scan - 1)]
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = b - gr * (b - a), a + gr * (b - a)
    f1, f2 = np.asarray(cost(np.exp(x1)), float), np.asarray(cost(np.exp(x2)), float)
    for _ in range(steps):
        # f1 <= f2: the minimum lies in [a, x2], where x1 becomes x2 and a new x1 is tried; else in
        # [x1, b], where x2 becomes x1 and a new x2 is tried
        left = f1 <= f2
        b, a = np.where(left, x2, b), np.where(left, a, x1)
        kept_x, kept_f = np.where(left, x1, x2), np.where(left, f1, f2)
        new = np.where(left, b - gr * (b - a), a + gr * (b - a))
        f_new = np.asarray(cost(np.exp(new)), float)
        x1, f1 = np.where(left, new, kept_x), np.where(left, f_new, kept_f)
        x2, f2 = np.where(left, kept_x, new), np.where(left, kept_f, f_new)
    candidates_x = np.stack([xs[rows, k], x1, x2], axis=-1)
    candidates_f = np.stack([cs[rows, k], f1, f2], axis=-1)
    # the smallest cost, ties to the smallest x
    best = np.lexsort((candidates_x, candidates_f), axis=-1)[:, 0]
    return np.exp(candidates_x[rows, best]), candidates_f[rows, best]


def gain_bounds(k_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The range of the gain g on Ks per material (:data:`GAIN_RANGE`), with ``g Ks <= 1`` where
    ``max Ks = k_max`` allows (a lobe colour above 1 would need a weight that changes the shape of
    the Fresnel curve: :mod:`.materialx`); 1 alone where ``max Ks > 1``."""
    k_max = np.asarray(k_max, float)
    safe = np.where(k_max > 0, k_max, 1.0)
    hi = np.where((k_max > 0) & (k_max <= 1), np.minimum(GAIN_RANGE[1], 1.0 / safe), 1.0)
    return np.full_like(hi, GAIN_RANGE[0]), hi


def best_gain(
    metric: LogMetric,
    spec: np.ndarray,
    diffuse: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    *,
    steps: int = 30,
    tol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """``(g, cost)`` per material (shape (B,)): the gain g within ``bounds`` on the specular lobe
    ``spec`` (B, N, 3) that minimises ``metric.rms(g spec + diffuse)``, for fixed lobes (the MaterialX
    conversions' gain, fitted for each roughness tried). A material without a specular lobe (0
    everywhere) keeps g = 1.

    Gauss-Newton on the log residuals, which are smooth and rise with g (the Jacobian from
    :func:`jax.jvp` of the metric itself), each step kept within the bounds, from g = 1 (clipped);
    the residuals' curvature is small against their slope here (|r| ~ 0.05), so a step is close
    to Newton's and about five reach ``tol`` (relative) from the start."""
    spec, diffuse = np.asarray(spec, float), np.asarray(diffuse, float)
    specular = np.any(spec > 0, axis=(-2, -1))
    lo, hi = (np.broadcast_to(np.asarray(b, float), specular.shape) for b in bounds)
    g = np.where(specular, np.clip(1.0, lo, hi), 1.0)
    if np.any(specular):
        for _ in range(steps):
            slope, curvature = metric.gain_slopes(g, spec, diffuse)
            step = np.where(specular & (curvature > 0), slope / np.where(curvature > 0, curvature, 1.0), 0.0)
            new = np.clip(g - step, lo, hi)
            done = np.abs(new - g) <= tol * g
            g = np.where(specular, new, 1.0)
            if np.all(done):
                break
    return g, metric.rms(g[:, None, None] * spec + diffuse)


def conversion_errors(f: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """``(max_abs, max_rel)`` of ``f - target`` (1/sr; relative where ``target > 1e-6``)."""
    diff = np.abs(f - target)
    mask = target > 1e-6
    max_rel = float(np.max(diff[mask] / target[mask])) if np.any(mask) else 0.0
    return float(np.max(diff)), max_rel


def _fmt(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, bool) or not isinstance(v, int | float):
        return str(v)
    return f"{float(v):.6g}"


def conversion_text(title: str, report: dict, *, verbose: bool = True) -> str:
    """The lines of a conversion ``report`` (a ``to_dict()`` with ``rms_log``, ``max_abs``,
    ``max_rel``, ``samples``, ``clamped``, ``verdict`` and, from :func:`brdf_fit.export.export_files`,
    ``written``, ``colour`` and ``warnings``) for ``plan.txt`` (``verbose``) and the export summary.

    Every value shown under ``written`` is one the file holds, read back from it, under the name the
    file gives it (``where``: the JSON path, node or prim; then ``input = value``); a brief summary
    shows the main groups only (``main``)."""
    written = report.get("written") or {}
    into = f"; written to {written['file']}" if written.get("file") else ""
    lines = [f"  conversion to {title}, over {report['samples']} direction pairs of the scene{into}:"]
    for group in written.get("groups", ()):
        if verbose or group.get("main", True):
            values = ", ".join(f"{k} = {_fmt(v)}" for k, v in group["values"].items())
            lines.append(f"    {group['where']}: {values}")
    colour = report.get("colour")
    if colour is not None:
        lines.append(f"    colours: {colour['note']}")
    if report.get("verdict"):
        lines.append(f"    error: {verdict_line(report['verdict'])}")
        lines += [f"      ({x})" for x in report.get("caveats") or ()]
    lines.append(
        f"    {'details' if report.get('verdict') else 'error'}: rms_log {report['rms_log']:.4g} (RMS of "
        f"ln(1 + f cos_i) differences), max_abs {report['max_abs']:.4g} 1/sr, max_rel {report['max_rel']:.4g}"
    )
    if verbose:
        for k, v in (report.get("naive_rms_log") or {}).items():
            lines.append(f"    naive mapping {k}: rms_log {v:.4g}")
        lines += [f"    note: {x}" for x in report.get("notes") or ()]
    lines += [
        f"    clamped: {x}" for x in [*(report.get("clamped") or ()), *((colour or {}).get("clamped") or ())]
    ]
    return "\n".join(lines) + "\n"
