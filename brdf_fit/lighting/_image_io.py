"""Reading and writing HDR images: Radiance ``.hdr`` (RGBE), OpenEXR, and tone-mapped PNG previews.

- Radiance RGBE (Ward 1991): header ``#?RADIANCE`` / ``#?RGBE``, ``FORMAT=32-bit_rle_rgbe``, a blank
  line, the resolution line ``-Y H +X W`` (or ``+Y H +X W``, stored bottom-up); scanlines flat or
  in the "new" run-length encoding. A pixel ``(r, g, b, e)`` decodes to ``(c + 0.5) 2^(e - 136)``
  (``e = 0``: black). ``EXPOSURE=`` lines divide the stored values back out. Written here with
  run-length-encoded scanlines (literal runs), readable by every RGBE reader.
- OpenEXR through the maintained ``OpenEXR`` package (``pip install OpenEXR``, >= 3.2), imported
  only when an EXR file is read or written; float32 RGB (or a single ``Y`` channel).
- PNG previews: exposure, Reinhard ``x / (1 + x)``, sRGB transfer function, 8 bit.

References
----------
- Ward, G. 1991. "Real Pixels". Graphics Gems II, 80-83; Radiance file format notes (``rgbe.c``).
- Reinhard, E. et al. 2002. "Photographic Tone Reproduction for Digital Images". SIGGRAPH.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from brdf_fit._errors import BRDFFitError
from brdf_fit._optional import require
from brdf_fit.io import atomic_write_bytes, atomic_writer, encode_png, read_input_bytes, require_file
from brdf_fit.lighting._layout import cube_to_strip, equirect_to_cube, strip_to_cube

__all__ = [
    "decode_hdr",
    "encode_hdr",
    "exr_available",
    "load_environment",
    "read_exr",
    "read_hdr",
    "read_image",
    "tonemap_preview",
    "write_cube",
    "write_exr",
    "write_hdr",
    "write_image",
    "write_preview_png",
]

_RES = re.compile(rb"^([-+])Y\s+(\d+)\s+([-+])X\s+(\d+)\s*$")


def decode_hdr(data: bytes, name: str = "<hdr>") -> np.ndarray:
    """Decode Radiance RGBE bytes to float32 ``(H, W, 3)``, top row first."""
    if not (data.startswith(b"#?RADIANCE") or data.startswith(b"#?RGBE")):
        raise BRDFFitError(f"{name}: not a Radiance .hdr file (expected '#?RADIANCE' on the first line)")
    pos, exposure = 0, 1.0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise BRDFFitError(f"{name}: header without the blank line that ends it")
        line = data[pos:end].strip()
        pos = end + 1
        if not line:
            break
        if line.startswith(b"FORMAT=") and line != b"FORMAT=32-bit_rle_rgbe":
            raise BRDFFitError(
                f"{name}: pixel format {line[7:].decode('latin-1')!r}, only 32-bit_rle_rgbe is read"
            )
        if line.startswith(b"EXPOSURE="):
            try:
                exposure *= float(line[9:])
            except ValueError:
                raise BRDFFitError(f"{name}: bad header line {line.decode('latin-1')!r}") from None
    end = data.find(b"\n", pos)
    m = _RES.match(data[pos : end if end >= 0 else len(data)])
    if not m:
        raise BRDFFitError(
            f"{name}: unsupported resolution line {data[pos:end][:40]!r}; expected '-Y H +X W' or '+Y H +X W'"
        )
    flip_y, height, flip_x, width = m.group(1) == b"+", int(m.group(2)), m.group(3) == b"-", int(m.group(4))
    buf = np.frombuffer(data, dtype=np.uint8, offset=end + 1)
    if height < 1 or width < 1:
        raise BRDFFitError(f"{name}: the header says {width} x {height} pixels; expected at least 1 x 1")
    # Before allocating what the header claims: the fewest bytes those pixels can take (run-length
    # scanlines: a 4-byte header, then 2 bytes per run of at most 127 per channel; flat: 4 a pixel).
    fewest = height * (4 + 8 * -(-width // 127)) if 8 <= width < 32768 else height * width * 4
    if buf.size < fewest:
        raise BRDFFitError(
            f"{name}: truncated: the header says {width} x {height} pixels, which take at least {fewest} "
            f"bytes, and the file has {buf.size} after the header"
        )
    rgbe = np.empty((height, width, 4), dtype=np.uint8)
    p = 0
    for y in range(height):
        rle = (
            8 <= width < 32768 and p + 4 <= buf.size and buf[p] == 2 and buf[p + 1] == 2 and buf[p + 2] < 128
        )
        if not rle:
            n = width * 4
            if p + n > buf.size:
                raise BRDFFitError(f"{name}: truncated pixel data at scanline {y}")
            rgbe[y] = buf[p : p + n].reshape(width, 4)
            p += n
            continue
        if (int(buf[p + 2]) << 8 | int(buf[p + 3])) != width:
            raise BRDFFitError(f"{name}: scanline {y} has a wrong run-length width")
        p += 4
        for ch in range(4):
            x = 0
            while x < width:
                if p >= buf.size:
                    raise BRDFFitError(f"{name}: truncated pixel data at scanline {y}")
                count = int(buf[p])
                p += 1
                if count > 128:
                    count -= 128
                    if x + count > width:
                        raise BRDFFitError(f"{name}: run overflows scanline {y}")
                    rgbe[y, x : x + count, ch] = buf[p]
                    p += 1
                else:
                    if count == 0 or x + count > width or p + count > buf.size:
                        raise BRDFFitError(f"{name}: bad run-length data in scanline {y}")
                    rgbe[y, x : x + count, ch] = buf[p : p + count]
                    p += count
                x += count
    e = rgbe[..., 3].astype(np.int32)
    scale = np.where(e > 0, np.ldexp(1.0, e - 136), 0.0)
    img = ((rgbe[..., :3].astype(np.float64) + 0.5) * scale[..., None] / exposure).astype(np.float32)
    if flip_y:
        img = img[::-1]
    if flip_x:
        img = img[:, ::-1]
    return np.ascontiguousarray(img)


def encode_hdr(image: np.ndarray) -> bytes:
    """Encode a float ``(H, W, 3)`` (or ``(H, W, 1)``, repeated) image as Radiance RGBE bytes."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3 and img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise BRDFFitError(f"encode_hdr: expected an (H, W, 3) image, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise BRDFFitError("encode_hdr: the image has non-finite values")
    img = np.maximum(img, 0.0)  # RGBE has no sign: negative radiance is not representable
    h, w, _ = img.shape
    v = img.max(axis=2)
    mant, expo = np.frexp(v)
    ok = v >= 1e-38
    scale = np.where(ok, mant * 256.0 / np.where(ok, v, 1.0), 0.0)
    rgbe = np.zeros((h, w, 4), dtype=np.uint8)
    rgbe[..., :3] = np.clip(np.floor(img * scale[..., None]), 0, 255).astype(np.uint8)
    rgbe[..., 3] = np.where(ok, expo + 128, 0).astype(np.uint8)
    head = f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode("ascii")
    if not 8 <= w < 32768:
        return head + rgbe.tobytes()
    starts = np.arange(0, w, 128)
    counts = np.minimum(128, w - starts).astype(np.uint8)
    parts = [head]
    for y in range(h):
        parts.append(bytes([2, 2, w >> 8, w & 0xFF]))
        for ch in range(4):
            row = rgbe[y, :, ch]
            for s0, n in zip(starts, counts, strict=True):  # literal runs of <= 128 bytes
                parts.append(bytes([n]) + row[s0 : s0 + n].tobytes())
    return b"".join(parts)


def read_hdr(path: str | os.PathLike) -> np.ndarray:
    return decode_hdr(read_input_bytes(path, "a Radiance .hdr image"), str(path))


def write_hdr(path: str | os.PathLike, image: np.ndarray, *, force: bool = False) -> Path:
    return atomic_write_bytes(path, encode_hdr(image), force=force)


def exr_available() -> bool:
    """Whether the ``OpenEXR`` package can be imported."""
    try:
        import OpenEXR  # noqa: F401
    except ImportError:
        return False
    return True


def _openexr(path):
    return require("OpenEXR", f"{path}: reading or writing OpenEXR")


def read_exr(path: str | os.PathLike) -> np.ndarray:
    """Read an OpenEXR image as float32 ``(H, W, C)``: RGB, or its single channel."""
    path = Path(path)
    require_file(path, "an OpenEXR image")  # the binding's own errors for these say less
    oexr = _openexr(path)
    try:
        with oexr.File(str(path), separate_channels=True) as f:
            ch = {k: np.asarray(v.pixels, dtype=np.float32) for k, v in f.channels().items()}
    except Exception as e:  # the binding raises plain exceptions for corrupt files
        raise BRDFFitError(f"{path}: cannot read as OpenEXR ({e})") from None
    if all(k in ch for k in "RGB"):
        return np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
    if len(ch) == 1:
        return next(iter(ch.values()))[..., None]
    raise BRDFFitError(f"{path}: expected R, G, B channels or a single channel, found {sorted(ch)}")


def write_exr(path: str | os.PathLike, image: np.ndarray, *, force: bool = False) -> Path:
    """Write float32 ``(H, W, 3)`` as RGB or ``(H, W, 1)`` as ``Y`` (ZIP compression), atomically.

    The file is :func:`data_loaders._exr.write_exr`'s (the writer of synthetic captures), written
    to :func:`brdf_fit.io.atomic_writer`'s temporary name, which refuses an existing ``path``
    without ``force``; its :class:`~data_loaders.LoaderError` becomes a :class:`BRDFFitError`.
    """
    from data_loaders._exr import write_exr as _write_exr
    from data_loaders.errors import LoaderError

    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] not in (1, 3):
        raise BRDFFitError(f"write_exr: expected an (H, W, 1 or 3) image, got shape {img.shape}")
    _openexr(path)  # brdf_fit's message for the missing extra, before any file is made
    with atomic_writer(path, force=force) as tmp:
        try:
            _write_exr(tmp, img)
        except LoaderError as e:
            raise BRDFFitError(str(e)) from None
    return Path(path)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read ``.hdr``/``.pic`` or ``.exr`` by extension: float32 ``(H, W, C)``."""
    suffix = Path(path).suffix.lower()
    if suffix in (".hdr", ".pic", ".rgbe"):
        return read_hdr(path)
    if suffix == ".exr":
        return read_exr(path)
    if Path(path).is_dir():  # a folder (which rarely has a suffix) says so
        raise BRDFFitError(f"{path}: is a directory (expected an .hdr or .exr image)")
    raise BRDFFitError(f"{path}: unknown HDR image type {suffix!r}; expected .hdr or .exr")


def write_image(path: str | os.PathLike, image: np.ndarray, *, force: bool = False) -> Path:
    """Write ``.hdr`` or ``.exr`` by extension."""
    suffix = Path(path).suffix.lower()
    if suffix == ".hdr":
        return write_hdr(path, image, force=force)
    if suffix == ".exr":
        return write_exr(path, image, force=force)
    raise BRDFFitError(f"{path}: cannot write {suffix!r}; expected .hdr or .exr")


def tonemap_preview(image: np.ndarray, exposure: float | None = None) -> np.ndarray:
    """8-bit sRGB preview of linear radiance: ``x -> x / (1 + x)`` after scaling the median to 0.5."""
    img = np.asarray(image, dtype=np.float64)
    if exposure is None:
        med = float(np.median(img[img > 0])) if np.any(img > 0) else 1.0
        exposure = 0.5 / med
    x = img * exposure
    x = x / (1.0 + x)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


def write_preview_png(
    path: str | os.PathLike, image: np.ndarray, *, exposure: float | None = None, force: bool = False
) -> Path:
    """Write :func:`tonemap_preview` of an ``(H, W, C)`` image as PNG."""
    return atomic_write_bytes(path, encode_png(tonemap_preview(image, exposure)), force=force)


def _pow2_at_most(n: int) -> int:
    return 1 << max(int(n).bit_length() - 1, 0)


def load_environment(path: str | os.PathLike, size: int | None = None) -> np.ndarray:
    """Read an environment as a cube map ``(6, N, N, 3)`` float32.

    Accepts an equirectangular image (W = 2 H, converted with :func:`.layout.equirect_to_cube`) or a
    horizontal cube strip (W = 6 H, faces ``+X -X +Y -Y +Z -Z``), as ``.hdr`` or ``.exr``. ``size``
    (a power of two) resamples to that face size; the default is the largest power of two <= W/4 for
    equirectangular input and the strip's own size otherwise. Negative values are clipped to 0.
    """
    img = read_image(path)
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    bad = ~np.isfinite(img)
    if bad.any():
        raise BRDFFitError(f"{path}: {int(bad.sum())} non-finite values (NaN/inf) in the environment map")
    if (img < 0).any():
        warnings.warn(f"{path}: {int((img < 0).sum())} negative values clipped to 0", stacklevel=2)
        img = np.maximum(img, 0.0)
    h, w = img.shape[:2]
    if size is not None and (size < 1 or size & (size - 1)):
        raise BRDFFitError(f"environment face size must be a power of two, got {size}")
    if w == 2 * h:
        return equirect_to_cube(img, size or _pow2_at_most(w // 4)).astype(np.float32)
    if w == 6 * h:
        faces = strip_to_cube(img)
        if size is None or size == h:
            if h & (h - 1):
                raise BRDFFitError(
                    f"{path}: cube strip faces of {h} px; give a power-of-two size to resample"
                )
            return faces.astype(np.float32)
        from brdf_fit.lighting._layout import cube_to_equirect

        return equirect_to_cube(cube_to_equirect(faces, 2 * max(h, size)), size).astype(np.float32)
    raise BRDFFitError(
        f"{path}: image of {w} x {h} pixels is neither equirectangular (width = 2 x height) nor a "
        "horizontal cube strip (width = 6 x height, faces +X -X +Y -Y +Z -Z)"
    )


def write_cube(path: str | os.PathLike, faces: np.ndarray, *, force: bool = False) -> Path:
    """Write a cube map ``(6, N, N, C)`` as one strip image (:func:`.layout.cube_to_strip`)."""
    return write_image(path, cube_to_strip(faces), force=force)
