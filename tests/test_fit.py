"""Fitting against external reference data and known answers: NIST's least-squares reference pairs (every
pair agrees with NIST's fit to 1e-9 of the data's extent), invariance to point order, frame and unit, the
Chebyshev fits on lobed shapes whose zones and envelopes are known in closed form, their order
(inscribed <= least squares <= circumscribed), and the refusals of points that do not determine a shape."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bench.nist_l2 import KINDS, compare, read_ds, read_fit
from scanqc.registration import fit_shape
from scanqc.registration.transforms import random_rotation

from .test_cli import scanqc

NIST = Path(__file__).resolve().parents[1] / "samples" / "nist_l2"
PAIRS = sorted((k, p) for k in KINDS for p in (NIST / k).glob("*.ds"))


@pytest.mark.parametrize("kind, ds", PAIRS, ids=[p.stem for _, p in PAIRS])
def test_every_nist_reference_fit_is_matched(kind, ds):
    row = compare(kind, read_ds(ds), read_fit(ds.with_suffix(".fit")))
    assert row["passed"], row


@pytest.mark.parametrize(
    "shape, ds",
    [
        ("cylinder", "Cylinder/cyl14.ds"),
        ("cone", "Cone/con14.ds"),
        ("circle", "Circle3d/cir14.ds"),
        ("sphere", "Sphere/sph15.ds"),
    ],
)
def test_a_fit_moves_with_its_points_and_not_with_their_order_or_unit(shape, ds):
    rng = np.random.default_rng(7)
    P = read_ds(NIST / ds)
    f = fit_shape(P, shape)
    R, t, k = random_rotation(rng), rng.uniform(-500, 500, 3), 1 / 25.4  # another frame, inches
    Q = (P @ R.T + t)[rng.permutation(len(P))] * k
    g = fit_shape(Q, shape)
    ext = float(np.linalg.norm(np.ptp(P, axis=0)))
    point = "center" if "center" in f.parameters else "point"
    moved = (R @ f.parameters[point] + t) * k
    assert np.linalg.norm(g.parameters[point] - moved) <= 1e-9 * ext * k
    if "direction" in f.parameters or "normal" in f.parameters:
        key = "direction" if "direction" in f.parameters else "normal"
        c = abs(float((R @ f.parameters[key]) @ g.parameters[key]))
        assert c >= 1 - 1e-15 and (shape != "cone" or (R @ f.parameters[key]) @ g.parameters[key] > 0)
    assert g.parameters["radius"] == pytest.approx(f.parameters["radius"] * k, rel=1e-10)
    assert g.form == pytest.approx(f.form * k, rel=1e-7, abs=1e-12)


def _lobed(R=10.0, a=0.05, lobes=3, n=720, heights=None, seed=0):
    """A lobed circle (or cylinder: copies at ``heights``): radius R + a cos(3t) about the axis. With an odd
    number of lobes the centre stays put, so the minimum zone is 2a wide, the largest inscribed radius R - a,
    the smallest circumscribed R + a (closed form)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = R + a * np.cos(lobes * t)
    ring = np.c_[r * np.cos(t), r * np.sin(t), np.zeros(n)]
    P = ring if heights is None else np.vstack([ring + [0, 0, h] for h in heights])
    rng = np.random.default_rng(seed)
    return P @ random_rotation(rng).T + rng.uniform(-50, 50, 3)


@pytest.mark.parametrize("shape", ["circle", "cylinder"])
def test_lobed_envelopes_and_zone_are_the_closed_form(shape):
    P = _lobed(heights=None if shape == "circle" else np.linspace(0, 20, 15))
    lsq = fit_shape(P, shape)
    zone = fit_shape(P, shape, method="minimum-zone")
    inner = fit_shape(P, shape, method="max-inscribed")
    outer = fit_shape(P, shape, method="min-circumscribed")
    assert zone.form == pytest.approx(0.1, abs=1e-9) and zone.parameters["radius"] == pytest.approx(10.0, abs=1e-9)
    assert inner.parameters["radius"] == pytest.approx(9.95, abs=1e-9)
    assert outer.parameters["radius"] == pytest.approx(10.05, abs=1e-9)
    assert inner.parameters["radius"] <= lsq.parameters["radius"] <= outer.parameters["radius"]
    assert inner.residuals.min() >= -1e-12 and outer.residuals.max() <= 1e-12  # points outside / inside


def test_a_sphere_is_held_between_its_envelopes():
    rng = np.random.default_rng(3)
    U = rng.normal(size=(3000, 3))
    P = U / np.linalg.norm(U, axis=1)[:, None] * (5 + 0.01 * rng.uniform(-1, 1, (3000, 1))) + [1, 2, 3]
    lsq, zone = fit_shape(P, "sphere"), fit_shape(P, "sphere", method="minimum-zone")
    inner, outer = fit_shape(P, "sphere", method="max-inscribed"), fit_shape(P, "sphere", method="min-circumscribed")
    assert inner.parameters["radius"] <= lsq.parameters["radius"] <= outer.parameters["radius"]
    assert zone.form <= lsq.form + 1e-12 and 0.019 < zone.form <= 0.02
    assert inner.residuals.min() >= -1e-12 and outer.residuals.max() <= 1e-12


def test_the_smallest_circumscribed_circle_is_the_exhaustive_one():
    """Six points in a plane: the smallest circle holding them, found by trying every circle through two or
    three of them (the optimum always passes through two or three), equals the fitted envelope."""
    import itertools

    rng = np.random.default_rng(11)
    for _ in range(5):
        Q = rng.uniform(-1, 1, (6, 2))
        best = np.inf
        for k in (2, 3):
            for idx in itertools.combinations(range(6), k):
                S = Q[list(idx)]
                if k == 2:
                    c = S.mean(0)
                else:
                    A = 2 * (S[1:] - S[0])
                    if abs(np.linalg.det(A)) < 1e-12:
                        continue
                    c = np.linalg.solve(A, np.sum(S[1:] ** 2 - S[0] ** 2, axis=1))
                r = np.linalg.norm(S[0] - c)
                if np.all(np.linalg.norm(Q - c, axis=1) <= r + 1e-12):
                    best = min(best, r)
        P = np.c_[Q, np.zeros(6)]
        assert fit_shape(P, "circle", method="min-circumscribed").parameters["radius"] == pytest.approx(best, abs=1e-9)


def test_flatness_and_straightness_zones_of_known_width():
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 10, (400, 2))
    P = np.c_[xy, np.where(rng.random(400) < 0.5, 0.01, -0.01)] @ random_rotation(rng).T
    assert fit_shape(P, "plane", method="minimum-zone").form == pytest.approx(0.02, abs=1e-9)
    x = np.linspace(0, 10, 101)
    line2d = np.c_[x, np.where(np.arange(101) % 2, 0.005, -0.005), np.zeros(101)]  # two parallel lines 0.01 apart
    assert fit_shape(line2d, "line", method="minimum-zone").form == pytest.approx(0.01, abs=1e-9)
    t = np.linspace(0, 2 * np.pi, 101)
    line3d = np.c_[x, 0.005 * np.cos(7 * t), 0.005 * np.sin(7 * t)]  # on a cylinder of diameter 0.01 about x
    assert fit_shape(line3d, "line", method="minimum-zone").form == pytest.approx(0.01, abs=1e-9)


@pytest.mark.parametrize(
    "shape, points, code, words",
    [
        ("plane", np.c_[np.arange(5.0), 2 * np.arange(5.0), np.zeros(5)], "degenerate", "lie on a line"),
        ("sphere", np.c_[np.cos(np.arange(9.0)), np.sin(np.arange(9.0)), np.zeros(9)], "degenerate", "in a plane"),
        ("cylinder", np.random.default_rng(1).normal(size=(4, 3)), "too_few_points", "at least 5"),
        ("cone", np.c_[np.random.default_rng(2).uniform(0, 10, (50, 2)), np.zeros(50)], "degenerate", "in a plane"),
    ],
)
def test_points_that_do_not_determine_the_shape_fail_with_a_reason(shape, points, code, words):
    f = fit_shape(points, shape)
    assert not f.ok and f.problems[0].code == code and words in f.reason and not f.parameters


def test_a_flat_patch_is_no_cylinder_and_an_arc_has_no_inscribed_circle():
    rng = np.random.default_rng(4)
    patch = np.c_[rng.uniform(0, 10, (500, 2)), 0.02 * rng.uniform(-1, 1, 500)]  # the axis would lie along it
    f = fit_shape(patch, "cylinder")
    assert not f.ok and "bend less than their scatter" in f.reason
    arc = _lobed(a=0.0)[:150]  # 75 degrees of a circle
    assert fit_shape(arc, "circle").ok and not fit_shape(arc, "circle", method="max-inscribed").ok


def _cli(*args):
    return scanqc("fit", *args)


def test_the_cli_reads_nists_files_and_keeps_the_contract(tmp_path):
    p = _cli(NIST / "Cylinder" / "cyl14.ds", "--shape", "cylinder", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert set(d) >= {"shape", "method", "n", "parameters", "residuals", "form"}
    assert set(d["parameters"]) == {"point", "direction", "diameter", "radius"} and d["n"] == 413
    assert set(d["residuals"]) == {"rms", "min", "max"}
    ref = read_fit(NIST / "Cylinder" / "cyl14.fit")
    assert d["parameters"]["diameter"] == pytest.approx(ref[6], abs=1e-9)
    assert _cli(NIST / "Cylinder" / "cyl14.ds", "--shape", "plane", "--method", "max-inscribed").returncode == 2
    ring = tmp_path / "ring.xyz"  # points on a circle: no sphere is determined
    t = np.linspace(0, 6, 9)
    np.savetxt(ring, np.c_[np.cos(t), np.sin(t), np.zeros(9)])
    few = _cli(ring, "--shape", "sphere", "--json")
    assert few.returncode == 1 and json.loads(few.stdout)["problems"][0]["code"] == "degenerate"


def test_a_large_scan_is_searched_on_a_subset_and_polished_on_every_point():
    """300,000 points of a cylinder (R 10, 30 long, 0.005 noise): the direction search scores a regular subset,
    the winner is polished on every point, so the fit is the whole set's least squares (its radius to the
    noise's 1e-5) and takes well under the seconds a search over every point took."""
    rng = np.random.default_rng(0)
    t, z = rng.uniform(0, 2 * np.pi, 300_000), rng.uniform(0, 30, 300_000)
    P = np.c_[10 * np.cos(t), 10 * np.sin(t), z] + rng.normal(0, 0.005, (300_000, 3))
    f = fit_shape(P, "cylinder")
    assert f.ok and f.n == 300_000 and len(f.residuals) == 300_000
    assert f.parameters["radius"] == pytest.approx(10.0, abs=1e-4)
    assert abs(abs(f.parameters["direction"][2]) - 1) < 1e-8
    flat = fit_shape(P, "plane")  # a cylinder's points are no plane: its orientation about the axis is free
    assert not flat.ok and "do not lie on one" in flat.reason


def test_chebyshev_fits_carry_their_support_and_its_certificate():
    """Each zone or envelope names the points on its bounds, and is certified when the same fit over those
    points alone reaches the same value (no other point constrains it): a 3-lobed circle's zone touches its six
    lobe tips and valleys, its envelopes three points each; a least-squares circle passed off as the
    circumscribed one is not certified (the circle over its outermost points is smaller)."""
    from scanqc.registration.fit.shapes import _certificate

    P = _lobed()
    zone, inner, outer = (
        fit_shape(P, "circle", method=m) for m in ("minimum-zone", "max-inscribed", "min-circumscribed")
    )
    assert zone.certified and len(zone.support) == 6
    assert inner.certified and outer.certified and len(inner.support) == len(outer.support) == 3
    assert np.allclose(outer.residuals[list(outer.support)], 0.0, atol=1e-9)
    rng = np.random.default_rng(3)
    U = rng.normal(size=(3000, 3))
    S = U / np.linalg.norm(U, axis=1)[:, None] * (5 + 0.01 * rng.uniform(-1, 1, (3000, 1)))
    for m in ("minimum-zone", "max-inscribed", "min-circumscribed"):
        f = fit_shape(S, "sphere", method=m)
        assert f.certified and len(f.support) >= 4, (m, f.support)
    lsq = fit_shape(P, "circle")
    fake = dict(lsq.parameters)  # the least-squares circle, claimed as the circumscribed one
    res = lsq.residuals + lsq.parameters["radius"] - fake["radius"]
    _, certified = _certificate(P, "circle", "min-circumscribed", lsq.parameters, fake, res, float(np.ptp(res)))
    assert certified is False
    d = zone.to_dict()
    assert d["certified"] is True and len(d["support"]) == 6 and fit_shape(P, "circle").to_dict()["certified"] is None
