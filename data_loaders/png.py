"""A small PNG codec for 8- and 16-bit images (grey, grey + alpha, RGB, RGBA), in NumPy.

Pillow reads 16-bit RGB PNGs as 8-bit, which would throw away the precision of 16-bit normal
maps and of 16-bit captures, so decoding and encoding are done here from the specification:
chunks, zlib, and the five scanline filters. Interlaced and palette images are handed to Pillow
where it is installed. :mod:`data_loaders.png_stream` decodes the same images a band of rows at
a time; both undo the filters with :func:`unfilter_rows` (:mod:`data_loaders._png_filters`, which
undoes Average and Paeth rows along anti-diagonals of a band, vectorised across its rows).

Errors are :class:`~data_loaders.errors.LoaderError` naming the file (``brdf_fit.io`` re-raises
them as its own error type).

References
----------
- W3C. *Portable Network Graphics (PNG) Specification* (Third Edition), sections 5 (datastream
  structure), 7.2 (scanlines), 9 (filtering), 11.2.2 (IHDR).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._png_filters import FILTERS, filter_rows, unfilter_rows
from ._text import read_bytes
from .errors import LoaderError

__all__ = [
    "COLOUR_CHUNKS",
    "FILTERS",
    "SIGNATURE",
    "PNGHeader",
    "check_filters",
    "decode_png",
    "encode_png",
    "iter_chunks",
    "parse_ihdr",
    "read_colour_chunks",
    "read_png",
    "read_png_header",
    "samples_from_bytes",
    "unfilter_rows",
]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_SAMPLES = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> samples per pixel (section 11.2.2, table 11.1)
_COLOUR_TYPE = {1: 0, 2: 4, 3: 2, 4: 6}


class PNGHeader(NamedTuple):
    """The IHDR chunk (section 11.2.2): size in pixels, bit depth, colour type, interlace method."""

    width: int
    height: int
    depth: int
    colour: int
    interlace: int

    @property
    def samples(self) -> int:
        """Samples per pixel (1 grey, 2 grey + alpha, 3 RGB, 4 RGBA); 0 for palette images."""
        return _SAMPLES.get(self.colour, 0)

    @property
    def bpp(self) -> int:
        """Bytes per complete pixel, the distance the filters look back (section 9.2)."""
        return self.samples * self.depth // 8

    @property
    def stride(self) -> int:
        """Bytes of one unfiltered scanline (without its filter-type byte)."""
        return self.width * self.bpp

    @property
    def native(self) -> bool:
        """Whether this codec decodes it itself: 8/16-bit grey or RGB(A), not interlaced."""
        return self.colour in _SAMPLES and self.depth in (8, 16) and not self.interlace


def parse_ihdr(body: bytes, name: str | os.PathLike[str]) -> PNGHeader:
    """The IHDR chunk's fields; a short chunk or a zero size is an error naming the file."""
    if len(body) != 13:
        raise LoaderError(
            f"IHDR chunk of {len(body)} bytes", path=name, expected="13 bytes (PNG section 11.2.2)"
        )
    width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
    if width < 1 or height < 1:
        raise LoaderError(f"PNG of {width} x {height} pixels", path=name, expected="at least 1 x 1")
    return PNGHeader(width, height, depth, colour, interlace)


def read_png_header(path: str | os.PathLike[str]) -> PNGHeader:
    """The header of a PNG file, reading only its first 33 bytes (signature and IHDR chunk)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            head = f.read(len(SIGNATURE) + 25)
    except FileNotFoundError:
        raise LoaderError("no such file", path=p, expected="a PNG image") from None
    except OSError as e:
        raise LoaderError(
            f"cannot read ({e.strerror or e})", path=p, expected="a readable PNG image"
        ) from None
    if not head.startswith(SIGNATURE):
        raise LoaderError("not a PNG file (bad signature)", path=p, expected="a PNG image")
    if len(head) < len(SIGNATURE) + 25 or head[12:16] != b"IHDR":
        raise LoaderError("PNG without an IHDR chunk first", path=p, expected="a complete PNG image")
    return parse_ihdr(head[16:29], p)


#: The chunks that say how samples encode light (W3C PNG Third Edition, section 11.3.3).
COLOUR_CHUNKS = (b"cICP", b"iCCP", b"sRGB", b"gAMA")


def read_colour_chunks(path: str | os.PathLike[str]) -> dict[bytes, bytes]:
    """The colour chunks (:data:`COLOUR_CHUNKS`) of a PNG file, type -> body: they precede the
    image data (section 5.6), so only the chunks before the first IDAT are read, the others
    skipped by their lengths."""
    p = Path(path)
    found: dict[bytes, bytes] = {}
    with p.open("rb") as f:
        f.seek(len(SIGNATURE))
        while len(head := f.read(8)) == 8:
            (length,) = struct.unpack(">I", head[:4])
            kind = head[4:]
            if kind in (b"IDAT", b"IEND"):
                return found
            if kind in COLOUR_CHUNKS and kind not in found:
                body = f.read(length)
                if len(body) != length:
                    break
                found[kind] = body
                f.seek(4, os.SEEK_CUR)
            else:
                f.seek(length + 4, os.SEEK_CUR)
    raise LoaderError(
        "PNG ends before its image data (truncated file?)", path=p, expected="a complete PNG image"
    )


def iter_chunks(data: bytes, name: str | os.PathLike[str]) -> Iterator[tuple[bytes, bytes]]:
    """``(type, body)`` of each chunk after the signature, up to and including IEND."""
    pos = len(SIGNATURE)
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if len(body) != length:
            raise LoaderError(f"truncated PNG chunk {kind.decode('latin-1')!r}", path=name)
        yield kind, body
        pos += 12 + length
        if kind == b"IEND":
            return
    raise LoaderError("PNG ends without an IEND chunk (truncated file?)", path=name)


def check_filters(kinds: np.ndarray, first_row: int, name: str | os.PathLike[str]) -> None:
    """Raise a LoaderError naming the file and the row for the first filter type that is not 0 to 4.

    ``kinds`` are the filter-type bytes of consecutive rows, the first of them row ``first_row``.
    """
    bad = np.flatnonzero(kinds > 4)
    if bad.size:
        row = int(bad[0])
        raise LoaderError(
            f"bad PNG filter type {int(kinds[row])} in row {first_row + row}",
            path=name,
            expected="0 to 4 (section 9.2)",
        )


def samples_from_bytes(pix: np.ndarray, header: PNGHeader) -> np.ndarray:
    """Unfiltered bytes ``(rows, stride)`` -> samples ``(rows, W, samples)`` uint8 or uint16."""
    rows = pix.shape[0]
    pix = pix.astype(np.uint8, copy=False)
    if header.depth == 16:  # big-endian sample pairs (section 7.1)
        pix16 = (pix[:, 0::2].astype(np.uint16) << 8) | pix[:, 1::2]
        return pix16.reshape(rows, header.width, header.samples)
    return pix.reshape(rows, header.width, header.samples)


def decode_png(data: bytes, name: str = "<png>") -> np.ndarray:
    """Decode PNG bytes to ``(H, W, C)`` uint8 or uint16 (C = 1, 2, 3 or 4), full precision."""
    if not data.startswith(SIGNATURE):
        raise LoaderError("not a PNG file (bad signature)", path=name, expected="a PNG image")
    header, idat = None, []
    for kind, body in iter_chunks(data, name):
        if kind == b"IHDR":
            header = parse_ihdr(body, name)
        elif kind == b"IDAT":
            idat.append(body)
    if header is None:
        raise LoaderError("PNG without an IHDR chunk", path=name, expected="a complete PNG image")
    if not header.native:
        return _decode_with_pillow(data, name, header)
    try:
        raw = np.frombuffer(zlib.decompress(b"".join(idat)), dtype=np.uint8)
    except zlib.error as e:
        raise LoaderError(f"corrupt PNG image data ({e})", path=name) from None
    stride, bpp = header.stride, header.bpp
    if raw.size != header.height * (stride + 1):
        raise LoaderError(
            f"PNG image data has {raw.size} bytes", path=name, expected=f"{header.height * (stride + 1)}"
        )
    rows = raw.reshape(header.height, stride + 1)
    check_filters(rows[:, 0], 0, name)
    above = np.zeros((1, stride), dtype=np.uint8)  # the row above the first is zeros (section 9.2)
    return samples_from_bytes(unfilter_rows(rows[None, :, 0], rows[None, :, 1:], above, bpp)[0], header)


def _decode_with_pillow(data: bytes, name: str, header: PNGHeader) -> np.ndarray:
    depth, colour, interlace = header.depth, header.colour, header.interlace
    try:
        import io

        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        raise LoaderError(
            f"PNG with bit depth {depth}, colour type {colour}, interlace {interlace} needs Pillow "
            "(pip install pillow); 8/16-bit non-interlaced grey/RGB(A) PNGs are read without it",
            path=name,
        ) from None
    if depth == 16:
        raise LoaderError("interlaced 16-bit PNGs are not supported; save it non-interlaced", path=name)
    img = np.asarray(Image.open(io.BytesIO(data)).convert("RGBA" if colour == 3 else None))
    return img[..., None] if img.ndim == 2 else img


def _filter_types(filter: str | int | Sequence[int], height: int) -> np.ndarray:
    """encode_png's ``filter`` as one filter type per row (uint8)."""
    if isinstance(filter, str):
        if filter not in FILTERS:
            expected = f"one of {', '.join(FILTERS)}, or a type 0 to 4"
            raise LoaderError(f"encode_png: filter={filter!r}", expected=expected)
        filter = FILTERS.index(filter)
    kinds = np.asarray(filter)
    if kinds.ndim == 0:
        kinds = np.full(height, kinds)
    if kinds.shape != (height,) or kinds.dtype.kind not in "iu" or np.any((kinds < 0) | (kinds > 4)):
        raise LoaderError(
            f"encode_png: filter={filter!r}",
            expected=f"a filter name, a type 0 to 4, or {height} types (one per row)",
        )
    return kinds.astype(np.uint8)


def read_png(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a PNG file: ``(H, W, C)`` uint8 or uint16; errors name the file."""
    try:
        data = read_bytes(path)
    except LoaderError as e:
        raise LoaderError(e.problem, path=path, expected="a PNG image") from None
    return decode_png(data, str(path))


def encode_png(image: np.ndarray, filter: str | int | Sequence[int] = "up") -> bytes:
    """Encode an image as PNG bytes (zlib level 6), non-interlaced.

    Parameters
    ----------
    image : array (H, W) or (H, W, C) of uint8 or uint16, C = 1 to 4
        Grey, grey + alpha, RGB or RGBA.
    filter : str, int or sequence of H ints
        The scanline filter of every row (section 9.2), by name (:data:`FILTERS`: ``"none"``,
        ``"sub"``, ``"up"``, ``"average"``, ``"paeth"``) or type (0 to 4), or one type per row.

    Returns
    -------
    bytes
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in _COLOUR_TYPE:
        raise LoaderError(f"encode_png: expected (H, W[, 1-4]) image, got shape {img.shape}")
    if img.dtype == np.uint8:
        depth, raw = 8, img
    elif img.dtype == np.uint16:
        depth, raw = 16, img.astype(">u2").view(np.uint8).reshape(img.shape[0], img.shape[1], -1)
    else:
        raise LoaderError(f"encode_png: expected uint8 or uint16 pixels, got {img.dtype}")
    h, w, c = img.shape
    kinds = _filter_types(filter, h)
    filtered = filter_rows(raw.reshape(h, -1), kinds, c * depth // 8)
    body = np.hstack([kinds[:, None], filtered]).tobytes()

    def chunk(kind: bytes, payload: bytes) -> bytes:
        crc = zlib.crc32(kind + payload) & 0xFFFFFFFF
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", w, h, depth, _COLOUR_TYPE[c], 0, 0, 0)
    return SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(body, 6)) + chunk(b"IEND", b"")
