"""Independent reference implementations for the tests, written from textbook formulas.

Nothing here imports brdf_fit: these are second implementations in plain NumPy (complex
arithmetic for Fresnel, Cook & Torrance's 1982 form of the model), so that the tests compare two
different code paths.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np


def fresnel_textbook(cos_i, n_i, n_t):
    """Unpolarised reflectance from the s- and p-polarised amplitude coefficients (Hecht, Optics 4.4).

    Complex arithmetic: beyond the critical angle cos_t is imaginary and |r_s| = |r_p| = 1.
    ``n_t`` may be complex (conductors: n + ik).
    """
    cos_i = np.abs(np.asarray(cos_i, dtype=complex))
    n_i = np.asarray(n_i, dtype=complex)
    n_t = np.asarray(n_t, dtype=complex)
    sin2_t = (n_i / n_t) ** 2 * (1.0 - cos_i**2)
    cos_t = np.sqrt(1.0 - sin2_t)
    # Choose the root with non-negative imaginary part times n_t (evanescent/absorbed wave decays).
    cos_t = np.where(np.imag(n_t * cos_t) < 0, -cos_t, cos_t)
    rs = (n_i * cos_i - n_t * cos_t) / (n_i * cos_i + n_t * cos_t)
    rp = (n_t * cos_i - n_i * cos_t) / (n_t * cos_i + n_i * cos_t)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


def cook_torrance_seed(wi, wo, m, kd, ks, n, *, fresnel="exact", coated=False):
    """Cook-Torrance as published (Cook & Torrance 1982), literally:
    f = Kd/pi + Ks (1/pi) F D G / ((N.wi)(N.wo)),
    D = exp(-(1 - c^2)/(c^2 m^2)) / (4 m^2 c^4), G = min(1, 2(N.H)(N.wo)/(wo.H), 2(N.H)(N.wi)/(wo.H)).
    Plain NumPy, float64; returns (N, C) with zeros below the horizon.
    """
    wi = np.asarray(wi, dtype=float)
    wo = np.asarray(wo, dtype=float)
    kd = np.atleast_1d(np.asarray(kd, dtype=float))
    ks = np.atleast_1d(np.asarray(ks, dtype=float))
    ni, no = wi[..., 2], wo[..., 2]
    h = wi + wo
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    c = h[..., 2]
    oh = np.sum(wo * h, axis=-1)
    with np.errstate(all="ignore"):
        d = np.exp(-(1.0 - c * c) / (c * c * m * m)) / (4.0 * m * m * c**4)
        g = np.minimum(1.0, np.minimum(2 * c * no / oh, 2 * c * ni / oh))
        if fresnel == "exact":
            f = fresnel_textbook(oh, 1.0, n)
        elif fresnel == "schlick":
            r0 = ((n - 1.0) / (n + 1.0)) ** 2
            f = r0 + (1 - r0) * (1 - oh) ** 5
        else:
            f = np.ones_like(oh)
        spec = (1.0 / np.pi) * f * d * g / (ni * no)
        diffuse = (1.0 - f)[..., None] * kd / np.pi if coated else kd / np.pi + 0 * f[..., None]
        out = diffuse + spec[..., None] * ks
    valid = (ni > 0) & (no > 0)
    return np.where(valid[..., None], out, 0.0)


def random_hemisphere(rng, n):
    """Uniformly distributed unit vectors on the upper hemisphere, shape (n, 3)."""
    z = rng.uniform(0.0, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def sph(theta_deg, phi_deg):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def gauss_newton_stats_svd(
    jac_theta: np.ndarray, residuals: np.ndarray, free: np.ndarray, kind: str = "robust"
) -> dict:
    """NumPy covariance from the Jacobian ``d r / d theta`` (M, P) and residuals (M,) at the solution
    (Seber & Wild 1989 ch. 2.1; White 1980; MacKinnon & White 1985, HC3), by the SVD of ``J``.

    ``kind="gauss-newton"``: ``s^2 (J^T J)^-1`` (residuals of equal variance).
    ``kind="robust"``: the sandwich ``(J^T J)^-1 J^T diag(r^2 / (1 - h)^2) J (J^T J)^-1`` (White's
    heteroscedasticity-consistent estimator with MacKinnon & White's HC3 leverages), right when the
    residuals' spread varies over the samples -- as for multiplicative noise under the log loss.
    Held parameters (``free`` false) get 0 variance; free ones with a zero column get ``inf``.
    """
    j = np.asarray(jac_theta, dtype=float)
    r = np.asarray(residuals, dtype=float)
    free = np.asarray(free, dtype=bool)
    p_all = j.shape[1]
    norms = np.sqrt(np.sum(j * j, axis=0))
    scale = np.max(norms[free]) if free.any() else 0.0
    identified = free & (norms > 1e-12 * scale) & np.isfinite(norms)
    idx = np.flatnonzero(identified)
    m_eff = int(np.count_nonzero(np.any(j != 0, axis=1) | (r != 0)))
    dof = max(m_eff - idx.size, 1)
    s2 = float(np.sum(r * r) / dof)
    cov = np.zeros((p_all, p_all))
    corr = np.full((p_all, p_all), np.nan)
    cond = np.inf if idx.size == 0 else 1.0
    if idx.size:
        jn = j[:, idx] / norms[idx]
        us, sv, vt = np.linalg.svd(jn, full_matrices=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        if sv[-1] > 0:
            bread = (vt.T / (sv * sv)) @ vt  # (Jn^T Jn)^-1
            if kind == "gauss-newton":
                cov_n = s2 * bread
            else:
                # HC3: squared residuals inflated by 1 / (1 - h)^2, h the leverage of the sample
                lev = np.minimum(np.sum(us * us, axis=1), 1.0 - 1e-12)
                meat = (jn * (r * r / (1.0 - lev) ** 2)[:, None]).T @ jn
                cov_n = bread @ meat @ bread
        else:
            cov_n = np.full((idx.size, idx.size), np.inf)
        sub = cov_n / np.outer(norms[idx], norms[idx])
        cov[np.ix_(idx, idx)] = sub
        d = np.sqrt(np.abs(np.diag(sub)))
        with np.errstate(invalid="ignore", divide="ignore"):
            # |rho| <= 1 in exact arithmetic; round-off of a near-singular J can break it
            corr[np.ix_(idx, idx)] = np.clip(sub / np.outer(d, d), -1.0, 1.0)
    unidentified = free & ~identified
    cov[unidentified, :] = np.nan
    cov[:, unidentified] = np.nan
    cov[unidentified, unidentified] = np.inf
    stderr = np.sqrt(np.abs(np.diag(cov)))
    stderr[unidentified] = np.inf
    stderr[~free] = 0.0
    return {
        "covariance": cov,
        "correlation": corr,
        "stderr": stderr,
        "condition_number": cond,
        "identified": identified,
    }


def fresnel_complex_snell(cos_i, n, k):
    """Unpolarised reflectance from air into n + i k (Born & Wolf 14.2): Snell's law with a complex
    index, ``cos_t = sqrt(1 - sin^2 / eta^2)`` (principal root), and the two amplitude ratios."""
    eta = complex(n, k)
    cos_i = np.asarray(cos_i, dtype=complex)
    cos_t = np.sqrt(1.0 - (1.0 - cos_i**2) / eta**2)
    r_s = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    r_p = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)


def reference_params(theta, n_channels: int, *, fresnel: str = "exact", coated: bool = False) -> dict:
    """Keyword arguments of :func:`cook_torrance_seed` for a parameter vector laid out as
    ``[m, n, kd_1..kd_C, ks_1..ks_C]`` (and ``k`` last for ``fresnel="conductor"``, taken here as
    the complex index ``n + i k`` of :func:`fresnel_textbook`)."""
    theta = np.asarray(theta, dtype=float)
    c = n_channels
    n = theta[1]
    if fresnel == "conductor":
        n, fresnel = complex(theta[1], theta[2 + 2 * c]), "exact"
    return {
        "m": theta[0],
        "n": n,
        "kd": theta[2 : 2 + c],
        "ks": theta[2 + c : 2 + 2 * c],
        "fresnel": fresnel,
        "coated": coated,
    }


def reference_model(theta, n_channels: int, **form):
    """``(wi, wo) -> (N, C)``: :func:`cook_torrance_seed` at ``theta`` (layout of
    :func:`reference_params`), the model function for ``data_loaders.synthetic.measure``."""
    kw = reference_params(theta, n_channels, **form)
    return lambda wi, wo: cook_torrance_seed(wi, wo, **kw)


def log_loss_residuals(f, y, cos_i):
    """``ln(1 + f cos_i) - ln(1 + y cos_i)`` (Löw et al. 2012, "BRDF models for accurate and
    efficient rendering of glossy surfaces", ACM TOG 31(1)), flat, for (N, C) arrays."""
    c = np.asarray(cos_i, dtype=float).reshape(-1, 1)
    return (np.log1p(np.asarray(f) * c) - np.log1p(np.asarray(y) * c)).ravel()


def reference_optimality(theta, wi, wo, y, free=None, *, h: float = 1e-6, **form) -> tuple[float, np.ndarray]:
    """``(cost, cosines)`` of the log loss of :func:`cook_torrance_seed` at ``theta`` against the
    values ``y`` (N, C): ``cost = 1/2 sum r^2`` and, per free parameter k, the cosine of the angle
    between the residual vector and the column ``d r / d ln theta_k`` (``d ln(n - 1)`` for n), by
    central differences of step ``h``: the first-order optimality measure of MINPACK's ``lmder``
    (its ``gtol`` test; Moré, Garbow & Hillstrom 1980, "User guide for MINPACK-1", ANL-80-74),
    0 at a minimum."""
    theta = np.asarray(theta, dtype=float)
    y = np.asarray(y, dtype=float)
    c = y.shape[1]
    cos_i = np.asarray(wi)[:, 2]

    def res(t):
        return log_loss_residuals(cook_torrance_seed(wi, wo, **reference_params(t, c, **form)), y, cos_i)

    r = res(theta)
    free = np.ones(theta.size, bool) if free is None else np.asarray(free, bool)
    cosines = np.zeros(theta.size)
    for k in np.flatnonzero(free):
        up, down = theta.copy(), theta.copy()
        base = 1.0 if k == 1 else 0.0  # n moves as 1 + (n - 1) e^u
        up[k] = base + (theta[k] - base) * np.exp(h)
        down[k] = base + (theta[k] - base) * np.exp(-h)
        col = (res(up) - res(down)) / (2 * h)
        scale = np.linalg.norm(col) * np.linalg.norm(r)
        cosines[k] = abs(col @ r) / scale if scale > 0 else 0.0
    return 0.5 * float(r @ r), cosines


#: Grey Cook-Torrance materials for batch tests: glossy to broad, weak and strong lobes, one all
#: diffuse (m and n not identified) and one of a high index.
GREY_MATERIALS = [
    dict(m=0.15, kd=[0.3], ks=[0.2], n=1.6),
    dict(m=0.4, kd=[0.1], ks=[0.8], n=2.4),
    dict(m=0.07, kd=[0.5], ks=[0.05], n=1.3),
    dict(m=0.25, kd=[0.2], ks=[0.0], n=1.5),  # all diffuse: m, n not identified
    dict(m=0.6, kd=[0.02], ks=[0.5], n=2.9),
]


def grey_tables(seed: int):
    """``(wi, wo, tables)``: :data:`GREY_MATERIALS` measured at the Cornell geometry with 2 %
    log-normal noise, table k with seed ``seed + k``."""
    import brdf_fit as bf
    from data_loaders import synthetic

    wi, wo = synthetic.cornell_geometry()
    tables = [
        synthetic.measure(bf.CookTorrance(**p), wi, wo, ["Y"], noise={"lognormal": 0.02}, seed=seed + k)
        for k, p in enumerate(GREY_MATERIALS)
    ]
    return wi, wo, tables


def ar1(phi: float, steps: int, walkers: int, ndim: int, rng: np.random.Generator | int = 0) -> np.ndarray:
    """An AR(1) chain (steps, walkers, ndim) of unit stationary variance, ``x_t = phi x_(t-1) + e_t``,
    started in the stationary distribution (its integrated autocorrelation time is
    ``(1 + phi) / (1 - phi)``); ``rng`` a generator or a seed."""
    rng = np.random.default_rng(rng)
    e = rng.standard_normal((steps, walkers, ndim)) * np.sqrt(1 - phi * phi)
    x = np.empty_like(e)
    x[0] = rng.standard_normal((walkers, ndim))
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + e[t]
    return x


def filtered_png(
    img: np.ndarray, kinds, *, idat_size: int | None = None, extra_chunk: bool = False, chunks=()
) -> bytes:
    """A PNG of ``img`` (H, W, C) uint8 or uint16 with row y filtered by ``kinds[y % len(kinds)]``,
    written here byte by byte from the W3C PNG specification (section 9.2, the five filters), its
    zlib stream in IDAT chunks of ``idat_size`` bytes (default: one), with an ancillary tEXt chunk
    before the data if ``extra_chunk``, and the ``chunks`` given as ``(type, body)`` pairs (colour
    chunks such as sRGB and gAMA) after IHDR: a reference encoder for the decoders' tests."""
    h, w, c = img.shape
    depth = 16 if img.dtype == np.uint16 else 8
    raw = img.astype(">u2").view(np.uint8).reshape(h, -1) if depth == 16 else img.reshape(h, -1)
    bpp = c * depth // 8
    out = bytearray()
    prev = [0] * raw.shape[1]
    for y in range(h):
        kind = kinds[y % len(kinds)]
        row = [int(v) for v in raw[y]]
        out.append(kind)
        for x in range(len(row)):
            a = row[x - bpp] if x >= bpp else 0
            b = prev[x]
            cc = prev[x - bpp] if x >= bpp else 0
            p = a + b - cc
            paeth = (
                a
                if abs(p - a) <= abs(p - b) and abs(p - a) <= abs(p - cc)
                else (b if abs(p - b) <= abs(p - cc) else cc)
            )
            pred = (0, a, b, (a + b) // 2, paeth)[kind]
            out.append((row[x] - pred) & 0xFF)
        prev = row

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    colour = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    data = zlib.compress(bytes(out), 9)
    parts = [b"\x89PNG\r\n\x1a\n", chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))]
    if extra_chunk:
        parts.append(chunk(b"tEXt", b"Comment\x00ancillary chunks before the data are skipped"))
    parts += [chunk(kind, body) for kind, body in chunks]
    size = idat_size or len(data)
    parts += [chunk(b"IDAT", data[i : i + size]) for i in range(0, len(data), size)]
    parts.append(chunk(b"IEND", b""))
    return b"".join(parts)
