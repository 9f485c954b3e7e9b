"""brdf-fit: differentiable Cook-Torrance BRDF fitting in JAX.

The public API is re-exported here by name; see the README for a tour.
"""

from importlib.metadata import PackageNotFoundError, version

from . import export as export
from . import posterior as posterior  # the package is itself callable: brdf_fit.posterior(table, ...)
from .batch import fit_batch as fit_batch
from .blinn_phong import BlinnPhong as BlinnPhong
from .blinn_phong import beckmann_m_from_blinn_exponent as beckmann_m_from_blinn_exponent
from .blinn_phong import blinn_exponent_from_beckmann_m as blinn_exponent_from_beckmann_m
from .blinn_phong import toksvig_factor as toksvig_factor
from .conventions import from_low_cook_torrance as from_low_cook_torrance
from .conventions import from_ngan_cook_torrance as from_ngan_cook_torrance
from .conventions import to_low_cook_torrance as to_low_cook_torrance
from .conventions import to_mitsuba as to_mitsuba
from .conventions import to_ngan_cook_torrance as to_ngan_cook_torrance
from .diagnostics import FitWarning as FitWarning
from .fit import fit as fit
from .fresnel import fresnel_conductor as fresnel_conductor
from .fresnel import fresnel_exact as fresnel_exact
from .fresnel import fresnel_schlick as fresnel_schlick
from .fresnel import ior_from_r0 as ior_from_r0
from .fresnel import r0_from_ior as r0_from_ior
from .losses import LOSSES as LOSSES
from .microfacet import beckmann_ndf as beckmann_ndf
from .microfacet import geometry_cook_torrance as geometry_cook_torrance
from .models import CookTorrance as CookTorrance
from .models import evaluate as evaluate
from .output_buffer import evaluate_into as evaluate_into
from .params_io import load_params as load_params
from .params_io import save_params as save_params
from .posterior import Posterior as Posterior
from .render import TableLookup as TableLookup
from .render import render_sphere as render_sphere
from .reports.build import build_report as build_report
from .result import STATUSES as STATUSES
from .result import BatchFitResult as BatchFitResult
from .result import FitResult as FitResult
from .solvers import SOLVERS as SOLVERS
from .transforms import CookTorranceTransform as CookTorranceTransform

try:
    __version__ = version("brdf-fit")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"
