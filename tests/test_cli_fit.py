"""``brdf-fit fit`` and ``brdf-fit demo``: files in, params.json out, failures said and not hidden."""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.cli import main
from brdf_fit.cli._args import parse_fix
from brdf_fit.cli._fit import enable_compilation_cache
from brdf_fit.fitting import _program_cache as program_cache
from brdf_fit.io._params import load_params
from data_loaders import synthetic

pytestmark = pytest.mark.usefixtures("program_cache_off")


@pytest.fixture(scope="module")
def rgb_file(measured):
    return measured / "cornell-pcg" / "krylon_blue_RGB.astm"


def test_fit_writes_params_json_with_provenance(rgb_file, tmp_path, capsys):
    assert main(["fit", str(rgb_file), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "status: converged" in out and "kd[R]" in out and "wrote" in out
    params, doc = load_params(tmp_path / "params.json")
    for key in (
        "model",
        "convention",
        "m",
        "n",
        "kd",
        "ks",
        "channels",
        "fresnel",
        "loss",
        "metrics",
        "status",
    ):
        assert key in doc
    assert doc["status"] == "converged" and doc["loss"] == "log" and doc["channels"] == ["R", "G", "B"]
    assert set(doc["stderr"]) == {"m", "n", "kd", "ks"} and len(doc["stderr"]["kd"]) == 3
    src = doc["source"]
    assert src["sha256"] == hashlib.sha256(rgb_file.read_bytes()).hexdigest()
    assert src["file_name"] == "krylon_blue_RGB.astm" and src["n_samples"] == 1439
    assert 0.05 < float(params.m) < 0.3 and doc["metrics"]["log_rms"] < 0.02
    # the values <= 0 of the file (943 < 0 in R, and zeros) are counted, per channel
    assert doc["nonpositive_values"]["per_channel"] == {"R": 945, "G": 3, "B": 3}
    assert doc["nonpositive_values"]["negative_per_channel"]["R"] == src["negative_values"] == 943
    assert "951 measured value(s) <= 0 (R 945, G 3, B 3)" in out
    assert doc["bound_intervals"] == {} and doc["held"] == {}


def test_existing_output_needs_force(rgb_file, tmp_path, capsys):
    target = tmp_path / "params.json"
    target.write_text("{}")
    assert main(["fit", str(rgb_file), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert target.read_text() == "{}"
    assert main(["fit", str(rgb_file), "--out", str(tmp_path), "--force", "--quiet"]) == 0
    assert json.loads(target.read_text())["status"] == "converged"


def test_fix_holds_a_parameter(rgb_file, tmp_path):
    assert main(["fit", str(rgb_file), "--out", str(tmp_path), "--fix", "n=1.5", "--quiet"]) == 0
    params, doc = load_params(tmp_path / "params.json")
    assert float(params.n) == 1.5 and doc["held"]["n"] == "fixed" and doc["stderr"]["n"] == 0.0


def test_spectral_file_defaults_to_linear_srgb_and_y_is_one_channel(measured, tmp_path):
    spectral = measured / "cornell-pcg" / "garnet_red.astm"
    assert main(["fit", str(spectral), "--out", str(tmp_path / "rgb"), "--quiet"]) == 0
    _, doc = load_params(tmp_path / "rgb" / "params.json")
    assert doc["channels"] == ["R", "G", "B"] and any("sRGB" in c for c in doc["source"]["conversions"])
    assert main(["fit", str(spectral), "--channels", "Y", "--out", str(tmp_path / "y"), "--quiet"]) == 0
    _, doc = load_params(tmp_path / "y" / "params.json")
    assert doc["channels"] == ["Y"] and doc["metrics"]["log_rms"] <= 1.02 * 0.0093  # DESIGN.md


def test_several_files_go_to_one_folder_each(measured, tmp_path):
    files = [str(measured / "cornell-pcg" / f"{n}_RGB.astm") for n in ("krylon_blue", "garnet_red")]
    assert main(["fit", *files, "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "krylon_blue_RGB" / "params.json").exists()
    assert (tmp_path / "garnet_red_RGB" / "params.json").exists()


def test_a_failed_fit_exits_one_and_says_why(tmp_path, capsys):
    wi, wo = synthetic.cornell_geometry()
    mirror = synthetic.measure(bf.CookTorrance(m=0.002, kd=[0.3], ks=[0.5], n=1.5), wi, wo, ["Y"],
                               noise={"lognormal": 0.02}, seed=2)  # fmt: skip
    path = mirror.save(tmp_path / "mirror.npz")
    # this fit needs ~100 steps; with 2 it ends at max_steps
    assert main(["fit", str(path), "--out", str(tmp_path / "o"), "--quiet", "--max-steps", "2"]) == 1
    err = capsys.readouterr().err
    assert "did not converge" in err and "params.failed.json" in err
    assert not (tmp_path / "o" / "params.json").exists()  # nothing an exporter would take for a result
    doc = json.loads((tmp_path / "o" / "params.failed.json").read_text())
    assert doc["status"] == "max_steps"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["fit", "no-such-file.astm"], "no-such-file.astm"),
        (["fit", "{rgb}", "--fix", "n"], "expected NAME=VALUE"),
        (["fit", "{rgb}", "--fix", "q=1"], "cannot fix 'q'"),
        (["fit", "{rgb}", "--channels", "Y"], "channels Y: only a spectral table can be converted"),
        (["fit", "{rgb}", "--channels", "spectral"], "not a spectrum"),
    ],
)
def test_bad_input_is_one_clear_line(rgb_file, tmp_path, capsys, argv, message):
    argv = [a.replace("{rgb}", str(rgb_file)) for a in argv] + ["--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]


def test_garbage_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.astm"
    bad.write_text("this is not a BRDF\n1,2,3\n")
    assert main(["fit", str(bad), "--out", str(tmp_path)]) == 2
    assert "bad.astm" in capsys.readouterr().err


def test_demo_recovers_the_truth(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "8 of 8 fitted parameters lie within 3 standard errors of the truth" in out
    params, doc = load_params(tmp_path / "params.json")
    assert doc["source"]["true_params"]["m"] == 0.13 and abs(float(params.m) - 0.13) < 0.01


def test_demo_takes_every_fit_flag(tmp_path, capsys):
    # --max-steps is one of the shared fit flags; the demo once parsed it and then ignored it.
    argv = ["demo", "--max-steps", "1", "--n-starts", "1", "--fix", "n=1.5", "--out", str(tmp_path)]
    assert main(argv) == 1
    # a fit that did not converge goes where brdf-fit fit puts it, not into params.json
    assert (tmp_path / "params.failed.json").exists() and not (tmp_path / "params.json").exists()
    captured = capsys.readouterr()
    assert "status max_steps" in captured.out and "max_steps = 1 steps" in captured.err
    assert re.search(r"^  n +1\.5 +fixed", captured.out, re.M)
    assert "of 7 fitted parameters" in captured.out


def test_parse_fix():
    assert parse_fix(["n=1.5", "kd=0.1,0.2,0.3", "ks[R]=0"]) == {
        "n": 1.5,
        "kd": [0.1, 0.2, 0.3],
        "ks[R]": 0.0,
    }
    with pytest.raises(BRDFFitError, match="not a number"):
        parse_fix(["n=glass"])


def test_compilation_cache_folder_and_switch(tmp_path, monkeypatch):
    import jax

    before = jax.config.jax_compilation_cache_dir
    try:
        monkeypatch.setenv("BRDF_FIT_CACHE_DIR", str(tmp_path / "cache"))
        assert enable_compilation_cache() == str(tmp_path / "cache")
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cache")
        assert program_cache.enabled() and (tmp_path / "cache" / "compiled").is_dir()
        monkeypatch.setenv("BRDF_FIT_CACHE_DIR", "off")
        assert enable_compilation_cache() is None
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
        program_cache.enable(None)


def test_program_cache_round_trips_a_program_through_the_disk(tmp_path):
    import jax.numpy as jnp

    program_cache.enable(tmp_path)
    calls = []

    def f(x, d):
        calls.append(1)  # counts traces
        return {"y": x * d["a"] + 1.0}

    x, d = jnp.arange(3.0), {"a": jnp.asarray(2.0)}
    first = program_cache.call("twice", "v1", f, x, d)
    assert len(list(tmp_path.glob("*.xla"))) == 1
    program_cache._LOADED.clear()  # a new process: the program comes from the file, not a trace
    n_traces = len(calls)
    second = program_cache.call("twice", "v1", f, x, d)
    assert len(calls) == n_traces
    np.testing.assert_array_equal(np.asarray(first["y"]), [1.0, 3.0, 5.0])
    np.testing.assert_array_equal(np.asarray(second["y"]), np.asarray(first["y"]))


def test_program_cache_keeps_a_program_that_returns_the_engines_result_types(tmp_path):
    """The engine returns NamedTuples (brdf_fit.fitting._engine.TableFit): their tree structure must
    survive the file (an eqx.Module's did not, and the cached program was dropped at each load)."""
    import jax.numpy as jnp

    from brdf_fit.fitting import _engine as engine

    program_cache.enable(tmp_path)
    program_cache._LOADED.clear()
    try:

        def f(x):
            m = engine.Metrics(*([x.sum()] * len(engine.Metrics._fields)))
            return engine.Diagnosis(r=x, jac=x[:, None], f=x + 1.0, metrics=m)

        x = jnp.arange(3.0)
        program_cache.call("typed", "v1", f, x)
        program_cache._LOADED.clear()  # a new process
        out = program_cache.call("typed", "v1", f, x)
        assert isinstance(out, engine.Diagnosis) and float(out.metrics.rms) == 3.0
        assert len(list(tmp_path.glob("*.xla"))) == 1  # not dropped as a program that does not run
    finally:
        program_cache.enable(None)


def test_a_program_traced_from_other_sources_is_not_reused(tmp_path, monkeypatch):
    import jax.numpy as jnp

    program_cache.enable(tmp_path)
    program_cache._LOADED.clear()
    try:
        x = jnp.arange(3.0)
        program_cache.call("edited", "v1", lambda v: v * 2.0, x)
        program_cache._LOADED.clear()
        # the same name, configuration and version, but the package's sources changed (an edited
        # checkout): the old program must not answer for the new code
        monkeypatch.setattr(program_cache, "source_digest", lambda: "other sources")
        out = program_cache.call("edited", "v1", lambda v: v * 3.0, x)
        np.testing.assert_array_equal(np.asarray(out), [0.0, 3.0, 6.0])
        assert len(list(tmp_path.glob("*.xla"))) == 2
    finally:
        program_cache.enable(None)


def test_a_program_with_custom_calls_is_run_but_not_stored(tmp_path):
    import jax.numpy as jnp

    program_cache.enable(tmp_path)
    program_cache._LOADED.clear()
    try:
        x = jnp.asarray([[2.0, 0.0], [0.0, 3.0]])
        # jnp.linalg.qr is a LAPACK call on CPU: a loaded executable with it would crash
        r = program_cache.call("qr", "v1", lambda a: jnp.linalg.qr(a)[1], x)
        np.testing.assert_allclose(np.abs(np.asarray(r)), [[2.0, 0.0], [0.0, 3.0]])
        assert list(tmp_path.glob("*.xla")) == []
    finally:
        program_cache.enable(None)


def test_the_cli_fit_of_one_table_is_stored_and_served_by_the_next_process(rgb_file, tmp_path):
    """The fit's programs for one table have no LAPACK call (EngineConfig.lapack), so the CLI
    stores them compiled, and a new process runs them from their files with the same answer."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, BRDF_FIT_CACHE_DIR=str(tmp_path / "cache"))
    params, stored = [], []
    for k in range(2):
        out = tmp_path / f"run{k}"
        cmd = [sys.executable, "-m", "brdf_fit", "fit", str(rgb_file), "--out", str(out), "--quiet"]
        subprocess.run(cmd, check=True, env=env, capture_output=True)
        params.append(json.loads((out / "params.json").read_text()))
        stored.append({p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache" / "compiled").glob("*.xla")})
    assert stored[0] and stored[1] == stored[0]  # read by the second process, none written again
    for key in ("m", "n", "kd", "ks", "cost"):
        assert params[1][key] == params[0][key]


@pytest.mark.parametrize("damage", ["truncated", "flipped", "empty"])
def test_a_damaged_cache_file_is_traced_anew(tmp_path, damage):
    import jax.numpy as jnp

    program_cache.enable(tmp_path)
    program_cache._LOADED.clear()
    try:
        x = jnp.arange(4.0)
        program_cache.call("damaged", "v1", lambda v: v * 3.0, x)
        (path,) = tmp_path.glob("*.xla")
        data = path.read_bytes()
        data = {
            "truncated": data[: len(data) // 3],
            "flipped": bytes(b ^ 0x5A if k % 7 == 0 else b for k, b in enumerate(data)),
            "empty": b"",
        }[damage]
        path.write_bytes(data)
        program_cache._LOADED.clear()  # a new process finds the damaged file
        np.testing.assert_array_equal(
            np.asarray(program_cache.call("damaged", "v1", lambda v: v * 3.0, x)), [0, 3, 6, 9]
        )
    finally:
        program_cache.enable(None)


def test_a_bad_file_among_several_is_refused_before_the_first_fit(rgb_file, tmp_path, capsys):
    png = tmp_path / "photo.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    out = tmp_path / "out"
    assert main(["fit", str(rgb_file), str(png), "--out", str(out), "--quiet"]) == 2
    assert "photo.png: this is a PNG image" in capsys.readouterr().err
    assert not out.exists()  # nothing was fitted or written
