"""Where the bundled samples are: the repository's samples/ (editable install, a checkout) or
``$SCANQC_SAMPLES``."""

from __future__ import annotations

import os
from pathlib import Path


def samples_dir() -> Path:
    env = os.environ.get("SCANQC_SAMPLES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1] / "samples"


def sample(rel: str) -> Path:
    p = samples_dir() / rel
    if not p.is_file():
        from scanqc.registration import InputError

        raise InputError("bundled sample not found (set SCANQC_SAMPLES to the samples folder)", path=str(p))
    return p
