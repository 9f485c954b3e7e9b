"""Exports that take maps: a material whose inputs are textures, from the folder of :func:`brdf_fit.fit_maps`.

:func:`write_map_export` reads the maps (``maps.json``, ``docs/formats.md``), converts every texel
as the single-material export converts one material, and writes 8-bit PNG textures at the maps'
resolution, the target's document and ``conversion.json``:

- ``gltf``: a glTF 2.0 ``.gltf`` with one quad mesh (:mod:`.maps_gltf`; a conductor's maps: the
  closest metal);
- ``materialx``: a MaterialX 1.39 ``open_pbr_surface`` fed by ``image`` nodes (:mod:`.maps_materialx`;
  a conductor's: the ``conductor_bsdf`` graph of the single-material export, :mod:`.maps_conductor`);
- ``usd``: a ``.usda`` layer with a ``UsdPreviewSurface`` fed by ``UsdUVTexture`` shaders, on a quad
  mesh (:mod:`.maps_usd`; a conductor's: the preview surface's metal).

Maps of one channel (Y) are grey in every target; maps of any Fresnel form (exact, Schlick,
conductor) convert as the single-material export converts that form.

The roughness (and the MaterialX gain on Ks). The single-material export fits the target's
roughness by a one-dimensional search over the scene's directions (:func:`.conversion.search_log`
in :func:`.gltf.gltf_conversion`, :func:`.materialx.openpbr_conversion` and
:func:`.materialx_conductor.conductor_conversion`). Searched for many texels together
(:func:`.gltf.gltf_conversions` and its peers) it costs about 0.1 s per texel for glTF and 1 s for
MaterialX (two busy cores): hours for the million texels of a 1024 x 1024 map, so only maps of at
most ``surface_texels`` (128) distinct texels are converted texel by texel. The others take a
response surface fitted to the exact conversion of that many texels (:mod:`.maps_surface`): a
polynomial in the parameters the conversion depends on (log m, n, ``max Ks``, the ratios ``Ks_c /
max Ks``, the mean Kd, log k), one per regime of values at a bound of their range. On maps of
random m (0.1-0.4), coloured Kd (0.1-0.5), Ks (0.2-0.8) and n (1.4-1.6) it is within 0.001 of
the exact glTF roughness (a quarter of an 8-bit step; a table over m alone, with the other
parameters at their medians, was off by up to 0.056, Ks's colour moving the roughness by up to
0.07), and within 0.003 of the MaterialX roughness and 0.05 of its gain. ``held_out_texels`` (32)
texels more, converted exactly, check it, and ``conversion.json`` reports the largest difference
(``surface_vs_exact_max_abs``) with the surfaces' leave-one-out errors.

What is not per texel. glTF has no texture for ``KHR_materials_ior`` (a scalar ``ior``), so every
target writes one index for dielectric maps: the median n of the converged texels (a conductor's n
and k are textures of the MaterialX graph); the error that makes is in the
conversion error of each texel (which compares against the texel's own fit). Texels whose status is
not ``converged`` (their parameters are NaN or unusable) take the median parameters of the converged
texels, a neutral fallback, and are counted.

The conversion error. For each texel of the subsample: the same measures as the single-material
report (:func:`.conversion.log_rms`, the fits' log metric, and the radiance error of
:func:`.verdict.judge` against the scene's ``[tolerance] conversion``) of the material as the textures
hold it (after their 8-bit quantisation, decoded as a renderer decodes them) against the texel's
fitted BRDF, over the scene's directions (:func:`.conversion.conversion_grid`). ``conversion.json``
holds their median, 95th percentile and maximum and the fraction of texels over the tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit.export._scene import Scene
from brdf_fit.io import srgb8

__all__ = ["MAP_TARGETS", "Texels", "check_line", "is_maps_manifest", "read_texels", "summary_text"]

#: The export targets that take maps.
MAP_TARGETS = ("gltf", "materialx", "usd")
#: Texels whose conversion error is reported, at most.
CHECK_TEXELS = 200
CONVERGED = 0  # the status code of a converged texel (STATUS_LEGEND[0])


def is_maps_manifest(doc: Any) -> bool:
    """Whether the JSON ``doc`` is a ``maps.json`` of :func:`brdf_fit.fit_maps` (by its content)."""
    return (
        isinstance(doc, dict)
        and isinstance(doc.get("maps"), dict)
        and "status_legend" in doc
        and "parameter_names" in doc
    )


@dataclass(frozen=True)
class Texels:
    """The maps' parameters per texel, RGB (a one-channel capture's grey replicated), with the
    non-converged texels replaced by the converged texels' medians (``fallback``)."""

    folder: Path
    manifest: dict
    m: np.ndarray  # (H, W)
    n: np.ndarray  # (H, W)
    kd: np.ndarray  # (H, W, 3)
    ks: np.ndarray  # (H, W, 3)
    k: np.ndarray | None  # (H, W), a conductor's extinction coefficient
    fresnel: str
    converged: np.ndarray  # (H, W) bool
    fallback: dict[str, Any]

    @property
    def shape(self) -> tuple[int, int]:
        return self.m.shape

    def model(self, y: int, x: int):
        """The texel's fitted :class:`brdf_fit.CookTorrance` (grey as one channel)."""
        from brdf_fit.physics import CookTorrance

        one = len(self.manifest["channels"]) == 1
        kd, ks = (self.kd[y, x, :1], self.ks[y, x, :1]) if one else (self.kd[y, x], self.ks[y, x])
        return CookTorrance(
            m=float(self.m[y, x]),
            kd=[float(v) for v in kd],
            ks=[float(v) for v in ks],
            n=float(self.n[y, x]),
            fresnel=self.fresnel,
            k=0.0 if self.k is None else float(self.k[y, x]),
        )


def _manifest_path(maps: str | Path) -> Path:
    path = Path(maps)
    return path / "maps.json" if path.is_dir() else path


def read_texels(maps: str | Path) -> Texels:
    """Read the maps of ``maps`` (the folder of :func:`brdf_fit.fit_maps` or its ``maps.json``)."""
    from brdf_fit.io import read_json_object
    from brdf_fit.maps import MapsResult

    path = _manifest_path(maps)
    manifest = read_json_object(path, "a maps.json of brdf-fit fit-maps")
    if not is_maps_manifest(manifest):
        raise BRDFFitError(f"{path}: not a maps.json of brdf-fit fit-maps (no 'maps' and 'status_legend')")
    result = MapsResult(path.parent, manifest, 0.0)
    fresnel = str((manifest.get("options") or {}).get("fresnel", "exact"))

    def rgb(a: np.ndarray) -> np.ndarray:
        return np.repeat(a, 3, axis=-1) if a.shape[-1] == 1 else a[..., :3]

    m = result.read("m")[..., 0].astype(float)
    n = result.read("n")[..., 0].astype(float)
    kd, ks = rgb(result.read("kd").astype(float)), rgb(result.read("ks").astype(float))
    k = result.read("k")[..., 0].astype(float) if fresnel == "conductor" else None
    status = result.read("status")[..., 0]
    stack = [m[..., None], n[..., None], kd, ks] + ([] if k is None else [k[..., None]])
    converged = (status == CONVERGED) & np.all(np.isfinite(np.concatenate(stack, axis=-1)), axis=-1)
    converged &= m > 0
    if not np.any(converged):
        raise BRDFFitError(f"{path}: no texel converged; there is nothing to export")
    fallback: dict[str, Any] = {
        "m": float(np.median(m[converged])),
        "n": float(np.median(n[converged])),
        "kd": [float(v) for v in np.median(kd[converged], axis=0)],
        "ks": [float(v) for v in np.median(ks[converged], axis=0)],
    }
    if k is not None:
        fallback["k"] = float(np.median(k[converged]))
    bad = ~converged
    m, n = np.where(bad, fallback["m"], m), np.where(bad, fallback["n"], n)
    kd = np.where(bad[..., None], np.asarray(fallback["kd"]), kd)
    ks = np.where(bad[..., None], np.asarray(fallback["ks"]), ks)
    if k is not None:
        k = np.where(bad, fallback["k"], k)
    return Texels(path.parent, manifest, m, n, kd, ks, k, fresnel, converged, fallback)


# -- textures: 8-bit codes and what a renderer decodes from them


def linear_codes(x: np.ndarray) -> np.ndarray:
    """8-bit codes of linear values in [0, 1] (data textures: roughness, metallic, factors)."""
    return np.round(np.clip(x, 0.0, 1.0) * 255.0).astype(np.uint8)


#: 8-bit sRGB codes of linear colours in [0, 1] (colour textures).
srgb_codes = srgb8


def from_linear_codes(c: np.ndarray) -> np.ndarray:
    return np.asarray(c, float) / 255.0


def scaled_codes16(x: np.ndarray, scale: float) -> np.ndarray:
    """16-bit codes of ``x / scale`` in [0, 1] (data textures of values beyond 1, such as a
    conductor's n and k, which the document multiplies back by ``scale``)."""
    return np.round(np.clip(np.asarray(x, float) / scale, 0.0, 1.0) * 65535.0).astype(np.uint16)


def from_scaled_codes16(c: np.ndarray, scale: float) -> np.ndarray:
    return np.asarray(c, float) / 65535.0 * scale


def from_srgb_codes(c: np.ndarray) -> np.ndarray:
    from data_loaders._srgb import SRGB_8BIT

    return SRGB_8BIT[np.asarray(c, np.int64)]


@dataclass
class TextureSet:
    """What a target writes from the texels: ``images`` (``{file name: uint8 (H, W, C)}``), the
    per-texel ``decoded`` values as a renderer reads them back from the images (``{name: array}``),
    the scalars of the document (``constants``), how the converted values were obtained
    (``surface``, :func:`.maps_surface.convert_texels`), the ``clamped`` texel counts, and the
    ``brdf`` of one texel's decoded values (``brdf(wi, wo, {name: value})``, (N, 3) 1/sr) for the
    check."""

    images: dict[str, np.ndarray]
    decoded: dict[str, np.ndarray]
    constants: dict[str, Any]
    surface: dict[str, Any]
    clamped: dict[str, int]
    brdf: Callable[[np.ndarray, np.ndarray, dict[str, Any]], np.ndarray]
    notes: list[str]


def texel_plans(texels: Texels, idx: np.ndarray, scene: Scene) -> list:
    """The single-material :func:`.plan.plan` of each texel of flat (row-major) indices ``idx``."""
    from brdf_fit.export._plan import plan

    width = texels.shape[1]
    source = f"{texels.folder.name}/maps.json"
    return [plan(texels.model(*divmod(int(i), width)), scene, source=source) for i in idx]


def check_conversion(
    texels: Texels, ts: TextureSet, scene: Scene, *, samples: int = CHECK_TEXELS, seed: int = 0
) -> dict[str, Any]:
    """The conversion error per texel (module doc) on a random subsample of up to ``samples``
    converged texels, and the surface's difference from the exact conversion (``ts.surface``)."""
    from brdf_fit.export._conversion import conversion_grid, fitted_values_batch, judge, log_rms

    ys, xs = np.nonzero(texels.converged)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(ys), size=min(samples, len(ys)), replace=False)
    wi, wo = conversion_grid(scene)
    rms, radiance, over = [], [], 0
    for start in range(0, len(pick), 64):  # the fitted BRDFs of 64 texels at a time
        rows = pick[start : start + 64]
        targets = fitted_values_batch([texels.model(int(ys[i]), int(xs[i])) for i in rows], wi, wo)
        for i, target in zip(rows, targets, strict=True):
            y, x = int(ys[i]), int(xs[i])
            f = ts.brdf(wi, wo, {k: v[y, x] for k, v in ts.decoded.items()})
            rms.append(log_rms(f, target, wi[:, 2]))
            v = judge(f, target, wi, wo, scene)
            radiance.append(math.inf if v["value"] is None else v["value"])
            over += v["verdict"] == "over"

    def summary(values: list[float]) -> dict[str, float | None]:
        a = np.asarray(values, float)
        return {
            "median": _finite(np.median(a)),
            "p95": _finite(np.percentile(a, 95)),
            "max": _finite(np.max(a)),
        }

    return {
        "texels_checked": len(pick),
        "seed": seed,
        "surface_vs_exact_max_abs": ts.surface["held_out_max_abs"],
        "rms_log": summary(rms),
        "radiance_error": summary(radiance),
        "tolerance": scene.conversion_tolerance,
        "fraction_over_tolerance": over / len(pick),
    }


def check_line(check: dict[str, Any]) -> str:
    """The conversion check (:func:`check_conversion`) in one phrase, for a document's notes."""
    rms = check["rms_log"]
    return (
        f"conversion error over {check['texels_checked']} texels: rms_log median {rms['median']:.4g}, "
        f"max {rms['max']:.4g}"
    )


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def conversion_report(
    target: str, texels: Texels, ts: TextureSet, scene: Scene, *, check_texels: int, seed: int
) -> dict[str, Any]:
    """``conversion.json``'s content: the table, its check and the conversion error (module doc)."""
    height, width = texels.shape
    total = height * width
    return {
        "target": target,
        "maps": str(_manifest_path(texels.folder)),
        "size": {"width": width, "height": height},
        "scene": scene.to_dict(),
        "texels": total,
        "fallback": {
            "texels": int(total - np.sum(texels.converged)),
            "parameters": texels.fallback,
            "why": "texels whose status is not converged take the median parameters of the converged texels",
        },
        "constants": ts.constants,
        "surface": ts.surface,
        "clamped_texels": ts.clamped,
        "check": check_conversion(texels, ts, scene, samples=check_texels, seed=seed),
        "notes": ts.notes,
    }


def summary_text(report: dict[str, Any]) -> str:
    """A few lines about ``conversion.json`` for ``brdf-fit export``."""
    c = report["check"]
    size = report["size"]
    surface = report["surface"]
    if surface["method"] == "exact":
        how = f"  every distinct texel ({surface['texels_converted_exactly']}) converted exactly"
    else:
        held = ", ".join(
            f"{k} {'-' if v is None else format(v, '.3g')}" for k, v in surface["held_out_max_abs"].items()
        )
        loo = ", ".join(f"{k} {v:.3g}" for k, v in surface["leave_one_out_max_abs"].items())
        how = (
            f"  response surface over {surface['texels_converted_exactly'] - surface['held_out_texels']} "
            f"texels converted exactly; max |difference| from the exact conversion: {held} "
            f"({surface['held_out_texels']} texels held out), leave-one-out {loo}"
        )
    rms, rad = c["rms_log"], c["radiance_error"]

    def pct(v: float | None) -> str:
        return "inf" if v is None else f"{100.0 * v:.3g} %"

    lines = [
        f"maps of {size['width']} x {size['height']} texels to {report['target']}; "
        f"{report['fallback']['texels']} texels not converged given the median parameters",
        how,
        f"  conversion error over {c['texels_checked']} texels: rms_log median {rms['median']:.4g}, "
        f"p95 {rms['p95']:.4g}, max {rms['max']:.4g}; radiance error median {pct(rad['median'])}, "
        f"p95 {pct(rad['p95'])}, max {pct(rad['max'])}",
        f"  {100.0 * c['fraction_over_tolerance']:.3g} % of them over the tolerance "
        f"{100.0 * c['tolerance']:.3g} % of the peak radiance",
    ]
    return "\n".join(lines) + "\n"
