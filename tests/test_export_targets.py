"""Mitsuba 3, glTF 2.0, BRDF Explorer and JSON targets, checked numerically where the formats allow."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit.export import export_files, plan, scene_from_dict
from brdf_fit.export._brdf_explorer import brdf_explorer_file
from brdf_fit.export._gltf import gltf_conversion, gltf_document
from brdf_fit.export._mitsuba import mitsuba_brdf, mitsuba_bsdf, mitsuba_conversion, mitsuba_xml

PLASTIC = bf.CookTorrance(m=0.15, kd=[0.3, 0.2, 0.1], ks=[0.2, 0.2, 0.2], n=1.5)
METAL_LIKE = bf.CookTorrance(m=0.25, kd=0.0, ks=[0.9, 0.6, 0.3], n=2.5)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _pairs(k=400, seed=1):
    rng = np.random.default_rng(seed)
    wi, wo = _unit(rng.normal(size=(k, 3))), _unit(rng.normal(size=(k, 3)))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]) + 0.05, np.abs(wo[:, 2]) + 0.05
    return _unit(wi), _unit(wo)


# ---------------------------------------------------------------- Mitsuba 3


def mitsuba_beckmann_d(cos_h, alpha):
    """Mitsuba's Beckmann NDF (``microfacet.h``): exp(-tan^2/alpha^2) / (pi alpha^2 cos^4)."""
    tan2 = (1 - cos_h**2) / cos_h**2
    return np.exp(-tan2 / alpha**2) / (np.pi * alpha**2 * cos_h**4)


def conductor_fresnel(cos_i, eta, k):
    """Fresnel of a complex index eta + i k from the s/p amplitudes (written here)."""
    n = complex(eta, k)
    cos_i = np.asarray(cos_i, dtype=complex)
    cos_t = np.sqrt(1 - (1 - cos_i**2) / n**2)
    rs = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    rp = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


def smith_g1_beckmann(cos_theta, alpha):
    """Smith G1 for Beckmann as Mitsuba evaluates it: Walter et al. 2007's rational approximation
    of eq. 27, ``(3.535 a + 2.181 a^2) / (1 + 2.276 a + 2.577 a^2)`` below ``a = 1.6``, else 1."""
    tan = np.sqrt(1 - cos_theta**2) / cos_theta
    a = 1 / (alpha * tan)
    return np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1 + 2.276 * a + 2.577 * a * a))


def test_mitsuba_roughconductor_reproduces_d_and_f():
    p = plan(METAL_LIKE, scene_from_dict({}))
    d = mitsuba_bsdf(p)
    assert d["type"] == "roughconductor" and d["distribution"] == "beckmann"
    assert any("Smith" in x for x in d["_differences"]) and any("cos" in x for x in d["_differences"])
    c = np.linspace(0.05, 1.0, 200)
    np.testing.assert_allclose(
        mitsuba_beckmann_d(c, d["alpha"]),
        np.asarray(bf.beckmann_ndf(c, METAL_LIKE.m)),
        rtol=1e-12,
        atol=1e-300,
    )
    np.testing.assert_allclose(
        conductor_fresnel(c, d["eta"], d["k"]), np.asarray(METAL_LIKE.fresnel_term(c)), rtol=1e-10, atol=1e-14
    )
    assert d["specular_reflectance"]["value"] == pytest.approx([0.9, 0.6, 0.3])


def test_mitsuba_roughplastic_for_a_diffuse_fit():
    p = plan(PLASTIC, scene_from_dict({}))
    d = mitsuba_bsdf(p)
    assert d["type"] == "roughplastic" and d["int_ior"] / d["ext_ior"] == pytest.approx(1.5)
    c = np.linspace(0.05, 1.0, 50)
    np.testing.assert_allclose(
        conductor_fresnel(c, d["int_ior"] / d["ext_ior"], 0.0),
        np.asarray(PLASTIC.fresnel_term(c)),
        rtol=1e-10,
    )
    assert d["diffuse_reflectance"]["value"] == pytest.approx([0.3, 0.2, 0.1])
    assert any("diffuse term" in x for x in d["_differences"])


def test_mitsuba_xml_holds_the_same_values():
    p = plan(PLASTIC, scene_from_dict({}))
    d = mitsuba_bsdf(p)
    root = ET.fromstring(mitsuba_xml(p))
    bsdf = root.find("bsdf")
    assert bsdf.get("type") == "roughplastic"
    values = {e.get("name"): e.get("value") for e in bsdf}
    assert float(values["alpha"]) == pytest.approx(d["alpha"])
    assert float(values["int_ior"]) == pytest.approx(1.5)
    assert [float(x) for x in values["diffuse_reflectance"].split(",")] == pytest.approx([0.3, 0.2, 0.1])
    assert values["distribution"] == "beckmann" and values["nonlinear"] == "false"


def test_mitsuba_brdf_is_mitsubas_own_eval():
    """The BRDF the Mitsuba target's error is computed from (:func:`mitsuba_brdf`) is what Mitsuba
    evaluates (its eval divided by the light's cosine), for both plugins' specular lobes (mitsuba
    is in the [test] extra)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    for model in (METAL_LIKE, bf.CookTorrance(m=0.2, kd=0.0, ks=[0.3, 0.4, 0.5], n=1.4)):
        p = plan(model, scene_from_dict({}))
        d = mitsuba_bsdf(p)
        d.pop("_differences")
        bsdf = mi.load_dict(d)
        wi, wo = _pairs(120)
        got = []
        for a, b in zip(wi, wo, strict=True):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*b)
            got.append(np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*a))) / a[2])
        np.testing.assert_allclose(mitsuba_brdf(p, wi, wo), np.asarray(got), rtol=5e-4, atol=1e-7)
    # and its error is judged like the converting targets' (within at the default scene's 80 deg)
    c = mitsuba_conversion(plan(METAL_LIKE, scene_from_dict({})))
    assert c.verdict["measure"] == "radiance_error" and c.verdict["tolerance"] == 0.05


def test_mitsuba_eval_itself():
    """Mitsuba's own BSDF evaluation (mitsuba is in the [test] extra) equals
    Ks F D G_smith / (4 cos cos) times the light's cosine, with F and D from brdf-fit."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    for model in (METAL_LIKE, bf.CookTorrance(m=0.15, kd=0.0, ks=0.5, n=1.5)):
        d = mitsuba_bsdf(plan(model, scene_from_dict({})))
        d.pop("_differences")
        bsdf = mi.load_dict(d)
        wi, wo = _pairs(150)
        got = []
        for a, b in zip(wi, wo, strict=True):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*b)  # Mitsuba's wi is brdf-fit's wo (towards the viewer)
            got.append(np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*a))))
        got = np.asarray(got)
        h = _unit(wi + wo)
        f = np.asarray(model.fresnel_term(np.sum(wo * h, -1)))
        dd = np.asarray(bf.beckmann_ndf(h[:, 2], model.m))
        g = smith_g1_beckmann(wi[:, 2], float(model.m)) * smith_g1_beckmann(wo[:, 2], float(model.m))
        want = (f * dd * g / (4 * wi[:, 2] * wo[:, 2]) * wi[:, 2])[:, None] * np.asarray(model.ks)
        np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), rtol=2e-4, atol=1e-7)


# ---------------------------------------------------------------- glTF 2.0


def gltf_reference(wi, wo, roughness, base, ior, spec, color):
    """glTF 2.0 Appendix B with KHR_materials_ior/specular, written from Heitz 2014's Lambda form."""
    a = roughness**2
    ci, co = wi[:, 2], wo[:, 2]
    h = _unit(wi + wo)
    tan2_h = (h[:, 0] ** 2 + h[:, 1] ** 2) / h[:, 2] ** 2
    d = 1 / (np.pi * a * a * h[:, 2] ** 4 * (1 + tan2_h / (a * a)) ** 2)

    def lam(c):
        return 0.5 * (-1 + np.sqrt(1 + a * a * (1 - c * c) / (c * c)))

    vis = 1 / (1 + lam(ci) + lam(co)) / (4 * ci * co)
    f0 = np.minimum(((ior - 1) / (ior + 1)) ** 2 * np.asarray(color), 1)
    x = (1 - np.abs(np.sum(wo * h, -1)))[:, None] ** 5
    fr = f0 + (1 - f0) * x
    return (1 - spec * fr.max(axis=1, keepdims=True)) * np.asarray(base) / np.pi + spec * fr * (d * vis)[
        :, None
    ]


def rusinkiewicz_grid(light, view):
    out_i, out_o = [], []
    for th in np.radians(90 * (np.arange(32) / 32) ** 2):
        rot = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
        h = rot @ np.array([0.0, 0.0, 1.0])
        for td in np.radians(90 * (np.arange(32) + 0.5) / 32):
            for pd in np.radians(180 * np.arange(17) / 16):
                wi = rot @ np.array([np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)])
                wo = 2 * (wi @ h) * h - wi
                if wi[2] <= 0 or wo[2] <= 0:
                    continue
                ti, to = np.degrees(np.arccos(min(wi[2], 1))), np.degrees(np.arccos(min(wo[2], 1)))
                if light[0] <= ti <= light[1] and view[0] <= to <= view[1]:
                    out_i.append(wi)
                    out_o.append(wo)
    return np.array(out_i), np.array(out_o)


@pytest.mark.parametrize(
    ("model", "angles"),
    [
        (PLASTIC, {"view": [0, 80], "light": [0, 80]}),
        (
            bf.CookTorrance(m=0.08, kd=[0.05, 0.05, 0.1], ks=0.6, n=1.6, coated=True),
            {"view": [0, 60], "light": [0, 60]},
        ),
    ],
)
def test_gltf_conversion_error_recomputed(model, angles):
    p = plan(model, scene_from_dict({"angles": angles}))
    conv = gltf_conversion(p)
    wi, wo = rusinkiewicz_grid(angles["light"], angles["view"])
    assert conv.samples == len(wi)
    fit = np.broadcast_to(np.asarray(bf.evaluate(model, wi, wo)), (len(wi), 3))

    def rms_log(r):
        g = gltf_reference(wi, wo, r, conv.base_color, conv.ior, conv.specular_factor, conv.specular_color)
        return np.sqrt(np.mean((np.log1p(g * wi[:, 2:3]) - np.log1p(fit * wi[:, 2:3])) ** 2)), g

    err, g = rms_log(conv.roughness)
    assert conv.rms_log == pytest.approx(err, rel=1e-6)
    assert conv.max_abs == pytest.approx(np.max(np.abs(g - fit)), rel=1e-6)
    big = fit > 1e-6
    assert conv.max_rel == pytest.approx(np.max(np.abs(g - fit)[big] / fit[big]), rel=1e-6)
    # the verdict's measure: the radiance error under one light as a fraction of the peak radiance
    cos = wi[:, 2:3]
    want = np.max(np.abs(g - fit) * cos) / np.max(fit * cos)
    assert conv.verdict["value"] == pytest.approx(want, rel=1e-6)
    assert conv.verdict["verdict"] == ("within" if want <= 0.05 else "over")
    # the reported roughness is the best one
    for r in (0.5, 0.9, 0.98, 1.02, 1.1, 2.0):
        assert rms_log(conv.roughness * r)[0] >= err
    # GGX alpha lands near Beckmann m (the lobes agree near their peaks)
    assert 0.6 * float(model.m) < conv.alpha < 1.4 * float(model.m)


def test_gltf_document():
    p = plan(PLASTIC, scene_from_dict({}))
    doc = json.loads(export_files(p, "gltf")["material.gltf"])
    assert doc["asset"]["version"] == "2.0"
    mat = doc["materials"][0]
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and pbr["baseColorFactor"] == pytest.approx([0.3, 0.2, 0.1, 1.0])
    assert mat["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(1.5)
    assert mat["extensions"]["KHR_materials_specular"]["specularFactor"] == pytest.approx(0.2)
    assert set(doc["extensionsUsed"]) == {"KHR_materials_ior", "KHR_materials_specular"}
    conv = mat["extras"]["brdf_fit"]["conversion"]
    assert conv["roughness"] == pytest.approx(pbr["roughnessFactor"])
    assert conv["rms_log"] > 0 and conv["max_abs"] > 0


def test_gltf_clamps_and_says_so():
    p = plan(bf.CookTorrance(m=0.2, kd=[1.2, 0.2, 0.1], ks=1.5, n=1.5), scene_from_dict({}))
    c = gltf_document(p)["materials"][0]["extras"]["brdf_fit"]["conversion"]
    assert any("baseColorFactor" in x for x in c["clamped"]) and any(
        "specularFactor" in x for x in c["clamped"]
    )


# ---------------------------------------------------------------- BRDF Explorer, JSON


def test_brdf_explorer_layout():
    text = brdf_explorer_file(plan(PLASTIC, scene_from_dict({})))
    lines = text.splitlines()
    assert lines[0] == "analytic"
    body = [x for x in lines if x.strip() and not x.startswith("#")]
    i, j = body.index("::begin parameters"), body.index("::end parameters")
    params = {x.split()[1]: x.split() for x in body[i + 1 : j]}
    assert params["fit_m"][0] == "float" and float(params["fit_m"][4]) == pytest.approx(0.15)
    assert params["fit_kd"][0] == "color" and [float(x) for x in params["fit_kd"][2:]] == pytest.approx(
        [0.3, 0.2, 0.1]
    )
    k = body.index("::begin shader")
    assert body[-1] == "::end shader" and k > j
    shader = "\n".join(body[k + 1 : -1])
    assert "vec3 BRDF(vec3 L, vec3 V, vec3 N, vec3 X, vec3 Y)" in shader
    assert "#version" not in shader and "uniform" not in shader  # the viewer adds both
    one = brdf_explorer_file(plan(bf.CookTorrance(m=0.2, kd=0.4, ks=0.3), scene_from_dict({})))
    assert "float fit_kd 0 1 0.4" in one


def test_json_target():
    info = {"stderr": {"m": 0.01}}
    p = plan(PLASTIC, scene_from_dict({"angles": {"view": [0, 20], "light": [0, 20]}}), info=info)
    files = export_files(p, "json", stderr=info["stderr"])
    assert set(files) == {"material.json", "plan.json", "plan.txt"}
    d = json.loads(files["material.json"])
    assert d["params"]["m"] == pytest.approx(0.15) and d["params"]["fresnel"] == "exact"
    assert d["shader_model"]["fresnel"] == "schlick"
    assert d["stderr"] == {"m": 0.01}
    assert d["constants"]["INV_M2"]["value"] == pytest.approx(1 / 0.15**2)
    assert d["terms"]["diffuse"]["included"] is True


def test_literals_are_floats_in_every_dialect():
    from brdf_fit.export._codegen import lit

    for x in (1.0, 0.0, 2.0, 1e-12, 123456789.0, -3.0):
        s = lit(x)
        assert "." in s or "e" in s
        assert float(s) == pytest.approx(x, rel=1e-8)
    with pytest.raises(ValueError):
        lit(float("nan"))
    assert np.isfinite(float(lit(np.float32(0.1))))


def test_hlsl_translation():
    from brdf_fit.export._codegen import float_array, to_hlsl

    src = (
        float_array("T", [1.0, 2.0], "glsl")
        + "\nconst vec3 K = vec3(1.0, 2.0, 3.0);\nvec3 f(vec3 a) { return mix(a, a, inversesqrt(2.0)); }\n"
    )
    out = to_hlsl(src)
    assert "static const float T[2] = {1.0, 2.0};" in out
    assert "static const float3 K = float3(1.0, 2.0, 3.0);" in out
    assert "float3 f(float3 a) { return lerp(a, a, rsqrt(2.0)); }" in out
    assert "vec" not in out and "mix" not in out


@pytest.mark.parametrize("count", [1, 3, 5])
def test_the_batched_fitted_values_are_each_models_own_evaluation(count):
    """fitted_values_batch pads the models to a power of two and the directions to a multiple of
    512 (one program per size class): the values must still be each model's ``bf.evaluate`` at
    the given directions, none of the padding's."""
    from brdf_fit.export._conversion import SIZE_STEP, fitted_values_batch

    rng = np.random.default_rng(count)
    wi = rng.normal(size=(SIZE_STEP + 37, 3))
    wo = rng.normal(size=(SIZE_STEP + 37, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    models = [
        bf.CookTorrance(
            m=0.1 + 0.1 * i, n=1.3 + 0.2 * i, kd=[0.1 * i, 0.2, 0.3], ks=[0.5, 0.4, 0.3 + 0.1 * i]
        )
        for i in range(count)
    ]
    got = fitted_values_batch(models, wi, wo)
    assert got.shape == (count, wi.shape[0], 3)
    for i, model in enumerate(models):
        np.testing.assert_allclose(got[i], np.asarray(bf.evaluate(model, wi, wo)), rtol=1e-12, atol=1e-15)
