"""A TIFF reader for the images of captures: baseline TIFF 6.0, a band of rows at a time, in NumPy.

What is read: the first image (IFD) of a classic TIFF, little- or big-endian; grey
(PhotometricInterpretation 1, BlackIsZero) or RGB (2), with any extra samples (alpha) ignored;
8- or 16-bit unsigned samples or 16-, 32- or 64-bit IEEE floats (SampleFormat 3); samples
interleaved (PlanarConfiguration 1) or in planes (2); in strips or tiles (section 15);
compressed with none (1), LZW (5), Deflate (8, 32946) or PackBits (32773), and for LZW and Deflate
with Predictor 1, 2 (horizontal differencing) or 3 (floating point). Anything else (JPEG,
palette, CMYK, BigTIFF, 1-bit, signed samples, ...) is a :class:`~data_loaders.errors.LoaderError`
naming the file, the tag and its value, and what is read; so are truncated files and offsets
past the end of the file.

:func:`read_tiff_header` reads and checks the tags alone (:mod:`data_loaders._tiff_header`).
:class:`TIFFRowReader` reads any range of rows, decoding only the strips or tiles that hold them,
and each of those only down to the last row asked for (:mod:`data_loaders._tiff_codecs`
decompresses a strip piece by piece); it keeps the strips or tiles of the last rows read open,
so that consecutive bands decode each of them once.
An uncompressed strip is read at the rows asked for, without reading the rows above. The samples
come back as stored: ``uint8``, ``uint16`` or float, ``(rows, width, samples)``; what they mean
(sRGB codes, linear values) is for the caller (:mod:`data_loaders._capture_images`).

A TIFF holds no transfer function that this reader applies: an ICC profile (tag 34675) or a
TransferFunction (tag 301) is not read.

References
----------
- Adobe Systems 1992. *TIFF Revision 6.0* (2 "TIFF Structure", 8 "Baseline Field Reference
  Guide", 14 "Differencing Predictor", 15 "Tiled Images", 19 "Data Sample Format").
- Adobe Systems 2005. *Adobe Photoshop TIFF Technical Note 3* (floating point predictor).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ._tiff_codecs import DECOMPRESSORS, undo_float_predictor, undo_horizontal_predictor
from ._tiff_header import TIFFInfo, open_tiff, read_header, read_tiff_header, tiff_error
from .errors import LoaderError

__all__ = ["TIFFInfo", "TIFFRowReader", "read_tiff", "read_tiff_header"]

#: Bytes of compressed data read from the file at a time.
READ_SIZE = 1 << 16


class _Chunk:
    """The rows of one strip or tile, decoded top to bottom as far as they are asked for."""

    def __init__(self, reader: TIFFRowReader, index: int, row_bytes: int, start: int = 0) -> None:
        info = reader.info
        self.row = start  # the next row the stream gives
        self._row_bytes = row_bytes
        self._buf = bytearray()
        offset, count = info.offsets[index], info.byte_counts[index]
        skip = start * row_bytes  # an uncompressed strip starts at the row asked for
        self._pieces = DECOMPRESSORS[info.compression][1](reader._pieces(offset + skip, count - skip))
        self._reader, self._index = reader, index

    def rows(self, r0: int, r1: int) -> np.ndarray:
        """Rows ``r0 <= r < r1`` of the chunk as bytes ``(r1 - r0, row_bytes)``; ``r0 >= self.row``."""
        drop = (r0 - self.row) * self._row_bytes
        need = drop + (r1 - r0) * self._row_bytes
        try:
            while len(self._buf) < need:
                piece = next(self._pieces, None)
                if piece is None:
                    info, what = self._reader.info, "tile" if self._reader.info.tiled else "strip"
                    got = self.row + len(self._buf) // self._row_bytes
                    raise tiff_error(
                        self._reader.path,
                        f"{what} {self._index} decodes to {got} rows of {info.chunk_width} pixels; "
                        f"row {r1 - 1} of it was asked for (truncated or corrupt data?)",
                    )
                self._buf += piece
        except ValueError as e:
            if isinstance(e, LoaderError):
                raise
            what = "tile" if self._reader.info.tiled else "strip"
            raise tiff_error(self._reader.path, f"{what} {self._index}: {e}") from None
        out = np.frombuffer(bytes(self._buf[drop:need]), dtype=np.uint8).reshape(r1 - r0, self._row_bytes)
        del self._buf[:need]
        self.row = r1
        return out


class TIFFRowReader:
    """Rows of the first image of one TIFF file, any range at a time (module docstring).

    Keeps the file open: use it as a context manager, or call :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike[str], info: TIFFInfo | None = None) -> None:
        self.path = Path(path)
        self._file = open_tiff(self.path)
        try:
            self.info = read_header(self.path, self._file) if info is None else info
        except BaseException:
            self._file.close()
            raise
        self._chunks: dict[int, _Chunk] = {}

    def _pieces(self, offset: int, count: int) -> Iterator[bytes]:
        while count > 0:
            self._file.seek(offset)
            piece = self._file.read(min(count, READ_SIZE))
            if not piece:
                raise tiff_error(self.path, f"the file ends before byte {offset} (truncated?)")
            offset += len(piece)
            count -= len(piece)
            yield piece

    def _samples(self, raw: np.ndarray, width: int, samples: int) -> np.ndarray:
        """Decoded rows of bytes of one chunk -> samples ``(rows, width, samples)``, predictor undone."""
        info, n = self.info, raw.shape[0]
        if info.predictor == 3:
            raw = undo_float_predictor(raw, samples, info.dtype.itemsize)
            return raw.view(info.dtype.newbyteorder(">")).reshape(n, width, samples)
        values = raw.view(info.dtype).reshape(n, width, samples)
        if info.predictor == 2:
            unsigned = values.view(f"{info.dtype.byteorder}u{info.dtype.itemsize}").astype(
                f"=u{info.dtype.itemsize}"
            )
            values = undo_horizontal_predictor(unsigned).view(info.dtype.newbyteorder("="))
        return values

    def read(self, y0: int, y1: int) -> np.ndarray:
        """Rows ``y0 <= y < y1`` (0 at the top): ``(y1 - y0, W, samples)`` uint8, uint16 or float."""
        info = self.info
        if not 0 <= y0 <= y1 <= info.height:
            raise tiff_error(self.path, f"rows {y0} to {y1} of a TIFF of {info.height} rows")
        out = np.empty((y1 - y0, info.width, info.samples), dtype=info.dtype.newbyteorder("="))
        if y1 == y0:
            return out
        planes = info.samples if info.planar == 2 else 1
        per_pixel = 1 if info.planar == 2 else info.samples
        row_bytes = info.chunk_width * per_pixel * info.dtype.itemsize
        cl, cw = info.chunk_length, info.chunk_width
        for ty in range(y0 // cl, -(-y1 // cl)):
            r0, r1 = max(y0, ty * cl) - ty * cl, min(y1, (ty + 1) * cl) - ty * cl
            for plane in range(planes):
                for tx in range(info.across):
                    index = (plane * info.down + ty) * info.across + tx
                    chunk = self._chunks.get(index)
                    # an uncompressed strip is read where the rows are; others decode from the top
                    if chunk is None or chunk.row > r0 or (info.compression == 1 and chunk.row != r0):
                        start = r0 if info.compression == 1 else 0
                        chunk = self._chunks[index] = _Chunk(self, index, row_bytes, start)
                    x0, x1 = tx * cw, min(info.width, (tx + 1) * cw)
                    values = self._samples(chunk.rows(r0, r1), cw, per_pixel)[:, : x1 - x0]
                    dest = out[ty * cl + r0 - y0 : ty * cl + r1 - y0, x0:x1]
                    if planes > 1:
                        dest[..., plane] = values[..., 0]
                    else:
                        dest[...] = values
        # keep only the strips or tiles of the last row of them read: the next band starts there
        self._chunks = {i: c for i, c in self._chunks.items() if (i // info.across) % info.down == ty}
        return out

    def close(self) -> None:
        self._chunks = {}
        self._file.close()

    def __enter__(self) -> TIFFRowReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_tiff(path: str | os.PathLike[str]) -> np.ndarray:
    """The first image of a TIFF file, ``(H, W, samples)`` uint8, uint16 or float (module docstring)."""
    with TIFFRowReader(path) as r:
        return r.read(0, r.info.height)
