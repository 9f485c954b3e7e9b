"""The lockstep batch solver (brdf_fit.fitting._lockstep): a batch as one block-diagonal problem.

Its parts against independent references (the dense normal equations, a sort, the per-table grid
scan), and the properties the fast path must keep: a table's answer is its own (the same as
fit() of it alone, whatever is beside it or in which order), a hopeless table names its own
status, and the stock optimistix LM reaches the same costs.
"""

from __future__ import annotations

import numpy as np
import pytest
from references import grey_tables

import brdf_fit as bf
from brdf_fit.fitting import _batch, _lockstep
from brdf_fit.fitting._lm import normal_equations
from brdf_fit.fitting._parameters import to_unconstrained
from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms
from brdf_fit.fitting._solvers import MAX_STEPS, NONFINITE
from brdf_fit.fitting._starts import (
    _local_minima,
    distinct_grid,
    grid_cost_shared,
    grid_scan,
    grid_starts_shared,
    select_starts_jax,
)
from data_loaders import synthetic

jax = pytest.importorskip("jax")
jnp = jax.numpy


@pytest.fixture(scope="module")
def texels():
    """Twelve per-texel tables of 64 random pairs at one geometry, 2 % log-normal noise."""
    wi, wo = synthetic.random_pairs(64, seed=3)
    rng = np.random.default_rng(4)
    values = []
    for _ in range(12):
        p = bf.CookTorrance(
            m=rng.uniform(0.1, 0.5), kd=[rng.uniform(0.05, 0.5)], ks=[rng.uniform(0.2, 0.9)], n=1.5
        )
        values.append(np.asarray(bf.evaluate(p, wi, wo)) * np.exp(0.02 * rng.standard_normal((64, 1))))
    return wi, wo, np.stack(values)


@pytest.mark.parametrize(
    "fresnel, channels, loss, coated",
    [
        ("exact", 1, "l2", False),
        ("exact", 3, "log", True),
        ("conductor", 2, "log", False),
        ("schlick", 3, "cauchy", False),
    ],
)
def test_batched_normal_equations_equal_the_dense_ones(fresnel, channels, loss, coated):
    """The compact sums (a kd or ks column touches one channel) against J^T J of the dense
    closed-form Jacobian, row by row, with some parameters held."""
    wi, wo = synthetic.random_pairs(50, seed=1)
    geom = geometry_terms(jnp.asarray(wi), jnp.asarray(wo))
    rng = np.random.default_rng(0)
    spec = ModelSpec(channels, fresnel, coated, loss)
    p, rows = spec.size, 5
    u = rng.normal(-1, 0.5, (rows, p))
    y, w = rng.random((rows, 50, channels)), rng.random((rows, 50, channels))
    free = rng.random((rows, p)) > 0.2
    fixed = np.abs(rng.normal(0.5, 0.1, (rows, p))) + (np.arange(p) == 1)
    args = (jnp.asarray(y), jnp.asarray(w), jnp.asarray(free), jnp.asarray(fixed))
    # jitted, as the solver runs them (one compilation each instead of one per operation)
    cost, a, g = jax.jit(_lockstep.batched_normal_equations, static_argnums=0)(
        spec, jnp.asarray(u), geom, *args
    )
    dense = jax.jit(normal_equations, static_argnums=0)
    for r in range(rows):
        data = ProblemData(
            geom=geom, y=args[0][r], sqrt_w=args[1][r], free=args[2][r], theta_fixed=args[3][r]
        )
        c0, a0, g0 = dense(spec, jnp.asarray(u[r]), data)
        np.testing.assert_allclose(cost[r], c0, rtol=1e-12)
        np.testing.assert_allclose(a[r], a0, rtol=1e-11, atol=1e-12 * float(jnp.max(jnp.abs(a0))))
        np.testing.assert_allclose(g[r], g0, rtol=1e-11, atol=1e-12 * float(jnp.max(jnp.abs(g0))))


def test_select_starts_jax_is_the_sort_by_minimum_cost_and_position():
    """k passes of argmin against the lexicographic sort they stand for, with ties and infinities."""
    rng = np.random.default_rng(0)
    for t in range(200):
        cost = rng.random((34, 9))
        if t % 3 == 0:
            cost = np.round(cost * 5) / 5  # many ties
        if t % 7 == 0:
            cost[rng.random((34, 9)) < 0.2] = np.inf
        if t % 5 == 1:  # signs (a cost near 0 can round below it) and magnitudes far apart
            cost = (cost - 0.5) * 10.0 ** rng.uniform(-300, 300, cost.shape)
        flat = cost.reshape(-1)
        order = np.lexsort((np.arange(flat.size), flat, ~_local_minima(cost, np).reshape(-1)))
        for k in (1, 3, 5):
            np.testing.assert_array_equal(np.asarray(select_starts_jax(jnp.asarray(cost), k)), order[:k])
        if t % 3 == 0 and t % 5 != 1:  # float32 (its keys tie costs within 2.4e-4: these are 0.2 apart)
            np.testing.assert_array_equal(
                np.asarray(select_starts_jax(jnp.asarray(cost, jnp.float32), 5)), order[:5]
            )
    # a negative cost that is not a local minimum after a huge one that is
    cost = np.linspace(1e299, 1e300, 34 * 9).reshape(34, 9)
    cost[0, 0], cost[0, 1], cost[20, 5] = -2.0, -1.0, 1e298
    np.testing.assert_array_equal(np.asarray(select_starts_jax(jnp.asarray(cost), 3)), [0, 20 * 9 + 5, 1])


@pytest.mark.parametrize("loss", ["log", "l2"])
def test_the_shared_grid_equals_the_grid_scan_of_each_table(texels, loss):
    """The batch's grid-major score and starts against grid_scan, distinct_grid and
    select_starts_jax of each table alone (held n: its repeated columns are left out)."""
    wi, wo, values = texels
    spec = ModelSpec(1, "exact", False, loss)
    geom = geometry_terms(jnp.asarray(wi), jnp.asarray(wo))
    free, fixed = jnp.asarray([True, False, True, True]), jnp.asarray([0.0, 1.7, 0.0, 0.0])
    mg, ng = jnp.geomspace(1e-3, 1.0, 12), jnp.asarray([1.3, 1.5, 2.0])
    y = jnp.asarray(values[:4])
    w_lin = (
        jnp.ones_like(y) if loss == "l2" else geom.cos_i[None, :, None] / (1 + y * geom.cos_i[None, :, None])
    )
    # jitted, as the fits run them (one compilation each instead of one per operation)
    args = (spec, geom, y, w_lin, free, fixed, mg, ng)
    cost, _ = jax.jit(grid_cost_shared, static_argnums=0)(*args)
    theta0, real = jax.jit(grid_starts_shared, static_argnums=(0, 8))(*args, 3)
    per_table = jax.jit(grid_scan, static_argnums=0)
    for b in range(4):
        data = ProblemData(geom=geom, y=y[b], sqrt_w=jnp.ones_like(y[b]), free=free, theta_fixed=fixed)
        c0, t0 = per_table(spec, data, w_lin[b], mg, ng)
        np.testing.assert_allclose(cost[..., b], c0, rtol=1e-10)
        # the batch's own score picks (a plateau of scores equal but for rounding, where a lobe
        # sees no sample, has no order that two summation orders agree on)
        idx = select_starts_jax(distinct_grid(cost[..., b], free, ng), 3)
        np.testing.assert_allclose(theta0[b], np.asarray(t0).reshape(-1, 4)[idx], rtol=1e-9, atol=1e-14)
        assert np.all(theta0[b][:, 1] == 1.7)  # the held n
        assert np.all(real[b])


def test_select_starts_jax_with_tables_last_is_the_selection_of_each():
    rng = np.random.default_rng(1)
    cost = np.round(rng.random((34, 9, 6)) * 4) / 4
    cost[rng.random(cost.shape) < 0.1] = np.inf
    idx = np.asarray(select_starts_jax(jnp.asarray(cost), 4))
    assert idx.shape == (4, 6)
    for b in range(6):
        np.testing.assert_array_equal(idx[:, b], np.asarray(select_starts_jax(jnp.asarray(cost[..., b]), 4)))


@pytest.fixture(scope="module")
def cornell_batch():
    _, _, tables = grey_tables(40)
    return tables, bf.fit_batch(tables, n_starts=3)


def test_a_table_in_a_batch_gets_the_answer_it_gets_alone(cornell_batch):
    """The issue's tolerances against the table fitted alone by the same solver (a batch of one):
    statuses equal, theta to 1e-8, cost to 1e-12; and fit()'s status and warnings (fit() runs the
    engine's program: theta within its tolerance, tests/test_batch.py)."""
    tables, res = cornell_batch
    for i, table in enumerate(tables):
        alone = bf.fit_batch([table], n_starts=3)
        assert res.status[i] == alone.status[0], i
        np.testing.assert_allclose(res.theta[i], alone.theta[0], rtol=1e-8, atol=1e-300)
        assert res.cost[i] == pytest.approx(alone.cost[0], rel=1e-12)
        single = bf.fit(table, covariance="robust")
        assert res.status[i] == single.status
        assert [w.code for w in res.warnings[i]] == list(single.warning_codes)


def test_permuting_the_batch_permutes_the_answers(cornell_batch):
    tables, res = cornell_batch
    order = [3, 0, 4, 2, 1]
    again = bf.fit_batch([tables[k] for k in order], n_starts=3)
    np.testing.assert_allclose(again.theta, res.theta[order], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(again.cost, res.cost[order], rtol=1e-12)
    assert again.status == tuple(res.status[k] for k in order)
    np.testing.assert_array_equal(again.steps, res.steps[order])


def test_hopeless_tables_leave_the_others_unchanged_and_name_their_status(texels):
    """All zeros, and a table whose lobe no sample sees (a mirror lobe away from every pair's half
    vector), beside ordinary tables: the ordinary ones get the answers they get alone."""
    wi, wo, values = texels
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    zeros = np.zeros_like(values[0])
    # m = 1e-4: D at every sample's half vector underflows, so only the diffuse part is seen
    unseen = np.asarray(bf.evaluate(bf.CookTorrance(m=1e-4, kd=[0.3], ks=[0.5], n=1.5), wi, wo))
    assert np.min(1 - h[:, 2]) > 1e-4  # no half vector within the lobe
    mixed = np.stack([values[0], zeros, values[1], unseen, values[2]])
    res = bf.fit_batch(mixed, wi, wo, channels=["Y"])
    alone = bf.fit_batch(values[:3], wi, wo, channels=["Y"])
    np.testing.assert_allclose(res.theta[[0, 2, 4]], alone.theta, rtol=1e-12)
    np.testing.assert_allclose(res.cost[[0, 2, 4]], alone.cost, rtol=1e-12)
    assert [res.status[k] for k in (0, 2, 4)] == list(alone.status)
    # all zeros: nothing to fit but the bounds, kd = ks = 0, and m, n not identified
    assert res.theta[1, 2] == 0 and res.theta[1, 3] == 0
    assert {"m_not_identified", "n_not_identified"} <= {w.code for w in res.warnings[1]}
    # the unseen lobe: the diffuse part is fitted, the lobe is reported as such (no silent pass)
    assert res.theta[3, 2] == pytest.approx(0.3, rel=1e-6)
    codes = {w.code for w in res.warnings[3]}
    assert res.status[3] != "converged" or codes & {"m_not_identified", "m_unresolved"}, (
        res.status[3],
        codes,
    )


def test_the_stock_optimistix_lm_reaches_the_same_costs_for_a_batch(texels):
    wi, wo, values = texels
    fast = bf.fit_batch(values, wi, wo, channels=["Y"])
    stock = bf.fit_batch(values, wi, wo, channels=["Y"], solver="optx-lm")
    both = np.asarray(fast.ok) & np.asarray(stock.ok)
    assert both.sum() >= 10
    rel = (fast.cost - stock.cost) / stock.cost
    assert np.all(rel[both] <= 1e-9), rel


def test_the_quick_report_of_plain_tables_is_the_per_table_report(texels, cornell_batch, monkeypatch):
    """_plain_tables skips the per-table report where its array tests show nothing to report:
    every table's status and warnings, made both ways, agree."""
    wi, wo, values = texels
    original = _batch._plain_tables
    for args, kw in (((values, wi, wo), {"channels": ["Y"]}), ((cornell_batch[0],), {})):
        taken = []

        def spy(res, setup, warnings=False, taken=taken):
            out = original(res, setup, warnings)
            taken.append(out)
            return out

        with monkeypatch.context() as m:
            m.setattr(_batch, "_plain_tables", spy)
            quick = bf.fit_batch(*args, **kw)
            m.setattr(
                _batch, "_plain_tables", lambda res, setup, warnings=False: np.zeros(len(res.steps), bool)
            )
            full = bf.fit_batch(*args, **kw)
        assert quick.status == full.status and quick.messages == full.messages
        assert [tuple(w) for w in quick.warnings] == [tuple(w) for w in full.warnings]
        assert any(t.any() for t in taken)  # the quick path was taken for some tables


def _peer_texel(index: int):
    """Texel ``index`` of the C++ peer's texel recipe (``../shared/peers/ceres``), written out in
    NumPy from its description: 64 pairs with cosines in 0.1..1, m, n, kd, ks uniform in
    0.1..0.5, 1.3..2.0, 0.05..0.5, 0.2..0.9, values times exp(0.02 N(0, 1)); the draws of 16,384
    texels from seed 777, so that ``index`` is the texel a benchmark run met. Returns
    ``(wi, wo, y (64, 1), truth, f)`` with ``f(theta)`` the model in NumPy."""
    rng = np.random.default_rng(777)
    t, s = 16384, 64

    def directions():
        c, phi = rng.uniform(0.1, 1.0, s), rng.uniform(0.0, 2 * np.pi, s)
        sin = np.sqrt(1 - c * c)
        return np.stack([sin * np.cos(phi), sin * np.sin(phi), c], -1)

    wi, wo = directions(), directions()
    bounds = ((0.1, 0.5), (1.3, 2.0), (0.05, 0.5), (0.2, 0.9))  # m, n, kd, ks
    truth = np.stack([rng.uniform(lo, hi, t) for lo, hi in bounds], -1)
    noise = rng.standard_normal((t, s))[index]
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    c, cos2 = np.sum(wo * h, -1), h[:, 2] ** 2
    g_vc = np.minimum(1, np.minimum(2 * h[:, 2] * wo[:, 2] / c, 2 * h[:, 2] * wi[:, 2] / c))

    def f(theta):  # Cook & Torrance 1982 with Beckmann's D and the exact dielectric Fresnel
        m, n, kd, ks = theta
        d = np.exp(-(1 - cos2) / cos2 / m**2) / (np.pi * m**2 * cos2**2)
        g = np.sqrt(n**2 - 1 + c**2)
        fr = 0.5 * (g - c) ** 2 / (g + c) ** 2 * (1 + ((c * (g + c) - 1) / (c * (g - c) + 1)) ** 2)
        return kd / np.pi + ks * fr * d * g_vc / (4 * wi[:, 2] * wo[:, 2])

    return wi, wo, (f(truth[index]) * np.exp(0.02 * noise))[:, None], truth[index], f


def test_a_table_that_slides_to_the_n_limit_gets_the_retry_and_its_finite_optimum():
    """Texel 6,879 of the peer's recipe (n = 1.98): from its best grid point LM slides onto the
    F = 1 plateau and stops at n ~ 1e12 with 5.3 times the cost at the truth. Tables whose n ran
    past the grid's limit column get the retry's grid points (``_ran_to_the_n_limit``); this
    one then reaches the basin of the truth."""
    wi, wo, y, truth, f = _peer_texel(6879)
    cost_truth = 0.5 * np.sum((f(truth) - y[:, 0]) ** 2)
    result = bf.fit_batch(y[None], wi, wo, channels=["Y"], loss="l2")
    assert result.status[0] == "converged"
    assert 0.5 * np.sum((f(result.theta[0]) - y[:, 0]) ** 2) <= 1.01 * cost_truth
    assert abs(result.theta[0, 1] - truth[1]) < 0.3


def test_the_n_limit_retry_never_makes_an_answer_worse(texels, monkeypatch):
    """Tables of F = 1 data at every angle (2 % noise, 64 pairs) stop at the n -> inf limit. The
    retry keeps such an answer unless a finite-n start reaches a lower cost: with one noise draw
    it does (n = 5.6 at 0.36 of the cost; its first answer at the limit was not a minimum), with
    the other the limit stays, to the bit. The reference is the same fit with the retry off."""
    wi, wo, _ = texels
    p = bf.CookTorrance(m=0.2, kd=[0.2], ks=[0.5], n=1.5, fresnel="none")
    f = np.asarray(bf.evaluate(p, wi, wo))
    y = np.stack([f * np.exp(0.02 * np.random.default_rng(s).standard_normal((64, 1))) for s in (9, 10)])
    with_retry = bf.fit_batch(y, wi, wo, channels=["Y"], loss="l2")
    never = lambda spec, theta, free: np.zeros(len(theta), bool)  # noqa: E731
    monkeypatch.setattr(_lockstep, "_ran_to_the_n_limit", never)
    without = bf.fit_batch(y, wi, wo, channels=["Y"], loss="l2")
    assert np.all(without.theta[:, 1] > 1e3)  # both first answers are at the limit
    assert with_retry.cost[0] < 0.5 * without.cost[0] and with_retry.theta[0, 1] < 10
    np.testing.assert_array_equal(with_retry.theta[1], without.theta[1])
    assert list(with_retry.status) == list(without.status) == ["converged", "converged"]


def test_tables_of_more_parameters_than_the_gram_routes_limit_are_answered_by_the_qr(monkeypatch):
    """Three channels (P = 8) are past GRAM_MAX_PARAMETERS: the answers come from the QR program
    alone, whose size does not grow like P^3 (the written-out Gram route took 25 s to trace and
    compile for a fit_batch of six RGB texels). The shapes of the five texels that
    tests/test_maps_export.py fits as maps, so that the programs are those of that file."""
    wi, wo = synthetic.random_pairs(24, seed=4)
    truth = bf.CookTorrance(m=0.2, kd=[0.2, 0.3, 0.1], ks=[0.5, 0.4, 0.6], n=1.5)
    values = np.asarray(bf.evaluate(truth, wi, wo))
    tables = np.stack([values * (1 + 0.1 * k) for k in range(5)])
    programs = []
    answer_program = _lockstep._answer_program
    monkeypatch.setattr(
        _lockstep, "_answer_program", lambda cfg: programs.append(cfg.gram) or answer_program(cfg)
    )
    res = bf.fit_batch(tables, wi, wo, channels=["R", "G", "B"], weights=np.ones_like(tables))
    assert res.theta.shape[1] == 8 > _lockstep.GRAM_MAX_PARAMETERS
    assert programs == [False]
    assert list(res.status) == ["converged"] * 5
    assert np.all(np.isfinite(res.stderr_vector)) and np.all(res.stderr_vector < 1e-6)


@pytest.mark.parametrize("covariance", ["robust", "gauss-newton"])
def test_the_tables_named_for_the_qr_covariance_get_the_qr_answer(texels, monkeypatch, covariance):
    """The answers' covariance by the Gram matrix (CholeskyQR2), with the tables that
    gram_untrusted names (a condition number above GRAM_CONDITION or not finite) answered again by
    the QR program: with the threshold lowered to the batch's median condition number, those tables
    get exactly the answer of a batch answered by the QR alone, and the others the same to
    cond^2 eps. A table whose lobe no sample sees (m and n unidentified: zero Jacobian columns)
    keeps its infinite standard errors, and the QR program runs only when some table needs it."""
    from brdf_fit.fitting import _covariance

    wi, wo, values = texels
    unseen = np.asarray(bf.evaluate(bf.CookTorrance(m=1e-4, kd=[0.3], ks=[0.5], n=1.5), wi, wo))
    tables = np.concatenate([values, unseen[None]])
    fit = lambda: bf.fit_batch(tables, wi, wo, channels=["Y"], covariance=covariance)  # noqa: E731
    programs = []
    answer_program = _lockstep._answer_program
    monkeypatch.setattr(
        _lockstep, "_answer_program", lambda cfg: programs.append(cfg.gram) or answer_program(cfg)
    )
    gram = fit()
    monkeypatch.setattr(_lockstep, "GRAM_MAX_PARAMETERS", 0)  # every table by the QR
    qr = fit()
    monkeypatch.setattr(_lockstep, "GRAM_MAX_PARAMETERS", _covariance.GRAM_MAX_PARAMETERS)
    cond = qr.condition_number
    assert np.all(np.isfinite(cond))
    monkeypatch.setattr(_covariance, "GRAM_CONDITION", float(np.median(cond)))
    mixed = fit()
    assert programs == [True, False, True, False]  # none named; all by the QR; the named ones
    named = ~(cond <= np.median(cond))
    assert 3 <= np.sum(named) <= 9
    for res in (gram, mixed):
        np.testing.assert_array_equal(res.theta, qr.theta)
        np.testing.assert_array_equal(np.isinf(res.stderr_vector), np.isinf(qr.stderr_vector))
    assert np.all(np.isinf(qr.stderr_vector[-1, :2]))
    for name in ("stderr_vector", "covariance", "condition_number"):
        got, want = getattr(mixed, name), getattr(qr, name)
        np.testing.assert_array_equal(got[named], want[named], err_msg=name)
        rel = np.maximum(1e-10, 10 * cond**2 * np.finfo(float).eps)
        for k in np.flatnonzero(~named):
            np.testing.assert_allclose(getattr(gram, name)[k], want[k], rtol=rel[k], err_msg=name)


def _queue_rows(texels, starts=4):
    """Rows of the lockstep problem: each texel from ``starts`` points of a small grid in (m, n),
    kd and ks at 0.2 (unconstrained starts), with a NaN row and an all-zero row among them."""
    wi, wo, values = texels
    spec = ModelSpec(n_channels=1, loss="l2")
    geom = _lockstep._geometry(jnp.asarray(wi), jnp.asarray(wo))
    grid = [(m, n) for m in (0.08, 0.2, 0.45) for n in (1.3, 2.5)][:starts]
    theta = np.array([[m, n, 0.2, 0.2] for _ in values for m, n in grid])
    y = np.repeat(values, len(grid), axis=0)
    y[5] = np.nan
    y[11] = 0.0
    free = np.ones_like(theta, bool)
    u0 = to_unconstrained(theta, free, lower=spec.n_lower)
    rows = {"y": y, "sqrt_w": np.ones_like(y), "free": free, "fixed": np.zeros_like(theta)}
    return spec, geom, u0, rows


def _solve(spec, geom, u0, rows, chunk, max_steps=200, devices=None):
    return _lockstep.solve_rows(spec, geom, u0, rows, 1e-8, 1e-10, max_steps, chunk=chunk, devices=devices)


def _assert_same_solves(a, b):
    u, code, steps, cost = a
    np.testing.assert_array_equal(code, b[1])
    np.testing.assert_array_equal(steps, b[2])
    np.testing.assert_allclose(u, b[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cost, b[3], rtol=1e-12, atol=1e-300)


@pytest.fixture(scope="module")
def queue_rows(texels):
    return _queue_rows(texels)


def test_the_work_queue_gives_each_row_the_answer_of_the_chunked_solve(queue_rows):
    """48 rows in slots of 4 (two blocks of 32 and 16 rows, refilled as rows stop, the last rows
    handed back to the chunked loop) against the chunked loop alone (one chunk of 64): the same
    codes and step counts, u to 1e-9, costs to 1e-12; the NaN row is named non-finite. The same
    with the blocks on two devices."""
    spec, geom, u0, rows = queue_rows
    assert u0.shape[0] >= _lockstep.QUEUE_BLOCK * 4 + _lockstep.QUEUE_CHUNKS * 4
    queued = _solve(spec, geom, u0, rows, chunk=4)
    chunked = _solve(spec, geom, u0, rows, chunk=64)
    _assert_same_solves(queued, chunked)
    assert queued[1][5] == int(NONFINITE)
    assert np.sum(queued[1] == 0) >= 40  # converged: the fit is exercised, not only its failures
    assert len(set(queued[2].tolist())) > 3  # rows stop at different steps: slots are refilled
    # the blocks going round two devices (here the same one twice: the placement and the order
    # of the reads are those of two)
    _assert_same_solves(_solve(spec, geom, u0, rows, chunk=4, devices=[jax.devices()[0]] * 2), chunked)


def test_the_work_queue_answers_do_not_depend_on_the_order_of_the_rows(queue_rows):
    spec, geom, u0, rows = queue_rows
    order = np.random.default_rng(7).permutation(u0.shape[0])
    queued = _solve(spec, geom, u0, rows, chunk=4)
    again = _solve(spec, geom, u0[order], {k: v[order] for k, v in rows.items()}, chunk=4)
    _assert_same_solves(again, tuple(v[order] for v in queued))


def test_the_work_queue_stops_every_row_at_the_step_limit(queue_rows):
    spec, geom, u0, rows = queue_rows
    queued = _solve(spec, geom, u0, rows, chunk=4, max_steps=3)
    _assert_same_solves(queued, _solve(spec, geom, u0, rows, chunk=64, max_steps=3))
    assert np.max(queued[2]) == 3
    assert np.sum(queued[1] == int(MAX_STEPS)) >= 10


def test_rows_taken_for_the_solver_are_the_indexed_rows_and_a_run_of_them_a_view():
    from brdf_fit.fitting._lockstep import _take_rows

    v = np.arange(5 * 3 * 2, dtype=float).reshape(5, 3, 2)
    for idx in ([0, 1, 2, 3, 4], [1, 2, 3], [3], [0, 2, 4], [2, 3, 3, 3], [4, 3], [1, 3, 2], []):
        idx = np.asarray(idx, int)
        np.testing.assert_array_equal(_take_rows(v, idx), v[idx])
    assert np.shares_memory(_take_rows(v, np.arange(1, 4)), v)
    assert not np.shares_memory(_take_rows(v, np.array([2, 3, 3])), v)
