"""``satpose evaluate``: the paper's Table II and the SPEED / SPEED+ scores of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def command(
    run: Annotated[Path, typer.Argument(help="Run folder from `satpose train`.")],
    data: Annotated[Path, typer.Argument(help="Dataset folder with a labelled split.")],
    split: Annotated[
        str | None,
        typer.Option(help="Split to score (default: test, else the validation split)."),
    ] = None,
    domain: Annotated[
        str | None, typer.Option(help="SPEED+ domain, e.g. lightbox or sunlamp (its test split).")
    ] = None,
    hist_match: Annotated[
        bool,
        typer.Option(
            "--hist-match/--no-hist-match",
            help="Match each image's histogram to the training images first.",
        ),
    ] = False,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default RUN/eval/SPLIT/).")
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    batch_size: Annotated[int, typer.Option(min=1)] = 16,
) -> None:
    """Run detector + crop + pose on a split of DATA, print Table II with the SPEED 2019
    and SPEED+ scores, and write per_image.csv and metrics.json."""
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.metrics import PAPER_TABLE2, format_table2

    res = evaluate_run(
        run,
        data,
        split=split,
        domain=domain,
        hist_match=hist_match,
        out=out,
        device=device,
        batch_size=batch_size,
    )
    typer.echo(format_table2(res.summary, compare=PAPER_TABLE2))
    typer.echo(f"wrote {res.out_dir / 'per_image.csv'} and {res.out_dir / 'metrics.json'}")
