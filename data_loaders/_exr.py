"""OpenEXR images for captures: the header alone, a range of scanlines, and a float32 writer.

Through the ``OpenEXR`` package (>= 3.2; ``pip install 'brdf-fit[envmap]'``), imported when an EXR
file is first touched. Its ``OpenEXR.File(path, header_only=True)`` reads the header without the
pixels. For pixels, ``File`` reads the whole image, so a range of scanlines is read with the
binding's ``InputFile(path).channel(name, FLOAT, y_first, y_last)`` (both ends inclusive, in the
data window's coordinates), which decodes only the chunks that hold those lines; the binding
marks that class deprecated, and where it is gone the whole image is read and sliced (correct,
but no longer in memory of the order of the band). Half and uint channels come back as float32.

An open ``InputFile`` keeps buffers of about three of its chunks (2.4 MB for a 4096-wide RGB ZIP
file), so a capture of 64 such images held open would cost 150 MB that grows with the width. A
read opens the file and closes it again (0.7 ms), and reads on to the end of the chunk its last
line is in (:data:`CHUNK_LINES`, at most :data:`MAX_LOOKAHEAD` lines), keeping those lines for
the next read: bands narrower than a chunk decode each chunk once.

Channels: R, G, B (others, such as A, are ignored), or exactly one channel of any name, read as
luminance ``Y``.

References
----------
- Kainz, F., Bogart, R., Stanczyk, P., Hillman, P. *Technical Introduction to OpenEXR*,
  Academy Software Foundation (data window, scanline chunks, line order).
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType
from typing import NamedTuple

import numpy as np

from .errors import LoaderError

__all__ = ["EXRInfo", "EXRRowReader", "read_exr_header", "write_exr"]

_INSTALL = "the OpenEXR package: pip install 'brdf-fit[envmap]' (OpenEXR >= 3.2)"


def _openexr(path: str | os.PathLike[str]) -> ModuleType:
    try:
        return importlib.import_module("OpenEXR")
    except ImportError:
        raise LoaderError("reading or writing OpenEXR needs OpenEXR", path=path, expected=_INSTALL) from None


#: Scanlines per chunk by compression (Kainz et al., "Technical Introduction to OpenEXR",
#: "Data Compression"); others, unknown here, are taken as 16.
CHUNK_LINES = {
    "NO": 1,
    "RLE": 1,
    "ZIPS": 1,
    "ZIP": 16,
    "PXR24": 16,
    "PIZ": 32,
    "B44": 32,
    "B44A": 32,
    "DWAA": 32,
}
#: Lines read past a read's end at most (a DWAB chunk is 256 lines: memory of 256 full rows of
#: every image is too much; its chunks are then decoded by more than one read).
MAX_LOOKAHEAD = 32


class EXRInfo(NamedTuple):
    """What a capture needs of an EXR header: size, first line of the data window, channels read."""

    height: int
    width: int
    y_min: int
    names: tuple[str, ...]  # the file's channels, in the order read
    labels: tuple[str, ...]  # ("R", "G", "B") or ("Y",)
    chunk_lines: int = 16  # scanlines per chunk of its compression (CHUNK_LINES)


def _chunk_lines(compression: object) -> int:
    name = str(getattr(compression, "name", compression)).rsplit(".", 1)[-1].removesuffix("_COMPRESSION")
    return CHUNK_LINES.get(name, 16)


def read_exr_header(path: str | os.PathLike[str]) -> EXRInfo:
    """The header of an EXR file (no pixels are read)."""
    oexr = _openexr(path)
    try:
        with oexr.File(str(path), header_only=True) as f:
            header = f.header()  # a view that closing the file empties: read it here
            (x0, y0), (x1, y1) = (np.asarray(v).tolist() for v in header["dataWindow"])
            names = [c.name for c in header["channels"]]
            chunk = _chunk_lines(header.get("compression", ""))
    except Exception as e:  # the binding raises plain OSError/RuntimeError for bad files
        raise LoaderError(f"cannot read as OpenEXR ({e})", path=path, expected="an OpenEXR image") from None
    if all(c in names for c in "RGB"):
        return EXRInfo(y1 - y0 + 1, x1 - x0 + 1, y0, ("R", "G", "B"), ("R", "G", "B"), chunk)
    if len(names) == 1:
        return EXRInfo(y1 - y0 + 1, x1 - x0 + 1, y0, (names[0],), ("Y",), chunk)
    raise LoaderError(
        f"EXR channels {sorted(names)}", path=path, expected="R, G and B, or a single (luminance) channel"
    )


class EXRRowReader:
    """Scanlines of one EXR file, any range at a time, as float32 ``(n, W, C)`` (module docstring:
    the file is open only during a read, and the lines read past its end are kept)."""

    def __init__(self, path: str | os.PathLike[str], info: EXRInfo) -> None:
        self.path, self.info = Path(path), info
        self._oexr = _openexr(path)
        self._whole: np.ndarray | None = None
        self._kept: tuple[int, np.ndarray] | None = None  # (first line, lines) of the last read
        if hasattr(self._oexr, "InputFile"):
            import Imath  # shipped with the OpenEXR package, beside it

            self._float = Imath.PixelType(Imath.PixelType.FLOAT)
            self._open().close()  # an unreadable file fails here, not at the first band
        else:  # pragma: no cover - a future binding without the scanline reader
            try:
                with self._oexr.File(str(path), separate_channels=True) as f:
                    ch = f.channels()
                    self._whole = np.stack([np.asarray(ch[n].pixels, np.float32) for n in info.names], -1)
            except Exception as e:
                raise LoaderError(
                    f"cannot read as OpenEXR ({e})", path=path, expected="an OpenEXR image"
                ) from None

    def _open(self):
        try:
            return self._oexr.InputFile(str(self.path))
        except Exception as e:  # the binding raises plain exceptions
            raise LoaderError(
                f"cannot read as OpenEXR ({e})", path=self.path, expected="an OpenEXR image"
            ) from None

    def read(self, y0: int, y1: int) -> np.ndarray:
        """Rows ``y0 <= y < y1`` (0 at the top of the data window)."""
        info = self.info
        if self._whole is not None:  # pragma: no cover - see the module docstring
            return self._whole[y0:y1]
        if y1 <= y0:
            return np.empty((0, info.width, len(info.names)), dtype=np.float32)
        if self._kept is not None:
            k0, lines = self._kept
            if k0 <= y0 and y1 <= k0 + lines.shape[0]:
                return lines[y0 - k0 : y1 - k0]
        chunk = max(1, min(info.chunk_lines, MAX_LOOKAHEAD))
        end = min(info.height, max(y1, -(-y1 // chunk) * chunk))  # on to the end of y1's chunk
        out = np.empty((end - y0, info.width, len(info.names)), dtype=np.float32)
        first, last = info.y_min + y0, info.y_min + end - 1
        f = self._open()
        try:
            planes = f.channels(list(info.names), self._float, first, last)
            for c, data in enumerate(planes):
                out[..., c] = np.frombuffer(data, dtype=np.float32).reshape(end - y0, info.width)
        except Exception as e:
            raise LoaderError(
                f"cannot read scanlines {y0} to {y1 - 1} ({e})",
                path=self.path,
                expected="an intact OpenEXR image",
            ) from None
        finally:
            f.close()
        self._kept = (y0, out) if end > y1 else None
        return out[: y1 - y0]

    def close(self) -> None:
        self._kept = None


def write_exr(path: str | os.PathLike[str], image: np.ndarray) -> None:
    """Write float32 ``(H, W, 3)`` as R, G, B or ``(H, W, 1)`` as Y (ZIP, scanlines), replacing ``path``.

    Written to a temporary name beside ``path`` and renamed, so that a reader never sees half a file.
    The one whole-image EXR writer: ``brdf_fit.lighting`` writes its EXR images with it (adding its
    refusal to replace a file unasked); the maps' band writer (``brdf_fit.maps``) is another job,
    scanlines written a band at a time.
    """
    oexr = _openexr(path)
    img = np.ascontiguousarray(image, dtype=np.float32)
    p = Path(path)
    if img.ndim != 3 or img.shape[2] not in (1, 3):
        raise LoaderError(
            f"an image of shape {img.shape}", path=p, expected="(H, W, 3) or (H, W, 1) float pixels"
        )
    tmp = p.with_name(f".{p.name}.tmp.exr")
    channels = {"RGB": img} if img.shape[2] == 3 else {"Y": np.ascontiguousarray(img[..., 0])}
    header = {"compression": oexr.ZIP_COMPRESSION, "type": oexr.scanlineimage}
    try:
        with oexr.File(header, channels) as f:
            f.write(str(tmp))
        os.replace(tmp, p)
    except OSError as e:
        raise LoaderError(f"cannot write ({e.strerror or e})", path=p, expected="a writable folder") from None
    finally:
        tmp.unlink(missing_ok=True)
