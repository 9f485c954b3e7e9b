"""Readers of measured BRDF files and synthetic measurements, all giving one :class:`BRDFTable`.

``data_loaders`` knows nothing of ``brdf_fit`` (synthetic sampling takes the model as a function
``f(wi, wo) -> (N, C)``) and imports only numpy; colour-science is imported when a spectrum is
converted (:mod:`data_loaders.spectral`).

>>> table = data_loaders.load("cornell-pcg/krylon_blue.astm")  # format from the content  # doctest: +SKIP
>>> print(table.summary())  # doctest: +SKIP
>>> y = data_loaders.spectral.to_y(table)  # CIE 1931 2 deg, D65  # doctest: +SKIP

A capture of a texture (a folder of photographs and ``captures.csv``) is read as BRDF values per
texel, a band of rows at a time (:mod:`data_loaders.capture`):

>>> capture = data_loaders.read_capture("scan/")  # doctest: +SKIP
>>> for y0, y1, values, valid in capture.bands(16):  # (rows, W, K, C) each  # doctest: +SKIP
...     pass
"""

from __future__ import annotations

import importlib
from typing import Any

from ._srgb import linear_to_srgb as linear_to_srgb
from ._srgb import srgb_to_linear as srgb_to_linear
from .errors import LoaderError as LoaderError
from .io import detect_format as detect_format
from .io import load as load
from .table import BRDFTable as BRDFTable
from .table import concatenate as concatenate

# Imported when first used (PEP 562): a fit of one file needs none of them, and the captures'
# image readers and the spectral tables are most of this package's import time.
_LAZY = {
    "spectral": ("spectral", None),
    "synthetic": ("synthetic", None),
    "read_fits": ("bbm_fits", "read_fits"),
    "Capture": ("capture", "Capture"),
    "read_capture": ("capture", "read_capture"),
    "write_capture": ("capture_write", "write_capture"),
    "write_merl": ("merl", "write_merl"),
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, attr = _LAZY[name]
    value = importlib.import_module(f"{__name__}.{module}")
    value = value if attr is None else getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "BRDFTable",
    "Capture",
    "LoaderError",
    "concatenate",
    "detect_format",
    "linear_to_srgb",
    "load",
    "read_capture",
    "read_fits",
    "spectral",
    "srgb_to_linear",
    "synthetic",
    "write_capture",
    "write_merl",
]
