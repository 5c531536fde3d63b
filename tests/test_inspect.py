"""CAD-vs-scan inspection on synthetic scans of real CAD parts (known deviations) and on the real
bunny scans against the zippered reconstruction."""

from dataclasses import replace

import numpy as np
import pytest

from bench.synthetic import part_scan, raycast_scan
from scanqc.registration import InputError, InspectConfig, Mesh, inspect, load_mesh, load_points
from scanqc.registration.inspection.deviation import Surface
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import apply, invert, make_transform, random_rotation, read_stanford_conf

from .conftest import BUNNY, SAMPLES

TOL = 0.1  # mm


@pytest.fixture(scope="module")
def part():
    cad = load_mesh(SAMPLES / "cad" / "featuretype.STL")  # inches
    return Mesh(cad.vertices * 25.4, cad.faces, "featuretype (mm)")


@pytest.fixture(scope="module")
def scans(part):
    """A clean and a defective scan of the part (mm), their exact deviations, in a random pose."""
    rng = np.random.default_rng(7)
    P0, _ = raycast_scan(part, directions=[(-1, -0.6, -1.2)], spacing=0.5)
    centres = P0[rng.choice(len(P0), 5, replace=False)]
    defects = [
        (centres[0], 6.0, 0.45),
        (centres[1], 5.0, -0.35),
        (centres[2], 6.0, 0.3),
        (centres[3], 4.0, -0.5),
        (centres[4], 5.0, 0.25),
    ]
    surf = Surface(part)
    out = {}
    for label, df in (("clean", ()), ("defective", defects)):
        P, _ = part_scan(part, rng, spacing=0.4, noise=0.02, defects=df)
        M = make_transform(random_rotation(rng), rng.uniform(-50, 50, 3))
        out[label] = (apply(M, P), surf.signed_distance(P).signed, M)
    return out


def _run(part, P, **kw):
    return inspect(P, part, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm", **kw))


@pytest.mark.parametrize("label", ["clean", "defective"])
def test_deviations_match_the_exact_ones(part, scans, label):
    P, truth, M = scans[label]
    r = _run(part, P)
    assert r.status == "ok", r.reason
    err = np.abs(r.deviations - truth)  # same order as the input points
    assert np.median(err) < 0.005 and np.percentile(err, 95) < 0.02
    assert r.stats.n == len(P)
    # points come back in the CAD frame, in input order
    np.testing.assert_allclose(r.points_cad, apply(invert(M), P), atol=0.01)


def test_defects_are_flagged_and_nominal_points_are_not(part, scans):
    P, truth, _ = scans["defective"]
    r = _run(part, P)
    out_of_band = (r.deviations > TOL) | (r.deviations < -TOL)
    on_defect = np.abs(truth) > 1.5 * TOL
    nominal = np.abs(truth) < 0.5 * TOL
    assert on_defect.sum() > 500
    assert out_of_band[on_defect].mean() >= 0.95
    assert out_of_band[nominal].mean() < 0.005
    kinds = {reg.kind for reg in r.regions}
    assert kinds == {"excess", "missing"} and len(r.regions) >= 4


def test_verdicts(part, scans):
    assert _run(part, scans["clean"][0]).verdict == "pass"
    bad = _run(part, scans["defective"][0])
    assert bad.verdict == "fail" and bad.stats.within_tolerance_pct < 99.5


def test_asymmetric_band_and_unsigned_mode(part, scans):
    P, truth, _ = scans["defective"]
    r = inspect(P, part, config=InspectConfig(Tolerance(0.2, -0.05), scan_units="mm", cad_units="mm"))
    assert r.stats.below_pct > r.stats.above_pct  # the tight lower limit catches the dents and the noise tail
    u = inspect(P, part, config=InspectConfig(Tolerance(TOL, 0.0), signed=False, scan_units="mm", cad_units="mm"))
    assert u.deviations.min() >= 0 and u.stats.below_pct == 0


def test_known_initial_pose_skips_global_stage(part, scans):
    P, truth, M = scans["clean"]
    r = inspect(
        P, part, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm"), T_init=invert(M)
    )
    assert r.alignment is None and r.status == "ok"
    assert np.median(np.abs(r.deviations - truth)) < 0.005


def test_a_scan_already_in_the_cad_frame_skips_the_global_stage(part, scans):
    """A scan exported in the CAD's frame (a re-inspection, a scanner's own pre-alignment) is fitted from where it
    is: no global alignment, the same deviations and verdict; moved off by a few percent of the part, it is not."""
    P, truth, M = scans["defective"]
    r = _run(part, apply(invert(M), P))
    assert r.status == "ok" and r.alignment is None and r.symmetry.has("as_given"), r.reason
    assert np.median(np.abs(r.deviations - truth)) < 0.005 and r.verdict == "fail"
    assert r.symmetry.candidates  # the twin poses were still tried
    ext = float(np.linalg.norm(np.ptp(part.vertices, axis=0)))
    off = _run(part, apply(invert(M), P) + [0.04 * ext, 0.0, 0.0])
    assert off.alignment is not None and not off.symmetry.has("as_given") and off.status == "ok"
    assert np.median(np.abs(off.deviations - truth)) < 0.005


def test_a_surface_built_beforehand_gives_the_same_inspection(part, scans):
    P, _, M = scans["defective"]
    config = InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm")
    ref = inspect(P, part, config=config, T_init=invert(M))
    for surface in (
        Surface(part),
        Surface(Mesh(part.vertices + 1.0, part.faces, "another part")),
    ):  # another's: not used
        r = inspect(P, part, config=config, T_init=invert(M), surface=surface)
        assert np.array_equal(r.deviations, ref.deviations) and np.array_equal(r.T_cad_scan, ref.T_cad_scan)


def test_real_bunny_scans_against_the_zippered_nominal():
    """Stats after our best fit match those under the bun.conf ground-truth poses (mean within 0.02 mm)."""
    zipper = load_mesh(BUNNY / "reconstruction" / "bun_zipper_res2.ply")
    poses = read_stanford_conf(str(BUNNY / "bun.conf"))
    cfg = InspectConfig(Tolerance.symmetric(0.0005), scan_units="m", cad_units="m")
    for name in ("bun000", "bun045"):
        scan = load_points(BUNNY / f"{name}.ply")
        ours = inspect(scan, zipper, config=cfg)
        gt = inspect(scan, zipper, config=cfg, T_init=poses[f"{name}.ply"])
        assert ours.status == "ok", ours.reason
        assert abs(ours.stats.mean - gt.stats.mean) < 0.00002
        assert abs(ours.stats.rms - gt.stats.rms) < 0.00002
        assert not ours.mesh_check.watertight  # the zippered bunny has holes: said, not hidden
        assert "not closed" in ours.reason


@pytest.mark.slow
def test_step_cad_against_a_scan_in_inches():
    """featuretype.STEP (declares inches: read in inches) against a scan of the STL (inches)."""
    step = load_mesh(SAMPLES / "cad" / "featuretype.STEP")
    assert step.units == "inch"
    stl = load_mesh(SAMPLES / "cad" / "featuretype.STL")
    P, _ = raycast_scan(stl, directions=[(-1, -0.6, -1.2), (1, 0.3, -1)], spacing=0.03)
    r = inspect(P, step, config=InspectConfig(Tolerance.symmetric(0.0001), scan_units="inch"))
    assert r.status == "ok", r.reason
    assert r.units["scale_applied"] == pytest.approx(1.0)
    assert abs(r.stats.p50) < 2e-4  # the two tessellations agree to a few micrometres (in inches)


# ----------------------------------------------------------------------------- bad input
def test_mismatched_units_are_refused_with_a_hint(part, scans):
    P = scans["clean"][0] / 25.4  # the scan written in inches, the CAD in mm, nobody said so
    with pytest.raises(InputError, match="units mismatch.*inch.*mm"):
        inspect(P, part, config=InspectConfig(Tolerance.symmetric(TOL)))


def test_empty_and_nan_scans(part):
    with pytest.raises(InputError, match="no points"):
        inspect(np.zeros((0, 3)), part, config=InspectConfig(Tolerance.symmetric(TOL)))
    with pytest.raises(InputError, match="NaN"):
        inspect(np.full((100, 3), np.nan), part, config=InspectConfig(Tolerance.symmetric(TOL)))


def test_scan_of_another_part_fails_without_verdict(part):
    plate = load_mesh(SAMPLES / "cad" / "plate_holes.STL")  # mm, 366 mm across
    P, _ = raycast_scan(plate, directions=[(0.3, 0.2, -1.0)], spacing=2.0)
    r = inspect(P, part, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm"))
    assert r.status == "failed" and r.verdict is None
    assert r.reason


def test_cad_with_holes_is_reported(scans, part):
    holed = Mesh(part.vertices, part.faces[20:], "holed")
    r = inspect(
        scans["clean"][0], holed, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm")
    )
    assert not r.mesh_check.watertight and "not closed" in r.reason


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 12])
def test_symmetric_part_never_gives_a_confident_twin_pose(seed):
    """plate_holes looks (almost) the same turned over. The twin poses are refitted and scored: the
    inspection must either report deviations that are right (in the true pose, or in a twin pose the
    part's symmetry makes indistinguishable) or refuse as ambiguous; never a wrong deviation map."""
    plate = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
    rng = np.random.default_rng(seed)
    P, _ = part_scan(plate, rng, spacing=2.0, noise=0.02)
    truth = Surface(plate).signed_distance(P).signed
    M = make_transform(random_rotation(rng), rng.uniform(-50, 50, 3))
    cfg = InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm")
    r = inspect(apply(M, P), plate, config=cfg)
    if r.status == "ok":
        assert np.percentile(np.abs(r.deviations - truth), 95) < 0.02, r.symmetry
        assert r.verdict == "pass"
    else:
        assert "ambiguous" in r.reason and r.verdict is None
    known = inspect(apply(M, P), plate, config=cfg, T_init=invert(M))  # with the orientation given
    assert known.status == "ok" and known.verdict == "pass", known.reason
    turned = apply(
        make_transform(np.diag([1.0, -1.0, -1.0]), plate.vertices.mean(0))
        @ make_transform(None, -plate.vertices.mean(0)),
        P,
    )
    for Q in (P, turned):  # in the CAD's frame as given, and turned over there (a twin pose at the identity)
        g = inspect(Q, plate, config=cfg)
        assert Q is turned or (g.symmetry.has("as_given") and g.alignment is None), g.symmetry
        if g.status == "ok":
            assert np.percentile(np.abs(g.deviations - truth), 95) < 0.02, g.symmetry
        else:
            assert "ambiguous" in g.reason and g.verdict is None


@pytest.mark.slow
def test_the_early_map_is_the_final_one_and_only_where_it_will_be(part, scans):
    """inspect's on_preview: once, with the pose the result keeps and deviations equal to the result's at
    any points asked; never for a scan that cannot be fitted, nor where the map changes after (flexible)."""
    P = scans["defective"][0]
    seen = []
    pick = np.arange(0, len(P), 7)
    r = inspect(
        P,
        part,
        config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm"),
        on_preview=lambda T, measure: seen.append((T, measure(pick))),
    )
    assert r.ok and len(seen) == 1
    assert np.allclose(seen[0][0], r.T_cad_scan) and np.allclose(seen[0][1], r.deviations[pick], atol=1e-12)
    plate = load_mesh(SAMPLES / "cad" / "plate_holes.STL")
    Q, _ = raycast_scan(plate, directions=[(0.3, 0.2, -1.0)], spacing=2.0)
    none = []
    r2 = inspect(
        Q,
        part,
        config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm"),
        on_preview=lambda T, m: none.append(T),
    )
    assert r2.status == "failed" and not none
    inspect(
        P,
        part,
        config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm", cad_units="mm", flexible=True),
        on_preview=lambda T, m: none.append(T),
    )
    assert not none


# ----------------------------------------------------------------------------- poses the first search gets wrong
@pytest.fixture(scope="module")
def riser():
    cad = load_mesh(SAMPLES / "cad" / "idler_riser.STL")  # inches
    return Mesh(cad.vertices * 25.4, cad.faces, "idler riser (mm)")


@pytest.mark.slow
def test_a_one_sided_scan_matched_on_a_large_face_is_searched_again(riser):
    """One view of the idler riser, mostly its large flat face: for some random poses the first global alignment's
    runs agree on a pose 77-96 deg off that lays the flat face on the CAD's, 71-74 % of the points within
    tolerance, and the inspection said ok (a good part failed). A fit leaving over 3 % of the scan off the surface
    now searches more poses, and the surface picks the true one. (Of 24 random poses, 22 came out right, 5 of
    them through that search, and 2 were refused as ambiguous; which poses need it depends on the global
    stage's draws: these two did at the time of writing, and at least one must.)"""
    from scanqc.registration.transforms import pose_error

    rng = np.random.default_rng(5)
    P, _ = raycast_scan(riser, directions=[(-1, -0.6, -1.2)], spacing=0.35)
    P = P + rng.normal(0, 0.02, P.shape)
    poses = [make_transform(random_rotation(rng), rng.uniform(-100, 100, 3)) for _ in range(14)]
    searched = 0
    for M in (poses[10], poses[13]):
        r = inspect(apply(M, P), riser, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm"), seed=0)
        rot, trans = pose_error(r.T_cad_scan, invert(M))
        assert r.status == "ok" and rot < 0.01 and trans < 0.01, (r.reason, rot, trans)
        assert r.verdict == "pass"
        searched += "wider global search" in r.reason
    assert searched >= 1


def test_stray_points_around_the_part_do_not_stop_the_alignment(part):
    """3 % of the points scattered in the air around the part (stray returns): at the global voxel they
    outnumbered the surface and two of four random poses were refused. The alignment is run again without
    the isolated points; the deviation map keeps every point (the strays are what lies out of tolerance). (With
    today's global stage one pose of these ten needs that second run, the sixth; at least one must.)"""
    from scanqc.registration.cloud.preprocess import isolated_points
    from scanqc.registration.transforms import pose_error

    rng = np.random.default_rng(8)
    P, _ = part_scan(part, rng, spacing=0.4, noise=0.02)
    lo, hi = P.min(0), P.max(0)
    strays = rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), (int(0.03 * len(P)), 3))
    S = np.vstack([P, strays])
    flagged = isolated_points(S, 4 * 0.4)
    assert (
        not flagged[: len(P)].any() and flagged[len(P) :].mean() > 0.6
    )  # never a surface point (strays by the surface stay)
    poses = [make_transform(random_rotation(rng), rng.uniform(-100, 100, 3)) for _ in range(10)]
    again = 0
    for M in (poses[0], poses[6]):
        r = _run(part, apply(M, S))
        rot, trans = pose_error(r.T_cad_scan, invert(M))
        assert r.status == "ok" and rot < 0.01 and trans < 0.01, (r.reason, rot, trans)
        assert r.stats.n == len(S)
        if r.symmetry.has("strays_set_aside"):
            again += 1
            assert "isolated points" in r.symmetry.note("strays_set_aside").message
    assert again >= 1


def test_a_stated_unit_that_makes_the_scan_no_view_of_the_part_is_refused(part, scans):
    from scanqc.registration.errors import UnitsMismatch

    P = scans["clean"][0]  # millimetres, said to be inches: 25.4x the part
    with pytest.raises(UnitsMismatch, match="in inch as stated.*in mm it would span"):
        inspect(P, part, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="inch", cad_units="mm"))
    # with a known pose a patch of any size is inspected: 500 points in inches, said so, on their pose
    r = inspect(
        P[:500] / 25.4,
        part,
        config=InspectConfig(Tolerance.symmetric(TOL), scan_units="inch", cad_units="mm"),
        T_init=invert(scans["clean"][2]),
    )
    assert r.status == "ok" and r.stats.n == 500


@pytest.mark.slow
def test_a_one_sided_scan_of_a_nist_part_is_not_left_in_a_local_minimum():
    """One view of NIST CTC-03 (a stepped plate): from the global alignment the surface fit settled 2 mm
    off (the wrong one of two parallel faces held it; 69 % of the points within tolerance) or 0.67 deg off
    with every residual inside a kernel widened to 1.5 mm (27 % within), and both were reported ok. The
    fit's residuals far above the scan's own noise now start a wider search and nudges of the pose, twice
    if the first round is still doubtful."""
    mesh = load_mesh(SAMPLES / "cad" / "nist_pmi" / "nist_ctc_03_asme1_ap242.stp")
    rng = np.random.default_rng(1)
    P, _ = raycast_scan(mesh, directions=[(-1, -0.6, -1.2)], spacing=2.0)
    P = P + rng.normal(0, 0.02, P.shape)
    c = mesh.vertices.mean(0)
    poses = [make_transform(random_rotation(rng), rng.uniform(-100, 100, 3)) for _ in range(3)]
    for M in (poses[0], poses[2]):
        r = inspect(apply(M, P), mesh, config=InspectConfig(Tolerance.symmetric(TOL), scan_units="mm"), seed=0)
        E = r.T_cad_scan @ M  # CAD -> CAD: the identity when right; its error taken at the part's centre
        rot = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
        assert r.status == "ok" and rot < 0.01 and np.linalg.norm(E[:3, :3] @ c + E[:3, 3] - c) < 0.01, r.reason
        assert r.stats.within_tolerance_pct > 99.9 and "fits better" in r.reason


def test_roughness_is_the_scans_noise():
    from scanqc.registration.cloud.preprocess import roughness

    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 100, (2, 100_000))
    for sigma in (0.005, 0.02, 0.1):
        assert roughness(np.c_[x, y, rng.normal(0, sigma, len(x))]) == pytest.approx(sigma, rel=0.1)


def test_strays_in_the_air_do_not_make_a_fit_doubtful():
    """The doubt rule counts the points on the surface among those not isolated in the air: a scan with 3 %
    strays and 2 % of real defects off the surface is 95 % on it, and the wide pose search it used to start
    cost 10-40 s a scan (bench/battery.py strays: 25-34 s on featuretype.STEP, 4-5 s now, the same poses).
    A fit leaving 5 % off the surface without strays is still doubted."""
    from scanqc.registration.inspection.fit import SurfaceFit
    from scanqc.registration.inspection.pose import _air_share, _doubt

    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 100, (2, 60_000))
    flat = np.c_[x, y, rng.normal(0, 0.02, len(x))]
    strays = rng.uniform([-10, -10, 5], [110, 110, 60], (1800, 3))  # 3 % above the surface, in the air
    air = _air_share(np.vstack([flat, strays]))
    assert air == pytest.approx(1800 / 61_800, rel=0.05)
    fit = SurfaceFit(
        iterations=5,
        reason="transform_change",
        inlier_fraction=0.95,
        rms=0.02,
        kernel_scale=4.685 * 0.021,
        n_points=60_000,
        time_s=0.1,
    )
    assert _doubt(fit, flat, air) is None
    assert "95% of the points on the surface" in _doubt(fit, flat, 0.0)
    assert "of those not isolated in the air" in _doubt(replace(fit, inlier_fraction=0.92), flat, air)
    sparse = np.vstack([flat, rng.uniform([-10, -10, 5], [110, 110, 60], (30_000, 3))])  # a third of it "in the air"
    assert _air_share(sparse) == pytest.approx(0.10)  # discounted no further than 10 %


def test_face_turns_are_half_turns_about_the_main_face_directions():
    """The doubtful-pose search's face half-turns: on a 100 x 60 x 40 box, one about each face direction,
    through the box's centre (each maps the box onto itself)."""
    from scanqc.registration.inspection.pose import _face_turns

    V = np.array([[x, y, z] for x in (0.0, 100.0) for y in (0.0, 60.0) for z in (0.0, 40.0)])
    F = np.array(
        [
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
        ]
    )
    turns = _face_turns(np.eye(4), Surface(Mesh(V, F, "box")))
    assert len(turns) == 3
    axes = set()
    for T in (t.T for t in turns):
        np.testing.assert_allclose(np.sort(apply(T, V), axis=0), np.sort(V, axis=0), atol=1e-9)  # onto itself
        w, vecs = np.linalg.eigh(T[:3, :3])
        axes.add(int(np.argmax(np.abs(vecs[:, np.argmax(w)]))))  # the axis: eigenvalue +1
    assert axes == {0, 1, 2}


def test_a_noise_free_scan_has_a_noise_floor_not_a_division_by_zero():
    """Points sampled exactly on a block's planes have no roughness at all: the doubt rule compares the fit with
    the arithmetic's noise instead (it divided by zero and raised), in the CAD's frame and moved off it."""
    import trimesh

    block = trimesh.util.concatenate(
        [
            trimesh.creation.box((40.0, 20.0, 10.0)),
            trimesh.creation.box(
                (10.0, 10.0, 10.0), transform=trimesh.transformations.translation_matrix((15.0, 5.0, 10.0))
            ),
        ]
    )
    cad = Mesh(np.asarray(block.vertices, float), np.asarray(block.faces))
    P = np.asarray(trimesh.sample.sample_surface(block, 4000, seed=0)[0], dtype=np.float64)
    M = make_transform(random_rotation(np.random.default_rng(2)), (30.0, -20.0, 15.0))
    for Q in (P, apply(M, P)):
        r = _run(cad, Q, features=False)
        assert r.status == "ok" and r.verdict == "pass", r.reason
        assert np.abs(r.deviations).max() < 1e-6
