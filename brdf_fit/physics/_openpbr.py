"""OpenPBR Surface's opaque dielectric base, written from the specification: a reference in NumPy.

This module knows nothing of brdf-fit's model or of the exporters: it is the second, independent
implementation that the MaterialX and USD targets (:mod:`brdf_fit.export`) are judged
against (it shares with the model only the physics' formulas: the exact dielectric Fresnel,
R0 from the index, and GGX with Smith's G2 from :mod:`brdf_fit.physics._ggx`).
It covers the part of ``open_pbr_surface`` that a fitted Cook-Torrance dielectric maps
onto: ``base_metalness = 0``, ``base_diffuse_roughness = 0``, ``specular_roughness_anisotropy = 0``
and every other lobe (transmission, subsurface, coat, fuzz, thin film, emission) at weight 0,
ambient IOR 1, not thin-walled.

The BRDF (OpenPBR Surface specification v1.1, section "Model" > "Dielectric base" >
"Glossy-diffuse": the non-reciprocal albedo-scaling approximation of the layer of the gloss slab on
the diffuse slab, itself section "Formalism" > "Layering")::

    f(wi, wo) = f_spec(wi, wo) + (1 - E_spec(wo)) f_diffuse

- ``f_spec = C F(eta', wo.h) D(h) G2(wi, wo) / (4 (n.wi)(n.wo))``, 1/sr ("Microfacet model").
- ``D`` is GGX (Trowbridge-Reitz) with ``alpha = specular_roughness^2`` ("Microfacet model": the
  roughness is squared into alpha; isotropic when the anisotropy is 0):
  ``D = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)``, normalised as ``∫ D (n.h) dω_h = 1``.
- ``G2`` is Smith's height-correlated masking-shadowing, ``1 / (1 + Λ(wi) + Λ(wo))`` with GGX's
  ``Λ(w) = (sqrt(1 + alpha^2 tan^2 θ_w) - 1) / 2`` (Heitz 2014, eqs. 72 and 99).
- ``F`` is the exact unpolarised Fresnel reflectance of a smooth dielectric of relative index
  ``eta'`` ("Dielectric base": its specular parameters and the modulated IOR), where
  ``specular_weight = ξ`` scales the reflectivity at normal incidence through the index:
  ``F0 = ((eta - 1) / (eta + 1))^2``,
  ``eta' = (1 + s sqrt(ξ F0)) / (1 - s sqrt(ξ F0))``, ``s = sgn(eta - 1)``; ``ξ F0`` is kept below 1
  (MaterialX clamps it to 0.99999). ``eta = specular_ior``.
- ``C = specular_color`` tints the dielectric's reflection from above at every angle (F0 and the
  grazing F90 = 1 alike) and nothing else: the light under the interface is not given the
  complementary colour (OpenPBR issue #145, resolved in 1.0). glTF's ``specularColorFactor`` is
  different: it scales F0 only and leaves F90 white.
- ``E_spec(wo) = ∫ f_spec cos θi dωi`` with ``C = 1``: the directional albedo of the untinted
  specular lobe (:func:`specular_albedo`, by quadrature).
- ``f_diffuse = base_weight base_color / pi``: the specification's diffuse lobe (energy-preserving
  Oren-Nayar, "Glossy-diffuse") is Lambertian at ``base_diffuse_roughness = 0``.

Not modelled: the multiple-scattering energy compensation the specification recommends for the
microfacet lobes ("Microfacet model"; MaterialX's GLSL multiplies by ``1 + F0 (1 / E - 1)``); at the
roughness of glossy paints (alpha < 0.1) it changes f by well under 1%.

Conventions: +z is the normal; ``wi`` points to the light and ``wo`` to the viewer, both away from
the surface; directions below the horizon give 0. Arrays are NumPy float64, shape (N, 3) for
directions and (N, 3) (RGB) for BRDF values, 1/sr, without the cosine.

References
----------
- OpenPBR Surface specification, version 1.1 (Academy Software Foundation, 2025), sections
  "Formalism" > "Layering", "Model" > "Dielectric base" (the specular parameters) and its
  "Glossy-diffuse",
  "Model" > "Microfacet model"; and its MaterialX graph ``ND_open_pbr_surface_surfaceshader``
  (MaterialX 1.39 ``libraries/bxdf/open_pbr_surface.mtlx``).
- Heitz, E. 2014. "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs". JCGT 3(2).
- Walter, B. et al. 2007. "Microfacet Models for Refraction through Rough Surfaces". EGSR (GGX).
- Hecht, E. *Optics*, 4th ed., section 4.6.2 (Fresnel amplitudes r_s, r_p).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import jax
import numpy as np

from brdf_fit.physics._fresnel import fresnel_exact, r0_from_ior
from brdf_fit.physics._ggx import ggx_lobe, smith_g2

__all__ = [
    "OpenPBRMaterial",
    "fresnel_dielectric",
    "modulated_ior",
    "open_pbr_brdf",
    "open_pbr_lobes",
    "specular_albedo",
    "specular_brdf",
]

#: MaterialX's clamp of ``specular_weight * F0`` (``open_pbr_surface.mtlx``, ``scaled_specular_F0_clamped``).
_MAX_F0 = 0.99999


@dataclass(frozen=True)
class OpenPBRMaterial:
    """The ``open_pbr_surface`` inputs this reference evaluates, named as in the node definition.

    Defaults are those of ``ND_open_pbr_surface_surfaceshader`` (MaterialX 1.39). Colours are
    linear RGB in [0, 1]; ``specular_ior`` is the index relative to the ambient medium.

    A batch of B materials holds arrays: ``specular_roughness``, ``specular_ior`` and
    ``specular_weight`` of shape (B,), the colours (B, 3); the functions below then return a leading
    axis of B (the other inputs stay scalars).
    """

    base_weight: float = 1.0
    base_color: tuple[float, float, float] = (0.8, 0.8, 0.8)
    base_metalness: float = 0.0
    base_diffuse_roughness: float = 0.0
    specular_weight: float = 1.0
    specular_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    specular_roughness: float = 0.3
    specular_ior: float = 1.5

    @property
    def alpha(self) -> Any:
        """GGX alpha = ``specular_roughness^2`` ("Microfacet model"): a float, or an array for a batch."""
        r = np.asarray(self.specular_roughness, float)
        return float(r) ** 2 if r.ndim == 0 else r * r

    def with_roughness(self, roughness: Any) -> OpenPBRMaterial:
        r = np.asarray(roughness, float)
        return replace(self, specular_roughness=float(r) if r.ndim == 0 else r)


def fresnel_dielectric(cos_theta, eta):
    """Unpolarised reflectance of a smooth interface of relative index ``eta`` (real, > 0), in NumPy
    float64: :func:`brdf_fit.physics.fresnel_exact` from ``n_i = 1`` into ``n_t = eta`` (Cook &
    Torrance 1982, appendix), equal to Hecht's ``(r_s^2 + r_p^2) / 2`` (*Optics*,
    section 4.6.2); 1 under total internal reflection."""
    with jax.enable_x64(True):
        return np.asarray(_fresnel_f64(np.asarray(cos_theta, float), np.asarray(eta, float)), dtype=float)


@jax.jit
def _fresnel_f64(c, eta):
    return fresnel_exact(c, 1.0, eta)


def modulated_ior(eta, specular_weight):
    """``eta'`` whose normal-incidence reflectance is ``specular_weight`` times that of ``eta``
    ("Dielectric base": the modulated IOR), with ``ξ F0`` clamped to [0, 0.99999] as MaterialX
    does."""
    eta = np.asarray(eta, float)
    f0 = r0_from_ior(1.0, eta)
    e = np.sign(eta - 1.0) * np.sqrt(np.clip(specular_weight * f0, 0.0, _MAX_F0))
    return (1.0 + e) / (1.0 - e)


def _half(wi, wo):
    h = wi + wo
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


def _lead(x, axes: int) -> np.ndarray:
    """``x`` (a scalar, or an array over a batch) with ``axes`` trailing axes of length 1 added."""
    x = np.asarray(x, float)
    return x.reshape(x.shape + (1,) * axes)


def specular_brdf(wi, wo, mat: OpenPBRMaterial):
    """The tinted specular lobe ``C F D G2 / (4 (n.wi)(n.wo))``, shape (N, 3) (a batch: (B, N, 3)), 1/sr."""
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    ci, co = wi[:, 2], wo[:, 2]
    ok = (ci > 0) & (co > 0)
    ci_s, co_s = np.where(ok, ci, 1.0), np.where(ok, co, 1.0)  # below the horizon: 0, set below
    h = _half(wi, wo)
    eta = _lead(modulated_ior(mat.specular_ior, mat.specular_weight), 1)
    f = fresnel_dielectric(np.sum(wo * h, axis=-1), eta)
    lobe = f * ggx_lobe(ci_s, co_s, h[:, 2], _lead(mat.alpha, 1))
    color = np.asarray(mat.specular_color, float)[..., None, :]
    return np.where(ok[:, None], lobe[..., None] * color, 0.0)


def specular_albedo(cos_o, mat: OpenPBRMaterial, *, n_u: int = 48, n_phi: int = 24):
    """Directional albedo ``E_spec(wo) = ∫ F D G2 / (4 ci co) ci dωi`` of the untinted lobe.

    Quadrature over the half vector, drawn from ``D (n.h)``: ``tan^2 θh = alpha^2 u / (1 - u)``, so
    that ``D (n.h) dω_h = du dφ / (2 pi)`` and ``E = ∫∫ F G2 (wo.h) / ((n.wo)(n.h)) du dφ / (2 pi)``
    over the pairs with ``wo.h > 0`` and ``wi = 2 (wo.h) h - wo`` above the horizon (the Jacobian
    ``dωi = 4 (wo.h) dω_h``). Gauss-Legendre in u (``n_u`` nodes), midpoints in φ over [0, pi]
    (``n_phi``; wo lies in the x-z plane, so the integrand is even in φ). Absolute error about 1e-4,
    up to 3e-4 near normal incidence (the cut-off ``n.wi > 0`` is a kink in u, which Gauss-Legendre
    integrates slowly).
    """
    co = np.clip(np.atleast_1d(np.asarray(cos_o, float)), 1e-6, 1.0)  # grazing: E's limit, not 0/0
    x, w = np.polynomial.legendre.leggauss(n_u)
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    phi = np.pi * (np.arange(n_phi) + 0.5) / n_phi
    a = _lead(mat.alpha, 1)  # a batch: (B, 1), against u's axis
    tan2 = a * a * u / (1.0 - u)
    ch = 1.0 / np.sqrt(1.0 + tan2)
    sh = np.sqrt(1.0 - ch * ch)
    hx = sh[..., None, :, None] * np.cos(phi)  # (..., 1, n_u, n_phi), against co's axis
    hz = ch[..., None, :, None]
    so = np.sqrt(1.0 - co * co)[:, None, None]
    oh = so * hx + co[:, None, None] * hz  # wo = (so, 0, co); (..., K, n_u, n_phi)
    ci = 2.0 * oh * hz - co[:, None, None]
    ok = (oh > 0) & (ci > 0)
    eta = _lead(modulated_ior(mat.specular_ior, mat.specular_weight), 3)
    g = smith_g2(np.where(ok, ci, 1.0), co[:, None, None], _lead(mat.alpha, 3))
    integrand = np.where(ok, fresnel_dielectric(oh, eta) * g * oh / (co[:, None, None] * hz), 0.0)
    # φ over [0, 2 pi) is twice [0, pi]: the 1/(2 pi) and the 2 leave pi / n_phi per node.
    return np.einsum("...kij,i->...k", integrand, wu) / n_phi


def open_pbr_lobes(wi, wo, mat: OpenPBRMaterial, *, albedo_points: int = 129):
    """``(f_spec, (1 - E_spec(wo)) f_diffuse)``, each shape (N, 3), 1/sr: the two terms of
    :func:`open_pbr_brdf`. ``specular_color`` scales the first only (``E_spec`` is untinted).

    ``E_spec`` is evaluated at ``albedo_points`` values ``n.wo = t^2``, t evenly spaced in [0, 1]
    (dense at grazing, where E_spec turns fastest), and interpolated linearly: with the quadrature of
    :func:`specular_albedo`, within 1e-3 of E_spec everywhere and about 1e-4 for ``n.wo > 0.05``.

    Raises
    ------
    ValueError
        For a metallic base or a rough diffuse, which this reference does not model.
    """
    if mat.base_metalness != 0 or mat.base_diffuse_roughness != 0:
        raise ValueError(
            "open_pbr_brdf models the dielectric base with base_metalness = 0 and "
            "base_diffuse_roughness = 0, "
            f"got {mat.base_metalness} and {mat.base_diffuse_roughness}"
        )
    wi, wo = np.asarray(wi, float), np.asarray(wo, float)
    co = wo[:, 2]
    nodes = np.linspace(0.0, 1.0, albedo_points) ** 2
    albedo = specular_albedo(nodes, mat)
    c = np.clip(co, 0.0, 1.0)
    rows = np.atleast_2d(albedo)  # one interpolation per material of a batch
    e = np.stack([np.interp(c, nodes, a) for a in rows]).reshape(albedo.shape[:-1] + c.shape)
    ok = (wi[:, 2] > 0) & (co > 0)
    kd = mat.base_weight * np.asarray(mat.base_color, float)[..., None, :] / np.pi
    return specular_brdf(wi, wo, mat), np.where(ok[:, None], (1.0 - e)[..., None] * kd, 0.0)


def open_pbr_brdf(wi, wo, mat: OpenPBRMaterial, *, albedo_points: int = 129):
    """``f_spec + (1 - E_spec(wo)) base_weight base_color / pi`` (module doc), shape (N, 3), 1/sr.

    See :func:`open_pbr_lobes` for ``albedo_points`` and the errors raised.
    """
    spec, diffuse = open_pbr_lobes(wi, wo, mat, albedo_points=albedo_points)
    return spec + diffuse
