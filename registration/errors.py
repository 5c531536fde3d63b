"""Decisions as data: typed errors raised by the library, and :class:`Problem`, the refusal or warning a
result carries. Every problem and error has a stable ``code`` from :data:`CODES`; front ends choose their
words (and exit codes, HTTP statuses) by it, never by searching the message, which is the library's own
sentence with the figures for a log or a report."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

# code -> what it means. Stable: scripts, the API's clients and the front ends' word tables depend on them.
CODES: dict[str, str] = {
    # errors
    "bad_input": "the input data cannot be used (unreadable, empty, non-finite, wrong shape, unknown format)",
    "bad_parameter": "an option outside its meaningful range",
    "units_mismatch": "the scan's size does not fit the CAD's in the units given or assumed",
    "size_mismatch": "the units were stated and no unit makes the scan's size fit the CAD's: another part",
    # a pose that cannot be trusted
    "low_overlap": "too few points lie on the other surface",
    "surfaces_cross": "the surfaces only cross: point-to-plane residuals spread over the inlier band",
    "marginal": "the pose barely passes both the overlap and the surface check",
    "ambiguous": "a different pose scores nearly as well after full refinement",
    "not_certified": "the certified global stage could not certify the pose",
    "too_few_points": "too few points for the stage to work on",
    "degenerate": "the points do not determine the shape (collinear for a plane, coplanar for a sphere, an arc's "
    "inscribed circle, a radius that runs away)",
    "alignment_failed": "the global alignment to the CAD could not be trusted",
    "symmetric_part": "the part is (nearly) symmetric: another pose fits as well as the chosen one",
    "no_good_pose": "no pose fits well and another fits nearly as well",
    "datums_unavailable": "the datum alignment asked for cannot be set up",
    "rps_unavailable": "the RPS alignment asked for cannot be set up",
    # notes on a trusted inspection
    "twin_pose_kept": "the first fit had settled in a symmetric twin pose; a better one was kept",
    "better_pose_kept": "the first fit was not the best pose; a better one was kept",
    "still_doubtful": "the best pose found still leaves a doubt (a large defect, the wrong part, or a missed pose)",
    "strays_set_aside": "the global alignment ran again without isolated stray points",
    "as_given": "the scan already lay on the CAD as given: the global alignment was skipped",
    "alignment_undecided": "the global alignment could not tell two poses apart; the fit told them apart",
    "mesh_check": "the CAD mesh has a defect that makes some signs uncertain",
    "flexible": "a smooth deformation was taken out before judging (flexible part)",
    "on_datums": "the map is on the drawing's datums",
    "on_rps": "the map is on the RPS points",
    "drawing_fails": "a characteristic of the drawing is out of tolerance",
    "excursion_limit": "a point, or a region larger than the size allowed, lies beyond k times the band",
    "no_overlap": "the two epochs of a comparison do not overlap: there are no distances to report",
    # GD&T items and datums that cannot be judged
    "not_evaluated": "the characteristic cannot be judged (its reason says why)",
    "datum_undefined": "a datum the frame names is not defined or not usable",
}


class ScanQCError(Exception):
    """Base class of every error the library raises on purpose; ``code`` is one of :data:`CODES`."""

    code = "bad_input"


class InputError(ScanQCError, ValueError):
    """Bad input data: unreadable, empty, non-finite, wrong shape, unknown format.

    ``path`` names the offending file when there is one; the message always says why.
    """

    code = "bad_input"

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path = path
        self.reason = message
        super().__init__(f"{path}: {message}" if path else message)


class ParameterError(ScanQCError, ValueError):
    """An option outside its meaningful range (negative voxel, unknown method, ...)."""

    code = "bad_parameter"


class UnitsMismatch(InputError):
    """The scan's extent does not fit the CAD's in the units given or assumed: wrong units, or another
    part. Front ends add how their user states the units."""

    code = "units_mismatch"


class SizeMismatch(UnitsMismatch):
    """The units were stated and no unit makes the scan's extent fit the CAD's: most likely another part."""

    code = "size_mismatch"


@dataclass(frozen=True)
class Problem:
    """A refusal or a warning: ``code`` (one of :data:`CODES`), the library's ``message`` with the figures,
    and the figures themselves in ``details``."""

    code: str
    message: str
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.code not in CODES:
            raise ValueError(f"unknown problem code {self.code!r}")

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message, "details": dict(self.details)}


def messages(problems: tuple[Problem, ...]) -> str:
    """The problems' messages as one line (a result's ``reason``)."""
    return "; ".join(p.message for p in problems)


T = TypeVar("T")


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """A value, or why there is none: one typed result instead of "a value or a reason string"."""

    value: T | None = None
    problem: Problem | None = None

    @classmethod
    def of(cls, value: T) -> Outcome[T]:
        return cls(value=value)

    @classmethod
    def refused(cls, code: str, message: str, **details: Any) -> Outcome[T]:
        return cls(problem=Problem(code, message, details))

    @property
    def ok(self) -> bool:
        return self.problem is None

    @property
    def why(self) -> str:
        """The refusal's message ("" when there is a value)."""
        return "" if self.problem is None else self.problem.message
