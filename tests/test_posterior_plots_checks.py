"""The corner plot's layout and overlays, the trace plot's envelope of long chains, and the
posterior predictive check's figure.

The plotting functions are exercised on hand-made inputs (Gaussian samples, a Laplace
approximation whose scale is set by the test, a PosteriorChecks with known outside values), and
once through :class:`Posterior` on a short chain of the shared synthetic table.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from posterior_cases import well_identified

from brdf_fit._errors import BRDFFitError
from brdf_fit.uncertainty import posterior
from brdf_fit.uncertainty._checks import PosteriorChecks
from brdf_fit.uncertainty._laplace import LaplaceApproximation
from brdf_fit.uncertainty._plots import _envelope, corner_plot, predictive_plot, trace_plot

NAMES = ("m", "n", "kd[Y]", "ks[Y]", "sigma")
MEAN = np.array([0.2, 1.5, 0.3, 0.5, 0.03])
SD = np.array([0.01, 0.05, 0.004, 0.02, 0.002])
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(0)
    return MEAN + SD * rng.standard_normal((4000, MEAN.size))


def _laplace(sd=SD, mean=MEAN):
    return LaplaceApproximation(NAMES, np.asarray(mean, float), np.diag(np.asarray(sd, float) ** 2), "test")


def _panels(fig, k):
    """``{(row, col): Axes}`` of the lower triangle, from the axes' grid positions."""
    out = {}
    for ax in fig.axes:
        ss = ax.get_subplotspec()
        if ss is not None and ss.get_gridspec().nrows == k:
            out[(ss.rowspan.start, ss.colspan.start)] = ax
    return out


def _count(ax, gid):
    return sum(line.get_gid() == gid for line in ax.get_lines())


def test_corner_plot_axes_fill_the_figure(samples):
    fig = corner_plot(samples, NAMES, laplace=_laplace())
    ext = np.array([ax.get_position().extents for ax in fig.axes])  # x0, y0, x1, y1 in figure units
    assert ext[:, 2].max() - ext[:, 0].min() > 0.9
    assert ext[:, 3].max() - ext[:, 1].min() > 0.9
    assert len(fig.axes) == 15


def test_on_scale_laplace_is_drawn_everywhere(samples):
    fig = corner_plot(samples, NAMES, laplace=_laplace())
    panels = _panels(fig, 5)
    assert len(panels) == 15
    for (i, j), ax in panels.items():
        assert _count(ax, "laplace") == (1 if i == j else 2), (i, j)


@pytest.mark.parametrize(
    "change",
    [
        {"sd": 100.0},  # 100x the samples' sd
        {"sd": 0.01},  # a hundredth
        {"sd": np.nan},
        {"mean": 50.0},  # mean outside the panel's range (in units of the sd)
    ],
)
def test_off_scale_laplace_is_not_drawn(samples, change):
    bad = 1  # n
    sd, mean = SD.copy(), MEAN.copy()
    if "sd" in change:
        sd[bad] *= change["sd"]
    else:
        mean[bad] += change["mean"] * SD[bad]
    fig = corner_plot(samples, NAMES, laplace=_laplace(sd, mean))
    for (i, j), ax in _panels(fig, 5).items():
        expect = 0 if bad in (i, j) else (1 if i == j else 2)
        assert _count(ax, "laplace") == expect, (change, i, j)
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert "off scale, not drawn: n" in legend


def test_least_squares_fit_is_marked_apart_from_truths(samples):
    fit = [*(MEAN[:4] + 0.5 * SD[:4]), None]  # no fit value for sigma
    fig = corner_plot(samples, NAMES, fit=fit, truths=list(MEAN))
    panels = _panels(fig, 5)
    # the cross in every 2-D panel of two fitted parameters, lines elsewhere; none for sigma alone
    ax = panels[(1, 0)]
    marks = [line for line in ax.get_lines() if line.get_gid() == "least_squares"]
    assert any(line.get_marker() == "X" for line in marks)
    assert np.allclose(next(m for m in marks if m.get_marker() == "X").get_xydata(), [[fit[0], fit[1]]])
    assert _count(panels[(4, 4)], "least_squares") == 0
    assert _count(panels[(4, 0)], "least_squares") == 1  # the vertical line at m only
    assert _count(panels[(1, 0)], "truth") == 2
    fit_colour = {line.get_color() for line in ax.get_lines() if line.get_gid() == "least_squares"}
    truth_colour = {line.get_color() for line in ax.get_lines() if line.get_gid() == "truth"}
    assert fit_colour.isdisjoint(truth_colour)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "least squares" in labels and "truth" in labels


def test_corner_plot_rejects_a_fit_of_the_wrong_length(samples):
    with pytest.raises(ValueError, match="fit"):
        corner_plot(samples, NAMES, fit=[0.2, 1.5])


def _checks(n_rings=4, per_ring=20):
    """A PosteriorChecks with known values outside the band (3 in the second ring)."""
    theta_i = np.repeat(np.linspace(10.0, 70.0, n_rings), per_ring)
    theta_o = np.tile(np.linspace(0.0, 80.0, per_ring), n_rings)
    n = theta_i.size
    rng = np.random.default_rng(1)
    res = 0.01 * rng.standard_normal((n, 1))
    band = np.stack([np.minimum(res, 0) - 0.02, np.maximum(res, 0) + 0.02])  # all hold 0 ...
    out = np.zeros(n, bool)
    out[[per_ring, per_ring + 5, per_ring + 9]] = True  # ... but these
    res[out, 0] = 0.05
    band[:, out, 0] = np.array([0.03, 0.07])[:, None]
    inside = (band[0] <= 0) & (0 <= band[1])
    ring = np.repeat(np.arange(n_rings), per_ring)
    count = np.bincount(ring, minlength=n_rings).astype(float)
    by_ring = np.bincount(ring, weights=inside[:, 0], minlength=n_rings) / count
    return PosteriorChecks(
        level=0.9,
        inside_share=float(inside.mean()),
        ring_theta_i=np.linspace(10.0, 70.0, n_rings),
        inside_by_ring=by_ring,
        count_by_ring=count,
        theta_i_deg=theta_i,
        theta_o_deg=theta_o,
        residual=res,
        band=band,
        inside=inside,
        structure_share=0.5,
        structure_z=0.0,
    )


def test_predictive_plot_writes_png_and_refuses_to_overwrite(tmp_path):
    c = _checks()
    path = tmp_path / "predictive.png"
    fig = predictive_plot(c, path)
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > 10_000
    ax0, ax1 = fig.axes
    assert f"{100 * c.inside_share:.1f} %" in ax0.get_title()
    assert any(np.allclose(line.get_ydata(), 90.0) for line in ax0.get_lines())  # nominal level
    outside = [line for line in ax1.get_lines() if line.get_markerfacecolor() == "none"]
    assert len(outside) == 1 and len(outside[0].get_xdata()) == 3
    with pytest.raises(BRDFFitError, match="exists"):
        predictive_plot(c, path)
    assert path.read_bytes() == data
    predictive_plot(replace(c, inside_share=0.5), path, force=True)
    assert path.read_bytes() != data


def test_predictive_plot_leaves_out_values_not_in_the_likelihood():
    c = _checks()
    inside = c.inside.copy()
    inside[:5] = False  # not kept: residual 0, band around 0, yet not inside
    res = c.residual.copy()
    res[:5] = 0.0
    fig = predictive_plot(replace(c, inside=inside, residual=res))
    outside = [line for line in fig.axes[1].get_lines() if line.get_markerfacecolor() == "none"]
    assert len(outside[0].get_xdata()) == 3


@pytest.fixture(scope="module")
def post():
    # a short chain (no climb to the mode): enough for the plots, not for the numbers
    return posterior(well_identified(), nsteps=300, seed=0, find_mode=False)


def test_posterior_corner_marks_the_least_squares_fit(post, tmp_path):
    fig = post.corner(tmp_path / "corner.png")
    assert (tmp_path / "corner.png").read_bytes()[:8] == PNG
    fit = post.fit_values()
    theta = dict(zip(post.fit_result.parameter_names, post.fit_result.theta, strict=True))
    for name, value in zip(post.names, fit, strict=True):
        assert value is None if name not in theta else value == pytest.approx(theta[name])
    assert fit[post.names.index("sigma")] is None
    panels = _panels(fig, len(post.names))
    i, j = post.names.index("n"), post.names.index("m")
    cross = [
        line
        for line in panels[(i, j)].get_lines()
        if line.get_gid() == "least_squares" and line.get_marker() == "X"
    ]
    assert len(cross) == 1 and np.allclose(cross[0].get_xydata(), [[fit[j], fit[i]]])
    assert "least squares" in [t.get_text() for t in fig.legends[0].get_texts()]
    plain = post.corner(fit=False)
    assert not any(line.get_gid() == "least_squares" for ax in plain.axes for line in ax.get_lines())


def test_posterior_predictive(post, tmp_path):
    path = tmp_path / "predictive.png"
    post.predictive(path)
    assert path.read_bytes()[:8] == PNG
    with pytest.raises(BRDFFitError, match="exists"):
        post.predictive(path)
    post.predictive(path, force=True)
    with pytest.raises(BRDFFitError, match="no checks"):
        replace(post, checks=None).predictive()


def test_the_envelope_keeps_each_runs_extremes_at_their_steps_in_their_order():
    """Against a loop over the runs of ``ceil(n / bins)`` steps: each run's lowest and highest
    value, at their steps, the earlier first; the last run shorter than the others."""
    rng = np.random.default_rng(5)
    path = np.cumsum(rng.standard_normal((1003, 3)), axis=0)
    steps, values = _envelope(path, 10)
    per = 101
    assert steps.shape == values.shape == (20, 3)
    for w in range(3):
        for b in range(10):
            run = path[b * per : (b + 1) * per, w]
            lo, hi = b * per + int(np.argmin(run)), b * per + int(np.argmax(run))
            assert list(steps[2 * b : 2 * b + 2, w]) == sorted([lo, hi]), (w, b)
        np.testing.assert_array_equal(values[:, w], path[steps[:, w], w])


def test_a_long_chains_trace_plot_looks_like_the_plot_of_every_step(monkeypatch):
    """The envelope's picture against that of every step of every walker (TRACE_BINS out of
    reach): the same pixels to within the antialiasing of the lines."""
    import io

    from PIL import Image

    import brdf_fit.uncertainty._plots as plots

    rng = np.random.default_rng(6)
    chain = np.cumsum(rng.standard_normal((5400, 12, 2)) * 0.01, axis=0) + rng.standard_normal((1, 12, 2))

    def pixels():
        buf = io.BytesIO()
        trace_plot(chain, ["a", "b"], burn_in=1000).savefig(buf, format="png")
        return np.asarray(Image.open(buf).convert("L"), float)

    envelope = pixels()
    monkeypatch.setattr(plots, "TRACE_BINS", 10**9)
    every_step = pixels()
    d = np.abs(envelope - every_step)
    assert d.mean() < 2.0 and np.mean(d > 32) < 0.005, (d.mean(), np.mean(d > 32))
