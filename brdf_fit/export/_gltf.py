"""glTF 2.0 target: a metallic-roughness material (GGX + Schlick), with the Beckmann conversion error.

glTF's dielectric BRDF (specification 2.0, Appendix B, with ``KHR_materials_ior`` and
``KHR_materials_specular``; ``metallicFactor = 0``):

``f = (1 - s max_c Fr_c) baseColor / pi + s Fr_c D_GGX V_GGX``

- ``Fr_c = F0_c + (1 - F0_c)(1 - |wo.h|)^5``, ``F0_c = min(((ior - 1)/(ior + 1))^2 specularColor_c, 1)``,
  ``s = specularFactor``;
- ``D_GGX = a^2 / (pi ((n.h)^2 (a^2 - 1) + 1)^2)`` with ``a = roughness^2``;
- ``V_GGX = 1 / (2 ((n.wi) sqrt((n.wo)^2 (1 - a^2) + a^2) + (n.wo) sqrt((n.wi)^2 (1 - a^2) + a^2)))``,
  the height-correlated Smith visibility ``G / (4 (n.wi)(n.wo))`` of the glTF sample viewer.

The mapping: ``baseColorFactor = Kd`` (0 where the plan left the diffuse term out), ``ior = n``,
``specularFactor = max Ks``, ``specularColorFactor = Ks / max Ks`` (which scales F0 only: exact for
a grey Ks), and ``roughness`` fitted: the value in [0.01, 1] that minimises the RMS of
``ln(1 + f_glTF cos_i) - ln(1 + f_fit cos_i)`` (the fits' log metric, Low et al. 2012) over the
scene's directions (:func:`.conversion.conversion_grid`). What glTF cannot represent (the V-cavity G and the
Beckmann D become Smith and GGX; Schlick replaces an exact Fresnel; the diffuse term is weighted by
``1 - s max Fr``, which the plain form does not have; values above 1 are clamped) all counts in the
reported conversion error (:class:`GltfConversion`).

A conductor fit (``fresnel="conductor"``, complex index ``n + i k``) goes to glTF's metal BRDF
(Appendix B, ``metallicFactor = 1``): ``f = Fr D_GGX V_GGX`` with ``Fr = baseColor + (1 - baseColor)
(1 - |wo.h|)^5``. The metallic workflow has no complex index: the closest material sets
``baseColorFactor = Ks F_conductor(1)`` per channel (the fit's reflectance at normal incidence; F0
of pbrt-v4's and glTF's Schlick practice, :func:`brdf_fit.physics.conductor_f0`) and fits the
roughness as above. What is lost is stated in ``extras.brdf_fit.notes`` and counted in the
conversion error: Schlick's curve rises to 1 at grazing where ``Ks F(n, k)`` rises to Ks, and
there is no diffuse term (Kd dropped).

The grid, the search and the error measures are those of :mod:`.conversion`, shared with the
OpenPBR targets.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from brdf_fit.export._colour import colour_handling, in_rec709
from brdf_fit.export._conversion import (
    ROUGHNESS_RANGE,
    LogMetric,
    conversion_errors,
    conversion_grid,
    fitted_values_batch,
    judge,
    search_log,
)
from brdf_fit.export._plan import Plan
from brdf_fit.io import atomic_write_text
from brdf_fit.physics import conductor_f0, fresnel_schlick, ggx_lobe, r0_from_ior

__all__ = [
    "GltfConversion",
    "conversion_grid",
    "gltf_brdf",
    "gltf_conversion",
    "gltf_conversions",
    "gltf_document",
    "gltf_metal_brdf",
    "write_gltf",
    "written_values",
]


@dataclass(frozen=True)
class GltfConversion:
    """The glTF parameters for a plan and what they cost.

    ``rms_log`` is the minimised metric; ``max_abs`` (1/sr) and ``max_rel`` the largest absolute and
    relative differences of f over the grid (relative where ``f_fit > 1e-6``); ``samples`` the number
    of direction pairs.
    """

    roughness: float
    alpha: float
    base_color: tuple[float, float, float]
    ior: float
    specular_factor: float
    specular_color: tuple[float, float, float]
    rms_log: float
    max_abs: float
    max_rel: float
    samples: int
    clamped: tuple[str, ...]
    #: 1 for a conductor fit written in the metal workflow (module doc), else 0
    metallic: float = 0.0
    #: what the glTF material cannot express of the fit (the conductor's case)
    notes: tuple[str, ...] = ()
    #: the radiance error against the scene's tolerance (:func:`.verdict.judge`)
    verdict: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def gltf_brdf(
    wi: np.ndarray,
    wo: np.ndarray,
    roughness: Any,
    base_color: Any,
    ior: Any,
    specular_factor: Any,
    specular_color: Any,
) -> np.ndarray:
    """glTF 2.0's dielectric BRDF (module doc) in NumPy float64, shape (N, 3), no cosine. A batch of
    B materials (``roughness``, ``ior``, ``specular_factor`` of shape (B,), the colours (B, 3)) gives
    shape (B, N, 3)."""
    geo = _LobeGeometry.of(wi, wo)
    return geo.brdf(roughness, *_dielectric_terms(geo, base_color, ior, specular_factor, specular_color))


def gltf_metal_brdf(wi: np.ndarray, wo: np.ndarray, roughness: Any, base_color: Any) -> np.ndarray:
    """glTF 2.0's metal BRDF (``metallic = 1``, module doc) in NumPy float64, shape (N, 3), no cosine;
    (B, N, 3) for a batch (as :func:`gltf_brdf`)."""
    geo = _LobeGeometry.of(wi, wo)
    return geo.brdf(roughness, *_metal_terms(geo, base_color))


@dataclass(frozen=True)
class _LobeGeometry:
    """What glTF's BRDF takes from the directions alone, for the many roughnesses of a search: the
    cosines (1 below the horizon, where the BRDF is set to 0), ``n.h``, ``|wo.h|`` and ``valid``."""

    cos_i: np.ndarray
    cos_o: np.ndarray
    cos_h: np.ndarray
    vh: np.ndarray
    valid: np.ndarray

    @classmethod
    def of(cls, wi: np.ndarray, wo: np.ndarray) -> _LobeGeometry:
        wi, wo = np.asarray(wi, float), np.asarray(wo, float)
        ci, co = wi[:, 2], wo[:, 2]
        valid = (ci > 0) & (co > 0)
        h = wi + wo
        h = h / np.linalg.norm(h, axis=-1, keepdims=True)
        return cls(
            cos_i=np.where(valid, ci, 1.0),
            cos_o=np.where(valid, co, 1.0),
            cos_h=h[:, 2],
            vh=np.abs(np.sum(wo * h, axis=-1)),
            valid=valid,
        )

    def brdf(self, roughness: Any, diffuse: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """``diffuse + weight D V`` (N, 3) or (B, N, 3), 0 below the horizon: ``D V`` is
        :func:`brdf_fit.physics.ggx_lobe` at ``alpha = roughness^2`` (the sample viewer's
        ``V_GGX`` is Smith's G2 over the microfacet denominator, multiplied through)."""
        r = np.asarray(roughness, float)[..., None]
        dv = ggx_lobe(self.cos_i, self.cos_o, self.cos_h, r * r)
        return np.where(self.valid[:, None], diffuse + weight * dv[..., None], 0.0)


def _dielectric_terms(
    geo: _LobeGeometry, base_color: Any, ior: Any, specular_factor: Any, specular_color: Any
) -> tuple[np.ndarray, np.ndarray]:
    """``(diffuse, weight)`` of glTF's dielectric (module doc) for :meth:`_LobeGeometry.brdf`:
    neither depends on the roughness."""
    ior = np.asarray(ior, float)[..., None]
    f0 = np.minimum(r0_from_ior(1.0, ior) * np.asarray(specular_color, float), 1.0)
    fr = fresnel_schlick(geo.vh[:, None], f0[..., None, :], xp=np)
    # max_c Fr_c is Schlick's curve of the largest F0 (it rises with F0): one curve, not a reduction
    fr_max = fresnel_schlick(geo.vh[:, None], np.max(f0, axis=-1)[..., None, None], xp=np)
    s = np.asarray(specular_factor, float)[..., None, None]
    kd = np.asarray(base_color, float)[..., None, :]
    return (1.0 - s * fr_max) * kd / np.pi, s * fr


def _metal_terms(geo: _LobeGeometry, base_color: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(diffuse, weight)`` of glTF's metal for :meth:`_LobeGeometry.brdf`: no diffuse term."""
    fr = fresnel_schlick(geo.vh[:, None], np.asarray(base_color, float)[..., None, :], xp=np)
    return np.zeros((1, 1)), fr


#: Materials searched at once (each trial is an array of (materials, directions, 3) float64).
CHUNK = 32


def _metal_inputs(plan: Plan) -> tuple[np.ndarray, list[str], list[str]]:
    """The closest glTF metal's base colour for a conductor plan (module doc), what was clamped and
    what is lost."""
    fitted = plan.model
    f0 = conductor_f0(float(fitted.n), float(fitted.k))
    ks = np.asarray(plan.rgb(plan.shader_model.ks))
    color = ks * f0
    clamped = []
    if np.any(color > 1):
        clamped.append(f"baseColorFactor: Ks F(1) = {color.tolist()} clamped to 1")
        color = np.minimum(color, 1.0)
    notes = [
        f"glTF's metallic workflow has no complex index: baseColorFactor = Ks F_conductor(1) with n = "
        f"{float(fitted.n):.6g}, k = {float(fitted.k):.6g} (F(1) = {f0:.6g}), and Schlick's curve from it, "
        "which rises to 1 at grazing where the fit's Ks F(n, k) rises to Ks",
    ]
    kd = np.asarray(plan.rgb(plan.shader_model.kd))
    if np.any(kd > 0):
        notes.append(
            "a metal has no diffuse term in glTF: the fit's Kd / pi = ("
            + ", ".join(f"{x / np.pi:.3g}" for x in kd)
            + ") 1/sr is dropped"
        )
    return color, clamped, notes


def _dielectric_inputs(plan: Plan) -> tuple[np.ndarray, float, float, np.ndarray, list[str]]:
    """``(baseColor, ior, specularFactor, specularColor, clamped)`` for a dielectric plan (module doc)."""
    sm = plan.shader_model
    clamped = []
    kd = np.asarray(plan.rgb(sm.kd))
    ks = np.asarray(plan.rgb(sm.ks))
    if np.any(kd > 1):
        clamped.append(f"baseColorFactor: Kd {kd.tolist()} clamped to 1")
        kd = np.minimum(kd, 1.0)
    s = float(np.max(ks))
    if s > 1:
        clamped.append(f"specularFactor: max Ks = {s:.6g} clamped to 1")
    color = ks / s if s > 0 else np.ones(3)
    s = min(s, 1.0)
    ior = float(sm.n)
    if ior < 1.0:
        clamped.append(f"ior: n = {ior:.6g} < 1 is not allowed by KHR_materials_ior; 1 used")
        ior = 1.0
    return kd, ior, s, color, clamped


def gltf_conversions(plans: Sequence[Plan]) -> list[GltfConversion]:
    """:func:`gltf_conversion` of each plan (of one scene), the searches of many plans run together
    (each plan's result is the one it has alone)."""
    plans = [in_rec709(p) for p in plans]
    if any(p.scene != plans[0].scene for p in plans):
        raise ValueError("gltf_conversions: the plans must share one scene (one grid of directions)")
    out: list[GltfConversion] = []
    for start in range(0, len(plans), CHUNK):
        out += _conversions(plans[start : start + CHUNK])
    return out


def _conversions(plans: list[Plan]) -> list[GltfConversion]:
    """One batch of :func:`gltf_conversions`: the dielectrics and the metals (module doc) each searched
    together."""
    scene = plans[0].scene
    wi, wo = conversion_grid(scene)
    geo = _LobeGeometry.of(wi, wo)
    out: dict[int, GltfConversion] = {}
    metal = [i for i, p in enumerate(plans) if p.model.fresnel == "conductor"]
    dielectric = [i for i, p in enumerate(plans) if p.model.fresnel != "conductor"]
    if metal:
        inputs = [_metal_inputs(plans[i]) for i in metal]
        color = np.stack([x[0] for x in inputs])
        target = fitted_values_batch([plans[i].model for i in metal], wi, wo)
        metric = LogMetric(target, wi[:, 2])
        terms = _metal_terms(geo, color)  # the roughness alone changes in the search
        r, rms = search_log(lambda x: metric.rms(geo.brdf(x, *terms)), ROUGHNESS_RANGE, batch=len(metal))
        for j, i in enumerate(metal):
            f = geo.brdf(r[j], terms[0], terms[1][j])  # gltf_metal_brdf at the found roughness
            max_abs, max_rel = conversion_errors(f, target[j])
            notes = [
                *inputs[j][2],
                f"the conversion error (GGX, Smith, Schlick, no diffuse) is rms_log = {rms[j]:.3g}, "
                f"max_abs = {max_abs:.3g} 1/sr",
            ]
            out[i] = GltfConversion(
                roughness=float(r[j]),
                alpha=float(r[j] * r[j]),
                base_color=tuple(float(x) for x in color[j]),
                ior=1.5,
                specular_factor=1.0,
                specular_color=(1.0, 1.0, 1.0),
                rms_log=float(rms[j]),
                max_abs=max_abs,
                max_rel=max_rel,
                samples=len(wi),
                clamped=tuple(inputs[j][1]),
                metallic=1.0,
                notes=tuple(notes),
                verdict=judge(f, target[j], wi, wo, scene),
            )
    if dielectric:
        inputs_d = [_dielectric_inputs(plans[i]) for i in dielectric]
        kd, ior, s, color = (np.stack([x[k] for x in inputs_d]) for k in range(4))
        target = fitted_values_batch([plans[i].model for i in dielectric], wi, wo)
        metric = LogMetric(target, wi[:, 2])
        terms = _dielectric_terms(geo, kd, ior, s, color)
        r, rms = search_log(lambda x: metric.rms(geo.brdf(x, *terms)), ROUGHNESS_RANGE, batch=len(dielectric))
        for j, i in enumerate(dielectric):
            f = geo.brdf(r[j], terms[0][j], terms[1][j])  # gltf_brdf at the found roughness
            max_abs, max_rel = conversion_errors(f, target[j])
            out[i] = GltfConversion(
                roughness=float(r[j]),
                alpha=float(r[j] * r[j]),
                base_color=tuple(float(x) for x in kd[j]),
                ior=float(ior[j]),
                specular_factor=float(s[j]),
                specular_color=tuple(float(x) for x in color[j]),
                rms_log=float(rms[j]),
                max_abs=max_abs,
                max_rel=max_rel,
                samples=len(wi),
                clamped=tuple(inputs_d[j][4]),
                verdict=judge(f, target[j], wi, wo, scene),
            )
    return [out[i] for i in range(len(plans))]


def gltf_conversion(plan: Plan) -> GltfConversion:
    """Fit glTF's roughness to the plan's model over the scene's directions and report the error
    (a conductor fit: the closest metal, module doc). The colours are those of linear Rec.709
    (:func:`.colour.in_rec709`), as glTF requires."""
    return gltf_conversions([plan])[0]


def gltf_document(plan: Plan, conversion: GltfConversion | None = None) -> dict[str, Any]:
    """A minimal glTF 2.0 JSON document holding the one material (``materials[0]``)."""
    c = conversion or gltf_conversion(plan)
    if c.metallic:
        return _metal_document(plan, c)
    material = {
        "name": plan.scene.name or "brdf_fit_material",
        "pbrMetallicRoughness": {
            "baseColorFactor": [*c.base_color, 1.0],
            "metallicFactor": 0.0,
            "roughnessFactor": c.roughness,
        },
        "extensions": {
            "KHR_materials_ior": {"ior": c.ior},
            "KHR_materials_specular": {
                "specularFactor": c.specular_factor,
                "specularColorFactor": list(c.specular_color),
            },
        },
        "extras": {
            "brdf_fit": {
                "source": plan.source,
                "beckmann_m": float(plan.model.m),
                "conversion": c.to_dict(),
                "colour_space": colour_handling(plan).note,
                "note": "roughness fitted to the Beckmann/V-cavity model over the scene's angles; "
                "rms_log is the RMS of ln(1 + f cos) differences, max_abs in 1/sr",
            }
        },
    }
    return {
        "asset": {"version": "2.0", "generator": "brdf-fit"},
        "extensionsUsed": ["KHR_materials_ior", "KHR_materials_specular"],
        "materials": [material],
    }


def _metal_document(plan: Plan, c: GltfConversion) -> dict[str, Any]:
    material = {
        "name": plan.scene.name or "brdf_fit_material",
        "pbrMetallicRoughness": {
            "baseColorFactor": [*c.base_color, 1.0],
            "metallicFactor": 1.0,
            "roughnessFactor": c.roughness,
        },
        "extras": {
            "brdf_fit": {
                "source": plan.source,
                "beckmann_m": float(plan.model.m),
                "conductor": {"n": float(plan.model.n), "k": float(plan.model.k)},
                "conversion": c.to_dict(),
                "notes": list(c.notes),
                "colour_space": colour_handling(plan).note,
                "note": "roughness fitted to the Beckmann/V-cavity conductor model over the scene's angles; "
                "rms_log is the RMS of ln(1 + f cos) differences, max_abs in 1/sr",
            }
        },
    }
    return {"asset": {"version": "2.0", "generator": "brdf-fit"}, "materials": [material]}


def written_values(text: str) -> list[dict[str, Any]]:
    """Every number of ``materials[0]`` in the glTF JSON ``text`` but its ``extras`` (brdf-fit's
    notes), grouped by the object that holds it: ``[{"where": JSON path, "values": {key: value},
    "main": True}]``; what the export summary prints."""
    groups: list[dict[str, Any]] = []

    def walk(obj: dict[str, Any], where: str) -> None:
        values = {
            k: v
            for k, v in obj.items()
            if (isinstance(v, int | float) and not isinstance(v, bool)) or _numbers(v)
        }
        if values:
            groups.append({"where": where, "values": values, "main": True})
        for k, v in obj.items():
            if isinstance(v, dict) and k != "extras":
                walk(v, f"{where}.{k}")

    walk(json.loads(text)["materials"][0], "materials[0]")
    return groups


def _numbers(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, int | float) for x in v)


def gltf_files(plan: Plan, conversion: GltfConversion | None = None) -> dict[str, str]:
    doc = gltf_document(plan, conversion)
    return {"material.gltf": json.dumps(doc, indent=2, allow_nan=False) + "\n"}


def write_gltf(plan: Plan, out_dir: str | Path, *, force: bool = False) -> list[Path]:
    out = Path(out_dir)
    return [atomic_write_text(out / k, v, force=force) for k, v in gltf_files(plan).items()]
