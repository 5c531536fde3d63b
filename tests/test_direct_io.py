"""scanqc.registration.io.direct.BigFile: the bytes written are the bytes given, whatever the pieces, the
buffer's size or the file system's answer to direct I/O."""

import errno
import os

import numpy as np
import pytest

from scanqc.registration.io import direct
from scanqc.registration.io.direct import ALIGN, BigFile, open_output


def _pieces(rng, n=150):
    """Pieces of every awkward size: empty, one byte, just under and over a block, several blocks."""
    sizes = list(rng.integers(0, 3 * ALIGN, n)) + [0, 1, ALIGN - 1, ALIGN, ALIGN + 1, 5 * ALIGN + 3]
    return [rng.integers(0, 256, int(k), dtype=np.uint8) for k in sizes]


@pytest.mark.parametrize("buffer", [ALIGN, 3 * ALIGN, 1 << 20])
def test_the_file_holds_exactly_what_was_written(tmp_path, rng, buffer):
    pieces = _pieces(rng)
    with BigFile(tmp_path / "out.bin", buffer=buffer) as f:
        for p in pieces:
            f.write(p)
        f.write(b"tail bytes")  # bytes objects too
    assert (tmp_path / "out.bin").read_bytes() == b"".join(p.tobytes() for p in pieces) + b"tail bytes"


def test_a_file_system_refusing_direct_io_gets_the_same_bytes_buffered(tmp_path, rng, monkeypatch):
    real_open = os.open

    def no_direct(path, flags, *a):
        if flags & getattr(os, "O_DIRECT", 0):
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_open(path, flags, *a)

    monkeypatch.setattr(os, "open", no_direct)
    pieces = _pieces(rng)
    with BigFile(tmp_path / "out.bin", buffer=2 * ALIGN) as f:
        assert not f.direct
        for p in pieces:
            f.write(p)
    assert (tmp_path / "out.bin").read_bytes() == b"".join(p.tobytes() for p in pieces)


@pytest.mark.skipif(not hasattr(os, "O_DIRECT"), reason="no direct I/O on this system")
def test_a_direct_write_refused_midway_goes_on_buffered(tmp_path, rng, monkeypatch):
    import fcntl

    real_write, refused = os.write, []

    def refuse_direct(fd, data):  # as a file system would: EINVAL for direct I/O only
        if fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_DIRECT:
            refused.append(len(data))
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", refuse_direct)
    pieces = _pieces(rng)
    with BigFile(tmp_path / "out.bin", buffer=ALIGN) as f:
        assert f.direct
        for p in pieces:
            f.write(p)
        assert not f.direct
    assert refused and (tmp_path / "out.bin").read_bytes() == b"".join(p.tobytes() for p in pieces)


def _timed_ways(tmp_path, rng, monkeypatch, cost):
    """Write with a stand-in clock on which a block costs ``cost(direct, k)`` (the k-th write):
    the ways the blocks went, in order."""
    import fcntl

    real_write, ways, now = os.write, [], [0.0]

    def write(fd, data):
        ways.append(bool(fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_DIRECT))
        now[0] += cost(ways[-1], len(ways))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", write)
    monkeypatch.setattr(direct, "_clock", lambda: now[0])
    pieces = _pieces(rng, n=300)
    with BigFile(tmp_path / "out.bin", buffer=ALIGN) as f:
        for p in pieces:
            f.write(p)
    assert (tmp_path / "out.bin").read_bytes() == b"".join(p.tobytes() for p in pieces)
    return ways[:-1]  # the tail goes through the cache whatever was chosen


@pytest.mark.skipif(not hasattr(os, "O_DIRECT"), reason="no direct I/O on this system")
@pytest.mark.parametrize("buffered_s, direct_s, chosen", [(0.5, 0.1, True), (0.1, 0.5, False)])
def test_blocks_go_the_way_that_took_less_time(tmp_path, rng, monkeypatch, buffered_s, direct_s, chosen):
    """The first block through the cache, the second directly, then mostly the quicker way (a slow
    disk: the cache; a host that backs cache pages slowly: direct), the other tried now and then."""
    ways = _timed_ways(tmp_path, rng, monkeypatch, lambda d, k: direct_s if d else buffered_s)
    rest = ways[2:]
    assert ways[:2] == [False, True] and len(rest) > 3 * direct.EXPLORE
    assert rest.count(chosen) >= len(rest) * (direct.EXPLORE - 2) / direct.EXPLORE and (not chosen) in rest


@pytest.mark.skipif(not hasattr(os, "O_DIRECT"), reason="no direct I/O on this system")
def test_the_choice_follows_a_cache_that_turns_slow(tmp_path, rng, monkeypatch):
    """A cache cheap for its first blocks (pages just freed) and dear after them: the write moves to
    direct I/O and stays there."""
    ways = _timed_ways(tmp_path, rng, monkeypatch, lambda d, k: 0.2 if d else (0.05 if k < 8 else 1.0))
    assert ways[2] is False and ways[-3 * direct.EXPLORE :].count(True) >= 3 * (direct.EXPLORE - 1)


def test_small_outputs_are_plain_files_and_big_ones_direct(tmp_path, monkeypatch):
    with open_output(tmp_path / "small.bin", 1000) as f:
        assert not isinstance(f, BigFile)
        f.write(b"x")
    monkeypatch.setattr(direct, "DIRECT_MIN", 10)
    with open_output(tmp_path / "big.bin", 1000) as f:
        assert isinstance(f, BigFile)
        f.write(b"y" * 5000)
    assert (tmp_path / "small.bin").read_bytes() == b"x" and (tmp_path / "big.bin").read_bytes() == b"y" * 5000


def test_an_unwritable_place_is_an_error_not_a_silent_nothing(tmp_path):
    with pytest.raises(OSError):
        BigFile(tmp_path / "no such folder" / "out.bin")


def test_the_reports_big_files_are_the_same_bytes_either_way(tmp_path, rng, monkeypatch):
    """deviations.csv and deviation.ply written directly (as a 10 M-point map is) and buffered."""
    import scanqc.app.report.writers as W
    from scanqc.registration.inspection.statistics import Tolerance

    P, dev = rng.uniform(-80.0, 80.0, (30000, 3)), rng.normal(0, 0.05, 30000)
    unc, tol = rng.random(30000) < 0.1, Tolerance.symmetric(0.1)
    monkeypatch.setattr(W, "BLOCK", 7000)
    for how, least in (("plain", 1 << 62), ("direct", 0)):
        monkeypatch.setattr(direct, "DIRECT_MIN", least)
        W.write_csv(tmp_path / f"{how}.csv", P, dev)
        W.write_ply(tmp_path / f"{how}.ply", P, dev, unc, tol)
    for ext in ("csv", "ply"):
        assert (tmp_path / f"plain.{ext}").read_bytes() == (tmp_path / f"direct.{ext}").read_bytes()


@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("more", [[], [("deformation", "<f4")]])
def test_packed_ply_records_are_the_fields_and_colours_numpy_gives(double, more):
    from scanqc.app.report.figures import deviation_colors_u8
    from scanqc.registration.inspection.statistics import Tolerance
    from scanqc.registration.io._records import pack_records, record_dtype

    rng = np.random.default_rng(5)
    n = 5000
    P = rng.normal(size=(n, 3)) * 1e3
    tol = Tolerance(0.1, -0.05)
    dev = np.r_[rng.normal(0, 0.15, n - 4), -0.2, 0.2, -0.25, 0.3]  # the colour range's ends and beyond it
    unc = rng.random(n) < 0.1
    from scanqc.app.report.figures import GREY, color_range, colormap

    lo, hi = color_range(tol)
    cmap = colormap(tol, lo, hi)
    lut = np.round(cmap(np.arange(cmap.N))[:, :3] * 255).astype(np.uint8)
    dt = record_dtype(double, "deviation", "sign_uncertain", more)
    out = np.empty(n + 7, dt)
    rows = pack_records(P, dev, unc, lut, np.round(GREY * 255).astype(np.uint8), lo, hi, out)
    ref = np.empty(n, dt)
    ref["x"], ref["y"], ref["z"] = P.T
    ref["red"], ref["green"], ref["blue"] = deviation_colors_u8(dev, tol).T
    ref["deviation"], ref["sign_uncertain"] = dev, unc
    if more:
        rows["deformation"] = ref["deformation"] = dev * 2
    assert len(rows) == n and rows.tobytes() == ref.tobytes()


def test_fixed_point_rows_spell_every_digit():
    """format_rows (two digits at a time) against the same rounding spelt out in Python, over
    magnitudes from 0 to 1e9, both signs, 0 to 15 decimals; column_decimals is decimals per column."""
    from scanqc.registration.io._fixed import RowText, column_decimals, decimals, format_rows

    rng = np.random.default_rng(9)
    X = rng.normal(size=(4000, 4)) * 10.0 ** rng.integers(-6, 10, size=(4000, 4))
    X[:4] = [[0.0, -0.0, 1e-12, -1e-12], [99.995, -0.5, 100.0, 1e9], [5e-7, -5e-7, 0.99999999, 9.5], [1, 22, 333, 4444]]
    assert column_decimals(X) == [decimals(X[:, c]) for c in range(4)]
    for decs in ([0, 3, 7, 15], [2, 0, 1, 9], column_decimals(X)):
        decs = [
            min(d, 15) if max(abs(X[:, c].max()), abs(X[:, c].min())) * 10.0**d < 1e17 else 0
            for c, d in enumerate(decs)
        ]
        text = format_rows(X, decs=decs).tobytes().decode("ascii").splitlines()

        def spelt(v, d):
            u = int(np.int64(abs(v) * 10.0**d + 0.5))
            ip, fp = divmod(u, 10**d)
            return ("-" if v < 0 and u else "") + str(ip) + (f".{fp:0{d}d}" if d else "")

        assert text == [",".join(spelt(v, d) for v, d in zip(row, decs)) for row in X]
        one = RowText(decs, 1500)  # blocks of 1,500 rows cut into runs, the buffer reused: the same text, in order
        pieces = b"".join(bytes(p) for s in range(0, len(X), 1500) for p in one.pieces(X[s : s + 1500]))
        assert pieces.decode("ascii").splitlines() == text


def test_row_text_refuses_what_its_buffer_cannot_hold():
    from scanqc.registration.io._fixed import RowText

    text = RowText([2, 2], 10)
    with pytest.raises(ValueError):
        text.pieces(np.zeros((text.rows + 1, 2)))  # more rows than it was made for
    with pytest.raises(ValueError):
        text.pieces(np.array([[1.0, 2e15]]))  # beyond the column's decimals: more digits than the buffer allows
    for bad in ([[1.0, np.nan]], [[1.0, np.nan], [1.0, 2.0]], [[np.inf, 0.0], [1.0, 2.0]]):  # not only in the last row
        with pytest.raises(ValueError):
            text.pieces(np.array(bad))
    assert b"".join(bytes(p) for p in text.pieces(np.array([[1.0, -2.5], [0.125, 3.0]]))) == b"1.00,-2.50\n0.13,3.00\n"


def test_packing_into_a_short_block_is_refused():
    from scanqc.registration.io._records import pack_records, record_dtype

    with pytest.raises(ValueError, match="at least N rows"):
        pack_records(
            np.zeros((5, 3)),
            np.zeros(5),
            np.zeros(5, bool),
            np.zeros((4, 3), np.uint8),
            np.zeros(3, np.uint8),
            -1.0,
            1.0,
            np.empty(4, record_dtype(False, "deviation", "sign_uncertain")),
        )
