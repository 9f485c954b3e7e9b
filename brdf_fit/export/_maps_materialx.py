"""MaterialX from maps: the single-material OpenPBR mapping (:mod:`.materialx`) per texel, from images.

The document (MaterialX 1.39) holds one ``open_pbr_surface`` (OpenPBR Surface 1.1) feeding a
``surfacematerial``, as the single-material MaterialX target writes; the inputs that vary per texel
are connected to ``image`` nodes (MaterialX Specification 1.39, "Standard Source Nodes" >
"Texture Nodes": ``image``, with its ``file`` a ``filename`` relative to the document and the
default ``texcoord`` of the geometry's first UV set):

- ``base_color`` <- ``base_color.png`` (``colorspace = "srgb_texture"``): Kd, clamped to 1;
- ``specular_color`` <- ``specular_color.png`` (``srgb_texture``): ``g Ks``, g the gain fitted with
  the roughness (:func:`.materialx.openpbr_conversion`), clamped to 1 (``specular_weight`` stays 1:
  a per-texel weight would need its own texture);
- ``specular_roughness`` <- ``specular_roughness.png`` (a ``float`` image: data, no colour space).

The roughness and the gain are those of :func:`.materialx.openpbr_conversion` per texel (exact, or
from the response surface of :mod:`.maps_surface`, one per regime: the gain at its bound
``1 / max Ks`` or within its range); ``specular_ior`` is one value, the converted texels' median
n (as for glTF, :mod:`.maps`); ``base_weight = 1``, ``base_metalness = 0``,
``base_diffuse_roughness = 0`` and ``specular_weight = 1`` as in the single-material document.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from brdf_fit.export._maps import (
    Texels,
    TextureSet,
    check_line,
    from_linear_codes,
    from_srgb_codes,
    linear_codes,
    srgb_codes,
)
from brdf_fit.export._scene import Scene

__all__ = ["DOCUMENT", "FILES", "documents", "files", "openpbr_texture_set", "texture_set"]

DOCUMENT = "material.mtlx"
FILES = (DOCUMENT, "base_color.png", "specular_color.png", "specular_roughness.png")
NAME = "brdf_fit_maps"


def openpbr_texture_set(texels: Texels, scene: Scene, **surface: int) -> TextureSet:
    """The OpenPBR inputs per texel as textures (module doc); shared with the USD target."""
    from brdf_fit.export._maps_surface import roughness_and_gain
    from brdf_fit.export._materialx import openpbr_conversions
    from brdf_fit.physics import OpenPBRMaterial, open_pbr_brdf

    rough, gain, conv = roughness_and_gain(texels, scene, openpbr_conversions, **surface)
    lobe = gain[..., None] * np.maximum(texels.ks, 0.0)
    clamped = {
        "base_color (Kd > 1)": int(np.sum(np.any(texels.kd > 1.0, axis=-1))),
        "specular_color (g Ks > 1)": int(np.sum(np.any(lobe > 1.0, axis=-1))),
    }
    base, colour, r = srgb_codes(texels.kd), srgb_codes(lobe), linear_codes(rough)
    ior = max(float(texels.fallback["n"]), 1.0)
    notes = [
        f"specular_ior = {ior:.6g}, the median n of the converged texels, for every texel; its error is "
        "in the conversion error (against each texel's own fit)"
    ]
    decoded = {
        "base_color": from_srgb_codes(base),
        "specular_color": from_srgb_codes(colour),
        "specular_roughness": from_linear_codes(r),
    }

    def brdf(wi: np.ndarray, wo: np.ndarray, v: dict[str, Any]) -> np.ndarray:
        mat = OpenPBRMaterial(
            base_color=tuple(float(x) for x in v["base_color"]),
            specular_color=tuple(float(x) for x in v["specular_color"]),
            specular_roughness=float(v["specular_roughness"]),
            specular_ior=ior,
        )
        return open_pbr_brdf(wi, wo, mat)

    images = {"base_color.png": base, "specular_color.png": colour, "specular_roughness.png": r}
    constants = {
        "base_weight": 1.0,
        "base_metalness": 0.0,
        "base_diffuse_roughness": 0.0,
        "specular_weight": 1.0,
        "specular_ior": ior,
    }
    return TextureSet(images, decoded, constants, conv.report, clamped, brdf, notes)


def texture_set(texels: Texels, scene: Scene, **surface: int) -> TextureSet:
    """The OpenPBR texture set, or a conductor's (:mod:`.maps_conductor`)."""
    if texels.fresnel == "conductor":
        from brdf_fit.export._maps_conductor import conductor_texture_set

        return conductor_texture_set(texels, scene, **surface)
    return openpbr_texture_set(texels, scene, **surface)


def files(conductor: bool) -> tuple[str, ...]:
    """The names the target writes besides ``conversion.json``."""
    if conductor:
        from brdf_fit.export._maps_conductor import MATERIALX_FILES

        return MATERIALX_FILES
    return FILES


def documents(texels: Texels, ts: TextureSet, report: dict[str, Any]) -> dict[str, Any]:
    """``{material.mtlx: text}``."""
    from brdf_fit._optional import require
    from brdf_fit.export._materialx import PURPOSE, _set

    if texels.fresnel == "conductor":
        from brdf_fit.export._maps_conductor import materialx_document

        return {DOCUMENT: materialx_document(texels, ts, report, NAME)}
    mx = require("MaterialX", PURPOSE)
    doc = mx.createDocument()
    # the working space the srgb_texture images are decoded into, as the single-material document's
    # colours are written (the maps' values are taken as linear Rec.709)
    doc.setColorSpace("lin_rec709")
    shader = doc.addNode("open_pbr_surface", f"SR_{NAME}", "surfaceshader")
    shader.setDocString(
        f"brdf-fit: fitted Cook-Torrance maps ({report['maps']}); specular_roughness and the gain on Ks "
        f"of the single-material conversion per texel (conversion.json); {check_line(report['check'])} "
        "(conversion.json); " + "; ".join(ts.notes)
    )
    for key, kind in (
        ("base_color", "color3"),
        ("specular_color", "color3"),
        ("specular_roughness", "float"),
    ):
        image = doc.addNode("image", f"{key}_image", kind)
        file = image.addInput("file", "filename")
        file.setValueString(f"{key}.png")
        if kind == "color3":  # sRGB-encoded 8-bit colour; a float image is data, decoded as it is
            file.setColorSpace("srgb_texture")
        shader.addInput(key, kind).setConnectedNode(image)
    for key, value in ts.constants.items():
        _set(shader, key, "float", value)
    doc.addMaterialNode(NAME, shader)
    return {DOCUMENT: mx.writeToXmlString(doc)}
