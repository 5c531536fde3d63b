"""Bad input and faults: every file of the bad-file corpus (tests/badfiles.py) is refused with one
line that names the file and never quotes its content, through the library and the CLI; a stitch
leaves a bad file out; the readers survive fuzzing under a memory cap; outputs are checked before
the work and written all or nothing; the API refuses bad requests up front and rolls back a batch."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from scanqc.registration import InputError, load

from .badfiles import SECRET, make_corpus
from .conftest import BUNNY, ROOT, SAMPLES

CAD = SAMPLES / "cad" / "featuretype.STL"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_corpus(tmp_path_factory.mktemp("bad"))


def cli(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "scanqc.app.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env
    )


def one_line_refusal(p, name: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stdout[-500:], p.stderr[-2000:])
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert name in lines[0] and SECRET not in lines[0] and "Traceback" not in p.stderr


def test_the_library_refuses_every_bad_file_by_name(corpus):
    for name, (path, expect) in corpus.items():
        try:
            load(path)
        except InputError as exc:
            msg = str(exc)
            assert name in msg and SECRET not in msg and "\n" not in msg, msg
            continue
        assert expect == "either", f"{name} was read"


@pytest.mark.parametrize(
    "name",
    [
        "wrong_byte_order.ply",
        "huge_count_ascii.ply",
        "one_endless_line.xyz",
        "secret.xyz",
        "garbage.step",
        "nested.step",
        "text.pcd",
        "bad_ascii_values.ply",
    ],
)
def test_the_cli_refuses_a_bad_file_in_one_line(corpus, name):
    path, _ = corpus[name]
    if name.endswith(".step"):
        one_line_refusal(cli("inspect", SAMPLES / "scans" / "featuretype_scan.ply", path, "--tolerance", "0.01"), name)
    else:
        one_line_refusal(cli("align", path, BUNNY / "bun000.ply", "--json"), name)
        one_line_refusal(cli("inspect", path, CAD, "--tolerance", "0.01", "--json"), name)


def test_degenerate_clouds_give_a_json_answer_never_a_traceback(corpus):
    for name in ("collinear.xyz", "a_few_points.xyz"):
        p = cli("align", corpus[name][0], BUNNY / "bun000.ply", "--json")
        assert "Traceback" not in p.stderr and p.returncode in (1, 2), p.stderr
        if p.returncode == 1:
            out = json.loads(p.stdout)
            assert out["status"] == "failed" and out["reason"]
        else:
            one_line_refusal(p, name)


def test_a_stitch_leaves_bad_files_out_and_places_the_rest(corpus, tmp_path):
    bad = [corpus["huge_count_ascii.ply"][0], corpus["wrong_byte_order.ply"][0]]
    p = cli(
        "stitch",
        BUNNY / "bun000.ply",
        BUNNY / "bun045.ply",
        *bad,
        "--out",
        tmp_path / "out",
        "--fuse",
        "none",
        "--json",
    )
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    s = json.loads(p.stdout)
    assert s["status"] == "partial" and set(s["poses"]) == {"bun000.ply", "bun045.ply"}
    fates = {sc["name"]: sc["status"] for sc in s["scans"]}
    assert fates["huge_count_ascii.ply"] == fates["wrong_byte_order.ply"] == "unreadable"


def test_readers_survive_fuzzing_under_a_memory_cap():
    p = subprocess.run(
        [sys.executable, "-m", "tests.fuzz_readers", "--examples", "120", "--seed", "3", "--memory-gb", "3"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]


def test_outputs_are_checked_before_the_work(tmp_path):
    scan = SAMPLES / "scans" / "featuretype_scan.ply"
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    one_line_refusal(cli("inspect", scan, CAD, "--tolerance", "0.004", "--out", a_file), "taken")
    one_line_refusal(
        cli("align", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--save-aligned", a_file / "x.ply"), "taken"
    )
    one_line_refusal(cli("inspect", scan, CAD, "--tolerance", "1e308"), "tolerance")
    one_line_refusal(cli("inspect", scan, CAD, "--upper", "-0.01"), "tolerance")
    one_line_refusal(cli("align", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--method", "magic"), "--method")


def test_a_name_that_is_not_utf8_still_gets_its_report(tmp_path):
    odd = os.fsdecode(b"scan-\xff\xfe.ply")
    (tmp_path / odd).write_bytes((SAMPLES / "scans" / "featuretype_scan.ply").read_bytes())
    p = cli(
        "inspect",
        tmp_path / odd,
        CAD,
        "--tolerance",
        "0.004",
        "--scan-units",
        "inch",
        "--cad-units",
        "inch",
        "--out",
        tmp_path / "out",
        "-q",
    )
    assert p.returncode in (0, 1) and "Traceback" not in p.stderr, p.stderr
    assert (tmp_path / "out" / "report.pdf").is_file() and "scan-\ufffd\ufffd.ply" in (
        tmp_path / "out" / "report.html"
    ).read_text()
    assert not [f for f in (tmp_path / "out").iterdir() if f.name.startswith(".")]  # no staging folder left


def test_a_failed_write_leaves_the_previous_report_whole(tmp_path, monkeypatch):
    from scanqc.app.report import writers
    from scanqc.app.requests import InspectRequest, build
    from scanqc.app.tasks import inspect_files

    req = build(InspectRequest, tolerance=0.004, scan_units="inch", cad_units="inch")
    scan = SAMPLES / "scans" / "featuretype_scan.ply"
    inspect_files(req, scan, CAD, out=tmp_path)
    before = {f.name: f.read_bytes() for f in tmp_path.iterdir()}

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(writers, "write_html", broken)
    with pytest.raises(InputError, match="No space left"):
        inspect_files(req, scan, CAD, out=tmp_path)
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == before


# ------------------------------------------------------------------ the API
@pytest.fixture(scope="module")
def api(tmp_path_factory):
    from fastapi.testclient import TestClient

    from scanqc.app.api.app import create_app

    app = create_app(data_dir=str(tmp_path_factory.mktemp("hard")), workers=1, max_pending=4)
    with TestClient(app) as c:
        yield c


def test_the_api_refuses_absurd_bands_at_the_request(api):
    files = {
        "scan": ("s.ply", (SAMPLES / "scans" / "featuretype_scan.ply").read_bytes()),
        "cad": ("c.stl", CAD.read_bytes()),
    }
    for data in ({"upper": "-0.01"}, {"tolerance": "1e308"}, {"tolerance": "0.01", "range": "inf"}):
        r = api.post("/api/inspections", files=files, data=data)
        assert r.status_code == 422 and isinstance(r.json()["detail"], str), (data, r.text)
    assert api.app.state.store.pending() == 0


def test_a_refused_batch_queues_nothing(api):
    cad = ("c.stl", CAD.read_bytes())
    good = ("s.ply", (SAMPLES / "scans" / "featuretype_scan.ply").read_bytes())
    for _ in range(7):
        r = api.post(
            "/api/batches",
            files=[("cad", cad), ("scans", good), ("scans", ("bad.docx", b"x"))],
            data={"tolerance": "0.01"},
        )
        assert r.status_code == 415
    assert api.app.state.store.pending() == 0
    r = api.post("/api/batches", files=[("cad", cad), ("scans", good)], data={"tolerance": "0.01"})
    assert r.status_code == 202, r.text


def test_a_non_ascii_token_is_401_not_500(tmp_path):
    from fastapi.testclient import TestClient

    from scanqc.app.api.app import create_app

    app = create_app(data_dir=str(tmp_path), host="127.0.0.2", token="s3cret", workers=1)
    with TestClient(app) as c:
        r = c.get("/api/inspections", headers={"Authorization": "Bearer \u00fcml\u00e4ut".encode("utf-8")})
        assert r.status_code == 401
        assert c.get("/api/inspections", headers={"Authorization": "Bearer s3cret"}).status_code == 200


def test_align_with_no_inlier_at_all_answers_json_with_null_not_infinity(tmp_path):
    far = tmp_path / "far.txt"
    far.write_text("1 0 0 1000\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")  # an --init a kilometre off: zero inliers
    p = cli("align", BUNNY / "bun045.ply", BUNNY / "bun000.ply", "--init", far, "--json")
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    out = json.loads(p.stdout)
    assert (
        out["status"] == "failed"
        and out["fitness"] == 0.0
        and out["inlier_rmse"] is None
        and "overlap" in out["reason"]
    )


def test_a_chunked_upload_past_the_limit_is_refused_as_it_arrives(tmp_path):
    """No Content-Length: the body is counted as it streams in and refused (413) once past the limit;
    nothing is queued."""
    from fastapi.testclient import TestClient

    from scanqc.app.api.app import create_app

    sent = []

    def body():
        yield b'--b\r\nContent-Disposition: form-data; name="scan"; filename="s.ply"\r\n\r\n'
        for _ in range(200):  # 20 MB offered against a 1 MB limit
            sent.append(1)
            yield b"0" * 100_000

    app = create_app(data_dir=str(tmp_path), max_upload_mb=1, workers=1)
    with TestClient(app) as c:
        r = c.post("/api/inspections", content=body(), headers={"Content-Type": "multipart/form-data; boundary=b"})
        assert r.status_code == 413 and "1 MB" in r.json()["detail"]
        # (TestClient buffers the request itself, so what the server stopped reading is not seen here)
        assert c.app.state.store.pending() == 0


def test_a_plan_with_a_non_finite_number_is_refused_naming_the_field(tmp_path):
    """Python's json writes and reads NaN: a plan holding one is refused with the field named, exit 2."""
    shutil.copyfile(CAD, tmp_path / "cad.stl")
    plan = {"name": "p", "version": 1, "cad": "cad.stl", "options": {"tolerance": 0.004}}
    for bad in (
        {"callouts": [{"name": "c", "point": [float("nan"), 0, 0]}]},
        {"regions": [{"name": "r", "center": [0, float("inf"), 0], "radius": 1.0}]},
    ):
        (tmp_path / "plan.json").write_text(json.dumps({**plan, **bad}))
        p = cli("inspect", "--plan", tmp_path / "plan.json", SAMPLES / "scans" / "featuretype_scan.ply")
        one_line_refusal(p, "plan.json")
        assert "finite" in p.stderr and ("callouts.0.point" in p.stderr or "regions.0.center" in p.stderr), p.stderr


@pytest.mark.parametrize("content", [b"\x00garbage" * 300, b"SQLite format 3\x00" + b"half-written" * 50])
def test_a_results_file_that_is_no_database_is_refused_and_left_as_it_was(tmp_path, content):
    db = tmp_path / "results.sqlite"
    db.write_bytes(content)
    p = cli("trends", "--db", tmp_path, "--plan", "p", "--out", tmp_path / "out")
    one_line_refusal(p, "results.sqlite")
    assert db.read_bytes() == content  # never written into
