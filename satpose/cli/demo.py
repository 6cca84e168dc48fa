"""`satpose demo [OUT]`: the whole pipeline on built-in synthetic data, from nothing."""

from __future__ import annotations

from pathlib import Path

import typer


def command(
    out: Path = typer.Argument(Path("satpose-demo"), help="Work folder (reused when rerun)."),
    tiny: bool = typer.Option(False, "--tiny", hidden=True, help="Smoke-test size (seconds)."),
    from_scratch: bool = typer.Option(
        False, "--from-scratch", help="Train from random weights, not from tango-quick."
    ),
) -> None:
    """Run the whole pipeline on built-in synthetic data, from an empty folder.

    Renders a small dataset, fine-tunes the shipped tango-quick model on it with the
    quick preset for its 15 minutes (from random weights with --from-scratch, or when no
    shipped model is installed), evaluates it and writes the report; prints Table II and
    the report's path. Rerunning reuses what is done.
    """
    from satpose.workflows.demo import run_demo

    run_demo(out, tiny=tiny, from_scratch=from_scratch, echo=typer.echo)
