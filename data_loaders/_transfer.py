"""How the integer codes of a PNG map to linear values: the transfer function its colour chunks give.

A PNG says how its samples encode light with, from the highest precedence down (W3C PNG Third
Edition, section 11.3.3 "Colour space information" and its precedence of the chunks):

- ``cICP`` (new in the Third Edition): ITU-T H.273 code points; transfer characteristics 8
  (linear) and 13 (the sRGB function) are decoded, others (PQ, HLG, BT.709 ...) are an error;
- ``iCCP`` (section 11.3.3.3): an ICC profile, whose tone curves (``rTRC``, ``gTRC``, ``bTRC``,
  or ``kTRC`` for grey; ICC.1:2022 clause 10, ``curveType`` and ``parametricCurveType``) are
  applied per channel; a profile without them is an error;
- ``sRGB`` (section 11.3.3.5): the sRGB function of IEC 61966-2-1;
- ``gAMA`` (section 11.3.3.2): ``sample = linear ** gamma`` with ``gamma = value / 100000``,
  so ``linear = sample ** (100000 / value)``; 100000 is linear.

Without any of them, a 16-bit PNG is read as linear and an 8-bit PNG as sRGB (what cameras and
image editors write at each depth). Colour primaries (cHRM, the profile's matrix) are not
converted: a capture's channels are taken as the camera's.

References
----------
- W3C 2025. *Portable Network Graphics (PNG) Specification (Third Edition)*, section 11.3.3.
- ITU-T 2021. Recommendation H.273, "Coding-independent code points for video signal type
  identification", table 3 (transfer characteristics).
- International Color Consortium 2022. ICC.1:2022 (profile version 4.4), clause 7 (header and
  tag table) and clause 10 (``curveType``, ``parametricCurveType``).
- IEC 61966-2-1:1999, section 5.2.
"""

from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

import numpy as np

from ._srgb import srgb_to_linear

__all__ = ["Transfer", "png_transfer"]

#: H.273 transfer characteristics this reader decodes.
_CICP = {8: "linear", 13: "srgb"}


class Transfer(NamedTuple):
    """Codes -> linear values in [0, 1], and what said so.

    ``kind`` is ``"linear"``, ``"srgb"``, ``"gamma"`` (``linear = v ** exponent``) or ``"icc"``
    (``curves``: per channel, ``("curv", table)`` or ``("para", type, params)`` of ICC.1).
    """

    kind: str
    source: str  # e.g. "no colour chunk", "an sRGB chunk", "gAMA 45455"
    exponent: float = 1.0
    curves: tuple = ()

    @property
    def linear(self) -> bool:
        return self.kind == "linear"

    def describe(self) -> str:
        """How the codes are decoded: ``"as linear"``, ``"as sRGB"``, ``"as v ** 2.2"``, ..."""
        if self.kind == "linear":
            return "as linear"
        if self.kind == "srgb":
            return "as sRGB"
        if self.kind == "gamma":
            return f"as v ** {self.exponent:.5g}"
        return "with the tone curves of its ICC profile"

    def table(self, depth: int, channels: int) -> np.ndarray:
        """Linear value of each code, ``(channels, 2 ** depth)`` float64."""
        v = np.arange(2**depth) / (2**depth - 1)
        if self.kind == "icc":
            curves = self.curves if len(self.curves) == channels else self.curves[:1] * channels
            return np.stack([_icc_curve(c, v) for c in curves])
        if self.kind == "srgb":
            lin = srgb_to_linear(v)
        elif self.kind == "gamma":
            lin = v**self.exponent
        else:
            lin = v
        return np.broadcast_to(lin, (channels, v.size))


def png_transfer(chunks: dict[bytes, bytes], depth: int, grey: bool) -> Transfer:
    """The transfer function of a PNG from its colour chunks (module docstring).

    ``chunks`` maps the chunk types ``cICP``, ``iCCP``, ``sRGB`` and ``gAMA`` found before the
    image data to their bodies. Raises ValueError saying what is not decoded.
    """
    if b"cICP" in chunks:
        body = chunks[b"cICP"]
        if len(body) != 4:
            raise ValueError(f"cICP chunk of {len(body)} bytes; expected 4")
        _, tc, matrix, full = body
        if tc not in _CICP or matrix != 0 or full != 1:
            raise ValueError(
                f"cICP transfer characteristics {tc}, matrix {matrix}, full range {full} are not decoded; "
                "expected transfer 8 (linear) or 13 (sRGB), matrix 0 (RGB), full range 1"
            )
        return Transfer(_CICP[tc], f"a cICP chunk (transfer {tc})")
    if b"iCCP" in chunks:
        return _icc_transfer(chunks[b"iCCP"], grey)
    if b"sRGB" in chunks:
        return Transfer("srgb", "an sRGB chunk")
    if b"gAMA" in chunks:
        body = chunks[b"gAMA"]
        if len(body) != 4 or struct.unpack(">I", body)[0] == 0:
            raise ValueError(f"gAMA chunk {body.hex()}; expected 4 bytes, a gamma above 0 (times 100000)")
        (value,) = struct.unpack(">I", body)
        if value == 100000:
            return Transfer("linear", "gAMA 100000 (1.0)")
        return Transfer("gamma", f"gAMA {value}", exponent=100000 / value)
    if depth == 16:
        return Transfer("linear", "no colour chunk (16-bit: linear)")
    return Transfer("srgb", "no colour chunk (8-bit: sRGB)")


def _icc_transfer(body: bytes, grey: bool) -> Transfer:
    """An iCCP chunk: profile name, 0, compression method 0, the zlib-compressed profile."""
    end = body.find(b"\x00")
    name = body[: max(end, 0)].decode("latin-1")
    if end < 1 or end + 1 >= len(body) or body[end + 1] != 0:
        raise ValueError("iCCP chunk without a profile name and compression method 0")
    try:
        profile = zlib.decompress(body[end + 2 :])
    except zlib.error as e:
        raise ValueError(f"iCCP profile {name!r}: corrupt compressed data ({e})") from None
    try:
        curves = _icc_curves(profile, grey)
    except (struct.error, IndexError):
        raise ValueError(f"iCCP profile {name!r} is truncated or corrupt") from None
    if curves is None:
        tags = "kTRC" if grey else "rTRC, gTRC and bTRC"
        raise ValueError(
            f"iCCP profile {name!r} has no {tags} tone curves (a LUT-based profile is not decoded)"
        )
    source = f"an iCCP chunk (profile {name!r})"
    icc = Transfer("icc", source, curves=curves)
    if np.allclose(icc.table(8, len(curves)), np.arange(256) / 255.0, rtol=0, atol=1e-6):
        return Transfer("linear", source)  # identity curves: said as linear in messages
    return icc


def _icc_curves(profile: bytes, grey: bool) -> tuple | None:
    """The tone curves of an ICC profile, ``None`` where it has none (ICC.1 clauses 7 and 10)."""
    (count,) = struct.unpack_from(">I", profile, 128)
    tags = {}
    for i in range(count):
        sig, offset, size = struct.unpack_from(">4sII", profile, 132 + 12 * i)
        tags[sig] = profile[offset : offset + size]
    names = (b"kTRC",) if grey else (b"rTRC", b"gTRC", b"bTRC")
    if not all(n in tags for n in names):
        return None
    return tuple(_icc_curve_data(tags[n]) for n in names)


def _icc_curve_data(data: bytes) -> tuple:
    kind = data[:4]
    if kind == b"curv":
        (n,) = struct.unpack_from(">I", data, 8)
        values = struct.unpack_from(f">{n}H", data, 12)
        if n == 1:
            return ("curv", (values[0] / 256.0,))  # u8Fixed8Number: a gamma
        return ("curv", tuple(v / 65535.0 for v in values))
    if kind == b"para":
        (ftype,) = struct.unpack_from(">H", data, 8)
        n = {0: 1, 1: 3, 2: 4, 3: 5, 4: 7}.get(ftype)
        if n is None:
            raise ValueError(f"ICC parametric curve of function type {ftype}; expected 0 to 4")
        params = tuple(p / 65536.0 for p in struct.unpack_from(f">{n}i", data, 12))  # s15Fixed16Number
        if ftype in (1, 2) and params[1] == 0:
            raise ValueError(f"ICC parametric curve of type {ftype} with a = 0; expected a != 0")
        return ("para", ftype, params)
    raise ValueError(f"ICC tone curve of type {kind!r}; expected 'curv' or 'para'")


def _icc_curve(curve: tuple, x: np.ndarray) -> np.ndarray:
    """An ICC tone curve at device values ``x`` in [0, 1] (ICC.1 clause 10)."""
    if curve[0] == "curv":
        table = curve[1]
        if not table:
            return x
        if len(table) == 1:
            return x ** table[0]
        return np.interp(x, np.linspace(0.0, 1.0, len(table)), table)
    ftype, p = curve[1], curve[2]
    if ftype == 0:
        return x ** p[0]
    g, a, b = p[:3]
    # the power's base is clamped at 0 so that the branch np.where drops stays finite
    power = np.maximum(a * x + b, 0.0) ** g
    if ftype == 1:  # (a x + b) ** g from x = -b / a, 0 below
        return np.where(x >= -b / a, power, 0.0)
    if ftype == 2:  # (a x + b) ** g + c from x = -b / a, c below
        return np.where(x >= -b / a, power + p[3], p[3])
    if ftype == 3:  # (a x + b) ** g from x = d, c x below
        return np.where(x >= p[4], power, p[3] * x)
    c, d, e, f = p[3:7]  # type 4: (a x + b) ** g + e from x = d, c x + f below
    return np.where(x >= d, power + e, c * x + f)
