"""Every status and verdict a result can carry, stated once, and the plain-JSON form of results (the
results themselves live with their stages: :mod:`.pairwise.result`, :mod:`.multiview.results`, ...)."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from scanqc.registration.errors import ParameterError

# Every status and verdict a result can carry, stated once (the front ends read these names).
PairStatus = Literal["ok", "failed"]  # a registration or an inspection: trusted, or not (with the reason)
Verdict = Literal["pass", "fail"]  # an inspected part: within its tolerance share, or rejected
StitchStatus = Literal["ok", "partial", "failed"]  # every usable scan placed / some left out / fewer than two
ScanStatus = Literal["placed", "unplaced", "duplicate", "unreadable"]
EdgeStatus = Literal["kept", "rejected", "failed"]
EdgeKind = Literal["global", "overlap"]


def check_literal(name: str, value, kind) -> None:
    """Refuse a status outside its Literal (a typo would otherwise reach the front ends)."""
    if value not in get_args(kind):
        raise ParameterError(f"{name} must be one of {', '.join(get_args(kind))}, got {value!r}")


def jsonable(x):
    """Plain-JSON version of results: arrays to lists, numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x
