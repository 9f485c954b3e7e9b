"""Synthetic measurements: instrument geometries, noise models, reproducibility, metadata."""

from __future__ import annotations

import math

import numpy as np
import pytest

from data_loaders import BRDFTable, LoaderError, synthetic


def lambert_plus_lobe(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """A small numpy model (no brdf_fit import): kd/pi + a Phong lobe, 2 channels."""
    r = np.stack([-wi[:, 0], -wi[:, 1], wi[:, 2]], axis=1)  # mirror of wi about the normal
    lobe = np.maximum((r * wo).sum(axis=1), 0.0) ** 20
    return np.stack([0.3 / math.pi + lobe, 0.1 / math.pi + 0.5 * lobe], axis=1)


def _astm_angles_by_hand(path) -> np.ndarray:
    rows = []
    started = False
    for line in path.read_text().splitlines():
        if line.startswith("VARS"):
            started = True
            continue
        if started and line.strip():
            rows.append([float(x) for x in line.split(",")[:4]])
    return np.asarray(rows)


def test_cornell_embedded_grid_matches_the_real_files(measured):
    emb, src = synthetic.cornell_angles("embedded")
    assert src == "embedded" and emb.shape == (1439, 4)
    for name in ("krylon_blue.astm", "garnet_red_RGB.astm"):
        real = _astm_angles_by_hand(measured / "cornell-pcg" / name)
        assert real.shape == (1439, 4)
        # same set of directions: each real row has an embedded row within the printed precision
        d = np.abs(real[:, None, :] - emb[None, :, :]).max(axis=2)
        assert d.min(axis=1).max() < 1e-6  # 6 printed decimals: rounding <= 5e-7 rad
        assert d.min(axis=0).max() < 1e-6  # and the other way round (no extra embedded rows)


def test_cornell_geometry_sources_agree(measured):
    wi_e, wo_e = synthetic.cornell_geometry("embedded")
    wi_f, wo_f = synthetic.cornell_geometry("file")
    assert wi_f.shape == wo_f.shape == (1439, 3)
    # one canonical order whatever the source: same rows in the same order
    assert np.abs(wi_e - wi_f).max() < 1e-6 and np.abs(wo_e - wo_f).max() < 1e-6
    wi_p, _ = synthetic.cornell_geometry(measured / "cornell-pcg" / "acryl_blue.astm")
    assert np.abs(wi_p - wi_f).max() < 1e-6


def test_cornell_embedded_grid_structure():
    a, _ = synthetic.cornell_angles("embedded")
    np.testing.assert_allclose(np.unique(np.round(np.degrees(a[:, 0]), 6)), np.arange(10, 81, 10))
    assert (a[:, 1] == 0).all()
    assert (a[:, 3] <= 0).sum() + np.isclose(a[:, 3], math.pi).sum() == 1439  # one side, plus phi = pi
    wi, wo = synthetic.cornell_geometry("embedded")
    gap = np.degrees(np.arccos(np.clip((wi * wo).sum(1), -1, 1)))
    assert gap.min() > 16.9  # no direction in the retro-reflection zone


def test_cornell_file_source_needs_data(monkeypatch, tmp_path):
    monkeypatch.setenv("BRDF_FIT_DATA", str(tmp_path / "absent"))
    with pytest.raises(LoaderError, match="no Cornell PCG file"):
        synthetic.cornell_geometry("file")
    wi, _ = synthetic.cornell_geometry("auto")  # falls back to the embedded grid
    assert wi.shape == (1439, 3)


def test_inplane_sweep_convention():
    wi, wo = synthetic.inplane_sweep([30.0], [30.0, -30.0, 0.0])
    np.testing.assert_allclose(wi[0], [0.5, 0, math.sqrt(3) / 2], atol=1e-15)
    np.testing.assert_allclose(wo[0], [-0.5, 0, math.sqrt(3) / 2], atol=1e-15)  # +30 = mirror direction
    np.testing.assert_allclose(wo[1], wi[0], atol=1e-15)  # -30 = back toward the light
    np.testing.assert_allclose(wo[2], [0, 0, 1], atol=1e-15)
    _, wo_n = synthetic.inplane_sweep([30.0], [-30.0], specular_side="negative")
    np.testing.assert_allclose(wo_n[0], [-0.5, 0, math.sqrt(3) / 2], atol=1e-15)
    wi, wo = synthetic.inplane_sweep(np.arange(0, 90, 10), np.arange(-80, 81, 5))
    assert wi.shape == (9 * 33, 3)
    with pytest.raises(LoaderError, match="theta_o_deg"):
        synthetic.inplane_sweep([10], [95])


@pytest.mark.parametrize("cosine", [False, True])
def test_random_pairs_distribution(cosine):
    wi, wo = synthetic.random_pairs(40000, seed=3, cosine_weighted=cosine)
    assert wi.shape == wo.shape == (40000, 3)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0, atol=1e-12)
    assert (wi[:, 2] >= 0).all() and (wo[:, 2] >= 0).all()
    # E[cos] = 1/2 (uniform in solid angle), 2/3 (cosine-weighted); sd of the mean ~ 0.0015
    expected = 2 / 3 if cosine else 1 / 2
    assert abs(wi[:, 2].mean() - expected) < 0.006 and abs(wo[:, 2].mean() - expected) < 0.006
    assert abs(wi[:, 0].mean()) < 0.01 and abs(np.arctan2(wi[:, 1], wi[:, 0]).mean()) < 0.05
    again = synthetic.random_pairs(40000, seed=3, cosine_weighted=cosine)
    np.testing.assert_array_equal(again[0], wi)


def test_merl_grid_pairs_are_above_the_horizon():
    wi, wo = synthetic.merl_grid(step=(10, 10, 20))
    assert wi.shape[0] > 0 and (wi[:, 2] > 0).all() and (wo[:, 2] > 0).all()
    # wo is the mirror of wi about the half vector
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    np.testing.assert_allclose((wi * h).sum(1), (wo * h).sum(1), atol=1e-12)


def test_half_diff_pairs_have_the_half_and_difference_angles_they_were_asked_for():
    th, td = [0.0, 7.0, 33.0, 71.0], [5.0, 44.0, 80.0]
    wi, wo = synthetic.half_diff_pairs(th, td)
    assert wi.shape == wo.shape == (12, 3)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-12)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    want_h, want_d = np.meshgrid(th, td, indexing="ij")
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(h[:, 2], -1, 1))), want_h.ravel(), atol=1e-6)
    np.testing.assert_allclose(np.degrees(np.arccos(np.sum(wi * h, axis=1))), want_d.ravel(), atol=1e-6)
    # phi_d = 90 deg: cos theta_i = cos theta_o = cos theta_h cos theta_d (spherical right triangle)
    want_cos = np.cos(np.radians(want_h)) * np.cos(np.radians(want_d))
    np.testing.assert_allclose(wi[:, 2], want_cos.ravel(), atol=1e-12)
    np.testing.assert_allclose(wo[:, 2], want_cos.ravel(), atol=1e-12)
    wi64, _ = synthetic.half_diff_pairs()
    assert wi64.shape == (64, 3)


def test_half_diff_pairs_refuse_a_direction_below_the_horizon():
    with pytest.raises(LoaderError, match=r"\(60, 40, 0\) deg puts a direction at or below the horizon"):
        synthetic.half_diff_pairs([0, 60], [10, 40], phi_d_deg=0.0)
    with pytest.raises(LoaderError, match="theta_d_deg"):
        synthetic.half_diff_pairs([0], [90])


def test_measure_without_noise_is_the_model():
    wi, wo = synthetic.cornell_geometry("embedded")
    t = synthetic.measure(lambert_plus_lobe, wi, wo, ["R", "G"], true_params={"kd": [0.3, 0.1]}, name="demo")
    assert isinstance(t, BRDFTable) and t.sigma is None
    np.testing.assert_array_equal(t.values, lambert_plus_lobe(t.wi, t.wo))
    assert t.metadata["true_params"] == {"kd": [0.3, 0.1]}
    assert t.metadata["sample_name"] == "demo"


def test_measure_lognormal_statistics_and_reproducibility():
    wi, wo = synthetic.random_pairs(20000, seed=1)
    f = lambert_plus_lobe(wi, wo)
    t = synthetic.measure(lambert_plus_lobe, wi, wo, ["R", "G"], noise={"lognormal": 0.1}, seed=7)
    r = np.log(t.values / f)
    assert abs(r.mean()) < 0.004 and abs(r.std() - 0.1) < 0.003  # median-preserving, sd s
    np.testing.assert_allclose(t.sigma, 0.1 * f, rtol=1e-12)
    u = synthetic.measure(lambert_plus_lobe, wi, wo, ["R", "G"], noise={"lognormal": 0.1}, seed=7)
    np.testing.assert_array_equal(u.values, t.values)
    v = synthetic.measure(lambert_plus_lobe, wi, wo, ["R", "G"], noise={"lognormal": 0.1}, seed=8)
    assert not np.array_equal(v.values, t.values)
    assert t.metadata["noise"]["lognormal"] == 0.1 and t.metadata["seed"] == 7


def test_measure_additive_gaussian_keeps_negatives():
    wi, wo = synthetic.random_pairs(20000, seed=2)
    t = synthetic.measure(lambda a, b: np.zeros(len(a)), wi, wo, ["Y"], noise=synthetic.Noise(gaussian=0.01))
    assert abs(t.values.std() - 0.01) < 0.0003
    assert t.metadata["negative_values"]["count"] > 9000  # about half
    np.testing.assert_allclose(t.sigma, 0.01)


def test_measure_grazing_growth():
    wi, wo = synthetic.inplane_sweep(np.full(4000, 0.0), [0.0, 60.0])  # cos_o = 1 and 0.5
    t = synthetic.measure(
        lambda a, b: np.zeros(len(a)), wi, wo, ["Y"], noise={"gaussian": 0.01, "grazing": 1.0}
    )
    normal, at60 = t.values[0::2, 0], t.values[1::2, 0]
    assert abs(normal.std() - 0.01) < 0.0006 and abs(at60.std() - 0.02) < 0.0012  # x (1 + (1/0.5 - 1))


def test_measure_outliers():
    wi, wo = synthetic.random_pairs(1000, seed=4)
    t = synthetic.measure(
        lambert_plus_lobe, wi, wo, ["R", "G"], noise={"outliers": 0.05, "outlier_factor": 4.0}
    )
    rows = np.asarray(t.metadata["outlier_rows"])
    assert len(rows) == 50
    ratio = t.values / lambert_plus_lobe(wi, wo)
    np.testing.assert_allclose(np.delete(ratio, rows, axis=0), 1.0)
    assert set(np.round(ratio[rows].ravel(), 12)) == {4.0, 0.25}


@pytest.mark.parametrize(
    ("noise", "pattern"),
    [({"lognormal": -1}, "lognormal"), ({"outliers": 2}, "fraction"), ({"bogus": 1}, "unknown noise keys")],
)
def test_measure_bad_noise(noise, pattern):
    wi, wo = synthetic.random_pairs(5)
    with pytest.raises(LoaderError, match=pattern):
        synthetic.measure(lambert_plus_lobe, wi, wo, ["R", "G"], noise=noise)


def test_measure_bad_model_output():
    wi, wo = synthetic.random_pairs(5)
    with pytest.raises(LoaderError, match=r"shape \(4, 2\)"):
        synthetic.measure(lambda a, b: np.ones((4, 2)), wi, wo, ["R", "G"])
    with pytest.raises(LoaderError, match="returned nan at row 0"):
        synthetic.measure(lambda a, b: np.full(len(a), np.nan), wi, wo, ["Y"])


def test_measure_a_brdf_fit_model_with_jax_arrays():
    """The intended use: a brdf_fit model passed as a function; jax arrays in and in true_params."""
    import brdf_fit

    params = brdf_fit.CookTorrance(m=0.2, kd=[0.1, 0.2], ks=[0.5, 0.4])
    wi, wo = synthetic.inplane_sweep([30.0], np.arange(-80.0, 81.0, 10.0))
    t = synthetic.measure(
        lambda a, b: brdf_fit.evaluate(params, a, b),
        wi,
        wo,
        ["R", "G"],
        true_params={"m": params.m, "kd": params.kd, "ks": params.ks, "n": params.n},
        geometry="in-plane sweep",
    )
    assert t.metadata["true_params"]["kd"] == pytest.approx([0.1, 0.2])
    # Lambert floor kd/pi everywhere, peak at the mirror direction theta_o = +30
    assert (t.values >= np.array([0.1, 0.2]) / math.pi - 1e-12).all()
    assert np.argmax(t.values[:, 0]) == list(np.arange(-80.0, 81.0, 10.0)).index(30.0)
