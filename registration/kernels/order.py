"""Summary statistics of millions of deviations without sorting or copying them (compiled, numba).

``np.percentile`` copies the whole array and partitions the copy; ``np.std`` and ``mean(d * d)``
make full-size temporaries. On ten million deviations that is ~0.4 s, most of it first touches of
fresh memory. Here: one pass gives the sums, extremes and band counts; an order statistic is found
by bucket selection: one histogram pass over [min, max], then the few values in the bucket that
holds the wanted rank are gathered and sorted. Bucket membership is a monotonic function of the
value, so the values of one bucket are exactly those between its smallest and largest member: a
bucket too full to gather is narrowed to that interval and histogrammed again. The results are
exactly numpy's (order statistics are values of the array; the interpolation is numpy's own).
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

BUCKETS = 1 << 16
GATHER = 1 << 16  # values of one bucket gathered and sorted at most; fuller buckets are narrowed
BLOCK = 4096  # partial sums of this many values: the error of a sum grows with n / BLOCK, not n


@nb.njit(cache=True)
def moments(d, lower, upper):
    """(sum, sum of squares, min, max, n above upper, n below lower, any NaN) in one pass."""
    s = ss = 0.0
    lo, hi = np.inf, -np.inf
    above = below = 0
    nan = False
    n = d.shape[0]
    for start in range(0, n, BLOCK):
        bs = bss = 0.0
        for i in range(start, min(n, start + BLOCK)):
            v = d[i]
            if v != v:
                nan = True
                continue
            bs += v
            bss += v * v
            lo = min(lo, v)
            hi = max(hi, v)
            above += v > upper
            below += v < lower
        s += bs
        ss += bss
    return s, ss, lo, hi, above, below, nan


@nb.njit(cache=True)
def centred_squares(d, mean):
    """Sum of (d - mean)^2 (numpy's two-pass variance, in blocks as above)."""
    s = 0.0
    n = d.shape[0]
    for start in range(0, n, BLOCK):
        b = 0.0
        for i in range(start, min(n, start + BLOCK)):
            x = d[i] - mean
            b += x * x
        s += b
    return s


@nb.njit(cache=True, inline="always")
def _bucket(v, lo, scale, nb_):
    k = int((v - lo) * scale)
    return min(max(k, 0), nb_ - 1)


@nb.njit(cache=True)
def _histogram(d, lo, hi, nb_):
    """Counts of the values in [lo, hi] per bucket, and how many are below lo."""
    counts = np.zeros(nb_, np.int64)
    scale = nb_ / (hi - lo)
    below = 0
    for v in d:
        if v < lo:
            below += 1
        elif v <= hi:
            counts[_bucket(v, lo, scale, nb_)] += 1
    return counts, below


@nb.njit(cache=True)
def _bucket_values(d, lo, hi, nb_, b, m):
    """The m values of [lo, hi] in bucket b, unsorted."""
    out = np.empty(m)
    scale = nb_ / (hi - lo)
    j = 0
    for v in d:
        if lo <= v <= hi and _bucket(v, lo, scale, nb_) == b:
            if j < m:
                out[j] = v
            j += 1
    return out


@nb.njit(cache=True)
def kth(d, lo, hi, r):
    """The r-th smallest value (0-based) of d, whose extremes are lo and hi (no NaN)."""
    while True:
        if not hi > lo or not np.isfinite(BUCKETS / (hi - lo)):
            if hi <= lo:
                return lo
            vals = _in_range(d, lo, hi)  # a range too narrow to divide: gathered whole
            vals.sort()
            k = r - _count_below(d, lo)
            if k < 0 or k >= vals.shape[0]:
                raise ValueError("the rank is outside [lo, hi]: lo and hi must bound the array")
            return vals[k]
        counts, below = _histogram(d, lo, hi, BUCKETS)
        rr = r - below
        if rr < 0 or rr >= counts.sum():
            raise ValueError("the rank is outside [lo, hi]: lo and hi must bound the array")
        b = 0
        while rr >= counts[b]:
            rr -= counts[b]
            b += 1
        vals = _bucket_values(d, lo, hi, BUCKETS, b, counts[b])
        if counts[b] <= GATHER:
            vals.sort()
            return vals[rr]
        nlo, nhi = vals.min(), vals.max()
        if nlo == lo and nhi == hi:  # every value in one bucket: it cannot narrow further
            vals.sort()
            return vals[rr]
        lo, hi = nlo, nhi


@nb.njit(cache=True)
def select(d, lo, hi, ranks):
    """The ranks-th smallest values (0-based) of d, whose extremes are lo and hi (no NaN): one
    histogram and one gathering pass for all ranks; a rank whose bucket is too full goes to kth."""
    out = np.empty(ranks.shape[0])
    if not hi > lo or not np.isfinite(BUCKETS / (hi - lo)):
        for j in range(ranks.shape[0]):
            out[j] = kth(d, lo, hi, ranks[j])
        return out
    if ranks.shape[0] and (ranks.min() < 0 or ranks.max() >= d.shape[0]):
        raise ValueError("ranks must be in [0, len(d))")
    counts, _ = _histogram(d, lo, hi, BUCKETS)
    cum = np.cumsum(counts)
    if cum[-1] != d.shape[0]:
        raise ValueError("lo and hi must be the array's min and max")
    bucket = np.searchsorted(cum, ranks, side="right")  # the bucket holding each rank
    slot = np.full(BUCKETS, -1, np.int64)
    total = 0
    for j in range(ranks.shape[0]):
        b = bucket[j]
        if counts[b] <= GATHER and slot[b] < 0:
            slot[b] = total
            total += counts[b]
    buf = np.empty(total)
    fill = slot.copy()
    scale = BUCKETS / (hi - lo)
    if total:
        for v in d:
            if not lo <= v <= hi:  # none when lo and hi are the extremes, as they must be
                continue
            k = _bucket(v, lo, scale, BUCKETS)
            if fill[k] >= 0 and fill[k] < slot[k] + counts[k]:
                buf[fill[k]] = v
                fill[k] += 1
    for j in range(ranks.shape[0]):
        b = bucket[j]
        if counts[b] > GATHER:
            out[j] = kth(d, lo, hi, ranks[j])
            continue
        seg = buf[slot[b] : slot[b] + counts[b]]
        if fill[b] >= 0:  # sorted once per bucket
            seg.sort()
            fill[b] = -1
        out[j] = seg[ranks[j] - (cum[b] - counts[b])]
    return out


@nb.njit(cache=True)
def _in_range(d, lo, hi):
    m = 0
    for v in d:
        m += lo <= v <= hi
    out = np.empty(m)
    j = 0
    for v in d:
        if lo <= v <= hi:
            out[j] = v
            j += 1
    return out


@nb.njit(cache=True)
def _count_below(d, lo):
    c = 0
    for v in d:
        c += v < lo
    return c


def percentiles(d: np.ndarray, q, *, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """``np.percentile(d, q)`` (linear interpolation) of a finite 1-D float64 array, without copying
    it; ``lo`` and ``hi``: its min and max when already known. NaN, or arrays small enough that
    numpy is as quick, go to numpy."""
    d = np.ascontiguousarray(d, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    n = d.size
    if n < 200_000 or d.ndim != 1:
        return np.percentile(d, q)
    if lo is None or hi is None:
        _, _, lo, hi, _, _, nan = moments(d, np.inf, -np.inf)
        if nan:
            return np.percentile(d, q)
    pos = q / 100.0 * (n - 1)
    below = np.floor(pos).astype(np.int64)
    ranks = np.unique(np.clip(np.concatenate([below, below + 1]), 0, n - 1))
    v = select(d, float(lo), float(hi), ranks)
    a = v[np.searchsorted(ranks, np.clip(below, 0, n - 1))]
    b = v[np.searchsorted(ranks, np.clip(below + 1, 0, n - 1))]
    t = pos - below
    diff = b - a
    return np.where(t >= 0.5, b - diff * (1 - t), a + diff * t)  # numpy's _lerp, term for term


@nb.njit(cache=True)
def _binned(d, edges):
    """np.histogram's counts over ``edges`` (uniform, from np.linspace), bin for bin: its index
    arithmetic and its corrections at the edges; values beyond the edges go into the end bins."""
    n = edges.shape[0] - 1
    first, last = edges[0], edges[n]
    denom = last - first
    counts = np.zeros(n, np.int64)
    for v in d:
        if v < first:
            counts[0] += 1
        elif v > last:
            counts[n - 1] += 1
        elif v == v:  # (NaN: not counted, as by numpy)
            i = int((v - first) / denom * n)
            if i == n:
                i -= 1
            if v < edges[i]:
                i -= 1
            if v >= edges[i + 1] and i != n - 1:
                i += 1
            counts[i] += 1
    return counts


def histogram_clipped(d: np.ndarray, lo: float, hi: float, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """(counts, edges): ``np.histogram(d, bins, range=(lo, hi))`` with the values below ``lo`` added
    to the first bin and those above ``hi`` to the last, in one compiled pass (numpy: a histogram
    and two counting passes, ~0.1 s for ten million values; this ~0.03 s)."""
    d = np.ascontiguousarray(d, dtype=np.float64).reshape(-1)
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo) or bins < 1:
        raise ValueError("the histogram needs finite lo < hi and at least one bin")
    edges = np.linspace(lo, hi, bins + 1)
    return _binned(d, edges), edges
