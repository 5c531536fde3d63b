"""Typed errors raised by the library. Front ends map them to exit codes / HTTP statuses."""

from __future__ import annotations


class ScanQCError(Exception):
    """Base class of every error the library raises on purpose."""


class InputError(ScanQCError, ValueError):
    """Bad input data: unreadable, empty, non-finite, wrong shape, unknown format.

    ``path`` names the offending file when there is one; the message always says why.
    """

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path = path
        self.reason = message
        super().__init__(f"{path}: {message}" if path else message)


class ParameterError(ScanQCError, ValueError):
    """An option outside its meaningful range (negative voxel, unknown method, ...)."""


class UnitsMismatch(InputError):
    """The scan's extent does not fit the CAD's in the units given or assumed: wrong units, or another
    part. Front ends add how their user states the units."""
