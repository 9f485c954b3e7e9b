"""Benchmark the least-squares fits against SciPy and the C++ Ceres peer.

(a) One material, 100,000 samples, 4 parameters (m, n, kd, ks), float64, log loss: brdf-fit's
    Levenberg-Marquardt (``brdf_fit.fitting._lm``, after compilation) and optimistix's stock one against
    ``scipy.optimize.least_squares(method="lm")`` on the same residuals written in NumPy, from the
    same start, with SciPy's default Jacobian (``jac="2-point"``: forward finite differences
    inside MINPACK's lmdif). Both solve in the same unconstrained parameters ``u`` and the final
    costs are printed side by side. Compilation time is reported separately.
(b) 1,024 tables of 1,439 samples (the Cornell geometry), one batched ``fit_batch`` against a Python
    loop of the same SciPy fits. The loop is timed on a subset and extrapolated (said in the
    output); SciPy starts from the point brdf-fit's init grid chose for each table, so its time
    leaves out the initialisation that the batched time includes.
    Also: ``fit()`` end to end (automatic init, L2 and log loss) against SciPy from the given start.
(c) The C++ peer of ``../shared/peers/ceres`` (Ceres LM, autodiff, from its given start, L2), when
    built (``--ceres``, ``$BRDF_FIT_CERES`` or ``build/ceres/ct_ceres`` beside the checkout): run
    here, side by side, against ``fit()`` on the same recipe of synthetic data and against
    ``fit_batch`` per fit (the peer's loop: 1,024 fits of 1,439 samples on 2 threads).
(d) Per-texel fits: ``--texels`` tables of 64 random pairs in one ``fit_batch``, against a loop of
    SciPy fits from the engine's grid starts (a subset, extrapolated), with the time per sample and
    LM step next to ``evaluate``'s time per sample.
(e) ``brdf-fit fit`` on a shipped Cornell RGB file with warm caches, and with empty ones (a new
    cache folder each run), against ``python -c "import jax"``.
(f) Per-texel fits on the peer's own recipe (``ct_ceres texel``: 16,384 texels of 64 samples at one
    shared geometry, L2, its truth ranges; our draws), side by side with the peer: runs
    interleaved, medians, fits within 1 % of the cost at the truth counted on both sides, the
    time of each stage of the lockstep solver (:mod:`brdf_fit.fitting._lockstep`), and the size
    (HLO instructions) and compile time of its step program.
(g) Per-texel fits of RGB texels (that recipe in three channels; 8 parameters, as a captured
    colour texture has): the first call, which compiles the programs of its shapes, and the warm
    runs with their stages. The peer has no RGB mode.

Medians of several runs. Prints a table and writes JSON (``--json``, default ``bench_fit.json`` in
the current folder; ``bench_*.json`` is git-ignored). Run: ``python scripts/bench_fit.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

import brdf_fit as bf  # noqa: E402
from brdf_fit.fitting import _engine as engine  # noqa: E402
from brdf_fit.fitting._batch import fit_batch  # noqa: E402
from brdf_fit.fitting._fit import fit  # noqa: E402
from brdf_fit.fitting._parameters import to_unconstrained as to_u  # noqa: E402
from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms  # noqa: E402
from brdf_fit.fitting._solvers import solve  # noqa: E402
from data_loaders import synthetic  # noqa: E402

RTOL, ATOL = 1e-8, 1e-10  # brdf-fit's float64 defaults


# ---------------------------------------------------------------- the NumPy residuals (SciPy side)
def numpy_geometry(wi: np.ndarray, wo: np.ndarray) -> dict[str, np.ndarray]:
    """Direction-only terms, precomputed once (as brdf-fit does): no advantage either way."""
    ci, co = wi[:, 2], wo[:, 2]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ch = h[:, 2]
    oh = np.sum(wo * h, axis=1)
    g = np.minimum(1.0, 2.0 * ch * np.minimum(ci, co) / oh)
    return {
        "cos_i": ci,
        "tan2": (1.0 - ch * ch) / (ch * ch),
        "cos4": ch**4,
        "oh": oh,
        "gf": g / (4 * ci * co),
    }


def numpy_residuals(
    u: np.ndarray, geo: dict[str, np.ndarray], y: np.ndarray, loss: str = "log"
) -> np.ndarray:
    """Residuals of Cook-Torrance (exact Fresnel) in u-space: log loss ln(1 + f cos) - ln(1 + y cos),
    or ``f - y`` for ``loss="l2"``."""
    m, n, kd, ks = np.exp(u[0]), 1.0 + np.exp(u[1]), np.exp(u[2]), np.exp(u[3])
    d = np.exp(-geo["tan2"] / (m * m)) / (np.pi * m * m * geo["cos4"])
    eta = 1.0 / n
    c = eta * geo["oh"]
    g = np.sqrt(c * c + 1.0 - eta * eta)
    a = (g - c) / (g + c)
    b = (c * (g + c) - eta * eta) / (c * (g - c) + eta * eta)
    fr = 0.5 * a * a * (1.0 + b * b)
    f = kd / np.pi + ks * fr * d * geo["gf"]
    if loss == "l2":
        return f - y
    ci = geo["cos_i"]
    return np.log1p(f * ci) - np.log1p(y * ci)


def scipy_fit(u0: np.ndarray, geo, y, loss: str = "log") -> tuple[np.ndarray, float, int]:
    """``(u, cost, residual evaluations)``; the count includes those of the finite differences."""
    calls = [0]

    def fun(u):
        calls[0] += 1
        return numpy_residuals(u, geo, y, loss)

    out = least_squares(fun, u0, method="lm", xtol=1e-10, ftol=1e-10, gtol=1e-10)
    return out.x, float(out.cost), calls[0]


# ---------------------------------------------------------------- helpers
#: medians of the process CPU time (all threads) of the median_time calls, in order
CPU_TIMES: list[float] = []


def median_time(fn, repeats: int) -> tuple[float, list[float], object]:
    """Median wall time, the wall times, the last output; the median CPU time goes to CPU_TIMES."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    CPU_TIMES.append(statistics.median(cpu))
    return statistics.median(times), times, out


def jax_problem(wi, wo, y):
    spec = ModelSpec(n_channels=1, loss="log")
    geom = geometry_terms(jnp.asarray(wi), jnp.asarray(wo))
    yj = jnp.asarray(y)
    data = ProblemData(
        geom=geom, y=yj, sqrt_w=jnp.ones_like(yj), free=jnp.ones((1, 4), bool), theta_fixed=jnp.zeros((1, 4))
    )
    return spec, data


# ---------------------------------------------------------------- (a)
def bench_one(n_samples: int, repeats: int) -> dict:
    truth = bf.CookTorrance(m=0.15, kd=[0.3], ks=[0.4], n=1.6)
    wi, wo = synthetic.random_pairs(n_samples, seed=1)
    table = synthetic.measure(truth, wi, wo, ["Y"], noise={"lognormal": 0.02}, seed=2)
    y = table.values
    theta0 = np.array([[0.3, 2.0, 0.2, 0.2]])  # a start a factor of two off in every parameter
    u0 = to_u(theta0, np.ones((1, 4), bool))
    spec, data = jax_problem(table.wi, table.wo, y)

    def run_jax(name: str = "lm"):
        u, code, steps, cost, _ = solve(name, spec, u0, data, rtol=RTOL, atol=ATOL, max_steps=256)
        return u[0], float(cost[0]), int(steps[0]), int(code[0])

    t0 = time.perf_counter()
    run_jax()
    first = time.perf_counter() - t0
    t_jax, times_jax, (u_jax, cost_jax, steps_jax, code_jax) = median_time(run_jax, repeats)
    cpu_jax = CPU_TIMES[-1]
    run_jax("optx-lm")  # optimistix's stock LevenbergMarquardt, the reference
    t_stock, _, (_, cost_stock, steps_stock, _) = median_time(lambda: run_jax("optx-lm"), repeats)
    cpu_stock = CPU_TIMES[-1]
    geo = numpy_geometry(table.wi, table.wo)
    t_sp, times_sp, (u_sp, cost_sp, nfev_sp) = median_time(lambda: scipy_fit(u0[0], geo, y[:, 0]), repeats)
    cpu_sp = CPU_TIMES[-1]
    end_to_end = {}
    for loss in ("l2", "log"):  # fit() from its automatic start against scipy from a given one
        fit(table, loss=loss)  # compile the whole pipeline for this size first
        t_fit, fit_runs, res = median_time(lambda loss=loss: fit(table, loss=loss), repeats)
        t_sp_loss, _, (_, cost_sp_loss, _) = median_time(
            lambda loss=loss: scipy_fit(u0[0], geo, y[:, 0], loss), max(1, repeats // 2)
        )
        end_to_end[loss] = {
            "fit_s": t_fit,
            "fit_runs_s": fit_runs,
            "fit_status": res.status,
            "fit_cost": res.cost,
            "scipy_lm_from_given_start_s": t_sp_loss,
            "scipy_cost": cost_sp_loss,
            "fit_cost_minus_scipy_rel": (res.cost - cost_sp_loss) / cost_sp_loss,
            "speedup_vs_scipy": t_sp_loss / t_fit,
        }
    t_fit = end_to_end["log"]["fit_s"]
    return {
        "end_to_end": end_to_end,
        "subsample_size": int(engine.SUBSAMPLE_SIZE),
        "n_samples": n_samples,
        "jax_lm_s": t_jax,
        "jax_lm_runs_s": times_jax,
        "jax_lm_cpu_s": cpu_jax,
        "jax_compile_s": first - t_jax,
        "jax_steps": steps_jax,
        "stock_lm_s": t_stock,
        "stock_lm_cpu_s": cpu_stock,
        "stock_steps": steps_stock,
        "stock_cost": cost_stock,
        "jax_code": code_jax,
        "jax_cost": cost_jax,
        "scipy_lm_s": t_sp,
        "scipy_lm_runs_s": times_sp,
        "scipy_lm_cpu_s": cpu_sp,
        "scipy_evaluations": nfev_sp,
        "scipy_cost": cost_sp,
        "scipy_jacobian": "2-point forward finite differences (scipy default; MINPACK lmdif)",
        "cost_rel_diff": abs(cost_jax - cost_sp) / cost_sp,
        "param_max_rel_diff": float(np.max(np.abs(np.exp(u_jax) - np.exp(u_sp)) / np.exp(u_sp))),
        "speedup": t_sp / t_jax,
        "speedup_cpu": cpu_sp / cpu_jax,
        "full_fit_s": t_fit,
        "full_fit_status": end_to_end["log"]["fit_status"],
    }


def grid_start_fn(wi: np.ndarray, wo: np.ndarray):
    """The engine's own automatic start for a table of values on ``wi, wo`` (jitted): where the
    scipy loops start, so that they do the work the engine's solves do."""
    from brdf_fit.fitting._starts import DEFAULT_M_GRID, DEFAULT_N_GRID

    cfg1 = engine.EngineConfig(
        spec=ModelSpec(n_channels=1), solver="lm", rtol=RTOL, atol=ATOL, k_starts=1, max_steps=256
    )
    wi_j, wo_j, mg, ng = (jnp.asarray(x) for x in (wi, wo, DEFAULT_M_GRID, DEFAULT_N_GRID))

    @jax.jit
    def grid_start(y1):
        ones = jnp.ones_like(y1)
        _, sub = engine.problems(cfg1, wi_j, wo_j, y1, ones, jnp.ones(4, bool), jnp.zeros(4), None)
        return engine.starts(cfg1, sub, mg, ng, jnp.zeros((1, 4)))[0][0]

    return grid_start


# ---------------------------------------------------------------- (b)
def bench_batch(n_tables: int, loop_subset: int, repeats: int) -> dict:
    wi, wo = synthetic.cornell_geometry()
    rng = np.random.default_rng(7)
    values = []
    for k in range(n_tables):
        p = bf.CookTorrance(
            m=float(np.exp(rng.uniform(np.log(0.05), np.log(0.6)))),
            kd=[rng.uniform(0.05, 0.5)],
            ks=[rng.uniform(0.05, 1.0)],
            n=rng.uniform(1.2, 3.0),
        )
        values.append(synthetic.measure(p, wi, wo, ["Y"], noise={"lognormal": 0.02}, seed=1000 + k).values)
    values = np.stack(values)

    t0 = time.perf_counter()
    fit_batch(values, wi, wo, channels=["Y"])
    first = time.perf_counter() - t0
    t_batch, times_batch, res = median_time(lambda: fit_batch(values, wi, wo, channels=["Y"]), repeats)
    cpu_batch = CPU_TIMES[-1]

    # SciPy from the start brdf-fit's grid chose (the engine's own start selection, per table)

    geo = numpy_geometry(wi, wo)
    grid_start = grid_start_fn(wi, wo)
    starts = []
    for k in range(loop_subset):
        th = np.asarray(grid_start(jnp.asarray(values[k])))
        starts.append(to_u(np.maximum(th, 1e-8)[None], np.ones((1, 4), bool))[0])

    def loop():
        out = []
        for k in range(loop_subset):
            out.append(scipy_fit(starts[k], geo, values[k, :, 0]))
        return out

    t_loop, _, sp = median_time(loop, max(1, repeats))
    cpu_per_fit = CPU_TIMES[-1] / loop_subset
    per_fit = t_loop / loop_subset
    sp_cost = np.array([c for _, c, _ in sp])
    jx_cost = res.cost[:loop_subset]
    return {
        "n_tables": n_tables,
        "n_samples": int(values.shape[1]),
        "devices": res.n_devices,
        "batch_s": t_batch,
        "batch_runs_s": times_batch,
        "batch_cpu_s": cpu_batch,
        "batch_steps_median_max": [float(np.median(res.steps)), int(np.max(res.steps))],
        "batch_compile_s": first - t_batch,
        "batch_converged": int(res.ok.sum()),
        "scipy_loop_subset": loop_subset,
        "scipy_loop_subset_s": t_loop,
        "scipy_per_fit_s": per_fit,
        "scipy_per_fit_cpu_s": cpu_per_fit,
        "scipy_loop_extrapolated_s": per_fit * n_tables,
        "extrapolated": loop_subset < n_tables,
        "cost_rel_diff_median": float(np.median(np.abs(jx_cost - sp_cost) / sp_cost)),
        "cost_batch_lower_or_equal_fraction": float(np.mean(jx_cost <= sp_cost * (1 + 1e-9))),
        "speedup": per_fit * n_tables / t_batch,
        "speedup_cpu": cpu_per_fit * n_tables / cpu_batch,
    }


def report(a: dict, b: dict | None, repeats: int) -> list[str]:
    """The printed table."""
    head = f"  {'':30}{'wall (s)':>10}{'CPU (s)':>10}{'final cost':>20}{'work':>18}"
    rows = [
        ("brdf-fit lm (fused, optx)", "jax_lm_s", "jax_lm_cpu_s", "jax_cost", f"{a['jax_steps']} steps"),
        ("optimistix stock LM", "stock_lm_s", "stock_lm_cpu_s", "stock_cost", f"{a['stock_steps']} steps"),
        (
            "scipy lm, NumPy residuals",
            "scipy_lm_s",
            "scipy_lm_cpu_s",
            "scipy_cost",
            f"{a['scipy_evaluations']} evals",
        ),
    ]
    lines = [f"\n(a) one material, {a['n_samples']:,} samples, 4 parameters, log loss, the same start", head]
    for name, wall, cpu, cost, work in rows:
        lines.append(f"  {name:30}{a[wall]:>10.4f}{a[cpu]:>10.4f}{a[cost]:>20.12g}{work:>18}")
    lines += [
        f"  speed-up {a['speedup']:.1f}x wall, {a['speedup_cpu']:.1f}x CPU (medians of {repeats} runs)",
        f"  compile {a['jax_compile_s']:.2f} s, once; final costs differ by {a['cost_rel_diff']:.1e}",
        f"  SciPy's Jacobian: {a['scipy_jacobian']}",
        f"  fit() end to end (automatic init on a subsample of {a['subsample_size']}, 3 starts, polish on"
        " all samples, active set, covariance) against scipy lm from the given start:",
        *(
            f"    {loss:4} fit() {e['fit_s'] * 1e3:7.1f} ms ({e['fit_status']}), "
            f"scipy {e['scipy_lm_from_given_start_s'] * 1e3:7.1f} ms: {e['speedup_vs_scipy']:.1f}x "
            f"(goal >= 10x); cost fit - scipy {e['fit_cost_minus_scipy_rel']:+.1e} relative"
            for loss, e in a["end_to_end"].items()
        ),
    ]
    if b is None:
        return lines
    lines += [
        f"\n(b) {b['n_tables']} tables x {b['n_samples']} samples, one fit_batch on {b['devices']} device(s)",
        f"  fit_batch: {b['batch_s']:.3f} s wall, {b['batch_cpu_s']:.3f} s CPU",
        f"  compile {b['batch_compile_s']:.1f} s, once; {b['batch_converged']} converged",
        f"  LM steps per table (median, max): {b['batch_steps_median_max']}",
    ]
    note = f", extrapolated from {b['scipy_loop_subset']} fits" if b["extrapolated"] else ""
    per, per_cpu = b["scipy_per_fit_s"] * 1e3, b["scipy_per_fit_cpu_s"] * 1e3
    lines += [
        f"  loop of scipy lm fits: {b['scipy_loop_extrapolated_s']:.2f} s{note}",
        f"  ({per:.2f} ms wall, {per_cpu:.2f} ms CPU per fit)",
        f"  speed-up {b['speedup']:.1f}x wall, {b['speedup_cpu']:.1f}x CPU",
        f"  median cost difference {b['cost_rel_diff_median']:.1e}",
    ]
    return lines


# ---------------------------------------------------------------- (d) per-texel fits
def bench_texels(n_texels: int, n_samples: int, loop_subset: int, repeats: int) -> dict:
    """fit_batch over the texels of a material (each its own table of ``n_samples`` pairs, one
    shared geometry) against a loop of scipy lm fits from the engine's grid starts; with the cost
    per sample and LM step next to the BRDF's own cost per sample (``evaluate``)."""
    wi, wo = synthetic.random_pairs(n_samples, seed=5)
    rng = np.random.default_rng(9)
    values = []
    for _ in range(n_texels):
        p = bf.CookTorrance(
            m=float(rng.uniform(0.1, 0.4)), kd=[rng.uniform(0.1, 0.5)], ks=[rng.uniform(0.2, 0.8)], n=1.5
        )
        values.append(np.asarray(bf.evaluate(p, wi, wo)) * np.exp(0.02 * rng.standard_normal((n_samples, 1))))
    values = np.stack(values)
    # compile every program the timed runs use: a part of the batch can miss some (the lockstep's
    # programs for the last few rows), which the one timed run of the full benchmark then compiled
    fit_batch(values, wi, wo, channels=["Y"])
    t_batch, runs, res = median_time(lambda: fit_batch(values, wi, wo, channels=["Y"]), repeats)
    geo = numpy_geometry(wi, wo)
    grid_start = grid_start_fn(wi, wo)
    starts = [
        to_u(np.maximum(np.asarray(grid_start(jnp.asarray(values[k]))), 1e-8)[None], np.ones((1, 4), bool))[0]
        for k in range(loop_subset)
    ]
    t_loop, _, _ = median_time(
        lambda: [scipy_fit(starts[k], geo, values[k, :, 0]) for k in range(loop_subset)], max(1, repeats // 2)
    )
    per_fit = t_loop / loop_subset
    steps = float(np.mean(res.steps))
    # the BRDF's own cost: evaluate on all texels' directions at once, compiled
    ev = jax.jit(lambda w1, w2: bf.evaluate(bf.CookTorrance(m=0.2, kd=0.3, ks=0.5, n=1.5), w1, w2))
    big_wi, big_wo = (jnp.asarray(np.tile(x, (256, 1))) for x in (wi, wo))
    ev(big_wi, big_wo).block_until_ready()
    t_ev, _, _ = median_time(lambda: ev(big_wi, big_wo).block_until_ready(), repeats)
    return {
        "n_texels": n_texels,
        "n_samples": n_samples,
        "batch_s": t_batch,
        "batch_runs_s": runs,
        "converged": int(res.ok.sum()),
        "mean_steps": steps,
        "ns_per_sample_and_step": t_batch / (n_texels * n_samples * steps) * 1e9,
        "evaluate_ns_per_sample": t_ev / big_wi.shape[0] * 1e9,
        "scipy_per_fit_s": per_fit,
        "scipy_loop_extrapolated_s": per_fit * n_texels,
        "speedup_vs_scipy_loop": per_fit * n_texels / t_batch,
    }


# ---------------------------------------------------------------- (e) the command line's start-up
def bench_cli(repeats: int) -> dict:
    """``brdf-fit fit`` on a shipped Cornell RGB file with warm caches (the JAX compilation cache
    and the traced-program cache, both filled by a first run), against ``python -c "import jax"``:
    runs interleaved, medians; and cold, each run with a new, empty cache folder
    (``$BRDF_FIT_CACHE_DIR``)."""
    import subprocess
    import tempfile

    from data_loaders.paths import measured_data_dir, missing_data_hint

    # $BRDF_FIT_DATA, else the shared data beside the checkout (as the tests find them)
    root = measured_data_dir() or Path(__file__).resolve().parents[2] / "shared" / "data" / "measured"
    if not root.is_dir():
        return {"skipped": f"no measured data ({missing_data_hint()})"}
    path = root / "cornell-pcg" / "garnet_red_RGB.astm"
    if not path.is_file():
        return {"skipped": f"{path} is missing"}
    with tempfile.TemporaryDirectory() as tmp:
        fit_cmd = [sys.executable, "-m", "brdf_fit", "fit", str(path), "--out", tmp, "--force", "--quiet"]

        def run(cmd, cache: str | None = None):
            env = dict(os.environ)
            if cache is not None:
                env["BRDF_FIT_CACHE_DIR"] = cache
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            return time.perf_counter() - t0

        cold_t = []
        for k in range(repeats):  # a new, empty cache folder each: no compiled program to load
            cold_t.append(run(fit_cmd, cache=str(Path(tmp) / f"cold-cache-{k}")))
        run(fit_cmd)  # fills the caches
        jax_t, fit_t = [], []
        for _ in range(repeats):
            jax_t.append(run([sys.executable, "-c", "import jax"]))
            fit_t.append(run(fit_cmd))
    j, f, c = statistics.median(jax_t), statistics.median(fit_t), statistics.median(cold_t)
    return {"file": path.name, "import_jax_s": j, "cli_fit_s": f, "above_import_jax_s": f - j,
            "cold_cli_fit_s": c, "cold_above_import_jax_s": c - j,
            "import_jax_runs_s": jax_t, "cli_fit_runs_s": fit_t, "cold_cli_fit_runs_s": cold_t}  # fmt: skip


# ---------------------------------------------------------------- (c) the C++ peer, side by side
def find_ceres(given: str | None) -> Path | None:
    """The peer's binary: ``--ceres``, ``$BRDF_FIT_CERES``, or ``build/ceres/ct_ceres`` beside the
    checkout or in it (where ``../shared/peers/ceres/README.md`` builds it)."""
    root = Path(__file__).resolve().parents[1]
    for c in (
        given,
        os.environ.get("BRDF_FIT_CERES"),
        root.parent / "build/ceres/ct_ceres",
        root / "build/ceres/ct_ceres",
    ):
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return Path(c)
    return None


def run_ceres(binary: Path, mode: str, repeats: int) -> list[dict]:
    """Rows of ``ct_ceres MODE REPEATS`` (its table, whitespace-separated after its header line)."""
    import subprocess

    out = subprocess.run([str(binary), mode, str(repeats)], capture_output=True, text=True, check=True).stdout
    rows, header = [], None
    for line in out.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        if line.startswith("N ") or line.startswith("variant"):
            header = line.split()
            continue
        if mode == "single" and header and line.split()[0].isdigit():
            v = line.split()
            rows.append({"n": int(v[0]), "linear_solver": v[1], "threads": int(v[2]), "median_s": float(v[8]),
                         "iterations": int(v[4]), "final_cost": float(v[6])})  # fmt: skip
        elif mode == "loop" and "DENSE" in line:
            name, rest = line.split("DENSE", 1)
            rows.append({"variant": name.strip(), "total_s": float(rest.split()[1])})
    return rows


def peer_directions(rng: np.random.Generator, n: int, cos_min: float) -> np.ndarray:
    """The peer's directions: cos theta ~ U[cos_min, 1], phi ~ U[0, 2 pi), (n, 3)."""
    c, ph = rng.uniform(cos_min, 1.0, n), rng.uniform(0.0, 2 * np.pi, n)
    sn = np.sqrt(1 - c * c)
    return np.stack([sn * np.cos(ph), sn * np.sin(ph), c], axis=1)


def ceres_problem(n: int, seed: int = 11):
    """The peer's synthetic problem (its header): cos theta ~ U[0.05, 1] and phi ~ U[0, 2 pi) for wi
    and wo, truth m = 0.21, n = 1.55, kd = 0.3, ks = 0.6, 2 % log-normal noise (our own draws)."""
    rng = np.random.default_rng(seed)
    wi, wo = peer_directions(rng, n, 0.05), peer_directions(rng, n, 0.05)
    truth = bf.CookTorrance(m=0.21, kd=[0.3], ks=[0.6], n=1.55)
    return synthetic.measure(truth, wi, wo, ["Y"], noise={"lognormal": 0.02}, seed=seed)


def bench_ceres(binary: Path | None, repeats: int) -> dict:
    """fit() (automatic init, L2 like the peer) against Ceres LM from the peer's given start."""
    if binary is None:
        return {"ceres": "not built: see ../shared/peers/ceres/README.md (or pass --ceres)"}
    single = run_ceres(binary, "single", repeats)
    loop = run_ceres(binary, "loop", 1)
    out: dict = {"ceres_binary": str(binary), "ceres_single": single, "ceres_loop": loop, "ratios": {}}
    for n in (100_000, 1439):
        table = ceres_problem(n)
        fit(table, loss="l2")
        t_fit, runs, res = median_time(lambda table=table: fit(table, loss="l2"), repeats)
        best = min(r["median_s"] for r in single if r["n"] == n)
        out["ratios"][str(n)] = {"fit_s": t_fit, "fit_runs_s": runs, "fit_status": res.status,
                                 "ceres_best_s": best, "speedup_vs_ceres": best / t_fit}  # fmt: skip
    two_threads = [r["total_s"] for r in loop if r["variant"].startswith("2 std::threads")]
    # the peer's loop is 1,024 fits of 1,439 samples
    out["ceres_loop_per_fit_s"] = two_threads[0] / 1024 if two_threads else None
    return out


# ---------------------------------------------------------------- (f) the peer's texel recipe
def peer_texels(n_texels: int = 16384, n_samples: int = 64, seed: int = 777):
    """``ct_ceres texel``'s recipe (its source, runTexel): cos theta ~ U[0.1, 1], phi ~ U[0, 2 pi)
    for wi and wo of one shared geometry; per texel m ~ U(0.1, 0.5), n ~ U(1.3, 2.0),
    kd ~ U(0.05, 0.5), ks ~ U(0.2, 0.9); y = f * exp(0.02 N(0, 1)). Returns ``wi, wo, y (T, S, 1)``
    and the L2 cost at the truth per texel (our own draws, the peer's distributions)."""
    rng = np.random.default_rng(seed)
    wi, wo = peer_directions(rng, n_samples, 0.1), peer_directions(rng, n_samples, 0.1)
    lo, hi = np.array([0.1, 1.3, 0.05, 0.2]), np.array([0.5, 2.0, 0.5, 0.9])
    truth = lo + (hi - lo) * rng.random((n_texels, 4))
    f = np.stack(
        [
            np.asarray(bf.evaluate(bf.CookTorrance(m=t[0], n=t[1], kd=[t[2]], ks=[t[3]]), wi, wo))[:, 0]
            for t in truth
        ]
    )
    y = f * np.exp(0.02 * rng.standard_normal(f.shape))
    return wi, wo, y[..., None], 0.5 * np.sum((f - y) ** 2, axis=1)


def rgb_texels(n_texels: int = 4096, n_samples: int = 64, seed: int = 778):
    """:func:`peer_texels`'s recipe in three channels (kd and ks of each channel drawn on their
    own from the same ranges): ``wi, wo, y (T, S, 3)`` and the L2 cost at the truth per texel."""
    rng = np.random.default_rng(seed)
    wi, wo = peer_directions(rng, n_samples, 0.1), peer_directions(rng, n_samples, 0.1)
    m, n = rng.uniform(0.1, 0.5, n_texels), rng.uniform(1.3, 2.0, n_texels)
    kd, ks = rng.uniform(0.05, 0.5, (n_texels, 3)), rng.uniform(0.2, 0.9, (n_texels, 3))
    f = np.stack(
        [
            np.asarray(bf.evaluate(bf.CookTorrance(m=m[t], n=n[t], kd=list(kd[t]), ks=list(ks[t])), wi, wo))
            for t in range(n_texels)
        ]
    )
    y = f * np.exp(0.02 * rng.standard_normal(f.shape))
    return wi, wo, y, 0.5 * np.sum((f - y) ** 2, axis=(1, 2))


def bench_rgb_texels(n_texels: int, repeats: int) -> dict:
    """Per-texel fits of RGB texels (P = 8, the case of a captured colour texture): the first
    call (compiling every program of its shapes) and the warm runs, with the stages."""
    wi, wo, values, cost_truth = rgb_texels(n_texels)
    run = lambda: fit_batch(values, wi, wo, channels=["R", "G", "B"], loss="l2")  # noqa: E731
    t0 = time.perf_counter()
    res = run()
    first = time.perf_counter() - t0
    t_warm, runs, res = median_time(run, repeats)
    stages = lockstep_stages(values, wi, wo, ("R", "G", "B"))
    return {
        "n_texels": n_texels,
        "n_samples": int(values.shape[1]),
        "first_call_s": first,
        "fit_batch_s": t_warm,
        "fit_batch_runs_s": runs,
        "good": int(np.sum(res.cost <= 1.01 * cost_truth + 1e-12)),
        "mean_steps": float(np.mean(res.steps)),
        "stages_s": stages,
    }


def run_ceres_texel(binary: Path, repeats: int) -> dict:
    """``ct_ceres texel REPEATS``: its median wall time, mean iterations and good fits."""
    import subprocess

    out = subprocess.run(
        [str(binary), "texel", str(repeats)], capture_output=True, text=True, check=True
    ).stdout
    row = [line.split() for line in out.splitlines() if line and line.split()[0].isdigit()][-1]
    return {
        "texels": int(row[0]),
        "median_s": float(row[1]),
        "mean_iterations": float(row[3]),
        "good": int(row[4]),
    }


def lockstep_stages(values, wi, wo, channels=("Y",)) -> dict:
    """Seconds in each compiled stage of one fit_batch (each call waited for, so a little slower
    than the run it describes), and the number of calls."""
    from brdf_fit.fitting import _lockstep

    spent: dict[str, float] = {}

    def timed(name, fn):
        def run(*a, **k):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(*a, **k))
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
            spent[name + " calls"] = spent.get(name + " calls", 0) + 1
            return out

        return run

    saved = (
        _lockstep._programs,
        _lockstep._grid_starts,
        _lockstep._active_program,
        _lockstep._answer_program,
    )
    programs = saved[0]

    def _timed_programs(*a):
        progs = programs(*a)
        return progs._replace(segment=timed("steps", progs.segment), queue=timed("steps", progs.queue))

    _lockstep._programs = _timed_programs
    _lockstep._grid_starts = timed("start (grid)", saved[1])
    _lockstep._active_program = lambda spec: timed("active set", saved[2](spec))
    _lockstep._answer_program = lambda cfg: timed("answer", saved[3](cfg))
    try:
        t0 = time.perf_counter()
        fit_batch(values, wi, wo, channels=list(channels), loss="l2")
        spent["total"] = time.perf_counter() - t0
    finally:
        _lockstep._programs, _lockstep._grid_starts, _lockstep._active_program, _lockstep._answer_program = (
            saved
        )
    return spent


def step_program_size(n_samples: int) -> dict:
    """HLO size and compile time (with the fit programs' compiler options) of the lockstep work
    queue for a block of texels, and of the segment program for a full chunk of them."""
    from brdf_fit._compiler import compile_lowered
    from brdf_fit.fitting import _lockstep

    spec = ModelSpec(n_channels=1, loss="l2")
    rows = max(_lockstep.SMALL_CHUNK, _lockstep.CHUNK_VALUES // n_samples)
    block = _lockstep.QUEUE_BLOCK * rows
    wi, wo = synthetic.random_pairs(n_samples, seed=1)
    geom = _lockstep._geometry(jnp.asarray(wi), jnp.asarray(wo))
    progs = _lockstep._programs(spec, 1.01e-8, 1e-10)  # tolerances of its own: new programs

    def data(r):
        return _lockstep._Rows(
            y=jnp.ones((r, n_samples, 1)), sqrt_w=jnp.ones((r, n_samples, 1)),
            free=jnp.ones((r, 4), bool), fixed=jnp.zeros((r, 4)),
        )  # fmt: skip

    state = jax.tree_util.tree_map(
        lambda v: jnp.zeros((rows, *v.shape), v.dtype), progs.carry_shapes(4, jnp.zeros(0).dtype)
    )
    lowerings = {
        "queue": lambda: progs.queue.program.lower(
            jnp.zeros((block, 4)), geom, data(block), np.int32(block), np.int32(512), rows
        ),
        "segment": lambda: progs.segment.program.lower(
            jnp.zeros((rows, 4)), state, geom, data(rows), np.int32(512), np.int32(4)
        ),
    }
    out = {"rows_per_call": rows, "queue_block_rows": block}
    for name, lower in lowerings.items():
        lowered = lower()
        t0 = time.perf_counter()
        text = compile_lowered(lowered).as_text()
        out[name] = {
            "hlo_instructions": sum(1 for line in text.splitlines() if " = " in line),
            "hlo_chars": len(text),
            "compile_s": time.perf_counter() - t0,
        }
    return out


def bench_peer_texels(binary: Path | None, n_texels: int, repeats: int) -> dict:
    wi, wo, values, cost_truth = peer_texels(n_texels)
    t0 = time.perf_counter()
    fit_batch(values, wi, wo, channels=["Y"], loss="l2")
    first = time.perf_counter() - t0
    ours, peer = [], []
    for _ in range(repeats):  # interleaved: both sides see the same machine
        t0 = time.perf_counter()
        res = fit_batch(values, wi, wo, channels=["Y"], loss="l2")
        ours.append(time.perf_counter() - t0)
        if binary is not None:
            peer.append(run_ceres_texel(binary, 1))
    good = int(np.sum(res.cost <= 1.01 * cost_truth + 1e-12))
    out = {
        "n_texels": n_texels,
        "n_samples": values.shape[1],
        "fit_batch_s": statistics.median(ours),
        "fit_batch_runs_s": ours,
        "fit_batch_first_call_s": first,
        "fit_batch_good": good,
        "fit_batch_converged": int(np.sum(res.ok)),
        "fit_batch_mean_steps": float(np.mean(res.steps)),
        "stages_s": lockstep_stages(values, wi, wo),
        "step_program": step_program_size(values.shape[1]),
    }
    if peer:
        out["ceres_s"] = statistics.median(p["median_s"] for p in peer)
        out["ceres_runs_s"] = [p["median_s"] for p in peer]
        out["ceres_good"] = peer[-1]["good"]
        out["ceres_mean_iterations"] = peer[-1]["mean_iterations"]
        out["speedup_vs_ceres"] = out["ceres_s"] / out["fit_batch_s"]
    return out


def report_rgb(g: dict) -> list[str]:
    stages = {k: v for k, v in g["stages_s"].items() if not k.endswith("calls")}
    return [
        f"\n(g) per-texel RGB (the peer's recipe in three channels, P = 8), {g['n_texels']} x "
        f"{g['n_samples']}, L2: first call {g['first_call_s']:.1f} s, then {g['fit_batch_s']:.3f} s "
        f"(median of {len(g['fit_batch_runs_s'])}), {g['good']} within 1 % of the cost at the truth, "
        f"{g['mean_steps']:.1f} steps on average",
        "  stages: " + ", ".join(f"{k} {v:.3f} s" for k, v in stages.items()),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--tables", type=int, default=1024)
    ap.add_argument("--loop-subset", type=int, default=64, help="SciPy fits timed in (b), then extrapolated")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, default=Path("bench_fit.json"))
    ap.add_argument(
        "--ceres", default=None, help="the peer's ct_ceres binary (default: found beside the checkout)"
    )
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--only-texels", action="store_true", help="run (f) alone")
    ap.add_argument("--only-cli", action="store_true", help="run (e) alone")
    ap.add_argument("--only-rgb", action="store_true", help="run (g) alone")
    ap.add_argument("--rgb-texels", type=int, default=4096, help="RGB per-texel fits (g)")
    ap.add_argument("--texels", type=int, default=16384, help="per-texel fits (d): texels of 64 samples")
    args = ap.parse_args(argv)

    print(f"jax {jax.__version__} on {jax.devices()}, {os.cpu_count()} CPUs, float64")
    if args.only_texels:
        f = bench_peer_texels(find_ceres(args.ceres), args.texels, args.repeats)
        print(json.dumps(f, indent=1))
        args.json.write_text(json.dumps({"peer_texels": f}, indent=2) + "\n")
        return 0
    if args.only_cli:
        e = bench_cli(args.repeats)
        print(json.dumps(e, indent=1))
        args.json.write_text(json.dumps({"cli": e}, indent=2) + "\n")
        return 0
    if args.only_rgb:
        g = bench_rgb_texels(args.rgb_texels, args.repeats)
        print("\n".join(report_rgb(g)))
        args.json.write_text(json.dumps({"rgb_texels": g}, indent=2) + "\n")
        return 0
    a = bench_one(args.samples, args.repeats)
    b = None
    if not args.skip_batch:
        b = bench_batch(args.tables, min(args.loop_subset, args.tables), max(1, args.repeats // 2))
    c = bench_ceres(find_ceres(args.ceres), args.repeats)
    d = bench_texels(args.texels, 64, min(args.loop_subset, args.texels), max(1, args.repeats // 2))
    e = bench_cli(args.repeats)
    f = bench_peer_texels(find_ceres(args.ceres), args.texels, args.repeats)
    g = bench_rgb_texels(args.rgb_texels, args.repeats)
    print("\n".join(report(a, b, args.repeats)))
    if "ratios" in c:
        print(
            "\n(c) the C++ peer (Ceres LM from its given start, L2), side by side with fit() (automatic init)"
        )
        for n, r in c["ratios"].items():
            fit_ms, ceres_ms = r["fit_s"] * 1e3, r["ceres_best_s"] * 1e3
            print(
                f"  {int(n):>7,} samples: fit() {fit_ms:7.1f} ms, Ceres {ceres_ms:7.1f} ms (best of its "
                f"threads and solvers): {r['speedup_vs_ceres']:.2f}x (goal >= 3x at 100,000)"
            )
        if b is not None and c["ceres_loop_per_fit_s"]:
            ceres_s = c["ceres_loop_per_fit_s"] * b["n_tables"]
            ratio = ceres_s / b["batch_s"]
            c["batch_speedup_vs_ceres"] = ratio
            print(
                f"  fit_batch {b['n_tables']} x {b['n_samples']}: {b['batch_s']:.2f} s, Ceres 2 threads of "
                f"sequential fits {ceres_s:.2f} s: {ratio:.2f}x (goal >= 5x)"
            )
    else:
        print(f"\n(c) {c['ceres']}")
    subset = min(args.loop_subset, args.texels)
    print(
        f"\n(d) per-texel: {d['n_texels']} texels x {d['n_samples']} samples, fit_batch {d['batch_s']:.2f} s "
        f"({d['converged']} converged, {d['mean_steps']:.1f} LM steps on average) against a loop of scipy "
        f"fits {d['scipy_loop_extrapolated_s']:.1f} s (extrapolated from {subset}): "
        f"{d['speedup_vs_scipy_loop']:.0f}x (goal >= 200x); {d['ns_per_sample_and_step']:.0f} ns per sample "
        f"and LM step, against {d['evaluate_ns_per_sample']:.1f} ns per sample for evaluate"
    )

    if "skipped" in e:
        print(f"\n(e) brdf-fit fit start-up: skipped, {e['skipped']}")
    else:
        print(
            f"\n(e) brdf-fit fit {e['file']}, warm caches: {e['cli_fit_s']:.2f} s, python -c 'import jax' "
            f"{e['import_jax_s']:.2f} s: {e['above_import_jax_s']:.2f} s above it (goal <= 1.0 s); empty "
            f"caches: {e['cold_cli_fit_s']:.2f} s, {e['cold_above_import_jax_s']:.2f} s above it "
            "(goal <= 3.0 s)"
        )

    runs, first = len(f["fit_batch_runs_s"]), f["fit_batch_first_call_s"]
    print(
        f"\n(f) per-texel on the peer's recipe, {f['n_texels']} x {f['n_samples']}, L2: fit_batch "
        f"{f['fit_batch_s']:.3f} s (median of {runs}; first call {first:.1f} s), {f['fit_batch_good']} "
        f"within 1 % of the cost at the truth, {f['fit_batch_mean_steps']:.1f} steps on average"
    )
    if "ceres_s" in f:
        print(
            f"  Ceres texel mode {f['ceres_s']:.3f} s ({f['ceres_good']} good, "
            f"{f['ceres_mean_iterations']:.1f} iterations), interleaved: "
            f"{f['speedup_vs_ceres']:.2f}x (goal >= 5x)"
        )
    stages = {k: v for k, v in f["stages_s"].items() if not k.endswith("calls")}
    print("  stages: " + ", ".join(f"{k} {v:.3f} s" for k, v in stages.items()))
    sp = f["step_program"]
    sizes = {"queue": f"{sp['queue_block_rows']} rows a call", "segment": f"{sp['rows_per_call']} rows"}
    for name, what in sizes.items():
        print(
            f"  {name} program ({what}): {sp[name]['hlo_instructions']} HLO instructions, "
            f"compiled in {sp[name]['compile_s']:.2f} s"
        )

    print("\n".join(report_rgb(g)))

    doc = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "jax": jax.__version__,
        "cpus": os.cpu_count(),
        "one_material": a,
        "batch": b,
        "ceres": c,
        "texels": d,
        "cli": e,
        "peer_texels": f,
        "rgb_texels": g,
    }
    args.json.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
