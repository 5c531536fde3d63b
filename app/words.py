"""The front ends' words for the library's decisions, in one table each: verdicts, GD&T verdict cells, and
what to tell an inspector for each problem code (:data:`scanqc.registration.errors.CODES`). Words are
chosen by code, never by searching the library's messages; the messages stay the details."""

from __future__ import annotations

from collections.abc import Iterable

from scanqc.registration.errors import CODES, Problem

# words that cannot be confused (a part's verdict; None: it could not be inspected)
VERDICT_WORDS = {"pass": "PASS", "fail": "FAIL", None: "NOT INSPECTED"}

# a GD&T characteristic's or a size's verdict, in a markdown table cell
VERDICT_HTML = {
    "pass": "PASS",
    "fail": "<b>FAIL</b>",
    "not proven": "<i>NOT PROVEN</i>",
    "not evaluated": "not evaluated",
}
VERDICT_CELLS = {"pass": "PASS", "fail": "**FAIL**", "not proven": "*NOT PROVEN*", "not evaluated": "not evaluated"}

_SYMMETRIC = (
    "The part is (nearly) symmetric: ScanQC cannot tell which way round the scan lies. Pre-align it "
    "(gizmo or picked pairs in *Align*)."
)

# why an inspection could not be done, in an inspector's words, most telling first (the numbers go under details)
PROBLEM_WORDS: dict[str, str] = {
    "no_overlap": "The two epochs do not overlap: there is nothing to compare (another object, or not aligned: try "
    "Align first).",
    "size_mismatch": "This scan is not the size of any view of this CAD, in the units chosen or in any other: is "
    "it a scan of another part?",
    "units_mismatch": (
        "This scan does not match this CAD in size: wrong units, or another part? Choose the "
        "*Scan units* and *CAD units* above."
    ),
    "symmetric_part": _SYMMETRIC,
    "no_good_pose": _SYMMETRIC,
    "ambiguous": _SYMMETRIC,
    "alignment_failed": "This scan could not be placed on this CAD: wrong part, wrong units, or too little of the "
    "part scanned?",
    "low_overlap": "Too little of this scan lies on the CAD's surface: wrong part, wrong units, or no overlap?",
    "datums_unavailable": "The drawing's datums could not be set up on this scan: choose the best fit, or scan "
    "the datum features.",
    "rps_unavailable": "The reference points could not be used on this scan: check that each lies on the "
    "scanned surface.",
}
NOT_DONE = "The inspection could not be done."

if set(PROBLEM_WORDS) - set(CODES):  # a typo here would never be said
    raise RuntimeError(f"words for unknown codes: {sorted(set(PROBLEM_WORDS) - set(CODES))}")


def codes_of(problems: Iterable[Problem]) -> list[str]:
    """Each problem's code, then the codes of what it wraps (an alignment's own problems, in ``details``)."""
    out: list[str] = []
    for p in problems:
        out.append(p.code)
        out.extend(str(c) for c in p.details.get("codes", ()))
    return out


def plain_words(problems: Iterable[Problem]) -> str:
    """Why an inspection could not be done, in an inspector's words: the most telling code's."""
    codes = codes_of(problems)
    for code in PROBLEM_WORDS:
        if code in codes:
            return PROBLEM_WORDS[code]
    return NOT_DONE
