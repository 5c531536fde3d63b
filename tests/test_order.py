"""scanqc.registration.kernels.order: the deviations' statistics without sorting or copying them, exactly numpy's."""

import numpy as np
import pytest

from scanqc.registration.inspection.statistics import Tolerance, statistics
from scanqc.registration.kernels import order as _order

Q = [0.0, 0.5, 5, 37.3, 50, 95, 99.5, 100]


def _cases():
    rng = np.random.default_rng(7)
    yield "normal", rng.normal(0, 0.05, 1_000_000)
    yield "ties", np.round(rng.normal(0, 1, 400_000), 1)  # few distinct values: full buckets
    yield "constant", np.full(300_000, 2.5)
    yield "two values", np.r_[np.zeros(250_000), np.ones(90_000)]
    yield (
        "a few far outliers",
        np.r_[rng.normal(0, 1e-9, 300_000), rng.normal(0, 1e6, 5)],
    )  # one bucket holds nearly all
    yield "subnormal span", np.r_[np.full(300_000, 1e-310), 2e-310, 3e-310]  # a range too narrow to divide
    yield "huge span", np.r_[rng.normal(0, 1, 300_000), -1.5e308, 1.5e308]  # max - min overflows
    yield "unsorted ramp", rng.permutation(np.arange(250_001, dtype=np.float64))


@pytest.mark.parametrize("name,d", list(_cases()), ids=[c[0] for c in _cases()])
def test_percentiles_are_numpys_exactly(name, d):
    np.testing.assert_array_equal(_order.percentiles(d, Q), np.percentile(d, Q))


def test_order_statistics_are_the_sorted_values():
    d = np.random.default_rng(3).standard_t(2, 300_000)  # heavy tails
    s = np.sort(d)
    ranks = np.array([0, 1, 17, 150_000, 299_998, 299_999], np.int64)
    np.testing.assert_array_equal(_order.select(d, float(s[0]), float(s[-1]), ranks), s[ranks])
    for r in (0, 5, 123_456, 299_999):
        assert _order.kth(d, float(s[0]), float(s[-1]), r) == s[r]


def test_statistics_match_numpy_on_a_million_deviations():
    rng = np.random.default_rng(11)
    d = np.r_[rng.normal(0.01, 0.04, 1_000_000), rng.uniform(-0.5, 0.5, 3000)]
    unc = rng.random(d.size) < 0.02
    tol = Tolerance(0.08, -0.06)
    s = statistics(d, tol, uncertain=unc)
    assert s.n == d.size and s.min == d.min() and s.max == d.max()
    assert (s.p05, s.p50, s.p95) == tuple(np.percentile(d, [5, 50, 95]))
    assert s.mean == pytest.approx(d.mean(), rel=1e-12) and s.std == pytest.approx(d.std(), rel=1e-12)
    assert s.rms == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-12)
    above, below = d > tol.upper, d < tol.lower
    assert s.above_pct == pytest.approx(100 * above.mean()) and s.below_pct == pytest.approx(100 * below.mean())
    assert s.within_tolerance_pct == pytest.approx(100 * np.mean(~above & ~below))
    assert s.sign_uncertain_pct == pytest.approx(100 * unc.mean())


def test_nan_deviations_are_refused_not_summarised():
    d = np.r_[np.zeros(10), np.nan]
    with pytest.raises(Exception, match="NaN"):
        statistics(d, Tolerance.symmetric(0.1))
    assert np.isnan(_order.percentiles(np.r_[np.zeros(300_000), np.nan], [50])).all()  # numpy's answer


def test_bounds_that_are_not_the_extremes_are_refused_not_read_past():
    d = np.random.default_rng(1).normal(size=300_000)
    with pytest.raises(ValueError, match="min and max"):
        _order.select(d, -1.0, 1.0, np.array([5], np.int64))
    with pytest.raises(ValueError, match="bound"):
        _order.kth(d, -1.0, 1.0, 299_990)
    with pytest.raises(ValueError, match="ranks"):
        _order.select(d, float(d.min()), float(d.max()), np.array([300_000], np.int64))


@pytest.mark.parametrize("case", ["normal", "ties on edges", "ramp", "narrow range", "with NaN"])
def test_the_clipped_histogram_is_numpys_bin_for_bin(case):
    from scanqc.registration.kernels.order import histogram_clipped

    rng = np.random.default_rng(11)
    d, lo, hi, bins = {
        "normal": (rng.normal(size=300_000), -2.0, 2.0, 120),
        "ties on edges": (np.round(rng.normal(size=300_000), 2), -1.0, 1.0, 50),  # values on the edges
        "ramp": (np.linspace(-1, 1, 100_001), -1.0, 1.0, 7),
        "narrow range": (rng.normal(size=300_000), -0.31, 0.07, 120),
        "with NaN": (np.r_[rng.normal(size=1000), np.nan], -1.0, 1.0, 9),
    }[case]
    counts, edges = histogram_clipped(d, lo, hi, bins)
    ref, ref_edges = np.histogram(d[np.isfinite(d)], bins=bins, range=(lo, hi))
    ref[0] += np.count_nonzero(d < lo)
    ref[-1] += np.count_nonzero(d > hi)
    assert np.array_equal(counts, ref) and np.array_equal(edges, ref_edges)
    with pytest.raises(ValueError):
        histogram_clipped(d, 1.0, 1.0, bins)
