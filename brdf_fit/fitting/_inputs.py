"""What a fit is given, checked: the table, held parameters, starts, options.

Shared by :func:`brdf_fit.fit` and :func:`brdf_fit.fit_batch` (and the posterior sampler), so that
every entry point accepts the same input and rejects bad input with the same message.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit.fitting._losses import loss_residuals
from brdf_fit.fitting._parameters import n_lower, parameter_names, vector_size
from brdf_fit.fitting._problem import ModelSpec
from brdf_fit.physics import CookTorrance

__all__ = [
    "M_MAX",
    "check_n_grid",
    "count_nonpositive",
    "held_parameters",
    "nonpositive_summary",
    "parse_fixed",
    "prepare_table",
    "stack_tables",
    "table_colour_space",
]


def prepare_table(
    table: Any, weights: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """``(wi, wo, values, weights, channels)`` from anything with ``wi, wo, values, channels``.

    ``weights`` (``(N,)`` or ``(N, C)``, >= 0) overrides ``table.weights``; missing weights are 1.
    Raises :class:`~brdf_fit._errors.BRDFFitError` naming the attribute and the expected shape.
    """
    for name in ("wi", "wo", "values"):
        if not hasattr(table, name):
            raise BRDFFitError(
                f"fit: the table has no attribute {name!r}; expected a data_loaders.BRDFTable "
                "(or any object with wi, wo, values and channels)"
            )
    wi = np.asarray(table.wi, dtype=float)
    wo = np.asarray(table.wo, dtype=float)
    y = np.asarray(table.values, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if wi.ndim != 2 or wi.shape[1] != 3 or wo.shape != wi.shape:
        raise BRDFFitError(f"fit: wi and wo must have shape (N, 3), got {wi.shape} and {wo.shape}")
    if y.ndim != 2 or y.shape[0] != wi.shape[0]:
        raise BRDFFitError(f"fit: values must have shape (N, C) with N = {wi.shape[0]}, got {y.shape}")
    n, c = y.shape
    for name, a in (("wi", wi), ("wo", wo), ("values", y)):
        if not np.all(np.isfinite(a)):
            row = int(np.argwhere(~np.isfinite(a))[0][0])
            raise BRDFFitError(f"fit: {name}[{row}] is not finite ({a[row].tolist()})")
    w = weights if weights is not None else getattr(table, "weights", None)
    if w is None:
        w = np.ones((n, c))
    else:
        w = np.asarray(w, dtype=float)
        if w.ndim == 1 and w.shape[0] == n:
            w = np.broadcast_to(w[:, None], (n, c))
        if w.shape != (n, c):
            raise BRDFFitError(f"fit: weights must have shape ({n},) or ({n}, {c}), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise BRDFFitError("fit: weights must be finite and >= 0")
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    if not np.any(valid[:, None] & (w > 0)):
        raise BRDFFitError("fit: no sample has both directions above the horizon with a weight > 0")
    channels = list(getattr(table, "channels", None) or [str(i) for i in range(c)])
    if len(channels) != c:
        raise BRDFFitError(f"fit: {len(channels)} channel labels for {c} value columns")
    return wi, wo, y, np.array(w), [str(x) for x in channels]


def table_colour_space(table: Any, channels: Sequence[str]) -> dict[str, Any] | None:
    """The colour space of a table's RGB values (:mod:`data_loaders.colour_space`) for
    :attr:`~brdf_fit.FitResult.colour_space`: the table's record for channels R, G, B (an object
    without one: ``unknown``), None for other channels."""
    from data_loaders.colour_space import colour_space_of, default_colour_space, is_rgb

    if not is_rgb(channels):
        return None
    record = colour_space_of(table) if is_rgb(getattr(table, "channels", ())) else None
    return record or default_colour_space(channels, "not stated (the table records no colour space)")


def count_nonpositive(wi: np.ndarray, wo: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per channel (C,), the measured values ``y <= 0`` that enter the loss: weight > 0 and both
    directions above the horizon (samples below it have model and residual 0 and do not count).

    Colour conversion of a spectrum (a blue paint's red channel in linear sRGB) and noise make such
    values; the fit keeps them (:mod:`brdf_fit.fitting` defines every loss for them), the posterior's
    log-space likelihoods leave them out (:mod:`brdf_fit.uncertainty`).
    """
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return np.sum((y <= 0) & (w > 0) & valid[:, None], axis=0).astype(int)


#: Largest Beckmann m the tool takes anywhere (a held m, the posterior's prior, envmap --m-max):
#: beyond it the lobe is flat and Ks only scales it; the init grid and measured materials end at 1.
M_MAX = 2.0


def parse_fixed(
    fixed: Mapping[str, Any] | None, channels: list[str], fresnel: str = "exact"
) -> dict[int, float]:
    """``{"n": 1.5, "ks": 0, "kd[R]": 0.1, "kd": [..]}`` (and ``"k"`` for a conductor) -> {index in
    theta: value}."""
    c = len(channels)
    names = parameter_names(c, channels, fresnel)
    out: dict[int, float] = {}
    for key, value in (fixed or {}).items():
        if key == "k" and fresnel != "conductor":
            raise BRDFFitError(
                f"fit: cannot fix 'k' with fresnel={fresnel!r}: k is the extinction coefficient of a "
                "conductor (fresnel='conductor', --fresnel conductor)"
            )
        if key in ("m", "n", "k"):
            idx = [names.index(key)]
        elif key in ("kd", "ks"):
            idx = [names.index(f"{key}[{ch}]") for ch in channels]
        elif key in names:
            idx = [names.index(key)]
        else:
            raise BRDFFitError(
                f"fit: cannot fix {key!r}; expected one of m, n, kd, ks or a channel entry such as "
                f"{names[2]!r}"
            )
        vals = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        if vals.size == 1:
            vals = np.repeat(vals, len(idx))
        if vals.size != len(idx):
            counts = "1 value" if len(idx) == 1 else f"1 or {len(idx)} values (one per channel)"
            raise BRDFFitError(f"fit: fixed {key!r} takes {counts}, got {vals.size}")
        for i, v in zip(idx, vals, strict=True):
            in_range, what = {
                0: (0 < v <= M_MAX, f"in (0, {M_MAX:g}], a Beckmann RMS slope"),
                1: (v > 0, "> 0"),
            }.get(i, (v >= 0, ">= 0"))
            if not np.isfinite(v) or not in_range:
                raise BRDFFitError(f"fit: fixed {names[i]} = {v:g} is out of range ({what})")
            out[i] = float(v)
    return out


def init_vector(init: Any, c: int, fresnel: str = "exact") -> np.ndarray:
    """The start vector (P,) of ``init`` (a CookTorrance or ``{"m", "n", "kd", "ks"(, "k")}``)."""
    extra = fresnel == "conductor"
    if isinstance(init, CookTorrance):
        if init.n_channels not in (1, c):
            raise BRDFFitError(f"fit: init has {init.n_channels} channels, the table {c}")
        kd = np.broadcast_to(np.asarray(init.kd, float), (c,))
        ks = np.broadcast_to(np.asarray(init.ks, float), (c,))
        k = [float(init.k) if init.fresnel == "conductor" else 1.0] if extra else []
        return np.concatenate([[float(init.m), float(init.n)], kd, ks, k])
    if isinstance(init, Mapping):
        if "k" in init and not extra:
            raise BRDFFitError(f"fit: init gives k, which only fresnel='conductor' has (got {fresnel!r})")
        try:
            m, n = float(init["m"]), float(init.get("n", 1.5))
            kd = np.broadcast_to(np.asarray(init["kd"], float), (c,))
            ks = np.broadcast_to(np.asarray(init["ks"], float), (c,))
            k = [float(init.get("k", 1.0))] if extra else []
        except (KeyError, ValueError) as e:
            raise BRDFFitError(f"fit: init must give m, kd, ks (and n): {e}") from None
        return np.concatenate([[m, n], kd, ks, k])
    raise BRDFFitError(f"fit: init must be a CookTorrance or a dict, got {type(init).__name__}")


def held_parameters(
    fixed: Mapping[str, Any] | None, channels: list[str], model: str, fresnel: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(held_user (P,) bool, fixed_values (P,))`` from ``fixed`` and the model variant."""
    c = len(channels)
    p = vector_size(c, fresnel)
    held = parse_fixed(fixed, channels, fresnel)
    if model == "lambert":
        for i in range(2 + c, 2 + 2 * c):
            held.setdefault(i, 0.0)
        held.setdefault(0, 0.2)  # m does not enter a Lambertian model
        if fresnel == "conductor":
            held.setdefault(p - 1, 1.0)  # nor does k
    if model == "lambert" or fresnel == "none":
        held.setdefault(1, 1.5)  # nor does n
    held_user = np.zeros(p, bool)
    values = np.zeros(p)
    for i, v in held.items():
        held_user[i], values[i] = True, v
    if held_user.all():
        raise BRDFFitError("fit: every parameter is fixed; nothing to fit")
    return held_user, values


def check_n_grid(n_grid: Any, fresnel: str, dtype: Any, where: str) -> np.ndarray:
    """The Fresnel axis of the init grid, checked: values of n > 1 (shape (Nn,)), or for a conductor
    (n, k) pairs with n > 0 and k > 0 (shape (Nn, 2); :mod:`brdf_fit.fitting`)."""
    if fresnel == "conductor":
        ng = np.asarray(n_grid, dtype)
        if ng.ndim != 2 or ng.shape[1] != 2 or ng.shape[0] == 0:
            raise BRDFFitError(
                f"{where}: for fresnel='conductor' n_grid must hold (n, k) pairs, shape (Nn, 2), got shape "
                f"{ng.shape}"
            )
        if not np.all(np.isfinite(ng)) or np.any(ng <= 0):
            raise BRDFFitError(f"{where}: n_grid must hold (n, k) pairs with n > 0 and k > 0")
        return ng
    ng = np.asarray(n_grid, dtype).ravel()
    lower = n_lower(fresnel)
    if ng.size == 0 or np.any(ng <= lower) or not np.all(np.isfinite(ng)):
        raise BRDFFitError(f"{where}: m_grid must hold values > 0 and n_grid values > {lower:g}")
    return ng


def check_starts_and_values(n_starts: int, grid_points: int, n_values: int, n_free: int) -> int:
    """The number of starts (a positive integer, :class:`~brdf_fit.fitting.FitOptions`), checked:
    at most the init grid's points (each start is a distinct grid point; more would repeat them and
    only cost memory); and more measured values than free parameters (else nothing is estimated:
    the residual variance has no degrees of freedom)."""
    if n_starts > grid_points:
        raise BRDFFitError(
            f"fit: n_starts = {n_starts} exceeds the {grid_points} points of the init grid "
            f"(m_grid x n_grid); give at most {grid_points}"
        )
    if n_values <= n_free:
        raise BRDFFitError(
            f"fit: {n_values} measured value(s) for {n_free} free parameter(s); a fit needs more values than "
            "free parameters (hold some with fixed=..., e.g. {'n': 1.5}, or --fix n=1.5)"
        )
    return int(n_starts)


def stack_tables(
    tables: Any, wi: Any, wo: Any, weights: Any, channels: Sequence[str] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """``(wi, wo, values (B, N, C), weights (B, N, C), channels)`` for :func:`brdf_fit.fit_batch`.

    ``tables``: a sequence of tables sharing one geometry (checked), or stacked values (B, N, C)
    or (B, N) with ``wi, wo`` given.
    """
    if isinstance(tables, np.ndarray | jax.Array) or (
        isinstance(tables, Sequence) and tables and not hasattr(tables[0], "values")
    ):
        y = np.asarray(tables, dtype=float)
        if y.ndim == 2:
            y = y[..., None]
        if y.ndim != 3:
            raise BRDFFitError(f"fit_batch: stacked values must have shape (B, N, C), got {y.shape}")
        if y.shape[0] == 0:
            raise BRDFFitError(f"fit_batch: no tables given (stacked values of shape {y.shape})")
        if wi is None or wo is None:
            raise BRDFFitError("fit_batch: stacked values need the shared directions wi= and wo= (N, 3)")
        c = y.shape[2]
        chans = list(channels) if channels is not None else [str(i) for i in range(c)]

        class _T:  # a table view of the first row, for the shared validation
            pass

        t0 = _T()
        t0.wi, t0.wo, t0.values, t0.channels, t0.weights = wi, wo, y[0], chans, None
        wi_, wo_, _, _, chans = prepare_table(t0)
        if not np.all(np.isfinite(y)):
            bad = np.argwhere(~np.isfinite(y))[0]
            raise BRDFFitError(f"fit_batch: values[{bad[0]}, {bad[1]}, {bad[2]}] is not finite")
        w = np.ones_like(y) if weights is None else np.broadcast_to(np.asarray(weights, float), y.shape)
        return wi_, wo_, y, np.array(w), chans
    tables = list(tables)
    if not tables:
        raise BRDFFitError("fit_batch: no tables given")
    rows = [prepare_table(t) for t in tables]
    wi0, wo0, _, _, ch0 = rows[0]
    for k, (wi_k, wo_k, _, _, ch_k) in enumerate(rows[1:], start=1):
        if wi_k.shape != wi0.shape or not (
            np.allclose(wi_k, wi0, atol=1e-12) and np.allclose(wo_k, wo0, atol=1e-12)
        ):
            raise BRDFFitError(
                f"fit_batch: table {k} has other directions than table 0; a batch shares one geometry "
                "(fit tables of different geometries with fit() one by one)"
            )
        if ch_k != ch0:
            raise BRDFFitError(f"fit_batch: table {k} has channels {ch_k}, table 0 {ch0}")
    y = np.stack([r[2] for r in rows])
    w = (
        np.stack([r[3] for r in rows])
        if weights is None
        else np.broadcast_to(np.asarray(weights, float), y.shape)
    )
    return wi0, wo0, y, np.array(w), ch0


def nonpositive_summary(
    spec: ModelSpec,
    wi: np.ndarray,
    wo: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    residuals: np.ndarray,
    cost: float,
    channels: list[str],
) -> dict[str, Any]:
    """The measured values ``y <= 0`` that enter the fit, and what they do to it.

    Every loss of :mod:`brdf_fit.fitting` keeps them (``ln(1 + y cos)`` is defined for
    ``y cos > -1``), but the model is >= 0 and cannot reach a value < 0: each such sample costs at
    least its residual at ``f = 0`` (``cost_floor``, summed, in the loss's units) and pulls the
    model of its channel towards 0 there. ``cost_share`` is their part of the cost at the solution.
    (The posterior's log-space likelihoods leave them out instead: :mod:`brdf_fit.uncertainty`.)
    """
    counts = count_nonpositive(wi, wo, y, w)
    total = int(counts.sum())
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    negative = np.sum((y < 0) & (w > 0) & valid[:, None], axis=0)
    doc: dict[str, Any] = {
        "count": total,
        "per_channel": {ch: int(k) for ch, k in zip(channels, counts, strict=True)},
        "negative_per_channel": {ch: int(k) for ch, k in zip(channels, negative, strict=True)},
        "loss": spec.loss,
        "kept": True,
    }
    if total == 0:
        return doc
    mask = (y <= 0) & (w > 0) & valid[:, None]
    cos_i = np.where(valid, wi[:, 2], 0.0)
    # in NumPy: a program of its own would cost a new process its compilation or its loading
    floor = loss_residuals(spec.loss, np.zeros_like(y), y, cos_i, np.sqrt(w), xp=np)
    share = float(np.sum(np.where(mask, residuals, 0.0) ** 2) / max(2.0 * cost, np.finfo(float).tiny))
    doc.update(
        cost_floor=float(0.5 * np.sum(np.where(mask, floor, 0.0) ** 2)),
        cost_share=share,
        note=(
            f"kept in the {spec.loss} loss: the model (>= 0) cannot reach values <= 0, so they add at least "
            "cost_floor to the cost and pull kd, ks of their channel towards 0"
        ),
    )
    return doc
