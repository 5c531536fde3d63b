"""Decisions as data: coded problems from the library, words chosen by code in the front ends, and the report's
method section saying what actually ran, path by path."""

from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from scanqc.app.report.method import method_rows, method_summary
from scanqc.app.words import PROBLEM_WORDS, VERDICT_WORDS, plain_words
from scanqc.registration import InspectConfig, Mesh, Tolerance, align, inspect
from scanqc.registration.errors import CODES, Outcome, Problem
from scanqc.registration.pairwise.verify import Agreement, verify
from scanqc.registration.transforms import apply, make_transform

ROOT = Path(__file__).resolve().parents[1]


def test_a_problem_code_must_be_one_of_the_table():
    assert Problem("low_overlap", "x").to_dict() == {"code": "low_overlap", "message": "x", "details": {}}
    with pytest.raises(ValueError, match="unknown problem code"):
        Problem("lowoverlap", "a typo")
    assert Outcome.refused("datum_undefined", "datum Q", datum="Q").problem.details == {"datum": "Q"}
    assert Outcome.of(3).ok and Outcome.of(3).why == ""


@pytest.mark.parametrize(
    ("fitness", "plane_rmse", "codes"),
    [(0.05, 0.1, {"low_overlap"}), (0.9, 0.5, {"surfaces_cross"}), (0.16, 0.3, {"marginal"}), (0.9, 0.1, set())],
)
def test_the_trust_rule_says_which_check_failed_by_code(fitness, plane_rmse, codes):
    trust = verify(
        Agreement(fitness=fitness, overlap=float("nan"), rmse=0.1, plane_rmse=plane_rmse, tau=1.0),
        min_fitness=0.15,
        max_plane_rmse_ratio=0.4,
    )
    assert set(trust.codes) == codes and trust.trusted == (not codes)


def test_a_registration_that_cannot_be_trusted_carries_its_codes(rng):
    """Two unrelated clouds: failed, with coded problems in the result and its JSON."""
    a = rng.normal(size=(3000, 3)) * [1.0, 0.3, 0.05]
    b = rng.uniform(-1, 1, size=(3000, 3)) * [0.2, 1.0, 1.0]
    r = align(a, b, seed=0)
    assert not r.ok and r.problems and all(p.code in CODES for p in r.problems)
    assert r.to_dict()["problems"][0]["code"] == r.problems[0].code
    assert r.reason.startswith(r.problems[0].message)


def test_words_are_chosen_by_code_never_by_the_message():
    misleading = Problem("low_overlap", "units mismatch: ambiguous: alignment to the CAD failed")
    assert plain_words([misleading]) == PROBLEM_WORDS["low_overlap"]
    wrapped = Problem("alignment_failed", "the global stage gave up", {"codes": ["ambiguous"]})
    assert plain_words([wrapped]) == PROBLEM_WORDS["ambiguous"]  # the alignment failed because two poses tie
    assert (
        plain_words([Problem("alignment_failed", "?", {"codes": ["low_overlap"]})]) == PROBLEM_WORDS["alignment_failed"]
    )
    assert plain_words([]) == "The inspection could not be done."
    assert set(VERDICT_WORDS.values()) == {"PASS", "FAIL", "NOT INSPECTED"}


def test_no_front_end_reads_meaning_out_of_a_message():
    """No ``"..." in x.reason`` / ``x.message``, and no startswith/endswith on them, in app/ or the library."""
    texts = {"reason", "message", "label", "why"}
    bad = []
    for f in [*(ROOT / "app").rglob("*.py"), *(ROOT / "registration").rglob("*.py")]:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Compare) and any(isinstance(o, (ast.In, ast.NotIn)) for o in node.ops):
                right = node.comparators[-1]
                if isinstance(right, ast.Attribute) and right.attr in texts:
                    bad.append(f"{f.relative_to(ROOT)}:{node.lineno}")
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                if node.func.attr in ("startswith", "endswith", "replace") and isinstance(
                    node.func.value, ast.Attribute
                ):
                    if node.func.value.attr in texts:
                        bad.append(f"{f.relative_to(ROOT)}:{node.lineno}")
    assert not bad, bad


def _block():
    block = trimesh.util.concatenate(
        [
            trimesh.creation.box((40.0, 20.0, 10.0)),
            trimesh.creation.box(
                (10.0, 10.0, 10.0), transform=trimesh.transformations.translation_matrix((15.0, 5.0, 10.0))
            ),
        ]
    )
    points, _ = trimesh.sample.sample_surface(block, 4000, seed=0)
    return Mesh(np.asarray(block.vertices, float), np.asarray(block.faces)), np.asarray(points, dtype=np.float64)


@pytest.fixture(scope="module")
def inspected():
    """The same L-shaped block inspected three ways: turned away (global registration), where it lies (as
    given), and from an initial transform."""
    cad, points = _block()
    c, s = np.cos(np.radians(40.0)), np.sin(np.radians(40.0))
    T = make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), (30.0, -20.0, 15.0))
    config = InspectConfig(Tolerance.symmetric(0.1), features=False)
    return {
        "global": inspect(apply(T, points), cad, config=config),
        "as_given": inspect(points, cad, config=config),
        "init": inspect(apply(T, points), cad, config=config, T_init=np.linalg.inv(T)),
    }


def test_the_method_section_says_how_the_start_pose_was_found(inspected):
    g, given, init = inspected["global"], inspected["as_given"], inspected["init"]
    assert (g.pose_start, given.pose_start, init.pose_start) == ("global", "as_given", "init")
    assert all(r.ok for r in inspected.values())
    rows = dict(method_rows(g))
    assert "RANSAC" in rows["start pose"] and "point-to-plane ICP" in rows["start pose"]
    assert "candidate poses refitted" in rows["pose search"]
    assert "no global registration ran" in dict(method_rows(given))["start pose"]
    assert "already on the CAD" in method_summary(given)
    assert "initial transform" in dict(method_rows(init))["start pose"]
    assert dict(method_rows(init))["pose search"].startswith("none")
    assert "initial transform given" in method_summary(init)


@pytest.mark.parametrize(
    ("global_method", "icp", "words"),
    [
        ("fgr", "point_to_plane", ("Fast Global Registration", "point-to-plane ICP")),
        ("certified", "gicp", ("certified estimate", "generalized ICP")),
        ("ransac", "ndt", ("RANSAC", "NDT")),
        ("ransac", "colored", ("RANSAC", "colored ICP")),
        ("ransac", "point_to_point", ("RANSAC", "point-to-point ICP")),
    ],
)
def test_the_method_section_names_the_global_and_icp_methods_that_ran(inspected, global_method, icp, words):
    g = inspected["global"]
    r = replace(g, alignment=replace(g.alignment, global_method=global_method, method=icp))
    start = dict(method_rows(r))["start pose"]
    assert all(w in start for w in words), start
    assert global_method.upper() in method_summary(r)


def test_the_method_section_names_the_reference_the_map_is_on(inspected):
    g = inspected["global"]
    assert "best fit to the whole surface" in dict(method_rows(g))["reference"]
    datums = replace(
        g,
        config=replace(g.config, reference="datums", features=True),
        how=(Problem("on_datums", "map on the datums A|B|C", {"datums": ["A", "B", "C"]}),),
    )
    assert "datums A|B|C" in dict(method_rows(datums))["reference"] and "datum alignment" in method_summary(datums)
    rps = replace(
        g,
        config=replace(g.config, reference="rps", rps=("0,0,0", "1,0,0", "0,1,0")),
        how=(Problem("on_rps", "map on 3 RPS points", {"points": 3}),),
    )
    assert "3 RPS points" in dict(method_rows(rps))["reference"] and "RPS alignment" in method_summary(rps)
    flex = replace(g, how=(Problem("flexible", "flexible: bending up to 0.2 taken out"),))
    assert "bending up to 0.2" in dict(method_rows(flex))["reference"]


def test_no_inlier_at_all_is_said_as_low_overlap_not_as_an_infinite_residual():
    """A scan left out of a stitch read "point-to-plane RMSE inf is inf of the inlier distance": with no point
    near the other surface the overlap is the whole story."""
    trust = verify(
        Agreement(fitness=0.0, overlap=0.0, rmse=float("inf"), plane_rmse=float("inf"), tau=1.0),
        min_fitness=0.15,
        max_plane_rmse_ratio=0.4,
    )
    assert trust.codes == ("low_overlap",) and "inf" not in trust.reason and not trust.trusted


def test_a_wrong_part_with_its_units_stated_is_said_as_another_part_not_a_unit():
    """Stated units that no other unit would fix: not a units mistake but another part (its own code and
    words); a stated unit another unit would fix stays a units mismatch, with that unit named."""
    from scanqc.app.words import PROBLEM_WORDS
    from scanqc.registration.errors import SizeMismatch, UnitsMismatch
    from scanqc.registration.units import check_stated

    cube = np.array([[0, 0, 0], [1, 1, 1.0]]) * np.r_[np.ones(3)]
    with pytest.raises(SizeMismatch) as e:
        check_stated(cube * 8.0, cube, "mm", "mm")  # 8x, and no unit brings it into range
    assert e.value.code == "size_mismatch" and "another part" in PROBLEM_WORDS[e.value.code]
    with pytest.raises(UnitsMismatch) as e:
        check_stated(cube * 0.6 / 25.4, cube, "mm", "mm")  # a scan in inch stated in mm
    assert e.value.code == "units_mismatch" and "in inch it would span" in str(e.value)
