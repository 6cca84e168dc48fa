"""`satpose report RUN`: the run's HTML + Markdown report (Table II, the paper's figures,
pose overlays, training curves, tuning results)."""

from __future__ import annotations

from pathlib import Path

import typer


def command(
    run: Path = typer.Argument(
        ...,
        help="Run folder (from `satpose train` or `satpose tune`), an export folder (from "
        "`satpose export`) or a shipped model's name, evaluated with `satpose evaluate`.",
    ),
    split: str = typer.Option(
        None, "--split", help="Evaluated split under RUN/eval/ (default: the only one, or test)."
    ),
    out: Path = typer.Option(
        None, "--out", help="Output folder (default RUN/report; NAME-report for a shipped model)."
    ),
    data: Path = typer.Option(
        None, "--data", help="Dataset root for the gallery images (default: RUN/dataset.json)."
    ),
    study: Path = typer.Option(
        None, "--study", help="Tuning study folder (default: found from the run)."
    ),
) -> None:
    """Write the run's report: Table II, the paper's figures, overlays, curves, tuning.

    Reads RUN/eval/SPLIT/per_image.csv and metrics.json (a shipped model's from
    NAME-eval/SPLIT/) and writes RUN/report/report.html (one self-contained file that
    opens offline) and report.md with figures/*.png. Without them, the error gives the
    `satpose evaluate` command that writes them.
    """
    from satpose.metrics import table2_text
    from satpose.report.report import build_report

    files = build_report(
        run, split=split, out=out, data=data, study=study, progress=lambda m: typer.echo(f"  {m}")
    )
    typer.echo(table2_text(files.metrics))
    typer.echo(f"report: {files.html}")
    typer.echo(f"markdown: {files.markdown}")
