"""The log-probability of brdf_fit.posterior against scipy.stats, walker by walker.

The reference evaluates the model with ``brdf_fit.evaluate`` (the model module, not the fitter's
precomputed geometry) and the densities with scipy.stats; the code under test is the jitted,
vectorised JAX log-probability.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
import scipy.stats as st

import brdf_fit
from brdf_fit._errors import BRDFFitError
from brdf_fit.uncertainty import (
    FitLoss,
    Gaussian,
    LogNormal,
    LogPosterior,
    Priors,
    SamplingSpace,
    StudentT,
    Uniform,
    prepare_likelihood,
)
from brdf_fit.uncertainty._noise import NoiseModel, as_noise
from data_loaders import BRDFTable, synthetic

TRUTH = brdf_fit.CookTorrance(m=0.25, kd=[0.3, 0.1], ks=[0.5, 0.7], n=1.6)


@pytest.fixture(scope="module")
def table() -> BRDFTable:
    wi, wo = synthetic.random_pairs(60, seed=11)
    wo[3] = [1.0, 0.0, 0.0]  # one direction on the horizon (n.wo = 0): left out
    with jax.enable_x64(True):
        f = np.asarray(brdf_fit.evaluate(TRUTH, wi, wo))
    t = synthetic.measure(
        lambda a, b: f, wi, wo, ["R", "G"], noise={"lognormal": 0.05, "gaussian": 1e-3}, seed=5
    )
    values = np.array(t.values)
    values[7, 1] = -0.002  # a negative measured value: impossible under multiplicative noise
    weights = np.ones((60, 2))
    weights[9, 0] = 0.0  # weight 0: not in the likelihood
    weights[10, :] = 0.5  # tempered
    return BRDFTable(t.wi, t.wo, values, t.channels, weights=weights, sigma=t.sigma, metadata=t.metadata)


def _walkers(space: SamplingSpace, k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centre = [0.25, 1.6, 0.3, 0.1, 0.5, 0.7][:6]
    vals = np.array([centre[i] for i in space.free_index] + [0.05] * len(space.scale_names))
    return space.unconstrained(vals) + 0.05 * rng.standard_normal((k, space.ndim))


def _reference(table: BRDFTable, noise: NoiseModel, theta: np.ndarray, scales: np.ndarray) -> float:
    """scipy.stats log-likelihood of the kept values at model vector theta (P,)."""
    p = brdf_fit.CookTorrance(m=theta[0], n=theta[1], kd=theta[2:4], ks=theta[4:6], fresnel="exact")
    with jax.enable_x64(True):
        f = np.asarray(brdf_fit.evaluate(p, table.wi, table.wo))
    y, w = table.values, table.weights
    valid = (table.wi[:, 2] > 0) & (table.wo[:, 2] > 0)
    keep = valid[:, None] & (w > 0)
    if noise.log_space:
        keep &= y > 0
    sc = np.broadcast_to(scales, (2,)) if len(scales) else np.full(2, float(noise.scale))
    total = 0.0
    for i, c in zip(*np.nonzero(keep), strict=True):
        s_i = 1.0
        if noise.use_table_sigma:
            s_i = table.sigma[i, c] / y[i, c] if noise.log_space else table.sigma[i, c]
        s = sc[c] * s_i
        if noise.kind == "loss":  # the Löw et al. 2012 log residual, written out here
            r = math.log1p(f[i, c] * table.wi[i, 2]) - math.log1p(y[i, c] * table.wi[i, 2])
            lp = st.norm.logpdf(r, loc=0.0, scale=s)
        elif noise.kind == "lognormal":
            lp = st.lognorm.logpdf(y[i, c], s=s, scale=f[i, c])
        elif noise.kind == "gaussian":
            lp = st.norm.logpdf(y[i, c], loc=f[i, c], scale=s)
        else:  # Student-t on ln y, as a density of y
            lp = st.t.logpdf(math.log(y[i, c]), df=noise.nu, loc=math.log(f[i, c]), scale=s) - math.log(
                y[i, c]
            )
        total += w[i, c] * lp
    return total


CASES = [
    ("loss shared", FitLoss(per_channel=False)),
    ("loss per channel", FitLoss(per_channel=True)),
    ("lognormal sampled", LogNormal("sample", per_channel=False, use_table_sigma=False)),
    ("lognormal per channel", LogNormal("sample", per_channel=True, use_table_sigma=False)),
    ("lognormal table sigma", LogNormal()),
    ("lognormal table sigma x scale", LogNormal("sample", per_channel=False)),
    ("gaussian sampled", Gaussian("sample", per_channel=False, use_table_sigma=False)),
    ("gaussian table sigma", Gaussian()),
    ("student-t fixed", StudentT(3.0, 0.04, use_table_sigma=False)),
    ("student-t sampled", StudentT(5.0, "sample", use_table_sigma=False)),  # per channel (C = 2)
]


@pytest.mark.parametrize(("label", "noise"), CASES, ids=[c[0] for c in CASES])
def test_log_likelihood_matches_scipy_for_every_walker(table, label, noise):
    noise = noise.resolved(table_has_sigma=True, n_channels=2)
    terms = prepare_likelihood(table, noise)
    free = np.array([1, 1, 1, 1, 1, 1], bool) if "fixed" not in label else np.array([1, 0, 1, 1, 1, 0], bool)
    space = SamplingSpace(
        ("R", "G"), free, np.array([0.25, 1.6, 0.3, 0.1, 0.5, 0.7]), noise.scale_names(("R", "G"))
    )
    priors = Priors().with_defaults(sigma=noise.default_scale_prior()).resolve(space.names)
    lp = LogPosterior(terms, space, priors)
    u = _walkers(space, 7, seed=3)
    comp = lp.components(u)
    batched = lp(u)
    theta = np.asarray(space.theta(u))
    scales = np.asarray(space.scales(u))
    for k in range(u.shape[0]):
        want = _reference(table, noise, theta[k], scales[k])
        assert comp["log_likelihood"][k] == pytest.approx(want, rel=1e-10, abs=1e-8), (label, k)
    # the emcee entry point is the sum of the parts, for all walkers in one call
    np.testing.assert_allclose(
        batched, comp["log_prior_terms"].sum(1) + comp["log_jacobian"] + comp["log_likelihood"], rtol=1e-13
    )
    assert batched.dtype == np.float64
    assert lp.excluded["below_horizon"] == 1
    assert lp.excluded["nonpositive_values"] == (1 if noise.log_space else 0)


def test_log_prob_is_minus_inf_outside_the_prior_and_counts_nan(table):
    noise = LogNormal("sample", per_channel=False, use_table_sigma=False).resolved(True, 2)
    space = SamplingSpace(("R", "G"), np.ones(6, bool), np.zeros(6), ("sigma",))
    priors = Priors(n=Uniform(1.0, 2.0)).with_defaults(sigma=noise.default_scale_prior()).resolve(space.names)
    lp = LogPosterior(prepare_likelihood(table, noise), space, priors)
    u = _walkers(space, 2, seed=1)
    u[1, 1] = math.log(2.5 - 1.0)  # n = 2.5, outside Uniform(1, 2)
    out = lp(u)
    assert np.isfinite(out[0]) and out[1] == -np.inf
    u[0, 0] = np.nan
    assert lp(u)[0] == -np.inf and lp.nan_count == 1


def test_adjusted_loss_likelihood_evaluates_the_model_at_the_adjusted_parameters(table):
    """theta_hat + C (theta - theta_hat) enters the model: the scipy reference at that point."""
    noise = FitLoss(per_channel=True).resolved(True, 2)
    terms = prepare_likelihood(table, noise)
    space = SamplingSpace(("R", "G"), np.ones(6, bool), np.zeros(6), noise.scale_names(("R", "G")))
    priors = Priors().with_defaults(sigma=noise.default_scale_prior()).resolve(space.names)
    theta_hat = np.array([0.25, 1.6, 0.3, 0.1, 0.5, 0.7])
    c = np.eye(6) + 0.1 * np.random.default_rng(2).standard_normal((6, 6))
    lp = LogPosterior(terms, space, priors, (theta_hat - c @ theta_hat, c))
    u = _walkers(space, 5, seed=4)
    ll = lp.components(u)["log_likelihood"]
    theta = np.asarray(space.theta(u))
    scales = np.asarray(space.scales(u))
    for k in range(u.shape[0]):
        want = _reference(table, noise, theta_hat + c @ (theta[k] - theta_hat), scales[k])
        assert ll[k] == pytest.approx(want, rel=1e-10, abs=1e-8), k


def test_sandwich_adjustment_gives_the_likelihood_the_fits_robust_covariance(table):
    """C^T H C equals the inverse sandwich; with kind="residuals" the sandwich is fit()'s robust one."""
    from brdf_fit.uncertainty._adjustment import sandwich_adjustment

    one = BRDFTable(table.wi, table.wo, table.values[:, :1].clip(1e-3), ["R"])
    with jax.enable_x64(True):
        fr = brdf_fit.fit(one)
    noise = FitLoss().resolved(False, 1)
    terms = prepare_likelihood(one, noise)
    space = SamplingSpace(("R",), np.ones(4, bool), np.zeros(4), ("sigma",))
    adj = sandwich_adjustment(terms, space, fr.theta, kind="residuals")
    np.testing.assert_array_equal(adj.index, [0, 1, 2, 3])
    np.testing.assert_allclose(adj.cov_sandwich, fr.covariance, rtol=1e-6)
    # the adjusted curvature, from a finite-difference Hessian of the log-likelihood in theta
    priors = Priors().with_defaults(sigma=noise.default_scale_prior()).resolve(space.names)
    lp = LogPosterior(terms, space, priors, adj.as_pair())
    s_hat = float(adj.scale_hat[0])

    def ll(theta):
        u = space.unconstrained(np.append(theta, s_hat))
        return float(lp.components(u[None])["log_likelihood"][0])

    h = np.zeros((4, 4))
    step = 1e-4 * np.abs(fr.theta)
    for i in range(4):
        for j in range(4):
            e_i, e_j = np.eye(4)[i] * step[i], np.eye(4)[j] * step[j]
            h[i, j] = (
                ll(fr.theta + e_i + e_j)
                - ll(fr.theta + e_i - e_j)
                - ll(fr.theta - e_i + e_j)
                + ll(fr.theta - e_i - e_j)
            ) / (4 * step[i] * step[j])
    cov_adjusted = np.linalg.inv(-h)
    # Gauss-Newton (the adjustment's H) and the full Hessian differ by the residuals' curvature
    np.testing.assert_allclose(np.sqrt(np.diag(cov_adjusted)), np.sqrt(np.diag(fr.covariance)), rtol=0.2)


def test_noise_model_errors_and_names():
    with pytest.raises(BRDFFitError, match="noise kind 'poisson' is unknown"):
        NoiseModel("poisson")
    with pytest.raises(BRDFFitError, match="a fixed scale must be > 0"):
        LogNormal(-1.0)
    with pytest.raises(BRDFFitError, match="nu = 0"):
        StudentT(0.0)
    assert as_noise("student_t").kind == "student-t"
    assert LogNormal().resolved(False).scale == "sample"
    assert LogNormal().resolved(True).scale == 1.0
    assert LogNormal(per_channel=True).resolved(False).scale_names(("R", "G")) == ("sigma[R]", "sigma[G]")
    assert LogNormal().resolved(False, n_channels=3).per_channel  # the default for colour tables
    assert not LogNormal().resolved(False, n_channels=1).per_channel


def test_log_prob_compiler_options_are_taken_and_change_no_number():
    # The log-probability is compiled without YNNPACK fusion (a per-function compiler option; the
    # fallback for an option a jaxlib does not know: tests/test_compiler.py)
    import jax.numpy as jnp

    from brdf_fit._compiler import JitWithFallback
    from brdf_fit.uncertainty._likelihood import LOG_PROB_COMPILER_OPTIONS

    def f(x):
        return jnp.sum(jnp.log1p(x * x), axis=-1)

    x = jnp.linspace(0.0, 3.0, 4000).reshape(4, 1000)
    want = np.log1p(np.asarray(x) ** 2).sum(axis=-1)
    known = JitWithFallback(f, LOG_PROB_COMPILER_OPTIONS)
    np.testing.assert_allclose(np.asarray(known(x)), want, rtol=1e-12)
    assert known._fn is not known._plain


@pytest.mark.parametrize("s", [0.02, 0.05])
def test_noise_scale_from_neighbour_differences_recovers_the_multiplicative_noise(s):
    """Cornell geometry, s log-normal noise: the pseudo-residual estimate is s within 10 %; for a
    GGX lobe fitted with Beckmann (a misfit of ~6 %) too, where the residuals' own rms is not."""
    from brdf_fit.uncertainty._adjustment import sandwich_adjustment

    wi, wo = synthetic.cornell_geometry()
    c = np.clip(wi[:, 2], 1e-9, 1)[:, None]
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    cos_h = np.clip(h[:, 2], 1e-9, 1)[:, None]
    a2 = 0.2**2
    ggx = a2 / (np.pi * (cos_h**2 * (a2 - 1) + 1) ** 2)  # Trowbridge-Reitz, written out here
    f_ggx = 0.3 / np.pi + 0.05 * ggx / (4 * c * np.clip(wo[:, 2:3], 1e-9, 1))
    with jax.enable_x64(True):
        f_ct = np.asarray(brdf_fit.evaluate(brdf_fit.CookTorrance(m=0.2, kd=0.3, ks=0.5, n=1.5), wi, wo))
    noise = FitLoss().resolved(False, 1)
    space = SamplingSpace(("Y",), np.ones(4, bool), np.zeros(4), ("sigma",), linear=True)
    for f in (f_ct, f_ggx):
        t = synthetic.measure(lambda a, b, f=f: f, wi, wo, ["Y"], noise={"lognormal": s}, seed=3).with_sigma(
            None
        )
        with jax.enable_x64(True):
            fr = brdf_fit.fit(t)
        adj = sandwich_adjustment(prepare_likelihood(t, noise), space, fr.theta)
        assert adj.noise_scale[0] == pytest.approx(s, rel=0.1)


def test_residuals_sandwich_is_hc3_with_a_sample_per_cluster(table):
    """``Adjustment.cov_residuals`` against HC3 written out in NumPy (MacKinnon & White 1985: the
    leverages from the hat matrix by a linear solve, a sample's two channels one cluster), on a
    Jacobian of central differences of the log residual of ``brdf_fit.evaluate``."""
    from brdf_fit.uncertainty._adjustment import sandwich_adjustment

    noise = FitLoss(per_channel=False).resolved(False, 2)
    terms = prepare_likelihood(table, noise)
    space = SamplingSpace(("R", "G"), np.ones(6, bool), np.zeros(6), ("sigma",))
    theta = np.array([0.26, 1.55, 0.31, 0.1, 0.48, 0.72])  # near the truth: any point has a sandwich
    adj = sandwich_adjustment(terms, space, theta, kind="residuals")
    np.testing.assert_array_equal(adj.index, np.arange(6))
    cos_i = table.wi[:, 2:3]
    keep, w = terms.keep, np.where(terms.keep, table.weights, 0.0)

    def residuals(t: np.ndarray) -> np.ndarray:
        p = brdf_fit.CookTorrance(m=t[0], n=t[1], kd=t[2:4], ks=t[4:6], fresnel="exact")
        with jax.enable_x64(True):
            f = np.asarray(brdf_fit.evaluate(p, table.wi, table.wo))
        return np.where(keep, np.log1p(f * cos_i) - np.log1p(np.where(keep, table.values, 0.0) * cos_i), 0.0)

    step = 1e-6 * theta
    jac = np.stack(
        [
            (residuals(theta + np.eye(6)[k] * step[k]) - residuals(theta - np.eye(6)[k] * step[k]))
            / (2 * step[k])
            for k in range(6)
        ],
        axis=-1,
    )
    x = jac * np.sqrt(w)[..., None]
    e = residuals(theta) * np.sqrt(w)
    xf, ef = x.reshape(-1, 6), e.reshape(-1)
    xtx = xf.T @ xf
    h = np.einsum("ik,ki->i", xf, np.linalg.solve(xtx, xf.T))
    scores = (xf * (ef / (1.0 - h))[:, None]).reshape(x.shape).sum(axis=1)
    bread = np.linalg.inv(xtx)
    want = bread @ (scores.T @ scores) @ bread
    np.testing.assert_allclose(adj.cov_residuals, want, rtol=1e-6)
