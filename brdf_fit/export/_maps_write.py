"""The writer of the exports that take maps: each target's textures, document and
``conversion.json`` (the conversion itself: :mod:`.maps`; the targets: :mod:`.maps_gltf`,
:mod:`.maps_materialx`, :mod:`.maps_usd`)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from brdf_fit._errors import BRDFFitError
from brdf_fit.export._maps import (
    CHECK_TEXELS,
    MAP_TARGETS,
    Texels,
    TextureSet,
    conversion_report,
    read_texels,
)
from brdf_fit.export._maps_surface import HELD_OUT_TEXELS, SURFACE_TEXELS
from brdf_fit.export._scene import Scene, load_scene
from brdf_fit.io import atomic_write_bytes, atomic_write_text, check_outputs_free, encode_png

__all__ = ["planned_files", "write_map_export"]


def _target(target: str):
    if target == "gltf":
        from brdf_fit.export import _maps_gltf as mod
    elif target == "materialx":
        from brdf_fit.export import _maps_materialx as mod
    else:
        from brdf_fit.export import _maps_usd as mod
    return mod


def _build(
    target: str, texels: Texels, scene: Scene, surface: dict[str, int]
) -> tuple[TextureSet, Callable[..., dict[str, Any]]]:
    mod = _target(target)
    return mod.texture_set(texels, scene, **surface), mod.documents


def planned_files(target: str, *, conductor: bool = False) -> list[str]:
    """The names ``target`` writes into ``out_dir`` (textures, document, conversion.json) for
    dielectric maps or a ``conductor``'s."""
    return [*_target(target).files(conductor), "conversion.json"]


def write_map_export(
    maps_folder: str | Path,
    target: str,
    out_dir: str | Path,
    *,
    scene: Scene | str | Path | None = None,
    force: bool = False,
    check_texels: int = CHECK_TEXELS,
    surface_texels: int = SURFACE_TEXELS,
    held_out_texels: int = HELD_OUT_TEXELS,
    seed: int = 0,
) -> list[Path]:
    """Write the ``target`` material of the maps in ``maps_folder`` into ``out_dir`` (module doc).

    Parameters
    ----------
    maps_folder : path
        The folder :func:`brdf_fit.fit_maps` wrote, or its ``maps.json``.
    target : {"gltf", "materialx", "usd"}
        The export (:data:`MAP_TARGETS`).
    out_dir : path
        Where the textures, the document and ``conversion.json`` go (created if missing).
    scene : Scene or path, optional
        The scene the conversion is judged over (:mod:`.scene`); the defaults where omitted.
    force : bool
        Replace files already in ``out_dir``; without it nothing is written if any exists.
    check_texels : int
        Texels of the random subsample on which the conversion error is measured.
    surface_texels : int
        Maps of at most this many distinct texels are converted texel by texel; larger ones from
        a response surface fitted to the exact conversion of this many texels
        (:mod:`.maps_surface`; each costs a tenth of a second for glTF, about a second for
        MaterialX and USD).
    held_out_texels : int
        Texels more, not among those, converted exactly to check the surface.
    seed : int
        The random seed of the subsamples.

    Returns
    -------
    list of Path
        The files written, ``conversion.json`` last.
    """
    if target not in MAP_TARGETS:
        raise BRDFFitError(
            f"export target {target!r} does not take maps (a maps.json); the targets that do are "
            f"{', '.join(MAP_TARGETS)}"
        )
    if target in ("materialx", "usd"):
        from brdf_fit.export import _materialx, _usd

        (_materialx if target == "materialx" else _usd).check_available()  # before any work
    out = Path(out_dir)
    texels = read_texels(maps_folder)
    names = planned_files(target, conductor=texels.fresnel == "conductor")
    check_outputs_free(out, names, force=force)
    for name in names:  # a folder in a file's place is refused whatever force says
        from brdf_fit.io import check_writable

        check_writable(out / name, force=True)
    if scene is None:
        scene = Scene()
    elif not isinstance(scene, Scene):
        scene = load_scene(scene)
    surface = {"samples": surface_texels, "held_out": held_out_texels, "seed": seed}
    ts, documents = _build(target, texels, scene, surface)
    report = conversion_report(target, texels, ts, scene, check_texels=check_texels, seed=seed)
    written = [
        atomic_write_bytes(out / name, encode_png(image), force=force) for name, image in ts.images.items()
    ]
    for name, text in documents(texels, ts, report).items():
        data = text if isinstance(text, bytes) else text.encode("utf-8")
        written.append(atomic_write_bytes(out / name, data, force=force))
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    written.append(atomic_write_text(out / "conversion.json", text, force=force))
    return written
