"""Area datum targets read from the STEP file and simulated on the scan's points inside them: NIST CTC-02's
datum K is a circle target of diameter 85 (`PLACED_DATUM_TARGET_FEATURE('Datum Target.10', 'circle')`, its
`target diameter` and placement read from the file) on face 636, a disc of that same diameter. With the
target's diameter taken down to 40, a 0.3 mm bump at the disc's rim lies outside it: a datum simulated on the
whole face moves by the bump (its high point is the contact), the one on the target area stays."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scanqc.registration import InspectConfig, inspect, load_mesh
from scanqc.registration.gdt import datums as dat
from scanqc.registration.gdt.context import Context
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.statistics import Tolerance

from .partscan import sample

CTC02 = Path(__file__).resolve().parents[2] / "shared" / "data" / "cad" / "nist_pmi" / "nist_ctc_02_asme1_ap242.stp"
pytestmark = pytest.mark.skipif(not CTC02.exists(), reason="NIST CTC-02 is in ../shared/data only")


@pytest.fixture(scope="module")
def ctc02():
    return load_mesh(CTC02)


def test_the_circle_target_is_read_from_the_file(ctc02):
    (area,) = ctc02.brep.pmi.datums["K"].areas
    assert area.kind == "circle" and area.diameter == 85.0
    assert area.center == pytest.approx((0.0, 812.0, -140.0)) and abs(area.normal[1]) == pytest.approx(1.0)


def test_a_bump_outside_the_target_area_leaves_the_datum_alone(ctc02):
    P, fid = sample(ctc02, 150_000, noise=0.002, seed=3)
    on = np.flatnonzero(fid == 636)
    off = np.hypot(P[on, 0] - 0.0, P[on, 2] + 140.0)
    top = P[on[np.argmax(off)]]  # the point of the face farthest from the target's centre
    assert off.max() > 40.0
    near = np.linalg.norm(P[on] - top, axis=1)
    out = Surface(ctc02).outward_normals(np.array([[0.0, 812.0, -140.0]]))[0]
    P[on] += np.outer(0.3 * np.exp(-(near**2) / (2 * 3.0**2)), out)  # a 0.3 mm bump of excess material
    r = inspect(P, ctc02, config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"), seed=0)
    pmi = ctc02.brep.pmi
    k = pmi.datums["K"]
    small = replace(pmi, datums={**pmi.datums, "K": replace(k, areas=(replace(k.areas[0], diameter=40.0),))})
    ctx = Context(r.points_cad, r.deviations, r.part.features, ctc02, Surface(ctc02), r.scan_spacing, small, r.fit.rms)
    got = ctx.datum("K")
    assert got.ok
    nom, meas, _ = got.value
    n = nom.direction
    assert abs(float((meas.point - nom.point) @ n)) < 0.02  # the area's contact: noise only
    face_datum, _ = dat.simulate("plane", r.points_cad[on], {"point": nom.point, "normal": out})  # the whole face
    assert abs(float((face_datum.point - nom.point) @ n)) > 0.2  # the whole face's contact: the bump's top
