"""Sizes by the standard the drawing follows, with known answers: a three-lobed hole (radius R + a cos 3t) has
its largest inscribed diameter 2(R - a), its smallest circumscribed 2(R + a), and every two-point diameter
exactly 2R (an odd-lobed form's opposite points always sum to 2R: the reason two-point gauges miss it); on the
shipped NIST CTC-01 scan ASME's mating envelope of each hole lies under its least-squares size, and every size
names the method that gave it, in the JSON and the report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import InspectConfig, ParameterError, inspect, load_mesh, load_points
from scanqc.registration.fit import lsq
from scanqc.registration.gdt import sizes
from scanqc.registration.gdt.features import Feature
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import random_rotation

from .test_cli import scanqc

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
CAD = SAMPLES / "cad" / "nist_pmi" / "nist_ctc_01_asme1_ap242.stp"
SCAN = SAMPLES / "scans" / "nist_ctc_01_scan.ply"


def _lobed_hole(R=10.0, a=0.02):
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    r = R + a * np.cos(3 * t)
    P = np.vstack([np.c_[r * np.cos(t), r * np.sin(t), np.full(360, z)] for z in np.linspace(0, 15, 11)])
    rng = np.random.default_rng(2)
    M = random_rotation(rng)
    P = P @ M.T + rng.uniform(-100, 100, 3)
    fit = lsq.fit_cylinder(P, P.mean(0), M @ [0, 0, 1.0], 2 * R)  # started from the nominal, as a feature is
    return Feature("F1", "cylinder", (1,), {"internal": True}, np.arange(len(P)), fit), P


@pytest.mark.parametrize(
    "method, expect",
    [("max-inscribed", 19.96), ("min-circumscribed", 20.04), ("least-squares", 20.0), ("two-point", 20.0)],
)
def test_a_lobed_hole_measures_its_closed_form_by_each_method(method, expect):
    f, P = _lobed_hole()
    value, u, why, local = sizes.measure_diameter(f, P, method, 19.9, 20.1)
    assert why == "" and value == pytest.approx(expect, abs=1e-6) and u >= 0
    assert local == pytest.approx((20.0, 20.0), abs=1e-6)  # every two-point size of a 3-lobed form is 2R


def test_the_standard_sets_the_default_and_a_size_can_name_its_own():
    assert sizes.default_method("asme", True) == "max-inscribed"
    assert sizes.default_method("asme", False) == "min-circumscribed"
    assert sizes.default_method("iso", True) == "least-squares"
    with pytest.raises(ParameterError, match="NAME=METHOD"):
        InspectConfig(Tolerance.symmetric(0.1), size_methods=("diameter 1=calipers",))
    with pytest.raises(ParameterError, match="standard"):
        InspectConfig(Tolerance.symmetric(0.1), standard="din")


def test_asme_envelopes_on_the_nist_part_and_the_method_said_everywhere(tmp_path):
    cad, scan = load_mesh(CAD), load_points(SCAN)
    by = {}
    for std in ("iso", "asme"):
        cfg = InspectConfig(
            Tolerance.symmetric(0.1), scan_units="mm", standard=std, size_methods=("diameter 7=two-point",)
        )
        by[std] = {d.name: d for d in inspect(scan, cad, config=cfg, seed=0).part.dimensions}
    for name in ("diameter 1", "diameter 2", "diameter 3", "diameter 4"):  # holes
        iso, asme = by["iso"][name], by["asme"][name]
        assert iso.method == "least-squares" and asme.method == "max-inscribed"
        assert asme.measured < asme.local[0] <= iso.measured <= asme.local[1]  # inscribed <= every local size
    assert by["asme"]["diameter 7"].method == "two-point"  # named in the options: the plan's choice
    assert by["asme"]["diameter 7"].measured in by["asme"]["diameter 7"].local
    out = tmp_path / "out"
    p = scanqc(
        "inspect",
        SCAN,
        CAD,
        "--scan-units",
        "mm",
        "--tolerance",
        "0.1",
        "--standard",
        "asme",
        "--size-method",
        "diameter 7=two-point",
        "--out",
        out,
        "-q",
    )
    assert p.returncode == 0, p.stderr
    dims = {d["name"]: d for d in json.loads((out / "summary.json").read_text())["dimensions"]}
    assert dims["diameter 1"]["method"] == "max-inscribed" and dims["diameter 7"]["method"] == "two-point"
    assert "diameter 1 (max-inscribed)" in (out / "report.html").read_text()


def test_every_gdt_value_names_how_it_was_had():
    cfg = InspectConfig(Tolerance.symmetric(0.1), scan_units="mm")
    part = inspect(load_points(SCAN), load_mesh(CAD), config=cfg, seed=0).part
    methods = {g.name: g.method for g in part.gdt}
    assert methods["flatness 1"] == "minimum-zone after a low-pass over 16 points"
    assert methods["position 1"] == "zone about the simulated datums" and all(methods.values())


def test_limit_dimensions_are_read_as_their_limits():
    """CTC-01's diameters 5 and 6 are written as limits (`REPRESENTATION_ITEM('upper limit')` 35.2, `'lower
    limit'` 34.8 in the file), not as plus/minus values: read, they are judged like any other size."""
    dims = {d.name: d for d in load_mesh(CAD).brep.pmi.dimensions}
    for name in ("diameter 5", "diameter 6"):
        d = dims[name]
        assert d.value == 35.0 and d.lower == pytest.approx(0.2) and d.upper == pytest.approx(0.2)


@pytest.mark.parametrize("part", ["nist_ctc_01_asme1_ap242.stp", "nist_ctc_03_asme1_ap242.stp"])
def test_every_item_of_the_nist_parts_is_judged_on_a_dense_scan(part):
    """No characteristic is 'not evaluated' for a reason of reading the file or of how points are given to
    features: CTC-03's datum A is two coplanar faces (one plane), its datum holes B and C are 1.9 mm short
    (their middle points kept); only a dimension with no tolerance in the file stays unjudged, and it is
    measured all the same (at its nominal on a scan without error)."""
    from scanqc.registration.gdt.part import UNTOLERANCED

    from .partscan import sample

    cad = load_mesh(SAMPLES / "cad" / "nist_pmi" / part)
    P, _ = sample(cad, 400_000, noise=0.002, seed=1)
    r = inspect(P, cad, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0)
    out = [g for g in (*r.part.gdt, *r.part.dimensions) if g.verdict == "not evaluated"]
    assert all(g.reason == UNTOLERANCED for g in out), [(g.name, g.reason) for g in out]
    assert len(out) <= 1 and all(abs(g.measured - g.nominal) < 0.01 for g in out)


def test_a_widths_mating_envelopes_are_exact_and_move_with_the_part():
    """A slot 10 wide whose faces wave by 0.02 and 0.03 over whole periods (no tilt gains anything): its widest
    gauge between them is 10 - 0.05, its narrowest caliper around them 10 + 0.05, whatever the frame; on random
    faces the programme's optimum is at least as good as a fine search over the normal's tilt, and the least-squares
    width lies between the two."""
    rng = np.random.default_rng(4)
    x, y = np.meshgrid(np.linspace(-20, 20, 81), np.linspace(-5, 5, 11))
    x, y = x.ravel(), y.ravel()
    A = np.c_[x, y, 0.02 * np.cos(2 * np.pi * x / 10)]
    B = np.c_[x, y, 10 + 0.03 * np.cos(2 * np.pi * x / 8)]
    M, t = random_rotation(rng), rng.uniform(-100, 100, 3)
    move = lambda Q: Q @ M.T + t  # noqa: E731
    for P, Q, n in ((A, B, [0, 0, 1.0]), (move(A), move(B), M @ [0, 0, -1.0])):  # (either sense of the normal)
        assert sizes.envelope_width(P, Q, n, "max-inscribed")[0] == pytest.approx(9.95, abs=1e-9)
        assert sizes.envelope_width(P, Q, n, "min-circumscribed")[0] == pytest.approx(10.05, abs=1e-9)
    A = np.c_[rng.uniform(-20, 20, (300, 2)) * [1, 0.5], rng.normal(0, 0.01, 300)]
    B = np.c_[rng.uniform(-20, 20, (300, 2)) * [1, 0.5], 10 + rng.normal(0, 0.01, 300)]
    inner, outer = (
        sizes.envelope_width(A, B, [0, 0, 1], "max-inscribed")[0],
        sizes.envelope_width(A, B, [0, 0, 1], "min-circumscribed")[0],
    )
    tilts = np.linspace(-0.004, 0.004, 81)
    N = np.stack(np.meshgrid(tilts, tilts), -1).reshape(-1, 2)
    N = np.c_[N, np.ones(len(N))] / np.linalg.norm(np.c_[N, np.ones(len(N))], axis=1)[:, None]
    assert inner >= ((B @ N.T).min(0) - (A @ N.T).max(0)).max() - 1e-12
    assert outer <= ((B @ N.T).max(0) - (A @ N.T).min(0)).min() + 1e-12
    assert inner < B[:, 2].mean() - A[:, 2].mean() < outer
    assert sizes.envelope_width(A[:2], B, [0, 0, 1], "max-inscribed")[0] is None


@pytest.mark.parametrize("slot", [True, False])
def test_an_asme_width_is_its_mating_envelope_and_iso_keeps_least_squares(slot):
    """A width between two opposite planes in an inspection: ASME's default is the slot's widest gauge or the
    tab's narrowest caliper (said as the method), ISO's least squares; a plan's named method wins."""
    from types import SimpleNamespace

    from scanqc.registration.gdt.part import judge_dimension

    x, y = np.meshgrid(np.linspace(-20, 20, 40, endpoint=False), np.linspace(-5, 5, 11))  # whole periods
    A = np.c_[x.ravel(), y.ravel(), 0.02 * np.cos(2 * np.pi * x.ravel() / 10)]
    B = A * [1, 1, -1] + [0, 0, 10]  # B's wave the mirror of A's: the gap between them 10 -/+ 0.04
    X = np.r_[A, B]
    up = np.array([0, 0, 1.0]) * (1 if slot else -1)  # A's outward normal: into the slot, or out of the tab
    feats = {
        1: Feature(
            "F1",
            "plane",
            (1,),
            {"point": np.zeros(3), "normal": up},
            np.arange(len(A)),
            lsq.fit_plane(A, normal_hint=up),
        ),
        2: Feature(
            "F2",
            "plane",
            (2,),
            {"point": [0, 0, 10.0], "normal": -up},
            len(A) + np.arange(len(B)),
            lsq.fit_plane(B, normal_hint=-up),
        ),
    }
    dim = SimpleNamespace(name="width 1", kind="distance", value=10.0, lower=0.1, upper=0.1, faces=((1,), (2,)))
    for std, named in (("asme", None), ("iso", None), ("asme", "least-squares")):
        ctx = SimpleNamespace(X=X, standard=std, size_methods={"width 1": named} if named else {})
        ctx.features_of = lambda faces: [feats[f] for f in faces]
        row = judge_dimension(dim, ctx, "simple")
        if std == "iso" or named:
            assert row.method == "least-squares" and row.measured == pytest.approx(10.0, abs=1e-6)
        else:
            assert row.method == ("max-inscribed" if slot else "min-circumscribed")
            assert row.measured == pytest.approx(9.96 if slot else 10.04, abs=1e-9) and row.verdict == "pass"
