"""A conductor fit as a MaterialX pbrlib graph: ``conductor_bsdf`` with the fit's complex index.

A fit with ``fresnel="conductor"`` (``f = Kd / pi + Ks F(n + i k, wo.h) D_m G_V / (4 cos_i cos_o)``)
is written as the graph (MaterialX Specification 1.39, "MaterialX Physically Based Shading Nodes"):

===================================  ==============================================================
node (nodedef)                       inputs
===================================  ==============================================================
``conductor_bsdf``                   ``ior = (n, n, n)``, ``extinction = (k, k, k)`` (the fit's n and
(``ND_conductor_bsdf``)              k, shared by the channels), ``roughness = (alpha, alpha)``,
                                     ``distribution = "ggx"``, ``weight = 1``
``multiply`` (``ND_multiply_bsdfC``) ``in2 = g Ks`` per channel: Ks scales the whole lobe, as in the
                                     fit (``conductor_bsdf``'s ``weight`` is one float)
``oren_nayar_diffuse_bsdf``          ``color = Kd``, ``roughness = 0`` (Lambert: ``Kd / pi``), only
(``ND_oren_nayar_diffuse_bsdf``)     where the plan keeps the diffuse term
``add`` (``ND_add_bsdf``)            the two lobes summed, as the fit sums them
``surface`` (``ND_surface``)         the BSDF as a ``surfaceshader``, then ``surfacematerial``
===================================  ==============================================================

Why this graph rather than OpenPBR's metal (``base_metalness = 1``, ``base_color`` = F0 and
``specular_color`` the F82 tint; OpenPBR 1.1 "Metal", Kutz et al. 2021): pbrlib's
``conductor_bsdf`` evaluates the exact unpolarised Fresnel reflectance of ``ior + i extinction``
per channel (``genglsl/lib/mx_microfacet_specular.glsl``, ``mx_fresnel_conductor``, the same
formula as :func:`brdf_fit.physics.fresnel_conductor`), so the fit's F is written exactly and only
the microfacet lobe is converted; the F82 model matches F at three angles (0, 82 deg, 90 deg) and
rises to 1 at grazing where ``Ks F`` rises to Ks, and OpenPBR's metal has no diffuse term.

What differs from the fit, all but the last in the reported error:

- GGX and height-correlated Smith G2 (``conductor_bsdf``'s only distribution) replace Beckmann and
  the V-cavity G. ``roughness`` is GGX alpha itself (pbrlib does not square it; OpenPBR squares
  ``specular_roughness`` before its ``conductor_bsdf``), so ``alpha = r^2`` with r fitted as the
  OpenPBR export fits ``specular_roughness`` (:mod:`.materialx`): the value in [0.01, 1] minimising
  the RMS of ``ln(1 + f cos_i)`` differences over the scene's directions
  (:func:`.conversion.search_log`), with a gain g on Ks in [0.25, min(4, 1 / max Ks)] fitted for each
  r (GGX holds less of the lobe near the peak than Beckmann at the same width; ``g Ks <= 1`` keeps
  the lobe's albedo below 1, F tending to 1 at grazing).
- A coated fit's diffuse ``(1 - F) Kd / pi`` is written as ``Kd / pi``: a layer under a
  ``conductor_bsdf`` receives nothing (its throughput is 0), so the lobes are added.
- MaterialX's GLSL multiplies the lobe by its GGX energy compensation ``1 + F (1 - E_ss) / E_ss``
  (Turquin 2019); like :mod:`brdf_fit.physics`, the reference here leaves it out (a few per cent
  at alpha ~ 0.2, less for sharper lobes).

References
----------
- MaterialX Specification 1.39, "MaterialX Physically Based Shading Nodes" (``conductor_bsdf``,
  ``oren_nayar_diffuse_bsdf``, ``add``, ``multiply``, ``surface``) and MaterialX 1.39
  ``libraries/pbrlib/pbrlib_defs.mtlx``, ``libraries/pbrlib/genglsl/mx_conductor_bsdf.glsl``.
- OpenPBR Surface specification v1.1, "Model" > "Metal" (the F82 alternative) and "Microfacet model".
- Kutz, P. et al. 2021. "Novel aspects of the Adobe Standard Material" (F82 tint).
- Turquin, E. 2019. "Practical multiple scattering compensation for microfacet models".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import jax
import numpy as np

from brdf_fit.export._colour import in_rec709
from brdf_fit.export._conversion import (
    ROUGHNESS_RANGE,
    LogMetric,
    best_gain,
    conversion_errors,
    conversion_grid,
    fitted_values_batch,
    gain_bounds,
    judge,
    log_rms,
    search_log,
)
from brdf_fit.export._plan import Plan
from brdf_fit.physics import conductor_f0, fresnel_conductor, ggx_lobe

__all__ = [
    "ConductorConversion",
    "GraphNode",
    "conductor_bsdf_brdf",
    "conductor_conversion",
    "conductor_conversions",
    "conductor_graph",
]

TITLE = "MaterialX conductor_bsdf (GGX, height-correlated Smith G2, exact conductor Fresnel of n + i k)"


@dataclass(frozen=True)
class ConductorConversion:
    """The graph's values for a conductor plan and what they cost (fields as in
    :class:`.materialx.OpenPBRConversion`).

    ``specular_roughness`` is the fitted r (OpenPBR's parameter), ``alpha = r^2`` what
    ``conductor_bsdf`` takes; ``ior`` and ``extinction`` the fit's n and k; ``tint = g Ks`` the
    multiply's colour; ``diffuse_color`` Kd (None where the plan left the diffuse term out);
    ``f0 = tint F(1)`` the lobe's reflectance at normal incidence, per channel.
    """

    specular_roughness: float
    alpha: float
    ior: float
    extinction: float
    tint: tuple[float, float, float]
    specular_gain: float
    diffuse_color: tuple[float, float, float] | None
    f0: tuple[float, float, float]
    rms_log: float
    max_abs: float
    max_rel: float
    samples: int
    clamped: tuple[str, ...]
    naive_rms_log: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    #: the radiance error against the scene's tolerance (:func:`.verdict.judge`)
    verdict: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"model": TITLE} | asdict(self)


@dataclass(frozen=True)
class GraphNode:
    """One node of the document: ``inputs`` maps an input name to ``(type, value)``, where the value of
    a BSDF input is the name of the node it connects to."""

    name: str
    category: str
    type: str
    nodedef: str
    inputs: dict[str, tuple[str, Any]]


def conductor_bsdf_brdf(
    wi: np.ndarray,
    wo: np.ndarray,
    alpha: Any,
    ior: Any,
    extinction: Any,
    tint: Any,
    diffuse_color: Any = None,
) -> np.ndarray:
    """The graph's BRDF (module doc), NumPy float64, shape (N, 3), 1/sr, no cosine:
    ``tint F(ior + i extinction, wo.h) D_GGX G2 / (4 cos_i cos_o) + diffuse_color / pi``, without
    MaterialX's energy compensation; 0 below the horizon. A batch of B materials (``alpha``,
    ``ior``, ``extinction`` of shape (B,), the colours (B, 3)) gives shape (B, N, 3)."""
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    ci, co = wi[:, 2], wo[:, 2]
    ok = (ci > 0) & (co > 0)
    ci_s, co_s = np.where(ok, ci, 1.0), np.where(ok, co, 1.0)  # below the horizon: 0, set below
    h = wi + wo
    h = h / np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-300)  # wi = -wo: masked below
    ior, extinction = np.asarray(ior, float)[..., None], np.asarray(extinction, float)[..., None]
    with jax.enable_x64(True):
        f = fresnel_conductor(np.sum(wo * h, axis=-1), ior, extinction, xp=np)
    lobe = f * ggx_lobe(ci_s, co_s, h[:, 2], np.asarray(alpha, float)[..., None])
    out = lobe[..., None] * np.asarray(tint, float)[..., None, :]
    if diffuse_color is not None:
        out = out + np.asarray(diffuse_color, float)[..., None, :] / np.pi
    return np.where(ok[:, None], out, 0.0)


#: Materials searched at once (each trial is an array of (materials, directions, 3) float64).
CHUNK = 32


def _inputs(plan: Plan) -> tuple[float, float, np.ndarray, np.ndarray | None, list[str]]:
    """``(n, k, Ks, Kd or None, clamped)`` of a conductor plan (module doc)."""
    fitted = plan.model
    if fitted.fresnel != "conductor":
        raise ValueError(
            f"conductor_conversion: needs a conductor fit (fresnel='conductor'), got {fitted.fresnel!r}"
        )
    sm = plan.shader_model
    ks = np.asarray(plan.rgb(sm.ks))
    clamped = []
    kd = None
    if plan.includes("diffuse"):
        kd = np.asarray(plan.rgb(sm.kd))
        if np.any(kd > 1):
            clamped.append(f"oren_nayar_diffuse_bsdf color: Kd {kd.tolist()} clamped to 1")
            kd = np.minimum(kd, 1.0)
    # the fit's own index, whatever Fresnel form the shader uses
    return float(fitted.n), float(fitted.k), ks, kd, clamped


def conductor_conversion(plan: Plan) -> ConductorConversion:
    """Fit the graph's roughness and the gain on Ks to a conductor plan over the scene's directions
    (module doc) and report the error of the graph written, in linear Rec.709 (:func:`.colour.in_rec709`)."""
    return conductor_conversions([plan])[0]


def conductor_conversions(plans: Sequence[Plan]) -> list[ConductorConversion]:
    """:func:`conductor_conversion` of each plan (of one scene), the searches of many plans run
    together (each plan's result is the one it has alone)."""
    plans = [in_rec709(p) for p in plans]
    if any(p.scene != plans[0].scene for p in plans):
        raise ValueError("conductor_conversions: the plans must share one scene (one grid of directions)")
    out: list[ConductorConversion] = []
    for start in range(0, len(plans), CHUNK):
        out += _batch(plans[start : start + CHUNK])
    return out


def _batch(plans: list[Plan]) -> list[ConductorConversion]:
    inputs = [_inputs(p) for p in plans]
    n, k = np.array([x[0] for x in inputs]), np.array([x[1] for x in inputs])
    ks = np.stack([x[2] for x in inputs])
    kd = np.stack([np.zeros(3) if x[3] is None else x[3] for x in inputs])  # 0 adds nothing
    scene = plans[0].scene
    wi, wo = conversion_grid(scene)
    target = fitted_values_batch([p.model for p in plans], wi, wo)
    metric = LogMetric(target, wi[:, 2])
    diffuse = conductor_bsdf_brdf(wi, wo, np.ones(len(plans)), n, k, np.zeros_like(ks), kd)
    gains = gain_bounds(np.max(ks, axis=-1))

    def lobe(r: np.ndarray) -> np.ndarray:
        return conductor_bsdf_brdf(wi, wo, r * r, n, k, ks)

    r, _ = search_log(
        lambda x: best_gain(metric, lobe(x), diffuse, gains)[1], ROUGHNESS_RANGE, batch=len(plans)
    )
    gain, _ = best_gain(metric, lobe(r), diffuse, gains)
    m = np.array([float(p.shader_model.m) for p in plans])
    naive = {
        label: metric.rms(lobe(np.minimum(x, 1.0)) + diffuse)
        for label, x in (
            ("specular_roughness = sqrt(m) (alpha = m), tint = Ks", np.sqrt(m)),
            ("specular_roughness = m, tint = Ks", m),
        )
    }
    out = []
    for j, p in enumerate(plans):
        f = gain[j] * lobe(r[j : j + 1])[0] + diffuse[j]
        errors = {key: float(v[j]) for key, v in naive.items()}
        out.append(_result(p, inputs[j], float(r[j]), float(gain[j]), f, target[j], errors))
    return out


def _result(
    plan: Plan, inputs: tuple, r: float, gain: float, f: np.ndarray, target: np.ndarray, naive: dict
) -> ConductorConversion:
    """One plan's :class:`ConductorConversion`, with its notes (module doc)."""
    wi, wo = conversion_grid(plan.scene)
    rms = log_rms(f, target, wi[:, 2])
    max_abs, max_rel = conversion_errors(f, target)
    n, k, ks, kd, clamped = inputs
    m = float(plan.shader_model.m)
    tint = tuple(float(x) for x in gain * ks)
    f1 = conductor_f0(n, k)
    f0 = tuple(float(x) * f1 for x in tint)
    notes = [
        f"conductor_bsdf evaluates the fit's exact conductor Fresnel: ior = n = {n:.6g}, extinction = "
        f"k = {k:.6g} in every channel (F(1) = {f1:.6g})",
        f"GGX with height-correlated Smith G2 replaces Beckmann (m = {m:.6g}) and the V-cavity G: "
        f"roughness alpha = r^2 = {r * r:.6g} (r = {r:.6g}) fitted over the scene's directions, with Ks "
        f"scaled by the gain g = {gain:.4g} (multiply in2 = g Ks); error rms_log = {rms:.4g}, "
        f"max_abs = {max_abs:.4g} 1/sr, max_rel = {max_rel:.4g}",
        "MaterialX's GGX energy compensation (1 + F (1 - E_ss) / E_ss) is not in the reported error",
    ]
    if kd is not None and plan.model.coated:
        notes.append(
            "the coated fit's diffuse (1 - F) Kd / pi is written as Kd / pi (oren_nayar_diffuse_bsdf, "
            "roughness 0) added to the conductor lobe: counted in the error"
        )
    elif kd is not None:
        notes.append(
            "Kd / pi is an oren_nayar_diffuse_bsdf of roughness 0 (Lambert) added to the conductor lobe"
        )
    return ConductorConversion(
        specular_roughness=r,
        alpha=r * r,
        ior=n,
        extinction=k,
        tint=tint,
        specular_gain=gain,
        diffuse_color=None if kd is None else tuple(float(x) for x in kd),
        f0=f0,
        rms_log=rms,
        max_abs=max_abs,
        max_rel=max_rel,
        samples=len(wi),
        clamped=tuple(clamped),
        naive_rms_log=naive,
        notes=tuple(notes),
        verdict=judge(f, target, wi, wo, plan.scene),
    )


def conductor_graph(name: str, c: ConductorConversion) -> list[GraphNode]:
    """The nodes of the graph (module doc), sources before the nodes they feed; the last is the
    ``surface`` node ``SR_<name>`` that the material ``<name>`` takes."""
    nodes = [
        GraphNode(
            f"{name}_conductor",
            "conductor_bsdf",
            "BSDF",
            "ND_conductor_bsdf",
            {
                "weight": ("float", 1.0),
                "ior": ("color3", (c.ior,) * 3),
                "extinction": ("color3", (c.extinction,) * 3),
                "roughness": ("vector2", (c.alpha, c.alpha)),
                "distribution": ("string", "ggx"),
            },
        ),
        GraphNode(
            f"{name}_specular",
            "multiply",
            "BSDF",
            "ND_multiply_bsdfC",
            {"in1": ("BSDF", f"{name}_conductor"), "in2": ("color3", c.tint)},
        ),
    ]
    bsdf = f"{name}_specular"
    if c.diffuse_color is not None:
        nodes.append(
            GraphNode(
                f"{name}_diffuse",
                "oren_nayar_diffuse_bsdf",
                "BSDF",
                "ND_oren_nayar_diffuse_bsdf",
                {"weight": ("float", 1.0), "color": ("color3", c.diffuse_color), "roughness": ("float", 0.0)},
            )
        )
        nodes.append(
            GraphNode(
                f"{name}_bsdf",
                "add",
                "BSDF",
                "ND_add_bsdf",
                {"in1": ("BSDF", f"{name}_specular"), "in2": ("BSDF", f"{name}_diffuse")},
            )
        )
        bsdf = f"{name}_bsdf"
    nodes.append(GraphNode(f"SR_{name}", "surface", "surfaceshader", "ND_surface", {"bsdf": ("BSDF", bsdf)}))
    return nodes
