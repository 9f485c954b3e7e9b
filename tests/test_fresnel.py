"""Fresnel terms against the textbook s/p amplitude form, and their named special cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import fresnel_textbook

import brdf_fit as bf

THETA = np.radians(np.linspace(0.0, 90.0, 181))
IORS = [1.0 + 1e-6, 1.01, 1.2, 1.33, 1.5, 2.0, 2.42, 3.0, 20.0]


@pytest.mark.parametrize("n", IORS)
def test_fresnel_exact_matches_textbook_from_outside(n):
    c = np.cos(THETA)
    got = np.asarray(bf.fresnel_exact(c, 1.0, n))
    want = fresnel_textbook(c, 1.0, n)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("n", IORS)
def test_fresnel_exact_matches_textbook_from_inside(n):
    # Seen from the denser medium: n_i = n, n_t = 1; includes angles beyond the critical angle.
    # R has an infinite slope at the critical angle, so round-off of one ulp there decides between
    # 1 and 1 - 1e-7: those samples are left out.
    theta = THETA[np.abs(THETA - np.arcsin(min(1.0, 1.0 / n))) > 1e-6]
    c = np.cos(theta)
    got = np.asarray(bf.fresnel_exact(c, n, 1.0))
    want = fresnel_textbook(c, n, 1.0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_fresnel_total_internal_reflection_is_one():
    n = 1.5
    theta_c = np.arcsin(1.0 / n)
    theta = np.linspace(theta_c + 1e-9, np.pi / 2, 50)
    r = np.asarray(bf.fresnel_exact(np.cos(theta), n, 1.0))
    np.testing.assert_array_equal(r, 1.0)
    # ... and R is continuous at the critical angle.
    r_c = float(bf.fresnel_exact(np.cos(theta_c - 1e-10), n, 1.0))  # 1 - R ~ sqrt(distance)
    assert r_c == pytest.approx(1.0, abs=2e-3)


def test_fresnel_total_internal_reflection_gradient_is_finite():
    g = jax.grad(lambda c, n: bf.fresnel_exact(c, n, 1.0), argnums=(0, 1))(0.1, 1.5)
    assert all(np.isfinite(float(x)) for x in g)
    assert float(g[0]) == 0.0 and float(g[1]) == 0.0


@pytest.mark.parametrize("n", IORS)
def test_fresnel_normal_incidence_equals_r0(n):
    assert float(bf.fresnel_exact(1.0, 1.0, n)) == pytest.approx(float(bf.r0_from_ior(1.0, n)), rel=1e-12)
    assert float(bf.fresnel_exact(1.0, n, 1.0)) == pytest.approx(float(bf.r0_from_ior(n, 1.0)), rel=1e-12)


@pytest.mark.parametrize("n", IORS)
def test_fresnel_grazing_is_one(n):
    assert float(bf.fresnel_exact(0.0, 1.0, n)) == pytest.approx(1.0, abs=1e-12)


def test_fresnel_index_matched_interface_reflects_nothing():
    r = np.asarray(bf.fresnel_exact(np.cos(THETA), 1.0, 1.0))
    np.testing.assert_allclose(r, 0.0, atol=1e-15)


@pytest.mark.parametrize("index", [1.0, 1.3])
def test_fresnel_index_matched_interface_at_exactly_grazing_incidence(index):
    # cos = 0 exactly makes g^2 = c^2 + (1 - eta)(1 + eta) = 0, as at a critical angle; it is not
    # total internal reflection (once mistaken for it: R = 1).
    assert float(bf.fresnel_exact(0.0, index, index)) == 0.0
    g = jax.grad(lambda c: bf.fresnel_exact(c, index, index))(0.0)
    assert np.isfinite(float(g))


def test_r0_from_ior_textbook_value():
    assert float(bf.r0_from_ior(1.0, 1.5)) == pytest.approx(0.04, rel=1e-12)
    assert float(bf.ior_from_r0(0.04)) == pytest.approx(1.5, rel=1e-12)


@pytest.mark.parametrize("n", IORS)
def test_schlick_exact_at_normal_and_grazing(n):
    r0 = bf.r0_from_ior(1.0, n)
    assert float(bf.fresnel_schlick(1.0, r0)) == pytest.approx(
        float(bf.fresnel_exact(1.0, 1.0, n)), rel=1e-12
    )
    assert float(bf.fresnel_schlick(0.0, r0)) == pytest.approx(
        float(bf.fresnel_exact(0.0, 1.0, n)), abs=1e-12
    )


def test_schlick_formula():
    c = np.linspace(0, 1, 11)
    np.testing.assert_allclose(
        np.asarray(bf.fresnel_schlick(c, 0.04)), 0.04 + 0.96 * (1 - c) ** 5, rtol=1e-14
    )


METALS = {  # ../shared/data/ior.md (Tungsten's table), red channel
    "Au": (0.1431, 3.9832),
    "Ag": (0.1553, 4.8283),
    "Cu": (0.2004, 3.9129),
    "Al": (1.6575, 9.2239),
    "Cr": (4.3697, 5.2064),
}


@pytest.mark.parametrize("xp", [jnp, np], ids=["jax", "numpy"])
@pytest.mark.parametrize("metal", sorted(METALS))
def test_fresnel_conductor_matches_complex_textbook(metal, xp):
    eta, k = METALS[metal]
    c = np.cos(THETA)
    got = bf.fresnel_conductor(c, eta, k, xp=xp)
    assert isinstance(got, np.ndarray) == (xp is np)  # the host path makes no JAX arrays
    want = fresnel_textbook(c, 1.0, eta + 1j * k)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("xp", [jnp, np], ids=["jax", "numpy"])
def test_fresnel_conductor_with_zero_k_is_dielectric(xp):
    c = np.cos(THETA)
    np.testing.assert_allclose(
        np.asarray(bf.fresnel_conductor(c, 1.5, 0.0, xp=xp)),
        np.asarray(bf.fresnel_exact(c, 1.0, 1.5)),
        atol=1e-12,
    )


def test_fresnel_broadcasts_nd():
    c = jnp.linspace(0, 1, 24).reshape(2, 3, 4)
    n = jnp.array([1.2, 1.5, 2.0, 3.0])
    assert bf.fresnel_exact(c, 1.0, n).shape == (2, 3, 4)
    assert bf.fresnel_schlick(c, bf.r0_from_ior(1.0, n)).shape == (2, 3, 4)
    assert bf.fresnel_conductor(c, n, 2.0).shape == (2, 3, 4)


def test_fresnel_nan_input_propagates_nan():
    # NaN in is NaN out (not silently 0 or 1), as colour-science does.
    assert np.isnan(float(bf.fresnel_exact(jnp.nan, 1.0, 1.5)))


@pytest.mark.parametrize("n", [1.0 + 1e-6, 1.5, 20.0])
@pytest.mark.parametrize("side", ["outside", "inside"])
def test_fresnel_gradients_match_finite_differences(n, side):
    ni, nt = (1.0, n) if side == "outside" else (n, 1.0)
    for c in [0.05, 0.3, 0.7, 0.99]:
        gc, gn = jax.grad(
            lambda c_, n_: bf.fresnel_exact(
                c_, ni if side == "outside" else n_, n_ if side == "outside" else nt
            ),
            argnums=(0, 1),
        )(c, n)
        h = min(1e-6, (n - 1.0) / 10)  # the step must not cross the index-matched n = 1
        fd_c = (float(bf.fresnel_exact(c + h, ni, nt)) - float(bf.fresnel_exact(c - h, ni, nt))) / (2 * h)
        if side == "outside":
            fd_n = (float(bf.fresnel_exact(c, 1.0, n + h)) - float(bf.fresnel_exact(c, 1.0, n - h))) / (2 * h)
        else:
            fd_n = (float(bf.fresnel_exact(c, n + h, 1.0)) - float(bf.fresnel_exact(c, n - h, 1.0))) / (2 * h)
        assert float(gc) == pytest.approx(fd_c, rel=1e-5, abs=1e-7)
        assert float(gn) == pytest.approx(fd_n, rel=1e-5, abs=1e-7)


def test_fresnel_float32_matches_float64():
    c = np.cos(THETA)
    r32 = np.asarray(bf.fresnel_exact(jnp.asarray(c, jnp.float32), 1.0, jnp.float32(1.5)))
    assert r32.dtype == np.float32
    np.testing.assert_allclose(r32, fresnel_textbook(c, 1.0, 1.5), rtol=2e-5, atol=1e-6)


@pytest.mark.parametrize("n", [1.3, 1.7, 2.4])
def test_schlick_error_lives_with_the_physics(n):
    """Layering: the exporter's plan needs Schlick's error, so it lives in brdf_fit.physics;
    the reports build on it. Checked against a dense scan of the textbook Fresnel written here."""
    from brdf_fit.physics._schlick_error import schlick_error
    from brdf_fit.reports import _fresnel as report

    assert report.schlick_error is schlick_error  # a plain import, no second definition
    t = np.radians(np.linspace(0.0, 40.0, 400_001))
    r0 = ((n - 1) / (n + 1)) ** 2
    want = np.max(np.abs(r0 + (1 - r0) * (1 - np.cos(t)) ** 5 - fresnel_textbook(np.cos(t), 1.0, n)))
    assert schlick_error(n, (0.0, 40.0)).outside.max_abs == pytest.approx(want, rel=1e-8)


def test_export_plan_does_not_import_the_reports():
    import subprocess
    import sys

    code = (
        "import sys, brdf_fit.export._plan, brdf_fit.export._glsl, brdf_fit.export._hlsl\n"
        "print(sorted(m for m in sys.modules if m.startswith('brdf_fit.reports')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
