"""Tolerances on supplemental geometry: a line element (a TRIMMED_CURVE in a CONSTRUCTIVE_GEOMETRY_REPRESENTATION,
named by the tolerance's GEOMETRIC_ITEM_SPECIFIC_USAGE, as NIST's CTC-05 places its straightness) is read from the
file and judged on the scan's points along it. Known answers: NIST CTC-01 with a straightness of 0.05 put on a line
across its bottom face and another on a boss's generatrix; the bottom face bowed along the line by a parabola of
sagitta 0.08 reads the bow's own minimum zone, in any pose of the scan; unbowed it reads the noise."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import InspectConfig, inspect, load_mesh
from scanqc.registration.cad import part21
from scanqc.registration.cad.supplemental import CurveElement, on_supplemental, sample_curve
from scanqc.registration.gdt.context import Context
from scanqc.registration.gdt.elements import judge_on_elements, strip
from scanqc.registration.gdt.lines import line_zone
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.statistics import Tolerance

from .partscan import sample
from .supplemental import generatrix_on_face, segment_on_face, with_line_element

NIST = Path(__file__).resolve().parents[2] / "shared" / "data" / "cad" / "nist_pmi"
CTC01 = NIST / "nist_ctc_01_asme1_ap242.stp"
pytestmark = pytest.mark.skipif(not CTC01.exists(), reason="NIST CTC-01 is in ../shared/data only")
BOW = 0.08


@pytest.fixture(scope="module")
def part(tmp_path_factory):
    base = load_mesh(CTC01)
    a, b = segment_on_face(base, 3, 5.0)  # across the bottom face (z = -50, holes and all)
    g0, g1 = generatrix_on_face(base, 4, 2.0)  # along a D100 boss
    tmp = tmp_path_factory.mktemp("supplemental")
    with_line_element(CTC01, tmp / "one.stp", a, b, 0.05)
    path = with_line_element(tmp / "one.stp", tmp / "two.stp", g0, g1, 0.05, trims="parameter")
    return load_mesh(path), a, b


def _scan(mesh, a, b, bow: float, seed: int):
    P, fid = sample(mesh, 200_000, noise=0.001, seed=seed)
    d, L = (b - a) / np.linalg.norm(b - a), float(np.linalg.norm(b - a))
    on = fid == 3
    t = np.clip((P[on] - a) @ d, 0, L)
    P[on, 2] -= 4 * bow * t * (L - t) / L**2  # outward is -z: the middle of the line stands out by the bow
    return P


def _motion(seed: int):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return R, rng.normal(scale=50.0, size=3)


@pytest.fixture(scope="module")
def flat(part):
    mesh, a, b = part
    return inspect(
        _scan(mesh, a, b, 0.0, 1), mesh, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0
    )


def test_the_tolerance_on_a_line_element_is_read_with_its_curve(part):
    mesh, a, b = part
    got = [t for t in mesh.brep.pmi.tolerances if t.elements]
    assert [(t.kind, t.tolerance, t.faces) for t in got] == [("straightness", 0.05, ())] * 2
    (line,) = got[0].elements
    assert line.kind == "line" and np.allclose(line.points, [a, b])
    assert len(got[1].elements[0].points) == 2  # trimmed by parameters: the same two ends
    for name in ("nist_ctc_01", "nist_ctc_02", "nist_ctc_03"):  # none of NIST's own tolerances is so placed
        assert on_supplemental(part21.parse((NIST / f"{name}_asme1_ap242.stp").read_text())) == []


def test_a_tolerance_written_in_another_unit_is_read_in_the_files(part, tmp_path):
    mesh, a, b = part
    path = with_line_element(CTC01, tmp_path / "inch.stp", a, b, 0.002, inch=True)  # 0.002 in on a mm part
    (got,) = on_supplemental(part21.parse(path.read_text()))
    assert got.value == pytest.approx(0.0508)


def test_an_unbowed_line_element_reads_the_noise(flat):
    rows = [c for c in flat.part.gdt if c.kind == "straightness"]
    assert len(rows) == 2 and all(c.verdict == "pass" for c in rows), [c.reason for c in rows]
    assert all(c.measured < 0.006 and "supplemental geometry" in c.reason for c in rows)


def test_a_bowed_line_element_reads_its_bow_in_any_pose(part):
    mesh, a, b = part
    R, t = _motion(7)
    P = _scan(mesh, a, b, BOW, 2) @ R.T + t
    r = inspect(P, mesh, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0)
    line, boss = [c for c in r.part.gdt if c.kind == "straightness"]
    ctx = Context(r.points_cad, r.deviations, r.part.features, mesh, Surface(mesh), r.scan_spacing, mesh.brep.pmi, 0.0)
    idx, along, why = strip(ctx, mesh.brep.pmi.tolerances[-2].elements[0])
    L = float(np.linalg.norm(b - a))
    s = np.clip(along, 0, L)
    truth = line_zone(s, 4 * BOW * s * (L - s) / L**2)  # the bow's own zone over the points' span
    assert not why and line.verdict == "fail"
    assert abs(line.measured - truth) < 0.004 and line.uncertainty < 0.003
    assert boss.verdict == "pass" and boss.measured < 0.006  # the boss is not bowed


def test_curves_off_the_part_or_not_straight_are_refused_with_their_reason(part, flat):
    mesh, a, b = part
    ctx = Context(
        flat.points_cad, flat.deviations, flat.part.features, mesh, Surface(mesh), flat.scan_spacing, mesh.brep.pmi, 0.0
    )
    tol = mesh.brep.pmi.tolerances[-2]
    lifted = CurveElement("line", "", (tuple(a + [0, 0, -20.0]), tuple(b + [0, 0, -20.0])))
    assert "does not lie on the part's surface" in judge_on_elements(replace(tol, elements=(lifted,)), ctx)[2]
    arc = CurveElement("polyline", "", (tuple(a), tuple((a + b) / 2 + [0, 30.0, 0]), tuple(b)))
    assert "not one" in judge_on_elements(replace(tol, elements=(arc,)), ctx)[2]
    assert "is not evaluated" in judge_on_elements(replace(tol, kind="flatness"), ctx)[2]
    assert "PLANE" in judge_on_elements(replace(tol, elements=(), unread=("PLANE",)), ctx)[2]
    bare = CurveElement("line", "", (tuple(a), tuple(a + (b - a) / np.linalg.norm(b - a))), bounded=False)
    v, _, note = judge_on_elements(replace(tol, elements=(bare,)), ctx)  # a bare LINE: its run on the face
    assert v is not None and v < 0.006, note


def test_circles_splines_and_polylines_are_sampled_on_the_curve():
    text = """DATA;
#1=CARTESIAN_POINT('',(0.,0.,0.));
#2=DIRECTION('',(0.,0.,1.));
#3=DIRECTION('',(1.,0.,0.));
#4=AXIS2_PLACEMENT_3D('',#1,#2,#3);
#5=CIRCLE('',#4,10.);
#6=TRIMMED_CURVE('',#5,(PARAMETER_VALUE(0.)),(PARAMETER_VALUE(90.)),.T.,.PARAMETER.);
#7=(CONVERSION_BASED_UNIT('DEGREE',#8)NAMED_UNIT(#9)PLANE_ANGLE_UNIT());
#10=CARTESIAN_POINT('',(0.,0.,0.));
#11=CARTESIAN_POINT('',(1.,2.,0.));
#12=CARTESIAN_POINT('',(3.,2.,0.));
#13=CARTESIAN_POINT('',(4.,0.,0.));
#14=B_SPLINE_CURVE_WITH_KNOTS('',3,(#10,#11,#12,#13),.UNSPECIFIED.,.F.,.F.,(4,4),(0.,1.),.UNSPECIFIED.);
#15=POLYLINE('',(#10,#11,#13));
#16=CARTESIAN_POINT('',(0.,-10.,0.));
#18=CARTESIAN_POINT('',(10.,0.,0.));
#17=TRIMMED_CURVE('',#5,(#16),(#18),.F.,.CARTESIAN.);
ENDSEC;"""
    ents = part21.parse(text)
    from scanqc.registration.cad.supplemental import angle_unit

    angle = angle_unit(ents)
    assert angle == pytest.approx(np.pi / 180)
    kind, Q, _ = sample_curve(ents, 6, angle)
    assert kind == "circle" and np.allclose(np.linalg.norm(Q, axis=1), 10.0)
    assert np.allclose(Q[0], [10, 0, 0]) and np.allclose(Q[-1], [0, 10, 0], atol=1e-9)
    kind, Q, _ = sample_curve(ents, 14, angle)
    assert kind == "b_spline" and np.allclose(Q[0], 0) and np.allclose(Q[-1], [4, 0, 0])
    assert np.allclose(Q[len(Q) // 2], [2, 1.5, 0], atol=0.05)  # the cubic's middle (1+3)*3/8, 2*6/8
    assert np.allclose(sample_curve(ents, 15, angle)[1], [[0, 0, 0], [1, 2, 0], [4, 0, 0]])
    _, Q, _ = sample_curve(ents, 17, angle)  # from (0, -10) to (10, 0) against the circle's sense: the long way
    assert np.allclose(np.linalg.norm(Q, axis=1), 10.0) and np.allclose(
        Q[[0, -1]], [[0, -10, 0], [10, 0, 0]], atol=1e-9
    )
    assert np.linalg.norm(Q - [-10.0, 0, 0], axis=1).min() < 0.2  # through (-10, 0): three quarters round
