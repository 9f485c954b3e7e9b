"""MaterialX target: an OpenPBR Surface material (and a Standard Surface variant), with the conversion error.

The document (MaterialX 1.39, ``colorspace = "lin_rec709"``: the colours are converted to linear
Rec.709 by :mod:`.colour`, or carry no label where their space is unknown) holds,
as the OpenPBR maintainers' example materials do, one ``open_pbr_surface`` node (OpenPBR Surface
1.1, ``ND_open_pbr_surface_surfaceshader``) feeding a ``surfacematerial``; and a second pair with a
``standard_surface`` (Autodesk Standard Surface 1.0.1, ``ND_standard_surface_surfaceshader``) for
renderers without OpenPBR.

The mapping of the fitted material (``plan.shader_model``: ``f = Kd / pi + Ks F_n D_m G_V / (4 cos
cos)``, Beckmann D of RMS slope m, V-cavity G, exact dielectric Fresnel of index n), each input
with the OpenPBR specification v1.1 section that defines it (:mod:`brdf_fit.physics` restates the
formulas):

==============================  ===================================================================
``open_pbr_surface`` input      value
==============================  ===================================================================
``base_weight``                 1 ("Dielectric base" > "Glossy-diffuse": scales ``base_color``)
``base_color``                  Kd (0 where the plan left the diffuse term out; clamped to 1).
                                OpenPBR weights the diffuse by ``1 - E_spec(wo)``, the specular
                                lobe's directional albedo; ours is ``Kd / pi`` (or ``(1 - F) Kd /
                                pi`` coated): the difference counts in the conversion error.
``base_metalness``              0 ("Base": a dielectric)
``base_diffuse_roughness``      0 ("Glossy-diffuse": the diffuse lobe is Lambertian at 0)
``specular_weight``             1, or ``max(g Ks)`` where that exceeds 1 ("Dielectric base": it scales F0
                                through the modulated IOR ``eta'``, not the whole lobe)
``specular_color``              ``g Ks`` (``g Ks / max(g Ks)`` where the maximum exceeds 1), g a
                                fitted gain (below). It multiplies the dielectric reflection at
                                every angle, F0 and F90 alike ("Dielectric base"), as Ks does; glTF's
                                ``specularColorFactor`` scales F0 only.
``specular_roughness``          fitted (below); GGX ``alpha = specular_roughness^2`` ("Microfacet
                                model"), height-correlated Smith G2
``specular_ior``                n (the same exact dielectric Fresnel, "Dielectric base")
==============================  ===================================================================

``specular_roughness`` is fitted as the glTF target fits its roughness (:mod:`.conversion`): the
value in [0.01, 1] that minimises the RMS of ``ln(1 + f_OpenPBR cos_i) - ln(1 + f_fit cos_i)`` over
the scene's directions, ``f_OpenPBR`` from the independent reference
:func:`brdf_fit.physics.open_pbr_brdf`. For each roughness tried, a gain ``g`` on
``specular_color`` in [0.25, min(4, 1 / max Ks)] is fitted too. It is cheap (``specular_color``
scales ``f_spec`` alone: ``E_spec`` is untinted), and it matters: GGX's long tail and Smith's G2
hold less of the lobe near the peak than Beckmann with the V-cavity G at the same width, so with
``g = 1`` the roughness has to trade the peak against the tail (on the Cornell fits g is 1.0-1.6
and the error drops by up to half). ``g Ks <= 1`` keeps the lobe exact, where a
``specular_weight > 1`` would change the shape of the Fresnel curve. The naive conversions
(``alpha = m``, i.e. ``specular_roughness = sqrt(m)``; and ``specular_roughness = m``, both with
``specular_color = Ks``) are reported beside it. What OpenPBR cannot represent (GGX and Smith for
Beckmann and the V-cavity G, the ``1 - E_spec`` weighting of the diffuse, values above 1 clamped)
is all in the reported error (:class:`OpenPBRConversion`), that of the material written, which
``plan.json`` and ``plan.txt`` carry.

A conductor fit (``fresnel="conductor"``) is written instead as a pbrlib graph around
``conductor_bsdf`` with the fit's complex index (:mod:`.materialx_conductor`, which says why and what
differs); :func:`material_conversion` picks the conversion, :func:`materialx_document` the document.

Standard Surface (its specification, "Specular" and "Base"; the same MaterialX ``dielectric_bsdf``
with GGX ``alpha = specular_roughness^2``): ``base = 1``, ``base_color = Kd``, ``metalness = 0``,
``diffuse_roughness = 0``, ``specular = min(max(g Ks), 1)`` (a weight on the whole lobe and on
the albedo the diffuse loses), ``specular_color = g Ks / max(g Ks)``, ``specular_roughness`` and
``specular_IOR`` as for OpenPBR. Its conversion error is not computed (it differs from OpenPBR's by
the factor ``specular`` on ``E_spec``).

References
----------
- OpenPBR Surface specification v1.1, sections "Model" > "Dielectric base" (specular parameters,
  "Glossy-diffuse") and "Microfacet model"; MaterialX 1.39 ``libraries/bxdf/open_pbr_surface.mtlx``.
- MaterialX Specification 1.39, "MaterialX Physically Based Shading Nodes" (``dielectric_bsdf``,
  ``layer``) and "Material Nodes" (``surfacematerial``).
- Autodesk Standard Surface 1.0 specification; MaterialX ``libraries/bxdf/standard_surface.mtlx``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from brdf_fit._optional import require
from brdf_fit.export._colour import colour_handling, in_rec709
from brdf_fit.export._conversion import (
    ROUGHNESS_RANGE,
    LogMetric,
    best_gain,
    conversion_errors,
    conversion_grid,
    conversion_text,
    fitted_values_batch,
    gain_bounds,
    judge,
    log_rms,
    search_log,
)
from brdf_fit.export._materialx_conductor import ConductorConversion, conductor_conversion, conductor_graph
from brdf_fit.export._plan import Plan
from brdf_fit.export._plan_terms import refuse_conductor
from brdf_fit.io import atomic_write_text
from brdf_fit.physics import OpenPBRMaterial, open_pbr_brdf, open_pbr_lobes, r0_from_ior

__all__ = [
    "OpenPBRConversion",
    "check_available",
    "material_conversion",
    "material_name",
    "materialx_document",
    "materialx_files",
    "openpbr_conversion",
    "openpbr_conversions",
    "write_materialx",
    "written_values",
]

PURPOSE = "the MaterialX export target (--target materialx)"


@dataclass(frozen=True)
class OpenPBRConversion:
    """The ``open_pbr_surface`` inputs for a plan and what they cost (fields as in :class:`GltfConversion`).

    ``rms_log`` is the metric (unitless) of the material written; ``specular_gain`` the fitted g
    (module doc); ``max_abs`` (1/sr) and ``max_rel`` the largest absolute and relative differences
    of f over the grid (relative where ``f_fit > 1e-6``); ``samples`` the number of direction pairs;
    ``naive_rms_log`` the metric of the naive roughness mappings, for comparison.
    """

    specular_roughness: float
    alpha: float
    base_color: tuple[float, float, float]
    specular_ior: float
    specular_weight: float
    specular_color: tuple[float, float, float]
    specular_gain: float
    rms_log: float
    max_abs: float
    max_rel: float
    samples: int
    clamped: tuple[str, ...]
    naive_rms_log: dict[str, float] = field(default_factory=dict)
    #: the radiance error against the scene's tolerance (:func:`.verdict.judge`)
    verdict: dict[str, Any] = field(default_factory=dict)

    def material(self) -> OpenPBRMaterial:
        """The converted material as :class:`brdf_fit.physics.OpenPBRMaterial`."""
        return OpenPBRMaterial(
            base_color=self.base_color,
            specular_weight=self.specular_weight,
            specular_color=self.specular_color,
            specular_roughness=self.specular_roughness,
            specular_ior=self.specular_ior,
        )

    def inputs(self) -> dict[str, float | tuple[float, float, float]]:
        """``{open_pbr_surface input: value}``: what the document sets."""
        return {
            "base_weight": 1.0,
            "base_color": self.base_color,
            "base_metalness": 0.0,
            "base_diffuse_roughness": 0.0,
            "specular_weight": self.specular_weight,
            "specular_color": self.specular_color,
            "specular_roughness": self.specular_roughness,
            "specular_ior": self.specular_ior,
        }

    def to_dict(self) -> dict[str, Any]:
        return {"model": "open_pbr_surface (OpenPBR Surface 1.1)"} | asdict(self)

    def summary(self) -> str:
        """The lines of ``plan.txt`` and of the export summary."""
        return conversion_text(
            "OpenPBR Surface (GGX, height-correlated Smith G2, exact Fresnel)", self.to_dict()
        )


def check_available() -> None:
    """Raise the one-line error naming ``brdf-fit[materialx]`` where MaterialX is missing."""
    require("MaterialX", PURPOSE)


#: Materials searched at once (each trial holds the albedo quadrature of every material:
#: about 1.2 MB of float64 per material and array).
CHUNK = 16


def _openpbr_inputs(plan: Plan) -> tuple[np.ndarray, np.ndarray, float, list[str]]:
    """``(base_color, Ks, specular_ior, clamped)`` of a dielectric plan (module doc)."""
    sm = plan.shader_model
    clamped = []
    kd = np.asarray(plan.rgb(sm.kd))
    ks = np.asarray(plan.rgb(sm.ks))
    if np.any(kd > 1):
        clamped.append(f"base_color: Kd {kd.tolist()} clamped to 1")
        kd = np.minimum(kd, 1.0)
    ior = float(sm.n)
    if ior < 1.0:
        clamped.append(f"specular_ior: n = {ior:.6g} < 1 (the ambient medium is denser); 1 used")
        ior = 1.0
    return kd, ks, ior, clamped


def openpbr_conversion(plan: Plan) -> OpenPBRConversion:
    """Fit OpenPBR's ``specular_roughness`` and the lobe's gain to the plan's model over the scene's
    directions (module doc) and report the error of the material written. The colours are those
    of linear Rec.709 (:func:`.colour.in_rec709`)."""
    return openpbr_conversions([plan])[0]


def openpbr_conversions(plans: Sequence[Plan]) -> list[OpenPBRConversion]:
    """:func:`openpbr_conversion` of each plan (of one scene), the searches of many plans run together
    (each plan's result is the one it has alone)."""
    for p in plans:
        refuse_conductor(p, "openpbr_conversion (the OpenPBR dielectric; a conductor: material_conversion)")
    plans = [in_rec709(p) for p in plans]
    if any(p.scene != plans[0].scene for p in plans):
        raise ValueError("openpbr_conversions: the plans must share one scene (one grid of directions)")
    out: list[OpenPBRConversion] = []
    for start in range(0, len(plans), CHUNK):
        out += _openpbr_batch(plans[start : start + CHUNK])
    return out


def _openpbr_batch(plans: list[Plan]) -> list[OpenPBRConversion]:
    inputs = [_openpbr_inputs(p) for p in plans]
    kd, ks = np.stack([x[0] for x in inputs]), np.stack([x[1] for x in inputs])
    ior = np.array([x[2] for x in inputs])
    base = OpenPBRMaterial(base_color=kd, specular_color=ks, specular_ior=ior)
    scene = plans[0].scene
    wi, wo = conversion_grid(scene)
    target = fitted_values_batch([p.model for p in plans], wi, wo)
    metric = LogMetric(target, wi[:, 2])
    # g Ks stays <= 1 where Ks allows: specular_color then carries the whole lobe exactly, whereas a
    # specular_weight > 1 scales F0 alone (through eta'), a different Fresnel curve.
    gains = gain_bounds(np.max(ks, axis=-1))

    def gain_at(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # specular_color scales f_spec only (E_spec is untinted), so the gain is fitted on fixed lobes
        return best_gain(metric, *open_pbr_lobes(wi, wo, base.with_roughness(x)), gains)

    r, _ = search_log(lambda x: gain_at(x)[1], ROUGHNESS_RANGE, batch=len(plans))
    gain, _ = gain_at(r)
    m = np.array([float(p.shader_model.m) for p in plans])
    # the direct mappings: specular_color = Ks, no gain
    naive = {
        label: metric.rms(open_pbr_brdf(wi, wo, base.with_roughness(np.minimum(x, 1.0))))
        for label, x in (
            ("specular_roughness = sqrt(m) (alpha = m), specular_color = Ks", np.sqrt(m)),
            ("specular_roughness = m, specular_color = Ks", m),
        )
    }
    out = []
    for j in range(len(plans)):
        clamped = list(inputs[j][3])
        lobe = gain[j] * ks[j]
        s = float(np.max(lobe))
        weight, color = (s, lobe / s) if s > 1 else (1.0, lobe)
        if s > 1:
            clamped.append(
                f"specular_color: Ks reaches {s:.6g} > 1: specular_color = Ks / max Ks, specular_weight = "
                f"{s:.6g} (which scales F0 only)"
            )
        f0 = r0_from_ior(1.0, ior[j])
        if weight * f0 > 0.99999:
            clamped.append(f"specular_weight * F0 = {weight * f0:.6g} clamped to 0.99999 (as MaterialX does)")
        mat = OpenPBRMaterial(
            base_color=tuple(float(x) for x in kd[j]),
            specular_color=tuple(float(x) for x in color),
            specular_roughness=float(r[j]),
            specular_weight=weight,
            specular_ior=float(ior[j]),
        )
        f = open_pbr_brdf(wi, wo, mat)
        max_abs, max_rel = conversion_errors(f, target[j])
        out.append(
            OpenPBRConversion(
                specular_roughness=float(r[j]),
                alpha=float(r[j] * r[j]),
                base_color=mat.base_color,
                specular_ior=float(ior[j]),
                specular_weight=weight,
                specular_color=mat.specular_color,
                specular_gain=float(gain[j]),
                rms_log=log_rms(f, target[j], wi[:, 2]),
                max_abs=max_abs,
                max_rel=max_rel,
                samples=len(wi),
                clamped=tuple(clamped),
                naive_rms_log={k: float(v[j]) for k, v in naive.items()},
                verdict=judge(f, target[j], wi, wo, scene),
            )
        )
    return out


def material_conversion(plan: Plan) -> OpenPBRConversion | ConductorConversion:
    """The conversion the MaterialX and USD targets write: :func:`.materialx_conductor.conductor_conversion`
    for a conductor fit, else :func:`openpbr_conversion`."""
    if plan.model.fresnel == "conductor":
        return conductor_conversion(plan)
    return openpbr_conversion(plan)


def material_name(plan: Plan) -> str:
    """The material's name: the scene's name (or ``brdf_fit_material``) made a valid MaterialX and
    USD identifier (letters, digits and ``_``, not starting with a digit)."""
    raw = plan.scene.name or "brdf_fit_material"
    name = "".join(ch if ch.isascii() and (ch.isalnum() or ch == "_") else "_" for ch in raw)
    return f"_{name}" if name[:1].isdigit() else name


def _set(node: Any, name: str, kind: str, value: Any) -> None:
    # Values as strings with 9 significant digits: MaterialX's own formatting keeps 6.
    if kind == "string":
        text = str(value)
    elif kind in ("color3", "vector2"):
        text = ", ".join(f"{float(x):.9g}" for x in value)
    else:
        text = f"{float(value):.9g}"
    node.addInput(name, kind).setValueString(text)


def _document(mx: Any, plan: Plan) -> Any:
    """An empty document with the colour space of the colours it will hold (:mod:`.colour`): none
    where that is unknown, rather than a false ``lin_rec709``."""
    doc = mx.createDocument()
    label = colour_handling(plan).materialx
    if label is not None:
        doc.setColorSpace(label)
    return doc


def written_values(text: str) -> list[dict[str, Any]]:
    """Every input value of every node of the ``.mtlx`` ``text``, read back with MaterialX:
    ``[{"where": "<category> <node name>", "values": {input: value}, "main": bool}]`` (``main``: not
    the Standard Surface variant, whose error is not computed); what the export summary prints."""
    mx = require("MaterialX", PURPOSE)
    doc = mx.createDocument()
    mx.readFromXmlString(doc, text)
    groups = []
    for node in doc.getNodes():
        values: dict[str, Any] = {}
        for inp in node.getInputs():
            if inp.getConnectedNode() is not None or not inp.hasValueString():
                continue
            text_value = inp.getValueString()
            if inp.getType() == "string":
                values[inp.getName()] = text_value
            else:
                parts = [float(x) for x in text_value.split(",")]
                values[inp.getName()] = parts[0] if len(parts) == 1 else tuple(parts)
        if values:
            where = f"{node.getCategory()} {node.getName()}"
            groups.append(
                {"where": where, "values": values, "main": node.getCategory() != "standard_surface"}
            )
    return groups


def _conductor_document(mx: Any, plan: Plan, c: ConductorConversion) -> str:
    """The pbrlib graph of :mod:`.materialx_conductor` for a conductor fit."""
    name = material_name(plan)
    doc = _document(mx, plan)
    nodes = conductor_graph(name, c)
    made: dict[str, Any] = {}
    for spec in nodes:
        node = doc.addNode(spec.category, spec.name, spec.type)
        for key, (kind, value) in spec.inputs.items():
            if kind == "BSDF":
                node.addInput(key, kind).setConnectedNode(made[value])
            else:
                _set(node, key, kind, value)
        made[spec.name] = node
    shader = made[nodes[-1].name]
    shader.setDocString(
        f"brdf-fit: fitted Cook-Torrance conductor (Beckmann m = {float(plan.model.m):.6g}, n + i k = "
        f"{c.ior:.6g} + {c.extinction:.6g} i) from {plan.source or 'params.json'}; "
        + "; ".join([*c.notes, colour_handling(plan).note])
    )
    doc.addMaterialNode(name, shader)
    return mx.writeToXmlString(doc)


def materialx_document(plan: Plan, conversion: OpenPBRConversion | ConductorConversion | None = None) -> str:
    """The ``.mtlx`` text (module doc). Needs the ``materialx`` package (``brdf-fit[materialx]``)."""
    mx = require("MaterialX", PURPOSE)
    c = conversion or material_conversion(plan)
    if isinstance(c, ConductorConversion):
        return _conductor_document(mx, plan, c)
    name = material_name(plan)
    doc = _document(mx, plan)
    note = (
        f"brdf-fit: fitted Cook-Torrance (Beckmann m = {float(plan.model.m):.6g}, "
        f"n = {float(plan.model.n):.6g}) "
        f"from {plan.source or 'params.json'}; specular_roughness fitted over the scene's directions: "
        f"rms_log {c.rms_log:.4g} (RMS of ln(1 + f cos) differences), max_abs {c.max_abs:.4g} 1/sr, "
        f"max_rel {c.max_rel:.4g}; {colour_handling(plan).note}"
    )
    kinds = {"base_color": "color3", "specular_color": "color3"}
    shader = doc.addNode("open_pbr_surface", f"SR_{name}", "surfaceshader")
    shader.setDocString(note)
    for key, value in c.inputs().items():
        _set(shader, key, kinds.get(key, "float"), value)
    doc.addMaterialNode(name, shader)

    s = max(c.specular_weight * max(c.specular_color), 0.0)
    std = doc.addNode("standard_surface", f"SR_{name}_standard_surface", "surfaceshader")
    std.setDocString(
        "Autodesk Standard Surface variant of the same mapping; its conversion error is not computed"
    )
    tint = tuple(x / s for x in np.asarray(c.specular_color) * c.specular_weight) if s > 0 else (1.0,) * 3
    for key, kind, value in (
        ("base", "float", 1.0),
        ("base_color", "color3", c.base_color),
        ("diffuse_roughness", "float", 0.0),
        ("metalness", "float", 0.0),
        ("specular", "float", min(s, 1.0)),
        ("specular_color", "color3", tint),
        ("specular_roughness", "float", c.specular_roughness),
        ("specular_IOR", "float", c.specular_ior),
    ):
        _set(std, key, kind, value)
    doc.addMaterialNode(f"{name}_standard_surface", std)
    return mx.writeToXmlString(doc)


def materialx_files(
    plan: Plan, conversion: OpenPBRConversion | ConductorConversion | None = None
) -> dict[str, str]:
    return {"material.mtlx": materialx_document(plan, conversion)}


def write_materialx(plan: Plan, out_dir: str | Path, *, force: bool = False) -> list[Path]:
    out = Path(out_dir)
    return [atomic_write_text(out / k, v, force=force) for k, v in materialx_files(plan).items()]
