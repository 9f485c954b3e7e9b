"""The images of a capture: what their headers say, and the linear pixel values of a range of rows.

Kinds (by the file's suffix, case-insensitive; the content is checked by the decoder):

- ``"exr"``: OpenEXR, linear float (:mod:`data_loaders._exr`); never saturated.
- ``"png16"``, ``"png8"``: 16- or 8-bit PNG, decoded with the transfer function its colour
  chunks give (:mod:`data_loaders._transfer`: cICP, iCCP, sRGB, gAMA); without any, a 16-bit
  PNG is linear, ``pixel = code / 65535``, and an 8-bit PNG sRGB-encoded,
  ``pixel = srgb_to_linear(code / 255)`` (IEC 61966-2-1).
- ``"tiff16"``, ``"tiff8"``: 16- or 8-bit TIFF (:mod:`data_loaders.tiff`): 16-bit linear, 8-bit
  sRGB-encoded, as PNGs without colour chunks (a TIFF's ICC profile is not read).
- ``"tiff_float"``: TIFF of 16-, 32- or 64-bit floats, linear; never saturated.

A PNG's alpha channel and a TIFF's extra samples are ignored (PNG stores colour unassociated
with alpha, W3C PNG section 12.8, and the TIFF reader refuses premultiplied colour, so the colour
samples are the pixel values as they are). For 8- and 16-bit images the top code (255, 65535) is
*saturated*: the sensor or the conversion clipped there, and the true value is unknown.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._exr import EXRInfo, EXRRowReader, read_exr_header
from ._transfer import Transfer, png_transfer
from .errors import LoaderError
from .png import read_colour_chunks, read_png_header
from .png_stream import PNGRowReader, read_many, skip_to
from .tiff import TIFFInfo, TIFFRowReader, read_tiff_header

__all__ = ["KINDS", "ImageHeader", "ImageRows", "read_image_header", "read_images"]

#: Kind -> what it is, for summaries and messages.
KINDS = {
    "exr": "OpenEXR (linear float)",
    "png16": "16-bit PNG",
    "png8": "8-bit PNG",
    "tiff16": "16-bit TIFF",
    "tiff8": "8-bit TIFF",
    "tiff_float": "float TIFF (linear)",
}

_SUFFIXES = "OpenEXR (.exr), 8- or 16-bit PNG (.png), or TIFF (.tif, .tiff)"
_RGB = ("R", "G", "B")
_LINEAR = Transfer("linear", "float samples")


class ImageHeader(NamedTuple):
    """One image as its header describes it."""

    path: Path
    kind: str  # a key of KINDS
    height: int
    width: int
    channels: tuple[str, ...]  # ("R", "G", "B") or ("Y",)
    exr: EXRInfo | None = None  # the EXR header, for the scanline reader
    transfer: Transfer = _LINEAR  # codes -> linear values (8- and 16-bit images)
    tiff: TIFFInfo | None = None  # the TIFF tags, for the strip reader

    def describe(self) -> str:
        """The kind and how it is decoded, e.g. ``"16-bit PNG (linear)"``, ``"8-bit TIFF (sRGB)"``."""
        if self.kind in ("exr", "tiff_float"):
            return KINDS[self.kind]
        t = self.transfer
        how = {"linear": "linear", "srgb": "sRGB", "icc": "ICC tone curves"}.get(
            t.kind, f"v ** {t.exponent:.5g}"
        )
        return f"{KINDS[self.kind]} ({how})"


def read_image_header(path: str | os.PathLike[str]) -> ImageHeader:
    """Size, channels, kind and transfer function of one image, from its header alone."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".exr":
        info = read_exr_header(p)
        return ImageHeader(p, "exr", info.height, info.width, info.labels, info)
    if suffix == ".png":
        h = read_png_header(p)
        if not h.native:
            raise LoaderError(
                f"PNG of bit depth {h.depth}, colour type {h.colour}, interlace {h.interlace}",
                path=p,
                expected="an 8- or 16-bit grey or RGB PNG (colour type 0, 2, 4 or 6), not interlaced",
            )
        grey = h.samples <= 2
        try:
            transfer = png_transfer(read_colour_chunks(p), h.depth, grey)
        except ValueError as e:
            if isinstance(e, LoaderError):
                raise
            raise LoaderError(str(e), path=p) from None
        channels = ("Y",) if grey else _RGB
        return ImageHeader(p, f"png{h.depth}", h.height, h.width, channels, transfer=transfer)
    if suffix in (".tif", ".tiff"):
        t = read_tiff_header(p)
        channels = ("Y",) if t.colour_samples == 1 else _RGB
        if t.dtype.kind == "f":
            return ImageHeader(p, "tiff_float", t.height, t.width, channels, tiff=t)
        transfer = (
            Transfer("srgb", "8-bit TIFF: sRGB") if t.bits == 8 else Transfer("linear", "16-bit TIFF: linear")
        )
        return ImageHeader(p, f"tiff{t.bits}", t.height, t.width, channels, transfer=transfer, tiff=t)
    raise LoaderError(f"unknown image type {suffix or '(no suffix)'!r}", path=p, expected=_SUFFIXES)


class ImageRows:
    """Linear pixel values of rows of one image, any range at a time.

    An EXR is read by scanline range, a TIFF by the strips or tiles that hold the rows. A PNG is
    decoded from the top, and a read that starts at or below where the last one stopped goes on
    from there, so that consecutive bands decode the image once; a read above it starts again
    from the top. :func:`read_images` reads the same rows of several images, their PNGs decoded
    together. Close it (or use ``with``) to close the file it keeps open.
    """

    def __init__(self, header: ImageHeader) -> None:
        self.header = header
        self._png: PNGRowReader | None = None
        self._exr: EXRRowReader | None = None
        self._tiff: TIFFRowReader | None = None
        self._table: np.ndarray | None = None  # code -> linear value per channel

    def read(self, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        """``(pixels, saturated)`` of rows ``y0 <= y < y1``: float64 and bool, ``(y1 - y0, W, C)``."""
        return next(read_images([self], y0, y1))

    def _png_at_or_above(self, y0: int) -> PNGRowReader:
        """The PNG reader, opened again from the top if it is past row ``y0``."""
        if self._png is None or self._png.row > y0:
            if self._png is not None:
                self._png.close()
            self._png = PNGRowReader(self.header.path)
        return self._png

    def _exr_rows(self, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        if self._exr is None:
            self._exr = EXRRowReader(self.header.path, self.header.exr)
        pixels = self._exr.read(y0, y1).astype(np.float64)
        return pixels, np.zeros(pixels.shape, dtype=bool)

    def _tiff_rows(self, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        if self._tiff is None:
            self._tiff = TIFFRowReader(self.header.path, self.header.tiff)
        samples = self._tiff.read(y0, y1)
        if self.header.kind == "tiff_float":
            pixels = samples[..., : len(self.header.channels)].astype(np.float64)
            return pixels, np.zeros(pixels.shape, dtype=bool)
        return self._from_codes(samples)

    def _from_codes(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = len(self.header.channels)
        codes = codes[..., :c]  # the alpha sample, if any, is last
        top = 65535 if codes.dtype == np.uint16 else 255
        if self._table is None:
            self._table = self.header.transfer.table(8 * codes.dtype.itemsize, c)
        pixels = np.empty(codes.shape, dtype=np.float64)
        for j in range(c):
            pixels[..., j] = self._table[j][codes[..., j]]
        return pixels, codes == top

    def close(self) -> None:
        for reader in (self._png, self._exr, self._tiff):
            if reader is not None:
                reader.close()
        self._png = self._exr = self._tiff = None

    def __enter__(self) -> ImageRows:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_images(images: Sequence[ImageRows], y0: int, y1: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """:meth:`ImageRows.read` ``(y0, y1)`` of each image, in order.

    The PNGs are decoded together first (:func:`data_loaders.png_stream.read_many`: one wavefront
    undoes the Average and Paeth filters of all their rows), and held as codes (one or two bytes
    per sample); each image's values are made when it comes, an EXR or a TIFF read then.
    """
    png = [im for im in images if im.header.kind.startswith("png")]
    readers = [im._png_at_or_above(y0) for im in png]
    skip_to(readers, y0)
    codes = iter(read_many(readers, y1 - y0))  # in the order of the images
    for im in images:
        kind = im.header.kind
        if kind == "exr":
            yield im._exr_rows(y0, y1)
        elif kind.startswith("tiff"):
            yield im._tiff_rows(y0, y1)
        else:
            yield im._from_codes(next(codes))
