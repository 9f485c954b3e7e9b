"""``fit_maps``: every texel of a captured texture fitted, a tile of rows at a time, into maps.

The capture (:func:`data_loaders.read_capture`) is read in bands of rows (a background thread
reads the next band while the current one is fitted); each band's texels are one
:func:`brdf_fit.fit_batch` (their K direction pairs are shared, so the batch engine's lockstep
applies), whose answers are kept as a tile file (:mod:`brdf_fit.maps._tiles`): a killed run goes
on from its finished tiles. When every tile is done, the maps are written from the tiles a band
at a time (:mod:`brdf_fit.maps._write`), then ``maps.json``, whose presence marks a finished run.
Memory: about one tile's values, mask and fit (``tile_texels`` texels x K images x C channels),
twice over while the next band is read; never the whole texture.

A texel with no more valid values (``Capture.read_rows``' mask) than parameters is not fitted:
status ``too_few_values``, NaN parameters.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit._progress import progress_bar
from brdf_fit.fitting import FitOptions
from brdf_fit.io import check_outputs_free, file_sha256, write_json
from brdf_fit.maps._tile_fit import fit_tile
from brdf_fit.maps._tiles import STATUS_LEGEND, TileStore, tile_rows_for
from brdf_fit.maps._write import ExrBands, Preview, grey_codes, preview_stride, srgb_codes, status_codes

__all__ = ["DEFAULT_TILE_TEXELS", "MANIFEST", "MapsResult", "fit_maps"]

#: Texels per tile (rows of the texture, whole): the size at which fit_batch's per-texel lockstep
#: has reached its rate (16,384 texels of 64 images is about 40 MB of values and mask).
DEFAULT_TILE_TEXELS = 16384
#: The manifest's name in the output folder.
MANIFEST = "maps.json"
MANIFEST_SCHEMA = 1


@dataclass(frozen=True)
class MapsResult:
    """What :func:`fit_maps` wrote: the folder, the manifest (as written to ``maps.json``) and
    the counts of its summary."""

    folder: Path
    manifest: dict
    wall_time: float

    @property
    def summary(self) -> dict:
        return self.manifest["summary"]

    def path(self, name: str) -> Path:
        """The file of map ``name`` (a key of ``manifest["maps"]``: ``"m"``, ``"kd"``, ...)."""
        try:
            return self.folder / self.manifest["maps"][name]
        except KeyError:
            raise BRDFFitError(f"no map {name!r}; the maps are {', '.join(self.manifest['maps'])}") from None

    def read(self, name: str) -> np.ndarray:
        """Map ``name`` as float32 (height, width, C)."""
        from brdf_fit.lighting import read_image

        return read_image(self.path(name))

    def __str__(self) -> str:
        return summary_text(self.manifest)


def fit_maps(
    capture: Any,
    out: str | os.PathLike,
    *,
    options: FitOptions | None = None,
    tile_texels: int = DEFAULT_TILE_TEXELS,
    progress: bool = False,
    force: bool = False,
    scheduler: Any = None,
    **fields: Any,
) -> MapsResult:
    """Fit every texel of ``capture`` and write its maps into the folder ``out``.

    Parameters
    ----------
    capture : data_loaders.Capture or path
        A capture (``docs/formats.md``, "Captures of a texture") or its folder.
    out : path
        The output folder: float OpenEXR maps (``m``, ``n``, ``kd``, ``ks`` and ``k`` for a
        conductor, their standard errors ``*_stderr``, ``log_rms`` and ``status``), 8-bit PNG
        previews, ``maps.json`` (the manifest: each map's file by name, the status legend, the
        options and the summary) and ``tiles/`` (the finished tiles, kept for a resumed run).
    options, **fields
        How each texel is fitted, as for :func:`brdf_fit.fit_batch`.
    tile_texels : int
        Texels per tile, about (whole rows).
    progress : bool
        A progress bar over the texels (stderr).
    force : bool
        Replace maps already in ``out``, and discard tiles of another run there. Without it a
        run that finds finished maps refuses, and one that finds tiles of the same capture and
        options goes on from them.
    scheduler : str or distributed.Client, optional
        Fit the tiles on this ``dask.distributed`` cluster (its scheduler's address, or a
        client) instead of in this process (:mod:`brdf_fit.maps._dask`; the ``dask`` extra):
        the tiles go into the Zarr store ``out/tiles.zarr``, and ``capture`` and ``out`` must be
        on a file system every worker reaches. The maps are those of the in-process run.

    Returns
    -------
    MapsResult
    """
    from data_loaders import Capture, read_capture

    t0 = time.perf_counter()
    cap = capture if isinstance(capture, Capture) else read_capture(capture)
    opts = FitOptions.resolve(options, "fit_maps", **fields)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BRDFFitError(f"fit_maps: {out} exists and is not a folder")
    if (out / MANIFEST).exists() and not force:
        raise BRDFFitError(
            f"fit_maps: {out} already holds maps ({MANIFEST}); give force=True (--force) to replace them"
        )
    if int(tile_texels) < 1:
        raise BRDFFitError(f"fit_maps: tile_texels = {tile_texels!r}; expected a positive integer")
    rows = tile_rows_for(cap.width, tile_texels)
    fingerprint = {
        "capture_table_sha256": file_sha256(cap.table),
        "images": cap.n_images,
        "size": [cap.width, cap.height],
        "channels": list(cap.channels),
        "tile_rows": rows,
        "options": repr(opts),
    }
    names = _parameter_names(opts, cap.channels)
    if scheduler is None:
        store: Any = TileStore(out / "tiles", fingerprint)
        record = store.folder / "run.json"
    else:
        from brdf_fit.maps._zarr_tiles import ZarrTiles

        store = ZarrTiles(out / "tiles.zarr", fingerprint, cap.height, cap.width, rows, len(names))
        record = store.folder / "zarr.json"
    if not force and not record.is_file():
        # a new run: files of these names in ``out`` are not ours to replace (a resumed run's are)
        files, previews = _outputs(names, cap.channels)
        check_outputs_free(out, [f for f, *_ in (*files.values(), *previews.values())])
    done_before = store.open(force=force)
    bounds = [(y0, min(cap.height, y0 + rows)) for y0 in range(0, cap.height, rows)]
    done = store.finished()
    bar = progress_bar(progress, total=cap.width * cap.height, desc="fit-maps", unit="texel")
    bar.update(sum((y1 - y0) * cap.width for y0, y1 in bounds if (y0, y1) in done))
    fitted = 0
    t_fit = time.perf_counter()
    try:
        if scheduler is None:
            for y0, y1, values, valid in _prefetch(_bands_to_fit(cap, rows, done)):
                store.write(y0, y1, fit_tile(cap, values, valid, opts, len(names)))
                fitted += (y1 - y0) * cap.width
                bar.update((y1 - y0) * cap.width)
        else:
            from brdf_fit.maps._dask import run_tiles

            def on_tile(y0: int, y1: int) -> None:
                nonlocal fitted
                fitted += (y1 - y0) * cap.width
                bar.update((y1 - y0) * cap.width)

            run_tiles(scheduler, cap, bounds, done, opts, store, len(names), on_tile)
            done = store.finished()
            if len(done) != len(bounds):  # the cluster returned without error: a bug if so
                raise BRDFFitError(f"fit_maps: {len(bounds) - len(done)} tiles not written by the cluster")
    finally:
        bar.close()
    fit_time = time.perf_counter() - t_fit
    manifest = _write_maps(cap, out, store, bounds, names, opts)
    manifest["summary"].update(
        tiles=len(bounds),
        tiles_resumed=done_before,
        texels_fitted_now=fitted,
        fit_seconds=round(fit_time, 3),
        texels_per_second=round(fitted / fit_time, 1) if fitted and fit_time > 0 else None,
    )
    write_json(out / MANIFEST, manifest, force=True)
    return MapsResult(folder=out, manifest=manifest, wall_time=time.perf_counter() - t0)


def _parameter_names(opts: FitOptions, channels: tuple[str, ...]) -> list[str]:
    from brdf_fit.fitting import parameter_names

    return parameter_names(len(channels), list(channels), opts.fresnel)


def _bands_to_fit(cap, rows: int, done: set) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """The capture's bands whose tiles are not finished. (A PNG is one zlib stream: its finished
    bands are decoded on the way past; an EXR or TIFF band is read only when it is needed.)"""
    if all(kind == "exr" or kind.startswith("tiff") for kind in cap.kinds):
        for y0 in range(0, cap.height, rows):
            y1 = min(cap.height, y0 + rows)
            if (y0, y1) not in done:
                yield (y0, y1, *cap.read_rows(y0, y1))
        return
    for y0, y1, values, valid in cap.bands(rows):
        if (y0, y1) not in done:
            yield y0, y1, values, valid


def _prefetch(items: Iterator, depth: int = 1) -> Iterator:
    """``items`` produced by a background thread up to ``depth`` ahead (reading and decoding
    overlap the fit, which releases the GIL); its errors are raised here.

    The thread starts an item only while fewer than ``depth`` wait unconsumed, so the item in
    use and ``depth`` read ahead are all that is alive (a bounded queue alone lets the thread
    hold one more, finished while it waits for a free slot): a slot is taken when an item is
    started and given back when the consumer asks for the item after it."""
    q: queue.Queue = queue.Queue()
    slots = threading.Semaphore(depth + 1)
    stop = threading.Event()
    end = object()

    def produce() -> None:
        try:
            it = iter(items)
            while True:
                while not slots.acquire(timeout=0.1):
                    if stop.is_set():
                        return
                if stop.is_set():
                    return
                item = next(it, end)
                q.put((item, None))
                if item is end:
                    return
        except BaseException as e:  # handed to the consumer
            q.put((end, e))

    thread = threading.Thread(target=produce, name="fit-maps-reader", daemon=True)
    thread.start()
    try:
        while True:
            item, error = q.get()
            if item is end:
                if error is not None:
                    raise error
                return
            yield item
            del item  # the consumer is done with it: free before the next is read
            slots.release()
    finally:
        stop.set()
        thread.join(timeout=5)


def _groups(names: list[str], channels: tuple[str, ...]) -> dict[str, tuple[list[int], tuple[str, ...]]]:
    """Map name -> (columns of theta, EXR channel names): one map per parameter, a colour map for
    kd and ks (``kd[R]``, ``kd[G]``, ``kd[B]`` -> ``kd`` with channels R, G, B)."""
    out: dict[str, tuple[list[int], tuple[str, ...]]] = {}
    for i, name in enumerate(names):
        base = name.split("[", 1)[0]
        cols, _ = out.get(base, ([], ()))
        out[base] = ([*cols, i], ())
    for base, (cols, _) in out.items():
        out[base] = (cols, channels if len(cols) == len(channels) and len(cols) > 1 else ("Y",))
    return out


def _outputs(names: list[str], channels: tuple[str, ...]):
    """The maps ``{name: (file, EXR channels, rows of a tile)}`` and previews ``{name: (file,
    encoding)}`` of a fit of parameters ``names``."""
    maps = {}
    for base, (cols, chans) in _groups(names, channels).items():
        maps[base] = (f"{base}.exr", chans, lambda t, cols=cols: t["theta"][..., cols])
        maps[f"{base}_stderr"] = (f"{base}_stderr.exr", chans, lambda t, cols=cols: t["stderr"][..., cols])
    maps["log_rms"] = ("log_rms.exr", ("Y",), lambda t: t["log_rms"][..., None])
    maps["status"] = ("status.exr", ("Y",), lambda t: t["status"][..., None].astype(np.float32))
    previews = {
        "m": ("m.png", grey_codes(0.0, 1.0)),
        "n": ("n.png", grey_codes(1.0, 3.0)),
        "kd": ("kd.png", srgb_codes),
        "ks": ("ks.png", srgb_codes),
        "status": ("status.png", status_codes),
    }
    return maps, previews


def _write_maps(cap, out: Path, store: TileStore, bounds, names, opts: FitOptions) -> dict:
    """The maps, previews and summary from the tiles, a tile at a time; the manifest's content."""
    files, previews = _outputs(names, cap.channels)
    stride = preview_stride(cap.width, cap.height)
    writers = {k: ExrBands(out / f, cap.width, cap.height, ch) for k, (f, ch, _) in files.items()}
    shots = {k: Preview(out / f, stride, enc) for k, (f, enc) in previews.items()}
    tally = _Tally(names)
    try:
        for y0, y1 in bounds:
            tile = store.read(y0, y1)
            for k, (_, _, rows_of) in files.items():
                writers[k].write(rows_of(tile))
            for k, shot in shots.items():
                shot.add(y0, files[k][2](tile))
            tally.add(y0, tile)
        for wr in writers.values():
            wr.close()
    except BaseException:
        for wr in writers.values():
            if wr.rows != wr.height:
                wr.abort()
        raise
    for shot in shots.values():
        shot.write(force=True)
    return {
        "schema_version": MANIFEST_SCHEMA,
        "model": "cook-torrance",
        "capture": str(cap.folder),
        "size": {"width": cap.width, "height": cap.height},
        "channels": list(cap.channels),
        "parameter_names": names,
        "maps": {k: f for k, (f, _, _) in files.items()},
        "previews": {k: f for k, (f, _) in previews.items()},
        "status_legend": {str(i): s for i, s in enumerate(STATUS_LEGEND)},
        "options": {"loss": opts.loss, "fresnel": opts.fresnel, "solver": opts.solver, "repr": repr(opts)},
        "summary": tally.summary(cap),
    }


class _Tally:
    """Counts per status, texels at a bound, the box of the texels that did not converge, and
    the medians of the converged texels' parameters (from a sample of up to 100,000)."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        self.counts = np.zeros(len(STATUS_LEGEND), np.int64)
        self.at_bound = 0
        self.box: list[int] | None = None  # x0, y0, x1, y1 of the texels not converged
        self.first_bad: list[list[int]] = []
        self.sample: list[np.ndarray] = []
        self.n_sampled = 0

    def add(self, y0: int, tile: dict) -> None:
        st = tile["status"]
        self.counts += np.bincount(st.reshape(-1), minlength=len(STATUS_LEGEND))[: len(STATUS_LEGEND)]
        self.at_bound += int(np.sum(tile["at_bound"] & (st == 0)))
        ys, xs = np.nonzero(st != 0)
        if ys.size:
            box = [int(xs.min()), int(ys.min()) + y0, int(xs.max()), int(ys.max()) + y0]
            if self.box is not None:
                lo, hi = np.minimum(self.box[:2], box[:2]), np.maximum(self.box[2:], box[2:])
                box = [*lo.tolist(), *hi.tolist()]
            self.box = box
            for yy, xx in zip(ys[: 5 - len(self.first_bad)], xs[: 5 - len(self.first_bad)], strict=True):
                self.first_bad.append([int(xx), int(yy) + y0])
        good = tile["theta"][st == 0]
        if self.n_sampled < 100_000 and good.size:
            self.sample.append(good[: 100_000 - self.n_sampled])
            self.n_sampled += self.sample[-1].shape[0]

    def summary(self, cap) -> dict:
        total = int(self.counts.sum())
        medians = {}
        if self.sample:
            med = np.median(np.concatenate(self.sample), axis=0)
            medians = {n: float(v) for n, v in zip(self.names, med, strict=True)}
        return {
            "texels": total,
            "counts": {s: int(n) for s, n in zip(STATUS_LEGEND, self.counts, strict=True)},
            "converged_fraction": float(self.counts[0] / total) if total else 0.0,
            "converged_at_a_bound": self.at_bound,
            "not_converged_box": None
            if self.box is None
            else dict(zip(("x0", "y0", "x1", "y1"), self.box, strict=True)),
            "first_not_converged": self.first_bad,
            "median_of_converged": medians,
        }


def summary_text(manifest: dict) -> str:
    """The summary of a manifest as a few lines for humans."""
    s = manifest["summary"]
    size = manifest["size"]
    counts = ", ".join(f"{n} {k}" for k, n in s["counts"].items() if n)
    lines = [
        f"maps of {size['width']} x {size['height']} texels: {counts}",
        f"  converged {100 * s['converged_fraction']:.2f} %, of them {s['converged_at_a_bound']} with kd "
        "or ks held at the bound 0",
    ]
    if s["not_converged_box"]:
        b = s["not_converged_box"]
        first = ", ".join(f"({x}, {y})" for x, y in s["first_not_converged"])
        box = f"x {b['x0']}-{b['x1']}, y {b['y0']}-{b['y1']}"
        lines.append(f"  not converged within {box}; first at (x, y) {first}")
    if s["median_of_converged"]:
        med = ", ".join(f"{k} {v:.4g}" for k, v in s["median_of_converged"].items())
        lines.append(f"  medians of the converged texels: {med}")
    if s.get("texels_per_second"):
        rate = f"{s['texels_fitted_now']} texels fitted in {s['fit_seconds']:.2f} s"
        rate += f" ({s['texels_per_second']:.0f}/s)"
        resumed = s["tiles_resumed"] and f"; {s['tiles_resumed']} of {s['tiles']} tiles from an earlier run"
        lines.append(f"  {rate}{resumed or ''}")
    return "\n".join(lines)
