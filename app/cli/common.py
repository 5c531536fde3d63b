"""What every command shares: exit codes, the bad-input guard, the progress bar, JSON output, and
the options that come straight from the request models (help and defaults stated once there)."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Optional

import typer

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def fail_input(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def request(model, **fields):
    """Build a request model from the command's options; a bad option is exit 2 with its reason."""
    from ..requests import RequestError, build

    try:
        return build(model, **fields)
    except RequestError as exc:
        fail_input(str(exc))


def read_init(path: Optional[Path]):
    """The ``--init`` file as a 4x4 nested list (None when not given)."""
    if path is None:
        return None
    from ..requests import RequestError, parse_matrix

    try:
        return parse_matrix(Path(path).read_text(), name=str(path))
    except OSError as exc:
        fail_input(f"{path}: cannot read ({exc.strerror or exc})")
    except RequestError as exc:
        fail_input(str(exc))


@contextlib.contextmanager
def running(quiet: bool):
    """The progress bar, with fd 1 pointed at stderr while the library runs (native code may print)
    and bad input met while computing turned into exit 2 with a one-line reason."""
    from registration import InputError, ParameterError

    from .._stdout import stdout_to_stderr
    from ..progress import StderrProgress
    from ..requests import RequestError

    bar = StderrProgress(enabled=not quiet)
    try:
        with stdout_to_stderr():
            yield bar
    except (InputError, ParameterError, RequestError) as exc:
        bar.close()
        fail_input(str(exc))
    except MemoryError:
        bar.close()
        fail_input("not enough memory for these inputs")
    bar.close()


def emit(obj: dict, as_json: bool, human) -> None:
    if as_json:
        sys.stdout.write(json.dumps(obj, allow_nan=False, default=_json_default) + "\n")
    else:
        human(obj)


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x).__name__)


def option(model, field: str, *flags: str, **kw):
    """A typer option whose default and help are the request model's."""
    from ..requests import HELP

    f = model.model_fields[field]
    return typer.Option(f.default, *(flags or (f"--{field.replace('_', '-')}",)), help=HELP[field], **kw)


JSON_OPTION = typer.Option(False, "--json", help="Print exactly one JSON object on stdout.")
QUIET_OPTION = typer.Option(False, "--quiet", "-q", help="No progress bar.")
INIT_HELP = "Known 4x4 transform (text or JSON): skips the global stage."
