"""Fuzz the readers with corrupted versions of real files: the only exception allowed is LoaderError,
and no call may hang (each is run under a 20 s alarm). Bounded and derandomised: a few seconds."""

from __future__ import annotations

import contextlib
import signal
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import data_loaders
from data_loaders import LoaderError
from data_loaders.bbm_fits import read_fits

FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """The folder of the files the readers are given (pytest's temporary folders, which it
    removes in turn): module-scoped, as hypothesis runs many examples per test function."""
    return tmp_path_factory.mktemp("fuzz")


@contextlib.contextmanager
def _no_hang(seconds: int = 20):
    def fail(signum, frame):
        raise AssertionError(f"reader still running after {seconds} s (hang?)")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@st.composite
def corrupted(draw, original: bytes) -> bytes:
    """A few random edits: truncation, byte overwrites, deleted/duplicated slices, inserted junk."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "overwrite", "delete", "duplicate", "insert", "token"]))
        n = len(data)
        if n == 0:
            data += draw(st.binary(min_size=1, max_size=50))
            continue
        i = draw(st.integers(0, n - 1))
        if op == "truncate":
            del data[i:]
        elif op == "overwrite":
            data[i] = draw(st.integers(0, 255))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 200))]
        elif op == "duplicate":
            j = min(n, i + draw(st.integers(1, 400)))
            data[i:i] = data[i:j]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=30))
        else:  # a plausible but wrong token
            tok = draw(
                st.sampled_from(
                    [b"nan", b"inf", b"-1e308", b"1e999", b",", b"\n", b"  ", b"#", b"VARS", b"90"]
                )
            )
            data[i:i] = tok
    return bytes(data)


def _check(folder: Path, data: bytes, suffix: str, **options) -> None:
    p = folder / f"fuzz{suffix}"
    p.write_bytes(data)
    with _no_hang():
        try:
            t = data_loaders.load(p, **options)
        except LoaderError as e:
            assert str(e) and "\n" not in str(e)
            return
    # what loads must be a valid table
    assert np.isfinite(t.values).all() and (t.wi[:, 2] >= 0).all() and (t.wo[:, 2] >= 0).all()


def _trimmed_astm(measured, name: str, rows: int) -> bytes:
    lines = (measured / "cornell-pcg" / name).read_bytes().split(b"\n")
    k = next(i for i, s in enumerate(lines) if s.startswith(b"VARS"))
    head = [b"NUM_POINTS %d" % rows if s.startswith(b"NUM_POINTS") else s for s in lines[: k + 2]]
    return b"\n".join(head + lines[k + 2 : k + 2 + rows]) + b"\n"


@pytest.fixture(scope="module")
def originals(measured, scratch):
    rgb = (measured / "cornell-pcg" / "krylon_blue_RGB.astm").read_bytes()
    spectral = _trimmed_astm(measured, "krylon_blue.astm", 120)
    table = data_loaders.load(measured / "cornell-pcg" / "garnet_red_RGB.astm").subset(np.arange(40))
    csv = "theta_i,phi_i,theta_o,phi_o,R,G,B\n" + "".join(
        f"{a:.4f},0,{b:.4f},{c:.4f},{v[0]:.5f},{v[1]:.5f},{v[2]:.5f}\n"
        for a, b, c, v in zip(
            table.theta_i_deg,
            table.theta_o_deg,
            np.degrees(np.arctan2(table.wo[:, 1], table.wo[:, 0])),
            table.values,
            strict=True,
        )
    )
    from data_loaders.pbrt import write_pbrt_brdf

    s = data_loaders.load(measured / "cornell-pcg" / "acryl_blue.astm").subset(np.arange(30))
    write_pbrt_brdf(scratch / "orig.brdf", s, force=True)
    table.save(scratch / "orig.npz", force=True)
    return {
        "rgb": rgb,
        "spectral": spectral,
        "csv": csv.encode(),
        "pbrt": (scratch / "orig.brdf").read_bytes(),
        "npz": (scratch / "orig.npz").read_bytes(),
        "fit": (measured / "bbm-published-fits" / "ngan_cooktorrance.fit").read_bytes(),
    }


def test_originals_load(originals, scratch):
    for key, suffix in (
        ("rgb", ".astm"),
        ("spectral", ".astm"),
        ("csv", ".csv"),
        ("pbrt", ".brdf"),
        ("npz", ".npz"),
    ):
        p = scratch / f"ok{suffix}"
        p.write_bytes(originals[key])
        assert data_loaders.load(p).n_samples > 0


@FUZZ
@given(data=st.data())
def test_fuzz_cornell_rgb(originals, scratch, data):
    _check(scratch, data.draw(corrupted(originals["rgb"])), ".astm")


@FUZZ
@given(data=st.data())
def test_fuzz_cornell_spectral(originals, scratch, data):
    _check(scratch, data.draw(corrupted(originals["spectral"])), ".astm")


@FUZZ
@given(data=st.data())
def test_fuzz_csv(originals, scratch, data):
    _check(scratch, data.draw(corrupted(originals["csv"])), ".csv")


@FUZZ
@given(data=st.data())
def test_fuzz_pbrt(originals, scratch, data):
    _check(scratch, data.draw(corrupted(originals["pbrt"])), ".brdf")


@settings(FUZZ, max_examples=25)
@given(data=st.data())
def test_fuzz_npz(originals, scratch, data):
    _check(scratch, data.draw(corrupted(originals["npz"])), ".npz")


@settings(FUZZ, max_examples=25)
@given(data=st.data())
def test_fuzz_bbm_fits(originals, scratch, data):
    p = scratch / "fuzz.fit"
    p.write_bytes(data.draw(corrupted(originals["fit"])))
    with _no_hang():
        try:
            fits = read_fits(p)
        except LoaderError:
            return
    assert all(isinstance(f["roughness"], (float, list, dict)) for f in fits)


@settings(FUZZ, max_examples=25)
@given(
    dims=st.tuples(st.integers(-5, 400), st.integers(-5, 400), st.integers(-5, 400)),
    length=st.integers(0, 3 * 90 * 90 * 180 * 8 + 40),
)
def test_fuzz_merl_header_and_length(dims, length):
    """Bad dimensions and sizes fail fast (before reading values), whatever the suffix."""
    from data_loaders.merl import read_merl

    payload = struct.pack("<3i", *dims) + bytes(min(length, 64))
    with _no_hang():
        try:
            read_merl("fuzz.binary", data=payload + b"\0" * max(0, length - 64) if length < 4096 else payload)
        except LoaderError as e:
            assert "fuzz.binary" in str(e)
            return
    raise AssertionError("a short or mis-dimensioned MERL payload was accepted")
