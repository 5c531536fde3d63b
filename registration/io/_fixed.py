"""Fast text for millions of rows: every value in fixed-point decimals, formatted by a compiled
(numba) kernel on every core in one pass: runs of rows, each into its own region of one buffer
(:class:`RowText`; one pass, not a lengths pass and then the bytes at their offsets).

A column's decimals give it 9 significant digits at its largest magnitude (``%.9g`` of the
largest value, and the same absolute resolution for the rest), so a file in metres and one in
millimetres keep the same relative precision; ``np.savetxt`` / ``%`` formatting is far slower (figures in
docs/benchmarks.md, "Ten million points")."""

from __future__ import annotations

import math

import numpy as np

from scanqc.registration.kernels.cache import PARALLEL, find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

SIGNIFICANT = 9
MAX_SCALED = 1e17  # |value| x 10^decimals must stay an exact int64


@nb.njit(cache=True, inline="always")
def _put_digits(buf, o, u, nd, pairs):
    """The nd decimal digits of u (leading zeros included) at buf[o:o + nd], two at a time."""
    j = o + nd
    while j - o >= 2:
        q = u // 100
        r = u - q * 100
        buf[j - 2], buf[j - 1] = pairs[2 * r], pairs[2 * r + 1]
        u = q
        j -= 2
    if j > o:
        buf[o] = 48 + u % 10


@nb.njit(cache=True)
def _pairs():
    pairs = np.empty(200, np.uint8)  # "00" "01" ... "99"
    for t in range(100):
        pairs[2 * t], pairs[2 * t + 1] = 48 + t // 10, 48 + t % 10
    return pairs


@nb.njit(cache=True, inline="always")
def _integer_digits(u, d, p10):
    """Integer digits (at least one) of u / 10^d for 0 <= u < 10^18: comparisons with the powers of ten
    from 10^(d + 1) up (a part's coordinates have a few)."""
    n = d + 1
    while n < 18 and u >= p10[n]:
        n += 1
    return n - d


@nb.njit(cache=True, inline="always")
def _put_fixed(buf, o, u, d, pairs, p10):
    """u / 10^d in fixed point, d decimals and at least one integer digit, at buf[o:]; returns the offset
    after it. Written from its right end two digits at a time by constant divisions only (the integer
    part never needs u // 10^d, a division by a runtime value)."""
    ni = _integer_digits(u, d, p10)
    end = o + ni + (d + 1 if d > 0 else 0)
    j, k = end, d
    while k >= 2:
        q = u // 100
        r = u - q * 100
        j -= 2
        buf[j], buf[j + 1] = pairs[2 * r], pairs[2 * r + 1]
        u, k = q, k - 2
    if k == 1:
        q = u // 10
        j -= 1
        buf[j] = 48 + (u - q * 10)
        u = q
    if d > 0:
        j -= 1
        buf[j] = 46  # '.'
    _put_digits(buf, o, u, ni, pairs)
    return end


@nb.njit(cache=True, inline="always")
def _row(X, i, scales, decs, buf, o, pairs, p10, sep):
    """Row i's text at buf[o:]; returns the offset after its newline."""
    k = X.shape[1]
    for c in range(k):
        v = X[i, c]
        if v != v:  # (only where the caller allows NaN: RowText(..., nan=True))
            buf[o], buf[o + 1], buf[o + 2], buf[o + 3] = 110, 97, 110, sep if c < k - 1 else 10
            o += 4
            continue
        u = np.int64(abs(v) * scales[c] + 0.5)
        if v < 0 and u != 0:
            buf[o] = 45  # '-'
            o += 1
        o = _put_fixed(buf, o, u, decs[c], pairs, p10)
        buf[o] = sep if c < k - 1 else 10
        o += 1
    return o


@nb.njit(cache=True, parallel=True, nogil=True)
def _write_runs(X, scales, decs, step, cap, buf, used, sep):
    """Rows [r step, (r + 1) step) at buf[r cap:], their byte count in used[r]: one pass, no lengths first."""
    pairs = _pairs()
    p10 = np.empty(19, np.int64)
    p10[0] = 1
    for t in range(1, 19):
        p10[t] = p10[t - 1] * 10
    n = X.shape[0]
    for r in nb.prange(used.shape[0]):
        o = r * cap
        for i in range(r * step, min(n, (r + 1) * step)):
            o = _row(X, i, scales, decs, buf, o, pairs, p10, sep)
        used[r] = o - r * cap


@nb.njit(cache=True, nogil=True)
def _max_abs_columns(X):
    out = np.zeros(X.shape[1])
    for i in range(X.shape[0]):
        for c in range(X.shape[1]):
            a = abs(X[i, c])
            if not a <= out[c] and out[c] == out[c]:  # a NaN or inf stays (once NaN, always), as the checks after want
                out[c] = a
    return out


@nb.njit(cache=True, nogil=True)
def _max_abs_finite(X):
    """Each column's largest |value| over its values that are not NaN (inf stays: refused after)."""
    out = np.zeros(X.shape[1])
    for i in range(X.shape[0]):
        for c in range(X.shape[1]):
            a = abs(X[i, c])
            if a > out[c]:
                out[c] = a
    return out


def column_decimals(X: np.ndarray, *, nan: bool = False) -> list[int]:
    """:func:`decimals` of each column of an (N, k) array, in one compiled pass over its rows (the
    columns' strided max and min took ~0.1 s each at ten million rows); ``nan``: NaN values ignored."""
    X = np.asarray(X, dtype=np.float64)
    big = (_max_abs_finite(X) if nan else _max_abs_columns(X)) if len(X) else np.zeros(X.shape[1])
    return [_decimals_at(float(b)) for b in big]


def decimals(col: np.ndarray) -> int:
    """Decimals giving SIGNIFICANT digits at the column's largest magnitude (within int64's reach)."""
    return _decimals_at(max(abs(float(np.max(col))), abs(float(np.min(col)))) if len(col) else 0.0)  # no |col| copy


def _decimals_at(big: float) -> int:
    if not math.isfinite(big):
        raise ValueError("decimals takes a finite column")  # as format_rows says of its rows
    if big == 0.0:
        return 0
    d = SIGNIFICANT - int(math.floor(math.log10(big))) - 1
    while d > 0 and big * 10.0**d >= MAX_SCALED:
        d -= 1
    return int(np.clip(d, 0, 15))


def format_rows(X: np.ndarray, sep: str = ",", decs=None) -> np.ndarray:
    """The rows of a finite (N, k) array as text (uint8 ASCII, write it as it is): values joined by
    ``sep``, one line each; column c with ``decs[c]`` decimals (default: :func:`decimals` of the
    column; a file written in blocks passes the whole columns' so that every row has the same)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    if X.ndim != 2 or not np.all(np.isfinite(X)):
        raise ValueError("format_rows takes a finite 2-D array")
    if len(X) == 0:
        return np.zeros(0, np.uint8)
    if decs is None:
        decs = [decimals(X[:, c]) for c in range(X.shape[1])]
    return np.frombuffer(b"".join(RowText(decs, len(X), sep).pieces(X)), np.uint8)


class RowText:
    """Rows of finite (N, k) blocks as text, one compiled pass a block into one reused buffer (no
    lengths pass, no buffer per block): ``pieces(X)`` gives the block's text as consecutive pieces
    (write them in order): :func:`format_rows`, a block at a time into one buffer. ``nan``: NaN values
    are written ``nan`` (the rest must still be finite)."""

    RUNS = 64  # runs of rows a block is cut into (the threads share them out)

    def __init__(self, decs, rows: int, sep: str = ",", *, nan: bool = False) -> None:
        self.nan = nan
        self.decs = np.asarray(decs, dtype=np.int64)
        self.scales = 10.0 ** self.decs.astype(np.float64)
        self.step = max(1, -(-int(rows) // self.RUNS))
        self.cap = self.step * int(np.sum(22 + self.decs))  # a value: sign, <= 18 digits, point, decimals, separator
        self.buf = np.empty(self.cap * self.RUNS, np.uint8)
        self.used = np.zeros(self.RUNS, np.int64)
        self.sep = np.uint8(ord(sep))
        self.rows = self.step * self.RUNS

    def pieces(self, X: np.ndarray) -> list[memoryview]:
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.decs) or len(X) > self.rows:
            raise ValueError(f"RowText takes blocks of at most {self.rows} rows of {len(self.decs)} values")
        big = (_max_abs_finite(X) if self.nan else _max_abs_columns(X)) if len(X) else np.zeros(len(self.decs))
        if not np.all(np.isfinite(big)) or np.any(big * self.scales >= MAX_SCALED):
            raise ValueError("RowText takes finite values within their columns' decimals")
        self.used[:] = 0
        with PARALLEL:
            _write_runs(X, self.scales, self.decs, self.step, self.cap, self.buf, self.used, self.sep)
        view = memoryview(self.buf)
        return [view[r * self.cap : r * self.cap + int(u)] for r, u in enumerate(self.used) if u]
