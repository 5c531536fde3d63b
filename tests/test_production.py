"""Production: plans, results kept in SQLite, SPC trends with Nelson alarms (known answers)."""

import json

import numpy as np
import pytest

from scanqc.app.production.spc import individuals, nelson
from scanqc.registration import PointCloud, load_points, save_points

from .conftest import SAMPLES
from .test_cli import scanqc

SCAN = SAMPLES / "scans" / "featuretype_scan.ply"
CAD = SAMPLES / "cad" / "featuretype.STEP"


def test_capability_and_limits_match_a_direct_computation(rng):
    x = rng.normal(10.0, 0.2, size=40)
    c = individuals(x, lsl=9.0, usl=11.5)
    sigma = np.mean(np.abs(np.diff(x))) / 1.128
    assert c.sigma == pytest.approx(sigma, rel=1e-12) and c.mean == pytest.approx(x.mean(), rel=1e-12)
    assert c.cp == pytest.approx(2.5 / (6 * sigma), rel=1e-12)
    assert c.cpk == pytest.approx(min(11.5 - x.mean(), x.mean() - 9.0) / (3 * sigma), rel=1e-12)
    assert (c.ucl, c.lcl) == pytest.approx((x.mean() + 3 * sigma, x.mean() - 3 * sigma))
    assert individuals(x, usl=11.5).cp is None and individuals(x, usl=11.5).cpk == pytest.approx(
        (11.5 - x.mean()) / (3 * sigma)
    )


def test_nelson_rules_fire_where_they_should_and_only_there():
    flat = [0.0, 1, -1, 0.5, -0.5, 0.2, -0.2, 1, -1, 0.3]
    assert nelson(flat, 0.0, 1.0) == ()
    up = nelson([0, 1, 2, 3, 4, 5, 4], 2.0, 10.0)
    assert [(a.rule, a.index) for a in up] == [("six rising", 5)]
    down = nelson([5, 4, 3, 2, 1, 0], 2.5, 10.0)
    assert [a.rule for a in down] == ["six falling"]
    side = nelson([1.0] * 9 + [-1.0], 0.0, 10.0)
    assert [(a.rule, a.index) for a in side] == [("nine on one side", 8)]
    out = nelson([0, 0.1, -0.1, 4.0, 0], 0.0, 1.0)
    assert [(a.rule, a.index) for a in out] == [("beyond 3 sigma", 3)]
    assert nelson([0, 1, 2, 3, 4], 0.0, 10.0) == ()  # five rising is not six


def test_a_plan_with_a_wrong_field_is_refused_naming_it(tmp_path):
    bad = {"name": "line", "cad": str(CAD), "options": {"tolerance": 0.01, "tolerence": 0.02}}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    p = scanqc("inspect", "--plan", tmp_path / "bad.json", SCAN)
    assert (
        p.returncode == 2
        and "tolerence" in p.stderr
        and "bad.json" in p.stderr
        and len(p.stderr.strip().splitlines()) == 1
    )
    (tmp_path / "bad.yaml").write_text("name: line\ncad: x.step\noptions:\n  tolerance: -1\n")
    p = scanqc("inspect", "--plan", tmp_path / "bad.yaml", SCAN)
    assert p.returncode == 2 and "tolerance" in p.stderr, p.stderr
    (tmp_path / "top.json").write_text(
        json.dumps({"name": "line", "cad": str(CAD), "options": {"tolerance": 0.01}, "owner": "x"})
    )
    p = scanqc("inspect", "--plan", tmp_path / "top.json", SCAN)
    assert p.returncode == 2 and "owner" in p.stderr


def _bumped(tmp_path, k: int):
    """The real scan with a bump on its top face, 0.05 + 0.01 k high (beyond the fit's Tukey cut-off and
    the top face's feature band: it moves the deviations, not the fit), over the same points for every part."""
    c = load_points(SCAN)
    P = c.points.copy()
    top = P[:, 2] > P[:, 2].max() - 0.01
    centre = P[top][np.argmin(np.linalg.norm(P[top, :2] - np.median(P[top, :2], axis=0), axis=1))]
    near = top & (np.linalg.norm(P[:, :2] - centre[:2], axis=1) < 0.3)
    P[near, 2] += 0.05 + 0.01 * k
    path = tmp_path / f"part{k}.ply"
    save_points(path, PointCloud(P, None, None, path.name))
    return path


@pytest.mark.slow
def test_a_growing_bump_raises_six_rising_on_what_it_moves_and_nothing_else(tmp_path):
    plan = tmp_path / "plan.json"
    p = scanqc("plan", "create", CAD, "--tolerance", "0.01", "-o", plan, "--name", "featuretype line", "--json")
    assert p.returncode == 0, p.stderr
    scans = [_bumped(tmp_path, k) for k in range(8)]
    p = scanqc("inspect-batch", "--plan", plan, *scans, "--db", tmp_path / "db", "--json", "-q", timeout=900)
    assert p.returncode in (0, 1), p.stderr
    assert len(json.loads(p.stdout)["results"]) == 8
    p = scanqc("trends", "--db", tmp_path / "db", "--plan", "featuretype line", "--out", tmp_path / "trends", "--json")
    assert p.returncode == 0, p.stderr
    t = json.loads(p.stdout)
    assert [x["part"] for x in t["parts"]] == [f"part{k}" for k in range(8)]
    chars = {c["name"]: c for c in t["characteristics"]}
    mean = chars["deviation mean"]
    assert np.all(np.diff(mean["values"]) > 0) and "six rising" in {a["rule"] for a in mean["alarms"]}
    vals = {n: np.asarray([v for v in c["values"] if v is not None]) for n, c in chars.items()}
    moved = {n for n, v in vals.items() if np.ptp(v) > chars[n]["resolution"]}  # beyond what the measurement resolves
    assert "deviation mean" in moved and len(chars) > 50
    for n, c in chars.items():  # what the bump does not move stays put and raises nothing
        if n not in moved:
            assert c["alarms"] == [], (n, c["alarms"])
    print("moved by the bump:", sorted(moved))
    for n in moved:  # and what it moves, it moves one way, part by part: the run rule names the direction
        assert {a["rule"] for a in chars[n]["alarms"]} & {"six rising", "six falling"}, (n, chars[n]["values"])
    assert (tmp_path / "trends" / "trends.html").stat().st_size > 10_000 and (
        tmp_path / "trends" / "trends.pdf"
    ).exists()
    # history survives: the store is read again by a new process, and Cp/Cpk match a direct computation
    c = chars["deviation mean"]
    x = np.asarray(c["values"])
    sigma = np.mean(np.abs(np.diff(x))) / 1.128
    assert c["cpk"] == pytest.approx(min(c["usl"] - x.mean(), x.mean() - c["lsl"]) / (3 * sigma), rel=1e-9)


def test_a_plans_callouts_and_regions_are_characteristics_and_on_the_report(tmp_path):
    from scanqc.registration import load_mesh

    m = load_mesh(CAD)  # CAD frame: the middle of the part's top face
    C = m.vertices[m.faces].mean(axis=1)
    up = C[C[:, 2] > C[:, 2].max() - 1e-6]
    top = up[np.argmin(np.linalg.norm(up - up.mean(axis=0), axis=1))]
    plan = {
        "name": "named",
        "cad": str(CAD),
        "options": {"tolerance": 0.01, "features": False},
        "callouts": [{"name": "top", "point": top.tolist()}, {"name": "far away", "point": [100.0, 100.0, 100.0]}],
        "regions": [{"name": "crown", "center": top.tolist(), "radius": 0.5}],
    }
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    out = tmp_path / "out"
    out.mkdir()
    p = scanqc("inspect", "--plan", tmp_path / "plan.json", SCAN, "--db", tmp_path / "db", "--out", out, "--json", "-q")
    assert p.returncode in (0, 1), p.stderr
    p = scanqc("trends", "--db", tmp_path / "db", "--plan", "named", "--json")
    names = {c["name"] for c in json.loads(p.stdout)["characteristics"]}
    assert {"callout top", "region crown mean", "region crown max |d|"} <= names
    assert "callout far away" not in names  # no scan point near it: not measured, not made up
    assert "top" in (out / "report.html").read_text()
    (tmp_path / "dup.json").write_text(json.dumps({**plan, "regions": plan["regions"] * 2}))
    p = scanqc("inspect", "--plan", tmp_path / "dup.json", SCAN)
    assert p.returncode == 2 and "regions" in p.stderr


def test_a_plan_never_holds_a_parts_serial(tmp_path):
    from scanqc.app.production.plan import read_plan

    f = tmp_path / "plan.json"
    f.write_text('{"name": "p", "cad": "cad.stl", "options": {"tolerance": 0.1, "part": "SN-7"}}')
    with pytest.raises(Exception, match="a part's serial is not a plan's"):
        read_plan(f)


def test_trends_read_as_an_inspector_reads_them(tmp_path):
    """The drawing's items first in the drawing's order, features in natural order (F2 before F10), parts by
    their serials (a serial inspected twice told apart), the unit on the y axis, and a value past its limit
    marked out of specification and said first, whether or not SPC raises an alarm."""
    from types import SimpleNamespace

    from scanqc.app.production.characteristics import DRAWING, FEATURES, SURFACE, Characteristic
    from scanqc.app.production.store import ResultStore
    from scanqc.app.production.trends import figure, trends
    from scanqc.app.ui.production import trends_text

    store = ResultStore(tmp_path)
    plan = SimpleNamespace(name="line", version=1)
    for serial, d1 in (("SN-1", 35.05), ("SN-2", 35.04), ("SN-1", 34.99)):
        chars = [
            Characteristic("F10: diameter", 5.0, None, None, None, 1e-6, "mm", FEATURES),
            Characteristic("F2: diameter", 5.0, None, None, None, 1e-6, "mm", FEATURES + 10),
            Characteristic("deviation mean", 0.001, -0.1, 0.1, None, 1e-6, "mm", SURFACE),
            Characteristic("diameter 1", d1, 34.8, 35.0, "fail", 1e-6, "mm", DRAWING + 100),
            Characteristic("position 1", 0.01, None, 0.75, "pass", 1e-6, "mm", DRAWING),
        ]
        store.add(plan=plan, part=serial, scan="s.ply", status="ok", verdict="fail", reason="", chars=chars)
    t = trends(store, "line")
    assert [c["name"] for c in t["characteristics"]] == [
        "position 1",
        "diameter 1",
        "deviation mean",
        "F2: diameter",
        "F10: diameter",
    ]
    labels = [p["label"] for p in t["parts"]]
    assert labels == ["SN-1", "SN-2", "SN-1 #2"]
    d1 = t["characteristics"][1]
    assert d1["out_of_spec"] == [0, 1] and d1["unit"] == "mm"
    text = trends_text(t)
    assert "1 out of specification" in text and "**diameter 1** out of specification on SN-1, SN-2" in text
    fig = figure(d1, labels)
    assert fig.layout.yaxis.title.text == "mm" and list(fig.data[0].x) == labels
    assert fig.data[1].name == "out of specification" and list(fig.data[1].x) == ["SN-1", "SN-2"]


def test_a_results_store_from_before_units_gains_them(tmp_path):
    import sqlite3

    from scanqc.app.production.store import ResultStore

    db = sqlite3.connect(tmp_path / "results.sqlite")
    db.executescript(
        "CREATE TABLE parts (id INTEGER PRIMARY KEY AUTOINCREMENT, plan TEXT NOT NULL, plan_version INTEGER NOT NULL,"
        " part TEXT NOT NULL, scan TEXT NOT NULL, time TEXT NOT NULL, status TEXT NOT NULL, verdict TEXT, reason TEXT,"
        " summary TEXT); CREATE TABLE chars (part_id INTEGER NOT NULL, name TEXT NOT NULL, value REAL NOT NULL,"
        " lsl REAL, usl REAL, verdict TEXT, resolution REAL NOT NULL DEFAULT 0, PRIMARY KEY (part_id, name));"
        "INSERT INTO parts VALUES (1, 'old', 1, 'A', 's', 't', 'ok', 'pass', '', NULL);"
        "INSERT INTO chars VALUES (1, 'deviation mean', 0.5, -1, 1, NULL, 0);"
    )
    db.commit()
    db.close()
    parts, series = ResultStore(tmp_path).series("old")
    assert [p["part"] for p in parts] == ["A"] and series["deviation mean"]["unit"] == ""
