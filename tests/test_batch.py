"""Batched fits: the same answers as one fit per table, and as one device when sharded over two."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from references import GREY_MATERIALS, grey_tables

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.fitting._batch import fit_batch
from brdf_fit.fitting._fit import fit
from data_loaders import synthetic


@pytest.fixture(scope="module")
def batch():
    wi, wo, tables = grey_tables(20)
    return wi, wo, tables, fit_batch(tables, n_starts=3)  # the starts fit() takes by default


def test_a_parameter_held_at_the_bound_has_no_standard_error_but_its_one_sided_limit():
    wi, wo = synthetic.cornell_geometry()
    no_diffuse = synthetic.measure(bf.CookTorrance(m=0.2, kd=[0.0], ks=[0.5], n=1.5), wi, wo, ["Y"])
    other = synthetic.measure(bf.CookTorrance(m=0.3, kd=[0.2], ks=[0.4], n=1.6), wi, wo, ["Y"])
    other = dataclasses.replace(other, values=np.where(np.arange(len(wi))[:, None] < 5, -1e-3, other.values))
    res = fit_batch([no_diffuse, other])
    single = fit(no_diffuse)
    assert "kd[Y]" in single.bound_intervals  # fit() holds kd at 0 and gives its upper limit
    k = res.parameter_names.index("kd[Y]")
    assert not res.free[0, k] and np.isnan(res.stderr_vector[0, k])
    assert res.bound_upper[0, k] == pytest.approx(single.bound_intervals["kd[Y]"]["upper"], rel=1e-6)
    assert res.bound_upper[0, k] > 0
    assert np.all(np.isnan(np.delete(res.bound_upper[0], k))) and np.all(np.isnan(res.bound_upper[1]))
    # the values <= 0 per table and channel: as fit() counts them, and 5 more set in the second table
    counts = [fit(t).nonpositive_values["per_channel"]["Y"] for t in (no_diffuse, other)]
    np.testing.assert_array_equal(res.nonpositive_values, np.array(counts)[:, None])
    assert counts[1] >= 5
    assert "held at the bound 0" in res.summary() and "<= 0" in res.summary()


def test_batch_equals_one_fit_per_table(batch):
    """fit() runs the engine's program and fit_batch the lockstep solver: the same algorithm and
    the same answer. (Not bit for bit: the two order the sums over the samples differently, and
    Levenberg-Marquardt may then stop a step earlier or later, within its tolerance: the step
    test allows a Gauss-Newton step of rtol (1 + |u|) in u at each stop, so two stops of the
    m and n that an all-diffuse table leaves free differ by up to about 1e-7, and an n the data
    do not determine (n = 10.7 +- 1.4e3 here) by 1.6e-7: a millionth of its standard error.)"""
    _, _, tables, res = batch
    assert len(res) == len(tables) and res.n_devices >= 1
    for i, table in enumerate(tables):
        single = fit(table)
        assert res.status[i] == single.status
        slack = 1e-6 * np.nan_to_num(single.stderr_vector, nan=0.0, posinf=0.0)
        assert np.all(np.abs(res.theta[i] - single.theta) <= 1e-7 * np.abs(single.theta) + slack), i
        np.testing.assert_array_equal(res.free[i], single.free)
        assert res.cost[i] == pytest.approx(single.cost, rel=1e-12)
        if not single.ok:
            continue
        # the covariance amplifies those differences by the condition number (one of these
        # tables has n = 1.5 +- 1.4e3): 1.5e-6 relative seen
        np.testing.assert_allclose(res.stderr_vector[i], single.stderr_vector, rtol=1e-5)
        assert res.metrics["log_rms"][i] == pytest.approx(single.metrics["log_rms"], rel=1e-9)
        assert [w.code for w in res.warnings[i]] == list(single.warning_codes)
        np.testing.assert_allclose(np.ravel(res.params(i).ks), np.ravel(single.params.ks), rtol=1e-8)
    # the diffuse table never passes for a good glossy fit: either it did not converge, or m is flagged
    diffuse = 3
    assert not res.ok[diffuse] or "m_not_identified" in {w.code for w in res.warnings[diffuse]}
    assert res.ok[[0, 1, 2, 4]].all()


def test_stacked_values_give_the_same_fits_as_tables(batch):
    wi, wo, tables, res = batch
    values = np.stack([t.values[:, 0] for t in tables])
    again = fit_batch(values, wi, wo, channels=["Y"], n_starts=3)
    np.testing.assert_array_equal(again.theta, res.theta)
    assert again.channels == ("Y",)


def test_two_forced_host_devices_give_the_same_answers_as_one(batch, tmp_path):
    wi, wo, tables, res = batch
    np.savez(tmp_path / "in.npz", wi=wi, wo=wo, values=np.stack([t.values for t in tables]))
    script = textwrap.dedent(
        f"""
        import json, jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        from brdf_fit.fitting._batch import fit_batch
        d = np.load({str(tmp_path / "in.npz")!r})
        r = fit_batch(d["values"], d["wi"], d["wo"], channels=["Y"], n_starts=3)
        np.savez({str(tmp_path / "out.npz")!r}, theta=r.theta, stderr=r.stderr_vector)
        info = {{"devices": len(jax.devices()), "n_devices": r.n_devices, "status": list(r.status)}}
        print(json.dumps(info))
        """
    )
    env = dict(
        os.environ,
        XLA_FLAGS=os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
    )
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["devices"] == 2 and info["n_devices"] == 2  # 5 tables, padded to 6 over 2 devices
    assert info["status"] == list(res.status)
    two = np.load(tmp_path / "out.npz")
    # each device runs a chunk of another size, so XLA may order a sum differently and LM stop a step
    # earlier or later within its tolerance, as for a batch of one (test above): up to about 1e-7
    # in the m and n of the all-diffuse table (9.7e-8 seen), amplified in its standard errors
    np.testing.assert_allclose(two["theta"], res.theta, rtol=1e-7, atol=0)
    np.testing.assert_allclose(two["stderr"], res.stderr_vector, rtol=1e-5)


def test_batch_input_errors(batch):
    wi, wo, tables, _ = batch
    other = synthetic.measure(bf.CookTorrance(**GREY_MATERIALS[0]), wi[::-1], wo[::-1], ["Y"])
    with pytest.raises(BRDFFitError, match="other directions"):
        fit_batch([tables[0], other])
    with pytest.raises(BRDFFitError, match="wi= and wo="):
        fit_batch(np.ones((2, 10, 1)))
    with pytest.raises(BRDFFitError, match="fit_batch: solver 'scipy-lm' does not run inside jit"):
        fit_batch(tables, solver="scipy-lm")
    with pytest.raises(BRDFFitError, match=r"fit_batch: unknown option.*'n_start'.*FitOptions has"):
        fit_batch(tables, n_start=2)
    with pytest.raises(BRDFFitError, match="no tables"):
        fit_batch([])
    with pytest.raises(BRDFFitError, match=r"no tables given \(stacked values of shape \(0, 1439, 1\)\)"):
        fit_batch(np.ones((0, len(wi), 1)), wi, wo)


def test_tables_that_reach_the_first_pass_cap_get_the_one_pass_answer(batch, monkeypatch):
    """The first pass caps each solve at FIRST_PASS_STEPS steps and solves the tables that reach it
    again with max_steps: with a cap of 2, most of these tables reach it, and every answer must be
    the one a single pass with max_steps gives (the same program and chunk: the same bits)."""
    from brdf_fit.fitting import _batch as batch_module

    _, _, tables, _ = batch
    monkeypatch.setattr(batch_module, "FIRST_PASS_STEPS", 512)
    one_pass = fit_batch(tables, n_starts=3)
    monkeypatch.setattr(batch_module, "FIRST_PASS_STEPS", 2)
    two_pass = fit_batch(tables, n_starts=3)
    assert np.sum(one_pass.steps > 2 * 3) >= 2  # more than 2 steps in some solve: capped at first
    assert two_pass.status == one_pass.status
    np.testing.assert_array_equal(two_pass.theta, one_pass.theta)
    np.testing.assert_array_equal(two_pass.steps, one_pass.steps)
    np.testing.assert_array_equal(two_pass.stderr_vector, one_pass.stderr_vector)
