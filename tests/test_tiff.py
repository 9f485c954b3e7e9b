"""The TIFF reader (data_loaders.tiff) against independent writers, and TIFF images in captures.

References: files written by tifffile (with imagecodecs for LZW, PackBits and the floating point
predictor) and by Pillow (through libtiff), compared with the arrays they were given; files
built here byte by byte from TIFF 6.0 section 2 for the errors that no writer makes; and the
captures of the same images in 16-bit PNG, 8-bit PNG and OpenEXR.
"""

from __future__ import annotations

import itertools
import re
import struct
import tracemalloc
import warnings

import numpy as np
import pytest
import tifffile
from PIL import Image

from data_loaders import LoaderError, read_capture, write_capture
from data_loaders.png import decode_png
from data_loaders.tiff import TIFFRowReader, read_tiff, read_tiff_header

H, W = 13, 7  # odd sizes: strips of 3 rows and tiles of 16 x 16 have partial edges
HT, WT = 37, 21  # tiled images: 3 x 2 tiles, the last row and column of them partial

DTYPES = ["u1", "u2", "f2", "f4", "f8"]
COMPRESSIONS = [None, "lzw", 8, 32946, "packbits"]  # 8 Adobe Deflate, 32946 the older Deflate code


def _image(rng, dtype: str, h: int, w: int, spp: int) -> np.ndarray:
    if dtype[0] == "u":
        return rng.integers(0, np.iinfo(dtype).max + 1, size=(h, w, spp)).astype(dtype)
    x = rng.normal(size=(h, w, spp)).astype(dtype)
    x.flat[:5] = [np.inf, -np.inf, np.nan, 0.0, -0.0]  # bit patterns the predictors must keep
    return x


def _cases():
    for dtype, compression, predictor in itertools.product(DTYPES, COMPRESSIONS, [None, 2, 3]):
        if predictor and compression in (None, "packbits"):
            continue  # tifffile refuses; the reader refuses too (test_error_predictor_without_lzw_or_deflate)
        if (predictor == 3 and dtype[0] == "u") or (predictor == 2 and dtype[0] == "f"):
            continue  # no floating point predictor for integers; tifffile writes no predictor 2 on floats
        yield dtype, compression, predictor


def _check_reads(path, expected: np.ndarray) -> None:
    """The whole image, bands of 2 rows, and ranges read out of order, each equal to ``expected``."""
    np.testing.assert_array_equal(read_tiff(path), expected)
    h = expected.shape[0]
    with TIFFRowReader(path) as r:
        bands = np.concatenate([r.read(y, min(h, y + 2)) for y in range(0, h, 2)])
        np.testing.assert_array_equal(bands, expected)
        for y0, y1 in [(h - 4, h), (1, 6), (5, 5), (0, h)]:  # back up, and an empty range
            np.testing.assert_array_equal(r.read(y0, y1), expected[y0:y1])


@pytest.mark.parametrize(("dtype", "compression", "predictor"), list(_cases()))
def test_tifffile_images_read_back(tmp_path, dtype, compression, predictor):
    """Every layout tifffile writes: strips of 3 rows or 16 x 16 tiles, interleaved or planes,
    either byte order, grey, RGB, and RGB with an alpha sample (ignored by captures, read here)."""
    rng = np.random.default_rng(hash((dtype, str(compression), predictor)) % 2**32)
    layouts = itertools.product([None, (16, 16)], ["contig", "separate"], "<>", [1, 3, 4])
    for tile, planar, order, spp in layouts:
        if spp == 1 and planar == "separate":
            continue
        h, w = (HT, WT) if tile else (H, W)
        img = _image(rng, dtype, h, w, spp)
        data = np.moveaxis(img, -1, 0) if planar == "separate" else img
        path = tmp_path / f"{tile}-{planar}-{spp}-{'le' if order == '<' else 'be'}.tif"
        tifffile.imwrite(
            path,
            img[..., 0] if spp == 1 else data,
            compression=compression,
            predictor=predictor,
            tile=tile,
            rowsperstrip=None if tile else 3,
            planarconfig=planar if spp > 1 else None,
            byteorder=order,
            photometric="minisblack" if spp == 1 else "rgb",
            extrasamples=["unassalpha"] if spp == 4 else None,
        )
        info = read_tiff_header(path)
        assert (info.height, info.width, info.samples, info.tiled) == (h, w, spp, tile is not None)
        assert info.dtype == np.dtype(order + dtype) and info.predictor == (predictor or 1)
        _check_reads(path, img)


PIL_MODES = ["L", "RGB", "RGBA", "I;16", "I;16B", "F"]


def _pillow_image(mode: str, rng) -> tuple[Image.Image, np.ndarray]:
    if mode.startswith("I;16"):
        a = rng.integers(0, 65536, size=(H, W), dtype=np.uint16)
        return Image.frombytes(mode, (W, H), a.astype(">u2" if mode.endswith("B") else "<u2").tobytes()), a
    if mode == "F":
        a = rng.normal(size=(H, W)).astype(np.float32)
        return Image.fromarray(a), a
    a = rng.integers(0, 256, size=(H, W, len(mode)), dtype=np.uint8)
    return Image.fromarray(a[..., 0] if mode == "L" else a, mode), a


@pytest.mark.parametrize("mode", PIL_MODES)
def test_pillow_libtiff_images_read_back(tmp_path, mode):
    """libtiff's encoders (through Pillow), a second writer: LZW and Deflate with and without the
    predictors (3 on floats; 2 on floats is libtiff's differencing of their 32-bit words)."""
    rng = np.random.default_rng(PIL_MODES.index(mode))
    im, expected = _pillow_image(mode, rng)
    expected = expected.reshape(H, W, -1)
    predictors = [1, 2, 3] if mode == "F" else [1, 2]
    cases = [("raw", 1), ("packbits", 1)]
    cases += [(c, p) for c in ("tiff_lzw", "tiff_deflate", "tiff_adobe_deflate") for p in predictors]
    for compression, predictor in cases:
        path = tmp_path / f"{compression}-{predictor}.tif"
        extra = {"tiffinfo": {317: predictor}} if predictor > 1 else {}
        im.save(path, "TIFF", compression=compression, strip_size=expected[0].nbytes * 3, **extra)
        info = read_tiff_header(path)
        # strips of 3 rows; Pillow writes an uncompressed image in one strip, read by seeking
        assert info.predictor == predictor and len(info.offsets) == (1 if compression == "raw" else 5)
        _check_reads(path, expected)


def test_lzw_tables_that_fill_and_clear(tmp_path):
    """A strip long enough for many Clear codes, and an image of one value (the longest strings)."""
    rng = np.random.default_rng(3)
    for img in [rng.integers(0, 256, size=(300, 301, 3), dtype=np.uint8), np.full((64, 640, 1), 7, np.uint8)]:
        path = tmp_path / "a.tif"
        tifffile.imwrite(
            path, img if img.shape[2] == 3 else img[..., 0], compression="lzw", rowsperstrip=img.shape[0]
        )
        np.testing.assert_array_equal(read_tiff(path), img)


def test_a_band_decodes_only_the_strips_it_touches(tmp_path):
    """Rows above a corrupt strip read; the corrupt strip is an error that names it."""
    img = np.arange(H * W, dtype=np.uint16).reshape(H, W) * 300
    path = tmp_path / "a.tif"
    tifffile.imwrite(path, img, compression="zlib", rowsperstrip=3)
    info = read_tiff_header(path)
    data = bytearray(path.read_bytes())
    last = info.offsets[-1]
    data[last : last + info.byte_counts[-1]] = b"\xff" * info.byte_counts[-1]
    path.write_bytes(bytes(data))
    with TIFFRowReader(path) as r:
        np.testing.assert_array_equal(r.read(0, 12)[..., 0], img[:12])
        with pytest.raises(LoaderError, match=r"a\.tif: strip 4: corrupt Deflate data"):
            r.read(12, 13)


def test_a_single_strip_is_decoded_only_down_to_the_rows_asked_for(tmp_path, monkeypatch):
    """One Deflate strip of the whole image, its second half zeroed: the rows before it read (the
    file read in pieces of 1 KiB here, 64 KiB otherwise)."""
    monkeypatch.setattr("data_loaders.tiff.READ_SIZE", 1024)
    rng = np.random.default_rng(4)
    img = rng.integers(0, 65536, size=(200, 50), dtype=np.uint16)
    path = tmp_path / "a.tif"
    tifffile.imwrite(path, img, compression="zlib", rowsperstrip=200)
    info = read_tiff_header(path)
    data = bytearray(path.read_bytes())
    o, n = info.offsets[0], info.byte_counts[0]
    data[o + n // 2 : o + n] = bytes(n - n // 2)  # the second half of the stream zeroed
    path.write_bytes(bytes(data))
    with TIFFRowReader(path) as r:
        np.testing.assert_array_equal(r.read(0, 20)[..., 0], img[:20])
        with pytest.raises(LoaderError, match=r"strip 0: corrupt Deflate data"):
            r.read(20, 200)


def test_bands_of_one_big_strip_or_of_tiles_hold_about_a_band(tmp_path):
    """Bands of 8 rows of a 2.3 MB image in one strip (or in tiles): the traced peak stays a
    fraction of the image, so a strip is decoded only a piece beyond the rows asked for."""
    h, w = 3000, 128
    img = np.random.default_rng(2).integers(0, 65535, size=(h, w, 3)).astype(np.uint16)
    cases = [
        (None, {}, 5),
        ("zlib", {}, 5),
        ("packbits", {}, 5),
        ("zlib", {"tile": (64, 64)}, 5),
        ("lzw", {}, 2),
    ]
    for compression, layout, fraction in cases:
        path = tmp_path / "tall.tif"
        tifffile.imwrite(path, img, compression=compression, **({"rowsperstrip": h} | layout))
        tracemalloc.start()
        try:
            with TIFFRowReader(path) as r:
                for y in range(0, h, 8):
                    assert r.read(y, y + 8)[0, 0, 0] == img[y, 0, 0]
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak < img.nbytes / fraction, (compression, layout, peak)


# --- errors ----------------------------------------------------------------------------------


def _hand_tiff(tags: dict[int, tuple[int, list]], data: bytes, order: str = "<", version: int = 42) -> bytes:
    """A TIFF built byte by byte (TIFF 6.0 section 2): header, ``data`` at byte 8, the IFD, then
    the values that do not fit in an entry. ``tags``: tag -> (field type, values)."""
    codes = {1: "B", 3: "H", 4: "I", 11: "f"}
    ifd = 8 + len(data) + len(data) % 2
    table, extra = b"", b""
    extra_at = ifd + 2 + 12 * len(tags) + 4
    for tag in sorted(tags):
        kind, values = tags[tag]
        packed = struct.pack(f"{order}{len(values)}{codes[kind]}", *values)
        if len(packed) <= 4:
            field = packed.ljust(4, b"\0")
        else:
            field = struct.pack(order + "I", extra_at + len(extra))
            extra += packed + b"\0" * (len(packed) % 2)
        table += struct.pack(order + "HHI", tag, kind, len(values)) + field
    head = (b"II" if order == "<" else b"MM") + struct.pack(order + "HI", version, ifd)
    body = data + b"\0" * (len(data) % 2)
    return head + body + struct.pack(order + "H", len(tags)) + table + b"\0\0\0\0" + extra


def _grey_tags(**changes) -> dict[int, tuple[int, list]]:
    """An uncompressed 8-bit grey image of W x H in one strip at byte 8."""
    tags = {256: (3, [W]), 257: (3, [H]), 258: (3, [8]), 259: (3, [1]), 262: (3, [1])}
    tags |= {273: (4, [8]), 277: (3, [1]), 278: (3, [H]), 279: (4, [W * H])}
    for name, value in changes.items():
        tag = int(name[1:])
        if value is None:
            del tags[tag]
        else:
            tags[tag] = value
    return tags


def _pixels() -> bytes:
    return bytes(range(W * H))


def test_hand_built_tiff_reads(tmp_path):
    """The builder itself, so that the errors below come from the one change each makes."""
    path = tmp_path / "a.tif"
    for order in "<>":
        path.write_bytes(_hand_tiff(_grey_tags(), _pixels(), order))
        np.testing.assert_array_equal(read_tiff(path)[..., 0], np.arange(W * H).reshape(H, W))


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"t259": (3, [7])}, r"Compression 7 \(JPEG, tag 259\) is not read; expected 1 \(none\), 5 \(LZW\)"),
        ({"t259": (3, [34925])}, r"Compression 34925 \(LZMA, tag 259\) is not read"),
        ({"t262": (3, [3])}, r"PhotometricInterpretation 3 \(palette colour, tag 262\) is not read"),
        ({"t262": (3, [5])}, r"PhotometricInterpretation 5 \(CMYK \(separated\), tag 262\)"),
        ({"t262": (3, [0])}, r"PhotometricInterpretation 0 \(WhiteIsZero, tag 262\)"),
        ({"t262": None}, r"no 262 \(PhotometricInterpretation\) tag; expected a baseline TIFF"),
        ({"t258": (3, [1])}, r"BitsPerSample 1 \(tag 258\) with SampleFormat 1 \(tag 339\) is not read"),
        (
            {"t339": (3, [2])},
            r"BitsPerSample 8 \(tag 258\) with SampleFormat 2 .*expected 8- or 16-bit unsigned",
        ),
        ({"t284": (3, [3])}, r"PlanarConfiguration 3 \(tag 284\) is not read"),
        (
            {"t317": (3, [2])},
            r"Predictor 2 \(tag 317\) with Compression 1 \(none\); expected a predictor only",
        ),
        ({"t317": (3, [4])}, r"Predictor 4 \(tag 317\) is not read"),
        ({"t266": (3, [2])}, r"FillOrder 2 \(tag 266\) is not read"),
        ({"t274": (3, [6])}, r"Orientation 6 \(tag 274\) is not read; expected 1 \(rows top to bottom"),
        ({"t277": (3, [2]), "t338": (3, [1])}, r"ExtraSamples 1 \(tag 338\): colour premultiplied by alpha"),
        ({"t273": (4, [8, 8])}, r"2 strip offsets and 1 byte counts; expected 1 of each"),
        ({"t273": (4, [10_000])}, r"strip 0 at bytes 10000 to 10091 is past the end of the file"),
        ({"t279": (4, [0])}, r"strip 0 is empty \(byte count 0\)"),
        ({"t256": (5, [1, 1])}, r"tag 256 \(ImageWidth\) of field type 5; expected BYTE, SHORT or LONG"),
        ({"t257": (3, [0])}, r"image of 7 x 0 pixels; expected at least 1 x 1"),
    ],
)
def test_errors_name_the_file_the_tag_and_the_value(tmp_path, changes, pattern):
    path = tmp_path / "a.tif"
    tags = _grey_tags(**changes)
    if 256 in tags and tags[256][0] == 5:  # a RATIONAL: two LONGs in the builder
        tags[256] = (4, [1, 1])
        blob = bytearray(_hand_tiff(tags, _pixels()))
        i = blob.index(struct.pack("<HHI", 256, 4, 2))
        blob[i + 2 : i + 4] = struct.pack("<H", 5)
        blob[i + 4 : i + 8] = struct.pack("<I", 1)
        path.write_bytes(bytes(blob))
    else:
        path.write_bytes(_hand_tiff(tags, _pixels()))
    with pytest.raises(LoaderError, match=re.escape(str(path)) + ": " + pattern):
        read_tiff_header(path)


def test_errors_of_files_other_writers_make(tmp_path):
    """What tifffile writes that is not read: BigTIFF, JPEG, palette, CMYK, 1-bit, signed."""
    img = np.zeros((H, W), np.uint8)
    cases = [
        (img, {"bigtiff": True}, r"BigTIFF \(version 43\) is not read; expected a classic TIFF"),
        (img, {"compression": "jpeg"}, r"Compression 7 \(JPEG, tag 259\)"),
        (
            img,
            {"photometric": "palette", "colormap": np.zeros((3, 256), np.uint16)},
            r"PhotometricInterpretation 3",
        ),
        (np.zeros((H, W, 4), np.uint8), {"photometric": "separated"}, r"PhotometricInterpretation 5 \(CMYK"),
        (np.zeros((H, W), bool), {"photometric": "minisblack"}, r"BitsPerSample 1 \(tag 258\)"),
        (np.zeros((H, W), np.int16), {}, r"BitsPerSample 16 \(tag 258\) with SampleFormat 2"),
        (np.zeros((H, W, 4), np.uint8), {"extrasamples": ["assocalpha"]}, r"ExtraSamples 1 \(tag 338\)"),
    ]
    for i, (a, kw, pattern) in enumerate(cases):
        path = tmp_path / f"{i}.tif"
        tifffile.imwrite(path, a, **kw)
        with pytest.raises(LoaderError, match=pattern):
            read_tiff_header(path)


def test_errors_of_truncated_and_broken_files(tmp_path):
    path = tmp_path / "a.tif"
    tifffile.imwrite(path, np.ones((H, W), np.uint16), compression="zlib", rowsperstrip=3)
    whole = path.read_bytes()
    info = read_tiff_header(path)
    for size, pattern in [
        (0, r"not a TIFF file \(it starts with b''\)"),
        (6, r"not a TIFF file"),
        (
            info.offsets[-1] + 2,
            r"strip 4 at bytes \d+ to \d+ is past the end of the file \(\d+ bytes\): truncated\?",
        ),
    ]:
        path.write_bytes(whole[:size])
        with pytest.raises(LoaderError, match=pattern):
            read_tiff_header(path)
    path.write_bytes(b"II*\0" + struct.pack("<I", 10_000))
    with pytest.raises(LoaderError, match=r"first IFD at byte 10000, outside the file of 8 bytes"):
        read_tiff_header(path)
    path.write_bytes(b"II\x2b\0" + bytes(12))
    with pytest.raises(LoaderError, match=r"BigTIFF"):
        read_tiff_header(path)
    with pytest.raises(LoaderError, match=r"no such file; expected a TIFF image"):
        read_tiff_header(tmp_path / "missing.tif")


def test_errors_of_strips_that_decode_short_or_wrong(tmp_path):
    path = tmp_path / "a.tif"
    # a PackBits strip that ends after 2 of its rows (a literal run of 2 * W bytes)
    short = bytes([2 * W - 1]) + bytes(range(2 * W))
    path.write_bytes(_hand_tiff(_grey_tags(t259=(3, [32773]), t279=(4, [len(short)])), short))
    with TIFFRowReader(path) as r:
        np.testing.assert_array_equal(r.read(0, 2)[..., 0].ravel(), np.arange(2 * W))
        with pytest.raises(
            LoaderError, match=r"strip 0 decodes to 2 rows of 7 pixels; row 3 of it was asked"
        ):
            r.read(2, 4)
    # an LZW strip whose second code refers to an entry not yet in the table (9-bit codes, MSB first)
    bits = "".join(f"{c:09b}" for c in (256, 65, 300, 257))
    lzw = int(bits.ljust(8 * -(-len(bits) // 8), "0"), 2).to_bytes(-(-len(bits) // 8), "big")
    path.write_bytes(_hand_tiff(_grey_tags(t259=(3, [5]), t279=(4, [len(lzw)])), lzw))
    with pytest.raises(LoaderError, match=r"strip 0: bad LZW code 300 \(the table has 258 entries\)"):
        read_tiff(path)


# --- captures of TIFF images -----------------------------------------------------------------


K = 6


def _capture(folder, fmt: str):
    rng = np.random.default_rng(5)
    theta_i = np.radians(np.linspace(10, 60, K))
    wi = np.stack([np.sin(theta_i), np.zeros(K), np.cos(theta_i)], axis=-1)
    wo = np.tile([0.0, 0.0, 1.0], (K, 1))
    values = rng.uniform(0.05, 0.3, size=(H, W, K, 3))
    write_capture(folder, wi, wo, values, format=fmt)


def _as_tiff(src, dst, convert, **kw) -> None:
    """The capture at ``src`` with each image written by tifffile as ``convert(path)`` gives it."""
    dst.mkdir()
    table = (src / "captures.csv").read_text()
    for image in sorted(src.glob("image_*")):
        tifffile.imwrite(dst / (image.stem + ".tif"), convert(image), **kw)
    (dst / "captures.csv").write_text(re.sub(r"\.(png|exr)", ".tif", table))


def _read_all(folder):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cap = read_capture(folder)
    values, valid = cap.read_rows(0, cap.height)
    bands = np.concatenate([b[2] for b in cap.bands(4)])
    np.testing.assert_array_equal(bands, values)
    return cap, values, valid, [str(w.message) for w in caught]


def test_capture_of_tiff_images_reads_as_the_same_capture_in_png_and_exr(tmp_path):
    import OpenEXR

    for fmt in ("png16", "png8", "exr"):
        _capture(tmp_path / fmt, fmt)
    png = lambda p: decode_png(p.read_bytes())  # noqa: E731 - the codes as they are, uint16 or uint8

    def exr(p):
        with OpenEXR.File(str(p), separate_channels=True) as f:
            ch = f.channels()
            return np.stack([ch[c].pixels for c in "RGB"]).astype(np.float32)  # planes, as written

    _as_tiff(tmp_path / "png16", tmp_path / "t16", png, compression="lzw", predictor=2, tile=(16, 16))
    _as_tiff(tmp_path / "png8", tmp_path / "t8", png, compression="packbits", rowsperstrip=2)
    _as_tiff(
        tmp_path / "exr",
        tmp_path / "tf",
        exr,
        compression="zlib",
        predictor=3,
        planarconfig="separate",
        photometric="rgb",
    )
    for tiff, ref, kind in [("t16", "png16", "tiff16"), ("t8", "png8", "tiff8"), ("tf", "exr", "tiff_float")]:
        cap, values, valid, messages = _read_all(tmp_path / tiff)
        _, expected, expected_valid, _ = _read_all(tmp_path / ref)
        assert cap.kinds == (kind,) * K
        np.testing.assert_array_equal(values, expected)
        np.testing.assert_array_equal(valid, expected_valid)
        if kind == "tiff8":
            assert len(messages) == 1
            assert re.search(
                r"t8/captures\.csv: 6 of 6 images are 8-bit TIFF \(image_000\.tif \.\.\.\), decoded as sRGB",
                messages[0],
            )
        else:
            assert messages == []
    assert "6 16-bit TIFF (linear)" in read_capture(tmp_path / "t16").summary()
