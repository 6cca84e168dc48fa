"""``satpose ship RUN NAME``: make a shipped model (``satpose/zoo/NAME/``) from a run
folder, with its card (for the project's maintainers)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from satpose.errors import SatposeError


def _card(
    summary: str, data: str, command: str, commands: Path | None, metrics: Path | None
) -> dict:
    """The card's fields from the options; a bad ``--commands`` or ``--metrics`` file is
    a one-line SatposeError."""
    from satpose.fileio import read_json
    from satpose.zoo.ship import metric_lines, read_commands

    card: dict = {"summary": summary, "data": data, "command": command}
    if commands is not None:
        card["commands"] = read_commands(commands)
        if not card["commands"]:
            raise SatposeError(f"{commands}: holds no command lines")
    if metrics is not None:
        m = read_json(metrics)
        try:
            ok = isinstance(m, dict) and isinstance(m["table2"], dict) and bool(metric_lines(m))
        except (KeyError, TypeError, AttributeError):
            ok = False
        if not ok:
            raise SatposeError(f"{metrics}: not a metrics.json of `satpose evaluate`")
        card["metrics"] = m
    return card


def command(
    run: Annotated[Path, typer.Argument(help="Finished run folder whose networks to ship.")],
    name: Annotated[str, typer.Argument(help="The shipped model's name, e.g. tango-quick.")],
    summary: Annotated[str, typer.Option(help="One sentence on what the model is.")] = "",
    data: Annotated[str, typer.Option(help="What it was trained on (prose).")] = "",
    command_: Annotated[
        str, typer.Option("--command", help="How it was trained (prose, or one command).")
    ] = "",
    commands: Annotated[
        Path | None,
        typer.Option(
            help="Text file with the exact command lines that made the model, one a line "
            "(`\\` continues a line; blank lines and # comments skipped): the card's "
            "`commands` list, against which a training script can be checked."
        ),
    ] = None,
    metrics: Annotated[
        Path | None, typer.Option(help="metrics.json of `satpose evaluate` on the model.")
    ] = None,
    detector_from: Annotated[
        Path | None,
        typer.Option(help="A run whose detector (with its config section) to ship instead."),
    ] = None,
    dest: Annotated[
        Path | None, typer.Option(help="Folder to write (default satpose/zoo/NAME).")
    ] = None,
) -> None:
    """Copy RUN's best networks and records into a shipped model's folder and write its
    card.json: summary, data, command, the exact `commands`, the training steps and
    time from history.csv, and the Table II numbers of --metrics. The model then works
    by name wherever a run folder does (`satpose models` lists it)."""
    from satpose.zoo.ship import ship

    if not name or name.startswith(".") or any(c in name for c in "/\\ "):
        raise SatposeError(f"{name!r}: a model's name is one folder name (no '/', spaces)")
    for folder in (run, detector_from):
        if folder is not None and not folder.is_dir():
            raise SatposeError(f"{folder}: run folder not found")
    card = _card(summary, data, command_, commands, metrics)
    folder = ship(run, name, card, dest=dest, detector_from=detector_from)
    typer.echo(f"wrote {folder}")
