"""The excursion limit (no point, or no region larger than a size, beyond k times the band) on the demo
part's real-CAD scan: it passes at 99 % within +/-0.01 inch with one bump at +0.0206 inch (2.06 times the
limit), so a limit of 2 fails it, a region allowance wider than the bump passes it, and every front end
(library, request model, CLI, plan) says the same."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scanqc.app.requests import InspectOptions, RequestError, build
from scanqc.registration import InspectConfig, ParameterError, inspect, load_mesh, load_points
from scanqc.registration.inspection.pipeline import rejudge
from scanqc.registration.inspection.statistics import Tolerance

from .test_cli import scanqc

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
SCAN, CAD = SAMPLES / "scans" / "featuretype_scan.ply", SAMPLES / "cad" / "featuretype.STL"


@pytest.fixture(scope="module")
def demo():
    cfg = InspectConfig(Tolerance.symmetric(0.01), pass_pct=99.0, scan_units="inch", cad_units="inch")
    return inspect(load_points(SCAN), load_mesh(CAD), config=cfg, seed=0)


def test_a_pass_with_a_bump_twice_the_band_fails_the_limit_and_says_where(demo):
    assert demo.verdict == "pass" and demo.stats.max > 2 * 0.01  # the pass share hides the bump
    r = rejudge(demo, demo.tolerance, excursion_limit=(2.0, None))
    assert r.verdict == "fail"
    (p,) = [p for p in r.notes if p.code == "excursion_limit"]
    beyond = np.count_nonzero(np.abs(demo.deviations) > 0.02)
    assert p.details["points"] == beyond > 0
    assert p.details["worst"] == pytest.approx(demo.stats.max) and p.details["limit"] == pytest.approx(0.02)
    assert "beyond 2 times the band" in r.reason
    wide = rejudge(demo, demo.tolerance, excursion_limit=(2.0, 0.5))  # the bump is a few points: under 0.5 inch
    assert wide.verdict == "pass" and "nothing beyond 2 times the band larger than 0.5" in wide.reason
    small = rejudge(demo, demo.tolerance, excursion_limit=(2.0, 1e-6))
    assert small.verdict == "fail" and small.notes[-1].details["largest"] > 1e-6
    assert rejudge(r, demo.tolerance, excursion_limit=None).verdict == "pass"  # the limit taken off again
    assert rejudge(r, Tolerance.symmetric(0.011)).verdict == "pass"  # kept, and 2.06x of 0.01 is 1.9x of 0.011


@pytest.mark.parametrize(
    "k, size, words",
    [
        (0.5, None, "from 1 to 1e6"),
        (float("nan"), None, "from 1 to 1e6"),
        (None, 0.1, "needs max_excursion"),
        (2.0, -1.0, "positive length"),
    ],
)
def test_a_meaningless_limit_is_refused(k, size, words):
    with pytest.raises(ParameterError, match=words):
        InspectConfig(Tolerance.symmetric(0.01), max_excursion=k, excursion_size=size)
    with pytest.raises(RequestError):
        build(InspectOptions, tolerance=0.01, max_excursion=k, excursion_size=size)


def test_the_cli_and_a_plan_carry_the_limit(tmp_path):
    from scanqc.app.production.plan import Plan, read_plan, write_plan

    out = tmp_path / "out"
    p = scanqc(
        "inspect",
        SCAN,
        CAD,
        "--scan-units",
        "inch",
        "--cad-units",
        "inch",
        "--tolerance",
        "0.01",
        "--pass-pct",
        "99",
        "--max-excursion",
        "2",
        "--out",
        out,
    )
    assert p.returncode == 0 and p.stdout.startswith("FAIL:") and "beyond 2 times the band" in p.stdout, p.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["max_excursion"] == 2.0 and summary["verdict"] == "fail"
    assert any(q["code"] == "excursion_limit" for q in summary["problems"] + summary["notes"])
    plan = Plan(name="p", version=1, cad="cad.stl", options=InspectOptions(tolerance=0.01, max_excursion=2))
    write_plan(plan, tmp_path / "plan.json")
    assert read_plan(tmp_path / "plan.json").options.to_config().max_excursion == 2.0


def test_the_decision_rule_is_changed_without_a_new_run():
    """The shipped NIST CTC-01 scan: the datum-C hole (35 +0.2/-0) is made at nominal and measures
    34.9999, a hair under its lower limit: FAIL by the simple rule, 'not proven' by ISO 14253-1 (its
    expanded uncertainty straddles the limit); the enlarged datum-B hole (35 +0/-0.2, made 0.04 over)
    fails by both."""
    cad = load_mesh(SAMPLES / "cad" / "nist_pmi" / "nist_ctc_01_asme1_ap242.stp")
    r = inspect(
        load_points(SAMPLES / "scans" / "nist_ctc_01_scan.ply"),
        cad,
        config=InspectConfig(Tolerance.symmetric(0.1), scan_units="mm"),
        seed=0,
    )
    sizes = {d.name: d for d in r.part.dimensions}
    assert sizes["diameter 2"].verdict == "fail" and 35 - 1e-3 < sizes["diameter 2"].measured < 35.0
    assert sizes["diameter 1"].verdict == "fail" and sizes["diameter 1"].measured == pytest.approx(35.04, abs=2e-3)
    iso = rejudge(r, r.tolerance, decision_rule="iso14253")
    sizes = {d.name: d for d in iso.part.dimensions}
    assert sizes["diameter 2"].verdict == "not proven" and sizes["diameter 1"].verdict == "fail"
    assert iso.part.decision_rule == "iso14253" and iso.config.decision_rule == "iso14253"
    assert iso.verdict == "fail" and "diameter 2" not in iso.reason.split("drawing:")[-1]
    back = rejudge(iso, r.tolerance, decision_rule="simple")
    assert [d.verdict for d in back.part.dimensions] == [d.verdict for d in r.part.dimensions]
