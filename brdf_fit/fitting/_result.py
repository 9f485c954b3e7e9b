"""``FitResult``: everything a fit found out, and whether to trust it.

``status`` is one of :data:`STATUSES` (the values of :class:`FitStatus`, as plain strings); only
``"converged"`` is a usable fit (``result.ok``). A fit that stopped for any other reason keeps its
parameters for inspection, but ``to_dict`` and the CLI carry the status and message with them, and
``brdf-fit fit`` exits non-zero.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit.fitting._parameters import vector_to_params
from brdf_fit.fitting._solvers import SolverCode
from brdf_fit.fitting._warnings import FitWarning, undetermined_parameters, undetermined_text
from brdf_fit.io import json_safe, params_to_dict
from brdf_fit.physics import CookTorrance

__all__ = ["STATUSES", "BatchFitResult", "FitResult", "FitStatus", "fit_status", "unseen_lobe"]


class FitStatus(enum.StrEnum):
    """What a fit's outcome is; ``FitResult.status`` holds the value, a plain ``str``."""

    #: the solver's tolerance was met and the Jacobian has full rank: the one usable status
    CONVERGED = "converged"
    #: the solver stopped at its step limit
    MAX_STEPS = "max_steps"
    #: non-finite parameters or residuals
    NONFINITE = "nonfinite"
    #: the Jacobian is numerically singular
    ILL_CONDITIONED = "ill_conditioned"
    #: any other failure (the solver's, or a lobe no sample sees)
    FAILED = "failed"


#: Possible values of ``FitResult.status``.
STATUSES = tuple(s.value for s in FitStatus)


def unseen_lobe(
    ks_bound: np.ndarray,
    lobe_reach: int,
    peak_reflectance: float,
    release_gain: Callable[[], tuple[float, float]],
    n_residuals: int,
) -> bool:
    """Whether the fit ended on a plateau of the cost under a specular lobe no sample sees.

    With no sample near the lobe's peak (``lobe_reach == 0``) the cost is flat in m, n and ks:

    - with ks free, the solver trades a narrower lobe for a larger ks until no step lowers the
      cost (``ks F(0)`` of 1e135 seen from a start at m = 1e-4): flagged when the normal-incidence
      specular reflectance ``peak_reflectance = ks F(0)`` exceeds 1;
    - with every ks held at 0 by the active set, the bound's KKT test passes for want of data, not
      because the table has no lobe: flagged when releasing ks under a lobe of another width would
      lower the cost significantly. ``release_gain() -> (gain, cost)`` (called only then;
      :func:`brdf_fit.fitting._engine.lobe_release_gain`) gives the largest predicted decrease; it counts
      when it exceeds ``10 cost / n_residuals``, a chi-square change of 10 on one parameter
      (a lobe fitted to noise alone gains about 1).

    A physically sized ks under an unresolved lobe is left to the ``m_unresolved`` warning.
    """
    if int(lobe_reach) > 0 or not np.size(ks_bound):
        return False
    if not np.all(ks_bound):
        return not float(peak_reflectance) <= 1.0
    gain, cost = release_gain()
    return gain > 10.0 * cost / max(int(n_residuals), 1) + 1e-30 * n_residuals


def fit_status(
    code: int,
    finite: bool,
    condition_number: float,
    limit: float,
    max_steps: int,
    lobe_untested: bool = False,
) -> tuple[str, str]:
    """``(status, message)`` from the solver's code, finiteness, the scale-free condition number and
    :func:`unseen_lobe`."""
    status, message = _status(code, finite, condition_number, limit, max_steps, lobe_untested)
    return status.value, message


def _status(
    code: int, finite: bool, condition_number: float, limit: float, max_steps: int, lobe_untested: bool
) -> tuple[FitStatus, str]:
    if not finite or code == SolverCode.NONFINITE:
        return FitStatus.NONFINITE, (
            "the solver met non-finite values (inf or NaN) in the parameters or residuals; check the "
            "data for extreme values or give a start (init=...) closer to the answer"
        )
    if lobe_untested:
        return FitStatus.FAILED, (
            "the fit ended with a specular lobe so narrow that no sample sees it, and ks held at 0 or "
            "grown beyond a reflectance of 1: the cost is flat in m, n and ks there, so the lobe was "
            "never tested against the data and the point is not a minimum; use the automatic start or "
            "give a start (init=...) whose lobe is about as wide as the data's highlight"
        )
    singular = not np.isfinite(condition_number) or condition_number > limit
    if code == SolverCode.MAX_STEPS and singular:
        return FitStatus.ILL_CONDITIONED, (
            f"the solver stopped after max_steps = {max_steps} steps on a numerically singular problem "
            f"(condition number {condition_number:.3g} > {limit:.0e}): some parameter combinations are "
            "not determined by the data; see the warnings and consider fixing parameters"
        )
    if code == SolverCode.MAX_STEPS:
        return FitStatus.MAX_STEPS, (
            f"the solver stopped after max_steps = {max_steps} steps without meeting its tolerance; "
            "the parameters are not a minimum. Raise max_steps or give a better start"
        )
    if code == SolverCode.FAILED:
        return FitStatus.FAILED, (
            "the solver stopped before converging: a singular linear solve, or no step lowers the cost "
            "although the point is not a minimum (the lobe no sample sees, or a parameter run away to a "
            "limit such as n -> inf); give a start (init=...) closer to the answer"
        )
    if code != SolverCode.SUCCESS:
        return FitStatus.FAILED, f"unknown solver result code {code}"
    if singular:
        return FitStatus.ILL_CONDITIONED, (
            f"converged, but the Jacobian is numerically singular (condition number "
            f"{condition_number:.3g} > {limit:.0e}): some parameter combinations are not determined "
            "by the data; see the warnings and consider fixing parameters"
        )
    return FitStatus.CONVERGED, "converged: the solver's tolerance was met and the Jacobian has full rank"


@dataclass(frozen=True, eq=False)
class FitResult:
    """The outcome of :func:`brdf_fit.fit`.

    Attributes
    ----------
    params : CookTorrance or None
        Fitted parameters (None only when they are not finite).
    status, message : str
        One of :data:`STATUSES`, and a sentence saying why.
    cost : float
        ``1/2 sum w r^2`` at the solution, in the loss's units.
    residuals, model_values : array (N, C)
        Loss residuals (times sqrt of the weights) and model values in 1/sr.
    metrics : dict
        ``rms_loss``, ``relative_rms`` (``|f - y| / |y|``), ``log_rms`` (RMS of
        ``ln(1 + f cos) - ln(1 + y cos)``, the log metric of Löw et al. 2012, "BRDF Models for Accurate
        and Efficient Rendering of Glossy Surfaces", ACM TOG 31(1)) and ``rms`` (1/sr).
    covariance, correlation : array (P, P)
        Covariance of ``theta = [m, n, kd.., ks..]`` (constrained space), of the kind
        ``covariance_kind`` names; 0 for held parameters, inf / NaN for free ones the data do not
        determine.
    covariance_kind : {"robust", "gauss-newton", "rings"}
        The HC3 sandwich of the Jacobian at the solution, ``s^2 (J^T J)^-1``
        (:mod:`brdf_fit.fitting`), or the covariance over the table's incidence angles, the
        misfit included (:func:`brdf_fit.fitting.misfit_covariance`), which ``fit(covariance=
        "auto")``, the default, gives where the residuals are structured
        (``extra["covariance_detail"]`` says how it was made, ``extra["residual_structure"]`` the
        test).
    stderr_vector : array (P,)
        ``sqrt(diag(covariance))``; see :attr:`stderr` for the named form.
    condition_number : float
        Of the Jacobian with unit-norm columns (scale-free).
    warnings : tuple of FitWarning
        Named diagnostics (``n_ks_tradeoff``, ``m_not_identified``, ``m_unresolved``, ...).
    steps, wall_time : int, float
        Solver steps (all starts and active-set rounds) and seconds including compilation.
    free, held : array (P,) of bool, dict
        Which parameters were optimised; why the others were held (``"fixed"`` or ``"bound"``).
        A fixed parameter has standard error 0 (known by assumption); one held at the bound has
        none (NaN in ``stderr_vector``, null in ``params.json``) and a one-sided interval instead.
    bound_intervals : dict
        ``{name: {"value", "lower", "upper", "level", "sd", "method"}}`` for each parameter held at
        the bound: the one-sided interval ``[0, upper]`` at ``level`` (95 %),
        ``upper = z_level sd`` (Self & Liang 1987; :func:`brdf_fit.fitting.bound_intervals` says how
        ``sd`` is computed); ``upper`` None when the data do not determine the parameter there.
    extra : dict
        More of what a fit found, each written to ``params.json`` under its key: ``misfit``
        (Cook-Torrance fits), the diffuse region's median of measured over fitted per channel
        (:meth:`brdf_fit.fitting.DiffuseMisfit.to_dict`, the numbers of the ``diffuse_misfit``
        warning); ``constraint_cost`` (``brdf-fit fit`` with held parameters), the free fit's
        metrics beside this one's (:func:`brdf_fit.constraint_cost`).
    nonpositive_values : dict
        The measured values ``y <= 0`` in the fit (``count``, ``per_channel``), kept by every loss;
        with ``cost_floor`` (the least cost they add: the model is >= 0) and ``cost_share`` (their
        part of the cost at the solution) when there are any (:func:`brdf_fit.fitting.nonpositive_summary`).
    options : FitOptions or None
        The :class:`~brdf_fit.FitOptions` of the fit (loss, solver, held parameters, grid, limits):
        the same options give the same fit again (:func:`brdf_fit.posterior` refits with them).
    colour_space : dict or None
        The colour space of the fitted RGB values, as the table recorded it: ``{"name",
        "description", "source", "linear"}`` (:mod:`data_loaders.colour_space`; name
        ``"unknown"`` when nothing said); None for other channels. kd and ks are in this space.
    """

    params: CookTorrance | None
    status: str
    message: str
    cost: float
    residuals: np.ndarray
    model_values: np.ndarray
    metrics: dict[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    stderr_vector: np.ndarray
    condition_number: float
    warnings: tuple[FitWarning, ...]
    steps: int
    wall_time: float
    loss: str
    solver: str
    model: str
    channels: tuple[str, ...]
    parameter_names: tuple[str, ...]
    free: np.ndarray
    held: dict[str, str]
    theta: np.ndarray
    starts: tuple[dict[str, Any], ...] = ()
    active_set_rounds: int = 0
    n_samples: int = 0
    covariance_kind: str = "robust"
    bound_intervals: dict[str, dict[str, Any]] = field(default_factory=dict)
    nonpositive_values: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    options: Any = None
    colour_space: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        """True only for a converged, well-conditioned fit (warnings may still apply)."""
        return self.status == FitStatus.CONVERGED

    @property
    def warning_codes(self) -> tuple[str, ...]:
        return tuple(w.code for w in self.warnings)

    @property
    def stderr(self) -> dict[str, Any]:
        """Standard errors shaped like the parameters: ``{"m", "n", "kd": [...], "ks": [...]}`` (and
        ``"k"`` for a conductor)."""
        c = len(self.channels)
        s = self.stderr_vector
        out = {
            "m": float(s[0]),
            "n": float(s[1]),
            "kd": s[2 : 2 + c].tolist(),
            "ks": s[2 + c : 2 + 2 * c].tolist(),
        }
        if s.shape[-1] > 2 + 2 * c:  # a conductor's k, last (brdf_fit.fitting._parameters)
            out["k"] = float(s[2 + 2 * c])
        return out

    @property
    def undetermined(self) -> dict[str, str]:
        """``{parameter: warning code}`` of the parameters this fit's warnings say the data do not
        determine (:func:`brdf_fit.fitting.undetermined_parameters`): their value is one of many
        that fit about as well, whatever their standard error says."""
        return undetermined_parameters(self.warnings, self.parameter_names)

    @property
    def upper_limit(self) -> dict[str, float | None]:
        """``{name: upper}`` of the one-sided intervals of the parameters held at the bound."""
        return {k: v["upper"] for k, v in self.bound_intervals.items()}

    def to_dict(self) -> dict[str, Any]:
        """The ``params.json`` document (schema of :mod:`brdf_fit.io`), JSON-safe."""
        if self.params is not None:
            d = params_to_dict(self.params, list(self.channels))
        else:
            d = {"model": "cook-torrance", "channels": list(self.channels)}
        s = self.stderr
        d.update(
            {
                "fitted_model": self.model,
                "loss": self.loss,
                "solver": self.solver,
                "status": self.status,
                "message": self.message,
                "covariance": self.covariance_kind,
                "stderr": {
                    "m": json_safe(s["m"]),
                    "n": json_safe(s["n"]),
                    "kd": [json_safe(x) for x in s["kd"]],
                    "ks": [json_safe(x) for x in s["ks"]],
                    **({"k": json_safe(s["k"])} if "k" in s else {}),
                },
                "held": dict(self.held),
                "undetermined": self.undetermined,
                "bound_intervals": {k: dict(v) for k, v in self.bound_intervals.items()},
                "nonpositive_values": json_safe(self.nonpositive_values),
                "metrics": {k: json_safe(v) for k, v in self.metrics.items()},
                "cost": json_safe(self.cost),
                "condition_number": json_safe(self.condition_number),
                "correlation": {
                    "names": list(self.parameter_names),
                    "matrix": [[json_safe(x) for x in row] for row in self.correlation],
                },
                "warnings": [w.to_dict() for w in self.warnings],
                "steps": int(self.steps),
                "wall_time_s": round(float(self.wall_time), 4),
                "n_samples": int(self.n_samples),
            }
        )
        if self.options is not None:
            d["fit_options"] = self.options.as_dict()
        d["colour_space"] = None if self.colour_space is None else dict(self.colour_space)
        d.update(self.extra)
        return d

    def summary(self, truth: CookTorrance | None = None) -> str:
        """A short table of the parameters with standard errors (and the truth, if given)."""
        names = self.parameter_names
        lines = [f"status: {self.status} ({self.steps} steps, {self.wall_time:.2f} s)"]
        kind = {"rings": " (angles)", "gauss-newton": " (GN)"}.get(self.covariance_kind, "")
        header = f"  {'parameter':<12}{'value':>12}{'stderr' + kind:>16}"
        if truth is not None:
            header += f"{'true':>12}{'err/stderr':>12}"
        lines.append(header)
        true_vec = None
        if truth is not None:
            k = [float(truth.k)] if len(names) > 2 + 2 * len(self.channels) else []
            true_vec = np.concatenate(
                [[float(truth.m), float(truth.n)], np.ravel(truth.kd), np.ravel(truth.ks), k]
            )
        for i, name in enumerate(names):
            v, s = self.theta[i], self.stderr_vector[i]
            held = self.held.get(name)
            s_text = held if held else (f"{s:.3g}" if np.isfinite(s) else "inf")
            if name in self.bound_intervals:
                s_text = "-"  # no standard error on the boundary: the one-sided interval follows
            line = f"  {name:<12}{v:>12.5g}{s_text:>16}"
            if true_vec is not None:
                z = (v - true_vec[i]) / s if (np.isfinite(s) and s > 0) else np.nan
                line += f"{true_vec[i]:>12.5g}{(f'{z:+.2f}' if np.isfinite(z) else '-'):>12}"
            if name in self.bound_intervals:
                b = self.bound_intervals[name]
                limit = f"{b['upper']:.3g}" if b["upper"] is not None else "not determined"
                line += f"  (held at bound; {100 * b['level']:g} % upper limit {limit})"
            if name in self.undetermined:
                line += f"  {undetermined_text(self.undetermined[name])}"
            lines.append(line)
        m = self.metrics
        lines.append(
            f"  log-RMS {m['log_rms']:.4g}, relative RMS {m['relative_rms']:.4g}, "
            f"RMS in the {self.loss} loss {m['rms_loss']:.4g}"
        )
        detail = self.extra.get("covariance_detail")
        if detail:
            lines.append(f"  stderr{kind}: {detail['meaning']}")
        if "misfit" in self.extra:
            from brdf_fit.fitting._misfit import summary_line

            lines.append(summary_line(self.extra["misfit"]))
        npv = self.nonpositive_values
        if npv.get("count"):
            per = ", ".join(f"{ch} {k}" for ch, k in npv["per_channel"].items())
            lines.append(
                f"  {npv['count']} measured value(s) <= 0 ({per}), kept in the {self.loss} loss: the model "
                f"(>= 0) cannot reach them, so they add at least {npv['cost_floor']:.3g} to the cost "
                f"({100 * npv['cost_share']:.2g} % of it is theirs) and pull kd, ks of their channel "
                "towards 0"
            )
        if self.colour_space is not None:
            from data_loaders.colour_space import colour_space_line

            lines.append(f"  {colour_space_line(self.colour_space)}")
        for w in self.warnings:
            lines.append(f"  warning {w}")
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class BatchFitResult:
    """The fits of B tables: arrays with a leading batch axis, plus per-table status and warnings.

    ``theta`` (B, P) is laid out as :attr:`parameter_names` (``[m, n, kd.., ks..]``, and ``k`` for a
    conductor); ``stderr_vector``, ``covariance``, ``correlation``, ``condition_number``, ``cost``,
    ``steps`` and each of ``metrics`` (``rms_loss``, ``relative_rms``, ``log_rms``, ``rms``) follow
    the batch axis. A parameter the active set held at its bound 0 has ``stderr_vector`` NaN and its
    one-sided 95 % upper limit in ``bound_upper`` (B, P; NaN elsewhere, and where the data do not
    determine it), as :attr:`FitResult.bound_intervals` gives for one table (Self & Liang 1987).
    ``nonpositive_values`` (B, C) counts the weighted measured values <= 0 per table and channel.
    """

    theta: np.ndarray
    stderr_vector: np.ndarray
    bound_upper: np.ndarray
    nonpositive_values: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    condition_number: np.ndarray
    cost: np.ndarray
    metrics: dict[str, np.ndarray]
    status: tuple[str, ...]
    messages: tuple[str, ...]
    #: per table, made when first read (a sequence like a tuple)
    warnings: Sequence[tuple[FitWarning, ...]]
    steps: np.ndarray
    free: np.ndarray
    residuals: np.ndarray
    model_values: np.ndarray
    channels: tuple[str, ...]
    parameter_names: tuple[str, ...]
    loss: str
    solver: str
    fresnel: str
    coated: bool
    wall_time: float
    n_devices: int

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    @property
    def ok(self) -> np.ndarray:
        """(B,) bool: converged and well conditioned."""
        return np.array([s == FitStatus.CONVERGED for s in self.status])

    def params(self, i: int) -> CookTorrance:
        """The fitted :class:`~brdf_fit.CookTorrance` of table ``i``."""
        t = self.theta[i]
        if not np.all(np.isfinite(t)):
            raise BRDFFitError(f"fit_batch: table {i} has no finite parameters (status {self.status[i]})")
        return vector_to_params(t, len(self.channels), fresnel=self.fresnel, coated=self.coated)

    def summary(self) -> str:
        counts = {s: self.status.count(s) for s in dict.fromkeys(self.status)}
        lines = [
            f"{len(self)} tables in {self.wall_time:.2f} s on {self.n_devices} device(s): "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
        ]
        for k in ("log_rms", "relative_rms"):
            v = self.metrics[k]
            lines.append(f"  {k}: median {np.median(v):.4g}, max {np.max(v):.4g}")
        held = ~np.asarray(self.free, bool) & np.isnan(self.stderr_vector)  # user-held ones have 0
        if held.any():
            per = {n: int(c) for n, c in zip(self.parameter_names, held.sum(axis=0), strict=True) if c}
            lines.append(
                f"  held at the bound 0 (no standard error; one-sided upper limit in bound_upper): {per}"
            )
        npv = np.asarray(self.nonpositive_values)
        if npv.sum():
            lines.append(
                f"  measured values <= 0, kept in the {self.loss} loss: {int(npv.sum())} in "
                f"{int(np.any(npv > 0, axis=1).sum())} table(s)"
            )
        return "\n".join(lines)
