"""Fits that must not look good: bad starts, diffuse and mirror-like data, non-finite values, bad input."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit._errors import BRDFFitError
from brdf_fit.fitting._fit import fit
from data_loaders import BRDFTable, synthetic


@pytest.fixture(scope="module")
def cornell():
    return synthetic.cornell_geometry()


@pytest.fixture(scope="module")
def glossy(cornell):
    truth = bf.CookTorrance(m=0.15, kd=[0.3], ks=[0.2], n=1.6)
    return truth, synthetic.measure(truth, *cornell, ["Y"], noise={"lognormal": 0.02}, seed=3)


def test_far_starts_still_reach_the_answer(glossy):
    _, table = glossy
    auto = fit(table)
    for init in (
        {"m": 3.0, "n": 1.01, "kd": 1e-4, "ks": 50.0},
        {"m": 1e-3, "n": 30.0, "kd": 1e-6, "ks": 1e-6},
    ):
        far = fit(table, init=init)
        assert far.status == "converged"
        np.testing.assert_allclose(far.theta, auto.theta, rtol=1e-5)


def test_a_start_stuck_where_no_sample_sees_the_lobe_is_not_reported_as_converged(glossy):
    _, table = glossy
    stuck = fit(table, init={"m": 1e-3, "n": 30.0, "kd": 1e-3, "ks": 10.0})
    assert stuck.status in ("ill_conditioned", "max_steps", "failed") and not stuck.ok
    assert "m_unresolved" in stuck.warning_codes
    assert stuck.cost > 100 * fit(table).cost  # not a minimum, and the result says so


def test_a_start_that_runs_away_is_not_reported_as_converged(cornell):
    truth = bf.CookTorrance(m=0.2, kd=[0.3], ks=[0.4], n=1.5)
    table = synthetic.measure(truth, *cornell, ["Y"])
    # a lobe far narrower than the sampling and F = 1 at every angle: the cost is flat in m and n,
    # ks grows without bound, and the solver ends where no step lowers the cost or where its
    # tolerance is met on the plateau (which one depends on the order of XLA's sums: seen both
    # ways on two machines) or, with luck, back at the optimum: never elsewhere as converged
    best = fit(table).cost
    for n in (1e8, 1.1e8):
        r = fit(table, init={"m": 1e-4, "n": n, "kd": 1e-6, "ks": 1e-6})
        if r.status == "converged":
            assert r.cost <= best + 1e-12
        else:
            assert r.status == "failed" and not r.ok
            assert "not a minimum" in r.message and r.to_dict()["status"] == "failed"
            assert r.cost > 1e3 * max(best, 1e-12)
            assert "m_unresolved" in r.warning_codes
    # the step limit is its own status
    r = fit(table, init={"m": 0.3, "n": 2.0, "kd": 0.2, "ks": 0.2}, max_steps=2)
    assert r.status == "max_steps" and not r.ok
    assert "max_steps" in r.message and r.to_dict()["status"] == "max_steps"


def test_ks_held_at_zero_under_a_lobe_no_sample_sees_is_not_a_minimum(cornell):
    truth = bf.CookTorrance(m=0.2, kd=[0.3], ks=[0.4], n=1.5)
    table = synthetic.measure(truth, *cornell, ["Y"])
    # the plateau itself: a lobe of m = 1e-4 (0.006 deg), which the 1,439 samples miss; ks runs
    # away (to about 1e136) and the solver meets its tolerance there, where the cost is flat
    best = fit(table).cost
    r = fit(table, fixed={"m": 1e-4, "n": 1.5}, init={"m": 1e-4, "n": 1.5, "kd": 0.3, "ks": 0.0})
    assert r.status == "failed" and "never tested" in r.message and not r.ok
    assert r.cost > 1e3 * max(best, 1e-12)
    # the batch says the same of the same table (m grid of one value: the held m)
    b = bf.fit_batch([table], fixed={"m": 1e-4, "n": 1.5}, m_grid=[1e-4])
    assert b.status[0] == "failed" and "never tested" in b.messages[0]
    # a diffuse-only fit the user asked for (ks held at 0 by them) is not that case
    held = fit(table, fixed={"ks": 0.0, "m": 1e-4})
    assert held.status in ("converged", "ill_conditioned")


def test_the_release_test_over_lobe_widths_matches_finite_differences(cornell):
    from brdf_fit.fitting import _engine as engine
    from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms, residuals_theta
    from brdf_fit.fitting._result import unseen_lobe

    spec = ModelSpec(n_channels=1)
    wi, wo = cornell
    plateau = np.array([1e-4, 1.5, 0.3226, 0.0])  # ks at 0 under a lobe no sample sees
    for ks, expect in ((0.4, True), (0.0, False)):  # a table with a lobe, and an all-diffuse one
        table = synthetic.measure(
            bf.CookTorrance(m=0.2, kd=[0.3], ks=[ks], n=1.5), wi, wo, ["Y"], noise={"lognormal": 0.02}, seed=2
        )
        y, w = np.asarray(table.values), np.ones_like(table.values)
        gain, cost = engine.lobe_release_gain(spec, plateau, wi, wo, y, w, np.array([0.2]))
        # the one-dimensional Gauss-Newton gain g^2 / (2 h) from forward differences of the residuals
        data = ProblemData(geometry_terms(wi, wo), y, np.sqrt(w), np.ones(4, bool), np.zeros(4))
        r0 = np.asarray(residuals_theta(spec, plateau.copy(), data))
        at_m = plateau.copy()
        at_m[0] = 0.2
        eps = 1e-7
        jk = (np.asarray(residuals_theta(spec, at_m + np.array([0, 0, 0, eps]), data)) - r0) / eps
        g, h = jk @ r0, jk @ jk
        np.testing.assert_allclose(cost, 0.5 * r0 @ r0, rtol=1e-12)
        np.testing.assert_allclose(gain, g * g / (2 * h) if g < 0 else 0.0, rtol=1e-5, atol=1e-12)
        widths = np.array([0.05, 0.2, 0.5])
        release = functools.partial(engine.lobe_release_gain, spec, plateau, wi, wo, y, w, widths)
        verdict = unseen_lobe(np.array([True]), 0, 0.0, release, y.size)
        assert verdict is expect


def test_a_start_that_overflows_reports_nonfinite(glossy):
    _, table = glossy
    r = fit(table, init={"m": 1e-200, "n": 1.5, "kd": 0.3, "ks": 0.4})
    assert r.status == "nonfinite" and r.params is None and not r.ok


@pytest.mark.parametrize("noise", [None, {"lognormal": 0.02}])
def test_an_all_diffuse_table_flags_m_and_n_as_not_identified(cornell, noise):
    truth = bf.CookTorrance(m=0.2, kd=[0.4], ks=[0.0], n=1.5)
    r = fit(synthetic.measure(truth, *cornell, ["Y"], noise=noise, seed=1))
    assert r.status == "converged"
    assert {"m_not_identified", "n_not_identified"} <= set(r.warning_codes)
    # the data say nothing about m: an infinite standard error, or one larger than m itself
    assert r.stderr["m"] > float(r.params.m) and r.stderr["n"] > float(r.params.n) - 1.0
    assert float(r.params.kd[0]) == pytest.approx(0.4, rel=3e-3)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["stderr"]["kd"][0] is not None
    if noise is None:
        assert float(r.params.ks[0]) == 0.0 and r.held == {"ks[Y]": "bound"} and "at_bound" in r.warning_codes
        assert r.stderr["m"] == np.inf and d["stderr"]["m"] is None


def test_a_mirror_like_table_on_a_coarse_grid_is_flagged_m_unresolved(cornell):
    # A lobe of m = 0.002 falls between the Cornell samples. Since the init grid reaches m = 5e-4
    # the fit converges (to m = 0.00204 here); before, it ended at max_steps. Either way it must
    # not look like a clean fit: m_unresolved, and a standard error of m larger than m itself.
    truth = bf.CookTorrance(m=0.002, kd=[0.3], ks=[0.5], n=1.5)
    r = fit(synthetic.measure(truth, *cornell, ["Y"], noise={"lognormal": 0.02}, seed=2))
    assert "m_unresolved" in r.warning_codes
    if r.ok:
        assert r.stderr["m"] > float(r.params.m), r.stderr
    else:
        assert r.status in ("max_steps", "ill_conditioned")


def test_a_clean_glossy_table_has_no_warnings(glossy):
    r = fit(glossy[1])
    assert r.ok and r.warnings == () and np.isfinite(r.condition_number) and r.condition_number < 1e4


def test_channels_pushed_below_zero_are_held_at_the_bound(cornell):
    truth = bf.CookTorrance(m=0.2, kd=[0.0, 0.3, 0.1], ks=[0.4, 0.4, 0.4], n=1.5)
    table = synthetic.measure(truth, *cornell, ["R", "G", "B"], noise={"lognormal": 0.02}, seed=5)
    r = fit(table)
    assert r.ok
    if "kd[R]" in r.held:
        assert r.held["kd[R]"] == "bound" and float(r.params.kd[0]) == 0.0 and "at_bound" in r.warning_codes
    else:
        assert float(r.params.kd[0]) < 3 * r.stderr["kd"][0]
    # the KKT conditions hold at the answer: moving a held-at-0 parameter up does not lower the cost
    for name in r.held:
        i = r.parameter_names.index(name)
        bumped = r.theta.copy()
        bumped[i] = 1e-4
        p = bf.fitting.vector_to_params(bumped, 3)
        f = np.asarray(p(table.wi, table.wo))
        c = table.wi[:, 2:3]
        cost = 0.5 * np.sum((np.log1p(f * c) - np.log1p(table.values * c)) ** 2)
        assert cost >= r.cost


def test_bad_input_raises_brdf_fit_error_naming_the_problem(glossy, cornell):
    _, table = glossy
    with pytest.raises(BRDFFitError, match="unknown loss 'L2'"):
        fit(table, loss="L2")
    with pytest.raises(BRDFFitError, match="unknown solver"):
        fit(table, solver="newton")
    with pytest.raises(BRDFFitError, match="cannot fix 'roughness'"):
        fit(table, fixed={"roughness": 0.1})
    with pytest.raises(BRDFFitError, match="fixed m = -1"):
        fit(table, fixed={"m": -1.0})
    with pytest.raises(BRDFFitError, match="every parameter is fixed"):
        fit(table, fixed={"m": 0.1, "n": 1.5, "kd": 0.1, "ks": 0.1})
    with pytest.raises(BRDFFitError, match="weights must have shape"):
        fit(table, weights=np.ones(3))
    with pytest.raises(BRDFFitError, match="no attribute 'wi'"):
        fit(np.ones((10, 3)))
    with pytest.raises(BRDFFitError, match="init n = 1 must be > 1"):
        fit(table, init={"m": 0.1, "n": 1.0, "kd": 0.1, "ks": 0.1})
    grazing = np.tile([1.0, 0.0, 0.0], (5, 1))  # every light direction on the horizon
    below = BRDFTable(wi=grazing, wo=cornell[1][:5], values=np.ones(5), channels=["Y"])
    with pytest.raises(BRDFFitError, match="above the horizon"):
        fit(below)


def test_a_warning_about_many_correlated_pairs_lists_the_strongest_and_counts_the_rest():
    from brdf_fit.fitting._covariance import GaussNewtonStats
    from brdf_fit.fitting._warnings import MAX_LISTED, identifiability_warnings

    c = 31  # a spectral fit: 2 + 2 * 31 parameters, all kd nearly collinear
    p = 2 + 2 * c
    corr = np.eye(p)
    kd = np.arange(2, 2 + c)
    for a in kd:
        for b in kd:
            if a != b:
                corr[a, b] = 0.995 + 0.004 * ((a == 2 and b == 3) or (a == 3 and b == 2))
    theta = np.full(p, 0.5)
    theta[1] = 1.5
    stats = GaussNewtonStats(
        covariance=corr,
        correlation=corr,
        stderr=np.full(p, 0.1),  # 20% relative: uncertain
        condition_number=1e6,
        identified=np.ones(p, bool),
        dof=1000,
        s2=1.0,
    )
    names = ["m", "n", *(f"kd[{k}]" for k in range(c)), *(f"ks[{k}]" for k in range(c))]
    (w,) = identifiability_warnings(
        theta=theta,
        names=names,
        n_channels=c,
        free=np.ones(p, bool),
        bound=np.zeros(p, bool),
        stats=stats,
        fresnel="none",
        specular_share=0.5,
        lobe_samples=10,
        max_theta_d_deg=70.0,
    )
    n_pairs = c * (c - 1) // 2
    assert w.code == "high_correlation"
    assert w.message.startswith("strongly correlated parameters: kd[0]~kd[1] (+0.999), ")  # strongest first
    assert f"and {n_pairs - MAX_LISTED} more;" in w.message
    assert len(w.message) < 400


def test_fewer_values_than_free_parameters_is_refused_not_converged():
    wi, wo = synthetic.random_pairs(3, seed=2)
    truth = bf.CookTorrance(m=0.2, kd=0.1, ks=0.3, n=1.5)
    table = synthetic.measure(lambda a, b: bf.evaluate(truth, a, b), wi, wo, ["Y"])
    with pytest.raises(BRDFFitError, match=r"3 measured value\(s\) for 4 free parameter\(s\)"):
        fit(table)
    with pytest.raises(BRDFFitError, match=r"3 measured value\(s\) for 4 free parameter\(s\)"):
        bf.fit_batch([table, table])
    assert fit(table, fixed={"n": 1.5, "m": 0.2}).params is not None  # 3 values, 2 free: a fit


def _texel_that_prefers_n_one() -> BRDFTable:
    """Texel 5403 of the Ceres peer's per-texel recipe (``scripts/bench_fit.py`` ``peer_texels``,
    seed 777): 64 directions with cos theta in [0.1, 1], 2 % log-normal noise. For this noise draw
    the least-squares optimum of the dielectric model is at no n > 1: the cost falls all the way
    to n = 1, where F vanishes (found among the benchmark's 16,384 texels)."""
    rng = np.random.default_rng(777)

    def directions():
        c, ph = rng.uniform(0.1, 1.0, 64), rng.uniform(0.0, 2 * np.pi, 64)
        sn = np.sqrt(1 - c * c)
        return np.stack([sn * np.cos(ph), sn * np.sin(ph), c], axis=1)

    wi, wo = directions(), directions()
    lo, hi = np.array([0.1, 1.3, 0.05, 0.2]), np.array([0.5, 2.0, 0.5, 0.9])
    t = (lo + (hi - lo) * rng.random((16384, 4)))[5403]
    noise = rng.standard_normal((16384, 64))[5403]
    f = np.asarray(bf.evaluate(bf.CookTorrance(m=t[0], n=t[1], kd=[t[2]], ks=[t[3]]), wi, wo))[:, 0]
    return BRDFTable(wi=wi, wo=wo, values=(f * np.exp(0.02 * noise))[:, None], channels=("Y",))


def _limit_fit_cost(table: BRDFTable) -> float:
    """The least-squares cost of the n -> 1 limit of the model, written independently: the exact
    Fresnel term's expansion ``F(c, 1 + eps) -> F0 phi(c)``, ``phi(c) = 1 / (2 c^4) + 2 (1 - 1 /
    (2 c^2))^2`` (from the Fresnel formulae, Born & Wolf 1999, Sec. 1.5.2), times the lobe of F = 1,
    plus the diffuse term; fitted in (log m, log kd, log A), ``A = ks F0``, by SciPy."""
    from scipy.optimize import least_squares

    wi, wo, y = table.wi, table.wo, table.values[:, 0]
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    c = np.sum(wo * h, axis=1)
    phi = 1 / (2 * c**4) + 2 * (1 - 1 / (2 * c**2)) ** 2

    def residuals(x):
        m, kd, a = np.exp(x)
        lobe = np.asarray(bf.evaluate(bf.CookTorrance(m=m, kd=[0.0], ks=[1.0], fresnel="none"), wi, wo))[:, 0]
        diffuse = np.asarray(bf.evaluate(bf.CookTorrance(m=m, kd=[kd], ks=[0.0], n=1.5), wi, wo))[:, 0]
        return diffuse + a * phi * lobe - y

    best = least_squares(residuals, np.log([0.13, 0.4, 1e-3]), method="lm", xtol=1e-14, ftol=1e-14)
    return float(best.cost)


def test_data_that_prefer_a_vanishing_fresnel_term_converge_at_n_one():
    # the mirror of the n -> infinity case: ks grows like 1 / F0 as n -> 1, down a curved valley
    # that the steps walk until the arithmetic no longer resolves n - 1; there the fit must stop
    # as converged, at the cost of the limit model (an independent optimum), and say that only
    # ks F0 is determined, not stagnate into a failure that a worse start's answer would beat
    table = _texel_that_prefers_n_one()
    eps = 1e-6  # the expansion the limit model uses, against the exact Fresnel term
    c = np.linspace(0.1, 1.0, 10)
    f0 = (eps / (2 + eps)) ** 2
    phi = 1 / (2 * c**4) + 2 * (1 - 1 / (2 * c**2)) ** 2
    np.testing.assert_allclose(np.asarray(bf.physics.fresnel_exact(c, 1.0, 1.0 + eps)) / f0, phi, rtol=1e-3)
    limit = _limit_fit_cost(table)
    for r in (fit(table, loss="l2"), fit(table, loss="l2", init={"m": 0.1, "n": 1.5, "kd": 0.4, "ks": 0.5})):
        assert r.status == "converged" and r.params.n - 1.0 <= 1e-4
        assert "n_at_one" in r.warning_codes and "n_ks_tradeoff" not in r.warning_codes
        assert limit * (1 - 1e-9) <= r.cost <= limit * (1 + 1e-7)  # measured: 5e-9 above it
        ks_f0 = r.params.ks[0] * ((r.params.n - 1.0) / (r.params.n + 1.0)) ** 2
        assert f"ks F0 = {ks_f0:.3g}" in str(r.warnings[r.warning_codes.index("n_at_one")])
    batch = bf.fit_batch([table, _texel_that_prefers_n_one()], loss="l2")  # the fast path's test too
    assert list(batch.status) == ["converged"] * 2
    assert all("n_at_one" in [w.code for w in ws] for ws in batch.warnings)


def test_more_starts_than_grid_points_is_refused(glossy):
    _, table = glossy
    from brdf_fit.fitting._starts import DEFAULT_M_GRID, DEFAULT_N_GRID

    points = len(DEFAULT_M_GRID) * len(DEFAULT_N_GRID)
    with pytest.raises(BRDFFitError, match=rf"n_starts = 100000 exceeds the {points} points of the init"):
        fit(table, n_starts=100_000)
    with pytest.raises(BRDFFitError, match=r"n_starts = 0 must be a positive integer"):
        fit(table, n_starts=0)


@pytest.mark.parametrize("seed", [1, 5])
def test_data_that_prefer_a_fresnel_term_of_one_converge_at_the_limit(cornell, seed):
    # data from the n -> infinity limit (F = 1 at every angle), whose least-squares optimum (for
    # these noise draws) is at no finite n: the fit must stop on the way, at the cost of the
    # fresnel="none" fit (the limit model, an independent optimum), and say that n is unbounded,
    # not wander on the plateau until max_steps; the automatic start must find it too, not the
    # local minimum near n = 4.5 that the dielectric columns of the grid lead to
    truth = bf.CookTorrance(m=0.2, kd=[0.3], ks=[0.3], n=1.5, fresnel="none")
    table = synthetic.measure(truth, *cornell, ["Y"], noise={"lognormal": 0.02}, seed=seed)
    limit = fit(table, fresnel="none")
    for r in (fit(table, init={"m": 0.2, "n": 1.5, "kd": 0.3, "ks": 0.3}), fit(table)):
        assert r.status == "converged" and r.steps < 120
        assert r.params.n >= 1e3
        assert "n_unbounded" in r.warning_codes and "n_ks_tradeoff" not in r.warning_codes
        assert abs(r.cost - limit.cost) <= 1e-8 * limit.cost
        np.testing.assert_allclose(
            [r.params.m, r.params.kd[0], r.params.ks[0]],
            [limit.params.m, limit.params.kd[0], limit.params.ks[0]],
            rtol=1e-4,
        )
