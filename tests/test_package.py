"""The package: the public API by name, and a core that imports without the optional extras."""

import subprocess
import sys

import brdf_fit as bf

PUBLIC = [
    "CookTorrance",
    "BlinnPhong",
    "evaluate",
    "evaluate_into",
    "beckmann_ndf",
    "geometry_cook_torrance",
    "fresnel_exact",
    "fresnel_schlick",
    "fresnel_conductor",
    "r0_from_ior",
    "toksvig_factor",
    "fit",
    "fit_batch",
    "FitResult",
    "posterior",
    "Posterior",
    "build_report",
    "export",
    "load_params",
    "save_params",
]


def test_public_names():
    missing = [n for n in PUBLIC if not hasattr(bf, n)]
    assert not missing


def test_core_import_needs_no_optional_extras():
    code = (
        "import sys, brdf_fit, data_loaders; "
        "extras = ('matplotlib', 'emcee', 'colour', 'arviz', 'scipy', 'jaxopt'); "
        "heavy = [m for m in extras if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""
