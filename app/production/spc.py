"""Statistical process control of one characteristic measured part after part: an individuals /
moving-range chart (Shewhart), capability (Cp, Cpk) and the Nelson run rules that say a process
has gone out of control.

sigma is the within-process estimate of an individuals chart: the mean moving range over d2 = 1.128
(the expected range of two normal values in sigmas), so a slow drift does not inflate it the way
the overall standard deviation would. Control limits are mean +- 3 sigma (and 3.267 x the mean
moving range for the range chart). Cp = (USL - LSL) / 6 sigma; Cpk = the nearer limit's distance
from the mean over 3 sigma (one-sided when only one limit is given).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

D2 = 1.128  # E[range of 2] / sigma
RESOLUTION = 1e-9  # relative: differences below this share of the values' magnitude are numerical noise, not process
D4 = 3.267  # upper limit factor of the moving-range chart (n = 2)
RULES = ("beyond 3 sigma", "nine on one side", "six rising", "six falling")


@dataclass(frozen=True)
class Alarm:
    rule: str  # one of RULES
    index: int  # the part (0-based, in part order) at which the rule first holds
    detail: str

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Chart:
    values: tuple[float, ...]
    lsl: float | None
    usl: float | None
    mean: float
    sigma: float  # mean moving range / d2 (0 with fewer than two values, or no spread beyond the resolution)
    ucl: float
    lcl: float
    mr_mean: float
    mr_ucl: float
    cp: float | None
    cpk: float | None
    alarms: tuple[Alarm, ...]

    def to_dict(self) -> dict:
        out = asdict(self)
        out["values"] = list(self.values)
        out["alarms"] = [a.to_dict() for a in self.alarms]
        return out


def capability(mean: float, sigma: float, lsl: float | None, usl: float | None) -> tuple[float | None, float | None]:
    """(Cp, Cpk); Cp needs both limits, Cpk one at least; None without spread or limits."""
    if not sigma > 0:
        return None, None
    cp = (usl - lsl) / (6 * sigma) if lsl is not None and usl is not None else None
    sides = [(usl - mean) / (3 * sigma)] if usl is not None else []
    sides += [(mean - lsl) / (3 * sigma)] if lsl is not None else []
    return cp, (min(sides) if sides else None)


def resolution(values, given: float = 0.0) -> float:
    """The smallest difference that counts: the characteristic's own resolution (what its measurement
    can tell apart) and never under numerical noise (RESOLUTION of the largest magnitude)."""
    x = np.asarray(values, dtype=np.float64)
    return max(float(given or 0.0), RESOLUTION * float(np.max(np.abs(x))) if len(x) else 0.0)


def nelson(values, mean: float, sigma: float, *, eps: float | None = None) -> tuple[Alarm, ...]:
    """Rule 1 (a point beyond mean +- 3 sigma), rule 2 (nine in a row on one side of the mean) and rule 3
    (six in a row steadily rising or falling), each reported once per run where it first holds.
    Differences under :func:`resolution` count as none (a value repeated to the last bits is steady)."""
    x = np.asarray(values, dtype=np.float64)
    eps = resolution(x) if eps is None else eps
    out: list[Alarm] = []
    if sigma > eps:
        out += [
            Alarm("beyond 3 sigma", int(i), f"{x[i]:.6g} is {abs(x[i] - mean) / sigma:.2f} sigma from the mean")
            for i in np.flatnonzero(np.abs(x - mean) > 3 * sigma)
        ]
    side = np.where(np.abs(x - mean) > eps, np.sign(x - mean), 0)
    out += _runs(side, 9, "nine on one side", lambda s: f"nine parts in a row {'above' if s > 0 else 'below'} the mean")
    d = np.diff(x)
    step = np.where(np.abs(d) > eps, np.sign(d), 0)
    for sign, rule in ((1, "six rising"), (-1, "six falling")):  # six points: five steps the same way
        out += [
            Alarm(rule, i + 1, f"six parts in a row, each {'higher' if sign > 0 else 'lower'} than the last")
            for i in _run_ends(step == sign, 5)
        ]
    return tuple(sorted(out, key=lambda a: (a.index, RULES.index(a.rule))))


def _run_ends(mask: np.ndarray, length: int) -> list[int]:
    """Index at which each run of True first reaches ``length``."""
    out, run = [], 0
    for i, m in enumerate(mask):
        run = run + 1 if m else 0
        if run == length:
            out.append(i)
    return out


def _runs(side: np.ndarray, length: int, rule: str, say) -> list[Alarm]:
    out = []
    for s in (1, -1):
        out += [Alarm(rule, i, say(s)) for i in _run_ends(side == s, length)]
    return out


def individuals(values, *, lsl: float | None = None, usl: float | None = None, resolution_: float = 0.0) -> Chart:
    """The I-MR chart, capability and Nelson alarms of ``values`` in part order (NaN: not measured on
    that part; left out of the statistics, kept in ``values``). Differences under ``resolution_`` (the
    measurement's own resolution) are no change: a value steady to it has no spread and no alarms."""
    x = np.asarray(values, dtype=np.float64)
    v = x[np.isfinite(x)]
    mean = float(v.mean()) if len(v) else float("nan")
    mr = np.abs(np.diff(v))
    mr_mean = float(mr.mean()) if len(mr) else 0.0
    eps = resolution(v, resolution_)
    if mr_mean <= eps:  # no spread beyond the resolution: a steady value, no capability to compute
        mr_mean = 0.0
    sigma = mr_mean / D2
    cp, cpk = capability(mean, sigma, lsl, usl)
    at = np.flatnonzero(np.isfinite(x))  # alarms name the part, counting the unmeasured ones too
    alarms = tuple(Alarm(a.rule, int(at[a.index]), a.detail) for a in nelson(v, mean, sigma, eps=eps)) if len(v) else ()
    return Chart(
        values=tuple(float(a) for a in x),
        lsl=lsl,
        usl=usl,
        mean=mean,
        sigma=sigma,
        ucl=mean + 3 * sigma,
        lcl=mean - 3 * sigma,
        mr_mean=mr_mean,
        mr_ucl=D4 * mr_mean,
        cp=cp,
        cpk=cpk,
        alarms=alarms,
    )
