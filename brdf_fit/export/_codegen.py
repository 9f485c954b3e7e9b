"""Shader source shared by the GLSL and HLSL targets: the BRDF function, written once.

The body is written in GLSL and translated word by word for HLSL (``vec3`` -> ``float3``,
``inversesqrt`` -> ``rsqrt``, ``mix`` -> ``lerp``, ``const`` -> ``static const``), so both targets
compute the same expression in the same order. Only constructs valid in GLSL 3.30 core, GLSL ES
3.00 and HLSL (shader model 5, and glslang's HLSL front end) are used: no splat constructors
(``vec3(x)``), no implicit int-to-float conversions (ES has none), literals always with a point.

The formulas (the conventions of :class:`brdf_fit.CookTorrance`; ``h = wi + wo`` unnormalised):

- ``cos_h^2 = hz^2 / |h|^2`` and ``tan^2 theta_h = |n x h|^2 / hz^2`` with ``hz = n . h``: tan^2 from
  the components, exact near the normal in float32 (the same reason as
  :func:`brdf_fit.physics.half_vector_terms`);
- ``D / 4 = exp(-tan^2 / m^2) / (4 pi m^2 cos^4)`` with ``1 / (4 pi m^2)`` folded;
- ``G = min(1, 2 hz min(n.wi, n.wo) / (wo . h))`` (the ``|h|`` of ``n.h`` and ``wo.h`` cancels);
- exact Fresnel at ``c = wo . h / |h|`` in Walter et al. 2007's form, ``g = sqrt(n^2 - 1 + c^2)``,
  ``F = 1/2 ((g - c)/(g + c))^2 (1 + ((c (g + c) - 1)/(c (g - c) + 1))^2)``: Cook & Torrance 1982's formula
  (:func:`brdf_fit.physics.fresnel_exact` at ``n_i = 1`` multiplied through by ``n_t = n``: fewer steps);
- Schlick: ``R0 + (1 - R0)(1 - c)^5`` with ``R0`` and ``1 - R0`` folded (a conductor's
  ``R0 = F_conductor(1)``);
- conductor Fresnel of the complex index ``eta = n + i k``: pbrt-v4's ``FrComplex``
  (``src/pbrt/util/scattering.h``; Pharr et al., *PBR* 4th ed., section 9.3.6) in ``vec2`` complex
  arithmetic, ``sin^2 t = (1 - c^2) / eta^2`` (``1 / eta^2`` folded), ``cos t = sqrt(1 - sin^2 t)``
  (pbrt's branch-stable complex square root), ``r_par = (eta c - cos t) / (eta c + cos t)``,
  ``r_perp = (c - eta cos t) / (c + eta cos t)``, ``F = (|r_par|^2 + |r_perp|^2) / 2``, each
  ``|a / b|^2`` as ``|a|^2 / |b|^2`` with ``|b|^2`` floored (it vanishes only at ``c = 0`` for
  ``eta = 1``, a 0/0 where the floor gives 0, the index-matched interface's value), so c = 0 and
  c = 1 give finite values (1 and F0);
- Toksvig (normal-mapped scenes): ``m'^2 = m^2 + 2 (1 - |Na|) / |Na|``, the expression of
  :func:`brdf_fit.physics.toksvig_beckmann_m2` written by :func:`brdf_fit.physics.toksvig_beckmann_m2_glsl`,
  finite and positive for every m.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

from brdf_fit._version import __version__
from brdf_fit.export._plan import Plan
from brdf_fit.fitting import undetermined_text
from brdf_fit.physics import NA_FLOOR, toksvig_beckmann_m2_glsl, toksvig_na_glsl

__all__ = ["brdf_source", "lit", "to_hlsl"]


def lit(x: float) -> str:
    """A float literal valid in GLSL (incl. ES) and HLSL: 9 significant digits, always a float."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"shader constant must be finite, got {x}")
    s = f"{x:.9g}"
    if "e" not in s and "." not in s:
        s += ".0"
    return s


def vec3_lit(v: Sequence[float]) -> str:
    return "vec3(" + ", ".join(lit(x) for x in v) + ")"


def float_array(name: str, values: Sequence[float], dialect: str) -> str:
    """A global constant float array in ``dialect`` ("glsl" or "hlsl")."""
    body = ", ".join(lit(x) for x in values)
    k = len(values)
    if dialect == "hlsl":
        return f"static const float {name}[{k}] = {{{body}}};"
    return f"const float {name}[{k}] = float[{k}]({body});"


_HLSL_WORDS = {
    "vec2": "float2",
    "vec3": "float3",
    "vec4": "float4",
    "mat3": "float3x3",
    "inversesqrt": "rsqrt",
    "mix": "lerp",
    "fract": "frac",
}


def to_hlsl(glsl: str) -> str:
    """Translate the restricted GLSL of this module to HLSL, word by word (see the module doc)."""
    # Constant arrays: GLSL's `const float T[k] = float[k](...)` is `static const float T[k] = {...}`.
    out = re.sub(
        r"(?m)^const float (\w+)\[(\d+)\] = float\[\d+\]\((.*)\);",
        r"const float \1[\2] = {\3};",
        glsl,
    )
    out = re.sub(r"\b(" + "|".join(_HLSL_WORDS) + r")\b", lambda m: _HLSL_WORDS[m.group(1)], out)
    return re.sub(r"(?m)^const ", "static const ", out)


def _se(x: object) -> str:
    # a parameter held at a bound has no standard error (None or NaN)
    return "-" if x is None or not math.isfinite(float(x)) else f"{x:.3g}"


def _comment_stderr(c) -> str:
    mark = f"; {undetermined_text(c.undetermined)}" if c.undetermined else ""
    if c.stderr is None:
        return mark
    if isinstance(c.stderr, tuple):
        return " +/- (" + ", ".join(_se(x) for x in c.stderr) + ") (1 s.e. of the fit)" + mark
    if not math.isfinite(float(c.stderr)):
        return mark
    return f" +/- {_se(c.stderr)} (1 s.e. of the fit)" + mark


def header_lines(plan: Plan, what: str) -> list[str]:
    """Comment lines that open every generated file: provenance, conventions, the plan's terms."""
    lines = [
        f"// {what}: generated by brdf-fit {__version__}"
        + (f" from {plan.source}" if plan.source else "")
        + (f", scene {plan.scene.name or plan.scene.source}"),
        "// Cook-Torrance BRDF (Beckmann D, V-cavity G, Fresnel F) without the cosine factor, in 1/sr:",
        "//   f = Kd/pi + Ks F D G / (4 (n.wi)(n.wo))"
        + ("   [coated: (1 - F) Kd/pi + ...]" if plan.model.coated else ""),
        "// wi points to the light, wo to the viewer, both away from the surface, unit length, in the",
        "// same space as n; f = 0 where either is at or below the horizon.",
        "// Terms (the plan, see plan.txt):",
    ]
    for t in plan.terms:
        lines.append(f"//   [{'x' if t.included else ' '}] {t.name}: {t.form}")
    for k, v in plan.promised.items():
        lines.append(f"//   promised: {k} <= {v:.3g}")
    return lines


def constants_block(plan: Plan) -> list[str]:
    lines = ["// Fitted values and folded constants"]
    for c in plan.constants:
        if isinstance(c.value, tuple):
            decl = f"const vec3 BRDF_{c.name} = {vec3_lit(c.value)};"
        else:
            decl = f"const float BRDF_{c.name} = {lit(c.value)};"
        lines.append(f"{decl} // {c.meaning}{_comment_stderr(c)}")
    return lines


def fresnel_function(plan: Plan) -> list[str]:
    form = plan.fresnel_form
    if form == "schlick":
        return [
            "// Schlick's Fresnel at c = cos(theta) (Schlick 1994, eq. 24)",
            "float brdf_fresnel(float c)",
            "{",
            "    float x = 1.0 - c;",
            "    float x2 = x * x;",
            "    return BRDF_R0 + BRDF_ONE_MINUS_R0 * (x2 * x2 * x);",
            "}",
        ]
    if form == "conductor":
        return [
            "// Complex arithmetic on vec2 = (re, im) for the conductor Fresnel below",
            "vec2 brdf_cmul(vec2 a, vec2 b)",
            "{",
            "    return vec2(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);",
            "}",
            "",
            "// The principal square root, in pbrt-v4's cancellation-free form (util/complex.h)",
            "vec2 brdf_csqrt(vec2 z)",
            "{",
            "    float t1 = sqrt(0.5 * (length(z) + abs(z.x)));",
            "    if (t1 == 0.0) return vec2(0.0, 0.0); // z = 0",
            "    float t2 = 0.5 * z.y / t1;",
            "    return z.x >= 0.0 ? vec2(t1, t2) : vec2(abs(t2), z.y < 0.0 ? -t1 : t1);",
            "}",
            "",
            "// Conductor Fresnel at c = cos(theta), light from air into eta = n + i k",
            "// (pbrt-v4 FrComplex, src/pbrt/util/scattering.h; Born & Wolf, section 14.2)",
            "float brdf_fresnel(float c)",
            "{",
            "    c = clamp(c, 0.0, 1.0); // |c| > 1 only from round-off",
            "    vec2 eta = vec2(BRDF_N, BRDF_K);",
            "    float s2 = 1.0 - c * c;",
            "    vec2 cos_t = brdf_csqrt(vec2(1.0 - s2 * BRDF_INV_ETA2_RE, -s2 * BRDF_INV_ETA2_IM));",
            "    vec2 eta_cos_t = brdf_cmul(eta, cos_t);",
            "    vec2 par_num = eta * c - cos_t;",
            "    vec2 par_den = eta * c + cos_t;",
            "    vec2 perp_num = vec2(c - eta_cos_t.x, -eta_cos_t.y);",
            "    vec2 perp_den = vec2(c + eta_cos_t.x, eta_cos_t.y);",
            "    // |den|^2 > 0 except at c = 0 for eta = 1 (0/0; the floor gives F = 0, as n = 1 has)",
            "    float r_par = dot(par_num, par_num) / max(dot(par_den, par_den), 1e-30);",
            "    float r_perp = dot(perp_num, perp_num) / max(dot(perp_den, perp_den), 1e-30);",
            "    return min(0.5 * (r_par + r_perp), 1.0);",
            "}",
        ]
    if form == "exact":
        n = float(plan.shader_model.n)
        lines = [
            "// Exact dielectric Fresnel at c = cos(theta), light from air (Cook & Torrance 1982)",
            "float brdf_fresnel(float c)",
            "{",
            "    float g2 = BRDF_N2_MINUS_1 + c * c;",
        ]
        if n < 1.0:
            lines.append("    if (g2 <= 0.0) return 1.0; // total internal reflection (n < 1)")
        else:
            lines.append("    // n > 1: g2 > 0, no total internal reflection from outside")
        lines += [
            "    float g = sqrt(g2);",
            "    float a = (g - c) / (g + c);",
            "    float b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0);",
            "    return 0.5 * a * a * (1.0 + b * b);",
            "}",
        ]
        return lines
    return []


def brdf_function(plan: Plan) -> list[str]:
    """``vec3 brdf(vec3 wi, vec3 wo, vec3 n)``, with only the planned terms."""
    spec = plan.includes("specular")
    diff = plan.includes("diffuse")
    toksvig = plan.includes("toksvig")
    geom = plan.includes("geometry")
    coated = plan.shader_model.coated and diff
    fres = plan.fresnel_form in ("exact", "schlick", "conductor") and (spec or coated)
    zero = "vec3(0.0, 0.0, 0.0)"
    L = ["vec3 brdf(vec3 wi, vec3 wo, vec3 n)", "{"]
    if not (spec or diff):
        L += ["    // Neither term is needed by this scene.", f"    return {zero};", "}"]
        return L
    if toksvig:
        L += [
            "    // Toksvig: n is the filtered (mip-mapped, not renormalised) normal Na; |Na| <= 1.",
            "    // |Na| -> 0 only where the averaged normals cancel; the floor keeps the division finite,",
            "    // and |Na| > 1 is round-off (brdf_fit.physics._toksvig clips to the same range).",
            "    float len_n = length(n);",
            f"    n = n / max(len_n, {lit(NA_FLOOR)});",
            f"    float na = {toksvig_na_glsl('len_n')};",
        ]
    L += [
        "    float cos_i = dot(n, wi);",
        "    float cos_o = dot(n, wo);",
        f"    if (cos_i <= 0.0 || cos_o <= 0.0) return {zero};",
    ]
    if spec or coated:
        L += [
            "    vec3 h = wi + wo; // unnormalised half vector",
            "    float hz = dot(n, h); // |h| cos(theta_h) > 0 above the horizon",
            "    float len2 = dot(h, h);",
            "    float o_dot_h = dot(wo, h); // |h| (wo . h) > 0 above the horizon",
        ]
    if fres:
        L.append("    float f = brdf_fresnel(o_dot_h * inversesqrt(len2));")
    result = []
    if diff:
        result.append("BRDF_KD_OVER_PI * (1.0 - f)" if coated and fres else "BRDF_KD_OVER_PI")
    if spec:
        L += [
            "    vec3 hxy = cross(n, h); // |h| sin(theta_h) e, exact where n is a coordinate axis",
            "    float inv_hz2 = 1.0 / (hz * hz);",
            "    float tan2_h = dot(hxy, hxy) * inv_hz2;",
            "    float sec2_h = len2 * inv_hz2; // 1 / cos^2(theta_h)",
        ]
        # D / 4 in one form, its 1 / m^2 and 1 / (4 pi m^2) the plan's constants, or per fragment
        # from Toksvig's m'^2
        inv_m2, d_scale = "BRDF_INV_M2", "BRDF_D_SCALE"
        if toksvig:
            L += [
                f"    float m2 = {toksvig_beckmann_m2_glsl('BRDF_M2', 'na')}; "
                "// Toksvig m'^2 = m^2 + 2 (1 - |Na|) / |Na| (brdf_fit.physics._toksvig)",
                "    float inv_m2 = 1.0 / m2;",
                f"    float d_scale = inv_m2 * {lit(1.0 / (4.0 * math.pi))};",
            ]
            inv_m2, d_scale = "inv_m2", "d_scale"
        L.append(f"    float d = {d_scale} * exp(-tan2_h * {inv_m2}) * sec2_h * sec2_h; // D / 4")
        if geom:
            L.append("    float g = min(1.0, 2.0 * hz * min(cos_i, cos_o) / o_dot_h); // V-cavity G")
            L.append("    float lobe = d * g / (cos_i * cos_o);")
        else:
            L.append("    float lobe = d / (cos_i * cos_o); // G = 1 as fitted")
        result.append("BRDF_KS * (f * lobe)" if fres else "BRDF_KS * lobe")
    L.append("    return " + " + ".join(result) + ";")
    L.append("}")
    return L


def brdf_source(
    plan: Plan, dialect: str = "glsl", *, extra: Sequence[str] = (), what: str | None = None
) -> str:
    """The text of ``brdf.glsl`` (``dialect="glsl"``) or ``brdf.hlsl`` (``"hlsl"``).

    ``extra`` holds further GLSL lines (the environment-lighting helpers) appended after ``brdf``.
    """
    if dialect not in ("glsl", "hlsl"):
        raise ValueError(f"dialect must be 'glsl' or 'hlsl', got {dialect!r}")
    name = what or f"brdf.{dialect}"
    lines = header_lines(plan, name)
    lines.append(
        "// No #version and no main: include it in any shader (GLSL 3.30 core, GLSL ES 3.00 or later)."
        if dialect == "glsl"
        else "// No entry point: include it in any HLSL shader (SM 5.0 or later)."
    )
    lines.append("")
    lines += constants_block(plan)
    lines.append("")
    fl = fresnel_function(plan)
    if fl and (plan.includes("specular") or (plan.shader_model.coated and plan.includes("diffuse"))):
        lines += [*fl, ""]
    lines += brdf_function(plan)
    if extra:
        lines += ["", *extra]
    text = "\n".join(lines) + "\n"
    return to_hlsl(text) if dialect == "hlsl" else text
