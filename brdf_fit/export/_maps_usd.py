"""USD from maps: a ``UsdPreviewSurface`` fed by ``UsdUVTexture`` shaders, on a quad mesh with ``st``.

The layer (``defaultPrim = "Root"``) holds ``/Root/Quad``, a ``UsdGeom.Mesh`` quad of the maps'
aspect ratio facing +z with the ``st`` primvar (``texCoord2f[]``, vertex interpolation; (0, 0) at
the image's bottom-left corner, as ``UsdUVTexture`` reads it), bound
(``UsdShade.MaterialBindingAPI``) to ``/Root/Materials/brdf_fit_maps``, whose ``PreviewSurface``
(UsdPreviewSurface specification, "Preview Surface") takes the values of the single-material USD
target (:func:`.usd.preview_surface_inputs`, specular workflow) per texel from ``UsdUVTexture``
shaders ("Texture Reader"), each reading its PNG (``inputs:file``, relative to the layer) at the
``st`` that a ``UsdPrimvarReader_float2`` ("Primvar Reader") gives:

- ``diffuseColor`` <- ``rgb`` of ``diffuse_color.png`` (``sourceColorSpace = "sRGB"``): OpenPBR's
  ``base_color``, Kd;
- ``specularColor`` <- ``rgb`` of ``specular_color.png`` (``sRGB``): ``min(g Ks R0(n), 1)``, the
  single-material mapping of OpenPBR's ``specular_color`` with ``specular_weight = 1``;
- ``roughness`` <- ``r`` of ``roughness.png`` (``raw``): OpenPBR's ``specular_roughness``;
- ``ior``: the median n (one value, :mod:`.maps`); ``useSpecularWorkflow = 1``, ``metallic = 0``.

The OpenPBR values per texel are those of the MaterialX maps target (:mod:`.maps_materialx`), and the
conversion error reported is theirs, as the single-material USD export reports the OpenPBR network's
(the preview surface's own, Schlick with an untinted edge, is not computed).

Conductor maps (``fresnel = "conductor"``) take the single-material USD export's metal instead
(:func:`.usd.preview_surface_inputs`): ``useSpecularWorkflow = 0``, ``metallic = 1``,
``diffuseColor`` <- ``diffuse_color.png`` (sRGB) ``min(g Ks F_conductor(1), 1)`` and ``roughness``
<- ``roughness.png`` (raw) r, g and r those of the MaterialX conductor graph per texel
(:mod:`.maps_conductor`), whose conversion error is reported.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from brdf_fit.export._maps import Texels, TextureSet, srgb_codes
from brdf_fit.export._scene import Scene

__all__ = ["CONDUCTOR_FILES", "DOCUMENT", "FILES", "documents", "files", "texture_set"]

DOCUMENT = "material.usda"
FILES = (DOCUMENT, "diffuse_color.png", "specular_color.png", "roughness.png")
CONDUCTOR_FILES = (DOCUMENT, "diffuse_color.png", "roughness.png")
NAME = "brdf_fit_maps"


def _specular_scale(ior: float) -> float:
    """The factor :func:`.usd.preview_surface_inputs` puts on a white ``specular_color``: R0(n)."""
    from brdf_fit.export._materialx import OpenPBRConversion
    from brdf_fit.export._usd import preview_surface_inputs

    white = OpenPBRConversion(
        specular_roughness=0.5,
        alpha=0.25,
        base_color=(0.0, 0.0, 0.0),
        specular_ior=ior,
        specular_weight=1.0,
        specular_color=(1.0, 1.0, 1.0),
        specular_gain=1.0,
        rms_log=0.0,
        max_abs=0.0,
        max_rel=0.0,
        samples=0,
        clamped=(),
    )
    return float(preview_surface_inputs(white)["specularColor"][0])


def files(conductor: bool) -> tuple[str, ...]:
    """The names the target writes besides ``conversion.json`` (a conductor: no specular colour)."""
    return CONDUCTOR_FILES if conductor else FILES


def texture_set(texels: Texels, scene: Scene, **surface: int) -> TextureSet:
    """The OpenPBR texture set (:func:`.maps_materialx.openpbr_texture_set`) as the preview surface's;
    a conductor's (:func:`.maps_conductor.conductor_texture_set`) as its metal."""
    if texels.fresnel == "conductor":
        return _metal(texels, scene, surface)
    from brdf_fit.export._maps_materialx import openpbr_texture_set

    ts = openpbr_texture_set(texels, scene, **surface)
    scale = _specular_scale(ts.constants["specular_ior"])
    ts.images = {
        "diffuse_color.png": ts.images["base_color.png"],
        "specular_color.png": srgb_codes(np.minimum(ts.decoded["specular_color"] * scale, 1.0)),
        "roughness.png": ts.images["specular_roughness.png"],
    }
    ts.constants = {"useSpecularWorkflow": 1, "metallic": 0.0, "ior": ts.constants["specular_ior"]}
    ts.notes = [
        *ts.notes,
        f"specularColor = g Ks R0(n) with R0 = {scale:.6g}; the error reported is that of the OpenPBR "
        "values the preview surface takes (as the single-material USD export reports); the "
        "UsdPreviewSurface's own is not computed",
    ]
    return ts


def _metal(texels: Texels, scene: Scene, surface: dict[str, int]) -> TextureSet:
    """The conductor graph's texture set (:mod:`.maps_conductor`) as the preview surface's metal:
    ``diffuseColor = min(g Ks F_conductor(1), 1)`` per texel (module doc)."""
    import jax

    from brdf_fit.export._maps_conductor import conductor_texture_set
    from brdf_fit.physics import fresnel_conductor

    ts = conductor_texture_set(texels, scene, **surface)
    assert texels.k is not None
    with jax.enable_x64(True):
        f1 = fresnel_conductor(np.ones(texels.shape), texels.n, texels.k, xp=np)
    f0 = ts.decoded["tint"] * f1[..., None]  # g Ks F(1), of the 8-bit g Ks as the dielectric's
    ts.clamped = {
        **ts.clamped,
        "diffuseColor (g Ks F_conductor(1) > 1)": int(np.sum(np.any(f0 > 1.0, axis=-1))),
    }
    ts.images = {"diffuse_color.png": srgb_codes(f0), "roughness.png": ts.images["specular_roughness.png"]}
    ts.constants = {"useSpecularWorkflow": 0, "metallic": 1.0}
    ts.notes = [
        "UsdPreviewSurface has no complex index: metallic workflow (useSpecularWorkflow = 0, metallic = 1) "
        "with diffuseColor = g Ks F_conductor(1) per texel; its Schlick curve rises to 1 at grazing where "
        "the fit's Ks F(n, k) rises to Ks; roughness the MaterialX graph's r; the preview surface's metal "
        "has no diffuse term (Kd / pi is in the graph only); the error reported is that of the MaterialX "
        "conductor graph of these texels (as the single-material USD export reports), the preview "
        "surface's own is not computed",
        *ts.notes,
    ]
    return ts


def documents(texels: Texels, ts: TextureSet, report: dict[str, Any]) -> dict[str, Any]:
    """``{material.usda: text}``."""
    from brdf_fit._optional import require
    from brdf_fit.export._usd import PURPOSE

    require("pxr", PURPOSE)
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

    T = Sdf.ValueTypeNames
    height, width = texels.shape
    a = max(width, height)
    x, y = width / a, height / a
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Quad")
    mesh.CreatePointsAttr([Gf.Vec3f(-x, -y, 0), Gf.Vec3f(x, -y, 0), Gf.Vec3f(x, y, 0), Gf.Vec3f(-x, y, 0)])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])  # counter-clockwise from +z: USD's right-handed default
    mesh.CreateExtentAttr([Gf.Vec3f(-x, -y, 0), Gf.Vec3f(x, y, 0)])
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", T.TexCoord2fArray, UsdGeom.Tokens.vertex)
    st.Set([Gf.Vec2f(0, 0), Gf.Vec2f(1, 0), Gf.Vec2f(1, 1), Gf.Vec2f(0, 1)])

    mat = UsdShade.Material.Define(stage, f"/Root/Materials/{NAME}")
    ps = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild("PreviewSurface"))
    ps.CreateIdAttr("UsdPreviewSurface")
    for key, value in ts.constants.items():
        if isinstance(value, int):
            ps.CreateInput(key, T.Int).Set(value)
        else:
            ps.CreateInput(key, T.Float).Set(float(value))
    reader = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild("stReader"))
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", T.String).Set("st")
    st_out = reader.CreateOutput("result", T.Float2)
    for key, file, output, space in (
        ("diffuseColor", "diffuse_color.png", "rgb", "sRGB"),
        ("specularColor", "specular_color.png", "rgb", "sRGB"),
        ("roughness", "roughness.png", "r", "raw"),  # data: read as it is
    ):
        if file not in ts.images:  # a metal has no specular colour
            continue
        tex = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild(f"{key}Texture"))
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", T.Asset).Set(Sdf.AssetPath(f"./{file}"))
        tex.CreateInput("st", T.Float2).ConnectToSource(st_out)
        tex.CreateInput("sourceColorSpace", T.Token).Set(space)
        tex.CreateInput("wrapS", T.Token).Set("clamp")
        tex.CreateInput("wrapT", T.Token).Set("clamp")
        kind = T.Float3 if output == "rgb" else T.Float
        tex.CreateOutput(output, kind)
        ps.CreateInput(key, T.Color3f if output == "rgb" else T.Float).ConnectToSource(
            tex.ConnectableAPI(), output
        )
    mat.CreateSurfaceOutput().ConnectToSource(ps.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(mat)
    check = report["check"]
    network = "materialx_conductor" if texels.fresnel == "conductor" else "openpbr"  # whose error
    mat.GetPrim().SetCustomData(
        {
            "brdf_fit": {
                "maps": report["maps"],
                "conversion": "conversion.json",
                f"{network}_rms_log_median": check["rms_log"]["median"],
                f"{network}_rms_log_max": check["rms_log"]["max"],
                "notes": ts.notes,
            }
        }
    )
    return {DOCUMENT: stage.GetRootLayer().ExportToString()}
