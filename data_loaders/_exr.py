"""OpenEXR images for captures: the header alone, a range of scanlines, and a float32 writer.

Through the ``OpenEXR`` package (>= 3.2; ``pip install 'brdf-fit[envmap]'``), imported when an EXR
file is first touched. Its ``OpenEXR.File(path, header_only=True)`` reads the header without the
pixels. For pixels, ``File`` reads the whole image, so a range of scanlines is read with the
binding's ``InputFile(path).channel(name, FLOAT, y_first, y_last)`` (both ends inclusive, in the
data window's coordinates), which decodes only the chunks that hold those lines; the binding
marks that class deprecated, and where it is gone the whole image is read and sliced (correct,
but no longer in memory of the order of the band). Half and uint channels come back as float32.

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


class EXRInfo(NamedTuple):
    """What a capture needs of an EXR header: size, first line of the data window, channels read."""

    height: int
    width: int
    y_min: int
    names: tuple[str, ...]  # the file's channels, in the order read
    labels: tuple[str, ...]  # ("R", "G", "B") or ("Y",)


def read_exr_header(path: str | os.PathLike[str]) -> EXRInfo:
    """The header of an EXR file (no pixels are read)."""
    oexr = _openexr(path)
    try:
        with oexr.File(str(path), header_only=True) as f:
            header = f.header()  # a view that closing the file empties: read it here
            (x0, y0), (x1, y1) = (np.asarray(v).tolist() for v in header["dataWindow"])
            names = [c.name for c in header["channels"]]
    except Exception as e:  # the binding raises plain OSError/RuntimeError for bad files
        raise LoaderError(f"cannot read as OpenEXR ({e})", path=path, expected="an OpenEXR image") from None
    if all(c in names for c in "RGB"):
        return EXRInfo(y1 - y0 + 1, x1 - x0 + 1, y0, ("R", "G", "B"), ("R", "G", "B"))
    if len(names) == 1:
        return EXRInfo(y1 - y0 + 1, x1 - x0 + 1, y0, (names[0],), ("Y",))
    raise LoaderError(
        f"EXR channels {sorted(names)}", path=path, expected="R, G and B, or a single (luminance) channel"
    )


class EXRRowReader:
    """Scanlines of one EXR file, any range at a time, as float32 ``(n, W, C)``; keeps the file open."""

    def __init__(self, path: str | os.PathLike[str], info: EXRInfo) -> None:
        self.path, self.info = Path(path), info
        oexr = _openexr(path)
        self._whole: np.ndarray | None = None
        try:
            if hasattr(oexr, "InputFile"):
                import Imath  # shipped with the OpenEXR package, beside it

                self._float = Imath.PixelType(Imath.PixelType.FLOAT)
                self._file = oexr.InputFile(str(path))
            else:  # pragma: no cover - a future binding without the scanline reader
                self._file = None
                with oexr.File(str(path), separate_channels=True) as f:
                    ch = f.channels()
                    self._whole = np.stack([np.asarray(ch[n].pixels, np.float32) for n in info.names], -1)
        except LoaderError:
            raise
        except Exception as e:
            raise LoaderError(
                f"cannot read as OpenEXR ({e})", path=path, expected="an OpenEXR image"
            ) from None

    def read(self, y0: int, y1: int) -> np.ndarray:
        """Rows ``y0 <= y < y1`` (0 at the top of the data window)."""
        info = self.info
        if self._whole is not None:  # pragma: no cover - see the module docstring
            return self._whole[y0:y1]
        out = np.empty((y1 - y0, info.width, len(info.names)), dtype=np.float32)
        if y1 <= y0:
            return out
        first, last = info.y_min + y0, info.y_min + y1 - 1
        try:
            planes = self._file.channels(list(info.names), self._float, first, last)
            for c, data in enumerate(planes):
                out[..., c] = np.frombuffer(data, dtype=np.float32).reshape(y1 - y0, info.width)
        except Exception as e:
            raise LoaderError(
                f"cannot read scanlines {y0} to {y1 - 1} ({e})",
                path=self.path,
                expected="an intact OpenEXR image",
            ) from None
        return out

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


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
