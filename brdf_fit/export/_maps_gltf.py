"""glTF 2.0 from maps: the single-material glTF target's mapping (:mod:`.gltf`) per texel, as textures.

The mapping is that of :func:`.gltf.gltf_conversion`, texel by texel, and written where glTF 2.0
puts per-texel values (specification 2.0, section 3.9.2 "Metallic-Roughness Material" and 5.19
"material.pbrMetallicRoughness"; the factors are 1 so the textures hold the values):

- ``baseColorTexture`` (``base_color.png``, sRGB: "The texture MUST contain 8-bit values encoded
  with the sRGB opto-electronic transfer function"): Kd, clamped to 1;
- ``metallicRoughnessTexture`` (``metallic_roughness.png``, linear: "the metalness values are
  sampled from the B channel. The roughness values are sampled from the G channel"): G the
  roughness of :func:`.gltf.gltf_conversion` per texel (exact, or from the response surface of
  :mod:`.maps_surface`), B 0 for a dielectric;
- ``KHR_materials_specular`` (its specification, "Extending Materials"): ``specularTexture``
  (``specular.png``, linear, the factor in its A channel) ``max Ks``, clamped to 1;
  ``specularColorTexture`` (``specular_color.png``, sRGB) ``Ks / max Ks``;
- ``KHR_materials_ior``: ``ior``, a scalar (the extension has no texture): the median n of the
  converged texels (:mod:`.maps`).

A conductor's maps (``fresnel = "conductor"``) become the closest glTF metal as in
:func:`.gltf.gltf_conversion`: ``baseColorTexture`` ``Ks F_conductor(1)`` per texel (clamped to 1),
B of ``metallicRoughnessTexture`` 1, no specular or ior extension.

The mesh is one quad (two triangles) of the maps' aspect ratio in the x-y plane facing +z, with
``TEXCOORD_0`` spanning the texture (section 3.8.2: the UV origin is the image's top-left corner),
``NORMAL`` +z, in ``quad.bin``; ``scenes[0]`` shows it.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from brdf_fit.export._maps import (
    Texels,
    TextureSet,
    from_linear_codes,
    from_srgb_codes,
    linear_codes,
    srgb_codes,
    texel_plans,
)
from brdf_fit.export._scene import Scene

__all__ = ["DOCUMENT", "FILES", "documents", "files", "texture_set"]

DOCUMENT = "material.gltf"
BUFFER = "quad.bin"
FILES = (DOCUMENT, BUFFER, "base_color.png", "metallic_roughness.png", "specular.png", "specular_color.png")


def files(conductor: bool) -> tuple[str, ...]:
    """The names the target writes besides ``conversion.json`` (a metal: no specular textures)."""
    return FILES[:4] if conductor else FILES


def texture_set(texels: Texels, scene: Scene, **surface: int) -> TextureSet:
    """The glTF textures of ``texels`` (module doc) and how to check them (:class:`.maps.TextureSet`)."""
    from brdf_fit.export._gltf import gltf_brdf, gltf_conversions, gltf_metal_brdf
    from brdf_fit.export._maps_surface import convert_texels, value_ranges

    def convert(idx: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "roughness": np.array([c.roughness for c in gltf_conversions(texel_plans(texels, idx, scene))])
        }

    conv = convert_texels(texels, convert, value_ranges(texels), **surface)
    mr = np.zeros((*texels.shape, 3), np.uint8)
    mr[..., 1] = linear_codes(conv.values["roughness"])
    if texels.fresnel == "conductor":
        return _metal(texels, mr, gltf_metal_brdf, conv.report)
    clamped = {"baseColor (Kd > 1)": int(np.sum(np.any(texels.kd > 1.0, axis=-1)))}
    base = srgb_codes(texels.kd)
    ks = np.maximum(texels.ks, 0.0)
    s = np.max(ks, axis=-1)
    clamped["specular (max Ks > 1)"] = int(np.sum(s > 1.0))
    safe = np.where(s > 0, s, 1.0)[..., None]
    color = srgb_codes(np.where(s[..., None] > 0, ks / safe, 1.0))
    spec = np.full((*texels.shape, 4), 255, np.uint8)
    spec[..., 3] = linear_codes(s)
    ior = float(texels.fallback["n"])
    notes = [
        f"ior = {ior:.6g}, the median n of the converged texels: KHR_materials_ior has no texture; "
        "the error of one ior for every texel is in the conversion error (against each texel's own fit)"
    ]
    if ior < 1.0:
        notes.append(f"ior: the median n = {ior:.6g} < 1 is not allowed by KHR_materials_ior; 1 used")
        ior = 1.0
    decoded = {
        "base_color": from_srgb_codes(base),
        "roughness": from_linear_codes(mr[..., 1]),
        "specular": from_linear_codes(spec[..., 3]),
        "specular_color": from_srgb_codes(color),
    }

    def brdf(wi: np.ndarray, wo: np.ndarray, v: dict[str, Any]) -> np.ndarray:
        return gltf_brdf(
            wi, wo, float(v["roughness"]), v["base_color"], ior, float(v["specular"]), v["specular_color"]
        )

    images = {
        "base_color.png": base,
        "metallic_roughness.png": mr,
        "specular.png": spec,
        "specular_color.png": color,
    }
    return TextureSet(images, decoded, {"ior": ior, "metallic": 0.0}, conv.report, clamped, brdf, notes)


def _metal(texels: Texels, mr: np.ndarray, gltf_metal_brdf, surface: dict[str, Any]) -> TextureSet:
    """The closest glTF metal per texel (module doc)."""
    import jax

    from brdf_fit.physics import fresnel_conductor

    with jax.enable_x64(True):
        f0 = fresnel_conductor(np.ones(texels.shape), texels.n, texels.k, xp=np)
    color = np.maximum(texels.ks, 0.0) * f0[..., None]
    clamped = {"baseColor (Ks F_conductor(1) > 1)": int(np.sum(np.any(color > 1.0, axis=-1)))}
    base = srgb_codes(color)
    mr[..., 2] = 255
    decoded = {"base_color": from_srgb_codes(base), "roughness": from_linear_codes(mr[..., 1])}

    def brdf(wi: np.ndarray, wo: np.ndarray, v: dict[str, Any]) -> np.ndarray:
        return gltf_metal_brdf(wi, wo, float(v["roughness"]), v["base_color"])

    notes = [
        "glTF's metallic workflow has no complex index: baseColorTexture = Ks F_conductor(1) per texel, "
        "and Schlick's curve from it, which rises to 1 at grazing where the fit's Ks F(n, k) rises to Ks; "
        "a metal has no diffuse term (Kd dropped)"
    ]
    images = {"base_color.png": base, "metallic_roughness.png": mr}
    return TextureSet(images, decoded, {"metallic": 1.0}, surface, clamped, brdf, notes)


def _quad(width: int, height: int) -> tuple[bytes, list[dict[str, Any]], list[dict[str, Any]]]:
    """``quad.bin``'s bytes, its buffer views and accessors: positions, normals, UVs, indices."""
    a = max(width, height)
    x, y = width / a, height / a
    # counter-clockwise seen from +z (section 3.7.2.1: front faces wind counter-clockwise)
    pos = np.array([[-x, -y, 0], [x, -y, 0], [x, y, 0], [-x, y, 0]], np.float32)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # UV (0, 0): the image's top-left
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    parts = [pos.tobytes(), nrm.tobytes(), uv.tobytes(), idx.tobytes()]
    views, offset = [], 0
    for i, part in enumerate(parts):
        views.append(
            {"buffer": 0, "byteOffset": offset, "byteLength": len(part), "target": 34963 if i == 3 else 34962}
        )
        offset += len(part)
    data = b"".join(parts)
    data += b"\0" * (-len(data) % 4)
    accessors = [
        {
            "bufferView": 0,
            "componentType": 5126,
            "count": 4,
            "type": "VEC3",
            "min": pos.min(axis=0).tolist(),
            "max": pos.max(axis=0).tolist(),
        },
        {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
        {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"},
        {"bufferView": 3, "componentType": 5123, "count": 6, "type": "SCALAR"},
    ]
    return data, views, accessors


def documents(texels: Texels, ts: TextureSet, report: dict[str, Any]) -> dict[str, Any]:
    """``{material.gltf: text, quad.bin: bytes}``."""
    height, width = texels.shape
    data, views, accessors = _quad(width, height)
    names = list(ts.images)
    textures = {name: {"index": i} for i, name in enumerate(names)}
    pbr = {
        "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
        "baseColorTexture": textures["base_color.png"],
        "metallicFactor": 1.0,
        "roughnessFactor": 1.0,
        "metallicRoughnessTexture": textures["metallic_roughness.png"],
    }
    material: dict[str, Any] = {"name": "brdf_fit_maps", "pbrMetallicRoughness": pbr}
    used = []
    if "specular.png" in textures:
        used = ["KHR_materials_ior", "KHR_materials_specular"]
        material["extensions"] = {
            "KHR_materials_ior": {"ior": ts.constants["ior"]},
            "KHR_materials_specular": {
                "specularFactor": 1.0,
                "specularTexture": textures["specular.png"],
                "specularColorFactor": [1.0, 1.0, 1.0],
                "specularColorTexture": textures["specular_color.png"],
            },
        }
    check = report["check"]
    material["extras"] = {
        "brdf_fit": {
            "maps": report["maps"],
            "conversion": "conversion.json",
            "notes": ts.notes,
            "roughness": "the single-material conversion per texel (exact, or a response surface fitted to "
            "exact conversions: conversion.json)",
            "rms_log": check["rms_log"],
            "radiance_error": check["radiance_error"],
        }
    }
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "brdf-fit"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "maps_quad"}],
        "meshes": [
            {
                "name": "maps_quad",
                "primitives": [
                    {
                        "attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2},
                        "indices": 3,
                        "material": 0,
                        "mode": 4,
                    }
                ],
            }
        ],
        "materials": [material],
        "textures": [{"sampler": 0, "source": i} for i in range(len(names))],
        "images": [{"uri": name} for name in names],
        # clamp-to-edge (33071) and linear filtering (9729): one texel per texel, no wrap at the edges
        "samplers": [{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}],
        "buffers": [{"uri": BUFFER, "byteLength": len(data)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    if used:
        doc["extensionsUsed"] = used
    return {DOCUMENT: json.dumps(doc, indent=2, allow_nan=False) + "\n", BUFFER: data}
