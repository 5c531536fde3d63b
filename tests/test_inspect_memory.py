"""An inspection's memory at scale: the scan moved into the CAD frame in place (no second copy of the
cloud), and the bulk files (deviations.csv, deviation.ply) started as soon as the deviations are final,
into the outputs' staging folder: the same bytes as written after the report, all or nothing as before."""

import numpy as np
import pytest

from registration import InputError, load, load_mesh
from registration.deviation import Tolerance
from registration.inspect import InspectConfig, inspect
from registration.errors import ParameterError
from registration.transforms import apply, apply_in_place, make_transform

from .conftest import SAMPLES

SCAN, CAD = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"


def _request(**kw):
    from app.requests import InspectRequest

    return InspectRequest(**{"tolerance": 0.004, "scan_units": "inch", "cad_units": "inch", **kw})


def test_apply_in_place_is_apply_on_views_and_refuses_what_it_cannot_write(rng):
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    T = make_transform(Q * np.sign(np.linalg.det(Q)), rng.normal(size=3))
    P = rng.normal(size=(1001, 5))[:, 1:4]  # a strided view of a bigger array
    want = apply(T, P.copy())
    out = apply_in_place(T, P, block=100)
    assert out is P
    np.testing.assert_allclose(P, want, rtol=0, atol=1e-12)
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
    np.testing.assert_array_equal(moved.points_cad, kept.points_cad)
    np.testing.assert_array_equal(moved.deviations, kept.deviations)


def test_bulk_files_started_early_are_the_files_written_after_the_report(tmp_path):
    from app.report import write_all
    from app.tasks import inspect_files

    result, summ = inspect_files(_request(), SCAN, CAD, out=tmp_path / "early")
    assert result.ok and set(summ["files"]) >= {"csv", "ply"}
    write_all(result, tmp_path / "after", scan_path=str(SCAN), cad_path=str(CAD), cad_mesh=load_mesh(CAD))
    for name in ("deviations.csv", "deviation.ply"):
        assert (tmp_path / "early" / name).read_bytes() == (tmp_path / "after" / name).read_bytes()
    assert sorted(p.name for p in (tmp_path / "early").iterdir()) == sorted(p.name for p in (tmp_path / "after").iterdir())


def test_early_bulk_writes_anew_for_another_result_and_commits_all_or_nothing(tmp_path, monkeypatch):
    from dataclasses import replace

    from app.report import bulk as B
    from app.report import write_all

    scan, cad = load(SCAN), load_mesh(CAD)
    result = inspect(scan, cad, config=InspectConfig(Tolerance.symmetric(0.004), scan_units="inch", cad_units="inch"))
    other = replace(result, deviations=result.deviations + 0.001)  # not the arrays it was started with
    with B.early_bulk(tmp_path / "a", csv=True, color_range=None, tolerance=result.tolerance) as early:
        early.start(result.points_cad, result.deviations, result.sign_uncertain, None)
        write_all(other, tmp_path / "a", scan_path="s", cad_path="c", early=early)
    write_all(other, tmp_path / "b", scan_path="s", cad_path="c")
    assert (tmp_path / "a" / "deviations.csv").read_bytes() == (tmp_path / "b" / "deviations.csv").read_bytes()

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("app.report.writers.write_csv", broken)
    with pytest.raises(InputError, match="could not write the outputs"):
        with B.early_bulk(tmp_path / "c", csv=True, color_range=None, tolerance=result.tolerance) as early:
            early.start(result.points_cad, result.deviations, result.sign_uncertain, None)
            write_all(result, tmp_path / "c", scan_path="s", cad_path="c", early=early)
    assert list((tmp_path / "c").iterdir()) == []  # nothing half-written, no staging folder left


def test_an_inspection_that_raises_creates_no_output_folder(tmp_path):
    from app.tasks import inspect_files

    with pytest.raises(InputError):
        inspect_files(_request(scan_units="m"), SCAN, CAD, out=tmp_path / "never")  # a scan 39x the part
    assert not (tmp_path / "never").exists()
