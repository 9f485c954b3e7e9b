"""XLA compiler options of brdf-fit's programs, and ``jit`` with them.

XLA's CPU backend (jaxlib 0.10) emits each fusion of a program through MLIR, with a context and
its rewrite patterns per fusion; for the fit's programs, which have hundreds of small fusions,
that is most of the compile time. With ``xla_cpu_use_fusion_emitters`` off it emits them through
its older LLVM IR emitters instead (measured on one machine, medians of three fresh processes:
the engine program of one Cornell RGB table compiles in 5.8 instead of 10.6 s and runs in 24
instead of 19.5 ms; the first ``fit_batch`` of 16,384 texels takes 12-13 instead of 21-23 s and its
warm runs are no slower). The fit's answers are the same to the last digit printed (17
significant), and the tests hold both. A program that runs many times on large arrays can do
better with the emitters; :data:`PROGRAM_OPTIONS` is for those that run few times per compilation
or whose run time is not their cost.
"""

from __future__ import annotations

from typing import Any

import jax

__all__ = ["PROGRAM_OPTIONS", "JitWithFallback", "compile_lowered", "jit"]

#: Compiler options of the fit's programs (module docstring).
PROGRAM_OPTIONS: dict[str, Any] = {"xla_cpu_use_fusion_emitters": False}


class JitWithFallback:
    """``jax.jit(fn, compiler_options=..., **jit_kwargs)``, falling back to plain
    ``jax.jit(fn, **jit_kwargs)`` when this jaxlib does not know an option (it says so at the
    first compilation), and inside other transformations (jax accepts compiler options on
    top-level calls only). ``jit_kwargs``: ``static_argnums``, ``static_argnames`` and the like."""

    def __init__(self, fn: Any, options: dict[str, Any], **jit_kwargs: Any):
        self.fn = fn  # the traceable function, for callers that jit it inside their own code
        self.options = dict(options)
        self._plain = jax.jit(fn, **jit_kwargs)
        try:
            self._fn = jax.jit(fn, compiler_options=self.options, **jit_kwargs)
        except TypeError:  # a jax without compiler_options
            self._fn = self._plain
        self._checked = self._fn is self._plain

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((args, kwargs))):
            return self._plain(*args, **kwargs)
        if self._checked:
            return self._fn(*args, **kwargs)
        try:
            out = self._fn(*args, **kwargs)
        except Exception:  # an unknown option; any other error is raised again by the plain jit
            self._fn = self._plain
            out = self._fn(*args, **kwargs)
        self._checked = True
        return out

    def lower(self, *args: Any, **kwargs: Any) -> Any:
        """The lowering of the jitted function (``jax.jit(...).lower``), with the options."""
        return self._fn.lower(*args, **kwargs)


def jit(fn: Any = None, *, options: dict[str, Any] | None = None, **jit_kwargs: Any) -> Any:
    """``fn`` jitted with :data:`PROGRAM_OPTIONS` (or ``options``) where this jaxlib knows them;
    ``jit_kwargs`` go to ``jax.jit``. Without ``fn``, a decorator (``@jit(static_argnums=0)``)."""
    opts = PROGRAM_OPTIONS if options is None else options
    if fn is None:
        return lambda f: JitWithFallback(f, opts, **jit_kwargs)
    return JitWithFallback(fn, opts, **jit_kwargs)


def compile_lowered(lowered: Any, options: dict[str, Any] | None = None) -> Any:
    """``lowered.compile()`` (a ``jax.jit(...).lower(...)``) with :data:`PROGRAM_OPTIONS` (or
    ``options``), or without them where this jaxlib does not know one, as :class:`JitWithFallback`."""
    try:
        return lowered.compile(compiler_options=PROGRAM_OPTIONS if options is None else options)
    except Exception:  # an unknown option; any other error is raised again without them
        return lowered.compile()
