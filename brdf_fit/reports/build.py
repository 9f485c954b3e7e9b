"""``build_report``: the whole report of one measurement: report.html, report.json and the PNGs.

Sections (ids of the HTML page and keys of report.json):

- ``summary``: the fit (exact Fresnel, log loss) with standard errors, metrics and warnings;
- ``data-vs-fit``: in-plane slices for several incidence angles, residuals over (theta_h,
  theta_d), a sphere rendered from the measurements beside the fitted model;
- ``fresnel``: Schlick against the exact Fresnel factor over theta and n, both sides;
- ``fresnel-fit``: the same data (this file, and synthetic data) fitted with each Fresnel form;
- ``runtime``: error against run time for the solvers on synthetic data of growing size;
- ``variants``: model variants, their cost (JAX, SPIR-V) and error on this data: a Pareto plot;
- ``stability``: the stability catalogue.

``quick=True`` keeps every section but makes each small (one synthetic n, one data size and two
solvers, few timing repeats, three stability cases): for tests and a first look.
Nothing is written when any output file exists, unless ``force``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._optional import require
from ..errors import BRDFFitError
from ..fileio import atomic_write_bytes, atomic_write_text, check_writable
from ..options import FitOptions
from .data import load_report_table, table_name
from .html import Figure, render_html
from .sections import FIGURES, ReportParts, report_sections

__all__ = ["FIGURES", "SECTIONS", "ReportResult", "build_report", "json_safe"]

SECTIONS = ("summary", "data-vs-fit", "fresnel", "fresnel-fit", "runtime", "variants", "stability")
QUICK_STABILITY = ("grazing_89.99", "all_diffuse", "n_ks_correlated")
#: Targets of "which solver reaches it first": (metric, value).
RUNTIME_TARGETS = (("cost_excess", 1e-3), ("cost_excess", 1e-8), ("param_error", 2e-2))


@dataclass
class ReportResult:
    """What :func:`build_report` wrote, and the numbers (the content of report.json)."""

    out_dir: Path
    files: list[Path]
    data: dict[str, Any]


def json_safe(x: Any) -> Any:
    """Plain JSON types: NaN and inf become None, arrays lists, dataclasses with to_dict dicts."""
    if hasattr(x, "to_dict"):
        return json_safe(x.to_dict())
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, Path):
        return os.fspath(x)
    if x is None or isinstance(x, str):
        return x
    return str(x)


def _out_files(out: Path) -> list[Path]:
    names = ["report.html", "report.json"] + [f"{n}.png" for names in FIGURES.values() for n in names]
    return [out / n for n in names]


def build_report(
    table_or_path: Any,
    out_dir: str | os.PathLike,
    *,
    force: bool = False,
    quick: bool = False,
    channels: str = "auto",
    options: FitOptions | None = None,
    sizes: Sequence[int] | None = None,
    solvers: Sequence[str] | None = None,
    stability_cases: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> ReportResult:
    """Fit ``table_or_path`` and write the report into ``out_dir`` (created if missing).

    Parameters
    ----------
    table_or_path : path or data_loaders.BRDFTable
        A measured file (any format ``data_loaders.load`` reads) or a table.
    out_dir : path
        Output folder: report.html (self-contained), report.json and the PNG figures.
    force : bool
        Replace existing report files; without it nothing is written if one exists.
    quick : bool
        Small versions of the analysis sections (see the module docstring).
    channels : {"auto", "asis", "rgb", "Y", "XYZ", "spectral"}
        Colour channels (:mod:`brdf_fit.channels`; "auto": linear sRGB for spectral data).
    options : FitOptions, optional
        How the main fit and the Fresnel comparison are done (:class:`~brdf_fit.FitOptions`;
        the comparison varies its ``fresnel``); the stability cases take its ``solver``.
    sizes, solvers, stability_cases
        Override the runtime sweep's data sizes and solvers, and the stability cases.
    progress : callable, optional
        Called with the name of each stage as it starts.
    """
    from .._version import __version__
    from ..fit import fit
    from ..solvers import SOLVERS
    from . import stability

    require("matplotlib", "build_report (brdf-fit report)")  # the figures, checked before the fits
    out = Path(out_dir)
    _check_out(out, force)
    say = progress or (lambda _s: None)
    t_start = time.perf_counter()
    table = load_report_table(table_or_path, colour=channels)
    fallback = (
        Path(os.fspath(table_or_path)).stem if isinstance(table_or_path, (str, os.PathLike)) else "data"
    )
    name = table_name(table, fallback)
    figures: dict[str, Figure] = {}

    say("fit")
    opts = FitOptions.resolve(options, "build_report")
    result = fit(table, options=opts)
    if result.params is None:
        raise BRDFFitError(f"{name}: the fit gave non-finite parameters ({result.status}: {result.message})")
    say("plots of data against the fit")
    _data_figures(figures, table, result, quick)
    say("Fresnel: Schlick against exact")
    fresnel_rows, fitted_rows, theta_d_max = _fresnel(figures, table, float(result.params.n))
    say("Fresnel: effect on the fit")
    comparisons = _fresnel_fits(figures, table, name, opts, quick)
    sizes = tuple(sizes) if sizes is not None else ((1_000,) if quick else (1_000, 10_000))
    solvers = tuple(solvers) if solvers is not None else (("lm", "scipy-lm") if quick else SOLVERS)
    say(f"run time: {len(solvers)} solvers x {len(sizes)} sizes")
    runs, reach = _runtime(figures, sizes, solvers, quick, say)
    say("model variants")
    var_rows = _variants(figures, table, quick)
    if stability_cases is None:
        stability_cases = QUICK_STABILITY if quick else tuple(stability.CATALOGUE)
    say(f"stability: {len(stability_cases)} cases")
    stab = stability.run_catalogue(stability_cases, solver=opts.solver)

    meta = table.metadata or {}
    data = {
        "schema": "brdf-fit report, version 1",
        "brdf_fit_version": __version__,
        "quick": quick,
        "platform": {"python": platform.python_version(), "machine": platform.machine()},
        "data": {
            "name": name,
            "n_samples": int(np.asarray(table.values).shape[0]),
            "channels": list(table.channels),
            "metadata": {k: meta.get(k) for k in ("source", "format", "conversions", "negative_values")},
        },
        "fit": result.to_dict(),
        "fresnel": {"table": fresnel_rows, "fitted_n": fitted_rows, "data_theta_d_max_deg": theta_d_max},
        "fresnel_fit": {"this_data": comparisons[0], "synthetic": comparisons[1:]},
        "runtime": {"sizes": list(sizes), "solvers": list(solvers), "runs": runs, "first_to_reach": reach},
        "variants": var_rows,
        "stability": stab,
        "figures": {k: f"{k}.png" for k in figures},
        "wall_time_s": time.perf_counter() - t_start,
    }
    data = json_safe(data)
    parts = ReportParts(data, figures, result, fresnel_rows, fitted_rows, comparisons, runs, var_rows, stab)
    say("writing")
    subtitle = (
        f"brdf-fit {__version__}; {data['data']['n_samples']} samples, channels {', '.join(table.channels)}"
    )
    page = render_html(
        f"brdf-fit report: {name}", report_sections(parts), subtitle=subtitle + (" (quick)" if quick else "")
    )
    return ReportResult(out_dir=out, files=_write(out, figures, data, page, force), data=data)


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise BRDFFitError(f"{out} exists and is not a directory")
    existing = [p for p in _out_files(out) if p.exists()]
    if existing and not force:
        more = ", ..." if len(existing) > 3 else ""
        raise BRDFFitError(
            f"{out} already holds a report ({', '.join(p.name for p in existing[:3])}{more}); "
            "pass --force (force=True) to replace it"
        )


def _write(out: Path, figures: dict[str, Figure], data: dict, page: str, force: bool) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    for p in _out_files(out):  # again: nothing is written if a file appeared meanwhile
        check_writable(p, force=force)
    files = [atomic_write_bytes(out / f"{k}.png", f.png, force=force) for k, f in figures.items()]
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"
    files.append(atomic_write_text(out / "report.json", text, force=force))
    files.append(atomic_write_text(out / "report.html", page, force=force))
    return files


def _add(figures: dict[str, Figure], key: str, fig: Any, caption: str) -> None:
    from .plots import figure_png

    figures[key] = Figure(key, figure_png(fig), caption)


def _data_figures(figures: dict[str, Figure], table: Any, result: Any, quick: bool) -> None:
    from .plots import plot_inplane_slices, plot_residuals_half_diff, plot_spheres

    p = result.params
    _add(
        figures,
        "inplane_slices",
        plot_inplane_slices(table, p),
        "measured (points) and fitted (lines) slices",
    )
    _add(
        figures,
        "residuals_half_diff",
        plot_residuals_half_diff(table, result.model_values),
        "log residuals of the fit over (theta_h, theta_d)",
    )
    _add(
        figures,
        "spheres",
        plot_spheres(table, p, size=96 if quick else 160),
        "a sphere under one distant light: the measurements (nearest samples) beside the fitted model",
    )


def _fresnel(figures: dict[str, Figure], table: Any, n_fit: float) -> tuple[list, list, float]:
    from . import fresnel as fr
    from .plots_analysis import plot_fresnel_curves, plot_fresnel_error_map

    theta_d_max = float(np.max(np.degrees(np.arccos(np.clip(_theta_d_cos(table), -1.0, 1.0)))))
    rows = fr.schlick_error_table(fr.TABLE_N_VALUES)
    ranges = ((0.0, 90.0), (0.0, min(theta_d_max, 90.0)))
    fitted = [fr.schlick_error_stats(n_fit, rng, side) for side in ("outside", "inside") for rng in ranges]
    _add(
        figures,
        "fresnel_curves",
        plot_fresnel_curves(),
        "Fresnel reflectance, exact (solid), Schlick (dashed)",
    )
    _add(figures, "fresnel_error_map", plot_fresnel_error_map(), "|R_schlick - R_exact| over angle and index")
    return rows, fitted, theta_d_max


def _fresnel_fits(figures: dict[str, Figure], table: Any, name: str, opts: FitOptions, quick: bool) -> list:
    from . import fresnel_fit
    from .plots_analysis import plot_fresnel_fit_shift

    forms = ("exact", "schlick") if quick else fresnel_fit.FORMS
    this = fresnel_fit.compare_fresnel_fits(table, forms=forms, name=name, options=opts)
    n_values = (1.5,) if quick else (1.3, 1.5, 2.0, 3.0)
    synthetic = fresnel_fit.synthetic_fresnel_study(n_values, forms=forms, options=opts)
    comparisons = [this, *synthetic]
    _add(figures, "fresnel_fit_shift", plot_fresnel_fit_shift(comparisons), "n and fit error by Fresnel form")
    return comparisons


def _runtime(figures: dict[str, Figure], sizes, solvers, quick: bool, say) -> tuple[list, list]:
    from . import runtime
    from .plots_analysis import plot_solver_curves

    runs = runtime.solver_sweep(sizes, solvers, repeats=1 if quick else 3, progress=say)
    reach = [
        {"metric": m, "target": t, "per_size": runtime.first_to_reach(runs, t, m)} for m, t in RUNTIME_TARGETS
    ]
    _add(figures, "solver_curves", plot_solver_curves(runs), "cost and parameter error against wall time")
    return runs, reach


def _variants(figures: dict[str, Figure], table: Any, quick: bool) -> list:
    from . import variants
    from .plots_analysis import plot_pareto

    rows = variants.model_variants(
        table, eval_samples=1 << 14 if quick else 1 << 17, repeats=3 if quick else 7
    )
    _add(figures, "pareto", plot_pareto(rows), "error against cost of the model variants")
    return rows


def _theta_d_cos(table: Any) -> np.ndarray:
    wi, wo = np.asarray(table.wi, float), np.asarray(table.wo, float)
    h = wi + wo
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return np.sum(wo * h, axis=1)[valid]
