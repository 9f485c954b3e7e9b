"""Corner and trace plots of a posterior, drawn with matplotlib's Agg canvas (no display needed).

The figures are built on ``matplotlib.figure.Figure`` with ``FigureCanvasAgg`` directly, so they
never touch pyplot's global state or the user's backend; in a notebook they display as they are.
The corner plot is a small one written here (no ``corner`` package needed): 1-D histograms on the
diagonal with the 5/50/95% quantiles, 2-D histograms below it with the contours holding 39% and
86% of the samples (the 1- and 2-sigma regions of a 2-D Gaussian), and optionally the truth and a
Laplace approximation (its 39% and 86% ellipses) drawn over them.

References
----------
- Foreman-Mackey, D. 2016. "corner.py: Scatterplot matrices in Python". JOSS 1(2) (the layout
  and the 2-D sigma levels ``1 - exp(-k^2 / 2)``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._optional import require
from ..fileio import atomic_write_bytes

__all__ = ["corner_plot", "save_figure", "trace_plot"]

#: Fractions of the samples inside the 2-D contours (1 and 2 sigma of a 2-D Gaussian).
LEVELS = (1 - np.exp(-0.5), 1 - np.exp(-2.0))


def _figure(width: float, height: float):
    require("matplotlib", "the posterior's plots")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: str | os.PathLike, *, force: bool = False, dpi: int = 100) -> Path:
    """Write ``fig`` as PNG atomically; refuses to replace an existing file unless ``force``."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return atomic_write_bytes(path, buf.getvalue(), force=force)


def _levels_2d(h: np.ndarray) -> np.ndarray:
    """Histogram heights whose upper sets hold the :data:`LEVELS` fractions of the counts."""
    flat = np.sort(h.ravel())[::-1]
    cum = np.cumsum(flat)
    if cum[-1] <= 0:
        return np.array([])
    cum /= cum[-1]
    out = []
    for lev in LEVELS:
        i = min(int(np.searchsorted(cum, lev)), flat.size - 1)
        out.append(flat[i])
    v = np.unique(np.asarray(out))
    return v[v > 0]


def _range(x: np.ndarray) -> tuple[float, float]:
    lo, hi = np.quantile(x, [0.001, 0.999])
    if not hi > lo:
        lo, hi = float(x.min()) - 0.5, float(x.max()) + 0.5
    pad = 0.05 * (hi - lo)
    return float(lo - pad), float(hi + pad)


def corner_plot(
    samples: np.ndarray,
    names: Sequence[str],
    *,
    truths: Sequence[float | None] | None = None,
    laplace: Any = None,
    bins: int = 30,
    title: str | None = None,
    path: str | os.PathLike | None = None,
    force: bool = False,
):
    """A corner plot of flat samples (K, ndim); returns the Figure (and writes PNG to ``path``).

    ``truths``: values to mark (None entries are skipped). ``laplace``: a
    :class:`~brdf_fit.posterior.laplace.LaplaceApproximation` over the same names to overlay.
    """
    s = np.asarray(samples, dtype=float)
    k = s.shape[1]
    if len(names) != k:
        raise ValueError(f"corner_plot: {len(names)} names for {k} columns")
    size = max(1.6 * k, 4.0)
    fig = _figure(size, size)
    ranges = [_range(s[:, i]) for i in range(k)]
    gs = fig.add_gridspec(k, k, hspace=0.05, wspace=0.05)
    t = np.linspace(0, 2 * np.pi, 100)
    for i in range(k):
        for j in range(k):
            if j > i:
                continue
            ax = fig.add_subplot(gs[i, j])
            if i == j:
                ax.hist(s[:, i], bins=bins, range=ranges[i], histtype="step", color="k", density=True)
                for q in np.quantile(s[:, i], [0.05, 0.5, 0.95]):
                    ax.axvline(q, color="k", ls="--" if q != np.median(s[:, i]) else "-", lw=0.8)
                if laplace is not None and np.isfinite(laplace.sd[i]) and laplace.sd[i] > 0:
                    x = np.linspace(*ranges[i], 200)
                    mu, sd = laplace.mean[i], laplace.sd[i]
                    ax.plot(
                        x, np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)), color="C1", lw=1
                    )
                ax.set_yticks([])
                q05, q50, q95 = np.quantile(s[:, i], [0.05, 0.5, 0.95])
                ax.set_title(f"{names[i]} = {q50:.4g} (+{q95 - q50:.2g} / -{q50 - q05:.2g})", fontsize=7)
            else:
                h, xe, ye = np.histogram2d(s[:, j], s[:, i], bins=bins, range=[ranges[j], ranges[i]])
                ax.pcolormesh(xe, ye, h.T, cmap="Greys", shading="flat", rasterized=True)
                lev = _levels_2d(h)
                if lev.size:
                    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
                    ax.contour(xc, yc, h.T, levels=np.sort(lev), colors="C0", linewidths=0.8)
                if laplace is not None:
                    c = laplace.cov[np.ix_([j, i], [j, i])]
                    if np.all(np.isfinite(c)) and np.linalg.det(c) > 0:
                        vals, vecs = np.linalg.eigh(c)
                        for lev_frac in LEVELS:
                            r = np.sqrt(-2 * np.log(1 - lev_frac))
                            e = vecs @ (np.sqrt(vals)[:, None] * np.stack([np.cos(t), np.sin(t)])) * r
                            ax.plot(laplace.mean[j] + e[0], laplace.mean[i] + e[1], color="C1", lw=0.8)
                ax.set_xlim(ranges[j])
                ax.set_ylim(ranges[i])
            if truths is not None:
                if truths[j] is not None:
                    ax.axvline(truths[j], color="C3", lw=0.8)
                if i != j and truths[i] is not None:
                    ax.axhline(truths[i], color="C3", lw=0.8)
            ax.tick_params(labelsize=6)
            if i < k - 1:
                ax.set_xticklabels([])
            else:
                ax.set_xlabel(names[j], fontsize=8)
            if i != j and j == 0:
                ax.set_ylabel(names[i], fontsize=8)
            elif i != j:
                ax.set_yticklabels([])
    note = "black: MCMC (contours 39%, 86%)" + ("; orange: Laplace" if laplace is not None else "")
    note += "; red: truth" if truths is not None else ""
    fig.text(0.99, 0.99, (title + "\n" if title else "") + note, ha="right", va="top", fontsize=8)
    if path is not None:
        save_figure(fig, path, force=force)
    return fig


def trace_plot(
    chain: np.ndarray,
    names: Sequence[str],
    *,
    burn_in: int = 0,
    max_walkers: int = 32,
    path: str | os.PathLike | None = None,
    force: bool = False,
):
    """One panel per parameter with every walker's path (n_steps, n_walkers, ndim); burn-in shaded."""
    c = np.asarray(chain, dtype=float)
    nsteps, nwalkers, k = c.shape
    fig = _figure(8.0, max(1.3 * k, 2.5))
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    steps = np.arange(nsteps)
    show = np.linspace(0, nwalkers - 1, min(nwalkers, max_walkers)).astype(int)
    for i, ax in enumerate(axes):
        ax.plot(steps, c[:, show, i], color="k", alpha=0.25, lw=0.5)
        if burn_in > 0:
            ax.axvspan(0, burn_in, color="C1", alpha=0.15, lw=0)
        ax.set_ylabel(names[i], fontsize=8)
        ax.tick_params(labelsize=6)
    axes[-1].set_xlabel("step", fontsize=8)
    fig.text(
        0.99,
        0.995,
        f"{len(show)} of {nwalkers} walkers; shaded: burn-in ({burn_in} steps)",
        ha="right",
        va="top",
        fontsize=7,
    )
    fig.subplots_adjust(left=0.12, right=0.98, top=0.95, bottom=0.08, hspace=0.08)
    if path is not None:
        save_figure(fig, path, force=force)
    return fig
