"""What an inspection is asked: the tolerance band, the pass share, units, the fit's budget, the
reference (best fit, datums, RPS), features, sections and the flexible-part field; validated on creation."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from scanqc.registration.config import AlignConfig, _positive
from scanqc.registration.errors import ParameterError
from scanqc.registration.gdt.rps import rps_point
from scanqc.registration.gdt.sizes import SIZE_METHODS, STANDARDS
from scanqc.registration.inspection.excursion import check_limit
from scanqc.registration.inspection.section import section_plane
from scanqc.registration.inspection.statistics import Tolerance
from scanqc.registration.units import factor


@dataclass(frozen=True)
class InspectConfig:
    """tolerance : accepted deviation band (CAD units after unit conversion)
    pass_pct : the part passes when at least this share of points is within tolerance
    signed : False reports unsigned distances (the band is then [0, upper])
    scan_units / cad_units : say the units; when both are None a mismatch is detected and refused
    fit_points : scan points used by the surface fit (seeded subset); deviations use all
    """

    tolerance: Tolerance
    pass_pct: float = 99.5
    signed: bool = True
    scan_units: str | None = None
    cad_units: str | None = None
    align: AlignConfig = field(default_factory=AlignConfig)
    fit_points: int = 60_000
    fit_iterations: int = 60
    min_fit_inliers: float = 0.5
    symmetry_ratio: float = 0.99  # a twin pose scoring within 1 % of the chosen one makes the fit ambiguous
    features: bool = True  # measure the B-rep features and judge the PMI (a STEP part)
    decision_rule: str = "simple"  # or "iso14253": conformance proven with the expanded uncertainty
    sections: tuple[str, ...] = ()  # "z=12.5" or "px,py,pz,nx,ny,nz" (scanqc.registration.inspection.section)
    reference: str = "best-fit"  # "datums": the drawing's datum frame (a STEP part with PMI); "rps": the rps points
    rps: tuple[str, ...] = ()  # RPS points "x,y,z" or "x,y,z,dx,dy,dz" (scanqc.registration.gdt.rps)
    form_filter: int = 16  # > 1: form zones after a low-pass over that many neighbouring points (0: the raw zone)
    flexible: bool = (
        False  # the nominal deformed toward the scan by a smooth field (scanqc.registration.inspection.flexible)
    )
    stiffness: float | None = None  # the field's stiffness length (CAD units); None: a tenth of the part's diagonal
    standard: str = "iso"  # sizes: "iso" least squares (ISO 14405-1 GG), "asme" the actual mating envelope
    size_methods: tuple[str, ...] = ()  # "NAME=METHOD": a size measured by its own method (a plan's choice)
    max_excursion: float | None = None  # k: fail when a point (or a region over excursion_size) lies beyond k x band
    excursion_size: float | None = None  # with max_excursion: only a region larger than this (CAD units) fails

    def __post_init__(self) -> None:
        if not isinstance(self.tolerance, Tolerance):
            raise ParameterError("tolerance must be a Tolerance")
        if not isinstance(self.pass_pct, (int, float)) or not 0 < self.pass_pct <= 100:
            raise ParameterError(f"pass_pct must be in (0, 100], got {self.pass_pct!r}")
        if not self.signed and self.tolerance.lower > 0:
            raise ParameterError("unsigned deviations need a band starting at or below 0")
        for u in (self.scan_units, self.cad_units):
            if u is not None:
                factor(u, "mm")  # validates the name
        object.__setattr__(self, "sections", tuple(self.sections))
        for spec in self.sections:
            section_plane(spec)  # validates it
        if self.reference not in ("best-fit", "datums", "rps"):
            raise ParameterError(f"reference must be 'best-fit', 'datums' or 'rps', got {self.reference!r}")
        object.__setattr__(self, "rps", tuple(self.rps))
        if (self.reference == "rps") != bool(self.rps):
            raise ParameterError("an RPS alignment takes its reference points (at least 3), and only it does")
        for spec in self.rps:
            rps_point(spec)
        if not isinstance(self.form_filter, int) or not 0 <= self.form_filter <= 1000:
            raise ParameterError(f"form_filter must be an int in [0, 1000] (0: off), got {self.form_filter!r}")
        _positive("stiffness", self.stiffness, allow_none=True)
        if self.reference == "datums" and not self.features:
            raise ParameterError("a datum alignment measures the datum features: it needs features on")
        if self.decision_rule not in ("simple", "iso14253"):
            raise ParameterError(f"decision_rule must be 'simple' or 'iso14253', got {self.decision_rule!r}")
        check_limit(self.max_excursion, self.excursion_size)
        if self.standard not in STANDARDS:
            raise ParameterError(f"standard must be one of {', '.join(STANDARDS)}, got {self.standard!r}")
        object.__setattr__(self, "size_methods", tuple(self.size_methods))
        self.size_method_map()  # validates them
        if not isinstance(self.fit_points, int) or self.fit_points < 100:
            raise ParameterError("fit_points must be an int >= 100")

    def size_method_map(self) -> dict:
        """The sizes measured by a method of their own: {name: method}."""
        out = {}
        for spec in self.size_methods:
            name, sep, method = str(spec).rpartition("=")
            if not sep or not name.strip() or method.strip() not in SIZE_METHODS:
                raise ParameterError(
                    f"a size method is NAME=METHOD with METHOD one of {', '.join(SIZE_METHODS)}, got {spec!r}"
                )
            out[name.strip()] = method.strip()
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tolerance"] = {"upper": self.tolerance.upper, "lower": self.tolerance.lower}
        return d
