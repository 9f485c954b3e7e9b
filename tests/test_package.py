"""The package: the public API by name, and a core that imports without the optional extras."""

import subprocess
import sys

import pytest

import brdf_fit as bf
import data_loaders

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


def _modules_after(code: str) -> set[str]:
    script = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_data_loaders_loads_its_capture_spectral_and_writer_modules_when_first_used():
    lazy = ("capture", "capture_write", "spectral", "synthetic", "bbm_fits", "merl")
    loaded = _modules_after("import data_loaders")
    early = sorted(m for m in lazy if f"data_loaders.{m}" in loaded)
    assert not early, f"import data_loaders loaded {early}"
    names = ("Capture", "read_capture", "write_capture", "spectral", "synthetic", "read_fits", "write_merl")
    code = f"import data_loaders as d; print(' '.join(type(getattr(d, n)).__name__ for n in {names!r}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["type", "function", "function", "module", "module", "function", "function"]
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        data_loaders.nonesuch
    assert set(data_loaders.__all__) <= set(dir(data_loaders))


HEAVY_SUBPACKAGES = ("brdf_fit.export", "brdf_fit.uncertainty", "brdf_fit.reports", "brdf_fit.lighting")


def test_import_and_a_fit_load_only_what_fitting_needs():
    """``import brdf_fit`` and ``brdf-fit fit`` (its argument parser and the fit it runs) load no
    export, posterior, report or env-map code; the lazy names load it on first use."""
    for code in (
        "import brdf_fit",
        "from brdf_fit.cli import main; import brdf_fit.cli._fit",
    ):
        loaded = _modules_after(code)
        heavy = sorted(
            m
            for m in loaded
            if m in HEAVY_SUBPACKAGES or m.startswith(tuple(f"{p}." for p in HEAVY_SUBPACKAGES))
        )
        assert not heavy, f"{code!r} loaded {heavy}"
    loaded = _modules_after("import brdf_fit; brdf_fit.posterior; brdf_fit.export")
    assert {"brdf_fit.uncertainty._sampler", "brdf_fit.export"} <= loaded


def test_no_module_imports_names_from_the_package_root():
    """Lower modules import what they need from its own module (``from ..fit import fit``), never a
    name the root re-exports (``from .. import fit``, ``from brdf_fit import fit``): the root
    depends on them, not the other way round. Submodules (``from .. import normalmap``) are fine."""
    import re
    from pathlib import Path

    root = Path(bf.__file__).parent
    submodules = {p.stem for p in root.glob("*.py")} | {p.name for p in root.iterdir() if p.is_dir()}
    offenders = []
    for path in root.rglob("*.py"):
        if path == root / "__init__.py":
            continue
        up = "." * len(path.relative_to(root).parts)  # the dots that name the root from here
        for k, line in enumerate(path.read_text().splitlines(), 1):
            m = re.match(rf"^\s*from (brdf_fit|{re.escape(up)}) import ([\w, ]+)", line)
            if m and any(name.split(" as ")[0].strip() not in submodules for name in m.group(2).split(",")):
                offenders.append(f"{path.relative_to(root)}:{k}: {line.strip()}")
    assert not offenders, offenders


def test_lazy_names_are_the_objects_of_their_modules():
    from brdf_fit.uncertainty._posterior_result import Posterior
    from brdf_fit.uncertainty._sampler import posterior

    assert bf.posterior is posterior and bf.Posterior is Posterior
    assert "posterior" in dir(bf) and "build_report" in dir(bf)
    import pytest

    with pytest.raises(AttributeError, match="no_such_name"):
        bf.no_such_name
