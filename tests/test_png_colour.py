"""PNG colour chunks in captures: cICP, iCCP, sRGB and gAMA decide how the codes are decoded.

The PNGs are written by the reference encoder of tests/references.py with the chunks built here
from the W3C PNG specification (Third Edition, section 11.3.3) and ICC profiles built here from
ICC.1:2022 (header, tag table, ``curv`` and ``para`` tone curves); the expected values come from
the transfer functions written out below (IEC 61966-2-1 for sRGB), not from the reader.
"""

from __future__ import annotations

import re
import struct
import warnings
import zlib

import numpy as np
import pytest
from references import filtered_png

from data_loaders import LoaderError, read_capture

K = 5  # images: the fewest a capture has


def _srgb_decode(v):
    v = np.asarray(v, dtype=float)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _codes(depth: int) -> np.ndarray:
    """Every code in each channel at 8 bits (16 x 16 RGB pixels); a spread of codes with both ends
    at 16 bits (4 x 16)."""
    flat = np.arange(768) % 256 if depth == 8 else np.linspace(0, 65535, 192).round()
    return flat.astype(np.uint8 if depth == 8 else np.uint16).reshape(-1, 16, 3)


def _gama(gamma: float) -> tuple[bytes, bytes]:
    return b"gAMA", struct.pack(">I", round(gamma * 100000))


SRGB = (b"sRGB", b"\x00")


def _icc(curves: dict[bytes, bytes], name: bytes = b"test profile") -> tuple[bytes, bytes]:
    """An iCCP chunk of a profile with the given tags (ICC.1:2022 sections 7.2, 7.3)."""
    table_end = 128 + 4 + 12 * len(curves)
    table, data = b"", b""
    for sig, body in curves.items():
        table += sig + struct.pack(">II", table_end + len(data), len(body))
        data += body + b"\0" * (-len(body) % 4)
    header = bytearray(128)
    header[16:20], header[20:24], header[36:40] = b"RGB ", b"XYZ ", b"acsp"
    profile = bytes(header) + struct.pack(">I", len(curves)) + table + data
    profile = struct.pack(">I", len(profile)) + profile[4:]
    return b"iCCP", name + b"\x00\x00" + zlib.compress(profile)


def _curv(values: list[int]) -> bytes:
    return b"curv\0\0\0\0" + struct.pack(f">I{len(values)}H", len(values), *values)


def _para(ftype: int, params: list[float]) -> bytes:
    return b"para\0\0\0\0" + struct.pack(f">H2x{len(params)}i", ftype, *(round(p * 65536) for p in params))


def _rgb(curve: bytes) -> dict[bytes, bytes]:
    return {b"rTRC": curve, b"gTRC": curve, b"bTRC": curve}


def _capture(folder, codes: np.ndarray, chunks) -> None:
    """K images of ``codes`` lit and seen along the normal: BRDF value = pixel value."""
    folder.mkdir()
    rows = ["image,light_theta,light_phi,view_theta,view_phi"]
    for k in range(K):
        (folder / f"{k}.png").write_bytes(filtered_png(codes, [4, 1], chunks=chunks))
        rows.append(f"{k}.png,0,0,0,0")
    (folder / "captures.csv").write_text("\n".join(rows) + "\n")


def _read(folder):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cap = read_capture(folder)
    values, valid = cap.read_rows(0, cap.height)
    return values[:, :, 0], valid[:, :, 0], [str(w.message) for w in caught], cap


DECODE = {
    "linear": lambda v: v,
    "srgb": _srgb_decode,
    "gamma 2.2": lambda v: v ** (1 / 0.45455),  # gAMA 45455: sample = linear ** 0.45455
    "gamma 1/1.8": lambda v: v ** (1 / 1.8),  # a gAMA above 1 (180000)
}

CASES = [
    # depth, chunks, expected decoding, whether it warns
    (16, [], "linear", False),
    (16, [_gama(1.0)], "linear", False),
    (16, [SRGB], "srgb", True),
    (16, [_gama(0.45455)], "gamma 2.2", True),
    (16, [_gama(1.8)], "gamma 1/1.8", True),
    (16, [_gama(1.0), SRGB], "srgb", True),  # sRGB outranks gAMA
    (16, [(b"cICP", bytes([1, 8, 0, 1])), SRGB], "linear", False),  # cICP outranks all: linear
    (16, [(b"cICP", bytes([1, 13, 0, 1]))], "srgb", True),
    (8, [], "srgb", True),
    (8, [SRGB, _gama(0.45455)], "srgb", True),
    (8, [_gama(0.45455)], "gamma 2.2", True),
    (8, [_gama(1.0)], "linear", True),  # linear 8-bit: decoded linearly, with the 8-bit warning
]


@pytest.mark.parametrize(("depth", "chunks", "decoding", "warns"), CASES)
def test_colour_chunks_choose_the_transfer_function(tmp_path, depth, chunks, decoding, warns):
    codes = _codes(depth)
    _capture(tmp_path / "c", codes, chunks)
    values, valid, messages, _ = _read(tmp_path / "c")
    top = 2**depth - 1
    expected = DECODE[decoding](codes / top)
    saturated = codes == top
    np.testing.assert_array_equal(valid, ~saturated)
    np.testing.assert_allclose(values[valid], expected[valid], rtol=1e-12, atol=1e-15)
    assert len(messages) == int(warns), messages
    if warns and depth == 16:
        assert re.search(
            r"5 of 5 images are 16-bit PNG \(0\.png \.\.\.\) with .*, not as linear values", messages[0]
        )
    if depth == 8:
        quantise = "8 linear bits" if decoding == "linear" else "8 bits quantise the values to about 2 %"
        assert quantise in messages[0]


def test_the_summary_says_how_each_kind_is_decoded(tmp_path):
    _capture(tmp_path / "c", _codes(16), [_gama(0.45455)])
    assert "5 16-bit PNG (v ** 2.2)" in _read(tmp_path / "c")[3].summary()


def test_warning_names_the_chunk(tmp_path):
    _capture(tmp_path / "c", _codes(16), [SRGB])
    (message,) = _read(tmp_path / "c")[2]
    assert "16-bit PNG (0.png ...) with an sRGB chunk, decoded as sRGB, not as linear values" in message


# --- ICC profiles --------------------------------------------------------------------------

SRGB_PARA = [2.4, 1 / 1.055, 0.055 / 1.055, 1 / 12.92, 0.04045]  # IEC 61966-2-1 as a type 3 curve


@pytest.mark.parametrize(
    ("tags", "expected", "atol"),
    [
        (_rgb(_para(3, SRGB_PARA)), _srgb_decode, 5e-5),  # s15Fixed16 parameters: 1.5e-5 apart
        (_rgb(_curv([461])), lambda v: v ** (461 / 256), 1e-12),  # a gamma as u8Fixed8 (1.80)
        (_rgb(_para(0, [2.2])), lambda v: v ** (round(2.2 * 65536) / 65536), 1e-12),
        (_rgb(_curv([0, 16384, 65535])), lambda v: np.where(v < 0.5, v * 0.5, 0.25 + (v - 0.5) * 1.5), 1e-5),
        (
            {b"rTRC": _curv([]), b"gTRC": _curv([512]), b"bTRC": _para(0, [3.0])},  # one per channel
            lambda v: np.stack([v[..., 0], v[..., 1] ** 2, v[..., 2] ** 3], axis=-1),
            1e-12,
        ),
    ],
)
def test_icc_profile_tone_curves_are_applied(tmp_path, tags, expected, atol):
    codes = _codes(16)
    _capture(tmp_path / "c", codes, [_icc(tags), SRGB])  # the profile outranks the sRGB chunk
    values, valid, messages, _ = _read(tmp_path / "c")
    v = codes / 65535
    np.testing.assert_allclose(values[valid], expected(v)[valid], rtol=0, atol=atol)
    assert "with an iCCP chunk (profile 'test profile'), decoded with the tone curves" in messages[0]


def test_icc_profile_of_identity_curves_is_linear_and_says_nothing(tmp_path):
    codes = _codes(16)
    _capture(tmp_path / "c", codes, [_icc(_rgb(_curv([])))])
    values, valid, messages, _ = _read(tmp_path / "c")
    np.testing.assert_array_equal(values[valid], (codes / 65535)[valid])
    assert messages == []


@pytest.mark.parametrize(
    ("chunks", "pattern"),
    [
        (
            [_icc({b"A2B0": b"mft2" + bytes(40)})],
            r"iCCP profile 'test profile' has no rTRC, gTRC and bTRC tone curves",
        ),
        ([_icc(_rgb(b"sf32" + bytes(8)))], r"ICC tone curve of type b'sf32'; expected 'curv' or 'para'"),
        ([_icc(_rgb(_para(5, [1.0])))], r"ICC parametric curve of function type 5; expected 0 to 4"),
        ([(b"iCCP", b"x\x00\x00not zlib")], r"iCCP profile 'x': corrupt compressed data"),
        (
            [(b"cICP", bytes([9, 16, 0, 1]))],
            r"cICP transfer characteristics 16, matrix 0, full range 1 are not decoded",
        ),
        ([(b"gAMA", bytes(4))], r"gAMA chunk 00000000; expected 4 bytes, a gamma above 0"),
    ],
)
def test_colour_chunks_that_are_not_decoded_are_errors_naming_the_file(tmp_path, chunks, pattern):
    _capture(tmp_path / "c", _codes(16), chunks)
    with pytest.raises(LoaderError, match=re.escape(str(tmp_path / "c" / "0.png")) + ": " + pattern):
        read_capture(tmp_path / "c")
