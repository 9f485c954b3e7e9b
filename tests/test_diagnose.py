"""The engine's diagnosis (brdf_fit.fitting._engine.diagnose: its metrics as sums over the
flattened values, in two reductions) against the same metrics written out in NumPy from the model
values it returns, on tables of one and of three channels with samples below the horizon."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brdf_fit.fitting._engine import diagnose
from brdf_fit.fitting._problem import ModelSpec, ProblemData, geometry_terms, linear_basis
from brdf_fit.physics import BECKMANN_REACH, beckmann_exponent


def _directions(n: int, rng) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    v[: n // 10, 2] *= -1.0  # a tenth below the horizon: invalid samples
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("channels, loss", [(1, "l2"), (3, "log")])
def test_diagnose_metrics_are_the_numpy_formulas(channels, loss):
    rng = np.random.default_rng(channels)
    n = 97
    wi, wo = _directions(n, rng), _directions(n, rng)
    spec = ModelSpec(n_channels=channels, loss=loss)
    theta = np.concatenate([[0.2, 1.6], rng.uniform(0.1, 0.5, channels), rng.uniform(0.2, 0.9, channels)])
    with jax.enable_x64(True):
        geom = geometry_terms(jnp.asarray(wi), jnp.asarray(wo))
        a, b = (np.asarray(v) for v in linear_basis(spec, theta[0], theta[1], geom))
        f = a[:, None] * theta[2 : 2 + channels] + b[:, None] * theta[2 + channels :]
        y = f * np.exp(0.05 * rng.standard_normal(f.shape))
        data = ProblemData(
            geom=geom,
            y=jnp.asarray(y),
            sqrt_w=jnp.ones_like(jnp.asarray(y)),
            free=jnp.ones(theta.size, bool),
            theta_fixed=jnp.zeros(theta.size),
        )
        dg = jax.jit(lambda t: diagnose(spec, t, data))(jnp.asarray(theta))
        valid, cos_i, o_dot_h = (np.asarray(v) for v in (geom.valid, geom.cos_i, geom.o_dot_h))
        x = np.asarray(beckmann_exponent(geom.tan2_h, theta[0]))
    got = {k: float(v) for k, v in dg.metrics._asdict().items()}
    r = np.asarray(dg.r)
    np.testing.assert_allclose(np.asarray(dg.f), f, rtol=1e-14)
    ok = valid[:, None] > 0
    n_valid = ok.sum() * channels
    log_r = np.where(ok, np.log1p(f * cos_i[:, None]) - np.log1p(y * cos_i[:, None]), 0.0)
    diff = np.where(ok, f - y, 0.0)
    spec_part, diff_part = (
        np.abs(b[:, None] * theta[2 + channels :]),
        np.abs(a[:, None] * theta[2 : 2 + channels]),
    )
    in_lobe = (x >= 0.05) & (x <= BECKMANN_REACH) & (valid > 0) & np.any(spec_part > 0.1 * diff_part, axis=1)
    want = {
        "rms_loss": np.sqrt(np.sum(r * r) / (n * channels)),
        "relative_rms": np.linalg.norm(diff) / np.linalg.norm(np.where(ok, y, 0.0)),
        "log_rms": np.sqrt(np.sum(log_r**2) / n_valid),
        "rms": np.sqrt(np.sum(diff**2) / n_valid),
        "specular_share": spec_part.sum() / (spec_part + diff_part).sum(),
        "lobe_samples": in_lobe.sum(),
        "lobe_reach": np.sum((x <= BECKMANN_REACH) & (valid > 0)),
        "max_theta_d_deg": np.degrees(np.arccos(np.min(np.clip(np.where(valid > 0, o_dot_h, 1.0), 0, 1)))),
    }
    assert 0 < want["lobe_samples"] < n and ok.sum() < n  # the counts are not trivial
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-13, abs=0), k
