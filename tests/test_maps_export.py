"""Exports that take maps (brdf_fit.export.write_map_export, brdf-fit export MAPS/maps.json): each
document checked by its format's own validator (the Khronos glTF-Validator, MaterialX's
Document.validate, pxr.Usd), textures of constant maps against the single-material exporters of
the same parameters, a roughness texture following two regions of m, and one run through fit_maps;
maps of many random materials against each texel's own single-material conversion (the response
surface, and a stand-in conversion known everywhere for its regimes), and one-channel (Y), Schlick
and conductor maps through every target against the single-material export of their texels."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.cli import main
from brdf_fit.export import Scene, plan, write_map_export
from brdf_fit.io import read_png
from brdf_fit.maps import STATUS_LEGEND
from brdf_fit.maps._write import ExrBands
from data_loaders import srgb_to_linear, synthetic, write_capture

KD, KS, N = (0.3, 0.2, 0.1), (0.5, 0.5, 0.4), 1.5
STEP = 1.0 / 255.0  # one step of an 8-bit texture


def write_maps(folder: Path, m, kd, ks, n, status=None, *, k=None, fresnel="exact") -> Path:
    """A maps folder as fit_maps writes it (float32 EXRs and maps.json), of known values: RGB for
    kd and ks of 3 channels, one channel Y for 1; ``k`` for a conductor."""
    from brdf_fit.fitting import parameter_names

    folder.mkdir(parents=True, exist_ok=True)
    h, w = m.shape
    channels = ("R", "G", "B") if kd.shape[-1] == 3 else ("Y",)
    status = np.zeros((h, w)) if status is None else status
    maps = {
        "m": (m[..., None], ("Y",)),
        "n": (n[..., None], ("Y",)),
        "kd": (kd, channels),
        "ks": (ks, channels),
        "status": (status[..., None], ("Y",)),
    }
    if k is not None:
        maps["k"] = (k[..., None], ("Y",))
    for name, (a, chans) in maps.items():
        exr = ExrBands(folder / f"{name}.exr", w, h, chans)
        exr.write(a)
        exr.close()
    manifest = {
        "schema_version": 1,
        "model": "cook-torrance",
        "size": {"width": w, "height": h},
        "channels": list(channels),
        "parameter_names": parameter_names(len(channels), list(channels), fresnel),
        "maps": {k: f"{k}.exr" for k in maps},
        "status_legend": {str(i): s for i, s in enumerate(STATUS_LEGEND)},
        "options": {"fresnel": fresnel},
    }
    (folder / "maps.json").write_text(json.dumps(manifest))
    return folder


def constant_maps(folder: Path, m: float, shape=(2, 3)) -> Path:
    h, w = shape
    return write_maps(
        folder, np.full(shape, m), np.tile(KD, (h, w, 1)), np.tile(KS, (h, w, 1)), np.full(shape, N)
    )


def single_material(m: float):
    return plan(bf.CookTorrance(m=m, kd=list(KD), ks=list(KS), n=N), Scene())


# -- the Khronos glTF-Validator (npm), installed once into a cache folder outside the repository

VALIDATE_JS = """
const validator = require("gltf-validator");
const fs = require("fs");
const path = require("path");
const file = process.argv[2];
validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
  uri: file,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
      err ? reject(err.toString()) : resolve(new Uint8Array(data)));
  }),
}).then((report) => console.log(JSON.stringify(report)))
  .catch((error) => { console.error(error); process.exit(2); });
"""


@pytest.fixture(scope="session")
def gltf_validator() -> Path:
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for the Khronos glTF-Validator")
    cache = Path(os.environ.get("BRDF_FIT_NPM_CACHE", Path.home() / ".cache" / "brdf-fit" / "npm"))
    if not (cache / "node_modules" / "gltf-validator").is_dir():
        cache.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(
            [npm, "install", "--no-audit", "--no-fund", "--prefix", str(cache), "gltf-validator"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if done.returncode != 0:
            pytest.skip(f"npm install gltf-validator failed: {done.stderr.strip()[-200:]}")
    script = cache / "validate_gltf.js"
    script.write_text(VALIDATE_JS)
    return script


def validate_gltf(script: Path, path: Path) -> dict:
    env = {**os.environ, "NODE_PATH": str(script.parent / "node_modules")}
    done = subprocess.run(
        ["node", str(script), str(path)], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)["issues"]


@pytest.fixture(scope="module")
def two_regions(tmp_path_factory):
    """4 x 6 texels: m 0.15 in the left half, 0.4 in the right; one texel not converged."""
    h, w = 4, 6
    m = np.full((h, w), 0.15)
    m[:, 3:] = 0.4
    status = np.zeros((h, w))
    status[1, 1] = STATUS_LEGEND.index("failed")
    m[1, 1] = np.nan
    kd, ks = np.tile(KD, (h, w, 1)), np.tile(KS, (h, w, 1))
    folder = write_maps(tmp_path_factory.mktemp("two_regions"), m, kd, ks, np.full((h, w), N), status)
    out = tmp_path_factory.mktemp("two_regions_gltf")
    return folder, out, write_map_export(folder, "gltf", out)


def test_gltf_of_maps_passes_the_khronos_validator(two_regions, gltf_validator):
    _, out, written = two_regions
    assert {p.name for p in written} == {
        "material.gltf",
        "quad.bin",
        "base_color.png",
        "metallic_roughness.png",
        "specular.png",
        "specular_color.png",
        "conversion.json",
    }
    issues = validate_gltf(gltf_validator, out / "material.gltf")
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    doc = json.loads((out / "material.gltf").read_text())
    mat = doc["materials"][0]
    assert mat["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(N)
    assert doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] == 2


def test_gltf_roughness_texture_follows_two_regions_of_m(two_regions):
    _, out, _ = two_regions
    g = read_png(out / "metallic_roughness.png")[..., 1] / 255.0
    left, right = (bf.export._gltf.gltf_conversion(single_material(m)).roughness for m in (0.15, 0.4))
    assert right - left > 0.1
    fallback = g[1, 1]
    g[1, 1] = g[0, 0]
    assert np.max(np.abs(g[:, :3] - left)) <= 0.5 * STEP + 1e-9
    assert np.max(np.abs(g[:, 3:] - right)) <= 0.5 * STEP + 1e-9
    # the failed texel takes the median of the converged texels' m (half are 0.15: the median lies
    # between the regions), whose roughness lies between theirs
    assert left - STEP <= fallback <= right + STEP
    report = json.loads((out / "conversion.json").read_text())
    assert report["fallback"]["texels"] == 1
    assert report["check"]["texels_checked"] == 4 * 6 - 1
    # two materials (and the fallback's): each converted exactly, no surface
    assert report["surface"]["method"] == "exact" and report["surface"]["texels_converted_exactly"] <= 3
    assert report["check"]["surface_vs_exact_max_abs"]["roughness"] == 0.0


def test_gltf_textures_of_constant_maps_equal_the_single_material_export(tmp_path):
    folder = constant_maps(tmp_path / "maps", 0.25)
    write_map_export(folder, "gltf", tmp_path / "out")
    c = bf.export._gltf.gltf_conversion(single_material(0.25))
    out = tmp_path / "out"
    base = srgb_to_linear(read_png(out / "base_color.png") / 255.0)
    mr = read_png(out / "metallic_roughness.png") / 255.0
    spec = read_png(out / "specular.png")[..., 3] / 255.0
    colour = srgb_to_linear(read_png(out / "specular_color.png") / 255.0)
    # sRGB codes: within half a step of the code of the single-material value
    from data_loaders import linear_to_srgb

    def srgb_close(decoded, value):
        want = np.broadcast_to(linear_to_srgb(np.asarray(value)), decoded.shape)
        np.testing.assert_allclose(linear_to_srgb(decoded), want, atol=0.5 * STEP)

    srgb_close(base, c.base_color)
    srgb_close(colour, c.specular_color)
    assert np.max(np.abs(mr[..., 1] - c.roughness)) <= 0.5 * STEP + 1e-9
    assert np.all(mr[..., 2] == 0.0)
    assert np.max(np.abs(spec - c.specular_factor)) <= 0.5 * STEP + 1e-9
    doc = json.loads((out / "material.gltf").read_text())
    assert doc["materials"][0]["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(c.ior)
    report = json.loads((out / "conversion.json").read_text())
    # one distinct texel: its error is the single-material one, up to the textures' quantisation
    check = report["check"]
    assert report["surface"]["texels_converted_exactly"] == 1
    assert check["rms_log"]["max"] == pytest.approx(c.rms_log, rel=0.05)
    assert check["radiance_error"]["max"] == pytest.approx(c.verdict["value"], rel=0.05)
    assert check["fraction_over_tolerance"] == (1.0 if c.verdict["verdict"] == "over" else 0.0)


def test_map_export_refuses_to_overwrite_and_other_targets(tmp_path, capsys):
    folder = constant_maps(tmp_path / "maps", 0.3, shape=(1, 2))
    out = tmp_path / "out"
    out.mkdir()
    (out / "base_color.png").write_bytes(b"mine")
    with pytest.raises(BRDFFitError, match="exists; pass --force"):
        write_map_export(folder, "gltf", out)
    assert (out / "base_color.png").read_bytes() == b"mine" and not (out / "material.gltf").exists()
    with pytest.raises(BRDFFitError, match=r"does not take maps.*gltf, materialx, usd"):
        write_map_export(folder, "glsl", out)
    assert main(["export", str(folder / "maps.json"), "--target", "hlsl", "--out", str(out)]) != 0
    assert "gltf, materialx, usd" in capsys.readouterr().err


def test_cli_exports_maps_json_and_prints_the_summary(tmp_path, capsys):
    folder = constant_maps(tmp_path / "maps", 0.3, shape=(1, 2))
    out = tmp_path / "out"
    assert main(["export", str(folder / "maps.json"), "--target", "gltf", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "maps of 2 x 1 texels to gltf" in printed and "radiance error median" in printed
    assert (out / "material.gltf").is_file() and (out / "conversion.json").is_file()
    # a params.json still needs its scene
    assert main(["export", str(tmp_path / "params.json"), "--target", "gltf", "--out", str(out)]) != 0


def test_gltf_export_of_fitted_maps(tmp_path, gltf_validator):
    """Through fit_maps: a capture of 2 x 3 texels of two materials, one texel without data."""
    wi, wo = synthetic.random_pairs(24, seed=4)
    h, w = 2, 3
    values = np.zeros((h, w, 24, 3))
    for y in range(h):
        for x in range(w):
            p = bf.CookTorrance(m=0.2 if x < 2 else 0.35, kd=list(KD), ks=list(KS), n=N)
            values[y, x] = np.asarray(bf.evaluate(p, wi, wo))
    values[1, 2, 2:] = np.nan
    write_capture(tmp_path / "capture", wi, wo, values, format="exr")
    bf.fit_maps(tmp_path / "capture", tmp_path / "maps")
    written = write_map_export(tmp_path / "maps", "gltf", tmp_path / "out")
    assert written[-1].name == "conversion.json"
    issues = validate_gltf(gltf_validator, tmp_path / "out" / "material.gltf")
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    report = json.loads(written[-1].read_text())
    assert report["fallback"]["texels"] == 1 and report["check"]["texels_checked"] == 5
    g = read_png(tmp_path / "out" / "metallic_roughness.png")[..., 1] / 255.0
    for m, cols in ((0.2, slice(0, 2)), (0.35, slice(2, 3))):
        r = bf.export._gltf.gltf_conversion(single_material(m)).roughness
        assert np.max(np.abs(g[0, cols] - r)) <= STEP
    for k in ("median", "p95", "max"):
        assert report["check"]["rms_log"][k] >= 0


@pytest.fixture(scope="module")
def openpbr_single():
    from brdf_fit.export._materialx import openpbr_conversion

    return openpbr_conversion(single_material(0.25))


def test_materialx_of_constant_maps_validates_and_equals_the_single_material_export(tmp_path, openpbr_single):
    mx = pytest.importorskip("MaterialX")
    folder = constant_maps(tmp_path / "maps", 0.25)
    out = tmp_path / "out"
    write_map_export(folder, "materialx", out)
    doc = mx.createDocument()
    mx.readFromXmlFile(doc, str(out / "material.mtlx"))
    valid, message = doc.validate()
    assert valid, message
    images = {node.getName(): node for node in doc.getNodes() if node.getCategory() == "image"}
    assert len(images) == 3
    for node in images.values():
        file = node.getInput("file")
        assert (out / file.getValueString()).is_file()
        assert file.getColorSpace() == ("srgb_texture" if node.getType() == "color3" else "")
    shader = next(n for n in doc.getNodes() if n.getCategory() == "open_pbr_surface")
    assert shader.getInput("specular_roughness").getConnectedNode().getName() == "specular_roughness_image"
    c = openpbr_single
    assert float(shader.getInput("specular_ior").getValueString()) == pytest.approx(c.specular_ior)
    from data_loaders import linear_to_srgb

    def code_of(value):
        return np.round(linear_to_srgb(np.asarray(value)) * 255.0)

    assert np.all(read_png(out / "base_color.png") == code_of(c.base_color))
    assert np.all(read_png(out / "specular_color.png") == code_of(c.specular_color))
    r = read_png(out / "specular_roughness.png")[..., 0] / 255.0
    assert np.max(np.abs(r - c.specular_roughness)) <= 0.5 * STEP + 1e-9
    check = json.loads((out / "conversion.json").read_text())["check"]
    assert check["rms_log"]["max"] == pytest.approx(c.rms_log, rel=0.05)
    # the document's notes carry the check that conversion.json holds
    assert (
        f"conversion error over {check['texels_checked']} texels: "
        f"rms_log median {check['rms_log']['median']:.4g}, max {check['rms_log']['max']:.4g}"
    ) in shader.getDocString()


def test_usd_of_constant_maps_binds_textures_and_equals_the_single_material_export(tmp_path, openpbr_single):
    pxr = pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom, UsdShade

    from brdf_fit.export._usd import preview_surface_inputs

    folder = constant_maps(tmp_path / "maps", 0.25)
    out = tmp_path / "out"
    write_map_export(folder, "usd", out)
    stage = Usd.Stage.Open(str(out / "material.usda"))
    assert stage is not None and pxr is not None
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Quad"))
    assert UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get() is not None
    mat, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    assert mat.GetPath() == "/Root/Materials/brdf_fit_maps"
    surface = mat.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    files = {}
    for key in ("diffuseColor", "specularColor", "roughness"):
        (source, _, _) = surface.GetInput(key).GetConnectedSource()
        tex = UsdShade.Shader(source.GetPrim())
        assert tex.GetIdAttr().Get() == "UsdUVTexture"
        path = Path(tex.GetInput("file").Get().resolvedPath)
        assert path.is_file() and path.parent == out
        st_source = tex.GetInput("st").GetConnectedSource()[0]
        assert UsdShade.Shader(st_source.GetPrim()).GetIdAttr().Get() == "UsdPrimvarReader_float2"
        files[key] = path
    want = preview_surface_inputs(openpbr_single)
    from data_loaders import linear_to_srgb

    def code_of(value):
        return np.round(linear_to_srgb(np.asarray(value)) * 255.0)

    assert np.all(read_png(files["diffuseColor"]) == code_of(want["diffuseColor"]))
    # specularColor is g Ks R0 of the 8-bit g Ks: within a code of the single-material value
    assert np.max(np.abs(read_png(files["specularColor"]) - code_of(want["specularColor"]))) <= 1
    r = read_png(files["roughness"])[..., 0] / 255.0
    assert np.max(np.abs(r - want["roughness"])) <= 0.5 * STEP + 1e-9
    assert surface.GetInput("ior").Get() == pytest.approx(want["ior"])
    assert surface.GetInput("useSpecularWorkflow").Get() == want["useSpecularWorkflow"]


# -- the per-texel conversion on maps of many materials: a response surface against the exact one


def random_maps(folder: Path, shape, seed: int) -> tuple[Path, dict]:
    """Maps of random m (0.1-0.4), coloured Kd (0.1-0.5) and Ks (0.2-0.8) and n (1.4-1.6)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    p = {
        "m": rng.uniform(0.1, 0.4, (h, w)),
        "kd": rng.uniform(0.1, 0.5, (h, w, 3)),
        "ks": rng.uniform(0.2, 0.8, (h, w, 3)),
        "n": rng.uniform(1.4, 1.6, (h, w)),
    }
    p = {k: v.astype(np.float32).astype(float) for k, v in p.items()}  # as the EXRs hold them
    return write_maps(folder, p["m"], p["kd"], p["ks"], p["n"]), p


def test_gltf_roughness_of_random_maps_is_within_half_a_step_of_each_texels_own_conversion(tmp_path):
    folder, p = random_maps(tmp_path / "maps", (24, 24), seed=3)
    out = tmp_path / "out"
    write_map_export(folder, "gltf", out, check_texels=16)
    report = json.loads((out / "conversion.json").read_text())
    surface = report["surface"]
    assert surface["method"] == "response surface" and surface["held_out_texels"] == 32
    assert set(surface["coordinates"]) >= {"log m", "n", "max Ks", "mean Kd"}
    assert report["check"]["surface_vs_exact_max_abs"]["roughness"] <= 0.002
    g = read_png(out / "metallic_roughness.png")[..., 1] / 255.0
    # texels picked here, converted one by one by the single-material export; 160 of the 576 texels
    # were converted exactly for the surface, the others are the surface's
    rng = np.random.default_rng(11)
    for y, x in rng.integers(0, 24, (6, 2)):
        model = bf.CookTorrance(
            m=p["m"][y, x], kd=list(p["kd"][y, x]), ks=list(p["ks"][y, x]), n=p["n"][y, x]
        )
        exact = bf.export._gltf.gltf_conversion(plan(model, Scene())).roughness
        assert abs(g[y, x] - exact) <= 0.5 * STEP + 0.002, (y, x)


def test_response_surface_follows_a_smooth_conversion_and_its_kink_at_a_bound(tmp_path):
    """A stand-in for a conversion, known everywhere: r smooth in the coordinates, g smooth but
    held at the bound 1 / max Ks where it would exceed it (the MaterialX gain's kink)."""
    from brdf_fit.export._maps import read_texels
    from brdf_fit.export._maps_surface import convert_texels

    folder, p = random_maps(tmp_path / "maps", (24, 24), seed=5)
    texels = read_texels(folder)
    m, n, kd, ks = (p[k].reshape(24 * 24, *p[k].shape[2:]) for k in ("m", "n", "kd", "ks"))
    cap = 1.0 / ks.max(axis=-1)
    free = 1.5 + 1.5 * (kd.mean(axis=-1) - 0.3) + 0.3 * (np.log(m) + 1.4)
    g = np.minimum(free, cap)
    r = 0.4 + 0.1 * np.log(m) + 0.2 * (n - 1.5) + 0.05 * ks.max(axis=-1) * kd.mean(axis=-1) + 0.1 * (g - 1.0)
    calls = []

    def convert(idx):
        calls.append(len(idx))
        return {"r": r[idx], "g": g[idx]}

    def bounds(name, idx):
        return (0.25, cap[idx]) if name == "g" else (0.01, 1.0)

    got = convert_texels(texels, convert, bounds, samples=96, held_out=16)
    assert sum(calls) == 96 + 16 and got.report["method"] == "response surface"
    assert 0.2 < np.mean(free > cap) < 0.8  # both regimes hold many texels
    assert set(got.report["surfaces"]["r"]) == {
        "g within its range",
        "g at its upper bound",
    }, got.report["surfaces"]
    np.testing.assert_allclose(got.values["g"].ravel(), g, atol=1e-9)
    # r is smooth within each regime (in 1 / max Ks at the bound: a cubic's error, well below 1e-3)
    assert np.max(np.abs(got.values["r"].ravel() - r)) < 1e-3
    assert got.report["held_out_max_abs"]["g"] < 1e-9


def test_conversions_of_many_plans_are_each_plans_own():
    from brdf_fit.export._gltf import gltf_conversion, gltf_conversions
    from brdf_fit.export._materialx import openpbr_conversion, openpbr_conversions

    models = [
        bf.CookTorrance(m=0.15, kd=[0.3, 0.2, 0.1], ks=[0.6, 0.5, 0.2], n=1.45),
        bf.CookTorrance(m=0.35, kd=[0.05], ks=[0.9], n=1.6),
        bf.CookTorrance(m=0.2, kd=[0.01] * 3, ks=[0.9, 0.7, 0.4], n=0.3, k=3.0, fresnel="conductor"),
    ]
    plans = [plan(x, Scene()) for x in models]
    for one, alone in zip(gltf_conversions(plans), map(gltf_conversion, plans), strict=True):
        assert one.roughness == pytest.approx(alone.roughness, rel=1e-7)
        assert one.rms_log == pytest.approx(alone.rms_log, rel=1e-7)
    for one, alone in zip(openpbr_conversions(plans[:2]), map(openpbr_conversion, plans[:2]), strict=True):
        assert one.specular_roughness == pytest.approx(alone.specular_roughness, rel=1e-7)
        assert one.specular_gain == pytest.approx(alone.specular_gain, rel=1e-7)


# -- one-channel (Y) maps, Schlick maps and conductor maps through every target

MATERIALS = {  # two materials: the left two columns and the right one of a 2 x 3 map
    "rgb": ((0.2, (0.3, 0.2, 0.1), (0.5, 0.5, 0.4), 1.5), (0.35, (0.1, 0.2, 0.3), (0.3, 0.35, 0.4), 1.45)),
    "y": ((0.2, (0.3,), (0.5,), 1.5), (0.35, (0.15,), (0.3,), 1.45)),
}


def two_materials(folder: Path, kind: str, fresnel: str, k=None) -> tuple[Path, list]:
    """A 2 x 3 map of two materials (``MATERIALS[kind]``) and their CookTorrance models."""
    left, right = MATERIALS[kind]
    h = 2
    cols = np.array([0, 0, 1])
    pick = [left, right]
    m = np.array([[pick[c][0] for c in cols]] * h)
    kd = np.array([[pick[c][1] for c in cols]] * h, float)
    ks = np.array([[pick[c][2] for c in cols]] * h, float)
    n = np.array([[pick[c][3] for c in cols]] * h)
    kmap = None if k is None else np.array([[k[c] for c in cols]] * h)
    folder = write_maps(folder, m, kd, ks, n, k=kmap, fresnel=fresnel)
    f32 = lambda v: [float(np.float32(x)) for x in np.atleast_1d(v)]  # noqa: E731 (as the EXRs hold them)
    models = [
        bf.CookTorrance(
            m=f32(mat[0])[0],
            kd=f32(mat[1]),
            ks=f32(mat[2]),
            n=f32(mat[3])[0],
            fresnel=fresnel,
            k=0.0 if k is None else f32(k[i])[0],
        )
        for i, mat in enumerate(pick)
    ]
    return folder, models


def code_of(value):
    from data_loaders import linear_to_srgb

    return np.round(linear_to_srgb(np.clip(np.asarray(value, float), 0.0, 1.0)) * 255.0)


def load_mtlx(mx, path: Path):
    """The document with MaterialX's standard libraries, so that validate() checks each node
    against its nodedef."""
    doc = mx.createDocument()
    mx.readFromXmlFile(doc, str(path))
    lib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), lib)
    doc.importLibrary(lib)
    valid, message = doc.validate()
    assert valid, message
    return doc


def bound_surface(path: Path):
    """The USD stage's quad, its bound material's surface shader and ``{input: texture file}`` (and
    the stage, which must outlive the shader)."""
    from pxr import Usd, UsdGeom, UsdShade

    stage = Usd.Stage.Open(str(path))
    assert stage is not None
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Quad"))
    assert UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get() is not None
    mat, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    assert mat.GetPath() == "/Root/Materials/brdf_fit_maps"
    surface = mat.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    files = {}
    for inp in surface.GetInputs():
        if inp.HasConnectedSource():
            tex = UsdShade.Shader(inp.GetConnectedSource()[0].GetPrim())
            assert tex.GetIdAttr().Get() == "UsdUVTexture"
            file = Path(tex.GetInput("file").Get().resolvedPath)
            assert file.is_file() and file.parent == path.parent
            files[inp.GetBaseName()] = file
    return surface, files, stage


@pytest.mark.parametrize(("kind", "fresnel"), [("y", "exact"), ("rgb", "schlick"), ("y", "schlick")])
def test_gltf_of_y_and_schlick_maps_validates_and_holds_each_texels_conversion(
    tmp_path, gltf_validator, kind, fresnel
):
    folder, models = two_materials(tmp_path / "maps", kind, fresnel)
    out = tmp_path / "out"
    write_map_export(folder, "gltf", out)
    issues = validate_gltf(gltf_validator, out / "material.gltf")
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    base = read_png(out / "base_color.png")
    mr = read_png(out / "metallic_roughness.png")
    spec = read_png(out / "specular.png")[..., 3]
    colour = read_png(out / "specular_color.png")
    for col, model in ((0, models[0]), (2, models[1])):
        c = bf.export._gltf.gltf_conversion(plan(model, Scene()))
        assert np.all(base[:, col] == code_of(c.base_color))
        assert np.all(colour[:, col] == code_of(c.specular_color))
        assert np.max(np.abs(mr[:, col, 1] / 255.0 - c.roughness)) <= 0.5 * STEP + 1e-9
        assert np.max(np.abs(spec[:, col] / 255.0 - c.specular_factor)) <= 0.5 * STEP + 1e-9
    assert np.all(mr[..., 2] == 0)
    report = json.loads((out / "conversion.json").read_text())
    assert report["surface"]["method"] == "exact"


@pytest.fixture(scope="module")
def material_of():
    from brdf_fit.export._materialx import material_conversion

    cache = {}

    def convert(model):
        key = tuple(float(x) for a in (model.m, model.n, model.k, model.kd, model.ks) for x in np.ravel(a))
        key += (model.fresnel,)
        if key not in cache:
            cache[key] = material_conversion(plan(model, Scene()))
        return cache[key]

    return convert


@pytest.mark.parametrize(("kind", "fresnel"), [("y", "exact"), ("rgb", "schlick")])
def test_materialx_of_y_and_schlick_maps_validates_and_holds_each_texels_conversion(
    tmp_path, material_of, kind, fresnel
):
    mx = pytest.importorskip("MaterialX")
    folder, models = two_materials(tmp_path / "maps", kind, fresnel)
    out = tmp_path / "out"
    write_map_export(folder, "materialx", out)
    doc = load_mtlx(mx, out / "material.mtlx")
    (shader,) = [n for n in doc.getNodes() if n.getCategory() == "open_pbr_surface"]
    assert shader.getNodeDef().getName() == "ND_open_pbr_surface_surfaceshader"
    base = read_png(out / "base_color.png")
    colour = read_png(out / "specular_color.png")
    rough = read_png(out / "specular_roughness.png")[..., 0] / 255.0
    for col, model in ((0, models[0]), (2, models[1])):
        c = material_of(model)
        assert np.all(base[:, col] == code_of(c.base_color))
        assert np.all(colour[:, col] == code_of(np.asarray(c.specular_color) * c.specular_weight))
        assert np.max(np.abs(rough[:, col] - c.specular_roughness)) <= 0.5 * STEP + 1e-9


@pytest.mark.parametrize(("kind", "fresnel"), [("y", "exact"), ("rgb", "schlick")])
def test_usd_of_y_and_schlick_maps_binds_textures_of_each_texels_conversion(
    tmp_path, material_of, kind, fresnel
):
    pytest.importorskip("pxr")
    from brdf_fit.export._usd import preview_surface_inputs

    folder, models = two_materials(tmp_path / "maps", kind, fresnel)
    out = tmp_path / "out"
    write_map_export(folder, "usd", out)
    surface, files, _stage = bound_surface(out / "material.usda")
    assert set(files) == {"diffuseColor", "specularColor", "roughness"}
    assert surface.GetInput("useSpecularWorkflow").Get() == 1
    diffuse, specular = read_png(files["diffuseColor"]), read_png(files["specularColor"])
    rough = read_png(files["roughness"])[..., 0] / 255.0
    # one ior for every texel, the median n (4 texels of the first material): R0 of it in specularColor
    ior = surface.GetInput("ior").Get()
    assert ior == pytest.approx(float(models[0].n), rel=1e-6)
    for col, model in ((0, models[0]), (2, models[1])):
        c = material_of(model)
        want = preview_surface_inputs(c)
        assert np.all(diffuse[:, col] == code_of(want["diffuseColor"]))
        # specularColor is g Ks R0(ior) of the 8-bit g Ks: within a code of the single-material g Ks
        lobe = np.asarray(c.specular_color) * c.specular_weight * bf.physics.r0_from_ior(1.0, ior)
        assert np.max(np.abs(specular[:, col] - code_of(lobe))) <= 1
        assert np.max(np.abs(rough[:, col] - want["roughness"])) <= 0.5 * STEP + 1e-9


CONDUCTOR_K = (3.0, 2.4)


def test_materialx_of_conductor_maps_validates_and_holds_each_texels_conductor_graph(tmp_path, material_of):
    mx = pytest.importorskip("MaterialX")
    folder, models = two_materials(tmp_path / "maps", "rgb", "conductor", k=CONDUCTOR_K)
    out = tmp_path / "out"
    written = write_map_export(folder, "materialx", out)
    assert {p.name for p in written} == {
        "material.mtlx",
        "tint.png",
        "diffuse_color.png",
        "specular_roughness.png",
        "ior.png",
        "extinction.png",
        "conversion.json",
    }
    doc = load_mtlx(mx, out / "material.mtlx")
    (material,) = doc.getMaterialNodes()
    (surface,) = mx.getShaderNodes(material)
    nodes = {}

    def walk(node):
        nodes.setdefault(node.getCategory(), []).append(node)
        for inp in node.getInputs():
            if inp.getConnectedNode() is not None:
                walk(inp.getConnectedNode())

    walk(surface)
    (cond,) = nodes["conductor_bsdf"]
    assert cond.getNodeDef().getName() == "ND_conductor_bsdf"
    assert cond.getInput("distribution").getValueString() == "ggx"

    def image_behind(node, name):  # the image node an input reads, and the scale multiplied on the way
        src, scale = node.getInput(name).getConnectedNode(), 1.0
        while src.getCategory() != "image":
            for inp in src.getInputs():
                if inp.getConnectedNode() is None:
                    scale *= float(inp.getValueString())
            src = next(i.getConnectedNode() for i in src.getInputs() if i.getConnectedNode() is not None)
        return src.getInput("file").getValueString(), scale

    ior_file, ior_scale = image_behind(cond, "ior")
    ext_file, ext_scale = image_behind(cond, "extinction")
    assert (ior_file, ext_file) == ("ior.png", "extinction.png")
    assert image_behind(cond, "roughness")[0] == "specular_roughness.png"
    ior = np.atleast_3d(read_png(out / ior_file))[..., 0] / 65535.0 * ior_scale
    ext = np.atleast_3d(read_png(out / ext_file))[..., 0] / 65535.0 * ext_scale
    tint = read_png(out / "tint.png")
    rough = read_png(out / "specular_roughness.png")[..., 0] / 255.0
    report = json.loads((out / "conversion.json").read_text())
    check = report["check"]
    assert (
        f"conversion error over {check['texels_checked']} texels: "
        f"rms_log median {check['rms_log']['median']:.4g}, max {check['rms_log']['max']:.4g}"
    ) in surface.getDocString()
    for col, model in ((0, models[0]), (2, models[1])):
        c = material_of(model)  # the single-material MaterialX conversion: the conductor graph's
        assert np.max(np.abs(ior[:, col] - c.ior)) <= 1e-4 * c.ior
        assert np.max(np.abs(ext[:, col] - c.extinction)) <= 1e-4 * c.extinction
        assert np.all(tint[:, col] == code_of(c.tint))
        assert np.max(np.abs(rough[:, col] - c.specular_roughness)) <= 0.5 * STEP + 1e-9
    # the error reported is the graph's, of the textures: the single-material one, up to quantisation
    errors = [material_of(x).rms_log for x in models]
    assert min(errors) * 0.95 <= report["check"]["rms_log"]["max"] <= max(errors) * 1.05


def test_usd_of_conductor_maps_binds_the_metal_of_each_texels_conductor_graph(tmp_path, material_of):
    pytest.importorskip("pxr")
    from brdf_fit.export._usd import preview_surface_inputs

    folder, models = two_materials(tmp_path / "maps", "rgb", "conductor", k=CONDUCTOR_K)
    out = tmp_path / "out"
    write_map_export(folder, "usd", out)
    surface, files, _stage = bound_surface(out / "material.usda")
    assert set(files) == {"diffuseColor", "roughness"}
    assert surface.GetInput("useSpecularWorkflow").Get() == 0
    assert surface.GetInput("metallic").Get() == 1.0
    diffuse = read_png(files["diffuseColor"])
    rough = read_png(files["roughness"])[..., 0] / 255.0
    for col, model in ((0, models[0]), (2, models[1])):
        want = preview_surface_inputs(material_of(model))
        # g Ks F(1) of the 8-bit g Ks: within a code of the single-material value
        assert np.max(np.abs(diffuse[:, col] - code_of(want["diffuseColor"]))) <= 1
        assert np.max(np.abs(rough[:, col] - want["roughness"])) <= 0.5 * STEP + 1e-9
    report = json.loads((out / "conversion.json").read_text())
    errors = [material_of(x).rms_log for x in models]
    assert min(errors) * 0.95 <= report["check"]["rms_log"]["max"] <= max(errors) * 1.05
