"""An inspection's memory at scale: the scan moved into the CAD frame in place (no second copy of the
cloud, when the caller allows it: the command, for the cloud it read itself), the same inspection."""

import numpy as np
import pytest

from scanqc.registration import InputError, InspectConfig, inspect, load, load_mesh
from scanqc.registration.errors import ParameterError
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.transforms import apply, apply_in_place, invert, make_transform

from .conftest import SAMPLES

SCAN, CAD = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"


def _request(**kw):
    from scanqc.app.requests import InspectRequest

    return InspectRequest(**{"tolerance": 0.004, "scan_units": "inch", "cad_units": "inch", **kw})


def test_apply_in_place_is_apply_on_views_and_refuses_what_it_cannot_write(rng):
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    T = make_transform(Q * np.sign(np.linalg.det(Q)), rng.normal(size=3))
    cases = ((1001, 1 << 18, False), (300_000, 1 << 18, False), (1001, 100, False), (2000, 100, True))
    for n, block, fortran in cases:  # numpy below the block, compiled from it (a Fortran-ordered array: numpy)
        P = np.asfortranarray(rng.normal(size=(n, 3))) if fortran else rng.normal(size=(n, 5))[:, 1:4]  # (a view)
        orig = P.copy()
        want = apply(T, orig)
        out = apply_in_place(T, P, block=block)
        assert out is P
        np.testing.assert_allclose(P, want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(apply_in_place(invert(T), want.copy(), block=block), orig, rtol=0, atol=1e-12)
    ro = np.zeros((4, 3))
    ro.flags.writeable = False
    for bad in (ro, np.zeros((4, 3), np.float32), np.zeros((4, 2))):
        with pytest.raises(ParameterError, match="writable float64"):
            apply_in_place(T, bad)


def test_overwrite_scan_moves_the_scan_itself_and_gives_the_same_inspection():
    scan, cad = load(SCAN), load_mesh(CAD)
    config = InspectConfig(Tolerance.symmetric(0.004), scan_units="inch", cad_units="inch")
    before = scan.points.copy()
    kept = inspect(scan, cad, config=config)
    np.testing.assert_array_equal(scan.points, before)  # by default the caller's array is never written
    moved = inspect(scan, cad, config=config, overwrite_scan=True)
    assert moved.status == kept.status == "ok"
    assert np.shares_memory(moved.points_cad, scan.points)  # no second copy of the cloud
    np.testing.assert_allclose(moved.points_cad, kept.points_cad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.deviations, kept.deviations, rtol=0, atol=1e-12)


def test_the_command_moves_its_own_cloud_and_an_inspection_that_raises_creates_no_output_folder(tmp_path):
    from scanqc.app.tasks import inspect_files

    result, summ = inspect_files(_request(), SCAN, CAD, out=tmp_path / "out")
    np.testing.assert_allclose(
        np.loadtxt(tmp_path / "out" / "deviations.csv", delimiter=",", skiprows=1)[:, :3],
        apply(np.asarray(summ["T_cad_scan"]), load(SCAN).points),
        atol=1e-6,
    )
    with pytest.raises(InputError):
        inspect_files(_request(scan_units="m"), SCAN, CAD, out=tmp_path / "never")  # a scan 39x the part
    assert not (tmp_path / "never").exists()
