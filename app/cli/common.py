"""What every command shares: exit codes, the bad-input guard, the progress bar, JSON output, and
the options that come straight from the request models (help and defaults stated once there)."""

from __future__ import annotations

import contextlib
import json
import sys
from inspect import Parameter, Signature
from pathlib import Path

import typer

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def fail_input(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def out_folder(out: Path) -> Path:
    """An ``--out`` that is a folder or not there yet (exit 2 when it is a file)."""
    if out.exists() and not out.is_dir():
        fail_input(f"--out {out} exists and is not a folder")
    return out


def request(model, **fields):
    """Build a request model from the command's options; a bad option is exit 2 with its reason."""
    from scanqc.app.requests import RequestError, build

    try:
        return build(model, **fields)
    except RequestError as exc:
        fail_input(str(exc))


def read_init(path: Path | None):
    """The ``--init`` file as a 4x4 nested list (None when not given)."""
    if path is None:
        return None
    from scanqc.app.requests import RequestError, parse_matrix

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
    from scanqc.app._stdout import stdout_to_stderr
    from scanqc.app.progress import StderrProgress
    from scanqc.app.requests import RequestError
    from scanqc.registration import InputError, ParameterError
    from scanqc.registration.errors import UnitsMismatch

    bar = StderrProgress(enabled=not quiet and sys.stderr.isatty())  # a bar is for a person at a terminal
    try:
        with stdout_to_stderr():
            yield bar
    except UnitsMismatch as exc:
        bar.close()
        stated = exc.code == "size_mismatch"  # the units were said already: no hint to say them
        fail_input(str(exc) if stated else f"{exc} Say them with --scan-units / --cad-units.")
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


def arg(name: str, annotation, help: str) -> Parameter:
    """A positional argument of a command built with :func:`takes`."""
    return Parameter(name, Parameter.KEYWORD_ONLY, default=typer.Argument(..., help=help), annotation=annotation)


def opt(name: str, annotation, default, *flags: str, help: str) -> Parameter:
    """A front-end-only option of a command built with :func:`takes` (files, output choices)."""
    flags = flags or (f"--{name.replace('_', '-')}",)
    return Parameter(
        name, Parameter.KEYWORD_ONLY, default=typer.Option(default, *flags, help=help), annotation=annotation
    )


def takes(model, *, before=(), after=(), exclude=()):
    """Give a command every field of a request model as an option: ``--name-with-dashes``, the
    field's type (Literal fields become choices), default and description. typer reads the
    command's ``__signature__``, so the options cannot drift from the model (nor from the API,
    whose form is the same model)."""

    def decorate(fn):
        fields = [
            opt(name, f.annotation, f.default, *_flags(name, f), help=f.description or "")
            for name, f in model.model_fields.items()
            if name not in exclude
        ]
        fn.__signature__ = Signature([*before, *fields, *after])
        return fn

    return decorate


def _flags(name: str, f) -> tuple[str, ...]:
    """A field's own flag: its alias; for a switch that is on by default, ``--x/--no-x`` (a bare
    ``--x`` could only turn it on)."""
    if f.annotation is bool and f.default is True:
        dash = (f.alias or name).replace("_", "-")
        return (f"--{dash}/--no-{dash}",)
    return (f"--{f.alias}",) if f.alias else ()


def split(model, kw: dict) -> tuple[dict, dict]:
    """(the model's fields, the rest) of a command's keyword arguments."""
    mine = {k: v for k, v in kw.items() if k in model.model_fields}
    return mine, {k: v for k, v in kw.items() if k not in mine}


TERMINAL = (
    opt("as_json", bool, False, "--json", help="Print exactly one JSON object on stdout."),
    opt("quiet", bool, False, "--quiet", "-q", help="No progress bar."),
)
