"""Output folders: checked before the work starts, and filled atomically (every file is written in a
hidden staging folder beside them and moved into place only when all of them are written), so a
failure never leaves a half-written report or overwrites a good one with part of a new one."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import uuid
from pathlib import Path


def writable_dir(out, *, what: str = "--out", create: bool = True) -> Path:
    """Prove that ``out`` can be written (creating it, or with ``create=False`` only checking the
    nearest folder that exists, so a check before the work leaves nothing behind); an
    :class:`InputError` naming it otherwise."""
    from scanqc.registration import InputError

    p = Path(out)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} exists and is not a folder", path=str(p))
    try:
        if create:
            p.mkdir(parents=True, exist_ok=True)
        probe = p
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            raise InputError(f"{what}: {probe} is not a folder", path=str(p))
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".scanqc-probe-"):
            pass
    except OSError as exc:
        raise InputError(f"{what}: cannot write there ({exc.strerror or type(exc).__name__})", path=str(p)) from None
    return p


def writable_file(path, *, what: str) -> Path:
    """The folder of an output file can be written (checked before the work starts)."""
    p = Path(path)
    if p.is_dir():
        from scanqc.registration import InputError

        raise InputError(f"{what} is a folder, not a file", path=str(p))
    writable_dir(p.parent if str(p.parent) else ".", what=f"{what}'s folder", create=False)
    return p


@contextlib.contextmanager
def staged(out):
    """Yield a staging folder inside ``out``; on success every file in it replaces its namesake in
    ``out``; on failure nothing in ``out`` changes. Writing errors become :class:`InputError`."""
    from scanqc.registration import InputError

    out = writable_dir(out)
    tmp = out / f".partial-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        yield tmp
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
    except OSError as exc:
        raise InputError(f"could not write the outputs ({exc.strerror or type(exc).__name__})", path=str(out)) from None
    except UnicodeError:
        raise InputError("could not write the outputs (a name that is not valid text)", path=str(out)) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def display_name(path) -> str:
    """A file's name as text that can always be written (bytes that are not UTF-8 shown as U+FFFD)."""
    return os.fsencode(str(path)).decode("utf-8", "replace")
