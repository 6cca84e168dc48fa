"""The ``satpose`` command. Each subcommand lives in its own module here and
imports its heavy dependencies (torch, moderngl, optuna) only when it runs, so
``satpose --help`` stays fast."""

from __future__ import annotations

import os
import sys
import traceback
import warnings

import typer

from satpose.errors import SatposeError, SatposeWarning
from satpose.redact import redact

app = typer.Typer(
    name="satpose",
    help="Monocular spacecraft pose estimation on SPEED / SPEED+ style data.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


@app.callback()
def _root() -> None:
    """Monocular spacecraft pose estimation on SPEED / SPEED+ style data."""


def _register() -> None:
    # One line per subcommand; the module defines `command`.
    from satpose.cli import validate

    app.command("validate")(validate.command)
    from satpose.cli import render

    app.command("render")(render.command)
    from satpose.cli import evaluate, predict, train

    app.command("train")(train.command)
    app.command("evaluate")(evaluate.command)
    app.command("predict")(predict.command)
    from satpose.cli import calibrate, demo, export, report

    app.command("calibrate")(calibrate.command)

    app.command("report")(report.command)
    app.command("export")(export.command)
    app.command("demo")(demo.command)
    from satpose.cli import models, ship, tune

    app.command("tune")(tune.command)
    app.command("models")(models.command)
    app.command("ship")(ship.command)


_register()


def _bad_input(e: BaseException, debug: bool) -> None:
    """Bad input: one line on stderr (after the traceback with ``debug``), exit 2."""
    if debug:
        text = "".join(traceback.format_exception(e))
        sys.stderr.write(redact(text))
    typer.secho(f"error: {redact(str(e))}", err=True, fg="red")
    sys.exit(2)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A SatposeWarning as one line ``warning: ...`` on stderr; others as Python shows them."""
    if issubclass(category, SatposeWarning):
        typer.secho(f"warning: {redact(str(message))}", err=True, fg="yellow")
    else:
        _python_show_warning(message, category, filename, lineno, file, line)


_python_show_warning = warnings.showwarning


def main() -> None:
    """Entry point: bad input (a SatposeError, a file or value error) ends in one line on
    stderr and exit code 2, never a traceback (set SATPOSE_DEBUG=1 to see one before
    that line; the exit code stays 2); a URL's password is masked in it. Anything
    unexpected exits 1 (with SATPOSE_DEBUG=1: the exception raised as it is)."""
    debug = os.environ.get("SATPOSE_DEBUG", "") not in ("", "0")
    warnings.showwarning = _show_warning
    try:
        app()
    except KeyboardInterrupt:
        typer.secho("interrupted", err=True, fg="red")
        sys.exit(130)
    except (SatposeError, OSError, ValueError) as e:
        _bad_input(e, debug)
    except Exception as e:  # noqa: BLE001 - last line of defence for the CLI
        if debug:
            raise
        typer.secho(
            f"error: unexpected {type(e).__name__}: {redact(str(e))} "
            "(SATPOSE_DEBUG=1 shows the traceback)",
            err=True,
            fg="red",
        )
        sys.exit(1)
