"""Material maps from a captured texture (brdf_fit.fit_maps, brdf-fit fit-maps): maps against the
known maps a synthetic capture was rendered from, against fit_batch on the same texels, a killed
run resumed from its tiles, and the refusals."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.maps import STATUS_LEGEND
from brdf_fit.maps import _fit_maps as fm
from data_loaders import read_capture, synthetic, write_capture

H, W, K = 7, 10, 24
TILE = 25  # 2 rows of 10 texels per tile: 4 tiles, the last of one row


def _truth(seed: int = 3):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.15, 0.4, (H, W)), rng.uniform(0.1, 0.5, (H, W, 3)), rng.uniform(0.2, 0.8, (H, W, 3))


def _render(wi, wo, m, kd, ks):
    """BRDF values (H, W, K, 3) of the known maps, texel by texel through bf.evaluate."""
    out = np.zeros((H, W, K, 3))
    for y in range(H):
        for x in range(W):
            p = bf.CookTorrance(m=m[y, x], kd=list(kd[y, x]), ks=list(ks[y, x]), n=1.5)
            out[y, x] = np.asarray(bf.evaluate(p, wi, wo))
    return out


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    wi, wo = synthetic.random_pairs(K, seed=4)
    m, kd, ks = _truth()
    values = _render(wi, wo, m, kd, ks)
    values[3, 4, 2:] = np.nan  # texel (x 4, y 3): 2 images x 3 channels = 6 values for 8 parameters
    folder = tmp_path_factory.mktemp("capture")
    write_capture(folder, wi, wo, values, format="exr")
    return folder, (m, kd, ks)


@pytest.fixture(scope="module")
def maps(capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("maps")
    return bf.fit_maps(capture[0], out, tile_texels=TILE)


def test_the_reader_thread_holds_one_band_ahead_of_the_one_in_use():
    """_prefetch(depth=1): while the consumer uses band k, at most band k + 1 has been read."""
    import threading
    import time

    started, used = [], []
    lock = threading.Lock()

    def bands():
        for k in range(8):
            with lock:
                started.append(k)
            yield k

    ahead = []
    for k in fm._prefetch(bands()):
        time.sleep(0.02)  # the consumer is slower than the reader: the reader would run ahead
        with lock:
            ahead.append(max(started) - k)
        used.append(k)
    assert used == list(range(8))
    assert max(ahead) == 1  # overlapped (the next band was read meanwhile), and no further


def test_prefetch_hands_the_readers_error_to_the_consumer():
    def bands():
        yield 0
        raise ValueError("band 1 is unreadable")

    got = []
    with pytest.raises(ValueError, match="band 1 is unreadable"):
        for k in fm._prefetch(bands()):
            got.append(k)
    assert got == [0]


def test_maps_recover_the_maps_the_capture_was_rendered_from(capture, maps):
    _, (m, kd, ks) = capture
    status = maps.read("status")[..., 0]
    fitted = np.ones((H, W), bool)
    fitted[3, 4] = False
    assert np.all(status[fitted] == STATUS_LEGEND.index("converged"))
    assert status[3, 4] == STATUS_LEGEND.index("too_few_values")
    # float32 maps of a noise-free fit
    np.testing.assert_allclose(maps.read("m")[..., 0][fitted], m[fitted], rtol=1e-6)
    np.testing.assert_allclose(maps.read("kd")[fitted], kd[fitted], rtol=1e-5)
    np.testing.assert_allclose(maps.read("ks")[fitted], ks[fitted], rtol=1e-5)
    np.testing.assert_allclose(maps.read("n")[..., 0][fitted], 1.5, rtol=1e-5)
    assert np.all(np.isnan(maps.read("m")[3, 4])) and np.all(np.isnan(maps.read("kd")[3, 4]))


def test_manifest_names_every_map_file_and_the_status_legend(maps):
    doc = json.loads((maps.folder / "maps.json").read_text())
    assert doc == json.loads(json.dumps(maps.manifest))
    for name in ("m", "n", "kd", "ks", "m_stderr", "kd_stderr", "log_rms", "status"):
        assert (maps.folder / doc["maps"][name]).is_file(), name
    assert doc["status_legend"] == {str(i): s for i, s in enumerate(STATUS_LEGEND)}
    assert maps.read("kd").shape == (H, W, 3) and maps.read("m").shape == (H, W, 1)
    s = doc["summary"]
    assert s["texels"] == H * W
    assert s["counts"]["converged"] == H * W - 1 and s["counts"]["too_few_values"] == 1
    assert s["not_converged_box"] == {"x0": 4, "y0": 3, "x1": 4, "y1": 3}
    assert s["first_not_converged"] == [[4, 3]]
    for name, (expected_shape) in (("m", (H, W, 1)), ("kd", (H, W, 3)), ("status", (H, W, 3))):
        png = bf.io.read_png(maps.folder / doc["previews"][name])
        assert png.shape == expected_shape and png.dtype == np.uint8, name
    assert "x 4-4, y 3-3" in str(maps)


def test_maps_equal_fit_batch_of_the_same_texels(capture, maps):
    cap = read_capture(capture[0])
    values, valid = cap.read_rows(0, H)
    keep = valid.reshape(H * W, K, 3).sum(axis=(1, 2)) > 8
    res = bf.fit_batch(
        values.reshape(H * W, K, 3)[keep], cap.wi, cap.wo, weights=valid.reshape(H * W, K, 3)[keep],
        channels=list(cap.channels),
    )  # fmt: skip
    theta = np.concatenate([maps.read(k).reshape(H * W, -1) for k in ("m", "n", "kd", "ks")], axis=1)
    np.testing.assert_allclose(theta[keep], res.theta.astype(np.float32), rtol=1e-6)
    stderr = np.concatenate([maps.read(f"{k}_stderr").reshape(H * W, -1) for k in ("m", "n", "kd", "ks")], 1)
    np.testing.assert_allclose(stderr[keep], res.stderr_vector.astype(np.float32), rtol=1e-5)
    np.testing.assert_allclose(
        maps.read("log_rms").reshape(-1)[keep], res.metrics["log_rms"].astype(np.float32), rtol=1e-5
    )


def test_a_killed_run_goes_on_from_its_finished_tiles(capture, maps, tmp_path, monkeypatch):
    real, calls = fm.fit_tile, []

    def dies_after_two(*a, **k):
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a user's Ctrl-C
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(fm, "fit_tile", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        bf.fit_maps(capture[0], tmp_path, tile_texels=TILE)
    assert len(list((tmp_path / "tiles").glob("rows_*.npz"))) == 2
    assert not (tmp_path / "maps.json").exists() and not (tmp_path / "m.exr").exists()
    calls.clear()
    monkeypatch.setattr(fm, "fit_tile", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    again = bf.fit_maps(capture[0], tmp_path, tile_texels=TILE)
    assert len(calls) == 2  # the 4 tiles less the 2 finished
    assert again.summary["tiles_resumed"] == 2
    for name in maps.manifest["maps"]:
        np.testing.assert_array_equal(again.read(name), maps.read(name), err_msg=name)


def test_tiles_of_other_options_are_not_mixed_in(capture, tmp_path, monkeypatch):
    (tmp_path / "tiles").mkdir()
    record = {"capture_table_sha256": "0" * 64}
    (tmp_path / "tiles" / "run.json").write_text(json.dumps(record))
    with pytest.raises(BRDFFitError, match=r"holds tiles of another run \(differing: capture_table_sha256"):
        bf.fit_maps(capture[0], tmp_path, tile_texels=TILE)


def test_finished_maps_and_a_users_files_are_not_replaced_without_force(capture, maps, tmp_path):
    with pytest.raises(BRDFFitError, match=r"already holds maps \(maps.json\); give force=True"):
        bf.fit_maps(capture[0], maps.folder, tile_texels=TILE)
    mine = tmp_path / "m.exr"
    mine.write_bytes(b"the user's own file")
    with pytest.raises(BRDFFitError, match=r"m\.exr"):
        bf.fit_maps(capture[0], tmp_path, tile_texels=TILE)
    assert mine.read_bytes() == b"the user's own file"
    assert not (tmp_path / "tiles").exists()


def test_cli_fit_maps_writes_the_maps_and_refuses_to_replace_them(capture, maps, tmp_path, capsys):
    from brdf_fit.cli import main

    out = tmp_path / "cli"
    assert main(["fit-maps", str(capture[0]), "--out", str(out), "--tile-texels", str(TILE)]) == 0
    printed = capsys.readouterr().out
    assert "69 converged, 1 too_few_values" in printed and "maps.json" in printed
    again = bf.maps.MapsResult(out, json.loads((out / "maps.json").read_text()), 0)
    np.testing.assert_array_equal(again.read("m"), maps.read("m"))
    assert main(["fit-maps", str(capture[0]), "--out", str(out)]) == 2
    assert "already holds maps" in capsys.readouterr().err


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of two worker processes (one thread each), and its client."""
    import distributed

    workers = {"n_workers": 2, "processes": True, "threads_per_worker": 1, "dashboard_address": None}
    with distributed.LocalCluster(**workers) as c, distributed.Client(c) as client:
        yield client


def test_maps_on_a_dask_cluster_equal_the_in_process_maps(capture, maps, cluster, tmp_path):
    res = bf.fit_maps(capture[0], tmp_path, tile_texels=TILE, scheduler=cluster)
    assert (tmp_path / "tiles.zarr" / "zarr.json").is_file() and not (tmp_path / "tiles").exists()
    assert res.manifest["maps"] == maps.manifest["maps"]
    for name in maps.manifest["maps"]:
        np.testing.assert_array_equal(res.read(name), maps.read(name), err_msg=name)
    assert res.summary["counts"] == maps.summary["counts"]


def test_cli_fit_maps_on_a_scheduler_gives_the_in_process_maps(capture, maps, cluster, tmp_path):
    from brdf_fit.cli import main

    out = tmp_path / "cli"
    args = ["fit-maps", str(capture[0]), "--out", str(out), "--tile-texels", str(TILE), "--quiet"]
    assert main([*args, "--scheduler", cluster.scheduler.address]) == 0
    assert (out / "tiles.zarr").is_dir()
    again = bf.maps.MapsResult(out, json.loads((out / "maps.json").read_text()), 0)
    for name in maps.manifest["maps"]:
        np.testing.assert_array_equal(again.read(name), maps.read(name), err_msg=name)


def test_a_worker_killed_in_mid_run_loses_no_tile(cluster, tmp_path):
    import os
    import signal
    import threading

    import zarr

    # a taller capture of the same texel shape (one row of 10 texels per tile, 40 tiles), so that
    # most tiles are still to run when a worker dies after the first
    rows = 40
    wi, wo = synthetic.random_pairs(K, seed=4)
    rng = np.random.default_rng(5)
    values = np.stack([_render(wi, wo, *_truth(seed)) for seed in range(-(-rows // H))])
    values = values.reshape(-1, W, K, 3)[:rows] * np.exp(0.01 * rng.standard_normal((rows, W, K, 3)))
    write_capture(tmp_path / "capture", wi, wo, values, format="exr")
    reference = bf.fit_maps(tmp_path / "capture", tmp_path / "in_process", tile_texels=W)
    store, killed = tmp_path / "dask" / "tiles.zarr", []
    victim = min(cluster.run(os.getpid).values())  # a worker process, killed as by the OOM killer

    def kill_one_worker_after_the_first_tile():
        for _ in range(4000):
            try:
                done = int(np.sum(zarr.open_group(str(store), mode="r")["done"][:]))
            except (FileNotFoundError, KeyError):  # the store is still being created
                done = 0
            if done:
                os.kill(victim, signal.SIGKILL)
                killed.append(done)
                return
            threading.Event().wait(0.02)

    killer = threading.Thread(target=kill_one_worker_after_the_first_tile)
    killer.start()
    res = bf.fit_maps(tmp_path / "capture", tmp_path / "dask", tile_texels=W, scheduler=cluster)
    killer.join()
    assert killed and killed[0] < rows // 2, killed  # the worker died with most tiles to run
    assert res.summary["tiles"] == rows and res.summary["counts"] == reference.summary["counts"]
    for name in reference.manifest["maps"]:
        np.testing.assert_array_equal(res.read(name), reference.read(name), err_msg=name)


_MALLOC_PROBE = """
import ctypes, sys
from brdf_fit.maps._dask import array_malloc

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
                 "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
changed = array_malloc() if sys.argv[1] == "fix" else False
before = libc.mallinfo2().hblks
block = libc.malloc(4 * 2**20)  # a fit's array of 4 MiB
print(changed, libc.mallinfo2().hblks - before)
libc.free(block)
"""


@pytest.mark.skipif(
    sys.platform != "linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc only"
)
def test_a_dask_workers_malloc_keeps_a_fits_arrays_on_the_heap():
    """A Dask nanny's MALLOC_TRIM_THRESHOLD_ maps every block above 128 KiB anew (counted by
    glibc's mallinfo2 as an mmapped block); array_malloc puts a fit's 4 MiB back on the heap."""
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = {
        mode: subprocess.run(
            [sys.executable, "-c", _MALLOC_PROBE, mode], env=env, capture_output=True, text=True, check=True
        ).stdout.split()
        for mode in ("as-started", "fix")
    }
    assert out["as-started"] == ["False", "1"]  # mapped: the slow path the fix removes
    assert out["fix"] == ["True", "0"]
    # not started by a nanny: left as it is
    plain = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    probe = subprocess.run(
        [sys.executable, "-c", _MALLOC_PROBE, "fix"], env=plain, capture_output=True, text=True, check=True
    )
    assert probe.stdout.split()[0] == "False"
