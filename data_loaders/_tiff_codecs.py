"""The compressions and predictors of TIFF strips and tiles, in NumPy and zlib.

Each decompressor is a generator: it takes the compressed bytes of one strip or tile as an
iterator of pieces (read from the file as they are needed) and yields the decompressed bytes in
pieces, so that a strip is decoded only as far as the rows asked for, in memory of the order of
a piece (:mod:`data_loaders.tiff`). A stream that is corrupt raises :class:`ValueError` with the
reason; the reader turns it into a :class:`~data_loaders.errors.LoaderError` naming the file and
the strip.

- none (1): the bytes as they are;
- LZW (5): TIFF 6.0 section 13 (codes of 9 to 12 bits, most significant bit first; Clear 256,
  EndOfInformation 257; the code width grows one code early, when the table reaches 511, 1023
  and 2047 entries). The codes are cut out of a piece with array operations; the table is built
  code by code;
- Deflate (8, and the older 32946): a zlib stream (RFC 1950), as Adobe's TIFF Technical Note 2;
- PackBits (32773): TIFF 6.0 section 9.

Predictors undo what the writer did to each row of a strip or tile before compressing it:

- horizontal differencing (2), TIFF 6.0 section 14: each sample is the difference from the
  same sample of the pixel to its left, modulo ``2**bits``;
- floating point (3), Adobe Photoshop TIFF Technical Note 3: the bytes of a row's samples are
  rearranged into byte planes, the most significant bytes first, and then differenced byte by
  byte (each byte from the byte ``samples`` places before it).

References
----------
- Adobe Systems 1992. *TIFF Revision 6.0*, sections 9 (PackBits), 13 (LZW), 14 (Differencing
  Predictor).
- Adobe Systems 2002. *Adobe Photoshop TIFF Technical Note 2* (Deflate) and *Technical Note 3*
  (floating point predictor, 2005).
- Deutsch, P., Gailly, J.-L. 1996. RFC 1950, "ZLIB Compressed Data Format Specification 3.3".
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Iterator

import numpy as np

__all__ = ["DECOMPRESSORS", "undo_float_predictor", "undo_horizontal_predictor"]

#: Decompressed bytes a piece holds at most (but one LZW string), so that a strip or tile holds
#: about this much beyond the rows asked for.
PIECE_SIZE = 1 << 16

_CLEAR, _EOI = 256, 257
_MAX_CODES = 4096  # 12-bit codes


def none(pieces: Iterable[bytes]) -> Iterator[bytes]:
    """Compression 1: the bytes as they are."""
    yield from pieces


def deflate(pieces: Iterable[bytes]) -> Iterator[bytes]:
    """Compression 8 and 32946: one zlib stream."""
    z = zlib.decompressobj()
    try:
        for data in pieces:
            while data and not z.eof:
                out = z.decompress(data, PIECE_SIZE)
                data = z.unconsumed_tail
                if out:
                    yield out
        while not z.eof and (out := z.decompress(b"", PIECE_SIZE)):  # what the cap held back
            yield out
    except zlib.error as e:
        raise ValueError(f"corrupt Deflate data ({e})") from None


def packbits(pieces: Iterable[bytes]) -> Iterator[bytes]:
    """Compression 32773: a header byte ``n`` as a signed byte, then ``n + 1`` literal bytes
    (0 <= n <= 127) or one byte repeated ``1 - n`` times (-127 <= n <= -1); -128 is skipped."""
    tail = b""
    for piece in pieces:
        data = tail + piece
        out = bytearray()
        i, end = 0, len(data)
        while i < end:
            n = data[i]
            if n < 128:
                if i + 2 + n > end:
                    break  # the literal run goes on in the next piece
                out += data[i + 1 : i + 2 + n]
                i += 2 + n
            elif n > 128:
                if i + 1 >= end:
                    break
                out += data[i + 1 : i + 2] * (257 - n)
                i += 2
            else:
                i += 1
        tail = data[i:]
        if out:
            yield bytes(out)


def _widths(n: int) -> np.ndarray:
    """Bit widths of codes ``0 .. n - 1`` after a Clear: code ``j`` is read after ``j - 1``
    entries were added to the 258 of a cleared table (the first code adds none)."""
    table = np.minimum(258 + np.maximum(np.arange(n) - 1, 0), _MAX_CODES)
    return (9 + (table >= 511) + (table >= 1023) + (table >= 2047)).astype(np.int64)


_WIDTHS = _widths(2 * _MAX_CODES)  # from code 4096 on, all 12 bits


def _code_widths(done: int, n: int) -> np.ndarray:
    """Bit widths of the next ``n`` (at most 4096) codes after ``done`` codes since the last Clear."""
    start = min(done, _MAX_CODES)
    return _WIDTHS[start : start + n]


def _cut_codes(buf: np.ndarray, bit: int, widths: np.ndarray, bits_in: int) -> tuple[np.ndarray, np.ndarray]:
    """The codes of ``widths`` starting at bit ``bit`` of ``buf`` (padded with 3 zero bytes) that
    end within its first ``bits_in`` bits, and the bit after each."""
    ends = bit + np.cumsum(widths)
    n = int(np.searchsorted(ends, bits_in, side="right"))
    ends, widths = ends[:n], widths[:n]
    starts = ends - widths
    byte = starts >> 3
    three = (buf[byte].astype(np.int64) << 16) | (buf[byte + 1].astype(np.int64) << 8) | buf[byte + 2]
    codes = (three >> (24 - (starts & 7) - widths)) & ((1 << widths) - 1)
    return codes, ends


def _lzw_strings(codes: np.ndarray, first_new: int, budget: int) -> tuple[bytes, int]:
    """The bytes that codes ``first_new ..`` of one table (the codes from a Clear on, none of them
    Clear or EndOfInformation) stand for: as many codes ``m`` (at least one) as make at most
    ``budget`` bytes, and ``m``.

    Code ``j`` after a Clear adds entry ``258 + j - 1``: the string of code ``j - 1`` followed by
    the first byte of the string of code ``j``. So the string of code ``i`` is a literal byte
    (``code < 256``) or the string of code ``p = code - 258`` followed by the first byte of the
    string of code ``p + 1`` (``p + 1 <= i``; ``p + 1 == i`` is the case "KwKwK" of the
    specification). The strings form a tree over the codes (each a child of ``p``), and a string
    is its path from the root: depths, roots and ancestors come from pointer doubling, not from a
    loop over the codes.
    """
    n = codes.size
    i = np.arange(n)
    literal = codes < 256
    parent = np.where(literal, i, codes - 258)
    bad = ~literal & ((parent < 0) | (parent >= i))
    if bad.any():
        j = int(np.argmax(bad))
        raise ValueError(
            f"bad LZW code {int(codes[j])} (the table has {min(_MAX_CODES, 258 + max(j - 1, 0))} entries)"
        )
    # pointer doubling: each pass doubles the levels ``jump`` reaches up (a root is its own parent)
    depth = (~literal).astype(np.int64)
    jump = parent
    while True:
        depth = depth + depth[jump]
        higher = jump[jump]
        if np.array_equal(higher, jump):
            break
        jump = higher
    first = codes[jump]  # the root's literal byte
    last = np.where(literal, codes, first[np.minimum(parent + 1, n - 1)])
    length = depth[first_new:] + 1
    ends = np.cumsum(length)
    m = max(1, int(np.searchsorted(ends, budget, side="right")))
    length = length[:m]
    owner = np.repeat(i[first_new : first_new + m], length)
    # how many levels above its owner's node each byte's node is: the last byte is the owner's
    levels = np.repeat(np.cumsum(length), length) - 1 - np.arange(owner.size)
    node, ancestor = owner, parent  # ancestor: 2**b levels up at pass b
    for b in range(int(levels.max(initial=0)).bit_length()):
        node = np.where((levels >> b) & 1 == 1, ancestor[node], node)
        ancestor = ancestor[ancestor]
    return last[node].astype(np.uint8).tobytes(), m


def lzw(pieces: Iterable[bytes]) -> Iterator[bytes]:
    """Compression 5 (module docstring)."""
    table_codes = np.empty(0, dtype=np.int64)  # the codes since the last Clear that define entries
    done = 0  # codes read since the last Clear
    pending = b""  # input from the byte that holds the next code
    bit = 0  # of the next code in ``pending``
    source = iter(pieces)
    while True:
        piece = next(source, None)
        if piece is not None:
            pending = pending[bit >> 3 :] + piece
            bit &= 7
        buf = np.frombuffer(pending + b"\x00\x00\x00", dtype=np.uint8)
        while True:
            codes, ends = _cut_codes(buf, bit, _code_widths(done, _MAX_CODES), 8 * len(pending))
            if codes.size == 0:
                break
            if codes[0] == _CLEAR:
                table_codes, done, bit = table_codes[:0], 0, int(ends[0])
                continue
            if codes[0] == _EOI:
                return
            stop = np.flatnonzero((codes == _CLEAR) | (codes == _EOI))
            run = codes[: stop[0]] if stop.size else codes
            # the run's strings, a piece at a time: a run of long strings can stand for megabytes
            strings, m = _lzw_strings(np.concatenate([table_codes, run]), table_codes.size, PIECE_SIZE)
            yield strings
            table_codes = np.concatenate([table_codes, run[:m]])[: _MAX_CODES - 257]
            done += m
            bit = int(ends[m - 1])
            if m == run.size and stop.size and codes[m] == _CLEAR:  # the Clear that ends the run
                table_codes, done, bit = table_codes[:0], 0, int(ends[m])
        if piece is None:
            return  # no EndOfInformation code: the reader says whether rows are missing


#: Compression tag value -> (name, decompressor).
DECOMPRESSORS = {
    1: ("none", none),
    5: ("LZW", lzw),
    8: ("Deflate", deflate),
    32946: ("Deflate", deflate),
    32773: ("PackBits", packbits),
}


def undo_horizontal_predictor(samples: np.ndarray) -> np.ndarray:
    """Predictor 2 on rows of samples ``(rows, width, samples)`` of an unsigned integer type:
    running sums along each row, per sample, modulo ``2**bits`` (the type's own wrap-around)."""
    return np.cumsum(samples, axis=1, dtype=samples.dtype)


def undo_float_predictor(rows: np.ndarray, samples: int, size: int) -> np.ndarray:
    """Predictor 3 on rows of bytes ``(rows, width * samples * size)``: the rows' samples as
    big-endian bytes ``(rows, width * samples, size)``, to be viewed as floats of ``size`` bytes.

    A row's bytes are summed byte by byte, each with the byte ``samples`` places before it
    (modulo 256), and are then byte planes: plane ``b`` holds byte ``b`` of every sample, the
    most significant first.
    """
    n, row_bytes = rows.shape
    summed = np.cumsum(rows.reshape(n, row_bytes // samples, samples), axis=1, dtype=np.uint8)
    planes = summed.reshape(n, size, row_bytes // size)
    return np.ascontiguousarray(planes.transpose(0, 2, 1))
