"""`scanqc` command line. Contract (stable): ../shared/DESIGN.md and the README.

Exit codes: 0 success; 1 the computation ran but failed (registration could not be trusted);
2 bad input (unreadable file, unknown format, empty cloud, bad option), with a one-line reason on
stderr and no traceback. With ``--json`` exactly one JSON object is printed on stdout.

One module per command family (align, inspect + inspect-batch, stitch, rgbd, serve + api); each builds the
job's request model (:mod:`scanqc.app.requests`) and runs the job's task (:mod:`scanqc.app.tasks`).
"""

from __future__ import annotations

import logging
import sys

import typer

from scanqc.app.cli.align import align
from scanqc.app.cli.common import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK
from scanqc.app.cli.compare import compare
from scanqc.app.cli.fit import fit
from scanqc.app.cli.inspect import inspect, inspect_batch
from scanqc.app.cli.plan import plan_app, trends
from scanqc.app.cli.rgbd import rgbd
from scanqc.app.cli.sequence import odometry, trajectory_error
from scanqc.app.cli.serve import api, serve
from scanqc.app.cli.stitch import stitch

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="ScanQC: trustworthy 3D scan registration and inspection.",
)
app.command()(align)
app.command()(inspect)
app.command("inspect-batch")(inspect_batch)
app.add_typer(plan_app, name="plan")
app.command()(trends)
app.command()(stitch)
app.command()(rgbd)
app.command()(fit)
app.command()(compare)
app.command()(odometry)
app.command("trajectory-error")(trajectory_error)
app.command()(serve)
app.command()(api)


def _version(value: bool) -> None:
    if value:
        from scanqc.registration import __version__

        typer.echo(f"scanqc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log details on stderr."),
) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        stream=sys.stderr,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if verbose:
        logging.captureWarnings(True)
    else:  # other libraries' warnings (numpy, the STEP reader) would stand before the one-line answer
        import warnings

        warnings.simplefilter("ignore")
        for name in ("trimesh", "py.warnings"):
            logging.getLogger(name).setLevel(logging.ERROR)


def main() -> None:
    """Console-script entry point: a usage error is one line on stderr and exit 2 (the contract);
    nothing escapes as a traceback."""
    _one_shot_collections(sys.argv[1:])
    try:
        _main()
    finally:
        _skip_final_collection()


LONG_LIVED = ("serve", "api")  # servers keep the interpreter's default garbage collection


def _one_shot_collections(args: list[str]) -> None:
    """A one-shot command collects cyclic garbage less often: the default thresholds ran 629
    collections, 0.43 s, during a 10 M-point inspection (most of them walking every object the
    imports of Open3D, numba and matplotlib made), (10000, 50, 50) ran 43 in 0.1 s, at the same peak
    memory (the arrays are freed by reference counting, not by the collector)."""
    import gc

    command = next((a for a in args if not a.startswith("-")), "")
    if command not in LONG_LIVED:
        gc.set_threshold(10_000, 50, 50)


def _skip_final_collection() -> None:
    """The command's work is done and its files are closed: the interpreter's last garbage collection
    over every object that Open3D, numba and matplotlib created (0.45-0.9 s after a 10 M-point
    inspection, measured) would free nothing that matters to a process about to exit, so the objects
    alive now are frozen out of it. Reference counting, atexit handlers and flushing still happen."""
    import gc

    gc.disable()
    gc.freeze()


def _main() -> None:
    from typer.exceptions import TyperException

    try:
        code = app(standalone_mode=False)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except TyperException as exc:  # usage errors (bad option value, missing argument), aborts
        msg = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        msg = " ".join(msg.split()).replace("Value error, ", "")
        if msg:  # (no message: the help was printed, as when no command is given)
            typer.echo(f"error: {msg}", err=True)
        sys.exit(getattr(exc, "exit_code", EXIT_BAD_INPUT) or EXIT_BAD_INPUT)
    sys.exit(code if isinstance(code, int) else EXIT_OK)


__all__ = ["app", "main", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT"]
