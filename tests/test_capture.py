"""Captures of a texture (data_loaders.capture): the folder format, its reader and writer, and the
streaming PNG decoder under them.

References are independent of the code under test: the sRGB formulas and the spherical-to-
Cartesian conversion are written out here, PNGs are filtered here byte by byte (or written by
Pillow), and BRDF values are computed by hand from pixel, exposure, intensity and cos theta_i.
"""

from __future__ import annotations

import io
import math
import re
import struct
import subprocess
import sys
import tracemalloc
import warnings
import zlib

import numpy as np
import pytest
from references import filtered_png

import data_loaders
from data_loaders import LoaderError, read_capture, write_capture
from data_loaders.png import decode_png, encode_png, iter_chunks
from data_loaders.png_stream import PNGRowReader

K = 7  # images of the synthetic captures
H, W = 6, 8  # texels


def _srgb_encode(x):
    """IEC 61966-2-1 encoding, written out (the reference for the 8-bit images)."""
    x = np.asarray(x, dtype=float)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.abs(x) ** (1 / 2.4) - 0.055)


def _srgb_decode(c):
    c = np.asarray(c, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((np.abs(c) + 0.055) / 1.055) ** 2.4)


def _angles():
    theta_i = np.linspace(10.0, 70.0, K)
    phi_i = np.linspace(0.0, 300.0, K)
    theta_o = np.linspace(0.0, 45.0, K)
    phi_o = np.linspace(30.0, 200.0, K)
    return theta_i, phi_i, theta_o, phi_o


def _vec(theta_deg, phi_deg):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)


def _geometry():
    theta_i, phi_i, theta_o, phi_o = _angles()
    return _vec(theta_i, phi_i), _vec(theta_o, phi_o)


INTENSITY = np.linspace(0.5, 1.5, K)
EXPOSURE = 1.3


def _pixel_scale():
    """exposure * intensity * cos theta_i per image, from the angles (not from the reader)."""
    return EXPOSURE * INTENSITY * np.cos(np.radians(_angles()[0]))


def _values(c: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.05, 0.5, size=(H, W, K, c))


def _write(folder, fmt: str, c: int = 3, values=None):
    wi, wo = _geometry()
    f = _values(c) if values is None else values
    write_capture(folder, wi, wo, f, format=fmt, intensity=INTENSITY, exposure=EXPOSURE)
    return f


def _read(folder):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the 8-bit warning, tested by itself
        return read_capture(folder)


# --- round trip ----------------------------------------------------------------------------


@pytest.mark.parametrize("c", [1, 3])
@pytest.mark.parametrize("fmt", ["exr", "png16", "png8"])
def test_round_trip_gives_the_values_back_within_the_storage_precision(tmp_path, fmt, c):
    f = _write(tmp_path, fmt, c)
    cap = _read(tmp_path)
    values, valid = cap.read_rows(0, H)
    assert values.shape == valid.shape == (H, W, K, c) and values.dtype == np.float64
    assert valid.all()
    assert cap.channels == (("Y",) if c == 1 else ("R", "G", "B"))
    s = _pixel_scale()[:, None]  # pixel = f * s, s per image (axis 2 of f)
    pixel = f * s
    if fmt == "exr":
        expected = pixel.astype(np.float32).astype(np.float64) / s
        np.testing.assert_allclose(values, expected, rtol=1e-12)
        np.testing.assert_allclose(values, f, rtol=2**-23)
    elif fmt == "png16":
        expected = np.round(pixel * 65535) / 65535 / s
        np.testing.assert_allclose(values, expected, rtol=1e-12)
        assert np.all(np.abs(values - f) <= 0.5 / 65535 / s + 1e-15)
    else:
        codes = np.round(_srgb_encode(pixel) * 255)
        expected = _srgb_decode(codes / 255) / s
        np.testing.assert_allclose(values, expected, rtol=1e-12)
        # the code read back is an integer, and the true pixel is within half a code of it
        read = _srgb_encode(values * s) * 255
        assert np.all(np.abs(read - np.round(read)) < 1e-6)
        lo, hi = _srgb_decode((np.round(read) - 0.5) / 255), _srgb_decode((np.round(read) + 0.5) / 255)
        assert np.all((lo <= pixel) & (pixel <= hi))


def test_intensity_and_exposure_are_divided_out(tmp_path):
    """The same BRDF under other intensities and exposures reads the same (here, in EXR)."""
    f = _write(tmp_path / "a", "exr")
    wi, wo = _geometry()
    write_capture(tmp_path / "b", wi, wo, f, format="exr")
    a, _ = _read(tmp_path / "a").read_rows(0, H)
    b, _ = _read(tmp_path / "b").read_rows(0, H)
    np.testing.assert_allclose(a, b, rtol=1e-6)
    np.testing.assert_allclose(_read(tmp_path / "a").intensity, INTENSITY)
    np.testing.assert_allclose(_read(tmp_path / "a").exposure, np.full(K, EXPOSURE))


# --- one pixel and the directions by hand --------------------------------------------------


def _pillow_grey16(path, codes: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(codes.astype(np.uint16)).save(path)  # uint16 -> mode "I;16", a 16-bit grey PNG


def _table(
    folder, rows: list[str], header="image,light_theta,light_phi,view_theta,view_phi,intensity,exposure"
):
    (folder / "captures.csv").write_text("\n".join([header, *rows]) + "\n")


def _hand_capture(tmp_path, n=5, size=(3, 4)):
    """n grey 16-bit PNGs written by Pillow; pixel (x=1, y=2) of image k has code 1000 * (k + 1)."""
    for k in range(n):
        codes = np.full(size, 500, dtype=np.uint16)
        codes[2, 1] = 1000 * (k + 1)
        _pillow_grey16(tmp_path / f"p{k}.png", codes)
    return [f"p{k}.png" for k in range(n)]


def test_brdf_value_of_one_pixel_by_hand(tmp_path):
    names = _hand_capture(tmp_path)
    # image 3: theta_i = 60 deg (cos 0.5), intensity 0.25, exposure 2
    rows = [f"{name},20,0,0,0,1,1" for name in names]
    rows[3] = "p3.png,60,45,10,0,0.25,2"
    _table(tmp_path, rows)
    values, valid = read_capture(tmp_path).read_rows(2, 3)
    assert valid.all()
    assert values[0, 1, 3, 0] == pytest.approx((4000 / 65535) / (2 * 0.25 * 0.5), rel=1e-12)
    assert values[0, 0, 3, 0] == pytest.approx((500 / 65535) / (2 * 0.25 * 0.5), rel=1e-12)
    assert values[0, 1, 0, 0] == pytest.approx((1000 / 65535) / math.cos(math.radians(20)), rel=1e-12)


def test_directions_by_hand_and_phi_wraps(tmp_path):
    names = _hand_capture(tmp_path)
    _table(
        tmp_path,
        [
            f"{names[0]},60,30,0,0",
            f"{names[1]},60,-90,30,450",  # phi -90 is 270; 450 is 90
            f"{names[2]},0,123,89.5,180",
            f"{names[3]},45,360,45,720.5",
            f"{names[4]},10,0,10,180",
        ],
        header="image,light_theta,light_phi,view_theta,view_phi",
    )
    cap = read_capture(tmp_path)
    s3 = math.sqrt(3) / 2
    expected_wi = [
        (s3 * s3, s3 * 0.5, 0.5),  # sin 60 cos 30, sin 60 sin 30, cos 60
        (0.0, -s3, 0.5),
        (0.0, 0.0, 1.0),
        (math.sqrt(0.5), 0.0, math.sqrt(0.5)),
    ]
    expected_wo = [
        (0.0, 0.0, 1.0),
        (0.0, 0.5, s3),
        (-math.sin(math.radians(89.5)), 0.0, math.cos(math.radians(89.5))),
        (
            math.sqrt(0.5) * math.cos(math.radians(0.5)),
            math.sqrt(0.5) * math.sin(math.radians(0.5)),
            math.sqrt(0.5),
        ),
    ]
    np.testing.assert_allclose(cap.wi[:4], expected_wi, atol=1e-15)
    np.testing.assert_allclose(cap.wo[:4], expected_wo, atol=1e-15)
    np.testing.assert_allclose(cap.intensity, 1.0)
    np.testing.assert_allclose(cap.exposure, 1.0)
    assert not cap.wi.flags.writeable


def test_headers_are_case_insensitive_and_aliases_are_read(tmp_path):
    names = _hand_capture(tmp_path)
    rows = [f" {name} , 20, 10, 5, 190, 2, 3" for name in names]
    _table(
        tmp_path,
        ["# a comment", "", *rows],
        header="# rig export\nFILE,Theta_I,PHI_I,theta_o_deg,Phi_O,Irradiance,EXPOSURE",
    )
    cap = read_capture(tmp_path)
    np.testing.assert_allclose(cap.wi[0], _vec(20.0, 10.0), atol=1e-15)
    np.testing.assert_allclose(cap.wo[0], _vec(5.0, 190.0), atol=1e-15)
    np.testing.assert_allclose(cap.intensity, 2.0)
    np.testing.assert_allclose(cap.exposure, 3.0)
    assert cap.lines == (5, 6, 7, 8, 9)
    assert [p.name for p in cap.images] == names
    # the table itself may be given instead of the folder
    assert read_capture(tmp_path / "captures.csv").images == cap.images


# --- bands ---------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["exr", "png16"])
@pytest.mark.parametrize("rows", [1, 4, 5, 6, 100])
def test_bands_equal_read_rows_of_the_whole_image(tmp_path, fmt, rows):
    _write(tmp_path, fmt)
    cap = _read(tmp_path)
    whole, whole_valid = cap.read_rows(0, H)
    bands = list(cap.bands(rows))
    assert [(y0, y1) for y0, y1, _, _ in bands] == [(y, min(H, y + rows)) for y in range(0, H, rows)]
    np.testing.assert_array_equal(np.concatenate([b[2] for b in bands]), whole)
    np.testing.assert_array_equal(np.concatenate([b[3] for b in bands]), whole_valid)


@pytest.mark.parametrize("fmt", ["exr", "png16"])
def test_read_rows_gives_any_range(tmp_path, fmt):
    _write(tmp_path, fmt)
    cap = _read(tmp_path)
    whole, _ = cap.read_rows(0, H)
    for y0, y1 in [(3, 5), (0, 1), (5, 6), (2, 2), (1, 6)]:
        part, valid = cap.read_rows(y0, y1)
        np.testing.assert_array_equal(part, whole[y0:y1])
        assert valid.shape == part.shape


def test_exr_with_a_data_window_off_the_origin_and_one_channel_of_any_name(tmp_path):
    """Rows count from the data window's top; a single channel (here "L") is luminance Y."""
    import OpenEXR

    rng = np.random.default_rng(5)
    images = rng.uniform(0.1, 0.9, size=(5, 5, 4)).astype(np.float32)  # (K, H, W)
    window = (np.array([10, 20], np.int32), np.array([13, 24], np.int32))  # x 10-13, y 20-24
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "dataWindow": window}
    for k in range(5):
        with OpenEXR.File(header, {"L": images[k]}) as f:
            f.write(str(tmp_path / f"e{k}.exr"))
    _table(tmp_path, [f"e{k}.exr,0,0,0,0" for k in range(5)], header="image,theta_i,phi_i,theta_o,phi_o")
    cap = read_capture(tmp_path)
    assert (cap.height, cap.width, cap.channels) == (5, 4, ("Y",))
    values, _ = cap.read_rows(1, 4)
    np.testing.assert_array_equal(values[..., 0], images[:, 1:4].transpose(1, 2, 0))


@pytest.mark.parametrize("compression", ["ZIP", "PIZ", "NO"])
def test_exr_rows_read_across_chunks_equal_the_image_and_open_the_file_once_a_chunk(
    tmp_path, monkeypatch, compression
):
    """Bands narrower than a chunk (16 lines for ZIP, 32 for PIZ, 1 uncompressed), in order and
    out of it, give the lines written; in order, the file is opened about once per chunk read."""
    import OpenEXR

    from data_loaders import _exr

    image = np.random.default_rng(8).uniform(0, 2, (40, 7, 3)).astype(np.float32)
    header = {"compression": getattr(OpenEXR, f"{compression}_COMPRESSION"), "type": OpenEXR.scanlineimage}
    path = tmp_path / "a.exr"
    with OpenEXR.File(header, {"RGB": image}) as f:
        f.write(str(path))
    info = _exr.read_exr_header(path)
    assert info.chunk_lines == {"ZIP": 16, "PIZ": 32, "NO": 1}[compression]
    opens = []
    real_open = _exr.EXRRowReader._open
    monkeypatch.setattr(_exr.EXRRowReader, "_open", lambda self: opens.append(1) or real_open(self))
    reader = _exr.EXRRowReader(path, info)
    opens.clear()
    bands = [reader.read(y, min(40, y + 3)) for y in range(0, 40, 3)]
    np.testing.assert_array_equal(np.concatenate(bands), image)
    assert len(opens) <= {"ZIP": 4, "PIZ": 3, "NO": 14}[compression]
    for y0, y1 in [(30, 33), (2, 5), (15, 17), (39, 40), (0, 40), (5, 5)]:
        np.testing.assert_array_equal(reader.read(y0, y1), image[y0:y1])


def test_bands_decode_every_png_once(tmp_path, monkeypatch):
    """O(H): the rows decoded over all bands are H per image, not H^2 / (2 band)."""
    _write(tmp_path, "png16")
    cap = _read(tmp_path)
    decoded = []
    original = PNGRowReader._filtered  # every row decoded is inflated here first

    def counting(self, out):
        decoded.append(len(out))
        return original(self, out)

    monkeypatch.setattr(PNGRowReader, "_filtered", counting)
    for _ in cap.bands(1):
        pass
    assert sum(decoded) == H * K
    decoded.clear()
    cap.read_rows(4, 6)  # random access decodes from the top: rows 0-5
    assert sum(decoded) == 6 * K


# --- the streaming PNG decoder -------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("c", [1, 3, 4])
def test_streaming_decoder_equals_the_full_decoder_for_every_filter(tmp_path, dtype, c):
    rng = np.random.default_rng(c)
    img = rng.integers(0, np.iinfo(dtype).max, size=(11, 9, c), endpoint=True).astype(dtype)
    data = filtered_png(img, [0, 1, 2, 3, 4, 4, 3, 2, 1, 0, 3], idat_size=37, extra_chunk=True)
    path = tmp_path / "f.png"
    path.write_bytes(data)
    np.testing.assert_array_equal(decode_png(data), img)
    with PNGRowReader(path) as r:
        parts = [r.read(n) for n in (1, 3, 0, 2, 5)]
        assert r.row == 11
    got = np.concatenate(parts)
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, img)
    if dtype == np.uint8 and c in (3, 4):  # and Pillow agrees
        from PIL import Image

        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(data))), img)


def test_streaming_decoder_skips_rows(tmp_path):
    img = np.random.default_rng(1).integers(0, 65535, size=(20, 5, 3)).astype(np.uint16)
    path = tmp_path / "s.png"
    path.write_bytes(filtered_png(img, [4, 3, 1], idat_size=37, extra_chunk=True))
    with PNGRowReader(path) as r:
        r.skip(13)
        np.testing.assert_array_equal(r.read(7), img[13:])


def test_streaming_decoder_reads_a_compressible_image_row_by_row(tmp_path):
    """Long zlib matches cut by the cap on the inflated size are finished on the next call."""
    img = np.zeros((400, 300, 3), np.uint16)
    img[::7] = 5
    path = tmp_path / "z.png"
    path.write_bytes(encode_png(img))
    assert path.stat().st_size < 5000  # one small IDAT for 720 kB of samples
    with PNGRowReader(path) as r:
        got = np.concatenate([r.read(1) for _ in range(400)])
    np.testing.assert_array_equal(got, img)


def test_streaming_decoder_holds_about_a_band_not_the_image(tmp_path):
    h, w = 6000, 128
    img = np.random.default_rng(2).integers(0, 65535, size=(h, w, 3)).astype(np.uint16)
    path = tmp_path / "tall.png"
    path.write_bytes(encode_png(img))
    full = img.nbytes  # 4.6 MB; the file is about as large (noise does not compress)
    tracemalloc.start()
    try:
        with PNGRowReader(path) as r:
            held = 0
            for y in range(0, h, 8):
                band = r.read(8)
                held = max(held, r.buffered_bytes)
                assert band[0, 0, 0] == img[y, 0, 0]
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert held < 100_000, held  # one piece of compressed input and a row or two
    assert peak < full / 10, (peak, full)


def test_corrupt_and_truncated_pngs_name_the_file(tmp_path):
    img = np.random.default_rng(3).integers(0, 255, size=(6, 5, 3)).astype(np.uint8)
    data = filtered_png(img, [1], idat_size=20, extra_chunk=True)
    cut = tmp_path / "cut.png"
    cut.write_bytes(data[: data.index(b"IDAT") + 4 + 5])  # 5 bytes into the first IDAT's data
    with pytest.raises(LoaderError, match=r"cut\.png: PNG ends inside an IDAT chunk"), PNGRowReader(cut) as r:
        r.read(6)
    bad = bytearray(data)
    bad[data.index(b"IDAT") + 10] ^= 0xFF  # a byte of the first IDAT's data
    (tmp_path / "crc.png").write_bytes(bytes(bad))
    with (
        pytest.raises(LoaderError, match=r"crc\.png: .*(CRC|corrupt)"),
        PNGRowReader(tmp_path / "crc.png") as r,
    ):
        r.read(6)
    with (
        pytest.raises(LoaderError, match=r"rows 0 to 7 of a PNG of 6 rows"),
        PNGRowReader(tmp_path / "crc.png") as r,
    ):
        r.read(7)
    # whole chunks with good CRCs, but the zlib stream inside them stops short
    raw = zlib.decompress(b"".join(body for kind, body in iter_chunks(data, "x") if kind == b"IDAT"))
    # the signature, IHDR and tEXt
    short = filtered_png(img, [1], idat_size=37, extra_chunk=True).split(b"IDAT")[0][:-4]
    body = zlib.compress(raw)[:-30]
    short += struct.pack(">I", len(body)) + b"IDAT" + body + struct.pack(">I", zlib.crc32(b"IDAT" + body))
    short += struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    (tmp_path / "short.png").write_bytes(short)
    with pytest.raises(LoaderError, match=r"short\.png: PNG image data ends in row \d of 6"):
        with PNGRowReader(tmp_path / "short.png") as r:
            r.read(6)


def test_brdf_fit_png_functions_keep_their_error_type_and_message():
    from brdf_fit._errors import BRDFFitError
    from brdf_fit.io import decode_png as fit_decode_png

    with pytest.raises(LoaderError) as loader:
        decode_png(b"GIF89a", "x.png")
    with pytest.raises(BRDFFitError) as fit:
        fit_decode_png(b"GIF89a", "x.png")
    assert str(fit.value) == str(loader.value)
    assert str(fit.value).startswith("x.png: not a PNG file")


# --- errors, each by name ------------------------------------------------------------------


def _expect(folder, pattern, *, path=None, line=None):
    with pytest.raises(LoaderError) as e:
        read_capture(folder)
    msg = str(e.value)
    assert re.search(pattern, msg), msg
    assert "\n" not in msg and "; expected " in msg, msg
    if path is not None:
        assert e.value.path == str(path), msg
    if line is not None:
        assert e.value.line == line and f"line {line}:" in msg, msg
    return e.value


def _good_rows(tmp_path, n=5):
    return [f"{name},20,0,0,0" for name in _hand_capture(tmp_path, n)]


def test_error_missing_table(tmp_path):
    _hand_capture(tmp_path)
    _expect(tmp_path, r"no captures\.csv in the capture folder", path=tmp_path)
    (tmp_path / "captures.json").write_text("[]")
    _expect(tmp_path, r"captures\.json is not read")


def test_error_missing_folder(tmp_path):
    _expect(tmp_path / "nowhere", r"nowhere: no such folder")


def test_error_missing_image_names_the_table_line(tmp_path):
    rows = _good_rows(tmp_path)
    rows[2] = "gone.png,20,0,0,0"
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    e = _expect(tmp_path, r"image 'gone\.png' not found", path=tmp_path / "captures.csv", line=4)
    assert str(tmp_path / "gone.png") in str(e)


def test_error_images_of_different_sizes_name_both(tmp_path):
    rows = _good_rows(tmp_path)
    _pillow_grey16(tmp_path / "p3.png", np.zeros((5, 4), np.uint16))
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(
        tmp_path,
        r"image 'p3\.png' is 4 x 5 pixels, 1 channel, but 'p0\.png' \(line 2\) is 4 x 3 pixels, 1 channel",
        line=5,
    )


def test_error_images_of_different_channels_name_both(tmp_path):
    rows = _good_rows(tmp_path)
    (tmp_path / "p1.png").write_bytes(encode_png(np.zeros((3, 4, 3), np.uint16)))
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(
        tmp_path,
        r"'p1\.png' is 4 x 3 pixels, 3 channels, but 'p0\.png' \(line 2\) is 4 x 3 pixels, 1 channel",
        line=3,
    )


@pytest.mark.parametrize(
    ("row", "pattern"),
    [
        ("p1.png,90,0,0,0", r"light_theta = 90 deg is at or below the horizon"),
        ("p1.png,20,0,95.5,0", r"view_theta = 95\.5 deg is at or below the horizon"),
        ("p1.png,-1,0,0,0", r"light_theta = -1 deg is negative"),
    ],
)
def test_error_theta_at_or_below_the_horizon(tmp_path, row, pattern):
    rows = _good_rows(tmp_path)
    rows[1] = row
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, pattern, line=3)


@pytest.mark.parametrize(
    ("field", "pattern"),
    [
        ("nan", r"light_phi = 'nan' is not finite"),
        ("inf", r"light_phi = 'inf' is not finite"),
        ("-Infinity", r"light_phi = '-Infinity' is not finite"),
        ("", r"light_phi is empty"),
        ("ten", r"light_phi = 'ten' is not a number"),
    ],
)
def test_error_bad_numbers_name_line_and_column(tmp_path, field, pattern):
    rows = _good_rows(tmp_path)
    rows[4] = f"p4.png,20,{field},0,0"
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, pattern, line=6)


def test_error_row_without_an_image_name(tmp_path):
    rows = _good_rows(tmp_path)
    rows.insert(2, " ,20,0,0,0")
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, r"no image name", line=4)


def test_error_duplicate_image_rows_name_both_lines(tmp_path):
    rows = _good_rows(tmp_path)
    rows.append("./p2.png,40,0,0,0")
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, r"image '\./p2\.png' is listed again \(first on line 4\)", line=7)


@pytest.mark.parametrize(("column", "value"), [("intensity", "0"), ("intensity", "-2"), ("exposure", "0.0")])
def test_error_non_positive_intensity_or_exposure(tmp_path, column, value):
    names = _hand_capture(tmp_path)
    rows = [f"{n},20,0,0,0,1,1" for n in names]
    rows[0] = (
        f"p0.png,20,0,0,0,{value if column == 'intensity' else 1},{value if column == 'exposure' else 1}"
    )
    _table(tmp_path, rows)
    _expect(tmp_path, rf"{column} = {re.escape(value)} is not positive", line=2)


def test_error_too_few_images_says_how_many_are_needed(tmp_path):
    rows = _good_rows(tmp_path, n=4)
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    e = _expect(tmp_path, r"4 images in the table; expected at least 5", line=1)
    assert "4 or more free parameters" in str(e)


def test_error_unknown_column_names_it_and_the_expected_names(tmp_path):
    rows = [r + ",x" for r in _good_rows(tmp_path)]
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi,Polariser")
    e = _expect(tmp_path, r"unknown column 'Polariser'", line=1)
    for name in ("image", "light_theta", "light_phi", "view_theta", "view_phi", "intensity", "exposure"):
        assert name in str(e)


def test_error_missing_and_doubled_columns(tmp_path):
    rows = [r.rsplit(",", 1)[0] for r in _good_rows(tmp_path)]
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta")
    _expect(tmp_path, r"no column for view_phi", line=1)
    rows = [r + ",p.png" for r in _good_rows(tmp_path)]
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi,file")
    _expect(tmp_path, r"columns 'image' and 'file' both give image", line=1)


def test_error_row_with_the_wrong_number_of_fields(tmp_path):
    rows = _good_rows(tmp_path)
    rows[1] += ",1"
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, r"6 comma-separated fields; expected 5, as in the header", line=3)


@pytest.mark.parametrize(
    ("name", "pattern"),
    [("a.tif", r"not a TIFF file \(it starts with b'\\x00"), ("a.jpg", r"unknown image type '\.jpg'")],
)
def test_error_image_kinds_not_read(tmp_path, name, pattern):
    rows = _good_rows(tmp_path)
    (tmp_path / name).write_bytes(b"\x00" * 16)
    rows[0] = f"{name},20,0,0,0"
    _table(tmp_path, rows, header="image,light_theta,light_phi,view_theta,view_phi")
    _expect(tmp_path, pattern, path=tmp_path / name)


def test_error_bad_row_ranges(tmp_path):
    _write(tmp_path, "exr")
    cap = _read(tmp_path)
    for y0, y1 in [(-1, 2), (3, 2), (0, H + 1)]:
        with pytest.raises(LoaderError, match=rf"rows {y0} to {y1}; expected 0 <= y0 <= y1 <= {H}"):
            cap.read_rows(y0, y1)
    with pytest.raises(LoaderError, match=r"rows_per_band = 0; expected a positive integer"):
        cap.bands(0)


def test_write_capture_refuses_to_overwrite_unless_forced(tmp_path):
    f = _write(tmp_path, "png16")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    wi, wo = _geometry()
    with pytest.raises(LoaderError, match=r"captures\.csv exists .*force=True"):
        write_capture(tmp_path, wi, wo, f * 0.5, format="png16")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing was touched
    write_capture(tmp_path, wi, wo, f * 0.5, format="png16", force=True)
    values, _ = _read(tmp_path).read_rows(0, H)
    np.testing.assert_allclose(values, f * 0.5, atol=1e-4)


# --- invalid pixels ------------------------------------------------------------------------


def test_invalid_mask_for_nan_inf_negative_and_saturated(tmp_path):
    f = _values(3)
    f[1, 2, 0, 1] = np.nan
    f[4, 7, 3, 0] = np.inf
    f[0, 0, 6, 2] = -0.01
    _write(tmp_path / "exr", "exr", values=f)
    cap = _read(tmp_path / "exr")
    values, valid = cap.read_rows(0, H)
    expected = np.ones_like(valid)
    expected[1, 2, 0, 1] = expected[4, 7, 3, 0] = expected[0, 0, 6, 2] = False
    np.testing.assert_array_equal(valid, expected)
    assert np.all(values[~valid] == 0.0) and np.all(np.isfinite(values))
    assert "invalid values: no rows read yet" in _read(tmp_path / "exr").summary()
    cap.read_rows(0, 2)  # rows read again are not counted again
    assert cap.invalid_counts() == {"NaN/inf": 2, "negative": 1, "saturated": 0, "rows_read": H}
    assert "3 of 1008 (NaN/inf 2, negative 1); most in image_000.exr (1)" in cap.summary()

    g = _values(1)
    s = _pixel_scale()
    g[2, 3, 5, 0] = 1.5 / s[5]  # pixel 1.5: clipped to the top code
    g[3, 3, 1, 0] = 1.0 / s[1]  # pixel 1.0 exactly: the top code too
    for fmt in ("png16", "png8"):
        _write(tmp_path / fmt, fmt, c=1, values=g)
        cap = _read(tmp_path / fmt)
        values, valid = next(cap.bands(H))[2:]
        assert set(zip(*np.nonzero(~valid), strict=True)) == {(2, 3, 5, 0), (3, 3, 1, 0)}
        assert cap.invalid_counts()["saturated"] == 2
        assert "saturated 2" in cap.summary()


def test_eight_bit_images_warn_once_per_capture(tmp_path):
    _write(tmp_path / "p8", "png8")
    _write(tmp_path / "p16", "png16")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        read_capture(tmp_path / "p8")
        read_capture(tmp_path / "p16")
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert len(messages) == 1, messages
    assert re.search(r"p8/captures\.csv: 7 of 7 images are 8-bit PNG .*decoded as sRGB", messages[0])
    assert "16-bit PNG or TIFF, or OpenEXR keep the precision" in messages[0]


# --- the summary and the layering ----------------------------------------------------------


def test_summary_says_what_the_capture_is(tmp_path):
    _write(tmp_path, "png16", c=1)
    s = read_capture(tmp_path).summary()
    assert f"capture {tmp_path}: 7 images of 8 x 6 texels (width x height), channels Y" in s
    assert "7 16-bit PNG (linear)" in s
    assert "light theta 10-70 deg, view theta 0-45 deg" in s
    assert "intensity 0.5-1.5, exposure 1.3" in s


def test_data_loaders_reads_captures_without_brdf_fit_and_png_without_openexr(tmp_path):
    _write(tmp_path, "png16")
    code = (
        "import sys, warnings\n"
        "import data_loaders, data_loaders.capture, data_loaders.capture_write, data_loaders.png_stream\n"
        f"cap = data_loaders.read_capture({str(tmp_path)!r}); cap.read_rows(0, 2)\n"
        "heavy = {'brdf_fit', 'jax', 'OpenEXR', 'PIL', 'colour'}\n"
        "bad = sorted({m.split('.')[0] for m in sys.modules} & heavy)\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_public_names():
    assert {"Capture", "read_capture", "write_capture"} <= set(data_loaders.__all__)
