"""The tags of a TIFF file's first image (IFD), read and checked: what :mod:`data_loaders.tiff` reads.

Every field that decides how the pixels are laid out or coded is checked here, before any pixel
is read, and anything outside what the reader decodes is a
:class:`~data_loaders.errors.LoaderError` naming the file, the tag, its value and what is read;
so are truncated files and strip or tile offsets past the end of the file.

References
----------
- Adobe Systems 1992. *TIFF Revision 6.0*, sections 2 ("TIFF Structure": header, IFD, field
  types), 8 ("Baseline Field Reference Guide"), 14 (Predictor), 15 ("Tiled Images"), 18
  (associated alpha) and 19 (SampleFormat).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import IO, NamedTuple

import numpy as np

from ._tiff_codecs import DECOMPRESSORS
from .errors import LoaderError

__all__ = ["TIFFInfo", "open_tiff", "read_header", "read_tiff_header", "tiff_error"]

# field type -> (struct code, bytes): TIFF 6.0 section 2, "Types"
_TYPES = {
    1: ("B", 1),
    2: ("c", 1),
    3: ("H", 2),
    4: ("I", 4),
    5: ("II", 8),
    6: ("b", 1),
    7: ("B", 1),
    8: ("h", 2),
    9: ("i", 4),
    10: ("ii", 8),
    11: ("f", 4),
    12: ("d", 8),
}
_INTEGER_TYPES = (1, 3, 4)  # BYTE, SHORT, LONG

_TAG_NAMES = {
    254: "NewSubfileType",
    256: "ImageWidth",
    257: "ImageLength",
    258: "BitsPerSample",
    259: "Compression",
    262: "PhotometricInterpretation",
    266: "FillOrder",
    273: "StripOffsets",
    274: "Orientation",
    277: "SamplesPerPixel",
    278: "RowsPerStrip",
    279: "StripByteCounts",
    284: "PlanarConfiguration",
    317: "Predictor",
    322: "TileWidth",
    323: "TileLength",
    324: "TileOffsets",
    325: "TileByteCounts",
    338: "ExtraSamples",
    339: "SampleFormat",
}
_COMPRESSION_NAMES = {
    2: "CCITT modified Huffman",
    3: "CCITT Group 3 fax",
    4: "CCITT Group 4 fax",
    6: "old-style JPEG",
    7: "JPEG",
    34712: "JPEG 2000",
    34887: "LERC",
    34925: "LZMA",
    50000: "Zstandard",
    50001: "WebP",
    50002: "JPEG XL",
}
_PHOTOMETRIC_NAMES = {
    0: "WhiteIsZero",
    3: "palette colour",
    4: "transparency mask",
    5: "CMYK (separated)",
    6: "YCbCr",
    8: "CIE L*a*b*",
    9: "ICC L*a*b*",
    10: "ITU L*a*b*",
    32844: "LogL",
    32845: "LogLuv",
}
_BASE_SAMPLES = {1: 1, 2: 3}  # photometric -> colour samples (grey, RGB)
_COMPRESSIONS = "1 (none), 5 (LZW), 8 or 32946 (Deflate), 32773 (PackBits)"
_SAMPLE_TYPES = (
    "8- or 16-bit unsigned integers (SampleFormat 1), or 16-, 32- or 64-bit floats (SampleFormat 3)"
)


class TIFFInfo(NamedTuple):
    """The first image of a TIFF file as its tags describe it."""

    height: int
    width: int
    samples: int  # samples per pixel, extra samples included
    colour_samples: int  # 1 (grey) or 3 (RGB): the first samples of a pixel
    dtype: np.dtype  # of a sample, in the file's byte order
    planar: int  # 1 interleaved, 2 in planes
    compression: int
    predictor: int
    chunk_width: int  # width of a tile, or the image's width for strips
    chunk_length: int  # rows of a tile or of a strip
    tiled: bool
    offsets: tuple[int, ...]  # of each strip or tile, in the file's order
    byte_counts: tuple[int, ...]

    @property
    def across(self) -> int:
        """Strips or tiles per row of them."""
        return -(-self.width // self.chunk_width)

    @property
    def down(self) -> int:
        """Rows of strips or tiles."""
        return -(-self.height // self.chunk_length)

    @property
    def bits(self) -> int:
        return self.dtype.itemsize * 8


class _Tags:
    """The IFD's entries, their values read from the file when asked for."""

    def __init__(self, path: Path, read_at, size: int, order: str, entries: dict[int, tuple[int, int, int]]):
        self.path, self.read_at, self.size, self.order, self.entries = path, read_at, size, order, entries

    def values(self, tag: int) -> tuple:
        kind, count, where = self.entries[tag]
        code, size = _TYPES[kind]
        n = count * size
        if where + n > self.size:
            raise tiff_error(
                self.path,
                f"tag {_name(tag)}: {count} values at byte {where}, past the end of the file (truncated?)",
            )
        return struct.unpack(f"{self.order}{count * len(code)}{code[-1]}", self.read_at(where, n))

    def integers(self, tag: int, default: int | None = None) -> tuple[int, ...]:
        if tag not in self.entries:
            if default is None:
                raise tiff_error(self.path, f"no {_name(tag)} tag", "a baseline TIFF (TIFF 6.0 section 8)")
            return (default,)
        kind = self.entries[tag][0]
        if kind not in _INTEGER_TYPES:
            raise tiff_error(
                self.path, f"tag {_name(tag)} of field type {kind}", "BYTE, SHORT or LONG (1, 3 or 4)"
            )
        return self.values(tag)

    def one(self, tag: int, default: int | None = None) -> int:
        v = self.integers(tag, default)
        if len(v) != 1:
            raise tiff_error(self.path, f"tag {_name(tag)} holds {len(v)} values", "one")
        return v[0]


def _name(tag: int) -> str:
    return f"{tag} ({_TAG_NAMES[tag]})" if tag in _TAG_NAMES else str(tag)


def tiff_error(path: Path, problem: str, expected: str | None = None) -> LoaderError:
    return LoaderError(problem, path=path, expected=expected)


def _unsupported(path: Path, tag: int, value: int, names: dict[int, str], expected: str) -> LoaderError:
    what = f"{names[value]}, " if value in names else ""
    return tiff_error(path, f"{_TAG_NAMES[tag]} {value} ({what}tag {tag}) is not read", expected)


def _parse(path: Path, head: bytes, size: int, read_at) -> TIFFInfo:
    """The first IFD of a file of ``size`` bytes whose first bytes are ``head``."""
    if len(head) < 8 or head[:2] not in (b"II", b"MM"):
        raise tiff_error(
            path, f"not a TIFF file (it starts with {head[:4]!r})", "a TIFF image ('II*' or 'MM*')"
        )
    order = "<" if head[:2] == b"II" else ">"
    version, ifd = struct.unpack(order + "HI", head[2:8])
    if version == 43:
        raise tiff_error(path, "BigTIFF (version 43) is not read", "a classic TIFF (version 42), under 4 GiB")
    if version != 42:
        raise tiff_error(path, f"TIFF version {version}", "42")
    if ifd < 8 or ifd + 2 > size:
        raise tiff_error(path, f"first IFD at byte {ifd}, outside the file of {size} bytes (truncated?)")
    (count,) = struct.unpack(order + "H", read_at(ifd, 2))
    table = read_at(ifd + 2, 12 * count)
    if len(table) < 12 * count:
        raise tiff_error(path, f"the IFD at byte {ifd} ends past the end of the file (truncated?)")
    entries: dict[int, tuple[int, int, int]] = {}
    for i in range(count):
        tag, kind, n = struct.unpack_from(order + "HHI", table, 12 * i)
        if kind not in _TYPES:
            continue  # TIFF 6.0 section 2: readers skip fields of unknown type
        nbytes = n * _TYPES[kind][1]
        where = ifd + 2 + 12 * i + 8
        if nbytes > 4:
            (where,) = struct.unpack_from(order + "I", table, 12 * i + 8)
        entries[tag] = (kind, n, where)
    return _info(_Tags(path, read_at, size, order, entries), size)


def _info(tags: _Tags, size: int) -> TIFFInfo:
    p = tags.path
    width, height = tags.one(256), tags.one(257)
    if width < 1 or height < 1:
        raise tiff_error(p, f"image of {width} x {height} pixels", "at least 1 x 1")
    photometric = tags.one(262)
    if photometric not in _BASE_SAMPLES:
        expected = "1 (BlackIsZero: grey) or 2 (RGB)"
        raise _unsupported(p, 262, photometric, _PHOTOMETRIC_NAMES, expected)
    samples = tags.one(277, 1)
    base = _BASE_SAMPLES[photometric]
    if samples < base:
        raise tiff_error(
            p,
            f"SamplesPerPixel {samples} (tag 277) with PhotometricInterpretation {photometric}",
            f"at least {base}",
        )
    if 338 in tags.entries:
        extra = tags.integers(338)
        if len(extra) != samples - base:
            raise tiff_error(
                p,
                f"ExtraSamples (tag 338) lists {len(extra)} samples",
                f"{samples - base} (SamplesPerPixel {samples} less {base})",
            )
        if 1 in extra:
            raise tiff_error(
                p,
                "ExtraSamples 1 (tag 338): colour premultiplied by alpha",
                "no extra samples, or unassociated alpha (2) or unspecified (0)",
            )
    bits = set(tags.integers(258, 1))
    if len(bits) != 1:
        raise tiff_error(
            p, f"BitsPerSample {sorted(bits)} (tag 258) differ between samples", "the same for every sample"
        )
    (bits,) = bits
    formats = set(tags.integers(339, 1))
    if len(formats) != 1:
        raise tiff_error(
            p, f"SampleFormat {sorted(formats)} (tag 339) differ between samples", "the same for every sample"
        )
    (fmt,) = formats
    kind = {(1, 8): "u1", (1, 16): "u2", (3, 16): "f2", (3, 32): "f4", (3, 64): "f8"}.get((fmt, bits))
    if kind is None:
        raise tiff_error(
            p, f"BitsPerSample {bits} (tag 258) with SampleFormat {fmt} (tag 339) is not read", _SAMPLE_TYPES
        )
    planar = tags.one(284, 1)
    if planar not in (1, 2):
        raise _unsupported(p, 284, planar, {}, "1 (interleaved) or 2 (planes)")
    compression = tags.one(259, 1)
    if compression not in DECOMPRESSORS:
        raise _unsupported(p, 259, compression, _COMPRESSION_NAMES, _COMPRESSIONS)
    predictor = tags.one(317, 1)
    if predictor not in (1, 2, 3):
        raise _unsupported(
            p, 317, predictor, {}, "1 (none), 2 (horizontal differencing) or 3 (floating point)"
        )
    if predictor == 3 and fmt != 3:
        raise tiff_error(
            p,
            f"Predictor 3 (floating point, tag 317) on {bits}-bit integers",
            "Predictor 3 only with SampleFormat 3",
        )
    if predictor != 1 and compression not in (5, 8, 32946):
        # TIFF 6.0 and TN 2 define predictors for LZW and Deflate; writers differ on the others
        name = DECOMPRESSORS[compression][0]
        raise tiff_error(
            p,
            f"Predictor {predictor} (tag 317) with Compression {compression} ({name})",
            "a predictor only with LZW or Deflate",
        )
    for tag, value, expected in (
        (266, 1, "1 (the most significant bit first)"),
        (274, 1, "1 (rows top to bottom, columns left to right)"),
    ):
        got = tags.one(tag, value)
        if got != value:
            raise _unsupported(p, tag, got, {}, expected)
    tiled = 322 in tags.entries or 323 in tags.entries
    if tiled:
        cw, cl = tags.one(322), tags.one(323)
        offsets, counts = tags.integers(324), tags.integers(325)
        what = "tile"
    else:
        cw, cl = width, min(tags.one(278, 2**32 - 1), height)
        offsets, counts = tags.integers(273), tags.integers(279)
        what = "strip"
    if cw < 1 or cl < 1:
        raise tiff_error(p, f"{what}s of {cw} x {cl} pixels", "at least 1 x 1")
    info = TIFFInfo(
        height,
        width,
        samples,
        base,
        np.dtype(tags.order + kind),
        planar,
        compression,
        predictor,
        cw,
        cl,
        tiled,
        offsets,
        counts,
    )
    want = info.across * info.down * (samples if planar == 2 else 1)
    if len(offsets) != want or len(counts) != want:
        raise tiff_error(
            p,
            f"{len(offsets)} {what} offsets and {len(counts)} byte counts",
            f"{want} of each, for {width} x {height} pixels in {what}s of {cw} x {cl}",
        )
    for i, (o, n) in enumerate(zip(offsets, counts, strict=True)):
        if n == 0:
            raise tiff_error(p, f"{what} {i} is empty (byte count 0)", f"the data of every {what}")
        if o + n > size:
            raise tiff_error(
                p,
                f"{what} {i} at bytes {o} to {o + n} is past the end of the file ({size} bytes): truncated?",
            )
    return info


def read_tiff_header(path: str | os.PathLike[str]) -> TIFFInfo:
    """The first image's tags of a TIFF file, checked (module docstring); no pixels are read."""
    p = Path(path)
    with open_tiff(p) as f:
        return read_header(p, f)


def open_tiff(p: Path) -> IO[bytes]:
    try:
        return p.open("rb")
    except FileNotFoundError:
        raise tiff_error(p, "no such file", "a TIFF image") from None
    except OSError as e:
        raise tiff_error(p, f"cannot read ({e.strerror or e})", "a readable TIFF image") from None


def read_header(p: Path, f: IO[bytes]) -> TIFFInfo:
    """:func:`read_tiff_header` of a file open for reading."""
    size = os.fstat(f.fileno()).st_size

    def read_at(offset: int, n: int) -> bytes:
        f.seek(offset)
        return f.read(n)

    return _parse(p, read_at(0, 8), size, read_at)
