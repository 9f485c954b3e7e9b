"""The tiles of :func:`brdf_fit.fit_maps` on a ``dask.distributed`` cluster.

One task per unfinished tile: the worker reads the tile's rows of the capture itself (the
capture folder and the output folder must be on a file system every worker reaches), fits them
with :func:`brdf_fit.fit_batch` and writes the answers into the run's Zarr store
(:mod:`brdf_fit.maps._zarr_tiles`). A worker process keeps its compiled programs from one task to
the next (jit's cache lives in the process), so each worker compiles once. A task is idempotent (it
writes the same chunks whoever runs it), so a worker that dies loses no tile: the scheduler runs
its tasks again elsewhere, and a tile counts as done only once its ``done`` flag is written.

A Dask nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (its default
``distributed.nanny.pre-spawn-environ``), which makes glibc's malloc give memory back to the
system eagerly and also switches off its dynamic mmap threshold: every array above 128 KiB is then
mapped and unmapped anew, page faults included, and a fit runs about half as fast as in a plain
process (measured: 8,192 texels of 64 samples, 0.85 against 0.40 s). :func:`tile_task` sets the
thresholds back to the largest values glibc's dynamic adjustment reaches (:func:`array_malloc`).

References
----------
- Dask Development Team. *Dask.distributed* documentation (https://distributed.dask.org):
  ``Client.submit``, ``as_completed``, resilience ("Resilience": tasks of a lost worker are
  recomputed).
"""

from __future__ import annotations

from typing import Any

from brdf_fit._optional import require

__all__ = ["array_malloc", "run_tiles", "tile_task"]

#: glibc's ``mallopt`` parameters (malloc.h), and the largest mmap threshold its dynamic
#: adjustment reaches on a 64-bit system (``DEFAULT_MMAP_THRESHOLD_MAX``), with the trim threshold
#: it then sets, twice that.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 32 * 2**20
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD


def array_malloc() -> bool:
    """Where the process was started with ``MALLOC_TRIM_THRESHOLD_`` set (a Dask nanny's worker;
    module docstring) and its C library is glibc: set malloc's mmap and trim thresholds to
    :data:`MMAP_THRESHOLD` and :data:`TRIM_THRESHOLD`, so that the arrays of a fit are reused
    rather than mapped anew. Returns whether it changed them (idempotent; a no-op elsewhere).

    glibc's ``mallopt`` (``man 3 mallopt``): setting either threshold by environment or call fixes
    both, where by default they follow the largest block freed so far.
    """
    import ctypes
    import os
    import platform

    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        ok = libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
        return libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and ok
    except (OSError, AttributeError):  # no mallopt in this C library: leave malloc as it is
        return False


def tile_task(
    capture_folder: str, y0: int, y1: int, opts: Any, store: Any, p: int, jax_setup: dict
) -> tuple[int, int]:
    """On a worker: fit rows ``y0:y1`` of the capture and write them into ``store``, in the
    client's precision; ``jax_setup`` (:func:`_jax_setup`) is applied first."""
    import jax

    array_malloc()
    jax.config.update("jax_enable_x64", jax_setup["x64"])
    cache = jax_setup.get("cache_dir")
    if cache and not jax.config.jax_compilation_cache_dir:
        # the client's persistent compilation cache, where the worker has none: on one machine,
        # programs the client (or another worker) compiled are loaded instead of compiled again
        jax.config.update("jax_compilation_cache_dir", cache)
    from brdf_fit.maps._tile_fit import fit_tile

    cap = _capture(capture_folder)
    values, valid = cap.read_rows(y0, y1)
    store.write(y0, y1, fit_tile(cap, values, valid, opts, p))
    return y0, y1


_CAPTURES: dict[str, Any] = {}


def _capture(folder: str):
    """The capture, read once per worker process (its table and image headers)."""
    from data_loaders import read_capture

    if folder not in _CAPTURES:
        _CAPTURES[folder] = read_capture(folder)
    return _CAPTURES[folder]


def run_tiles(scheduler: Any, cap, bounds, done: set, opts, store, p: int, on_tile) -> int:
    """Run the unfinished tiles on the cluster at ``scheduler`` (an address, or a
    ``distributed.Client``); ``on_tile(y0, y1)`` as each finishes. Returns the tiles run."""
    import uuid

    import jax

    distributed = require("distributed", "fit_maps on a Dask cluster (scheduler=...)")
    client = scheduler if isinstance(scheduler, distributed.Client) else distributed.Client(scheduler)
    try:
        todo = [(y0, y1) for y0, y1 in bounds if (y0, y1) not in done]
        folder = str(cap.folder.resolve())
        run = uuid.uuid4().hex[:12]
        setup = {"x64": bool(jax.config.jax_enable_x64), "cache_dir": jax.config.jax_compilation_cache_dir}
        futures = [
            client.submit(tile_task, folder, y0, y1, opts, store, p, setup, key=f"fit-maps-{run}-{y0}-{y1}")
            for y0, y1 in todo
        ]
        for fut in distributed.as_completed(futures):
            y0, y1 = fut.result()
            on_tile(y0, y1)
        return len(todo)
    finally:
        if client is not scheduler:
            client.close()
