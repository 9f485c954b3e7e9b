"""Benchmark ``fit_maps``: a synthetic capture rendered from known maps, end to end against the
bare ``fit_batch`` on the same texels in memory.

(a) Rate: ``brdf_fit.fit_maps`` (read the capture, fit, write the maps) on an S x S capture of K
    OpenEXR images, against ``fit_batch`` on the same texels held in memory, in tiles of the same
    size; runs interleaved, medians. The goal: the end-to-end rate at least 0.8 of the bare one
    (reading, tiling and writing cost at most 20 %).
(b) Accuracy: the maps against the known maps the capture was rendered from (m ~ U(0.1, 0.4),
    n = 1.5, kd ~ U(0.05, 0.5) and ks ~ U(0.2, 0.9) per channel, independent per texel), with 2 %
    multiplicative noise: the median absolute error of m, the median relative errors of kd and
    ks, and the fraction converged. Goals: below 0.005, 2 %, 2 %, and at least 99 %.
    The capture's 64 images are a designed one (``data_loaders.synthetic.half_diff_pairs``: half
    angles dense near the lobe's peak, difference angles out to 80 deg). A contrast row fits a
    small capture of 64 random direction pairs (no goal): with a single pair within 16 deg of the
    lobe's peak, a lobe of m ~ 0.1 is seen by one sample and n trades against ks, which the
    statuses and standard errors report.
(c) Peak memory: the peak resident memory a fresh process adds while it runs ``fit_maps`` on
    captures of several sizes (``--memory-sizes``, squares or ``WxH``), against the peak a fresh
    process adds while it fits one tile with ``fit_batch`` from memory (one tile's working set);
    medians of ``--memory-repeats`` processes each. The goal: at most twice that, whatever the
    texture's size.
(d) With ``--dask``: ``fit_maps`` on a ``distributed.LocalCluster`` of 1 and of 2 worker
    processes (one thread each) against the in-process run on the same capture, runs interleaved
    after a run that compiles on every worker; medians. The goal: 2 workers within 15 % of the
    in-process rate.

Prints a table and writes JSON (``--json``, default ``bench_maps.json`` in the current folder;
``bench_*.json`` is git-ignored). Run: ``python scripts/bench_maps.py`` (about ten minutes at the
defaults; ``--size 256`` for a quick look).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TILE_TEXELS = 16384


def known_maps(size: int, channels: int, seed: int = 11) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "m": rng.uniform(0.1, 0.4, (size, size)),
        "kd": rng.uniform(0.05, 0.5, (size, size, channels)),
        "ks": rng.uniform(0.2, 0.9, (size, size, channels)),
    }


def render(
    maps: dict[str, np.ndarray], wi: np.ndarray, wo: np.ndarray, noise: float, seed: int = 12
) -> np.ndarray:
    """BRDF values (S, S, K, C) of the maps through brdf_fit.evaluate, with multiplicative noise."""
    import jax
    import jax.numpy as jnp

    import brdf_fit as bf

    @jax.jit
    def one_row(m, kd, ks):
        return jax.vmap(lambda a, b, c: bf.evaluate(bf.CookTorrance(m=a, kd=b, ks=c, n=1.5), wi, wo))(
            m, kd, ks
        )

    height, width = maps["m"].shape
    rng = np.random.default_rng(seed)
    out = np.empty((height, width, wi.shape[0], maps["kd"].shape[-1]))
    for y in range(height):
        out[y] = np.asarray(
            one_row(jnp.asarray(maps["m"][y]), jnp.asarray(maps["kd"][y]), jnp.asarray(maps["ks"][y]))
        )
    return out * np.exp(noise * rng.standard_normal(out.shape))


def geometry(kind: str, images: int) -> tuple[np.ndarray, np.ndarray]:
    """The capture's direction pairs: ``"design"`` (64 images, :func:`half_diff_pairs`) or
    ``"random"`` (``images`` uniform pairs)."""
    from data_loaders import synthetic

    if kind == "random":
        return synthetic.random_pairs(images, seed=13)
    if images != 64:
        raise SystemExit(f"--images {images}: the designed capture has 64 images (give --geometry random)")
    return synthetic.half_diff_pairs()


def make_capture(
    folder: Path, size: int | tuple[int, int], images: int, channels: int, noise: float, kind: str = "design"
) -> dict[str, np.ndarray]:
    """Render a capture of known maps into ``folder``; ``size`` is a side or (width, height)."""
    from data_loaders import write_capture

    width, height = (size, size) if isinstance(size, int) else size
    wi, wo = geometry(kind, images)
    maps = {k: v[:height] for k, v in known_maps(width, channels).items()}
    write_capture(folder, wi, wo, render(maps, wi, wo, noise), format="exr")
    return maps


def bare_fit(capture_folder: Path) -> float:
    """fit_batch on the capture's texels, read into memory first (not timed), in tiles of
    TILE_TEXELS texels: the wall time of the fits alone."""
    import brdf_fit as bf
    from data_loaders import read_capture

    cap = read_capture(capture_folder)
    values, valid = cap.read_rows(0, cap.height)
    k, c = cap.n_images, len(cap.channels)
    y = values.reshape(-1, k, c)
    w = valid.reshape(-1, k, c).astype(float)
    rows = max(1, TILE_TEXELS // cap.width) * cap.width
    t0 = time.perf_counter()
    for i in range(0, y.shape[0], rows):
        bf.fit_batch(y[i : i + rows], cap.wi, cap.wo, weights=w[i : i + rows], channels=list(cap.channels))
    return time.perf_counter() - t0


def maps_fit(capture_folder: Path, out: Path, scheduler=None) -> tuple[float, object]:
    import brdf_fit as bf

    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    res = bf.fit_maps(capture_folder, out, tile_texels=TILE_TEXELS, scheduler=scheduler)
    return time.perf_counter() - t0, res


def accuracy(res, truth: dict[str, np.ndarray]) -> dict:
    status = res.read("status")[..., 0]
    ok = status == 0
    m = res.read("m")[..., 0]
    out = {
        "status_counts": res.summary["counts"],
        "converged_fraction": float(ok.mean()),
        "median_abs_error_m": float(np.median(np.abs(m - truth["m"])[ok])),
    }
    for name in ("kd", "ks"):
        rel = np.abs(res.read(name) / truth[name] - 1)[ok]
        out[f"median_rel_error_{name}"] = float(np.median(rel))
    return out


# ---------------------------------------------------------------- (c) peak memory, in fresh processes
def _rss_peak_kb() -> int:
    """The process's peak resident memory since the last :func:`_reset_rss_peak` (Linux VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise RuntimeError("no VmHWM in /proc/self/status")


def _reset_rss_peak() -> None:
    """Reset VmHWM to the current resident size (Linux >= 4.0: "5" to /proc/self/clear_refs)."""
    Path("/proc/self/clear_refs").write_text("5")


def child(mode: str, capture_folder: str, out: str) -> None:
    """Run one job and print the peak resident memory it added above the memory at its start
    (after imports and compilation), in MB."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import brdf_fit as bf
    from data_loaders import read_capture

    cap = read_capture(capture_folder)
    # the programs compiled on a tiny tile first: compilation's memory is not the tile's
    values, valid = cap.read_rows(0, 1)
    k, c = cap.n_images, len(cap.channels)
    bf.fit_batch(
        values.reshape(-1, k, c)[:4], cap.wi, cap.wo, weights=valid.reshape(-1, k, c)[:4].astype(float)
    )
    import gc

    gc.collect()
    _reset_rss_peak()
    base = _rss_peak_kb()
    if mode == "tile":
        rows = max(1, TILE_TEXELS // cap.width)
        values, valid = cap.read_rows(0, rows)
        bf.fit_batch(values.reshape(-1, k, c), cap.wi, cap.wo, weights=valid.reshape(-1, k, c).astype(float))
    else:
        bf.fit_maps(capture_folder, out, tile_texels=TILE_TEXELS, force=True)
    peak = _rss_peak_kb()
    print(json.dumps({"added_mb": (peak - base) / 1024, "base_mb": base / 1024}))


def run_child(mode: str, capture_folder: Path, out: Path) -> dict:
    cmd = [sys.executable, __file__, "--child", mode, str(capture_folder), str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def save(path: Path, report: dict) -> None:
    """The report so far (a long run stopped part way keeps what it measured)."""
    path.write_text(json.dumps(report, indent=1))


def parse_size(text: str) -> tuple[int, int]:
    """``"1024"`` or ``"4096x128"`` as (width, height)."""
    w, _, h = text.lower().partition("x")
    try:
        width, height = int(w), int(h or w)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"size {text!r}: expected a side or WxH, e.g. 1024 or 4096x128"
        ) from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected positive sides")
    return width, height


def memory(args, tmp: Path) -> dict:
    """(c): the medians of ``args.memory_repeats`` fresh processes per size and mode."""
    out = {}
    for width, height in args.memory_sizes:
        folder = tmp / f"mem{width}x{height}"
        make_capture(folder, (width, height), args.images, args.channels, noise=0.02, kind=args.geometry)
        tile, whole = [], []
        for _ in range(args.memory_repeats):  # interleaved: the machine's state moves
            tile.append(run_child("tile", folder, tmp / "mem_maps")["added_mb"])
            whole.append(run_child("maps", folder, tmp / "mem_maps")["added_mb"])
        t, w = statistics.median(tile), statistics.median(whole)
        out[f"{width}x{height}"] = {"tile_added_mb": t, "fit_maps_added_mb": w, "ratio": w / max(t, 1e-9),
                                    "tile_runs_mb": tile, "fit_maps_runs_mb": whole}  # fmt: skip
        shutil.rmtree(folder)
    return out


def dask_rates(args, capture: Path, tmp: Path) -> dict:
    """(d): in-process against LocalClusters of 1 and 2 workers, interleaved, medians."""
    import distributed

    texels = args.size * args.size
    out: dict = {}
    runs: dict[str, list[float]] = {"in_process": []}
    for workers in (1, 2):
        spec = {"n_workers": workers, "processes": True, "threads_per_worker": 1, "dashboard_address": None}
        with distributed.LocalCluster(**spec) as cluster, distributed.Client(cluster) as client:
            t0 = time.perf_counter()
            maps_fit(capture, tmp / "dask", scheduler=client)  # every worker compiles here
            out[f"first_run_{workers}_workers_s"] = time.perf_counter() - t0
            key = f"{workers}_workers"
            runs[key] = []
            for _ in range(args.repeats):
                runs["in_process"].append(maps_fit(capture, tmp / "inproc")[0])
                runs[key].append(maps_fit(capture, tmp / "dask", scheduler=client)[0])
    for key, ts in runs.items():
        med = statistics.median(ts)
        out[key] = {"median_s": med, "texels_per_s": texels / med, "runs_s": ts}
    inproc = out["in_process"]["median_s"]
    for workers in (1, 2):
        out[f"{workers}_workers"]["rate_vs_in_process"] = inproc / out[f"{workers}_workers"]["median_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=1024, help="texels per side of the capture (a)-(b)")
    ap.add_argument("--images", type=int, default=64)
    ap.add_argument("--channels", type=int, choices=(1, 3), default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--geometry", choices=("design", "random"), default="design", help="the capture's directions"
    )
    ap.add_argument("--contrast-size", type=int, default=128, help="side of (b)'s random-pairs row (0: none)")
    sizes = [(256, 256), (1024, 1024), (4096, 128)]
    ap.add_argument("--memory-sizes", type=parse_size, nargs="+", default=sizes, help="(c): sides or WxH")
    ap.add_argument("--memory-repeats", type=int, default=3)
    ap.add_argument("--dask", action="store_true", help="run (d), the Dask path")
    ap.add_argument("--json", type=Path, default=Path("bench_maps.json"))
    ap.add_argument("--only-memory", action="store_true", help="run (c) alone")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    import jax

    jax.config.update("jax_enable_x64", True)
    cache = tempfile.TemporaryDirectory(prefix="bench_maps_jax_cache_")
    # a compilation cache, as the CLI has: fit_maps hands it to the Dask workers, so that a worker
    # which did not run a tile of the warm-up loads the programs instead of compiling them in a timed run
    jax.config.update("jax_compilation_cache_dir", cache.name)

    report: dict = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
    }
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.only_memory:
            t0 = time.perf_counter()
            capture = tmp / "capture"
            truth = make_capture(
                capture, args.size, args.images, args.channels, noise=0.02, kind=args.geometry
            )
            report["render_s"] = time.perf_counter() - t0
            texels = args.size * args.size
            maps_fit(capture, tmp / "warm")  # compiles every program the timed runs use
            bare_t, maps_t, res = [], [], None
            for _ in range(args.repeats):
                bare_t.append(bare_fit(capture))
                t, res = maps_fit(capture, tmp / "maps")
                maps_t.append(t)
            b, m = statistics.median(bare_t), statistics.median(maps_t)
            report["rate"] = {
                "size": args.size, "images": args.images, "channels": args.channels,
                "geometry": args.geometry, "tile_texels": TILE_TEXELS,
                "bare_fit_batch_s": b, "fit_maps_s": m, "bare_runs_s": bare_t, "fit_maps_runs_s": maps_t,
                "bare_texels_per_s": texels / b, "fit_maps_texels_per_s": texels / m, "rate_ratio": b / m,
            }  # fmt: skip
            report["accuracy"] = accuracy(res, truth)
            save(args.json, report)
            if args.contrast_size:
                folder = tmp / "random_pairs"
                truth = make_capture(folder, args.contrast_size, 64, args.channels, noise=0.02, kind="random")
                report["accuracy_random_pairs"] = {
                    "size": args.contrast_size,
                    **accuracy(maps_fit(folder, tmp / "random_maps")[1], truth),
                }
            if args.dask:
                report["dask"] = dask_rates(args, capture, tmp)
                save(args.json, report)
        report["memory"] = memory(args, tmp)

    if not args.only_memory:
        r, a = report["rate"], report["accuracy"]
        print(
            f"fit_maps, {args.size} x {args.size} texels x {args.images} images x "
            f"{args.channels} channels (EXR)"
        )
        print(f"{'':34s}{'s':>10s}{'texels/s':>12s}")
        print(
            f"{'bare fit_batch (in memory)':34s}{r['bare_fit_batch_s']:10.2f}{r['bare_texels_per_s']:12.0f}"
        )
        print(f"{'fit_maps (read, fit, write)':34s}{r['fit_maps_s']:10.2f}{r['fit_maps_texels_per_s']:12.0f}")
        print(f"rate ratio fit_maps / bare: {r['rate_ratio']:.3f}  (goal >= 0.8)")
        for key, label in (
            ("accuracy", f"{args.geometry} capture"),
            ("accuracy_random_pairs", "random pairs"),
        ):
            if key not in report:
                continue
            a = report[key]
            goal = key == "accuracy"
            print(
                f"accuracy, {label} (2 % noise): median |m err| {a['median_abs_error_m']:.5f}"
                f"{' (goal < 0.005)' if goal else ''}, "
                f"median kd rel err {100 * a['median_rel_error_kd']:.2f} %, "
                f"ks {100 * a['median_rel_error_ks']:.2f} %{' (goal < 2 %)' if goal else ''}, "
                f"converged {100 * a['converged_fraction']:.2f} %{' (goal >= 99 %)' if goal else ''}; "
                f"statuses {a['status_counts']}"
            )
        if "dask" in report:
            d = report["dask"]
            print(f"{'Dask LocalCluster':34s}{'s':>10s}{'texels/s':>12s}{'/ in-process':>14s}")
            for key in ("in_process", "1_workers", "2_workers"):
                v = d[key]
                ratio = f"{v['rate_vs_in_process']:14.3f}" if "rate_vs_in_process" in v else ""
                print(f"{key.replace('_', ' '):34s}{v['median_s']:10.2f}{v['texels_per_s']:12.0f}{ratio}")
            print(
                f"first runs (compiling on the workers): 1 worker {d['first_run_1_workers_s']:.1f} s, "
                f"2 workers {d['first_run_2_workers_s']:.1f} s; goal: 2 workers >= 0.85 of in-process"
            )
    for size, v in report["memory"].items():
        print(
            f"peak memory added, {size}: fit_maps {v['fit_maps_added_mb']:.0f} MB, "
            f"one tile's fit_batch {v['tile_added_mb']:.0f} MB, ratio {v['ratio']:.2f} (goal <= 2)"
        )
    save(args.json, report)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
