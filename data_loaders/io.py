"""``load(path)``: one entry point for every format, detected from the file's content.

Detection order (the suffix only breaks ties between text formats):

1. ``PK\\x03\\x04`` (zip): a table saved by :meth:`BRDFTable.save` (``.npz``).
2. MERL binary: the first 12 bytes are three little-endian int32 whose product times 24 plus 12
   is the file size, or the suffix is ``.binary`` (then the MERL reader says what is wrong).
3. Text with ASTM E1392 header keys (``VARS``, ``NUM_POINTS``, ...): Cornell PCG file.
4. Text whose first non-comment token is a number: pbrt-v2 ``.brdf``.
5. Other text with a header line: CSV/TSV table (:mod:`data_loaders.csv_table`).
"""

from __future__ import annotations

import os
import re
import struct
from pathlib import Path
from typing import Any

from ._text import read_bytes, read_text
from .errors import LoaderError
from .table import BRDFTable

__all__ = ["FORMATS", "detect_format", "load"]

FORMATS = ("npz", "merl", "astm", "pbrt", "csv")


def _looks_like_merl(data: bytes) -> bool:
    if len(data) < 12:
        return False
    dims = struct.unpack("<3i", data[:12])
    if dims == (90, 90, 180):
        return True
    if not all(0 < d <= 4096 for d in dims):
        return False
    return 12 + 24 * dims[0] * dims[1] * dims[2] == len(data)


#: Leading bytes of image and archive files that are not BRDF tables.
_NOT_BRDF = (
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"#?RADIANCE", "a Radiance .hdr image"),
    (b"#?RGBE", "a Radiance .hdr image"),
    (b"v/1\x01", "an OpenEXR image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"\x89HDF\r\n\x1a\n", "an HDF5 file (a brdf-fit posterior chain.h5?)"),
    (b"%PDF", "a PDF document"),
)


def detect_format(path: str | os.PathLike[str], data: bytes | None = None) -> str:
    """One of :data:`FORMATS`, from the file's content (suffix as a tie-break). Errors name the file."""
    if data is None:
        data = read_bytes(path)
    suffix = Path(path).suffix.lower()
    if not data.strip():
        raise LoaderError("empty file", path=path, expected="a BRDF file (" + ", ".join(FORMATS) + ")")
    if data[:4] == b"PK\x03\x04":
        return "npz"
    if _looks_like_merl(data) or suffix == ".binary":
        return "merl"
    # Files of other kinds that users hand over by mistake: say what they look like.
    for magic, kind in _NOT_BRDF:
        if data.startswith(magic):
            raise LoaderError(
                f"this is {kind}", path=path, expected="a BRDF table (" + ", ".join(FORMATS) + ")"
            )
    if data.lstrip()[:1] in (b"{", b"["):
        raise LoaderError(
            "this looks like JSON (a brdf-fit params.json or a scene?)",
            path=path,
            expected="a BRDF table (" + ", ".join(FORMATS) + ")",
        )
    text = read_text(path, data, what="BRDF")  # binary junk fails here, naming the offset
    from .cornell import looks_like_astm

    if looks_like_astm(text[:20000]):
        return "astm"
    for k, raw in enumerate(text.splitlines(), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        if re.match(r"^[\w\-.]+\s*=\s*(Aggregate|Lambertian|\w*CookTorrance)\s*\(", s):
            raise LoaderError(
                "a BBM fit-parameter file (fitted models, not BRDF samples)",
                path=path,
                line=k,
                expected="BRDF samples; read fits with data_loaders.bbm_fits.read_fits",
            )
        first = s.replace(",", " ").replace(";", " ").split()[0]
        try:
            float(first)
            is_num = True
        except ValueError:
            is_num = False
        if is_num and "," not in s and ";" not in s and "\t" not in s.strip():
            return "pbrt"
        if is_num and suffix == ".brdf":
            return "pbrt"
        return "csv"
    raise LoaderError(
        "only comments, no data", path=path, expected="a BRDF file (" + ", ".join(FORMATS) + ")"
    )


def load(path: str | os.PathLike[str], *, format: str | None = None, **options: Any) -> BRDFTable:
    """Read any supported BRDF file into a :class:`BRDFTable`.

    ``format`` forces a reader (one of :data:`FORMATS`); ``options`` go to it:
    astm: ``drop_zero_rows``; merl: ``position``, ``step``; csv: ``degrees``, ``delimiter``,
    ``columns``, ``channels``, ``specular_side``. Spectral conversion is separate
    (:func:`data_loaders.spectral.to_rgb` ...). Bad input raises :class:`LoaderError` naming the
    file, the line and what was expected.
    """
    try:
        return _load(path, format, options)
    except LoaderError as e:
        if e.path is not None:
            raise
        # Readers that check arrays (the .npz reader, the table constructor, the spectral grid)
        # do not know the file: name it here, keeping what they said.
        raise LoaderError(e.problem, path=path, line=e.line, expected=e.expected) from None


def _load(path: str | os.PathLike[str], format: str | None, options: dict[str, Any]) -> BRDFTable:
    data = read_bytes(path)
    fmt = format or detect_format(path, data)
    if fmt not in FORMATS:
        raise LoaderError(f"format={fmt!r}", expected=f"one of {FORMATS}")

    def _no_options(name: str) -> None:
        if options:
            raise LoaderError(f"options {sorted(options)} do not apply to {name} files", path=path)

    if fmt == "npz":
        _no_options("npz")
        return BRDFTable.load(path)
    if fmt == "merl":
        from .merl import read_merl

        return read_merl(path, data=data, **options)
    text = read_text(path, data, what="BRDF text")
    if fmt == "astm":
        from .cornell import read_astm

        return read_astm(path, text=text, **options)
    if fmt == "pbrt":
        from .pbrt import read_pbrt_brdf

        _no_options("pbrt")
        return read_pbrt_brdf(path, text=text)
    from .csv_table import read_csv_table

    return read_csv_table(path, text=text, **options)
