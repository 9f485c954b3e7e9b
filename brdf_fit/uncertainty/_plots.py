"""Corner and trace plots of a posterior, drawn with matplotlib's Agg canvas (no display needed).

The figures are built on ``matplotlib.figure.Figure`` with ``FigureCanvasAgg`` directly, so they
never touch pyplot's global state or the user's backend; in a notebook they display as they are.
The corner plot is a small one written here (no ``corner`` package needed): 1-D histograms on the
diagonal with the 5/50/95% quantiles, 2-D histograms below it with the contours holding 39% and
86% of the samples (the 1- and 2-sigma regions of a 2-D Gaussian), and optionally the truth, the
least-squares fit and a Laplace approximation (its 39% and 86% ellipses) drawn over them. The
Laplace overlay is left out of the panels where it is off the samples' scale (its sd more than
:data:`LAPLACE_SCALE` times larger or smaller than theirs, or its mean outside the panel): drawn
there it would only be a line across the panel or a dot. The predictive plot shows the posterior
predictive check of :mod:`brdf_fit.uncertainty`.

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

from brdf_fit._optional import require
from brdf_fit.io import atomic_write_bytes

__all__ = ["corner_plot", "predictive_plot", "save_figure", "trace_plot"]

#: Fractions of the samples inside the 2-D contours (1 and 2 sigma of a 2-D Gaussian).
LEVELS = (1 - np.exp(-0.5), 1 - np.exp(-2.0))
#: A Laplace marginal whose sd is off the samples' by more than this factor is not drawn.
LAPLACE_SCALE = 5.0
#: Bins of steps per walker path in the trace plot above which a path is drawn by its envelope
#: (:func:`_envelope`): more than the panel's width in pixels at the figure's 100 dpi.
TRACE_BINS = 1000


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


def _on_scale(laplace: Any, names: Sequence[str], s: np.ndarray, ranges: list) -> list[int | None]:
    """Per column, the index into ``laplace`` of an on-scale Laplace marginal, or None.

    Off scale: the name is not in the approximation, its sd is not finite (or 0), more than
    :data:`LAPLACE_SCALE` times or less than 1 / :data:`LAPLACE_SCALE` of the samples' sd, or its
    mean is outside the panel's range. An overlay drawn there would only squash or hide the samples.
    """
    lap_names = list(getattr(laplace, "names", names))
    out: list[int | None] = []
    for i, name in enumerate(names):
        if name not in lap_names:
            out.append(None)
            continue
        m = lap_names.index(name)
        sd, mu = float(laplace.sd[m]), float(laplace.mean[m])
        sd_s = float(np.std(s[:, i]))
        ok = (
            np.isfinite(sd)
            and np.isfinite(mu)
            and sd > 0
            and sd_s > 0
            and 1.0 / LAPLACE_SCALE <= sd / sd_s <= LAPLACE_SCALE
            and ranges[i][0] <= mu <= ranges[i][1]
        )
        out.append(m if ok else None)
    return out


def _widen(r: tuple[float, float], values: Sequence[float | None]) -> tuple[float, float]:
    """``r`` widened to hold the marked values, unless that more than doubles its width."""
    lo, hi = r
    for v in values:
        if v is None or not np.isfinite(v) or lo <= v <= hi:
            continue
        pad = 0.05 * (hi - lo)
        nlo, nhi = min(lo, v - pad), max(hi, v + pad)
        if nhi - nlo <= 2.0 * (r[1] - r[0]):
            lo, hi = nlo, nhi
    return float(lo), float(hi)


def corner_plot(
    samples: np.ndarray,
    names: Sequence[str],
    *,
    truths: Sequence[float | None] | None = None,
    fit: Sequence[float | None] | None = None,
    laplace: Any = None,
    bins: int = 30,
    title: str | None = None,
    path: str | os.PathLike | None = None,
    force: bool = False,
):
    """A corner plot of flat samples (K, ndim); returns the Figure (and writes PNG to ``path``).

    ``truths``: values to mark (red lines; None entries are skipped). ``fit``: the least-squares
    fit's values (green lines and a cross; None for parameters it does not have, such as the noise
    scale). ``laplace``: a :class:`~brdf_fit.uncertainty.LaplaceApproximation` over the same
    names to overlay (orange), drawn only where it is on the samples' scale (see
    :func:`_on_scale`); the parameters where it is not are named in the legend.
    """
    from matplotlib.lines import Line2D

    s = np.asarray(samples, dtype=float)
    k = s.shape[1]
    if len(names) != k:
        raise ValueError(f"corner_plot: {len(names)} names for {k} columns")
    for label, v in (("truths", truths), ("fit", fit)):
        if v is not None and len(v) != k:
            raise ValueError(f"corner_plot: {len(v)} {label} for {k} columns")
    size = max(1.8 * k, 5.0)
    fig = _figure(size, size)
    ranges = []
    for i in range(k):
        marks = [v[i] for v in (truths, fit) if v is not None]
        ranges.append(_widen(_range(s[:, i]), marks))
    lap_index = _on_scale(laplace, names, s, ranges) if laplace is not None else [None] * k
    # margins in inches (tick labels, axis labels, the diagonal's titles): the grid fills the rest
    left, bottom, top, right = 0.6, 0.46, 0.32, 0.05
    fig.subplots_adjust(
        left=left / size,
        right=1 - right / size,
        bottom=bottom / size,
        top=1 - top / size,
        hspace=0.05,
        wspace=0.05,
    )
    gs = fig.add_gridspec(k, k)
    t = np.linspace(0, 2 * np.pi, 100)
    fit_style = dict(color="C2", lw=1.0, ls=(0, (4, 2)), gid="least_squares")
    for i in range(k):
        for j in range(k):
            if j > i:
                continue
            ax = fig.add_subplot(gs[i, j])
            if i == j:
                ax.hist(s[:, i], bins=bins, range=ranges[i], histtype="step", color="k", density=True)
                q05, q50, q95 = np.quantile(s[:, i], [0.05, 0.5, 0.95])
                for q, ls in ((q05, "--"), (q50, "-"), (q95, "--")):
                    ax.axvline(q, color="k", ls=ls, lw=0.8)
                m = lap_index[i]
                if m is not None:
                    x = np.linspace(*ranges[i], 200)
                    mu, sd = laplace.mean[m], laplace.sd[m]
                    ax.plot(
                        x,
                        np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi)),
                        color="C1",
                        lw=1,
                        gid="laplace",
                    )
                ax.set_yticks([])
                ax.set_xlim(ranges[i])
                ax.set_title(
                    f"{names[i]} = {q50:.4g}\n+{q95 - q50:.2g} / -{q50 - q05:.2g}", fontsize=7, pad=2
                )
            else:
                h, xe, ye = np.histogram2d(s[:, j], s[:, i], bins=bins, range=[ranges[j], ranges[i]])
                ax.pcolormesh(xe, ye, h.T, cmap="Greys", shading="flat", rasterized=True)
                lev = _levels_2d(h)
                if lev.size:
                    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
                    ax.contour(xc, yc, h.T, levels=np.sort(lev), colors="C0", linewidths=0.8)
                mj, mi = lap_index[j], lap_index[i]
                if mj is not None and mi is not None:
                    c = laplace.cov[np.ix_([mj, mi], [mj, mi])]
                    if np.all(np.isfinite(c)) and np.linalg.det(c) > 0:
                        vals, vecs = np.linalg.eigh(c)
                        for lev_frac in LEVELS:
                            r = np.sqrt(-2 * np.log(1 - lev_frac))
                            e = vecs @ (np.sqrt(vals)[:, None] * np.stack([np.cos(t), np.sin(t)])) * r
                            ax.plot(
                                laplace.mean[mj] + e[0],
                                laplace.mean[mi] + e[1],
                                color="C1",
                                lw=0.8,
                                gid="laplace",
                            )
                if fit is not None and fit[j] is not None and fit[i] is not None:
                    ax.plot(
                        [fit[j]],
                        [fit[i]],
                        marker="X",
                        ms=6,
                        mfc="C2",
                        mec="w",
                        mew=0.6,
                        ls="",
                        gid="least_squares",
                    )
                ax.set_xlim(ranges[j])
                ax.set_ylim(ranges[i])
            if truths is not None:
                if truths[j] is not None:
                    ax.axvline(truths[j], color="C3", lw=0.8, gid="truth")
                if i != j and truths[i] is not None:
                    ax.axhline(truths[i], color="C3", lw=0.8, gid="truth")
            if fit is not None:
                if fit[j] is not None:
                    ax.axvline(fit[j], **fit_style)
                if i != j and fit[i] is not None:
                    ax.axhline(fit[i], **fit_style)
            ax.tick_params(labelsize=6)
            if i < k - 1:
                ax.set_xticklabels([])
            else:
                ax.set_xlabel(names[j], fontsize=8)
                for lab in ax.get_xticklabels():
                    lab.set_rotation(30)
                    lab.set_ha("right")
            if i != j and j == 0:
                ax.set_ylabel(names[i], fontsize=8)
            elif i != j:
                ax.set_yticklabels([])
    handles = [
        Line2D([], [], color="k", lw=0.8, label="MCMC: median, 5/95 %"),
        Line2D([], [], color="C0", lw=0.8, label="MCMC: 39 %, 86 % contours"),
    ]
    if laplace is not None:
        off = [n for n, m in zip(names, lap_index, strict=True) if m is None]
        label = "Laplace approximation"
        if off:
            label += f"\n(off scale, not drawn: {', '.join(off)})"
        handles.append(Line2D([], [], color="C1", lw=1.0, label=label))
    if truths is not None and any(v is not None for v in truths):
        handles.append(Line2D([], [], color="C3", lw=0.8, label="truth"))
    if fit is not None and any(v is not None for v in fit):
        handles.append(
            Line2D(
                [],
                [],
                marker="X",
                ms=6,
                mfc="C2",
                mec="w",
                color="C2",
                lw=1.0,
                ls=(0, (4, 2)),
                label="least squares",
            )
        )
    fig.legend(
        handles=handles,
        loc="upper right",
        bbox_to_anchor=(1 - right / size, 1 - top / size),
        fontsize=8,
        frameon=False,
        title=title,
        title_fontsize=9,
    )
    if path is not None:
        save_figure(fig, path, force=force)
    return fig


def _envelope(path: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)``, each (2 bins, W): the lowest and the highest value of each of
    ``bins`` runs of consecutive steps of the paths ``path`` (n_steps, W), at their steps and in
    their order. Drawn as a line at one run per pixel column or less, it covers the pixels the whole
    path covers (the same extremes in every column), from a fraction of its points.
    """
    n, w = path.shape
    per = -(-n // bins)
    padded = np.concatenate([path, np.repeat(path[-1:], per * bins - n, axis=0)]).reshape(bins, per, w)
    base = (np.arange(bins) * per)[:, None]
    lo, hi = np.argmin(padded, axis=1) + base, np.argmax(padded, axis=1) + base
    # the padding repeats the last step, so an extreme found there is the last step's
    steps = np.minimum(np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1), n - 1).reshape(2 * bins, w)
    return steps, np.take_along_axis(path, steps, axis=0)


def trace_plot(
    chain: np.ndarray,
    names: Sequence[str],
    *,
    burn_in: int = 0,
    max_walkers: int = 32,
    path: str | os.PathLike | None = None,
    force: bool = False,
):
    """One panel per parameter with every walker's path (n_steps, n_walkers, ndim); burn-in shaded.
    Paths of more than twice :data:`TRACE_BINS` steps are drawn by their envelope (:func:`_envelope`)."""
    c = np.asarray(chain, dtype=float)
    nsteps, nwalkers, k = c.shape
    fig = _figure(8.0, max(1.3 * k, 2.5))
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    show = np.linspace(0, nwalkers - 1, min(nwalkers, max_walkers)).astype(int)
    for i, ax in enumerate(axes):
        walkers = c[:, show, i]
        if nsteps > 2 * TRACE_BINS and np.all(np.isfinite(walkers)):
            steps, walkers = _envelope(walkers, TRACE_BINS)
        else:
            steps = np.arange(nsteps)
        ax.plot(steps, walkers, color="k", alpha=0.25, lw=0.5)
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


def _show_rings(count: np.ndarray, n: int) -> np.ndarray:
    """Up to ``n`` ring indices spread over the incidence angles, among the well-populated rings
    (at least half the largest ring's values; random directions give many rings of one or two)."""
    full = np.flatnonzero((count > 0) & (count >= 0.5 * count.max())) if count.size else np.arange(0)
    if full.size <= n:
        return full
    return full[np.unique(np.round(np.linspace(0, full.size - 1, n)).astype(int))]


def predictive_plot(
    checks: Any,
    path: str | os.PathLike | None = None,
    force: bool = False,
    *,
    channel: int = 0,
    rings: int = 4,
):
    """The posterior predictive check of a :class:`~brdf_fit.uncertainty.PosteriorChecks`.

    Left: the share of the measured values inside the predictive band per incidence angle (marker
    area ~ number of values; grey bars: the range the check accepts,
    :func:`~brdf_fit.uncertainty._checks.rings_off`, with the rings outside it in red), the band's
    level as a line. Right: the least-squares fit's residual against ``theta_o`` for ``channel``,
    all rings in grey and up to ``rings`` of them in colour, each with its predictive band as a
    vertical segment; the measured value is at 0, so a segment that misses 0 is a value outside the
    band (red ring around the point). Returns the Figure.
    """
    from matplotlib.lines import Line2D

    c = checks
    level = float(c.level)
    theta = np.asarray(c.ring_theta_i, float)
    share = np.asarray(c.inside_by_ring, float)
    count = np.asarray(c.count_by_ring, float)
    fig = _figure(11.0, 4.2)
    ax0, ax1 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.4]})
    fig.subplots_adjust(left=0.065, right=0.99, bottom=0.12, top=0.88, wspace=0.18)

    from brdf_fit.uncertainty._checks import RING_TOLERANCE, RING_Z, rings_off

    used = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        # the range the check accepts (checks.rings_off): a ring outside it is red here and named
        # in the predictive_check_failed warning
        half = np.maximum(RING_TOLERANCE, RING_Z * np.sqrt(level * (1.0 - level) / count))
    ax0.vlines(
        theta[used],
        np.clip(level - half[used], 0, 1) * 100,
        np.clip(level + half[used], 0, 1) * 100,
        color="0.8",
        lw=3,
    )
    area = 12.0 + 60.0 * count / max(float(count.max()), 1.0)
    off = rings_off(share, count, level)
    ax0.scatter(theta[used & ~off], 100 * share[used & ~off], s=area[used & ~off], color="C0", zorder=3)
    ax0.scatter(theta[off], 100 * share[off], s=area[off], color="C3", zorder=3)
    ax0.axhline(100 * level, color="k", lw=0.8, ls="--")
    ax0.set_xlabel("theta_i (deg)", fontsize=9)
    ax0.set_ylabel("inside the predictive band (%)", fontsize=9)
    low = min(float(np.min(share[used], initial=level)), float(np.min(level - half[used], initial=level)))
    ax0.set_ylim(max(0.0, 100 * low - 8.0) - 3.0, 103.0)
    ax0.set_title(
        f"{100 * c.inside_share:.1f} % of the measured values inside the {100 * level:.0f} % band",
        fontsize=10,
    )
    ax0.legend(
        handles=[
            Line2D([], [], color="k", lw=0.8, ls="--", label=f"nominal {100 * level:.0f} %"),
            Line2D([], [], color="0.8", lw=3, label="range the check accepts"),
            Line2D([], [], color="C3", marker="o", ls="", label="outside that range"),
        ],
        fontsize=7,
        loc="lower left",
    )

    ch = int(channel)
    to = np.asarray(c.theta_o_deg, float)
    ti = np.asarray(c.theta_i_deg, float)
    res = np.asarray(c.residual, float)[:, ch]
    lo, hi = np.asarray(c.band, float)[0, :, ch], np.asarray(c.band, float)[1, :, ch]
    covers = (lo <= 0.0) & (0.0 <= hi)
    inside = np.asarray(c.inside, bool)[:, ch]
    kept = inside | ~covers  # values not in the likelihood: residual 0, band around 0, not inside
    outside = kept & ~covers
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.vlines(to[kept], lo[kept], hi[kept], color="0.85", lw=1.0)
    ax1.plot(to[kept], res[kept], ".", color="0.6", ms=3)
    ring_of = np.argmin(np.abs(ti[:, None] - theta[None, :]), axis=1)
    handles = [Line2D([], [], color="0.6", marker=".", ls="", label="all incidence angles")]
    for n, g in enumerate(_show_rings(count, rings)):
        sel = kept & (ring_of == g)
        col = f"C{n % 10}" if n < 3 else f"C{n + 1}"  # skip C3, the colour of the values outside
        o = np.argsort(to[sel])
        ax1.vlines(to[sel][o], lo[sel][o], hi[sel][o], color=col, lw=1.2, alpha=0.5)
        ax1.plot(to[sel][o], res[sel][o], "o", color=col, ms=3)
        handles.append(
            Line2D([], [], color=col, marker="o", ms=3, ls="", label=f"theta_i = {theta[g]:g} deg")
        )
    ax1.plot(to[outside], res[outside], "o", mfc="none", mec="C3", ms=7, mew=1.0)
    handles += [
        Line2D([], [], color="0.7", lw=3, label=f"{100 * level:.0f} % predictive band"),
        Line2D([], [], color="C3", marker="o", mfc="none", ls="", label=f"outside ({int(outside.sum())})"),
    ]
    ax1.set_xlabel("theta_o (deg)", fontsize=9)
    ax1.set_ylabel("least-squares residual (likelihood units)", fontsize=9)
    ax1.set_title(
        f"residuals of the fit; the measured value is at 0 (channel {ch})",
        fontsize=10,
    )
    ax1.legend(handles=handles, fontsize=7, loc="best", ncol=2)
    for ax in (ax0, ax1):
        ax.tick_params(labelsize=8)
    if path is not None:
        save_figure(fig, path, force=force)
    return fig
