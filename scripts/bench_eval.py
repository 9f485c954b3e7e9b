"""Throughput of jitted ``brdf_fit.evaluate`` against NumPy and against a plain memory copy.

All three run in one process, interleaved, on the same 4 million direction pairs; each timing is
the median of several runs after a warm-up (and, for JAX, after compilation). The memory copy
moves the bytes the evaluation must read (wi and wo) from one preallocated array to another with
``np.copyto``: the speed of light for a function that streams its inputs once. A second column
times ``src.copy()``, which allocates its result as every JAX call must: a fresh buffer above
glibc's mmap threshold (32 MB) is new pages from the kernel each call, and those page faults cost
as much as the copy itself. ``evaluate_into`` streams into one donated buffer instead, as
``np.copyto`` does into its preallocated destination: the like-for-like comparison with the copy.

    python scripts/bench_eval.py [--n 4000000] [--repeats 7] [--json bench_eval.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import brdf_fit as bf  # noqa: E402


def numpy_cook_torrance(wi, wo, m, kd, ks, n):
    """The same formula as brdf_fit.evaluate (plain form, exact Fresnel), vectorised NumPy."""
    ci, co = wi[:, 2], wo[:, 2]
    h = wi + wo
    len2 = np.einsum("ij,ij->i", h, h)
    inv = 1.0 / np.sqrt(len2)
    hz = h[:, 2]
    tan2 = (h[:, 0] ** 2 + h[:, 1] ** 2) / (hz * hz)
    cos2 = hz * hz / len2
    cos_h = hz * inv
    oh = np.einsum("ij,ij->i", wo, h) * inv
    d = np.exp(-tan2 / (m * m)) / (np.pi * m * m * cos2 * cos2)
    g = np.minimum(1.0, 2.0 * cos_h * np.minimum(ci, co) / oh)
    eta = 1.0 / n
    c = eta * oh
    g2 = c * c + (1 - eta) * (1 + eta)
    gg = np.sqrt(np.maximum(g2, 0))
    a = (gg - c) / (gg + c)
    b = (c * (gg + c) - eta * eta) / (c * (gg - c) + eta * eta)
    f = np.where(g2 <= 0, 1.0, 0.5 * a * a * (1 + b * b))
    spec = f * d * g / (4 * ci * co)
    valid = (ci > 0) & (co > 0)
    return np.where(valid[:, None], kd / np.pi + spec[:, None] * ks, 0.0)


def directions(n, dtype, seed=0):
    rng = np.random.default_rng(seed)

    def hemi():
        z = rng.uniform(0, 1, n)
        phi = rng.uniform(0, 2 * np.pi, n)
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1).astype(dtype)

    return hemi(), hemi()


def interleaved_medians(fns: dict, repeats: int) -> dict:
    """Median wall time of each callable, timed in turn within each round (after one warm-up
    round), so that load from other jobs on a shared machine hits all of them alike."""
    for fn in fns.values():
        fn()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def bench_dtype(dtype, n: int, repeats: int) -> dict:
    """One row of the table: JAX, NumPy and memory copy for one dtype, side by side."""
    kd, ks = np.array([0.5, 0.3, 0.1]), np.array([0.3, 0.3, 0.3])
    wi, wo = directions(n, dtype)
    p = bf.CookTorrance(m=0.2, kd=kd, ks=ks, n=1.5)
    p = jax.tree_util.tree_map(lambda x: x.astype(dtype) if hasattr(x, "astype") else x, p)
    f = jax.jit(bf.evaluate)
    jwi, jwo = jax.device_put(wi), jax.device_put(wo)
    t0 = time.perf_counter()
    f(p, jwi, jwo).block_until_ready()
    compile_s = time.perf_counter() - t0
    src = np.concatenate([wi, wo], axis=1)
    dst = np.empty_like(src)
    buffer = [bf.evaluate_into(p, jwi, jwo)]

    def into():
        buffer[0] = bf.evaluate_into(p, jwi, jwo, buffer[0])
        buffer[0].block_until_ready()

    into()  # compiles the donating program
    med = interleaved_medians(
        {
            "jax": lambda: f(p, jwi, jwo).block_until_ready(),
            "into": into,
            "copy": lambda: np.copyto(dst, src),
            "alloc": lambda: src.copy(),
        },
        repeats,
    )
    t_jax, t_into, t_copy, t_alloc = med["jax"], med["into"], med["copy"], med["alloc"]
    args = (wi, wo, dtype(0.2), kd.astype(dtype), ks.astype(dtype), dtype(1.5))
    t_np = interleaved_medians({"numpy": lambda: numpy_cook_torrance(*args)}, max(3, repeats // 2))["numpy"]
    # Same answers (the NumPy path is an independent implementation of the same formula).
    err = float(
        np.max(
            np.abs(
                np.asarray(f(p, jwi, jwo))[:10000]
                - numpy_cook_torrance(wi[:10000], wo[:10000], 0.2, kd, ks, 1.5)
            )
            / (np.abs(numpy_cook_torrance(wi[:10000], wo[:10000], 0.2, kd, ks, 1.5)) + 1e-6)
        )
    )
    name = np.dtype(dtype).name
    return dict(
        dtype=name,
        n=n,
        compile_s=compile_s,
        jax_s=t_jax,
        numpy_s=t_np,
        copy_s=t_copy,
        alloc_copy_s=t_alloc,
        jax_samples_per_s=n / t_jax,
        numpy_samples_per_s=n / t_np,
        copy_samples_per_s=n / t_copy,
        into_s=t_into,
        jax_over_copy=(n / t_jax) / (n / t_copy),
        into_over_copy=t_copy / t_into,
        into_equals_evaluate=bool(np.array_equal(np.asarray(buffer[0]), np.asarray(f(p, jwi, jwo)))),
        jax_over_alloc_copy=t_alloc / t_jax,
        jax_over_numpy=t_np / t_jax,
        max_rel_diff_vs_numpy=err,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4_000_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default="bench_eval.json")
    args = ap.parse_args()
    n = args.n
    rows = []
    for dtype in (np.float32, np.float64):
        rows.append(bench_dtype(dtype, n, args.repeats))
    print(f"evaluate() throughput, {n:,} direction pairs, 3 channels; medians of {args.repeats} runs")
    print(
        f"{'dtype':8} {'jax Msamp/s':>12} {'numpy Msamp/s':>14} {'copy Msamp/s':>13} "
        f"{'jax/copy':>9} {'into/copy':>10} {'jax/alloc-copy':>15} {'jax/numpy':>10} {'compile s':>10}"
    )
    for r in rows:
        print(
            f"{r['dtype']:8} {r['jax_samples_per_s'] / 1e6:12.1f} {r['numpy_samples_per_s'] / 1e6:14.1f} "
            f"{r['copy_samples_per_s'] / 1e6:13.1f} {r['jax_over_copy']:9.2f} {r['into_over_copy']:10.2f} "
            f"{r['jax_over_alloc_copy']:15.2f} {r['jax_over_numpy']:10.1f} {r['compile_s']:10.2f}"
        )
    meta = dict(
        jax=jax.__version__,
        numpy=np.__version__,
        machine=platform.machine(),
        devices=[str(d) for d in jax.devices()],
    )
    with open(args.json, "w") as fh:
        json.dump(dict(meta=meta, rows=rows), fh, indent=2)
    print("jax: evaluate (a fresh output each call); into: evaluate_into, one donated output buffer")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
