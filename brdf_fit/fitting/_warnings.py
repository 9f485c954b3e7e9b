"""Named warnings of a least-squares solution: what its covariance and data say about its reliability.

Named warnings (codes, :class:`FitWarning`):

- ``n_ks_tradeoff``: n and Ks are strongly correlated (``|rho| > 0.95``) and n is poorly
  determined (stderr > 10% of ``n - 1``); without grazing angles the Fresnel curve's rise (which
  pins n) is not seen, and a larger Ks with a smaller n fits as well. The message names the
  commands that hold one of them: ``brdf-fit fit FILE --physical`` (ks at 1) and
  ``--physical --ior 1.5`` (n at a known index), and says that the CLI checks such a constrained
  fit against the free one (``constraint_costly``, :func:`brdf_fit.constraint_cost`).
  For a conductor (``fresnel="conductor"``, complex index ``n + i k``) the same code reports the
  three-way trade-off of n, k and Ks: a metal's Fresnel curve is high and nearly flat up to
  grazing angles, so its level (fixed jointly by n and k) and Ks scale the lobe alike; it fires
  when n or k correlates with Ks or with each other beyond ``|rho| > 0.95`` and n or k is poorly
  determined (stderr > 10 % of its value), and suggests ``--physical`` (Ks at 1) or
  ``--physical --ior N,K`` (a metal's known index).
- ``m_not_identified`` / ``n_not_identified`` (and ``k_not_identified`` for a conductor): Ks is
  (nearly) 0 in every channel, so the specular lobe's width and Fresnel index do not change the
  model.
- ``m_unresolved``: the fitted lobe is narrower than the sampling (fewer than three samples on its
  flanks): m and Ks trade off against each other, as for a mirror-like surface on a coarse
  gonioreflectometer grid. Or (one warning, both reasons where both hold) it is narrower than the
  instrument's aperture, when the table states the aperture's size (``metadata["aperture"]``,
  :func:`aperture_resolution_warning`): the aperture of half-angle ``a`` (radians) carries more
  than half of the fitted lobe's slope variance, ``m < a / 2`` (derivation and references in
  :mod:`brdf_fit.physics`: at normal incidence the reflected lobe's RMS angular width ``2 m``
  against the aperture's RMS angular radius ``a / sqrt 2``, for the intrinsic m).
- ``n_at_one``: a dielectric's n (exact Fresnel) ran to 1, where F vanishes and ks grows to keep
  ``ks F0`` (:data:`N_AT_ONE`): neither is the material's, their product carries the lobe.
- ``n_implausible``: a dielectric's fitted n above :data:`DIELECTRIC_N_MAX`, which no dielectric
  reaches in the visible: the misfit, not the material, sets it.
- ``at_bound``: parameters held at the bound 0 (kd or ks of a channel) by the active set.
- ``high_correlation``: other parameter pairs with ``|rho| > 0.99`` of which one is uncertain
  (relative stderr > 5%).

References
----------
- Seber, G. A. F. & Wild, C. J. 1989. *Nonlinear Regression*, ch. 3 (ill-conditioning and
  parameter identifiability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from brdf_fit.fitting._covariance import GaussNewtonStats
from brdf_fit.physics import r0_from_ior

__all__ = [
    "CONSTRAINT_FACTOR",
    "UNDETERMINED_BY",
    "FitWarning",
    "aperture_resolution_warning",
    "identifiability_warnings",
    "resolution_check",
    "undetermined_parameters",
    "undetermined_text",
]

#: Correlation above which n and Ks are reported as trading off.
TRADEOFF_CORRELATION = 0.95
#: Correlation above which any other pair is reported.
HIGH_CORRELATION = 0.99
#: An n (or a conductor's k) at least this large has run to the limit F -> 1 (no material's is
#: within orders of magnitude of it; the solver stops it there, :mod:`brdf_fit.fitting`).
OPTICAL_UNBOUNDED = 1e3
#: A dielectric's n with ``n - 1`` at most this has run to the limit ``n -> 1`` where the exact
#: Fresnel term vanishes like ``F0 = ((n - 1) / (n + 1))^2`` and ks grows like ``1 / F0`` (the
#: solver stops it there once the arithmetic no longer resolves the rest of the way, near
#: ``n - 1`` of 1e-7 to 1e-6; air's index is 1.0003).
N_AT_ONE = 1e-4
#: The largest refractive index of a dielectric in the visible, about: rutile (TiO2) 2.9 at 550 nm
#: (DeVore 1951, JOSA 41(6)), diamond 2.42; an n above it from a dielectric Fresnel fit is the
#: model's, not the material's (``n_implausible``).
DIELECTRIC_N_MAX = 3.0
#: A constraint is costly when it makes the RMS of the loss residuals 1.25 times the free fit's.
#: A held value the data agree with costs far less: the noise's share, ``sqrt(1 + k / (M - p))``,
#: is 1.001 for k = 1 of M = 1439 values, and the model's own error adds a little (Cornell files,
#: luminance, ``--physical``: garnet_red 1.002, krylon_blue 1.09); values the data reject cost
#: more (acryl_blue: 3.9 with ``--physical``, n then 1.04; 2.2 with ``--ior "acrylic glass"``).
CONSTRAINT_FACTOR = 1.25


@dataclass(frozen=True)
class FitWarning:
    """A named diagnostic: ``code`` for programs, ``message`` for people."""

    code: str
    message: str
    #: the parameter the warning is about, where it is about one (for programs; "" otherwise)
    subject: str = ""

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"

    def to_dict(self) -> dict[str, str]:
        d = {"code": self.code, "message": self.message}
        if self.subject:
            d["subject"] = self.subject
        return d


#: The warnings that say the data do not determine a parameter, and the parameters each names
#: (``k``: a conductor's extinction coefficient; ``n_ks_tradeoff`` names it too for a conductor).
UNDETERMINED_BY = {
    "n_ks_tradeoff": ("n", "k"),
    "n_implausible": ("n",),
    "n_unbounded": ("n", "k"),
    "n_at_one": ("n",),
    "m_not_identified": ("m",),
    "n_not_identified": ("n",),
    "k_not_identified": ("k",),
}


def undetermined_text(code: str) -> str:
    """How a summary marks a parameter that the warning ``code`` names (:data:`UNDETERMINED_BY`)."""
    what = "not the material's index" if code == "n_implausible" else "undetermined by the data"
    return f"{what} ({code})"


def undetermined_parameters(warnings: Any, names: Any) -> dict[str, str]:
    """``{parameter: warning code}`` of the parameters that the warnings of a fit or a posterior say
    the data do not determine (:data:`UNDETERMINED_BY`; a posterior's ``posterior_is_prior`` names
    its parameter in :attr:`FitWarning.subject`), restricted to ``names``."""
    names = list(names)
    out: dict[str, str] = {}
    for w in warnings:
        named = UNDETERMINED_BY.get(w.code, ())
        if w.code == "posterior_is_prior" and w.subject:
            named = (w.subject,)
        for name in named:
            if name in names and name not in out:
                out[name] = w.code
    return out


#: How many names a warning lists before it says how many more there are (spectral fits have
#: 31+ channels, hence hundreds of correlated pairs: the whole list is in ``result.correlation``).
MAX_LISTED = 8


#: The check of held values that the n_ks_tradeoff advice promises (brdf_fit.fitting._constraints).
_CHECKED = (
    "A held value is an assumption: `brdf-fit fit` fits without it too and warns (constraint_costly) "
    f"when it makes the RMS of the loss residuals more than {CONSTRAINT_FACTOR:g}x the free fit's; "
    "in Python, brdf_fit.constraint_cost(held_fit, free_fit)"
)


def _fmt_names(names: list[str], most: int = MAX_LISTED) -> str:
    if len(names) <= most:
        return ", ".join(names)
    return f"{', '.join(names[:most])} and {len(names) - most} more"


def identifiability_warnings(
    *,
    theta: np.ndarray,
    names: list[str],
    n_channels: int,
    free: np.ndarray,
    bound: np.ndarray,
    stats: GaussNewtonStats,
    fresnel: str,
    specular_share: float,
    lobe_samples: int,
    max_theta_d_deg: float,
    aperture_half_angle_rad: float | None = None,
) -> list[FitWarning]:
    """The named warnings of the module docstring for one solution.

    ``bound``: parameters held at 0 by the active set; ``specular_share``: fraction of the model's
    signal carried by the lobe; ``lobe_samples``: samples on the lobe's flanks
    (``0.05 <= tan^2(theta_h) / m^2 <= 4``, where D's shape depends on m) with a lobe of at least
    a tenth of the diffuse term; ``max_theta_d_deg``: the largest angle between wo and h in the
    data (grazing incidence on the microfacets means close to 90); ``aperture_half_angle_rad``:
    the instrument's circular aperture (half-angle, radians; None when unknown, e.g.
    :func:`brdf_fit.physics.aperture_half_angle` of the table).
    """
    c = n_channels
    out: list[FitWarning] = []
    ks_idx = np.arange(2 + c, 2 + 2 * c)
    conductor = fresnel == "conductor"
    k_idx = 2 + 2 * c  # the conductor's extinction coefficient, last
    fresnel_idx = (1, k_idx) if conductor else (1,)
    corr = stats.correlation
    no_specular = specular_share < 1e-4
    if no_specular:
        for k, what in ((0, "m"), (1, "n"), *(((k_idx, "k"),) if conductor else ())):
            if free[k]:
                out.append(
                    FitWarning(
                        f"{what}_not_identified",
                        f"{what} is not identified: the specular lobe carries "
                        f"{100 * specular_share:.2g}% of the signal (ks = "
                        f"{', '.join(f'{theta[i]:.3g}' for i in ks_idx)}), so the data look "
                        "Lambertian and any value fits; its standard error is reported as infinite",
                    )
                )
    elif runaway := [i for i in fresnel_idx if free[i] and theta[i] >= OPTICAL_UNBOUNDED]:
        what = " and ".join(("n", "k")[int(i != 1)] for i in runaway)
        values = ", ".join(f"{('n', 'k')[int(i != 1)]} = {theta[i]:.3g}" for i in runaway)
        out.append(
            FitWarning(
                "n_unbounded",
                f"{what} ran to the limit where the Fresnel term is 1 at every angle ({values}): the data "
                "prefer a lobe whose strength does not rise towards grazing angles, so any larger "
                "value fits nearly as well and the value and its standard error say nothing about the "
                "material. Fix n if it is known (fixed={'n': 1.5}, or --fix n=1.5), or fit with "
                "fresnel='none'",
            )
        )
    elif fresnel == "exact" and free[1] and theta[1] - 1.0 <= N_AT_ONE:
        f0 = r0_from_ior(1.0, float(theta[1]))
        out.append(
            FitWarning(
                "n_at_one",
                f"n ran to 1, where the Fresnel term vanishes (n - 1 = {theta[1] - 1.0:.2g}), with ks "
                f"growing to keep ks F0 = {', '.join(f'{theta[i] * f0:.3g}' for i in ks_idx)} (F0: the "
                "reflectance at normal incidence): the data want a lobe that rises towards grazing "
                "angles more steeply than the Fresnel term of any index makes it, so n and ks are "
                "the model's, not the material's, and only their product ks F0 is determined. Fix n "
                "if it is known (fixed={'n': 1.5}, or --fix n=1.5)",
                subject="n",
            )
        )
    elif conductor:
        tradeoff = _conductor_tradeoff(theta, free, stats, ks_idx, k_idx, max_theta_d_deg)
        if tradeoff is not None:
            out.append(tradeoff)
    elif free[1] and fresnel != "none" and stats.identified[1]:
        rho = [abs(corr[1, i]) for i in ks_idx if stats.identified[i]]
        se_n = stats.stderr[1]
        if rho and max(rho) > TRADEOFF_CORRELATION and se_n > 0.1 * (theta[1] - 1.0):
            out.append(
                FitWarning(
                    "n_ks_tradeoff",
                    f"n and ks trade off (|correlation| = {max(rho):.3f}, n = {theta[1]:.3g} +- {se_n:.2g}): "
                    "the rise of Fresnel reflectance that fixes n shows only near grazing angles on the "
                    f"microfacets, and the largest angle between wo and h in the data is "
                    f"{max_theta_d_deg:.0f} deg; a larger n with a smaller ks fits nearly as well. Fix n if "
                    "it is known (fixed={'n': 1.5}, or --fix n=1.5), or run `brdf-fit fit FILE --physical` "
                    "(ks held at 1) or `--physical --ior 1.5` (n held at a known index). " + _CHECKED,
                )
            )
    implausible = DIELECTRIC_N_MAX < theta[1] < OPTICAL_UNBOUNDED
    if fresnel in ("exact", "schlick") and free[1] and not no_specular and implausible:
        out.append(
            FitWarning(
                "n_implausible",
                f"n = {theta[1]:.3g} is above the refractive index of any dielectric in the visible (at most "
                f"about {DIELECTRIC_N_MAX:g}: rutile 2.9, diamond 2.42; glasses, plastics and paint binders "
                "1.3-1.7), so it is not this material's index: the model's misfit sets it, n and ks together "
                "carrying the lobe's strength and its rise towards grazing angles. The fitted material "
                "reproduces the measurement as it is; to report an index, hold n at the material's (--ior "
                "NAME, --fix n=1.5, fixed={'n': 1.5}) and read what the constraint costs the fit",
                subject="n",
            )
        )
    if not no_specular and free[0]:
        sampling = lobe_samples < 3
        by_aperture = (
            aperture_resolution_warning(float(theta[0]), aperture_half_angle_rad)
            if aperture_half_angle_rad is not None
            else None
        )
        if sampling:
            text = (
                f"the fitted specular lobe (m = {theta[0]:.3g}) is narrower than the sampling: only "
                f"{lobe_samples} sample(s) lie on its flanks, where the lobe's shape depends on m, so m "
                "and ks trade off; the surface is mirror-like at this resolution. Measure closer to the "
                "mirror direction or fix m"
            )
            if by_aperture is not None:
                text += ". Besides, " + by_aperture.message
            out.append(FitWarning("m_unresolved", text))
        elif by_aperture is not None:
            out.append(by_aperture)
    at_bound = [names[i] for i in np.flatnonzero(bound)]
    if at_bound:
        out.append(
            FitWarning(
                "at_bound",
                f"held at the bound 0 (the data pull them below 0): {_fmt_names(at_bound)}",
            )
        )
    pairs = []
    idx = np.flatnonzero(stats.identified)
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            i, j = idx[a], idx[b]
            if {i, j} & set(fresnel_idx) and ({i, j} - set(fresnel_idx)) <= set(ks_idx.tolist()):
                continue  # n-ks (n-k-ks for a conductor): reported above
            rel = [stats.stderr[k] / max(abs(theta[k]), 1e-300) for k in (i, j)]
            if abs(corr[i, j]) > HIGH_CORRELATION and max(rel) > 0.05:
                pairs.append((-abs(corr[i, j]), f"{names[i]}~{names[j]} ({corr[i, j]:+.3f})"))
    if pairs:
        listed = [text for _, text in sorted(pairs)]  # the strongest first
        out.append(
            FitWarning(
                "high_correlation",
                f"strongly correlated parameters: {_fmt_names(listed)}; their standard errors are "
                "large and their individual values uncertain",
            )
        )
    return out


def _conductor_tradeoff(
    theta: np.ndarray,
    free: np.ndarray,
    stats: GaussNewtonStats,
    ks_idx: np.ndarray,
    k_idx: int,
    max_theta_d_deg: float,
) -> FitWarning | None:
    """``n_ks_tradeoff`` for a conductor: the (n, k, ks) trade-off (module docstring), or None."""
    corr, se, ident = stats.correlation, stats.stderr, stats.identified
    optical = [i for i in (1, k_idx) if free[i] and ident[i]]
    if not optical:
        return None
    partners = [*optical, *(i for i in ks_idx if ident[i])]
    rho = [abs(corr[i, j]) for i in optical for j in partners if j != i]
    loose = [i for i in optical if se[i] > 0.1 * abs(theta[i])]
    if not rho or max(rho) <= TRADEOFF_CORRELATION or not loose:
        return None
    return FitWarning(
        "n_ks_tradeoff",
        f"n, k and ks trade off (largest |correlation| = {max(rho):.3f}; n = {theta[1]:.3g} +- {se[1]:.2g}, "
        f"k = {theta[k_idx]:.3g} +- {se[k_idx]:.2g}): a metal's Fresnel reflectance is high and nearly flat "
        "until grazing angles on the microfacets, so its level, set jointly by n and k, scales the lobe as "
        f"ks does (the largest angle between wo and h in the data is {max_theta_d_deg:.0f} deg). Run "
        "`brdf-fit fit FILE --fresnel conductor --physical` (ks held at 1, so F alone scales the lobe) or "
        "`--physical --ior N,K` / `--ior Au` (n and k held at a metal's known index; "
        "fixed={'n': .., 'k': ..}). " + _CHECKED,
    )


def aperture_resolution_warning(m: float, aperture_half_angle_rad: float) -> FitWarning | None:
    """``m_unresolved`` when a fitted Beckmann ``m`` is below the resolution of a circular aperture of
    half-angle ``aperture_half_angle_rad`` (radians), else None.

    Criterion (:func:`brdf_fit.physics.is_unresolved`, normal incidence, where the aperture blurs
    least): the aperture adds ``v = a^2 / 8`` to the lobe's mean squared slope, ``m_fit^2 = m^2 + v``,
    and the lobe is unresolved when the aperture's share exceeds the surface's, ``m^2 < v``, i.e.
    ``m_fit < a / 2``. The message states both widths in degrees: the reflected lobe's RMS angular
    width ``2 atan(m)`` and the aperture's RMS angular radius ``a / sqrt 2``.
    """
    from brdf_fit.physics import intrinsic_roughness, resolution_limit

    a = float(aperture_half_angle_rad)
    m = float(m)
    if not (math.isfinite(a) and a > 0 and math.isfinite(m)):
        return None
    inv = intrinsic_roughness(m, a)
    if not bool(inv.unresolved):
        return None
    deg = math.degrees
    limit = float(resolution_limit(a))
    if bool(inv.below_aperture):
        intrinsic = (
            "narrower than the aperture alone makes a mirror's, so nothing of the surface's own width "
            f"is left (the data are consistent with a mirror; the surface's m is below {limit:.3g})"
        )
    else:
        intrinsic = (
            f"the surface's own m is about {float(inv.m):.3g} "
            f"(brdf_fit.physics.intrinsic_roughness), below the resolution limit {limit:.3g}"
        )
    return FitWarning(
        "m_unresolved",
        f"the fitted specular lobe (m = {m:.3g}: RMS slope {deg(math.atan(m)):.2g} deg, reflected lobe "
        f"RMS width {deg(2 * math.atan(m)):.2g} deg) is not wider than the instrument's aperture "
        f"(circular, half-angle {deg(a):.3g} deg: RMS radius {deg(a / math.sqrt(2)):.2g} deg), which "
        f"carries more than half of the lobe's squared width (m < a/2 = {a / 2:.3g}); {intrinsic}. "
        "The fitted m is mostly the instrument's: report it as an upper bound, or fit the "
        "aperture-convolved lobe (brdf_fit.physics.convolved_params)",
    )


def resolution_check(result: Any, table: Any) -> Any:
    """``result`` (a :class:`~brdf_fit.FitResult` of ``table``) with the aperture's ``m_unresolved``
    added, merged into a sampling one if present; unchanged when the table states no aperture size
    (:func:`brdf_fit.physics.aperture_half_angle`), m was held, the lobe is not identified or the
    fit has no parameters."""
    from brdf_fit.physics import aperture_half_angle

    a = aperture_half_angle(table)
    codes = tuple(w.code for w in result.warnings)
    if (
        a is None
        or result.params is None
        or result.model != "cook-torrance"
        or "m" in result.held
        or "m_not_identified" in codes
    ):
        return result
    w = aperture_resolution_warning(float(result.theta[0]), a)
    if w is None:
        return result
    warnings = list(result.warnings)
    if "m_unresolved" in codes:
        k = codes.index("m_unresolved")
        if "aperture" in warnings[k].message:
            return result  # already checked (fit() given the aperture)
        warnings[k] = FitWarning("m_unresolved", warnings[k].message + ". Besides, " + w.message)
    else:
        warnings.append(w)
    return replace(result, warnings=tuple(warnings))
