"""The stability catalogue: each case's expected outcome, stated here independently of the code.

Every case builds its data and fits it once (cached for the session). The expectations are the
physics of each case: which parameters the data determine, which warning a user must see.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from brdf_fit.reports import stability

#: case -> (parameters that must be recovered, relative tolerance, warnings that must be given)
EXPECTED = {
    "mirror_m_1e-3": (("m", "n", "kd", "ks"), 0.05, ()),
    "mirror_m_1e-4": (("kd",), 0.02, ("m_not_identified",)),
    "rough_m_1": (("m", "kd", "ks"), 0.10, ()),
    "grazing_89.9": (("m", "n", "kd", "ks"), 0.05, ()),
    "grazing_89.99": (("m", "n", "kd", "ks"), 0.05, ()),
    "n_dot_h_near_0": (("m", "n", "kd", "ks"), 0.05, ()),
    "n_1_plus_1e-6": (("kd",), 0.05, ("m_not_identified", "n_not_identified")),
    "n_20": (("m", "kd"), 0.05, ("n_ks_tradeoff",)),
    "total_internal_reflection": (("m", "kd", "ks"), 0.05, ()),
    "dynamic_range_1e5": (("m", "n", "kd", "ks"), 0.05, ()),
    "all_diffuse": (("kd",), 0.02, ("m_not_identified", "n_not_identified")),
    "n_ks_correlated": (("m", "kd"), 0.05, ("n_ks_tradeoff",)),
    "zeros_and_negatives": (("m", "ks"), 0.05, ()),
}

#: Known failures, reported to the lead; strict, so that a fix makes these tests fail until removed.
KNOWN: dict[str, str] = {}


@functools.cache
def row(name: str) -> stability.StabilityRow:
    if name == "float32_vs_float64":
        # the float32 fit with scipy-lm, which compiles in a third of LM's time (LM in float32 is
        # what the report runs; the float64 reference is LM, compiled once for every case)
        return stability.case_float32_vs_float64(solver="lm", float32_solver="scipy-lm")
    return stability.run_case(name)


def _rel(a: float, b: float, name: str) -> float:
    if name == "n":
        return abs(a - b) / abs(b - 1.0)
    return abs(a - b) / abs(b)


def test_catalogue_names_every_case_of_the_issue():
    assert set(stability.CATALOGUE) == set(EXPECTED) | {"float32_vs_float64"}
    assert len(stability.CATALOGUE) == 14


@pytest.mark.parametrize("name", list(stability.CATALOGUE))
def test_values_are_finite(name):
    assert row(name).values_finite


@pytest.mark.parametrize("name", [n for n in stability.CATALOGUE if n != "float32_vs_float64"])
def test_gradients_are_finite(name):
    assert row(name).gradients_finite


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN[n], strict=True)) if n in KNOWN else n
        for n in EXPECTED
    ],
)
def test_fit_outcome(name):
    r = row(name)
    params, tol, warnings = EXPECTED[name]
    assert r.converged, (r.fit_status, r.details)
    for p in params:
        err = _rel(r.fitted[p], r.truth[p], p)
        assert err < tol, (p, r.fitted[p], r.truth[p])
    assert set(warnings) <= set(r.warnings), r.warnings


def test_mirror_m_1e3_converges_with_a_finer_m_grid():
    """The workaround the report shows for the known failure above."""
    alt = row("mirror_m_1e-3").details["with_m_grid_from_5e-4"]
    assert alt["status"] == "converged"
    assert alt["max_param_error"] < 0.05


def test_mirror_m_1e4_peak_is_resolved_in_the_probe():
    # D at the exact mirror is 1 / (pi m^2) = 3.2e7 / sr; the probe sees values of that order.
    r = row("mirror_m_1e-4")
    assert r.details["probe_max_value"] > 1e5
    assert math.isfinite(r.details["probe_max_value"])


def test_total_internal_reflection_gives_one():
    r = row("total_internal_reflection")
    assert r.details["tir_is_one"]
    assert r.details["critical_angle_deg"] == pytest.approx(math.degrees(math.asin(1 / 1.5)))
    assert r.fitted["n"] == pytest.approx(1 / 1.5)  # held


def test_n_dot_h_reaches_near_zero():
    # both at 89.999 deg, 90 deg apart in azimuth: h_z / |h| = 2 cos / sqrt(2 sin^2 + 4 cos^2)
    c, s = math.cos(math.radians(89.999)), math.sin(math.radians(89.999))
    assert row("n_dot_h_near_0").details["min_n_dot_h"] <= 2 * c / math.sqrt(2 * s * s + 4 * c * c) * 1.0001


def test_dynamic_range_is_1e5():
    assert row("dynamic_range_1e5").details["dynamic_range"] > 1e5


def test_zeros_and_negatives_are_in_the_data():
    d = row("zeros_and_negatives").details
    assert d["negative_values"] > 50 and d["zero_rows"] > 10
    r = row("zeros_and_negatives")
    assert _rel(r.fitted["kd"], r.truth["kd"], "kd") < 0.2


def test_float32_values_and_fit_agree_with_float64():
    r = row("float32_vs_float64")
    assert r.details["float32_dtype"] == "float32"
    assert r.details["max_relative_value_difference"] < 1e-4
    assert r.converged
    ref = r.details["float64_fit"]
    for p in ("m", "n", "kd", "ks"):
        assert _rel(r.fitted[p], ref[p], p) < 1e-3
    # ... and the float32 fit really ran in float32: it is not bit-identical to the float64 one
    assert max(_rel(r.fitted[p], ref[p], p) for p in ("m", "n", "kd", "ks")) > 1e-9


def test_float32_gradients_are_finite():
    # Was NaN (pi m^2 cos^4 underflowing at n.h ~ 2e-5); fixed by the cos^2 floor in beckmann_ndf_tan2.
    r = row("float32_vs_float64")
    assert r.gradients_finite, r.details["nonfinite_gradient_sets"]


def test_table_lists_every_case():
    rows = [row(n) for n in ("all_diffuse", "n_20")]
    text = stability.stability_table(rows)
    assert "all_diffuse" in text and "n_ks_tradeoff" in text and "m_not_identified" in text
    d = rows[0].to_dict()
    assert d["name"] == "all_diffuse" and isinstance(d["warnings"], list)
    assert np.isfinite(d["max_param_error"])
