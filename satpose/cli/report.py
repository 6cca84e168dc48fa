"""`satpose report RUN`: the run's HTML + Markdown report (Table II, the paper's figures,
pose overlays, training curves, tuning results)."""

from __future__ import annotations

from pathlib import Path

import typer


def command(
    run: Path = typer.Argument(..., help="Run folder (from `satpose train` or `satpose tune`)."),
    split: str = typer.Option(
        None, "--split", help="Evaluated split under RUN/eval/ (default: the only one, or test)."
    ),
    out: Path = typer.Option(None, "--out", help="Output folder (default RUN/report)."),
    data: Path = typer.Option(
        None, "--data", help="Dataset root for the gallery images (default: RUN/dataset.json)."
    ),
    study: Path = typer.Option(
        None, "--study", help="Tuning study folder (default: found from the run)."
    ),
) -> None:
    """Write the run's report: Table II, the paper's figures, overlays, curves, tuning.

    Reads RUN/eval/SPLIT/per_image.csv and metrics.json and writes
    RUN/report/report.html (one self-contained file that opens offline) and report.md
    with figures/*.png.
    """
    from satpose.metrics import table2_text
    from satpose.report.report import build_report

    files = build_report(
        run, split=split, out=out, data=data, study=study, progress=lambda m: typer.echo(f"  {m}")
    )
    typer.echo(table2_text(files.metrics))
    typer.echo(f"report: {files.html}")
    typer.echo(f"markdown: {files.markdown}")
