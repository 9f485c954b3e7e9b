"""Conductor maps (``fresnel = "conductor"``) for MaterialX and USD: the single-material conductor
mapping (:mod:`.materialx_conductor`) per texel, from images.

The values per texel are those of :func:`.materialx_conductor.conductor_conversions` (the fitted
roughness r, the gain g on Ks; exact or from the response surface, :mod:`.maps_surface`). The
MaterialX document (1.39, ``colorspace = "lin_rec709"``) is the single-material pbrlib graph,
``conductor_bsdf`` times ``g Ks`` plus a Lambertian ``oren_nayar_diffuse_bsdf`` of Kd, in a
``surface``, with each input that varies per texel fed by ``image`` nodes (MaterialX Specification
1.39, "Standard Source Nodes" > ``image``; "Standard Operator Nodes" > ``multiply``, ``convert``,
``combine2``):

- ``multiply`` (``ND_multiply_bsdfC``) ``in2`` <- ``tint.png`` (``srgb_texture``): ``g Ks``,
  clamped to 1;
- ``oren_nayar_diffuse_bsdf`` ``color`` <- ``diffuse_color.png`` (``srgb_texture``): Kd, clamped
  to 1 (every texel's: those whose Kd the single-material plan would leave out add Kd / pi <= the
  scene's BRDF tolerance);
- ``conductor_bsdf`` ``roughness`` <- ``combine2`` of ``r * r`` twice, r from
  ``specular_roughness.png`` (a ``float`` image, data): pbrlib takes GGX alpha = r^2;
- ``conductor_bsdf`` ``ior`` and ``extinction`` <- ``convert`` (float to color3) of
  ``ior.png`` and ``extinction.png`` (16-bit ``float`` images, data) times their scales (a
  ``multiply`` by the largest n and k of the maps, written in the document: the codes hold
  ``n / scale`` and ``k / scale``, 1.5e-5 of the scale apart).

The USD layer (:mod:`.maps_usd`) holds what the single-material USD export's preview surface holds
for a conductor (:func:`.usd.preview_surface_inputs`): the metallic workflow
(``useSpecularWorkflow = 0``, ``metallic = 1``), ``diffuseColor`` <- ``diffuse_color.png``
(sRGB) ``min(g Ks F_conductor(1), 1)`` per texel, ``roughness`` <- ``roughness.png`` (raw) r.
The conversion error reported for either target is that of the MaterialX graph, from its decoded
textures, as the single-material USD export reports the network's (the preview surface's own is
not computed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from brdf_fit.export._maps import (
    Texels,
    TextureSet,
    check_line,
    from_linear_codes,
    from_scaled_codes16,
    from_srgb_codes,
    linear_codes,
    scaled_codes16,
    srgb_codes,
)
from brdf_fit.export._scene import Scene

__all__ = ["MATERIALX_FILES", "conductor_texture_set", "materialx_document"]

MATERIALX_FILES = (
    "material.mtlx",
    "tint.png",
    "diffuse_color.png",
    "specular_roughness.png",
    "ior.png",
    "extinction.png",
)


def conductor_texture_set(texels: Texels, scene: Scene, **surface: int) -> TextureSet:
    """The conductor graph's inputs per texel as textures (module doc); shared with the USD target."""
    from brdf_fit.export._maps_surface import roughness_and_gain
    from brdf_fit.export._materialx_conductor import conductor_bsdf_brdf, conductor_conversions

    rough, gain, conv = roughness_and_gain(texels, scene, conductor_conversions, **surface)
    tint = gain[..., None] * np.maximum(texels.ks, 0.0)
    clamped = {
        "tint (g Ks > 1)": int(np.sum(np.any(tint > 1.0, axis=-1))),
        "diffuse_color (Kd > 1)": int(np.sum(np.any(texels.kd > 1.0, axis=-1))),
    }
    assert texels.k is not None  # a conductor's maps hold k (read_texels)
    scales = {"ior": _scale(texels.n), "extinction": _scale(texels.k)}
    images = {
        "tint.png": srgb_codes(tint),
        "diffuse_color.png": srgb_codes(texels.kd),
        "specular_roughness.png": linear_codes(rough),
        "ior.png": scaled_codes16(texels.n, scales["ior"]),
        "extinction.png": scaled_codes16(texels.k, scales["extinction"]),
    }
    decoded = {
        "tint": from_srgb_codes(images["tint.png"]),
        "diffuse_color": from_srgb_codes(images["diffuse_color.png"]),
        "specular_roughness": from_linear_codes(images["specular_roughness.png"]),
        "ior": from_scaled_codes16(images["ior.png"], scales["ior"]),
        "extinction": from_scaled_codes16(images["extinction.png"], scales["extinction"]),
    }

    def brdf(wi: np.ndarray, wo: np.ndarray, v: dict[str, Any]) -> np.ndarray:
        r = float(v["specular_roughness"])
        return conductor_bsdf_brdf(
            wi, wo, r * r, float(v["ior"]), float(v["extinction"]), v["tint"], v["diffuse_color"]
        )

    notes = [
        "conductor_bsdf evaluates the fit's exact conductor Fresnel of each texel's n + i k (ior.png, "
        f"extinction.png: 16-bit codes of n / {scales['ior']:.6g} and k / {scales['extinction']:.6g})",
        "GGX with height-correlated Smith G2 replaces Beckmann and the V-cavity G: alpha = r^2, r and the "
        "gain g on Ks fitted per texel over the scene's directions (tint.png = g Ks)",
        "Kd / pi is an oren_nayar_diffuse_bsdf of roughness 0 (Lambert) added to the conductor lobe",
        "MaterialX's GGX energy compensation (1 + F (1 - E_ss) / E_ss) is not in the reported error",
    ]
    constants = {"ior_scale": scales["ior"], "extinction_scale": scales["extinction"]}
    return TextureSet(images, decoded, constants, conv.report, clamped, brdf, notes)


def _scale(x: np.ndarray) -> float:
    """The largest value of a map (1 where all are 0): the codes hold ``x / scale``."""
    top = float(np.max(x))
    return top if top > 0 else 1.0


@dataclass(frozen=True)
class _Link:
    """An input connected to the output of the node ``node``."""

    node: str


def materialx_document(texels: Texels, ts: TextureSet, report: dict[str, Any], name: str) -> str:
    """The ``.mtlx`` text of the conductor graph fed by images (module doc)."""
    from brdf_fit._optional import require
    from brdf_fit.export._materialx import PURPOSE, _set

    mx = require("MaterialX", PURPOSE)
    doc = mx.createDocument()
    doc.setColorSpace("lin_rec709")  # the working space the srgb_texture images are decoded into

    def node(category: str, node_name: str, kind: str, nodedef: str, **inputs: tuple[str, Any]):
        out = doc.addNode(category, node_name, kind)
        out.setNodeDefString(nodedef)
        for key, (input_kind, value) in inputs.items():
            if isinstance(value, _Link):
                out.addInput(key, input_kind).setConnectedNode(made[value.node])
            elif input_kind == "filename":
                file = out.addInput(key, "filename")
                file.setValueString(value)
                if kind == "color3":  # sRGB-encoded 8-bit colour; a float image is data, read as it is
                    file.setColorSpace("srgb_texture")
            else:
                _set(out, key, input_kind, value)
        made[node_name] = out
        return out

    made: dict[str, Any] = {}
    L = _Link
    for key, kind in (("tint", "color3"), ("diffuse_color", "color3"), ("specular_roughness", "float")):
        node("image", f"{key}_image", kind, f"ND_image_{kind}", file=("filename", f"{key}.png"))
    r = L("specular_roughness_image")
    node("multiply", "alpha", "float", "ND_multiply_float", in1=("float", r), in2=("float", r))
    node(
        "combine2",
        "alpha2",
        "vector2",
        "ND_combine2_vector2",
        in1=("float", L("alpha")),
        in2=("float", L("alpha")),
    )
    for key in ("ior", "extinction"):
        node("image", f"{key}_image", "float", "ND_image_float", file=("filename", f"{key}.png"))
        scale = ("float", ts.constants[f"{key}_scale"])
        node(
            "multiply",
            f"{key}_value",
            "float",
            "ND_multiply_float",
            in1=("float", L(f"{key}_image")),
            in2=scale,
        )
        node(
            "convert",
            f"{key}_color",
            "color3",
            "ND_convert_float_color3",
            **{"in": ("float", L(f"{key}_value"))},
        )
    node(
        "conductor_bsdf",
        f"{name}_conductor",
        "BSDF",
        "ND_conductor_bsdf",
        weight=("float", 1.0),
        ior=("color3", L("ior_color")),
        extinction=("color3", L("extinction_color")),
        roughness=("vector2", L("alpha2")),
        distribution=("string", "ggx"),
    )
    lobe = ("BSDF", L(f"{name}_conductor"))
    node(
        "multiply", f"{name}_specular", "BSDF", "ND_multiply_bsdfC", in1=lobe, in2=("color3", L("tint_image"))
    )
    node(
        "oren_nayar_diffuse_bsdf",
        f"{name}_diffuse",
        "BSDF",
        "ND_oren_nayar_diffuse_bsdf",
        weight=("float", 1.0),
        color=("color3", L("diffuse_color_image")),
        roughness=("float", 0.0),
    )
    both = {"in1": ("BSDF", L(f"{name}_specular")), "in2": ("BSDF", L(f"{name}_diffuse"))}
    node("add", f"{name}_bsdf", "BSDF", "ND_add_bsdf", **both)
    shader = node("surface", f"SR_{name}", "surfaceshader", "ND_surface", bsdf=("BSDF", L(f"{name}_bsdf")))
    shader.setDocString(
        f"brdf-fit: fitted Cook-Torrance conductor maps ({report['maps']}); the single-material conductor "
        f"conversion per texel (conversion.json); {check_line(report['check'])}; " + "; ".join(ts.notes)
    )
    doc.addMaterialNode(name, shader)
    return mx.writeToXmlString(doc)
