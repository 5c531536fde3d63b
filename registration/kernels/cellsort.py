"""The counting sort that lays a :class:`.cells.CellGrid`'s points out by cell (compiled, numba): O(N), stable
(each cell's rows in their input order), in two cache-friendly passes split over the threads, or one serial
pass where the points fit in cache.
"""

from __future__ import annotations

import numpy as np

from scanqc.registration.kernels.cache import find_shipped
from scanqc.registration.kernels.jit import nb

find_shipped(__file__)

ONE_PASS = 1 << 16  # points under which one serial pass sorts them (the bunny's 40,000: 0.08 against 0.30 ms)


@nb.njit(cache=True)
def _sort_one_pass(P, cid, ncells):
    """:func:`_sort`'s result by one serial pass: count, running sum, place."""
    n = P.shape[0]
    count = np.zeros(ncells, np.int64)
    for i in range(n):
        count[cid[i]] += 1
    first = np.empty(ncells, np.int64)
    fill = np.empty(ncells, np.int64)
    run = 0
    for c in range(ncells):
        first[c] = run
        fill[c] = run
        run += count[c]
    order = np.empty(n, np.int64)
    S = np.empty((n, 3))
    for i in range(n):
        k = fill[cid[i]]
        fill[cid[i]] = k + 1
        order[k] = i
        S[k, 0], S[k, 1], S[k, 2] = P[i, 0], P[i, 1], P[i, 2]
    return first, count, order, S


@nb.njit(parallel=True, cache=True)
def _by_bucket(cid, shift, buckets, nchunks):
    """Pass one of :func:`_sort`: the rows grouped by their cell number's top bits (a few thousand buckets, so
    each thread's scatter writes to few places), each chunk of rows by its own thread; (start of each bucket,
    rows, their cell numbers); within a bucket the rows ascend, so pass two reads the points forward.)"""
    n = cid.shape[0]
    step = (n + nchunks - 1) // nchunks
    at = np.zeros((nchunks, buckets), np.int64)
    for ch in nb.prange(nchunks):
        for i in range(ch * step, min(n, (ch + 1) * step)):
            at[ch, cid[i] >> shift] += 1
    start = np.empty(buckets + 1, np.int64)
    run = 0
    for b in range(buckets):
        start[b] = run
        for ch in range(nchunks):
            c = at[ch, b]
            at[ch, b] = run
            run += c
    start[buckets] = run
    rows, cids = np.empty(n, np.int64), np.empty(n, np.int64)
    for ch in nb.prange(nchunks):
        fill = at[ch]
        for i in range(ch * step, min(n, (ch + 1) * step)):
            b = cid[i] >> shift
            j = fill[b]
            fill[b] = j + 1
            rows[j], cids[j] = i, cid[i]
    return start, rows, cids


@nb.njit(parallel=True, cache=True, nogil=True)
def _sort(P, cid, ncells, nchunks):
    """Counting sort of the points by cell number (0 .. ncells - 1) in two passes, the first by the number's
    top bits, the second within each bucket, whose points and output fit in cache: (first, count, order,
    sorted points), each cell's rows in their input order, as one serial pass would give them, but without a
    cache miss per point. Under :data:`ONE_PASS` points, one serial pass (all of it in cache)."""
    if P.shape[0] < ONE_PASS:
        return _sort_one_pass(P, cid, ncells)
    shift = 0
    while (ncells - 1) >> shift >= 4096:
        shift += 1
    buckets = ((ncells - 1) >> shift) + 1
    start, rows, cids = _by_bucket(cid, shift, buckets, nchunks)
    first = np.empty(ncells, np.int64)
    count = np.zeros(ncells, np.int64)
    order = np.empty(P.shape[0], np.int64)
    S = np.empty((P.shape[0], 3))
    for b in nb.prange(buckets):
        c0, c1 = b << shift, min(ncells, (b + 1) << shift)
        for j in range(start[b], start[b + 1]):
            count[cids[j]] += 1
        run = start[b]
        fill = np.empty(c1 - c0, np.int64)
        for c in range(c0, c1):
            first[c] = run
            fill[c - c0] = run
            run += count[c]
        for j in range(start[b], start[b + 1]):
            k = fill[cids[j] - c0]
            fill[cids[j] - c0] = k + 1
            i = rows[j]
            order[k] = i
            S[k, 0], S[k, 1], S[k, 2] = P[i, 0], P[i, 1], P[i, 2]
    return first, count, order, S
