"""Fits with the conductor Fresnel (complex index n + i k): recovery of synthetic metals with the
automatic init, noise against the standard errors, the stock optimistix LM, fit_batch, held
parameters, the (n, k, ks) trade-off warning, the CLI and what the posterior refuses.

The truths are written here (gold- and aluminium-like indices at G, ``../shared/data/ior.md``) and
measured by ``data_loaders.synthetic`` on the Cornell geometry from the independent reference model
of ``tests/references.py`` (the textbook Fresnel with the complex index), as tests/test_fit.py does."""

from __future__ import annotations

import json

import numpy as np
import pytest
from references import reference_model
from test_fit import assert_reference_optimum

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.cli import main
from brdf_fit.fitting._parameters import params_to_vector
from data_loaders import synthetic

pytestmark = pytest.mark.usefixtures("program_cache_off")

GOLD = bf.CookTorrance(m=0.15, kd=0.02, ks=0.9, n=0.375, k=2.39, fresnel="conductor")
ALUMINIUM = bf.CookTorrance(
    m=0.08, kd=[0.01, 0.012, 0.015], ks=[0.95, 0.9, 0.85], n=0.88, k=6.27, fresnel="conductor"
)
SEEDS = range(8)


@pytest.fixture(scope="module")
def geometry():
    return synthetic.cornell_geometry()


def _measure(truth, geometry, channels, noise=None, seed=0):
    """A table of the reference model at ``truth``'s numbers (``truth`` only holds them)."""
    wi, wo = geometry
    model = reference_model(_truth(truth), len(channels), fresnel="conductor")
    return synthetic.measure(model, wi, wo, list(channels), noise=noise, seed=seed)


@pytest.fixture(scope="module")
def gold(geometry):
    return _measure(GOLD, geometry, ["Y"])


@pytest.fixture(scope="module")
def gold_fit(gold):
    return bf.fit(gold, fresnel="conductor")


@pytest.fixture(scope="module")
def noisy_gold(geometry):
    return [_measure(GOLD, geometry, ["Y"], noise={"lognormal": 0.02}, seed=s) for s in SEEDS]


@pytest.fixture(scope="module")
def noisy_gold_fits(noisy_gold):
    return [bf.fit(t, fresnel="conductor") for t in noisy_gold]


def _truth(p):
    return np.asarray(params_to_vector(p), dtype=float)


@pytest.mark.parametrize("which", ["gold_Y", "aluminium_RGB"])
def test_noise_free_metals_are_recovered_with_the_automatic_init(which, gold, gold_fit, geometry):
    if which == "gold_Y":
        result, truth = gold_fit, GOLD
    else:
        result, truth = bf.fit(_measure(ALUMINIUM, geometry, "RGB"), fresnel="conductor"), ALUMINIUM
    assert result.parameter_names[-1] == "k" and len(result.theta) == 3 + 2 * len(result.channels)
    table = gold if which == "gold_Y" else _measure(ALUMINIUM, geometry, "RGB")
    assert_reference_optimum(result, table, _truth(truth), fresnel="conductor")
    np.testing.assert_allclose(result.theta, _truth(truth), rtol=1e-6)
    assert result.params.fresnel == "conductor" and float(result.params.k) == pytest.approx(float(truth.k))
    assert result.warning_codes == ()  # noise-free, well determined
    doc = result.to_dict()
    assert doc["fresnel"] == "conductor" and doc["k"] == pytest.approx(float(truth.k), rel=1e-6)
    assert set(doc["stderr"]) == {"m", "n", "kd", "ks", "k"}


def test_noisy_gold_lies_within_three_standard_errors(noisy_gold, noisy_gold_fits):
    truth = _truth(GOLD)
    for table, r in zip(noisy_gold, noisy_gold_fits, strict=True):
        assert_reference_optimum(r, table, truth, fresnel="conductor")
    z = np.array([(r.theta - truth) / r.stderr_vector for r in noisy_gold_fits])
    assert all(r.status == "converged" for r in noisy_gold_fits)
    assert np.all(np.abs(z[0]) < 3), z[0]
    # over the seeds: the linearised (robust) standard errors of a strongly correlated (n, k, ks)
    # cover the truth at 3 sigma for at least 90 % of the estimates (measured: 38 of 40)
    assert np.mean(np.abs(z) < 3) >= 0.9, z
    assert np.all(np.abs(z) < 5), z


def test_the_n_k_ks_tradeoff_is_named_and_points_to_physical(noisy_gold_fits):
    w = {x.code: x.message for x in noisy_gold_fits[0].warnings}
    assert "n_ks_tradeoff" in w
    assert "n, k and ks trade off" in w["n_ks_tradeoff"] and "--physical" in w["n_ks_tradeoff"]
    assert "high_correlation" not in w  # the n-k-ks pairs are reported by n_ks_tradeoff alone


def test_default_solver_reaches_the_cost_of_optimistix_lm(noisy_gold, noisy_gold_fits):
    stock = bf.fit(noisy_gold[0], fresnel="conductor", solver="optx-lm")
    ours = noisy_gold_fits[0]
    assert stock.status == "converged"
    assert abs(ours.cost - stock.cost) <= 1e-9 * stock.cost
    np.testing.assert_allclose(ours.theta, stock.theta, rtol=1e-4)


def test_fit_batch_equals_fit(noisy_gold, noisy_gold_fits):
    """fit_batch solves in lockstep and fit() with the engine's program: the same algorithm, so the
    same answer up to the order of the sums over the samples (LM may stop a step apart within
    its tolerance; the covariance amplifies that by the condition number)."""
    batch = bf.fit_batch([noisy_gold[0]], fresnel="conductor", n_starts=3)
    single = noisy_gold_fits[0]
    assert batch.status == (single.status,) and batch.parameter_names == single.parameter_names
    np.testing.assert_allclose(batch.theta[0], single.theta, rtol=1e-7)
    np.testing.assert_allclose(batch.stderr_vector[0], single.stderr_vector, rtol=1e-5)
    assert batch.cost[0] == pytest.approx(single.cost, rel=1e-12)
    assert tuple(x.code for x in batch.warnings[0]) == single.warning_codes
    assert float(batch.params(0).k) == pytest.approx(single.theta[-1], rel=1e-7)


def test_held_index_and_physical_mode(gold, geometry):
    held = bf.fit(gold, fresnel="conductor", fixed={"n": 0.375, "k": 2.39})
    assert held.status == "converged" and held.held == {"n": "fixed", "k": "fixed"}
    np.testing.assert_allclose(held.theta, _truth(GOLD), rtol=1e-6)
    assert np.isnan(held.stderr["k"]) or held.stderr["k"] == 0 or not held.free[-1]
    # --physical: ks = 1, the Fresnel term alone scales the lobe; n and k fitted
    truth = bf.CookTorrance(m=0.1, kd=0.01, ks=1.0, n=0.2, k=3.9, fresnel="conductor")
    phys = bf.fit(_measure(truth, geometry, ["Y"]), fresnel="conductor", fixed={"ks": 1.0})
    assert phys.status == "converged" and phys.held == {"ks[Y]": "fixed"}
    np.testing.assert_allclose(phys.theta, _truth(truth), rtol=1e-6)


def test_k_belongs_to_the_conductor(gold):
    with pytest.raises(BRDFFitError, match="cannot fix 'k' with fresnel='exact'"):
        bf.fit(gold, fixed={"k": 1.0})
    with pytest.raises(BRDFFitError, match="init gives k"):
        bf.fit(gold, init={"m": 0.1, "n": 1.5, "kd": 0.1, "ks": 0.5, "k": 1.0})
    with pytest.raises(BRDFFitError, match=r"\(n, k\) pairs, shape \(Nn, 2\)"):
        bf.fit(gold, fresnel="conductor", n_grid=[0.5, 1.0])
    with pytest.raises(BRDFFitError, match=r"n_grid values > 1"):
        bf.fit(gold, n_grid=[0.5, 1.5])  # a dielectric's grid is still n > 1


# ---- the command line ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gold_file(gold, tmp_path_factory):
    return gold.save(tmp_path_factory.mktemp("gold") / "gold.npz")


@pytest.fixture(scope="module")
def rgb_file(geometry, tmp_path_factory):
    return _measure(ALUMINIUM, geometry, "RGB").save(tmp_path_factory.mktemp("alu") / "alu.npz")


def test_cli_fit_conductor_writes_k(gold_file, tmp_path, capsys):
    assert main(["fit", str(gold_file), "--fresnel", "conductor", "--out", str(tmp_path), "--quiet"]) == 0
    doc = json.loads((tmp_path / "params.json").read_text())
    assert doc["fresnel"] == "conductor"
    assert doc["k"] == pytest.approx(2.39, rel=1e-6) and doc["n"] == pytest.approx(0.375, rel=1e-6)
    assert "k" in doc["stderr"]
    params, _ = bf.load_params(tmp_path / "params.json")
    assert float(params.k) == pytest.approx(2.39, rel=1e-6)


def test_cli_ior_metal_name_holds_its_g_column(gold_file, tmp_path, capsys):
    argv = [
        "fit",
        str(gold_file),
        "--fresnel",
        "conductor",
        "--physical",
        "--ior",
        "au",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Au's G column, n = 0.375, k = 2.3857" in out
    doc = json.loads((tmp_path / "params.json").read_text())
    assert doc["n"] == 0.375 and doc["k"] == 2.3857  # ior.md: Au at G
    assert doc["held"] == {"n": "fixed", "k": "fixed"}


def test_cli_ior_metal_name_is_refused_for_a_colour_table(rgb_file, tmp_path, capsys):
    argv = [
        "fit",
        str(rgb_file),
        "--fresnel",
        "conductor",
        "--physical",
        "--ior",
        "Au",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ior Au" in err[0] and "3 channels" in err[0] and "--ior N,K" in err[0]
    assert not (tmp_path / "params.json").exists()


def test_cli_ior_two_numbers_for_a_conductor(gold_file, tmp_path):
    argv = ["fit", str(gold_file), "--fresnel", "conductor", "--physical", "--ior", "0.2,3.9"]
    assert main([*argv, "--out", str(tmp_path), "--quiet"]) == 0
    doc = json.loads((tmp_path / "params.json").read_text())
    assert doc["n"] == 0.2 and doc["k"] == 3.9 and doc["held"] == {"n": "fixed", "k": "fixed"}


@pytest.mark.parametrize(
    ("ior", "fresnel", "message"),
    [
        ("0.2", "conductor", "--ior '0.2': a conductor (--fresnel conductor) takes two numbers N,K"),
        ("0.2,-1", "conductor", "--ior 0.2,-1: expected n > 0 and k >= 0"),
        ("Xx", "conductor", "or a metal name: Ag, Al, Au, Cu, Cr, Ni, W"),
        ("0.2,3.9", "exact", "N,K or a metal name is the complex index of --fresnel conductor"),
    ],
)
def test_cli_bad_ior_is_one_clear_line(gold_file, tmp_path, capsys, ior, fresnel, message):
    argv = ["fit", str(gold_file), "--fresnel", fresnel, "--physical", "--ior", ior, "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_posterior_refuses_a_fresnel_other_than_the_conductor_fits(
    gold, gold_fit, gold_file, tmp_path, capsys
):
    # the posterior samples conductors (tests/test_posterior_conductor.py); what it refuses before
    # any work is a model other than the given fit's, and a k held for a dielectric
    from brdf_fit.uncertainty import posterior

    with pytest.raises(BRDFFitError, match=r"fresnel='exact', but fit_result is a 'conductor' model"):
        posterior(gold, fit_result=gold_fit, fresnel="exact")
    assert main(["posterior", str(gold_file), "--fix", "k=2", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "cannot fix 'k'" in err and not (tmp_path / "p").exists()
