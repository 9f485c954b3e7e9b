"""A disk cache of compiled programs, so that a new process skips tracing, lowering and the
compilation cache's lookup.

JAX's persistent compilation cache (``jax_compilation_cache_dir``) keeps compiled executables,
but every new process still traces the Python code to a program and lowers it before it can look
the executable up -- for the fit's engine that is most of the start-up time of ``brdf-fit fit``
(and lowering a program that came from elsewhere loads SciPy's LAPACK on CPU, a quarter of a
second, whether or not the program uses it). This module stores the compiled executable itself
(``jax.experimental.serialize_executable``) under a key made of the function's name, its static
configuration, the argument shapes and dtypes, the versions of jax, jaxlib and brdf-fit, a digest
of brdf-fit's own source files (so that an edited or upgraded checkout never runs a program
compiled from other code), the devices, the host CPU's features (the code is compiled for
them) and the compiler options (:data:`brdf_fit._compiler.PROGRAM_OPTIONS`); a later process
loads it and calls it. Each file carries the SHA-256 of its payload, checked
before anything is loaded, so a truncated or damaged file is compiled anew rather than handed to
XLA. A program with custom calls (LAPACK on CPU) cannot be run from such a file; it is compiled as
plain jit compiles it, through JAX's compilation cache, which serves it to the next process. Off
unless :func:`enable` is called (the CLI does); the library then uses plain jit. Any failure to
store or read an entry falls back to plain jit, silently.
"""

from __future__ import annotations

import functools
import hashlib
import os
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from brdf_fit._compiler import PROGRAM_OPTIONS, compile_lowered, jit
from brdf_fit.io import atomic_write_bytes

__all__ = ["call", "enable", "enabled"]

_DIR: Path | None = None
#: The files: MAGIC, the SHA-256 of the payload, the payload (a zlib-compressed pickle of the
#: serialized executable).
MAGIC = b"brdf-fit compiled program 2\n"
SUFFIX = ".xla"
_LOADED: dict[str, Callable[..., Any]] = {}


def enable(folder: str | os.PathLike | None) -> None:
    """Store compiled programs in ``folder`` (None switches the cache off)."""
    global _DIR
    _DIR = None if folder is None else Path(folder)
    if _DIR is not None:
        _DIR.mkdir(parents=True, exist_ok=True)


def enabled() -> bool:
    return _DIR is not None


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 of the package's Python sources (paths and contents): part of every key."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _host() -> str:
    """What a compiled CPU program depends on beyond JAX's version: jaxlib, the devices and the
    CPU's features (``/proc/cpuinfo``'s flags where there is one, else the processor's name)."""
    import platform

    import jaxlib

    flags = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = next((line for line in f if line.startswith("flags")), flags)
    except OSError:
        pass
    devices = ",".join(f"{d.platform}:{d.device_kind}" for d in jax.devices())
    return "|".join([jaxlib.__version__, devices, hashlib.sha256(flags.encode()).hexdigest()])


def _key(name: str, static: str, leaves: list[Any]) -> str:
    from brdf_fit._version import __version__

    avals = ";".join(f"{tuple(x.shape)}:{x.dtype}" for x in leaves)
    text = "|".join(
        [name, static, avals, jax.__version__, __version__, source_digest(), _host(), repr(PROGRAM_OPTIONS)]
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def call(name: str, static: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` through the compiled-program cache; ``static`` must describe everything that
    ``fn`` closes over (it is part of the key). ``args`` may be pytrees of arrays."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    if _DIR is None:
        return fn(*args)
    leaves = [x if isinstance(x, jax.Array) else jax.device_put(np.asarray(x)) for x in leaves]
    key = _key(name, static + str(treedef), leaves)
    runner = _LOADED.get(key)
    if runner is not None:
        return runner(*leaves)
    runner = _load_or_compile(key, fn, treedef, leaves)
    try:
        out = jax.block_until_ready(runner(*leaves))  # errors of the run itself surface here
    except Exception:
        # A cached program that loaded but does not run: drop it and run the function itself;
        # the next process compiles it anew.
        (_DIR / f"{key}{SUFFIX}").unlink(missing_ok=True)
        runner = jax.jit(_flat(fn, treedef))
        out = runner(*leaves)
    _LOADED[key] = runner
    return out


def _flat(fn: Callable[..., Any], treedef: Any) -> Callable[..., Any]:
    """``fn`` of the flattened leaves (what the compiled programs take)."""

    def flat(*xs: Any) -> Any:
        return fn(*jax.tree_util.tree_unflatten(treedef, xs))

    return flat


def _load_or_compile(key: str, fn: Callable[..., Any], treedef: Any, leaves: list[Any]) -> Callable[..., Any]:
    import pickle

    from jax.experimental.serialize_executable import deserialize_and_load, serialize

    path = _DIR / f"{key}{SUFFIX}"
    flat = _flat(fn, treedef)
    try:
        data = path.read_bytes()
        head, digest, payload = (
            data[: len(MAGIC)],
            data[len(MAGIC) : len(MAGIC) + 32],
            data[len(MAGIC) + 32 :],
        )
        if head == MAGIC and hashlib.sha256(payload).digest() == digest:
            return deserialize_and_load(*pickle.loads(zlib.decompress(payload)))
    except Exception:
        # No file yet, or one that XLA could not load: compile anew. A damaged file never gets
        # here: its digest does not match.
        pass
    try:
        lowered = jax.jit(flat).lower(*leaves)
        if "custom_call" in lowered.as_text():
            # a program with custom calls (LAPACK on CPU) needs its handlers set up by lowering,
            # which a loaded executable skips: running one segfaults, so it is not stored here,
            # and JAX's compilation cache (when on) serves it to the next process instead
            return compile_lowered(lowered)
        # compiled anew, not taken from JAX's compilation cache: an executable that came from there
        # serialises without its kernels on XLA's CPU backend (jax 0.10: "Function ... not found"
        # when the loaded copy runs)
        before = jax.config.jax_enable_compilation_cache
        jax.config.update("jax_enable_compilation_cache", False)
        try:
            compiled = compile_lowered(lowered)
        finally:
            jax.config.update("jax_enable_compilation_cache", before)
        if "custom_call_target" in compiled.as_text():
            return compiled  # a custom call that lowering did not show: not stored either
        # compressed: an executable is 2-3 MB, a fifth of that zipped, unzipped in 10 ms
        payload = zlib.compress(pickle.dumps(serialize(compiled), protocol=pickle.HIGHEST_PROTOCOL), 6)
        atomic_write_bytes(path, MAGIC + hashlib.sha256(payload).digest() + payload, force=True)
        return compiled
    except Exception:  # the cache is an optimisation; jit always works
        return jit(flat)
