"""Captures of a texture: photographs of a flat sample under many light and view directions, read
as BRDF values per texel, a band of rows at a time.

A capture is a folder of K images and the table ``captures.csv`` that gives, for each image, the
directions of the light and of the camera in the sample's frame and, optionally, the light's
intensity and the image's exposure (the format: ``docs/formats.md``, "Captures of a texture";
the table's columns: :mod:`data_loaders._capture_table`; the image kinds:
:mod:`data_loaders._capture_images`). The light is distant and the view orthographic, so the
K direction pairs ``(wi, wo)`` are the same for every texel, and texel ``(x, y)`` of image ``k``
gives one BRDF value per channel::

    f = pixel / (exposure_k * intensity_k * cos(theta_i,k))          [1/sr]

(the sample's irradiance is ``intensity cos theta_i``; its radiance towards the camera is
``f`` times that; the camera records ``exposure`` times the radiance). :func:`read_capture` reads
the table and the image headers only; :meth:`Capture.read_rows` and :meth:`Capture.bands` read
pixels. Their ``values`` of shape ``(rows, W, K, C)`` reshape to the ``(B, N, C)`` of
``brdf_fit.fit_batch`` with ``B = rows * W``, ``N = K``, the directions ``capture.wi, capture.wo``
and ``weights=valid``.

References
----------
- Nicodemus, F. E., Richmond, J. C., Hsia, J. J., Ginsberg, I. W., Limperis, T. 1977.
  "Geometrical Considerations and Nomenclature for Reflectance". NBS Monograph 160, section 3
  (the BRDF as reflected radiance over incident irradiance).
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._capture_images import KINDS, ImageHeader, ImageRows, read_image_header, read_images
from ._capture_table import MIN_IMAGES, TABLE_NAME, read_capture_table
from .angles import directions_from_angles
from .errors import LoaderError
from .validation import readonly

__all__ = ["MIN_IMAGES", "TABLE_NAME", "Capture", "read_capture"]

_FORMAT_DOC = "docs/formats.md, 'Captures of a texture'"
_REASONS = ("NaN/inf", "negative", "saturated")


class _Tally:
    """Invalid values per row, image and reason, counted once per row however often it is read."""

    def __init__(self, height: int, k: int) -> None:
        self.counts = np.zeros((height, k, len(_REASONS)), dtype=np.int64)
        self.seen = np.zeros(height, dtype=bool)

    def add(self, y0: int, counts: np.ndarray) -> None:
        self.counts[y0 : y0 + counts.shape[0]] = counts
        self.seen[y0 : y0 + counts.shape[0]] = True


@dataclass(frozen=True, repr=False, eq=False)
class Capture:
    """A capture folder as :func:`read_capture` found it: the table and the image headers.

    Built by :func:`read_capture`; :meth:`summary` counts the invalid values of the rows read so far.

    Attributes
    ----------
    folder : Path
        The capture folder; image names in the table are relative to it.
    table : Path
        The table (``folder / "captures.csv"``).
    images : tuple of Path, length K
        The images, in table order.
    wi, wo : array (K, 3)
        Unit vectors to the light and to the camera in the sample's frame (+z the normal, phi
        from +x towards +y), float64, read-only; the same for every texel.
    intensity, exposure : array (K,)
        The light's irradiance normal to its beam, and pixel value per unit radiance (1 where the
        table has no such column).
    height, width : int
        Texels per column and per row, the same in every image.
    channels : tuple of str
        ``("R", "G", "B")`` or ``("Y",)``.
    kinds : tuple of str, length K
        ``"exr"``, ``"png16"``, ``"png8"``, ``"tiff16"``, ``"tiff8"`` or ``"tiff_float"`` per image
        (:data:`data_loaders._capture_images.KINDS`).
    lines : tuple of int, length K
        The table line of each image.
    headers : tuple of ImageHeader, length K
        What each image's header says (:class:`data_loaders._capture_images.ImageHeader`).
    """

    folder: Path
    table: Path
    images: tuple[Path, ...]
    wi: np.ndarray
    wo: np.ndarray
    intensity: np.ndarray
    exposure: np.ndarray
    height: int
    width: int
    channels: tuple[str, ...]
    kinds: tuple[str, ...]
    lines: tuple[int, ...]
    headers: tuple[ImageHeader, ...] = field(repr=False)
    _tally: _Tally = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tally", _Tally(self.height, len(self.images)))

    @property
    def n_images(self) -> int:
        return len(self.images)

    @property
    def scale(self) -> np.ndarray:
        """``1 / (exposure * intensity * cos theta_i)`` per image (K,): BRDF value per unit pixel value."""
        return 1.0 / (self.exposure * self.intensity * self.wi[:, 2])

    def read_rows(self, y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        """BRDF values of the texel rows ``y0 <= y < y1`` (0 is the images' top row).

        Returns
        -------
        values : array (y1 - y0, width, K, C), float64
            ``f`` in 1/sr (module docstring); 0 where ``valid`` is False.
        valid : array of bool, the same shape
            False where the pixel is NaN, infinite or negative, or (8- and 16-bit images) at the
            top code value 255 or 65535, where the camera clipped. Counted in :meth:`summary`.

        Any range may be asked for. An EXR is read by scanlines and a TIFF by the strips or tiles
        that hold the rows; a PNG is decoded from its top down to ``y1`` (one zlib stream: there
        is no other way to row ``y0``), holding about one band in memory. To read a whole texture,
        :meth:`bands` decodes each image once.
        """
        if not (isinstance(y0, (int, np.integer)) and isinstance(y1, (int, np.integer))):
            raise LoaderError(f"rows {y0!r} to {y1!r}", expected="integer row numbers")
        if not 0 <= y0 <= y1 <= self.height:
            raise LoaderError(f"rows {y0} to {y1}", expected=f"0 <= y0 <= y1 <= {self.height} (the height)")
        readers = [ImageRows(h) for h in self.headers]
        try:
            return self._read(readers, int(y0), int(y1))
        finally:
            for r in readers:
                r.close()

    def bands(self, rows_per_band: int) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        """``(y0, y1, values, valid)`` for consecutive bands of rows, top to bottom, as :meth:`read_rows`.

        One reader per image stays open for the whole iteration, so every image is decoded once
        (the last band is shorter when ``rows_per_band`` does not divide the height). A band holds
        ``9 * rows_per_band * width * K * C`` bytes of values and mask. The PNGs of a band are
        unfiltered together, so that PNGs whose rows are Average- or Paeth-filtered (as most
        encoders write photographs) decode faster per texel the more rows and images a band has
        (:mod:`data_loaders._png_filters`).
        """
        if not isinstance(rows_per_band, (int, np.integer)) or rows_per_band < 1:
            raise LoaderError(f"rows_per_band = {rows_per_band!r}", expected="a positive integer")
        return self._bands(int(rows_per_band))

    def _bands(self, rows: int) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        readers = [ImageRows(h) for h in self.headers]
        try:
            for y0 in range(0, self.height, rows):
                y1 = min(self.height, y0 + rows)
                values, valid = self._read(readers, y0, y1)
                yield y0, y1, values, valid
        finally:
            for r in readers:
                r.close()

    def _read(self, readers: list[ImageRows], y0: int, y1: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (y1 - y0, self.width, self.n_images, len(self.channels))
        values = np.empty(shape, dtype=np.float64)
        valid = np.empty(shape, dtype=bool)
        counts = np.zeros((y1 - y0, self.n_images, len(_REASONS)), dtype=np.int64)
        scale = self.scale
        for k, (pixels, saturated) in enumerate(read_images(readers, y0, y1)):
            finite = np.isfinite(pixels)
            negative = finite & (pixels < 0)
            ok = finite & ~negative & ~saturated
            values[:, :, k] = np.where(ok, pixels * scale[k], 0.0)
            valid[:, :, k] = ok
            for j, bad in enumerate((~finite, negative, saturated)):
                counts[:, k, j] = bad.sum(axis=(1, 2))
        self._tally.add(y0, counts)
        return values, valid

    def invalid_counts(self) -> dict[str, int]:
        """Invalid values found so far, by reason (``"NaN/inf"``, ``"negative"``, ``"saturated"``),
        each row counted once however often it was read, and ``"rows_read"``."""
        total = self._tally.counts.sum(axis=(0, 1))
        out = {reason: int(n) for reason, n in zip(_REASONS, total, strict=True)}
        out["rows_read"] = int(self._tally.seen.sum())
        return out

    def summary(self) -> str:
        """A few lines for humans: folder, size, image kinds, angle ranges, and the invalid values
        found in the rows read so far."""
        k, c = self.n_images, len(self.channels)
        kinds = Counter(h.describe() for h in self.headers)
        theta_i = np.degrees(np.arccos(np.clip(self.wi[:, 2], -1, 1)))
        theta_o = np.degrees(np.arccos(np.clip(self.wo[:, 2], -1, 1)))
        lines = [
            f"capture {self.folder}: {k} images of {self.width} x {self.height} texels (width x height), "
            f"channels {', '.join(self.channels)}",
            "  images: " + ", ".join(f"{n} {label}" for label, n in sorted(kinds.items())),
            f"  light theta {_span(theta_i)} deg, view theta {_span(theta_o)} deg",
            f"  intensity {_span(self.intensity)}, exposure {_span(self.exposure)}",
        ]
        counts = self.invalid_counts()
        rows = counts.pop("rows_read")
        if rows == 0:
            lines.append("  invalid values: no rows read yet")
        else:
            n_bad = sum(counts.values())
            where = f"in the {rows} of {self.height} rows read"
            if n_bad == 0:
                lines.append(f"  invalid values: none {where}")
            else:
                per_image = self._tally.counts.sum(axis=(0, 2))
                worst = int(np.argmax(per_image))
                parts = ", ".join(f"{reason} {n}" for reason, n in counts.items() if n)
                lines.append(
                    f"  invalid values {where}: {n_bad} of {rows * self.width * k * c} ({parts}); "
                    f"most in {self.images[worst].name} ({int(per_image[worst])})"
                )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"Capture({str(self.folder)!r}, images={self.n_images}, width={self.width}, "
            f"height={self.height}, channels={list(self.channels)})"
        )


def _span(x: np.ndarray) -> str:
    lo, hi = float(np.min(x)), float(np.max(x))
    return f"{lo:.4g}" if lo == hi else f"{lo:.4g}-{hi:.4g}"


def _describe(h: ImageHeader) -> str:
    return f"{h.width} x {h.height} pixels, {len(h.channels)} channel{'s' if len(h.channels) > 1 else ''}"


def _decoding_warnings(table: Path, headers: list[ImageHeader]) -> list[str]:
    """One message per kind of image that is 8-bit or not linear (:meth:`ImageHeader.describe`)."""
    groups: dict[str, list[ImageHeader]] = {}
    for h in headers:
        eight = h.kind in ("png8", "tiff8")
        if eight or not h.transfer.linear:
            groups.setdefault(h.describe(), []).append(h)
    out = []
    for group in groups.values():
        first, t = group[0], group[0].transfer
        start = (
            f"{table}: {len(group)} of {len(headers)} images are {KINDS[first.kind]} ({first.path.name} ...)"
        )
        if first.kind in ("png8", "tiff8"):
            if t.linear:
                why = "8 linear bits quantise the shadows coarsely (one code is 10 % of the value at code 10)"
            else:
                why = "8 bits quantise the values to about 2 % at mid-grey and coarser in the shadows"
            out.append(
                f"{start}, decoded {t.describe()} ({t.source}); {why}: 16-bit PNG or TIFF, or OpenEXR "
                "keep the precision"
            )
        else:
            out.append(
                f"{start} with {t.source}, decoded {t.describe()}, not as linear values: if they hold "
                "linear values, write them without that (or with gAMA 100000)"
            )
    return out


def read_capture(folder: str | os.PathLike[str]) -> Capture:
    """Read a capture folder's table and its images' headers (no pixels).

    Parameters
    ----------
    folder : path-like
        The capture folder (or its ``captures.csv``). Format: ``docs/formats.md``.

    Returns
    -------
    Capture

    Raises
    ------
    LoaderError
        For a missing folder or table, any bad entry of the table (it names the line and the
        column: :func:`data_loaders._capture_table.read_capture_table`), an image that is missing
        (naming the table line) or that is not OpenEXR, 8/16-bit PNG or a TIFF of the kinds
        :mod:`data_loaders.tiff` reads (naming the tag and its value), and images of different
        sizes or channels (naming both). Pixels that are NaN, negative or saturated are not an
        error: they come back as invalid from :meth:`Capture.read_rows`.

    Warns
    -----
    UserWarning
        Once per call and kind of image for 8-bit images (PNG or TIFF: their codes quantise the
        values coarsely) and for 16-bit PNGs whose colour chunks (cICP, iCCP, sRGB, gAMA) say
        they are not linear, decoded with that transfer function (:mod:`data_loaders._transfer`).
    """
    p = Path(folder)
    if p.is_file() and p.suffix.lower() == ".csv":
        table, p = p, p.parent
    elif p.is_dir():
        table = p / TABLE_NAME
    else:
        why = "is a file, not a capture folder" if p.exists() else "no such folder"
        raise LoaderError(why, path=p, expected=f"a folder with images and {TABLE_NAME} ({_FORMAT_DOC})")
    if not table.is_file():
        other = " (captures.json is not read: convert it to CSV)" if (p / "captures.json").exists() else ""
        raise LoaderError(
            f"no {TABLE_NAME} in the capture folder{other}",
            path=p,
            expected=f"a table {TABLE_NAME} with one row per image ({_FORMAT_DOC})",
        )
    rows = read_capture_table(table)
    headers: list[ImageHeader] = []
    for row in rows:
        image = p / row.image
        if not image.is_file():
            why = "is a folder" if image.is_dir() else "not found"
            raise LoaderError(
                f"image {row.image!r} {why} ({image})",
                path=table,
                line=row.line,
                expected="an image file, named relative to the capture folder",
            )
        h = read_image_header(image)
        first = headers[0] if headers else h
        if (h.height, h.width, h.channels) != (first.height, first.width, first.channels):
            raise LoaderError(
                f"image {row.image!r} is {_describe(h)}, but {rows[0].image!r} (line {rows[0].line}) "
                f"is {_describe(first)}",
                path=table,
                line=row.line,
                expected="every image of the same size and channels",
            )
        headers.append(h)
    light = directions_from_angles([r.light_theta for r in rows], [r.light_phi for r in rows], degrees=True)
    view = directions_from_angles([r.view_theta for r in rows], [r.view_phi for r in rows], degrees=True)
    for message in _decoding_warnings(table, headers):
        warnings.warn(message, UserWarning, stacklevel=2)
    return Capture(
        folder=p,
        table=table,
        images=tuple(h.path for h in headers),
        wi=readonly(light),
        wo=readonly(view),
        intensity=readonly([r.intensity for r in rows]),
        exposure=readonly([r.exposure for r in rows]),
        height=headers[0].height,
        width=headers[0].width,
        channels=headers[0].channels,
        kinds=tuple(h.kind for h in headers),
        lines=tuple(r.line for r in rows),
        headers=tuple(headers),
    )
