"""The UI's state and actions without a browser: the same request models and library calls the
panels run, checked on the real samples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanqc.app.requests import InspectRequest, StitchRequest, build
from scanqc.app.ui import actions
from scanqc.app.ui.state import WorkspaceState, safe_filename
from scanqc.registration import ParameterError, load, load_mesh
from scanqc.registration.transforms import apply, exp_se3, pose_error

from .conftest import BUNNY, SAMPLES

SCAN, CAD = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"


@pytest.fixture(scope="module")
def inspected():
    st = WorkspaceState()
    cad = st.add(load_mesh(CAD), name=CAD.name)
    scan = st.add(load(SCAN), name=SCAN.name)
    req = build(InspectRequest, tolerance=0.004, scan_units="inch", cad_units="inch", range=0.008)
    r = actions.inspect_items(st, scan, cad, req)
    return st, scan, cad, r


def test_names_are_unique_and_files_cannot_choose_a_path():
    st = WorkspaceState()
    a = st.add(load(BUNNY / "bun000.ply"), name="bun.ply")
    b = st.add(load(BUNNY / "bun045.ply"), name="bun.ply")
    assert (a.name, b.name) == ("bun.ply", "bun.ply (2)") and st.names("cloud") == ["bun.ply", "bun.ply (2)"]
    assert a.color != b.color and st.names("mesh") == []
    assert safe_filename("../../etc/pass wd") == "pass_wd" and safe_filename("..") == "upload"
    with pytest.raises(ParameterError):
        st.by_name("nothing")


def test_a_scan_over_the_display_budget_is_drawn_as_a_seeded_subset_of_its_own_points():
    cloud = load(BUNNY / "bun000.ply")  # 40,256 points
    st, again, roomy = WorkspaceState(display_points=10_000), WorkspaceState(display_points=10_000), WorkspaceState()
    a, b, c = (w.add(cloud, name="bun.ply") for w in (st, again, roomy))
    assert len(a.display_idx) == 10_000 and len(np.unique(a.display_idx)) == 10_000
    assert np.array_equal(a.display_idx, b.display_idx)  # seeded: the same points every time
    assert np.array_equal(c.display_idx, np.arange(len(cloud.points)))  # under the budget: every point


def test_undo_walks_back_every_move_and_forgets_a_removed_item():
    st = WorkspaceState()
    a = st.add(load(BUNNY / "bun000.ply"), name="a")
    b = st.add(load(BUNNY / "bun045.ply"), name="b")
    T1, T2 = exp_se3([0.1, 0, 0, 0.01, 0, 0]), exp_se3([0, 0.2, 0, 0, 0.02, 0])
    st.move(a, T1)
    st.move(a, T2)
    st.move(b, T1)
    assert st.undo() == [b] and np.allclose(b.T, np.eye(4))
    st.remove(b.id)
    assert st.undo() == [a] and np.allclose(a.T, T1)
    assert st.undo() == [a] and np.allclose(a.T, np.eye(4))
    assert st.undo() == [] and not st.history


def test_inspection_moves_the_scan_onto_the_cad_and_rejudges_at_once(inspected):
    st, scan, cad, r = inspected
    assert r.ok and r.verdict == "fail" and st.inspection is r and st.inspection_items == (scan.id, cad.id)
    assert np.allclose(scan.T, cad.T @ r.T_cad_scan) and len(st.history) == 1
    st.rejudge(build(InspectRequest, tolerance=0.01).tolerance_band(), 99.0)
    assert st.inspection.verdict == "pass" and st.inspection.deviations is r.deviations
    st.rejudge(r.tolerance, r.pass_pct)
    assert st.inspection.verdict == "fail"


def test_a_callout_lands_on_the_clicked_point_and_reaches_the_report(inspected, tmp_path):
    st, scan, _, r = inspected
    W = scan.world_points()
    k = int(np.argmax(W[:, 2]))  # the top of the part, seen from above
    origin = W[k] - st.world_origin + [0.0, 0.0, 10.0]
    c = actions.place_callout(st, origin, [0.0, 0.0, -1.0])
    assert c is not None and np.hypot(*(W[c.index, :2] - W[k, :2])) < 0.05
    assert c.deviation == pytest.approx(float(r.deviations[c.index]))
    assert actions.place_callout(st, origin + [1e3, 0, 0], [0.0, 0.0, -1.0]) is None  # a miss places nothing
    summ = actions.write_reports(st, tmp_path / "out", build(InspectRequest, tolerance=0.004, range=0.008))
    assert (tmp_path / "out" / "report.pdf").read_bytes()[:4] == b"%PDF"
    assert "callout 1" in (tmp_path / "out" / "report.html").read_text()
    assert summ["verdict"] == "fail"


def test_picked_pairs_align_exactly_and_need_three():
    st = WorkspaceState()
    a = st.add(load(BUNNY / "bun000.ply"), name="a")
    T = exp_se3([0.2, -0.1, 0.3, 0.02, 0.01, -0.03])
    P = a.world_points()[[10, 5000, 20000, 30000]]
    st.add_pick(P[0])
    st.add_pick(apply(T, P[:1])[0])
    with pytest.raises(ParameterError):
        actions.align_from_pairs(st, a)
    for p in P[1:]:
        assert st.wants_moving_pick()
        st.add_pick(p)
        st.add_pick(apply(T, p[None])[0])
    res = actions.align_from_pairs(st, a)
    assert res.max() < 1e-9 and st.pairs == []
    rot, tr = pose_error(a.T, T)  # (the angle from acos(trace) resolves ~1e-6 deg at best: the matrices say more)
    assert rot < 1e-5 and tr < 1e-9 and np.abs(np.asarray(a.T) - T).max() < 1e-11


def test_auto_alignment_and_stitch_move_the_scans_and_refuse_what_cannot_be_done(bunny_poses):
    st = WorkspaceState()
    a = st.add(load(BUNNY / "bun000.ply"), name="bun000.ply")
    b = st.add(load(BUNNY / "bun045.ply"), name="bun045.ply")
    r = actions.align_items(st, b, a, refine_only=False)
    truth = np.linalg.inv(bunny_poses["bun000.ply"]) @ bunny_poses["bun045.ply"]
    assert r.ok and pose_error(b.T, truth)[0] < 2.0
    with pytest.raises(ParameterError):
        actions.align_items(st, a, a, refine_only=True)
    st.undo()
    assert actions.stitchable(st) == []  # nothing is stitched unless ticked
    a.stitch = b.stitch = True
    out = actions.stitch_items(st, actions.stitchable(st), build(StitchRequest, fuse="none"))
    assert out.result.status == "ok" and out.moved and out.mesh is None
    assert pose_error(np.linalg.inv(a.T) @ b.T, truth)[0] < 2.0
    cad = st.add(load_mesh(CAD), name=CAD.name)
    assert cad not in actions.stitchable(st)  # a CAD (a mesh) is not a scan
    b.stitch = False  # unticked "Include in stitch"
    with pytest.raises(ParameterError, match="tick at least two scans"):
        actions.stitch_items(st, actions.stitchable(st), build(StitchRequest))


def test_one_callout_can_be_removed_and_the_rest_keep_their_order(inspected):
    st, scan, _, r = inspected
    st.clear_callouts()
    for k in (10, 20, 30):
        st.add_callout(k)
    st.remove_callout(2)
    assert [c.index for c in st.callouts] == [10, 30]
    assert [c.number for c in st.callouts] == [1, 3]  # the others keep their numbers
    assert st.add_callout(40).number == 4 and st.callouts[-1].note.startswith("callout 4")
    with pytest.raises(ParameterError, match="no callout #5"):
        st.remove_callout(5)
    with pytest.raises(ParameterError, match="no callout #2"):
        st.remove_callout(2)


def test_a_plain_scan_is_lit_by_its_normals_keeping_its_hue():
    from scanqc.app.ui import scene

    st = WorkspaceState()
    a = st.add(load(BUNNY / "bun000.ply"), name="a")
    P = a.cloud.points[a.display_idx] - a.origin
    rgb = scene.shaded(a, P).astype(float)
    lum = rgb.sum(axis=1) / np.sum(a.color)
    assert lum.min() >= 0.44 and lum.max() <= 1.0 and lum.std() > 0.05  # a depth cue, never black
    assert np.allclose(rgb / np.asarray(a.color, float), lum[:, None] / 1.0, atol=0.02)  # the hue is kept


def test_the_colour_range_never_hides_the_tolerance_band():
    from scanqc.app.report.figures import color_range
    from scanqc.registration.inspection.statistics import Tolerance

    assert color_range(Tolerance.symmetric(0.1), 0.3) == (-0.3, 0.3)
    lo, hi = color_range(Tolerance.symmetric(0.1), 0.05)  # a range narrower than the band: widened past it
    assert hi == pytest.approx(0.125) and lo == -hi
    assert color_range(Tolerance(0.2, -0.05)) == (-0.4, 0.4)


def test_survey_files_open_and_align_in_the_ui_far_from_the_origin(tmp_path, bunny_poses):
    """A LAZ and an E57 5e6 m from the origin: the UI's items keep float64 coordinates, show them about
    the workspace origin (float32 there loses nothing) and align as any cloud."""
    from scanqc.registration import PointCloud, save_points

    from .test_scanner_formats import FAR, write_e57

    save_points(
        tmp_path / "a.laz",
        PointCloud(
            load(BUNNY / "bun000.ply").points + FAR, None, None, "a", {"las_scale": [1e-5] * 3, "las_offset": list(FAR)}
        ),
    )
    write_e57(
        tmp_path / "b.e57", [(load(BUNNY / "bun045.ply").points, np.r_[np.c_[np.eye(3), FAR], [[0, 0, 0, 1]]], None)]
    )
    st = WorkspaceState()
    a = st.add(load(tmp_path / "a.laz"), name="a.laz")
    b = st.add(load(tmp_path / "b.e57"), name="b.e57")
    assert np.abs(a.cloud.points - FAR).max() < 1.0 and a.cloud.points.dtype == np.float64
    shown = (a.cloud.points - a.origin).astype(np.float32)
    assert np.abs(shown.astype(np.float64) + a.origin - a.cloud.points).max() < 1e-5  # what the scene draws
    r = actions.align_items(st, b, a, refine_only=False)
    truth = np.linalg.inv(bunny_poses["bun000.ply"]) @ bunny_poses["bun045.ply"]
    T = np.linalg.inv(np.r_[np.c_[np.eye(3), FAR], [[0, 0, 0, 1]]]) @ b.T @ np.r_[np.c_[np.eye(3), FAR], [[0, 0, 0, 1]]]
    assert r.ok and pose_error(T, truth)[0] < 2.0 and pose_error(T, truth)[1] < 0.002


def test_the_production_tab_saves_a_plan_runs_it_and_shows_its_trends(tmp_path, inspected):
    """What the Production tab's buttons run: the Inspect tab's settings saved as a plan (version raised
    when saved again), the plan run on the scan (results kept), the trends of the parts so far."""
    from scanqc.app.ui import production

    st, scan, cad, _ = inspected
    scan_file = tmp_path / "scan.ply"
    scan_file.write_bytes(SCAN.read_bytes())
    scan.path, cad.path = str(scan_file), str(CAD)
    req = build(
        InspectRequest, tolerance=0.004, scan_units="inch", cad_units="inch", features=False, part="S-0", range=0.05
    )
    f = production.save_plan(tmp_path / "plans", "bracket line", cad, req)
    kept = json.loads(f.read_text())["options"]
    assert "part" not in kept and "range" not in kept  # one part's serial and the screen's colours are no plan's
    assert production.plans(tmp_path / "plans") == {"bracket line": f}
    mark = st.inspection.points_cad[0]
    assert production.save_plan(tmp_path / "plans", "bracket line", cad, req, callouts=[("callout 1", mark)]) == f
    from scanqc.app.production.plan import read_plan

    plan = read_plan(f)
    assert plan.version == 2 and plan.options.tolerance == 0.004 and (f.parent / plan.cad).is_file()
    assert plan.callouts[0].name == "callout 1" and np.allclose(plan.callouts[0].point, mark)
    for part in ("S-1", "S-2", "S-3"):
        r, summ = production.run_plan(f, scan, tmp_path / "db", part=part)
        assert r.ok and summ["plan"]["part"] == part
    t = production.plan_trends(tmp_path / "db", "bracket line")
    assert [p["part"] for p in t["parts"]] == ["S-1", "S-2", "S-3"]
    assert "3 parts" in production.trends_text(t)
    assert "callout callout 1" in {c["name"] for c in t["characteristics"]}  # measured on every part
    with pytest.raises(ParameterError):
        scan.path = ""
        production.run_plan(f, scan, tmp_path / "db")


def test_a_pass_with_a_defect_beyond_the_band_says_how_far(inspected):
    """The demo passes at 99 % within +/-0.01 inch with a bump about twice that: the verdict says so next to it,
    in multiples of the limit; a band that holds every point says nothing more."""
    from scanqc.app.ui import scene
    from scanqc.registration import rejudge

    _, _, _, r = inspected
    passed = rejudge(r, build(InspectRequest, tolerance=0.01).tolerance_band(), pass_pct=99.0)
    assert passed.verdict == "pass"
    text = scene.excursion_text(passed)
    ratio = max(passed.stats.max / 0.01, -passed.stats.min / 0.01)
    assert ratio > 1.5 and f"{ratio:.1f}x the" in text and "passes on its share" in text, text
    assert text in scene.verdict_text(passed)
    wide = rejudge(r, build(InspectRequest, tolerance=1.0).tolerance_band())
    assert scene.excursion_text(wide) == "" and "Largest deviation" not in scene.verdict_text(wide)
