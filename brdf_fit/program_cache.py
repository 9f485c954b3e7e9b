"""A disk cache of traced programs (``jax.export``), so that a new process skips tracing too.

JAX's persistent compilation cache (``jax_compilation_cache_dir``) keeps compiled executables,
but every new process still traces the Python code to a program before it can look the executable
up -- for the optimistix solver that is most of the start-up time of ``brdf-fit fit``. This module
stores the traced program itself (``jax.export.Exported.serialize``) under a key made of the
function's name, its static configuration, the argument shapes and dtypes, the versions of jax
and brdf-fit and a digest of brdf-fit's own source files (so that an edited or upgraded checkout
never runs a program traced from other code); a later process deserialises it and calls it, and
the compilation cache supplies the executable. Off unless :func:`enable` is called (the CLI
does); the library then uses plain jit. Any failure to export or read an entry falls back to
plain jit, silently.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

__all__ = ["call", "enable", "enabled"]

_DIR: Path | None = None
_LOADED: dict[str, Callable[..., Any]] = {}


def enable(folder: str | os.PathLike | None) -> None:
    """Store exported programs in ``folder`` (None switches the cache off)."""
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


def _key(name: str, static: str, leaves: list[Any]) -> str:
    from ._version import __version__

    avals = ";".join(f"{tuple(x.shape)}:{x.dtype}" for x in leaves)
    text = "|".join(
        [name, static, avals, jax.__version__, __version__, source_digest(), jax.default_backend()]
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def call(name: str, static: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` through the exported-program cache; ``static`` must describe everything that
    ``fn`` closes over (it is part of the key). ``args`` may be pytrees of arrays."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    if _DIR is None:
        return fn(*args)
    leaves = [x if isinstance(x, jax.Array) else jax.device_put(np.asarray(x)) for x in leaves]
    key = _key(name, static + str(treedef), leaves)
    runner = _LOADED.get(key)
    if runner is not None:
        return runner(*leaves)
    runner = _load_or_export(key, fn, treedef, leaves)
    try:
        out = runner(*leaves)
    except Exception:
        # A cached program that deserialised but does not run (a damaged file that still parsed):
        # drop it and run the function itself; the next process exports it anew.
        (_DIR / f"{key}.jaxexport").unlink(missing_ok=True)
        runner = jax.jit(_flat(fn, treedef))
        out = runner(*leaves)
    _LOADED[key] = runner
    return out


def _flat(fn: Callable[..., Any], treedef: Any) -> Callable[..., Any]:
    """``fn`` of the flattened leaves (what export and the compiled programs take)."""

    def flat(*xs: Any) -> Any:
        return fn(*jax.tree_util.tree_unflatten(treedef, xs))

    return flat


def _load_or_export(key: str, fn: Callable[..., Any], treedef: Any, leaves: list[Any]) -> Callable[..., Any]:
    from jax import export

    path = _DIR / f"{key}.jaxexport"
    flat = _flat(fn, treedef)

    try:
        exp = export.deserialize(bytearray(path.read_bytes()))
        return jax.jit(exp.call)
    except Exception:
        # No file yet, a stale or damaged one (truncated files raise struct.error, flipped bytes
        # anything), or no flatbuffers (needed to deserialise): trace anew.
        pass
    try:
        exp = export.export(jax.jit(flat))(*[jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves])
        data = exp.serialize()
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
        return jax.jit(exp.call)
    except Exception:  # export is an optimisation; plain jit always works
        return jax.jit(flat)
