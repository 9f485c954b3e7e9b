"""brdf_fit.fitting._clusters: rings of incidence, the residual-structure test, the delete-one-ring jackknife.

References are written here: delete-one-cluster least squares by NumPy's ``lstsq`` on a linear
model (where one Gauss-Newton step is the exact refit), Student's t from tabulated quantiles, and
the fit's jackknife against refits the test runs itself through ``brdf_fit.fit``'s weights.
"""

from __future__ import annotations

import itertools

import jax
import numpy as np
import pytest

import brdf_fit as bf
from brdf_fit.fitting import _clusters as clusters
from data_loaders import synthetic

jax.config.update("jax_enable_x64", True)


def test_cornell_geometry_has_its_eight_rings():
    wi, _ = synthetic.cornell_geometry()
    ring, theta = clusters.incidence_rings(wi)
    np.testing.assert_allclose(theta, np.arange(10.0, 81.0, 10.0))
    assert ring.shape == (wi.shape[0],) and set(np.unique(ring)) == set(range(8))
    # a gonioreflectometer's few rings are the clusters themselves
    c, ct = clusters.incidence_clusters(wi)
    np.testing.assert_array_equal(c, ring)
    np.testing.assert_allclose(ct, theta)


def test_many_incidence_angles_are_merged_into_bands_of_neighbours():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.05, 1.0, 5000)
    wi = np.stack([np.sqrt(1 - z * z), np.zeros_like(z), z], axis=1)
    cluster, theta = clusters.incidence_clusters(wi)
    assert theta.size == clusters.MAX_CLUSTERS
    counts = np.bincount(cluster)
    assert counts.min() > 0.5 * counts.mean() and counts.max() < 1.5 * counts.mean()
    ti = np.degrees(np.arccos(z))
    # bands are contiguous in theta_i: each one's angles lie between its neighbours'
    order = np.argsort(theta)
    for a, b in itertools.pairwise(order):
        assert ti[cluster == a].max() <= ti[cluster == b].min() + 1e-9


def test_the_structure_test_tells_noise_from_a_smooth_misfit():
    wi, wo = synthetic.cornell_geometry()
    rng = np.random.default_rng(1)
    keep = np.ones((wi.shape[0], 1), bool)
    noise = rng.standard_normal((wi.shape[0], 1))
    _, t_noise = clusters.neighbour_structure(wi, wo, noise, keep)
    smooth = np.sin(3 * wo[:, :1]) + 0.1 * noise  # a misfit that varies slowly with direction
    share, t_smooth = clusters.neighbour_structure(wi, wo, smooth, keep)
    assert abs(t_noise) < clusters.STRUCTURE_Z
    assert t_smooth > 5 * clusters.STRUCTURE_Z and share > 0.7


def _hetero_fit(floor: float, misfit: float, rng: np.random.Generator):
    """A linear least-squares fit on the Cornell geometry with noise whose relative sd ``g`` runs
    from ``floor`` (a dark diffuse floor) to 1 (a bright lobe), and an absolute misfit of amplitude
    ``misfit`` the regressors cannot follow: ``(wi, wo, r, J, g)``."""
    wi, wo = synthetic.cornell_geometry()
    n = wi.shape[0]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    g = (floor + np.exp(-(1 - h[:, 2]) * 40))[:, None]
    x = np.stack([np.ones(n), h[:, 2], h[:, 0], g[:, 0]], axis=1)  # smooth regressors
    y = x @ np.array([1.0, 0.5, -0.2, 2.0]) + g[:, 0] * 0.05 * rng.standard_normal(n)
    y = y + misfit * np.sin(6 * wo[:, 0])
    r = (x @ np.linalg.lstsq(x, y, rcond=None)[0] - y)[:, None]
    return wi, wo, r, x[:, None, :], g


def test_the_structure_test_of_a_fit_is_calibrated_against_fitted_heteroscedastic_noise():
    """Least squares under noise whose sd spans 1000x leaves a smooth shift on the quiet samples: the
    fit's residuals share signs with their neighbours although the model is right (raw T above
    20). Standardised against fitted noise, T is not structured; a misfit is, where the noise is
    not that uneven (a floor of 1 % of the lobe's sd)."""
    rng = np.random.default_rng(5)
    for _ in range(3):
        wi, wo, r, jac, g = _hetero_fit(1e-3, 0.0, rng)
        st = clusters.structure_test(wi, wo, r, jac, g, np.ones_like(r, bool), False)
        assert st.raw[0] > 3 * clusters.STRUCTURE_Z and not st.structured, (st.raw, st.z)
        wi, wo, r, jac, g = _hetero_fit(1e-2, 0.0, rng)
        assert not clusters.structure_test(wi, wo, r, jac, g, np.ones_like(r, bool), False).structured
        wi, wo, r, jac, g = _hetero_fit(1e-2, 0.02, rng)
        st = clusters.structure_test(wi, wo, r, jac, g, np.ones_like(r, bool), False)
        assert st.structured and st.z > 2 * clusters.STRUCTURE_Z, st


def test_small_cluster_factor_is_the_squared_ratio_of_t_to_normal_quantiles():
    # tabulated 95 % quantiles: t with 7 degrees of freedom 1.894579, normal 1.644854
    assert clusters.small_cluster_factor(8) == pytest.approx((1.894579 / 1.644854) ** 2, rel=1e-4)
    assert clusters.small_cluster_factor(1000) == pytest.approx(1.0, abs=0.01)
    # the Cornish-Fisher quantiles against tables of t (97.5 %: 2 dof 4.302653, 5 dof 2.570582)
    assert clusters.student_t_quantile(0.975, 5) == pytest.approx(2.570582, rel=2e-3)
    assert clusters.student_t_quantile(0.95, 2) == pytest.approx(2.919986, rel=5e-3)


@pytest.mark.parametrize("n", [300, clusters.BRUTE_FORCE_POINTS + 200])
def test_nearest_neighbours_are_a_kd_trees(n):
    from scipy.spatial import cKDTree

    x = np.random.default_rng(n).standard_normal((n, 6))
    got = clusters.nearest_neighbours(x, 8)
    want = cKDTree(x).query(x, k=9)[1][:, 1:]
    np.testing.assert_array_equal(got, want)


def test_kept_neighbours_belong_to_their_points_and_cannot_be_changed():
    """The kept answer of a call is reused only for the same points and k: other points of the
    same shape, or one coordinate moved, are searched again (compared with a kd-tree's)."""
    from scipy.spatial import cKDTree

    x = np.random.default_rng(7).standard_normal((200, 6))
    first = clusters.nearest_neighbours(x, 3)
    assert clusters.nearest_neighbours(x.copy(), 3) is first
    with pytest.raises(ValueError):
        first[0, 0] = 1
    moved = x.copy()
    moved[5, 2] += 10.0  # sample 5 leaves its neighbours
    for pts, k in ((moved, 3), (x[::-1].copy(), 3), (x, 2)):
        np.testing.assert_array_equal(
            clusters.nearest_neighbours(pts, k), cKDTree(pts).query(pts, k=k + 1)[1][:, 1:]
        )


def test_neighbour_pairs_are_each_unordered_pair_once_in_order():
    """Against the pairs written out: every sample with each of its k nearest, smaller index
    first, each pair once, sorted (a pair found from both ends counts once)."""
    wi, wo = synthetic.random_pairs(500, seed=3)
    nn = clusters.nearest_neighbours(np.concatenate([wi, wo], axis=1), 4)
    want = sorted({(min(i, int(j)), max(i, int(j))) for i in range(500) for j in nn[i]})
    got = clusters.neighbour_pairs(wi, wo, 4)
    assert got.tolist() == [list(p) for p in want]
    assert clusters.neighbour_pairs(wi, wo, 4) is got  # kept for the same points


def _sign_t_written_out(x, keep, pairs):
    """The sign statistic pair by pair: ``(same, n)`` of the pairs of two kept non-zero residuals."""
    same = n = 0
    for i, j in pairs:
        for c in range(x.shape[1]):
            a, b = x[i, c], x[j, c]
            if keep[i, c] and keep[j, c] and a != 0 and b != 0 and np.isfinite(a) and np.isfinite(b):
                n += 1
                same += (a > 0) == (b > 0)
    return same, n


def test_sign_statistics_of_many_replicates_are_those_written_out_pair_by_pair():
    """:func:`_channel_t` over replicates and channels at once, and the pooled
    :func:`_sign_statistic`, against the counts made pair by pair, with zeros, NaNs and samples
    left out (which no pair uses)."""
    rng = np.random.default_rng(11)
    wi, wo = synthetic.random_pairs(200, seed=4)
    pairs = clusters.neighbour_pairs(wi, wo, 8)
    x = rng.standard_normal((3, 200, 3)) + 0.5 * wi[None, :, :1]
    x[rng.random(x.shape) < 0.1] = 0.0
    x[rng.random(x.shape) < 0.02] = np.nan
    keep = rng.random((200, 3)) > 0.2
    keep[:, 2] = False  # a channel with no pair: NaN
    got = clusters._channel_t(x, keep, pairs)
    for d in range(3):
        for c in range(3):
            same, n = _sign_t_written_out(x[d][:, c : c + 1], keep[:, c : c + 1], pairs)
            want = (same - 0.5 * n) / np.sqrt(0.25 * n) if n else np.nan
            np.testing.assert_allclose(got[d, c], want, rtol=1e-14, atol=0)
        same, n = _sign_t_written_out(x[d], keep, pairs)
        share, t = clusters._sign_statistic(x[d], keep, pairs)
        assert share == same / n and t == pytest.approx((same - 0.5 * n) / np.sqrt(0.25 * n), rel=1e-14)
    assert np.isnan(got[:, 2]).all() and np.isfinite(got[:, :2]).all()


def _linear_problem(seed: int = 0, g: int = 8, per: int = 40, k: int = 3):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((g * per, k))
    group = np.repeat(np.arange(g), per)
    # a misfit shared within each cluster, as a ring's
    y = x @ np.array([1.0, -2.0, 0.5]) + rng.standard_normal(g)[group] + 0.1 * rng.standard_normal(g * per)
    return x, y, group


def test_jackknife_covariance_is_cv3_of_the_exact_delete_one_cluster_fits():
    x, y, group = _linear_problem()
    g = group.max() + 1
    beta = np.linalg.lstsq(x, y, rcond=None)[0]
    minus = np.array([np.linalg.lstsq(x[group != i], y[group != i], rcond=None)[0] for i in range(g)])
    d = minus - beta
    expected = (1.894579 / 1.644854) ** 2 * (g - 1) / g * d.T @ d
    bias = (g - 1) * d.mean(axis=0)
    expected = expected + np.outer(bias, bias)
    rc = clusters.jackknife_covariance(d, np.arange(g, dtype=float))
    np.testing.assert_allclose(rc.covariance, expected, rtol=1e-4)
    assert not rc.pinning.any()


def test_one_step_ring_covariance_is_the_exact_jackknife_of_a_linear_model():
    """One Gauss-Newton step without ring g is the exact refit when the residuals are linear."""
    x, y, group = _linear_problem(seed=2)
    g = group.max() + 1
    beta = np.linalg.lstsq(x, y, rcond=None)[0]
    r = (x @ beta - y)[:, None]  # residual r = f - y, Jacobian x
    scores, hessians = clusters.ring_pieces(x[:, None, :], r, group, g)
    one_step = clusters.ring_covariance(scores, hessians, np.arange(g, dtype=float))
    minus = np.array([np.linalg.lstsq(x[group != i], y[group != i], rcond=None)[0] for i in range(g)])
    np.testing.assert_allclose(one_step.deltas, minus - beta, rtol=1e-8, atol=1e-12)
    exact = clusters.jackknife_covariance(minus - beta, np.arange(g, dtype=float))
    np.testing.assert_allclose(one_step.covariance, exact.covariance, rtol=1e-6, atol=1e-14)


def test_a_failed_refit_makes_the_variance_infinite():
    d = np.ones((5, 2))
    d[3] = np.nan
    rc = clusters.jackknife_covariance(d, np.arange(5.0))
    assert rc.pinning.tolist() == [False, False, False, True, False]
    assert np.all(np.isinf(rc.covariance))


def test_with_floor_raises_only_the_directions_narrower_than_the_floor():
    floor = np.diag([1.0, 4.0])
    # wider than the floor in x, singular (narrower) in y
    cov = np.array([[9.0, 0.0], [0.0, 0.0]])
    out = clusters.with_floor(cov, floor)
    np.testing.assert_allclose(out, np.diag([9.0, 4.0]), atol=1e-12)
    wide = np.array([[9.0, 1.0], [1.0, 16.0]])
    np.testing.assert_allclose(clusters.with_floor(wide, floor), wide)  # nothing to raise


def test_noise_scale_of_independent_multiplicative_noise():
    """Pseudo-residuals of neighbours recover a known relative noise under a smooth misfit."""
    wi, wo = synthetic.cornell_geometry()
    rng = np.random.default_rng(3)
    g = rng.uniform(0.2, 1.0, (wi.shape[0], 1))
    s = 0.03
    r = 0.5 * wo[:, :1] + g * s * rng.standard_normal((wi.shape[0], 1))  # smooth misfit + noise
    keep = np.ones_like(g, bool)
    est = clusters.noise_scale(r, g, keep, clusters.nearest_two(wi, wo), per_channel=True)
    assert est[0] == pytest.approx(s, rel=0.15)
    # samples of g = 0 (no noise reaches their residual) carry no information, and the ratio of
    # their pseudo-residual to g^2 must not overflow
    g0 = g.copy()
    g0[::7] = 1e-200
    r0 = 0.5 * wo[:, :1] + g0 * s * rng.standard_normal((wi.shape[0], 1))
    with np.errstate(over="raise"):
        est0 = clusters.noise_scale(r0, g0, keep, clusters.nearest_two(wi, wo), per_channel=True)
    assert est0[0] == pytest.approx(s, rel=0.2)


def test_fits_ring_covariance_is_the_jackknife_of_its_own_refits():
    """fit(covariance="rings"): the standard errors are CV3 of the table fitted again without each
    ring from the fit's answer, which the test does itself through fit's weights and init (another
    program: the given start's)."""
    wi, wo = synthetic.cornell_geometry()
    truth = bf.CookTorrance(m=0.2, kd=0.3, ks=0.5, n=1.5)
    table = synthetic.measure(truth, wi, wo, ["Y"], noise={"lognormal": 0.03}, seed=4).with_sigma(None)
    res = bf.fit(table, covariance="rings")
    assert res.covariance_kind == "rings"
    ring, theta = clusters.incidence_rings(wi)
    minus = np.array(
        [
            bf.fit(table, weights=(ring != i).astype(float), init=res.params, covariance="robust").theta
            for i in range(theta.size)
        ]
    )
    d = minus - res.theta
    g = theta.size
    b = (g - 1) * d.mean(axis=0)
    var = (1.894579 / 1.644854) ** 2 * (g - 1) / g * np.sum(d * d, axis=0) + b * b
    # the refits stop within the solver's tolerance of their optima, each from its own side
    np.testing.assert_allclose(res.stderr_vector, np.sqrt(var), rtol=1e-4)
    # noise: the automatic choice keeps the per-sample sandwich, and says why
    auto = bf.fit(table)
    assert auto.covariance_kind == "robust"
    assert auto.extra["residual_structure"]["T"] < clusters.STRUCTURE_Z


def test_kept_null_normals_are_the_seeded_generators_draws_in_order(monkeypatch):
    """Against a generator of the seed drawing the two arrays in turn: the same numbers on the
    first call and on the next, which takes the kept first array (read-only); a shape above the
    size limit is drawn each time and not kept."""
    monkeypatch.setattr(clusters, "_normals", {})
    rng = np.random.default_rng(clusters.NULL_SEED)
    want = rng.standard_normal((4, 300)), rng.standard_normal((4, 5))
    for _ in range(2):
        z, z_s = clusters._null_normals(4, 300, 5)
        np.testing.assert_array_equal(z, want[0])
        np.testing.assert_array_equal(z_s, want[1])
    assert not z.flags.writeable and list(clusters._normals) == [(4, 300)]
    monkeypatch.setattr(clusters, "_NORMALS_MAX_VALUES", 100)
    z, _ = clusters._null_normals(4, 30, 0)
    np.testing.assert_array_equal(z, np.random.default_rng(clusters.NULL_SEED).standard_normal((4, 30)))
    assert list(clusters._normals) == [(4, 300)]


def test_null_draws_on_tested_rows_have_the_law_of_fitted_noise():
    """The structure test's null draws only the rows it tests, plus the k-vector the other rows
    add to ``Q^T e``: their covariance must be that of ``(I - Q Q^T) e`` on those rows,
    ``e ~ N(0, diag(d^2))``, written out here as the matrix product; the full draw too."""
    rng = np.random.default_rng(11)
    n, c, k, draws = 150, 2, 3, 40_000
    q, _ = np.linalg.qr(rng.standard_normal((n * c, k)) * rng.uniform(0.1, 3.0, (n * c, 1)))
    d = rng.uniform(0.05, 2.0, n * c)
    m = np.eye(n * c) - q @ q.T
    cov = m @ np.diag(d * d) @ m.T
    rows = np.sort(rng.choice(n, 40, replace=False))
    idx = (rows[:, None] * c + np.arange(c)).ravel()
    for chosen, want in ((rows, cov[np.ix_(idx, idx)]), (None, cov)):
        x = clusters._fitted_noise(q, d, n, c, chosen, draws)
        x = x.reshape(draws, -1)
        got = x.T @ x / draws
        # each entry's sampling sd is sqrt((s_ii s_jj + s_ij^2) / D)
        se = np.sqrt((np.outer(np.diag(want), np.diag(want)) + want**2) / draws)
        assert np.max(np.abs(got - want) / se) < 5.0
        assert np.max(np.abs(x.mean(axis=0)) / np.sqrt(np.diag(want) / draws)) < 5.0


def test_the_null_variance_is_the_expected_sum_of_squares_of_fitted_noise():
    """``variance_ratio``'s denominator is ``E |(I - Q Q^T) e|^2``, the trace of the fitted
    noise's covariance (its sum written out as a matrix product here)."""
    wi, wo, r, jac, g = _hetero_fit(1e-2, 0.02, np.random.default_rng(4))
    st = clusters.structure_test(wi, wo, r, jac, g, np.ones_like(r, bool), False)
    q, _ = np.linalg.qr(jac.reshape(r.size, -1))
    d2 = (g[:, 0] * st.noise_scale[0]) ** 2
    m = np.eye(r.size) - q @ q.T
    want = float(np.trace(m @ np.diag(d2) @ m.T))
    assert st.variance_ratio == pytest.approx(float(np.sum(r * r)) / want, rel=1e-9)


def test_the_automatic_starts_program_takes_a_given_start_in_place_of_the_grid():
    """engine.starts with the grid on: theta_init of zeros gives the grid's best points; one with
    m > 0 (a refit's start, the fit's answer) gives K copies of it with the held values in place,
    the first of them real."""
    from brdf_fit.fitting import _engine as engine
    from brdf_fit.fitting._problem import ModelSpec
    from brdf_fit.fitting._starts import DEFAULT_M_GRID, DEFAULT_N_GRID

    wi, wo = synthetic.cornell_geometry()
    truth = bf.CookTorrance(m=0.2, kd=0.3, ks=0.5, n=1.5)
    y = np.asarray(bf.evaluate(truth, wi, wo))
    cfg = engine.EngineConfig(
        spec=ModelSpec(n_channels=1), solver="lm", rtol=1e-8, atol=1e-10, k_starts=3, max_steps=64, grid=True
    )
    free = np.array([True, True, True, False])
    fixed = np.array([0.0, 0.0, 0.0, 0.5])

    @jax.jit
    def starts(theta_init):
        _, base = engine.problems(cfg, wi, wo, y, np.ones_like(y), free, fixed, np.zeros(1, int), None)
        return engine.starts(cfg, base, np.asarray(DEFAULT_M_GRID), np.asarray(DEFAULT_N_GRID), theta_init)

    grid_theta, _, grid_real = (np.asarray(v) for v in starts(np.zeros((1, 4))))
    assert grid_theta.shape == (3, 4) and grid_real.all()
    assert np.unique(grid_theta[:, :2], axis=0).shape[0] == 3  # three grid points
    given = np.array([[0.21, 1.45, 0.31, 9.0]])
    theta0, free0, real = (np.asarray(v) for v in starts(given))
    np.testing.assert_array_equal(theta0, np.tile([0.21, 1.45, 0.31, 0.5], (3, 1)))
    np.testing.assert_array_equal(free0, np.tile(free, (3, 1)))
    np.testing.assert_array_equal(real, [True, False, False])
